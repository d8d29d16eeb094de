"""The README keeps its promises: two quick-start commands, every open parameter listed."""

import re
from pathlib import Path

from qdsega.config import describe
from qdsega.tasks.arm.config import PRESETS
from qdsega.tasks.legged.presets import PRESETS as LEGGED_PRESETS

ROOT = Path(__file__).resolve().parents[1]  # tests/ -> the repository
README = (ROOT / "README.md").read_text()


def quick_start_commands() -> list[str]:
    section = README.split("## Quick start", 1)[1]
    block = re.search(r"```[a-z]*\n(.*?)```", section, re.S).group(1)
    return [line.strip() for line in block.splitlines() if line.strip()]


def test_quick_start_has_two_commands_and_ci_runs_the_second():
    commands = quick_start_commands()
    assert len(commands) == 2
    test_command = commands[1].split("&&")[-1].strip()
    assert test_command in (ROOT / ".ci" / "run").read_text()


def _open_keys(preset, task_section: str, task_config) -> list[str]:
    keys = []
    for section, cfg in (("qdsega", preset.qdsega), ("ga", preset.ga),
                         (task_section, task_config)):
        for name, _, reason, paper in describe(cfg):
            key = f"{section}.{name}"
            if not (paper or preset.reasons.get(key, reason).startswith("paper:")):
                keys.append(key)
    return keys


def test_every_open_parameter_is_in_the_readme():
    arm, legged = PRESETS["paper"], LEGGED_PRESETS["paper"]
    arm_part = README.split("### The arm", 1)[1].split("###", 1)[0]
    legged_part = README.split("### The legged robot", 1)[1].split("##", 1)[0]
    for key in _open_keys(arm, "arm", arm.arm):
        assert f"`{key}`" in arm_part, f"{key} is missing from the README's arm table"
    for key in _open_keys(legged, "legged", legged.legged):
        assert f"`{key}`" in legged_part, f"{key} is missing from the README's legged table"


def _layout() -> str:
    section = README.split("## Layout", 1)[1]
    return re.search(r"```[a-z]*\n(.*?)```", section, re.S).group(1)


def test_layout_block_names_every_module_and_test_folder_of_the_tree():
    words = set(re.findall(r"[A-Za-z_][A-Za-z0-9_]*", _layout()))
    for path in sorted((ROOT / "qdsega").rglob("*.py")):
        if path.name != "__init__.py":
            assert path.stem in words, f"README's layout does not name {path.relative_to(ROOT)}"
    for path in sorted((ROOT / "experiments").glob("*.py")):
        if path.name != "__init__.py":
            assert path.stem in words, f"README's layout does not name {path.name}"
    tests = _layout().split("tests/", 1)[1].split("\n", 2)[:2]
    for folder in ("core", "sim", "tasks/arm", "tasks/legged", "models", "experiments"):
        assert (ROOT / "tests" / folder).is_dir() and f"{folder}/" in " ".join(tests)


def test_the_core_never_imports_mujoco():
    core = ("config", "ga", "subset", "qlearning", "fitness", "layered", "upper_agent",
            "runner", "rundir", "io", "geometry", "plots", "cli", "policy")
    for name in core:
        text = (ROOT / "qdsega" / f"{name}.py").read_text()
        assert not re.search(r"^\s*(import|from)\s+(mujoco|dm_control)\b", text, re.M), name


def _cell_value(cell: str):
    """A table cell as the value it states: units and Markdown stripped, numbers as floats,
    lists of numbers as tuples."""
    text = cell.strip().strip("`")
    text = re.sub(r" (m|rad)$", "", text)
    if "," in text:
        return tuple(float(x) for x in text.split(","))
    try:
        return float(text)
    except ValueError:
        return text


def _as_cell(value):
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, (int, float)):
        return float(value)
    if isinstance(value, tuple):
        return tuple(float(x) for x in value)
    return value


def test_the_legged_preset_table_states_each_presets_values():
    part = README.split("### The legged robot", 1)[1].split("\n## ", 1)[0].split("\n### ", 1)[0]
    lines = [line for line in part.splitlines() if line.startswith("|")]
    header = [c.strip().strip("`") for c in re.split(r"(?<!\\)\|", lines[0])[1:-1]]
    names = header[1:-1]  # parameter, the presets, reason
    # the named presets (a variant an earlier test ran is registered as NAME+OVERRIDES)
    named = [name for name in LEGGED_PRESETS if "+" not in name]
    assert names == named, "the table's columns are not the legged presets"
    checked = 0
    for line in lines[2:]:
        cells = re.split(r"(?<!\\)\|", line)[1:-1]
        key = cells[0].strip().strip("`")
        section, _, field = key.partition(".")
        if section not in ("qdsega", "ga", "legged") or not field:
            continue
        previous = None
        for name, cell in zip(names, cells[1:1 + len(names)], strict=True):
            stated = previous if cell.strip() == "same" else _cell_value(cell)
            actual = getattr(getattr(LEGGED_PRESETS[name], section), field)
            assert stated == _as_cell(actual), f"{key} of {name}: README {cell.strip()!r}, " \
                                               f"preset {actual!r}"
            previous = stated
        checked += 1
    assert checked >= 20
