"""Physics against the minimal model: the same transitions on both, a calibrated minimal
model, and learned behaviour carried from one backend to the other.

    python -m experiments.compare_models --robot legged --runs runs/legged-0 --out runs/cmp

Writes, in ``--out``: ``transitions.csv`` (one row a transition, both backends' columns),
``transfer.csv`` (with ``--runs``: each run's recorded greedy behaviour on the other
backend), ``figures/*.png`` and, last, ``summary.json`` (errors before and after
calibration on held-out transitions, the tumble verdicts' confusion matrix, the two tumble
rules compared, the transfer table). Physics is computed in chunks and kept in
``transitions.partial.csv``, so a killed run continues with ``--resume`` (with the options
it was started with: ``options.json``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from qdsega.cli import OneLineParser, fail, versions
from qdsega.io import read_csv, read_json, write_csv, write_json

ROBOTS = ("legged", "arm")
CHUNK = 64  # transitions simulated between two saves of the partial table


def parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="python -m experiments.compare_models",
                      description=__doc__.split("\n\n")[0])
    p.add_argument("--robot", choices=ROBOTS, required=True)
    p.add_argument("--out", type=Path, required=True, help="output directory (new, or an "
                   "unfinished comparison with --resume)")
    p.add_argument("--runs", type=Path, nargs="*", default=[], metavar="DIR",
                   help="run directories whose recorded greedy episodes are compared too")
    p.add_argument("--broken-legs", default="1,3", metavar="LEGS",
                   help="legged: the broken body compared beside the intact one (default 1,3)")
    p.add_argument("--servo-profile", choices=("ramp", "tracking"), default="ramp",
                   help="arm: what the physics servos are told along a move (default ramp; "
                        "see qdsega.tasks.arm.servo)")
    p.add_argument("--random", type=int, default=400, metavar="N",
                   help="random transitions per body (default 400; 0 to 100000)")
    p.add_argument("--seed", type=int, default=0, help="seeds the random transitions and "
                   "the train / held-out split of the calibration")
    p.add_argument("--resume", action="store_true")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    return p


def _progress(done: int, total: int, start: float, quiet: bool) -> None:
    if not quiet:
        print(f"  physics: {done}/{total} transitions, {time.perf_counter() - start:.0f} s",
              file=sys.stderr, flush=True)


def simulate_in_chunks(pairs: list, rows_of, out: Path, *, resume: bool, quiet: bool
                       ) -> list[dict[str, Any]]:
    """The rows of ``pairs`` (``rows_of(chunk)``), saved after every chunk; with ``resume``
    the rows already in ``transitions.partial.csv`` are kept and not simulated again."""
    partial = out / "transitions.partial.csv"
    rows: list[dict[str, Any]] = read_csv(partial) if resume and partial.exists() else []
    start = time.perf_counter()
    for k in range(len(rows), len(pairs), CHUNK):
        rows.extend(rows_of(pairs[k:k + CHUNK]))
        write_csv(partial, rows)
        _progress(len(rows), len(pairs), start, quiet)
    return rows


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    prog = parser().prog
    if not 0 <= args.random <= 100_000:
        fail(f"--random must be 0 to 100000, got {args.random}", prog=prog)
    if args.robot != "arm" and args.servo_profile != "ramp":
        fail("--servo-profile is the arm's servos': it needs --robot arm", prog=prog)
    for run in args.runs:
        if not (run / "config.json").is_file():
            fail(f"--runs {run}: no config.json there: not a run directory", prog=prog)
    if (args.out / "summary.json").exists():
        fail(f"--out {args.out} holds a finished comparison; choose another directory",
             prog=prog)
    if args.out.exists() and any(args.out.iterdir()) and not args.resume:
        fail(f"--out {args.out} is not empty; add --resume to continue a comparison", prog=prog)
    # a resumed comparison must go on with the options its partial table was made with
    options = {"robot": args.robot, "random": args.random, "seed": args.seed,
               "broken_legs": args.broken_legs, "servo_profile": args.servo_profile,
               "runs": [str(r) for r in args.runs]}
    kept = args.out / "options.json"
    if args.resume and kept.exists():
        differ = [k for k, v in read_json(kept).items() if options.get(k) != v]
        if differ:
            fail(f"--out {args.out} was started with other options ({', '.join(differ)}); "
                 "resume it with the same ones, or choose another directory", prog=prog)
    args.out.mkdir(parents=True, exist_ok=True)
    write_json(kept, options)
    if args.robot == "legged":
        from experiments.compare_legged import compare
    else:
        from experiments.compare_arm import compare
    try:
        summary = compare(args)
    except ValueError as err:
        fail(str(err), prog=prog)
    (args.out / "transitions.partial.csv").unlink(missing_ok=True)  # in transitions.csv now
    write_json(args.out / "summary.json", {**summary, "versions": versions(),
                                           "argv": sys.argv[1:] if argv is None else argv})
    if not args.quiet:
        print(f"comparison in {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
