"""The run directory: its files, the checks that refuse a directory before any work, and
the lock that keeps a second process out (see ``qdsega.runner`` for what each file holds).
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from qdsega.io import read_json

CHECKPOINT = "checkpoint.npz"
METRICS = "metrics.csv"
CONFIG = "config.json"
SUMMARY = "summary.json"
LOCK = "run.lock"
EPISODES = "episodes"
#: a key of a task's metrics (never a column): keep this generation's greedy behaviour
RECORD_EPISODE = "record_episode"
#: what a run directory may hold and still count as empty: the lock, and a config.json that
#: a process killed at its very start was writing
_NOT_A_RUN_YET = {LOCK, CONFIG + ".tmp"}


class RunDirError(ValueError):
    """The output directory cannot be used as asked (finished, foreign, or not resumable)."""


def config_digest(record: dict[str, Any], *, ignore: Sequence[str] = ()) -> str:
    """A stable digest of the run's configuration (package versions excluded, and the
    settings ``ignore`` names as ``"section.field"``, present or not)."""
    core = {k: v for k, v in record.items() if k != "versions"}
    for path in ignore:
        section, _, name = path.partition(".")
        if isinstance(core.get(section), dict):
            core[section] = {k: v for k, v in core[section].items() if k != name}
    return hashlib.sha256(json.dumps(core, sort_keys=True).encode()).hexdigest()[:16]


def same_configuration(a: dict[str, Any], b: dict[str, Any], *,
                       speed_only: Sequence[str] = (),
                       added: Mapping[str, Any] | None = None) -> bool:
    """Whether two ``config.json`` records are of one run's configuration: the same digest
    but for the ``speed_only`` settings (present or not). ``added``: settings
    (``"section.field"``: value) that came after runs were begun, at the value every run
    before them had; a record without one reads as having that value."""
    a, b = (with_added(r, added or {}) for r in (a, b))
    return config_digest(a, ignore=speed_only) == config_digest(b, ignore=speed_only)


def with_added(record: dict[str, Any], added: Mapping[str, Any]) -> dict[str, Any]:
    """``record`` with each ``added`` setting it lacks (its section present) filled in."""
    out = dict(record)
    for path, value in added.items():
        section, _, name = path.partition(".")
        if isinstance(out.get(section), dict) and name not in out[section]:
            out[section] = {**out[section], name: value}
    return out


def why(err: BaseException) -> str:
    """``BadZipFile: File is not a zip file``: an exception in a few words, one line."""
    text = str(err).strip().splitlines()
    return type(err).__name__ + (f": {text[0][:100]}" if text else "")


def check_out_dir(out: Path, record: dict[str, Any], resume: bool, *,
                  locked: bool = False, speed_only: Sequence[str] = (),
                  added: Mapping[str, Any] | None = None) -> None:
    """Refuse a directory that would lose or mix results, or cannot be written; leaves
    nothing behind (the write test is a directory made and removed at once).

    ``locked``: the caller holds the directory's lock (skips the test for another process).
    ``speed_only``: settings (``"section.field"``) that change how fast a run goes and
    nothing it computes: a run resumes under other values of them, or without them (a run
    begun before they existed). ``added``: as ``same_configuration``'s (a run begun before
    a setting existed resumes where the setting has the value the run had).

    Raises:
        RunDirError: ``out`` is not a directory or cannot be written in; is in use by
            another process; holds a finished run; holds an unfinished run and ``resume``
            is not set; is a non-empty directory of something else; or holds a run of
            another configuration or an unreadable ``config.json``.
    """
    out = Path(out)
    try:
        entries = set(os.listdir(out)) if out.is_dir() else None
        exists = out.exists()
    except OSError as err:
        raise RunDirError(f"--out {out}: {err.strerror or why(err)}") from None
    if exists and entries is None:
        raise RunDirError(f"--out {out} exists and is not a directory")
    if entries and not locked and in_use(out):
        raise RunDirError(_in_use_message(out))
    if entries and not entries <= _NOT_A_RUN_YET:
        if SUMMARY in entries:
            raise RunDirError(f"--out {out} holds a finished run; choose another directory")
        if CONFIG not in entries:
            raise RunDirError(f"--out {out} is not empty and holds no run")
        if not resume:
            raise RunDirError(f"--out {out} holds an unfinished run; add --resume to continue "
                              "it")
        try:
            theirs = read_json(out / CONFIG)
            same = same_configuration(theirs, record, speed_only=speed_only, added=added)
        except Exception as err:  # whatever is wrong, the file is unusable
            raise RunDirError(f"{out / CONFIG} is damaged ({why(err)}): the run cannot be "
                              "resumed; choose a new --out") from None
        if not same:
            raise RunDirError(f"--out {out} holds a run of another configuration; cannot "
                              "resume")
    check_writable(out)


def check_writable(out: Path) -> None:
    """Make and remove a directory in ``out`` (or its nearest existing ancestor)."""
    where = Path(os.path.abspath(out))
    try:
        while not where.exists():
            where = where.parent
    except OSError as err:  # e.g. a name too long
        raise RunDirError(f"--out {out}: {err.strerror or why(err)}") from None
    if not where.is_dir():
        raise RunDirError(f"--out {out}: {where} is not a directory")
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".qdsega-write-test-", dir=where))
    except OSError as err:
        raise RunDirError(f"--out {out}: cannot write in {where} ({err.strerror})") from None


def in_use(out: Path) -> bool:
    """Whether another process holds ``out``'s lock (tested without keeping it)."""
    try:
        fd = os.open(out / LOCK, os.O_RDONLY)
    except FileNotFoundError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        return False
    except BlockingIOError:
        return True
    finally:
        os.close(fd)  # releases the shared lock if it was taken


def _in_use_message(out: Path) -> str:
    try:
        pid = (Path(out) / LOCK).read_text().strip() or "?"
    except OSError:
        pid = "?"
    return (f"--out {out} is in use by another process (pid {pid}); wait for it to end or "
            "choose another directory")


class RunLock:
    """An exclusive lock on a run directory (``flock`` on ``run.lock``), not waiting.

    Closing the file releases it, so a killed process never leaves the directory locked.
    The file stays: removing it would let a process that opened it before the removal and
    one that creates it anew both hold "the" lock.
    """

    def __init__(self, out: Path) -> None:
        self.out = Path(out)
        self._fd: int | None = None

    def __enter__(self) -> RunLock:
        fd = os.open(self.out / LOCK, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise RunDirError(_in_use_message(self.out)) from None
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._fd = fd
        return self

    def __exit__(self, *exc: object) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
