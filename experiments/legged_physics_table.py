"""Issue 12's table of legged leg-failure runs on physics: ratios, heading, agreement.

    python -m experiments.legged_physics_table --runs runs/phys/seed0 runs/phys/seed1
    python -m experiments.legged_physics_table --runs DIR ... --references runs/refs/references.json

One row a run (finished or not), from its ``config.json`` and ``metrics.csv`` alone: the
greedy gait's ratio (the continuous run's distance a step over the body's reference) at the
last generation before the failure, the first after it and the last, the mean of the last
ten, the heading after the trial before the failure and at the last, the learning trials'
tumble rate at the last, and how many generations from 50 on the cached and continuous runs
agree (``cache_agrees``), the misses split into stops of the continuous run the cache did
not see (``misses_unseen_stop``), stops of the cached chain the continuous run walks past
(``misses_cached_stop``) and the 5 % distance rule (``misses_distance``). The
ratios are over the reference each run recorded; with ``--references`` (a table of
``experiments.legged_references``) also over that table's, for runs that divided by an
older one: learning does not depend on the reference, so the ratio converts exactly. The
target column is issue 12's: >= 0.8 before and at the end, and |heading| <= 10 deg at
both. Prints a Markdown table; ``--out FILE`` also writes it as CSV.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from qdsega.cli import OneLineParser, fail
from qdsega.io import read_csv, read_json, write_csv
from qdsega.rundir import with_added
from qdsega.tasks.legged.config import ADDED_LATER, SPEED_ONLY_PHYSICS

PROG = "python -m experiments.legged_physics_table"
AGREE_FROM = 50  # issue 12: agreement counted from generation 50 on
TARGET_RATIO, TARGET_HEADING_DEG = 0.8, 10.0  # issue 12's target


def parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", type=Path, nargs="+", required=True, metavar="DIR",
                   help="run directories of experiments.legged_leg_failure --backend physics")
    p.add_argument("--references", type=Path, default=None, metavar="FILE",
                   help="references.json of experiments.legged_references: ratios over it too")
    p.add_argument("--out", type=Path, default=None, metavar="FILE", help="also write a CSV")
    return p


class References(NamedTuple):
    """A table of ``experiments.legged_references``: what it was measured under, and each
    body's reference [m a step] by its broken legs."""

    trial_steps: int
    physics: dict[str, Any]
    distance: dict[tuple[int, ...], float]


def read_references(path: Path) -> References:
    """Raises ValueError when ``path`` is not such a table."""
    try:
        table = read_json(path)
        return References(int(table["trial_steps"]), dict(table["physics"]),
                          {tuple(b["broken_legs"]): float(b["distance_per_step"])
                           for b in table["bodies"]})
    except (KeyError, TypeError, ValueError) as err:
        raise ValueError(f"--references {path} is not a table of "
                         f"experiments.legged_references ({err!r})") from None


def _check_measured_alike(run: Path, config: dict[str, Any], refs: References) -> None:
    """A ratio converts exactly only between references of the same bodies under the same
    rules: the run's physics section (a field one side predates at its ``ADDED_LATER``
    value; but the reference's own search settings,
    ``reference_*``, which a newer table may add or change, and the settings of speed alone,
    ``SPEED_ONLY_PHYSICS``) and trial length."""
    if int(config["qdsega"]["max_steps_per_trial"]) != refs.trial_steps:
        raise ValueError(f"{run} has trials of {config['qdsega']['max_steps_per_trial']} "
                         f"steps, --references {refs.trial_steps}")
    # a field one side predates was measured at the value everything before it had
    ours = {k: v for k, v in with_added({"physics": config.get("physics", {})},
                                        ADDED_LATER)["physics"].items()
            if not k.startswith("reference_") and k not in SPEED_ONLY_PHYSICS}
    theirs = with_added({"physics": refs.physics}, ADDED_LATER)["physics"]
    differ = sorted(k for k, v in ours.items() if k in theirs and theirs[k] != v)
    missing = sorted(k for k in ours if k not in theirs)
    if differ or missing:
        raise ValueError(f"{run}'s physics section differs from --references' in "
                         f"{', '.join(differ + missing)}")


def run_row(run: Path, references: References | None = None) -> dict[str, Any]:
    """One run's row (module docstring).

    Raises:
        ValueError: not a physics run of the leg-failure experiment, no generation yet, a
            reference of 0, or ``references`` measured under other rules or without its
            bodies.
    """
    config = read_json(run / "config.json")
    exp = config.get("experiment_config", {})
    if config.get("experiment") != "legged_leg_failure" or exp.get("backend") != "physics":
        raise ValueError(f"{run} is not a physics run of experiments.legged_leg_failure")
    rows = {int(r["generation"]): r for r in read_csv(run / "metrics.csv")} \
        if (run / "metrics.csv").exists() else {}
    if not rows:
        raise ValueError(f"{run} has no generation yet")
    before = int(exp["generations_before"])
    last = max(rows)

    def ratio(g: int, optimum: float | None = None) -> float:
        if g not in rows:
            return float("nan")
        r = rows[g]
        optimum = float(r["optimal_distance_per_step"]) if optimum is None else optimum
        if not optimum > 0:
            raise ValueError(f"{run} divides by a reference of {optimum} at generation {g}")
        return float(r["distance_per_step"]) / optimum

    agreeing = [int(r["cache_agrees"]) for g, r in rows.items() if g >= AGREE_FROM]
    # a miss is a stop of the continuous run where the cached chain walks on (a tumble the
    # cache did not see), a stop of the cached chain where the continuous run walks on, or,
    # both walking or both stopping, the distance rule
    def stops(r: dict[str, str]) -> tuple[bool, bool]:
        return (bool(int(float(r.get("greedy_tumbled", 0) or 0))),
                bool(int(float(r.get("cached_greedy_tumbled", 0) or 0))))

    missed = [stops(r) for g, r in rows.items() if g >= AGREE_FROM and not int(r["cache_agrees"])]
    unseen = sum(1 for continuous, cached in missed if continuous and not cached)
    cached_only = sum(1 for continuous, cached in missed if cached and not continuous)
    window = [g for g in rows if g > max(before if last > before else 0, last - 10)]
    out: dict[str, Any] = {
        "run": str(run), "preset": exp.get("preset", ""), "seed": config["seed"],
        "broken_legs": ",".join(map(str, exp.get("broken_legs", []))),
        "last_generation": last,
        "ratio_before": ratio(before), "ratio_after": ratio(before + 1), "ratio_last": ratio(last),
        "ratio_last_10": float(np.mean([ratio(g) for g in window])),
        "heading_before_deg": float(rows[before]["heading_deg"]) if before in rows
        else float("nan"),
        "heading_last_deg": float(rows[last]["heading_deg"]),
        "tumble_rate_last": float(rows[last]["tumble_rate"]),
        "agree_from_50": f"{sum(agreeing)} of {len(agreeing)}",
        "agree_fraction": sum(agreeing) / len(agreeing) if agreeing else float("nan"),
        "misses_unseen_stop": unseen,
        "misses_cached_stop": cached_only,
        "misses_distance": len(missed) - unseen - cached_only,
    }
    if references is not None:
        _check_measured_alike(run, config, references)
        broken = tuple(exp.get("broken_legs", []))
        missing = [b for b in ((), broken) if b not in references.distance]
        if missing:
            raise ValueError(f"--references has no body with legs "
                             f"{','.join(map(str, missing[0])) or 'none'} broken")

        def today(g: int) -> float:
            return ratio(g, references.distance[() if g <= before else broken])

        out.update(ratio_before_today=today(before), ratio_after_today=today(before + 1),
                   ratio_last_today=today(last),
                   ratio_last_10_today=float(np.mean([today(g) for g in window])))
    suffix = "_today" if references is not None else ""
    finished = last >= before + int(exp["generations_after"])
    out["target_met"] = bool(finished and out[f"ratio_before{suffix}"] >= TARGET_RATIO
                             and out[f"ratio_last{suffix}"] >= TARGET_RATIO
                             and abs(out["heading_before_deg"]) <= TARGET_HEADING_DEG
                             and abs(out["heading_last_deg"]) <= TARGET_HEADING_DEG)
    return out


def _cell(v: Any) -> str:
    return f"{v:.3f}" if isinstance(v, float) else str(v)


def markdown(rows: list[dict[str, Any]], *, cell: Callable[[Any], str] = _cell) -> str:
    """The rows (one key set, the first row's order) as a Markdown table."""
    keys = list(rows[0])
    lines = ["| " + " | ".join(keys) + " |", "| " + " | ".join("---" for _ in keys) + " |"]
    lines += ["| " + " | ".join(cell(r.get(k, "")) for k in keys) + " |" for r in rows]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    if args.out is not None and not args.out.parent.is_dir():
        fail(f"--out {args.out}: no directory {args.out.parent}", prog=PROG)
    try:
        references = None if args.references is None else read_references(args.references)
    except (OSError, ValueError) as err:
        fail(str(err), prog=PROG)
    rows = []
    for run in args.runs:
        try:
            rows.append(run_row(run, references))
        except (OSError, ValueError) as err:
            fail(str(err), prog=PROG)
        except (KeyError, TypeError) as err:
            fail(f"{run} is not a run of experiments.legged_leg_failure ({err!r})", prog=PROG)
    print(markdown(rows))
    if args.out is not None:
        write_csv(args.out, rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
