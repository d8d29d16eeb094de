"""A run that starts from another run's state: ``Run.adopt`` (e.g. an orbit-change run
from a goal-change run of the same seed, which shares its generations before the change)."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from qdsega.io import read_csv, read_json, read_npz, write_csv, write_json, write_npz
from qdsega.policy import policy_path
from qdsega.rundir import (
    CHECKPOINT,
    CONFIG,
    EPISODES,
    METRICS,
    RunDirError,
    RunLock,
    check_out_dir,
    config_digest,
    why,
)

if TYPE_CHECKING:
    from qdsega.runner import Run


def kept_state(generation: int) -> str:
    """The file of a run's state kept after ``generation`` (``Run.keep_state_at``)."""
    return f"checkpoint-gen{generation:03d}.npz"


def adopt(run: Run, source: Path, generation: int,
      also: Callable[[int], list[str]] | None = None) -> None:
    """Make this new run's directory a run stopped after ``generation``, with the state,
    metric rows and records of generations 1..``generation`` of the run in ``source``
    (its ``checkpoint-genNNN.npz``, or its checkpoint if it stopped there); ``run(resume=
    True)`` then does the rest. ``also(g)``: further files (paths relative to the run) a
    hook wrote at recorded generation g, copied too. The caller has checked that the two
    runs are the same up to there (same seed and configuration of those generations):
    then the result is the run done from generation 1, file for file (``wall_s`` aside;
    tested). Everything is read and checked before anything is written; a refused
    directory is left as it was.

    Raises:
        RunDirError: ``out`` is not new; ``source`` has no state at ``generation``, or a
            file of it is missing, damaged or of another configuration.
    """
    check_out_dir(run.out, run.record, resume=False)
    source = Path(source)
    recorded = sorted(g for g in run.record_at if g <= generation)
    files = {f"{EPISODES}/{name}" for g in recorded
             for name in (f"gen{g:03d}.json", policy_path(Path(), g).name)}
    files |= {name for g in recorded for name in (also(g) if also else [])}
    ck = next((p for p in (source / kept_state(generation), source / CHECKPOINT)
               if p.exists()), None)
    try:
        theirs = config_digest(read_json(source / CONFIG))
        arrays = read_npz(ck) if ck is not None else {}
        rows = read_csv(source / METRICS)[:generation]
    except Exception as err:
        raise RunDirError(f"--from {source}: {why(err)}") from None
    if "generation" not in arrays or int(arrays["generation"]) != generation \
            or len(rows) != generation:
        raise RunDirError(f"--from {source} holds no state at generation {generation} "
                          f"(neither {kept_state(generation)} nor a checkpoint there)")
    copies = {}
    for name in sorted(files):
        try:
            copies[name] = (source / name).read_bytes()
            if name.endswith(".json") and name.startswith(EPISODES) and \
                    json.loads(copies[name])["generation"] != int(Path(name).stem[3:]):
                raise ValueError("of another generation")
        except FileNotFoundError:
            raise RunDirError(f"--from {source}: {name} is missing") from None
        except Exception as err:
            raise RunDirError(f"--from {source}: {name} is damaged ({why(err)})") from None
    if str(arrays["config_digest"]) != theirs:
        raise RunDirError(f"--from {source}: its checkpoint belongs to another "
                          "configuration than its config.json")
    created = not run.out.exists()
    run.out.mkdir(parents=True, exist_ok=True)
    try:
        with RunLock(run.out):
            check_out_dir(run.out, run.record, resume=False, locked=True)
            try:
                _write_adopted(run, copies, arrays, rows, generation)
            except RunDirError as err:
                raise RunDirError(f"--from {source}: its state would not resume here "
                                  f"({err})") from None
    except BaseException:
        if created:  # a refused directory is left as it was: not there
            shutil.rmtree(run.out, ignore_errors=True)
        raise

def _write_adopted(run: Run, copies: dict[str, bytes], arrays: dict[str, np.ndarray],
                   rows: list[dict[str, Any]], generation: int) -> None:
    """``adopt``'s writes, config.json last; undone if the result would be refused."""
    written: list[Path] = []

    def put(name: str, write: Callable[[Path], None]) -> None:
        (run.out / name).parent.mkdir(parents=True, exist_ok=True)
        write(run.out / name)
        written.append(run.out / name)

    try:
        for name, payload in copies.items():
            put(name, lambda path, payload=payload: path.write_bytes(payload))
        arrays = {**arrays, "config_digest": np.array(config_digest(run.record))}
        kept = [kept_state(generation)] if generation in run.keep_state_at else []
        for name in [*kept, CHECKPOINT]:
            put(name, lambda path: write_npz(path, arrays))
        put(METRICS, lambda path: write_csv(path, rows))
        put(CONFIG, lambda path: write_json(path, run.record))  # a run from here on
        run._resumed()  # what a resume would refuse, refused now
    except BaseException:
        for path in written:
            path.unlink(missing_ok=True)
        for path in sorted({p.parent for p in written}, reverse=True):
            if path != run.out and path.exists() and not any(path.iterdir()):
                path.rmdir()
        raise
