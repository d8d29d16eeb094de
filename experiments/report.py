"""The report of a sweep, written from its runs' files alone (nothing is rerun).

    python -m experiments.report --out runs/reproduce

Reads ``OUT/sweep.json`` (written by ``experiments.reproduce``: the runs and their
commands) and each run's ``config.json``, ``metrics.csv``, ``summary.json`` and episodes,
and writes ``OUT/report.md`` with its figures ``OUT/report-*.png``:

* the paper's claims, one row a claim, one column a backend x preset: in how many of the
  finished seeds each holds, with a 95 % Wilson interval; means with a 95 % bootstrap
  interval (how each claim is read as a test of one run: ``ClaimReading``);
* the per-seed tables of both robots;
* Fig. 11 (the arm's gains) and the legged robot's distance over the generations, the
  backends side by side; Fig. 10, 14 and 15 of one seed per backend (the runs' own);
* the physics-vs-minimal summary of ``experiments.compare_models`` where its outputs are
  in ``OUT/compare/arm`` or ``OUT/compare/legged``;
* versions, seeds, the command and the wall time of every run.

Unfinished runs are listed and left out of the claims.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np

from experiments.claims import (  # noqa: F401 - arm_row, legged_row, again_at: its API
    MEANS,
    READING,
    ClaimReading,
    again_at,
    arm_row,
    claims,
    legged_row,
)
from qdsega.cli import OneLineParser, fail, out_dir
from qdsega.io import read_csv, read_json
from qdsega.rundir import CONFIG, METRICS, SUMMARY
from qdsega.stats import bootstrap_interval, wilson_interval

REPORT = "report.md"
SWEEP = "sweep.json"


# -- the sweep's runs ----------------------------------------------------------------------

PLAN_KEYS = {"path": str, "experiment": str, "backend": str, "preset": str, "seed": int,
             "case": str, "command": str}


def read_plan(out: Path) -> list[dict]:
    """The runs of ``OUT/sweep.json``; ValueError (one line) if it is not a sweep's."""
    path = out / SWEEP
    try:
        runs = read_json(path)["runs"]
        if not isinstance(runs, list) or not all(
                isinstance(r, dict) and all(isinstance(r.get(k), t) for k, t in
                                            PLAN_KEYS.items()) for r in runs):
            raise ValueError("not a list of runs with " + ", ".join(PLAN_KEYS))
    except FileNotFoundError:
        raise ValueError(f"{path} is missing: --out must be the directory of a sweep "
                         "(python -m experiments.reproduce)") from None
    except Exception as err:  # noqa: BLE001 - whatever is wrong, the file is unusable
        raise ValueError(f"{path} is damaged ({type(err).__name__}: {err}); move it away "
                         "to start a new sweep there") from None
    return runs


def load(out: Path) -> tuple[list[dict], dict[tuple, list[dict]], list[str]]:
    """The sweep's runs (``sweep.json``), the rows of the finished ones per (robot,
    backend, preset) with their seed, and the paths of the unfinished."""
    runs = read_plan(out)
    groups: dict[tuple, list[dict]] = {}
    unfinished = []
    for run in runs:
        path = out / run["path"]
        if not (path / SUMMARY).exists():
            unfinished.append(run["path"])
            continue
        if run["experiment"] == "arm" and run["case"] == "orbit":
            if not (out / run["path"].replace("/orbit/", "/goal/") / SUMMARY).exists():
                unfinished.append(f"{run['path']} (its goal run is unfinished)")
            continue  # with its goal run
        if run["experiment"] == "arm":
            orbit = out / run["path"].replace("/goal/", "/orbit/")
            row = arm_row(path, orbit)
        else:
            row = legged_row(path)
        groups.setdefault((run["experiment"], run["backend"], run["preset"]), []).append(
            {"seed": run["seed"], **row})
    return runs, groups, unfinished


def _columns(groups: dict[tuple, list[dict]]) -> list[tuple[str, str]]:
    return sorted({(b, p) for (_, b, p) in groups}, key=lambda c: (c[1], c[0]))


def _count_cell(rows: list[dict], key: str) -> str:
    decided = [r[key] for r in rows if r[key] is not None]
    if not decided:
        return "-"
    k, n = sum(bool(v) for v in decided), len(decided)
    lo, hi = wilson_interval(k, n)
    return f"{k}/{n} ({lo:.2f} to {hi:.2f})"


def _mean_cell(rows: list[dict], key: str, where: Callable[[dict], bool]) -> str:
    values = np.array([float(r[key]) for r in rows if where(r)], dtype=float)
    if not values.size:
        return "-"
    lo, hi = bootstrap_interval(values)
    interval = f" ({lo:.3g} to {hi:.3g})" if math.isfinite(lo) else ""
    return f"{values.mean():.3g}{interval}, n={values.size}"


def claims_markdown(out: Path, reading: ClaimReading = READING) -> str:
    """The claims table: one row a claim, one column a backend x preset."""
    _, groups, _ = load(out)
    columns = _columns(groups)
    head = ["robot", "the paper's claim", *[f"{b}, {p}" for b, p in columns]]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for robot in ("arm", "legged"):
        if not any(key[0] == robot for key in groups):
            continue
        for claim in (c for c in claims(reading) if c.robot == robot):
            cells = [_count_cell(groups.get((robot, b, p), []), claim.key) for b, p in columns]
            lines.append(f"| {robot} | {claim.text} | " + " | ".join(cells) + " |")
        for _, label, key, where in (m for m in MEANS if m[0] == robot):
            cells = [_mean_cell(groups.get((robot, b, p), []), key, where) for b, p in columns]
            lines.append(f"| {robot} | mean {label} (95 % bootstrap) | " + " | ".join(cells)
                         + " |")
    return "\n".join(lines) + "\n"


def _table(rows: list[dict], keys: list[str]) -> list[str]:
    def cell(v: Any) -> str:
        if isinstance(v, bool) or v is None:
            return {True: "yes", False: "no", None: "-"}[v]
        return f"{v:.3f}" if isinstance(v, float) else str(v)

    lines = ["| " + " | ".join(keys) + " |", "|" + " --- |" * len(keys)]
    lines += ["| " + " | ".join(cell(r[k]) for k in keys) + " |" for r in rows]
    return lines


# -- figures -------------------------------------------------------------------------------

def _figures(out: Path, runs: list[dict], groups: dict[tuple, list[dict]]) -> list[str]:
    """Fig. 11 and the legged distance per preset, the backends side by side; returns the
    markdown that shows them and the runs' own Fig. 10, 14, 15 of their first seed."""
    import matplotlib.pyplot as plt

    from qdsega import plots

    lines: list[str] = []
    finished = {r["path"]: r for r in runs if (out / r["path"] / SUMMARY).exists()}
    for robot in ("arm", "legged"):
        presets = sorted({p for (e, _, p) in groups if e == robot})
        for preset in presets:
            backends = sorted({b for (e, b, p) in groups if e == robot and p == preset})
            cases = ("goal", "orbit") if robot == "arm" else ("",)
            fig, axes = plt.subplots(len(cases), len(backends), squeeze=False,
                                     figsize=(6.5 * len(backends), 4.2 * len(cases)))
            for j, backend in enumerate(backends):
                for i, case in enumerate(cases):
                    sel = [r for r in finished.values() if r["experiment"] == robot
                           and r["backend"] == backend and r["preset"] == preset
                           and r["case"] == case]
                    metrics = {f"seed {r['seed']}": read_csv(out / r["path"] / METRICS)
                               for r in sorted(sel, key=lambda r: r["seed"])}
                    if not metrics:
                        continue
                    before = int(read_json(out / sel[0]["path"] / CONFIG)
                                 ["experiment_config"]["generations_before"])
                    ax = axes[i][j]
                    if robot == "arm":
                        plots.plot_gain(metrics, change_after=before, path=None, ax=ax,
                                        mean=True, title=f"{backend}: {case} change")
                    else:
                        plots.plot_distance(metrics, change_after=before, path=None, ax=ax,
                                            mean=True, title=f"{backend}")
            name = f"report-{robot}-{'gain' if robot == 'arm' else 'distance'}-{preset}.png"
            what = ("Fig. 11, the gain per generation" if robot == "arm"
                    else "the greedy distance per step")
            fig.suptitle(f"{robot}, preset {preset}: {what}")
            fig.tight_layout()
            fig.savefig(out / name, dpi=100)
            plt.close(fig)
            lines += [f"![{robot} {preset}]({name})", ""]
            for backend in backends:
                sel = sorted((r for r in finished.values() if r["experiment"] == robot
                              and r["backend"] == backend and r["preset"] == preset
                              and r["case"] in ("goal", "")), key=lambda r: r["seed"])
                if not sel:
                    continue
                figures = out / sel[0]["path"] / "figures"
                own = (["behaviour.png"] if robot == "arm" else ["tracks.png", "pattern.png"])
                shown = [f"![{n}]({sel[0]['path']}/figures/{n})" for n in own
                         if (figures / n).exists()]
                if shown:
                    label = "Fig. 10" if robot == "arm" else "Fig. 14 and 15"
                    lines += [f"{label}, {backend}, {preset}, seed {sel[0]['seed']}:", "",
                              *shown, ""]
    return lines


def _compare(out: Path) -> list[str]:
    """The physics-vs-minimal summary of ``experiments.compare_models`` runs in OUT/compare."""
    lines: list[str] = []
    for robot in ("arm", "legged"):
        path = out / "compare" / robot / SUMMARY
        if not path.exists():
            continue
        summary = read_json(path)
        lines += [f"### {robot} ({summary.get('transitions', '?')} transitions)", ""]
        calibration = summary.get("calibration", {})
        before, after = calibration.get("held_out_before"), calibration.get("held_out_after")
        if isinstance(before, dict) and isinstance(after, dict):
            lines += ["| held-out error | minimal model | calibrated |", "| --- | --- | --- |"]
            for name, value in before.items():
                if isinstance(value, dict) and "mean" in value and name in after:
                    lines.append(f"| {name} (mean) | {value['mean']:.4g} | "
                                 f"{after[name]['mean']:.4g} |")
            lines.append("")
        transfer = summary.get("transfer") or []
        if transfer:
            lines += _transfer_table(transfer)
            lines.append("")
    return lines


def _transfer_table(transfer: list[dict]) -> list[str]:
    """``compare_models``' transfer rows as a table. Rows of single runs (a ``run`` key and
    one measured value last, as the arm's) are pivoted to one column per run."""
    keys = list(dict.fromkeys(k for row in transfer for k in row))
    if "run" not in keys:
        return _table([{k: row.get(k, "") for k in keys} for row in transfer], keys)
    value = keys[-1]
    ids = [k for k in keys if k not in ("run", value)]
    runs = sorted({str(row["run"]) for row in transfer})
    pivot: dict[tuple, dict] = {}
    for row in transfer:
        cells = pivot.setdefault(tuple(row.get(k, "") for k in ids),
                                 dict(zip(ids, (row.get(k, "") for k in ids), strict=True)))
        cells[str(row["run"])] = row[value]
    rows = [{**cells, **{r: cells.get(r, "-") for r in runs}} for cells in pivot.values()]
    return [f"{value}, one column per run:", "", *_table(rows, [*ids, *runs])]


# -- the report ----------------------------------------------------------------------------

ARM_KEYS = ["seed", "gain_before", "goal_gain_after", "orbit_gain_after", "goal_gain_end",
            "orbit_gain_end", "again_at", "learned", "orbit_stays_positive",
            "goal_turns_negative", "goal_positive_again"]
LEGGED_KEYS = ["seed", "ratio_before", "ratio_first_after", "ratio_after", "drift",
               "heading_end", "path_ratio", "return_ratio", "drivers_left", "drivers_right",
               "steps_driving", "greedy_tumbled", "drives_leg2", "drives_leg8",
               "drives_others_mean"]


def write_report(out: Path, reading: ClaimReading = READING) -> Path:
    """Write ``OUT/report.md`` and its figures from the runs' files; returns its path."""
    runs, groups, left_out = load(out)
    finished = [r for r in runs if (out / r["path"] / SUMMARY).exists()]
    lines = ["# QDSEGA reproduction: report", "",
             f"{len(finished)} of {len(runs)} runs finished"
             + (f"; left out of the claims: {', '.join(left_out)}" if left_out else "")
             + ". Written from the runs' files by `python -m experiments.report --out "
               "OUT`, OUT the directory of this report (the commands below make each run "
               "by hand).", "",
             "## The paper's claims", "",
             "Seeds in which each claim holds, of the finished seeds where it is decided, "
             "with a 95 % Wilson interval; means with a 95 % bootstrap interval. How the "
             "words are read (`ClaimReading`): "
             + "; ".join(f"{f.name} = {getattr(reading, f.name)}" for f in fields(reading))
             + ".", "", claims_markdown(out, reading), "## Per seed", ""]
    for (robot, backend, preset), rows in sorted(groups.items()):
        rows = sorted(rows, key=lambda r: r["seed"])
        lines += [f"### {robot}, {backend}, {preset}", "",
                  *_table(rows, ARM_KEYS if robot == "arm" else LEGGED_KEYS), ""]
    lines += ["## Figures", "", *_figures(out, runs, groups)]
    compare = _compare(out)
    if compare:
        lines += ["## Physics against the minimal model (`experiments.compare_models`)", "",
                  *compare]
    lines += ["## Provenance", ""]
    version_sets = {}
    for r in finished:
        versions = read_json(out / r["path"] / CONFIG).get("versions", {})
        version_sets.setdefault(tuple(sorted(versions.items())), []).append(r["path"])
    for versions, paths in version_sets.items():
        lines.append(f"- versions ({len(paths)} runs): "
                     + ", ".join(f"{k} {v}" for k, v in versions))
    seeds = sorted({r["seed"] for r in runs})
    lines += [f"- seeds: {', '.join(map(str, seeds))}", "",
              "| run | wall s | peak RSS MB | command |", "| --- | --- | --- | --- |"]
    for r in runs:
        summary = (read_json(out / r["path"] / SUMMARY)
                   if (out / r["path"] / SUMMARY).exists() else {})
        lines.append(f"| {r['path']} | {summary.get('wall_s', 'unfinished')} | "
                     f"{summary.get('peak_rss_mb', '-')} | `{r['command']}` |")
    path = out / REPORT
    tmp = path.with_suffix(".md.tmp")
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(path)
    return path


def parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="python -m experiments.report",
                      description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=out_dir, required=True,
                   help="the sweep's directory (holds sweep.json)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        read_plan(args.out)
    except ValueError as err:
        fail(str(err), prog=parser().prog)
    try:
        path = write_report(args.out)
    except Exception as err:  # noqa: BLE001 - a damaged run: say which error, in one line
        fail(f"cannot write the report of {args.out}: {type(err).__name__}: {err}",
             prog=parser().prog)
    print(claims_markdown(args.out))
    print(f"report: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
