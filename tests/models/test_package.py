"""The models as package data, and the packages pyproject.toml declares."""

from __future__ import annotations

import importlib
import os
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
