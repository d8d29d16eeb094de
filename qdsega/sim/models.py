"""The robots' MJCF models, found as the package data of ``qdsega.models``.

The files live in the repository's top-level ``models/`` folder; ``pyproject.toml`` maps
that folder to the package ``qdsega.models``, so an editable install reads the folder itself
and a wheel carries a copy inside the installed package. Either way they are found through
the import system (``importlib.resources``), never through a path relative to this file.
"""

from __future__ import annotations

import hashlib
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING

import mujoco

if TYPE_CHECKING:
    from dm_control import mjcf

ROBOTS = ("arm10", "legged12")  # one folder each: the robot's file, scene.xml, README.md


def model_dir(robot: str) -> Path:
    """The folder holding ``robot``'s MJCF files (``arm10`` or ``legged12``).

    Raises:
      ValueError: ``robot`` is not one of ``ROBOTS``.
      FileNotFoundError: the package holds no such folder as files on disk (for example an
        install from a zip archive, which MuJoCo cannot read includes from).
    """
    if robot not in ROBOTS:
        raise ValueError(f"unknown robot {robot!r}: expected one of {', '.join(ROBOTS)}")
    try:
        folder = resources.files("qdsega.models").joinpath(robot)
    except ModuleNotFoundError:
        # the source tree imported without installing it (a plain checkout on the path, or
        # run from the repository after a non-editable install): its own models/ folder
        folder = Path(__file__).resolve().parents[2] / "models" / robot
    path = Path(str(folder))
    if not (path / "scene.xml").is_file():
        raise FileNotFoundError(f"no scene.xml of {robot!r} in the installed package: {folder}")
    return path


def load_mjcf(robot: str, file: str = "scene.xml") -> mjcf.RootElement:
    """``file`` of ``robot``'s folder as a dm_control PyMJCF root, ready to be edited.

    Raises:
      ValueError: an unknown ``robot``, or ``file`` is not one of its MJCF files.
    """
    from dm_control import mjcf

    path = model_dir(robot) / file
    if path.suffix != ".xml" or not path.is_file():
        files = sorted(p.name for p in model_dir(robot).glob("*.xml"))
        raise ValueError(f"{robot!r} has no MJCF file {file!r}: expected one of {files}")
    return mjcf.from_path(str(path))


def mjcf_digest(root: mjcf.RootElement) -> str:
    """A short sha256 of the MJCF a model compiles from (its XML and assets): a run records
    it, so that a run of an edited model is never taken for one of today's."""
    digest = hashlib.sha256(root.to_xml_string().encode())
    for name, data in sorted(root.get_assets().items()):
        digest.update(name.encode() + data)
    return digest.hexdigest()[:16]


def compile_mjcf(root: mjcf.RootElement) -> mujoco.MjModel:
    """The compiled model of a PyMJCF root, with the assets it references."""
    return mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())
