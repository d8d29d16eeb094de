"""The legged robot's physics reference for any body: the table of measured optima.

    python -m experiments.legged_references --out runs/references
    python -m experiments.legged_references --bodies none 1,3 --return-optimum --out DIR

Measures each body's reference gait in MuJoCo (``reference.reference_gait``: the minimal
family, the search and the climb over periodic gaits; what every physics run divides its
distance by) and writes, in ``--out``, ``references.csv`` (one row a body) and
``references.json`` (the rows and everything each measurement recorded, with the
preset's physics section and the package versions). With ``--return-optimum`` the climb
is run once more with reward (17)'s return over a trial (discount ``--gamma``) as its
objective, from the reference and the intact optimum, and its gait's return, distance
and heading stand beside the reference's: whether the reward's optimum is straight.
A body takes about a minute; each is printed when done. Nothing is written until every
body is measured, and an ``--out`` that holds a table already is refused.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from qdsega.cli import (
    OneLineParser,
    add_override_argument,
    apply_overrides,
    ascii_float,
    fail,
    out_dir,
    versions,
)
from qdsega.io import write_csv, write_json

PROG = "python -m experiments.legged_references"
#: the bodies of issue 12 (``none`` is the intact body)
DEFAULT_BODIES = ("none", "1,3", "2", "5,6,9", "1,4", "7,8,12")


def parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog=PROG,
                      description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=out_dir, required=True, help="output directory")
    p.add_argument("--bodies", nargs="+", default=list(DEFAULT_BODIES), metavar="LEGS",
                   help="broken legs of each body, e.g. 1,3; none for the intact body "
                        f"(default: {' '.join(DEFAULT_BODIES)})")
    p.add_argument("--preset", default="paper", help="the preset whose physics section and "
                   "trial length are used (default paper; every preset has the same physics)")
    add_override_argument(p)
    p.add_argument("--return-optimum", action="store_true",
                   help="also climb for reward (17)'s return and report its gait beside")
    p.add_argument("--gamma", type=ascii_float, default=None,
                   help="the return's discount (default the preset's, 0.9)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    return p


def _body(text: str) -> tuple[int, ...]:
    from qdsega.tasks.legged.config import parse_legs

    return () if text.strip().lower() == "none" else parse_legs(text)


def return_optimum(physics: Any, gamma: float) -> dict[str, Any]:
    """The climb (``search.climb_reference``, the reference's settings) with reward (17)'s
    discounted return over the trial as its objective (a gait that falls: its return less
    ``FALL_COST_M`` x 100 a step it did not walk), from the body's reference gait and the
    intact optimum with the broken legs held."""
    from qdsega.tasks.legged.reference import intact_optimum
    from qdsega.tasks.legged.search import FALL_COST_M, climb_reference, unwalked_steps
    from qdsega.tasks.legged.task import discounted_return, legged_params

    params = legged_params(physics.legged)

    def score(poses: np.ndarray, stopped_at: int | None, n: int) -> float:
        return discounted_return(poses, params, gamma) - \
            100.0 * FALL_COST_M * unwalked_steps(stopped_at, n)

    intact = intact_optimum(physics)
    cfg = physics.config
    reference = physics.reference()["targets"]
    starts = [reference] if np.array_equal(reference, intact) else [reference, intact]
    return climb_reference(physics, starts,
                           max_iterations=cfg.reference_climb_iterations,
                           n_continuous=cfg.reference_climb_continuous, score=score)


def measure(body: tuple[int, ...], preset: Any, *, gamma: float | None
            ) -> tuple[dict[str, Any], dict[str, Any]]:
    """One body's row of ``references.csv`` and its full record."""
    from qdsega.tasks.legged.physics import LeggedPhysics
    from qdsega.tasks.legged.task import discounted_return, legged_params

    n = preset.qdsega.max_steps_per_trial
    physics = LeggedPhysics(preset.legged, body, preset.physics, evaluation_steps=n)
    start = time.perf_counter()
    ref = physics.reference()
    # nothing simulated: an earlier process measured it on this machine (reference_store)
    read_back = physics.simulator.batch.mj_steps == 0
    bound = ref["minimal_distance_per_step"]
    row: dict[str, Any] = {
        "broken_legs": ",".join(map(str, body)) or "none", "read_back": int(read_back),
        "distance_per_step": ref["distance_per_step"], "minimal_bound": bound,
        "ratio_to_minimal_bound": ref["distance_per_step"] / bound, "source": ref["source"],
        "heading_deg": ref["heading_deg"], "lateral_per_step": ref["lateral_per_step"],
        "search_distance_per_step": ref["search"].get("distance_per_step", float("nan")),
        "climb_moves": ref["climb"]["moves"], "climb_from": (
            ref["climb"]["start_names"][ref["climb"]["from_start"]]
            if "from_start" in ref["climb"] else ""),
        "family_fallen": f"{ref['family_fallen']} of {ref['family_size']}",
    }
    record = {k: v for k, v in ref.items() if k not in ("targets", "poses")}
    if gamma is not None:
        params = legged_params(physics.legged)
        best = return_optimum(physics, gamma)
        row["reference_return"] = discounted_return(ref["poses"], params, gamma)
        found = best["targets"] is not None
        row.update({
            "return_optimum_return": best["score"] if found else float("nan"),
            "return_optimum_distance_per_step": best["distance_per_step"] if found
            else float("nan"),
            "return_optimum_heading_deg": best["heading_deg"] if found else float("nan")})
        record["return_optimum"] = {k: v for k, v in best.items()
                                    if k not in ("targets", "poses")}
    row["wall_s"] = round(time.perf_counter() - start, 1)
    return row, record


def main(argv: list[str] | None = None) -> int:
    from qdsega.tasks.legged.presets import PRESETS

    args = parser().parse_args(argv)
    presets = dict(PRESETS)
    try:
        bodies = [_body(b) for b in args.bodies]
        name = apply_overrides(presets, args.preset, args.override)
    except ValueError as err:
        fail(str(err), prog=PROG)
    if len(set(bodies)) != len(bodies):
        fail("a body is named twice in --bodies", prog=PROG)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        fail(f"--out {out} is a file, not a directory", prog=PROG)
    if any((out / name).exists() for name in ("references.json", "references.csv")):
        fail(f"--out {out} holds a table of references already; choose a new --out",
             prog=PROG)
    if args.gamma is not None and not args.return_optimum:
        fail("--gamma is the discount of --return-optimum's return: give both", prog=PROG)
    preset = presets[name]
    gamma = (preset.qdsega.gamma if args.gamma is None else args.gamma) \
        if args.return_optimum else None
    if gamma is not None and not 0.0 < gamma <= 1.0:
        fail(f"--gamma must be in (0, 1], got {gamma}",
             prog=PROG)
    rows, records = [], []
    for k, body in enumerate(bodies, start=1):
        try:
            row, record = measure(body, preset, gamma=gamma)
        except ValueError as err:  # a body that cannot stand: said in a line, nothing written
            fail(str(err), prog=PROG)
        rows.append(row)
        records.append({"broken_legs": list(body), **record})
        if not args.quiet:
            extra = "" if gamma is None else (
                f"; the return's optimum {row['return_optimum_distance_per_step']:.4f} m a "
                f"step, {row['return_optimum_heading_deg']:+.1f} deg")
            print(f"[{k}/{len(bodies)}] legs {row['broken_legs']} broken: "
                  f"{row['distance_per_step']:.4f} m a step ({row['source']}, "
                  f"{row['heading_deg']:+.1f} deg), minimal bound {row['minimal_bound']:.3f}"
                  f"{extra}; {row['wall_s']:.0f} s", file=sys.stderr, flush=True)
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "references.csv", rows)
    write_json(out / "references.json", {
        "preset": name, "trial_steps": preset.qdsega.max_steps_per_trial, "gamma": gamma,
        "physics": dataclasses.asdict(preset.physics), "versions": versions(),
        "rows": rows, "bodies": records})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
