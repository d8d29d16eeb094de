"""The models as package data, and what pyproject.toml declares: the packages, the console
scripts, a dependency for every third-party import of the tests."""

from __future__ import annotations

import ast
import importlib
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from qdsega.sim.models import ROBOTS, compile_mjcf, load_mjcf, model_dir

ROOT = Path(__file__).resolve().parents[2]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
SETUPTOOLS = PYPROJECT["tool"]["setuptools"]
# where the import system found the models' package (no folder of that name under qdsega/)
PACKAGE = Path(importlib.import_module("qdsega.models").__file__).parent


def test_model_dir_is_inside_the_package_the_import_system_found():
    # wherever qdsega.models was installed (the repository's models/ for an editable install,
    # site-packages for a wheel), the files are found there, not beside qdsega/sim/models.py
    assert not (ROOT / "qdsega" / "models").exists()
    for robot in ROBOTS:
        assert model_dir(robot) == PACKAGE / robot
        assert (model_dir(robot) / "scene.xml").is_file()


def test_models_are_found_from_another_working_directory(tmp_path):
    script = ("from qdsega.sim.models import compile_mjcf, load_mjcf, model_dir\n"
              "print(model_dir('legged12'), compile_mjcf(load_mjcf('legged12')).nu)")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    out = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, env=env, check=True,
                         capture_output=True, text=True).stdout.split()
    assert out == [str(PACKAGE / "legged12"), "24"]


def test_unknown_robot_or_file_is_refused():
    with pytest.raises(ValueError, match="arm11"):
        model_dir("arm11")
    with pytest.raises(ValueError, match="robot.xml"):
        load_mjcf("arm10", "robot.xml")


def test_load_and_compile_every_file():
    for robot, robot_file in (("arm10", "arm10.xml"), ("legged12", "legged12.xml")):
        for file in ("scene.xml", robot_file):
            model = compile_mjcf(load_mjcf(robot, file))
            assert model.nu > 0 and model.njnt > 0


def test_the_wheel_carries_every_model_file():
    """What setuptools will copy: the mapping of models/ and the data globs of each robot."""
    assert SETUPTOOLS["package-dir"] == {"qdsega.models": "models"}
    for robot in ROBOTS:
        globs = SETUPTOOLS["package-data"][f"qdsega.models.{robot}"]
        covered = {p for g in globs for p in (ROOT / "models" / robot).glob(g)}
        on_disk = {p for p in (ROOT / "models" / robot).iterdir() if p.is_file()}
        assert covered == on_disk, on_disk - covered


def test_the_package_list_matches_the_tree():
    # a package mapped from another folder cannot be discovered, so the list is explicit:
    # it must name every package of the tree and nothing else
    found = {".".join(p.parent.relative_to(ROOT).parts) for top in ("qdsega", "experiments")
             for p in (ROOT / top).rglob("__init__.py") if "__pycache__" not in p.parts}
    found |= {"qdsega.models"} | {f"qdsega.models.{robot}" for robot in ROBOTS}
    assert set(SETUPTOOLS["packages"]) == found


def test_console_scripts_point_at_callables():
    scripts = PYPROJECT["project"]["scripts"]
    assert set(scripts) == {"qdsega-arm", "qdsega-legged", "qdsega-reproduce",
                            "qdsega-benchmark", "qdsega-report"}
    for target in scripts.values():
        module, _, name = target.partition(":")
        assert callable(getattr(importlib.import_module(module), name)), target


def _third_party_imports(folder: Path) -> set[str]:
    names = set()
    for path in folder.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    local = {"qdsega", "experiments", "tests"}
    return {n for n in names if n not in sys.stdlib_module_names and n not in local}


def test_every_import_is_a_declared_dependency():
    def modules(requirements):  # "dm-control>=1.0" -> dm_control, "dask[x]" -> dask
        return {re.match(r"[A-Za-z0-9_.-]+", r).group().lower().replace("-", "_")
                for r in requirements}

    runtime = modules(PYPROJECT["project"]["dependencies"])
    dev = modules(PYPROJECT["project"]["optional-dependencies"]["dev"])
    # dm-control brings glfw, pyopengl, scipy..., but the package must not lean on that
    for folder in (ROOT / "qdsega", ROOT / "experiments"):
        assert _third_party_imports(folder) <= runtime, folder
    assert _third_party_imports(ROOT / "tests") <= runtime | dev


def _script(name: str) -> Path:
    path = Path(sys.executable).parent / name
    assert path.exists(), f"{name} is not installed: pip install -e . (it declares the scripts)"
    return path


def test_console_scripts_exit_with_the_experiments_status(tmp_path):
    run = [str(_script("qdsega-legged")), "--backend", "minimal", "--generations-before", "1",
           "--generations-after", "1", "--trials", "20", "--out", str(tmp_path / "run")]
    done = subprocess.run(run, capture_output=True, text=True, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "run" / "metrics.csv").is_file()
    bad = subprocess.run([str(_script("qdsega-arm")), "--case", "nowhere"], capture_output=True,
                         text=True, cwd=tmp_path)
    assert bad.returncode == 2 and "nowhere" in bad.stderr


def test_a_source_tree_on_the_path_finds_its_own_models(monkeypatch):
    """Run from the repository after a non-editable install (or with the checkout on the
    path), ``qdsega.models`` is not importable: the tree's own models/ folder is used."""
    from importlib import resources

    from qdsega.sim import models

    def missing(name):
        raise ModuleNotFoundError(f"No module named {name!r}")

    monkeypatch.setattr(resources, "files", missing)
    folder = models.model_dir("legged12")
    assert (folder / "scene.xml").is_file() and folder.parent.name == "models"
