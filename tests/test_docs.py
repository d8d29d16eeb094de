"""The README keeps its promises: two quick-start commands, every open parameter listed."""

import re
from pathlib import Path

from qdsega.config import describe
from qdsega.tasks.arm.config import PRESETS

ROOT = Path(__file__).resolve().parents[1]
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


def test_every_open_parameter_is_in_the_readme():
    preset = PRESETS["paper"]
    for section, cfg in (("qdsega", preset.qdsega), ("ga", preset.ga), ("arm", preset.arm)):
        for name, _, reason, paper in describe(cfg):
            key = f"{section}.{name}"
            if paper or preset.reasons.get(key, reason).startswith("paper:"):
                continue
            assert f"`{key}" in README, f"{key} is missing from the README's table"
