"""The leg-failure experiment over presets x seeds on every core, with a diagnosis and a table.

    python -m experiments.legged_sweep --presets selective --seeds 0-9 --out runs/sweep

Each (preset, seed) is a run of ``experiments.legged_leg_failure`` (minimal backend) in
``OUT/PRESET/seedN``: finished runs are skipped, unfinished ones resumed, ``--jobs`` at a
time. Then ``sweep.csv`` (one row a run) and ``sweep.md`` (per preset: the means with a
95 % bootstrap interval, the seeds that meet issue 13's bar with a Wilson interval) are
written from the runs' files alone, and ``sweep.png`` (the mean greedy ratio of each preset
over the generations, with its structure ceiling where diagnosed). They hold the runs of
every invocation into the same ``--out``: an earlier one's rows are kept (a run summarised
again replaces its row).

``--diagnose N`` adds, every N generations (and at the schedule's marks), the columns that
tell structure from learning:

* ``ceiling_ratio``: the best distance a step that any sequence of the generation's actions
  walks on the minimal model (``qdsega.tasks.legged.ceiling``), over the bound: what the GA
  gave the learning;
* ``family_copies`` / ``family_uses``: individuals carrying an action of the optimal gait
  family (``gait.balanced_gaits``), and that family's share of the learning's action uses.

``--plant K`` puts K copies of each action of the optimal gait (``gait.scripted_gait``) into
the first population: does learning find and keep what it is given?
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import numpy as np

from experiments import legged_leg_failure as legged
from experiments.reproduce import _seeds
from qdsega.cli import (
    OneLineParser,
    apply_overrides,
    bounded_int,
    fail,
    generations_after_int,
    generations_before_int,
    out_dir,
    trials_int,
)
from qdsega.io import csv_value, read_csv, read_json, write_csv
from qdsega.rundir import CONFIG, SUMMARY, RunDirError, check_writable, same_configuration
from qdsega.stats import bootstrap_interval, wilson_interval
from qdsega.tasks.legged.presets import PRESETS
from qdsega.tasks.legged.task import drive_balance, legs_2_and_8_drives

MAX_JOBS = 1024
#: issue 13's bar: the mean ratio over generations 91-100 and 191-200, and the drift
BAR_RATIO = 0.9
BAR_DRIFT = 0.1
WINDOW = 10  # generations 91-100 and 191-200
SCHEDULE = legged.LeggedExperimentConfig()  # the paper's 100 + 100 generations


def _presets(text: str) -> list[str]:
    names = [v for v in text.split(",") if v]
    unknown = [n for n in names if n not in PRESETS]
    if unknown or not names:
        raise argparse.ArgumentTypeError(f"unknown preset(s) {unknown}; known: "
                                         f"{', '.join(PRESETS)}")
    return names


def run_dir(out: Path, preset: str, seed: int) -> Path:
    return out / preset / f"seed{seed}"


def diagnosis_hook(every: int, marks: set[int]) -> Callable[..., dict[str, Any]]:
    """``Run.on_generation``: the structure ceiling and the optimal family's presence."""
    from qdsega.tasks.legged.ceiling import best_distance_per_step
    from qdsega.tasks.legged.gait import balanced_gaits

    families: dict[tuple[int, ...], set[bytes]] = {}

    def family(task) -> set[bytes]:
        if task.broken_legs not in families:
            rows = np.concatenate([t[3:] for _, t in balanced_gaits(task)]) - 1  # steady state
            reached = task.reach(rows)
            families[task.broken_legs] = {r.tobytes() for r in np.ascontiguousarray(reached)}
        return families[task.broken_legs]

    def hook(g: int, task, gen) -> dict[str, Any]:
        if g % every and g not in marks:
            return {"ceiling_ratio": "", "family_copies": "", "family_uses": ""}
        ceiling = best_distance_per_step(task, gen.subset, task.evaluation_steps)
        members = family(task)
        reached = np.ascontiguousarray(gen.subset.states[gen.subset.next_state])
        inside = np.array([r.tobytes() in members for r in reached])
        uses = gen.stats.uses
        return {"ceiling_ratio": ceiling / task.optimal_distance_per_step(),
                "family_copies": int(gen.subset.copies[inside].sum()),
                "family_uses": float(uses[inside].sum() / max(uses.sum(), 1))}

    return hook


def planted_genes(k: int) -> np.ndarray:
    """``(3 k, 12)`` genes: k copies of each action of the intact body's optimal gait."""
    from qdsega.tasks.legged.config import LeggedConfig
    from qdsega.tasks.legged.gait import scripted_gait
    from qdsega.tasks.legged.task import LeggedTask

    task = LeggedTask.minimal(LeggedConfig(), (), evaluation_steps=30)
    cycle = np.unique(scripted_gait(task)[3:6] - 1, axis=0)
    return np.repeat(cycle, k, axis=0)


def _run(job: tuple) -> Path:
    """One run: skipped when finished, resumed when not; either way refused (ValueError)
    when the directory holds a run of other settings."""
    preset, seed, path, diagnose, plant, trials, overrides, schedule = job
    preset = apply_overrides(PRESETS, preset, overrides)
    cfg = legged.LeggedExperimentConfig(seed=seed, preset=preset, trials=trials,
                                        generations_before=schedule[0],
                                        generations_after=schedule[1])
    run = legged.build_run(cfg, path)
    run.record["sweep"] = {"diagnose_every": diagnose, "plant_copies": plant}
    if diagnose:
        marks = {cfg.generations_before, cfg.generations_before + 1, cfg.n_generations}
        run.on_generation = diagnosis_hook(diagnose, marks)
    if plant:
        run.planted = planted_genes(plant)
    if (path / SUMMARY).exists():  # finished: kept, if it is a run of these settings
        if not same_configuration(read_json(path / CONFIG), run.record,
                                  speed_only=run.speed_only, added=run.added_later):
            raise ValueError(f"{path} holds a finished run of other settings; choose another "
                             "--out")
        return path
    run.run(resume=(path / CONFIG).exists(), quiet=True,
            finish=lambda: legged.make_figures(path, cfg))
    return path


def _window_ratio(rows: list[dict], first: int, last: int) -> float:
    sel = [r for r in rows if first <= int(r["generation"]) <= last]
    return float(np.mean([float(r["distance_per_step"]) / float(r["optimal_distance_per_step"])
                          for r in sel]))


def summarise_run(path: Path, preset: str, seed: int, *, policy: bool = True,
                  window: int = WINDOW) -> dict[str, Any]:
    """The row of one run: the issue's windows (``window`` generations), generation 101
    and 200, drift, diagnosis; with ``policy``, what the minimal model's optimal policy
    makes of its last action set."""
    rows = read_csv(path / "metrics.csv")
    by_gen = {int(r["generation"]): r for r in rows}
    last = max(by_gen)
    config = read_json(path / CONFIG)
    before = int(config["experiment_config"]["generations_before"])
    end = by_gen[last]
    forward = float(end["distance_per_step"])
    # drift of a trial that did not move forward is undefined: NaN, and the bar is not met
    drift = abs(float(end["lateral_per_step"])) / forward if forward > 0 else float("nan")
    w = min(window, before)
    ratio_before = _window_ratio(rows, before - w + 1, before)
    out: dict[str, Any] = {"preset": preset, "seed": seed,
                           f"ratio_{before - w + 1}_{before}": ratio_before}
    if last > before:  # the broken body's columns
        w = min(window, last - before)
        ratio_after = _window_ratio(rows, last - w + 1, last)
        out.update({f"ratio_{before + 1}": _window_ratio(rows, before + 1, before + 1),
                    f"ratio_{last - w + 1}_{last}": ratio_after})
    else:
        ratio_after = ratio_before
    out.update({f"drift_{last}": drift,
                "meets_bar": int(bool(ratio_before >= BAR_RATIO and ratio_after >= BAR_RATIO
                                      and drift <= BAR_DRIFT))})
    if last > before:  # legs 2 and 8 at the end: do they leave the cycle (paper Fig. 15)?
        episode = read_json(path / "episodes" / f"gen{last:03d}.json")
        leg2, leg8, others = legs_2_and_8_drives(episode["leg_states"], episode["broken_legs"])
        out.update({"drives_leg2": leg2, "drives_leg8": leg8, "drives_others_mean": others})
        # why it turns, if it does: drivers a step on each side, and the steps that drive
        left, right, driving = drive_balance(episode["leg_states"])
        out.update({f"heading_{last}": float(end["heading_deg"]), "drivers_left": left,
                    "drivers_right": right, "steps_driving": driving})
        # the path walked a step (the learner's track, turns included) over the optimum's
        # distance a step: above the ratio where the gait turns, above 1 where it is faster
        # than the (straight) optimum along its own path
        track = np.asarray(episode["episode"]["env"], dtype=float)
        path_per_step = float(np.hypot(*np.diff(track[:, :2], axis=0).T).mean())
        optimum = float(end["optimal_distance_per_step"])
        out["path_ratio"] = path_per_step / optimum
        # what the learner is paid for this gait against walking straight at the optimum:
        # the discounted return of (17) over the trial, both from the start (issue 12)
        out["return_ratio"] = _return_ratio(config, track, optimum)
    if policy and last > before:  # what the reward asks of the last action set (ceiling.py)
        out[f"policy_{last}"], out[f"policy_drift_{last}"] = optimal_policy_columns(path)
    if "ceiling_ratio" in end:
        for g in sorted({before, last}):
            value = by_gen[g]["ceiling_ratio"]
            out[f"ceiling_{g}"] = float(value) if value != "" else float("nan")
            out[f"family_copies_{g}"] = by_gen[g]["family_copies"]
    return out


def _legged_config(config: dict):
    """The run's ``LeggedConfig`` from its ``config.json`` (which holds tuples as lists)."""
    from qdsega.config import from_record
    from qdsega.tasks.legged.config import LeggedConfig

    return from_record(LeggedConfig, config["legged"])


def _return_ratio(config: dict, track: np.ndarray, optimum: float) -> float:
    """The discounted return of (17) along ``track`` (the run's reward and gamma) over that
    of a straight walk toward the light at ``optimum`` metres a step, as many steps."""
    from qdsega.tasks.legged.task import discounted_return, legged_params

    params = legged_params(_legged_config(config))
    gamma = float(config["qdsega"]["gamma"])
    straight = np.zeros((len(track), np.shape(track)[1]))  # heading 0: no turn either
    straight[:, 0] = optimum * np.arange(len(track))
    return (discounted_return(track, params, gamma)
            / discounted_return(straight, params, gamma))


def optimal_policy_columns(path: Path) -> tuple[float, float]:
    """``(ratio, drift)`` of the trial a learner that knew its heading exactly would walk
    with the run's last action set (``ceiling.optimal_policy_trial``: the optimum of the
    discounted return of (17) under the run's reward and gamma); NaN where the run kept no
    Q-table (its checkpoint then holds no action set: ``keep_q`` off, as in ``paper``) or
    the model's moments are not whole units (e.g. the calibrated model)."""
    from qdsega.subset import build_closed_subset
    from qdsega.tasks.legged.ceiling import optimal_policy_trial
    from qdsega.tasks.legged.task import LeggedTask

    unknown = float("nan"), float("nan")
    config = read_json(path / CONFIG)
    if config["experiment_config"]["minimal_model"] != "svinin":
        return unknown
    steps = int(config["qdsega"]["max_steps_per_trial"])
    task = LeggedTask.minimal(_legged_config(config),
                              tuple(config["experiment_config"]["broken_legs"]),
                              evaluation_steps=steps)
    with np.load(path / "checkpoint.npz") as saved:
        if "mem_actions" not in saved.files:
            return unknown
        actions = saved["mem_actions"]  # the last generation's action set
    subset = build_closed_subset(actions, task.initial_state, task.reach)
    try:
        per_step, drift = optimal_policy_trial(task, subset, steps,
                                               gamma=float(config["qdsega"]["gamma"]))
    except ValueError:  # moments not whole units
        return unknown
    return per_step / task.optimal_distance_per_step(), drift


def _earlier_rows(out: Path, now: set[tuple[str, int]]) -> list[dict[str, Any]]:
    """The rows of ``sweep.csv`` that an earlier invocation wrote for runs not summarised
    now and still finished in ``out``, as written (``csv_value``)."""
    path = out / "sweep.csv"
    if not path.exists():
        return []
    kept = []
    for row in read_csv(path):
        preset, seed = row["preset"], int(row["seed"])
        if (preset, seed) in now or not (run_dir(out, preset, seed) / SUMMARY).exists():
            continue
        kept.append({k: csv_value(v) if k != "preset" else v for k, v in row.items()})
    return kept


def summarise(out: Path, presets: list[str], seeds: list[int]) -> str:
    """Write ``sweep.csv``, ``sweep.md`` and ``sweep.png`` of these runs and of those an
    earlier invocation summarised in ``out`` (their rows kept from its ``sweep.csv``, so
    that a second sweep into one ``--out`` adds to the first's files instead of replacing
    them); returns the markdown."""
    rows = [summarise_run(run_dir(out, p, s), p, s) for p in presets for s in seeds]
    rows = _earlier_rows(out, {(p, s) for p in presets for s in seeds}) + rows
    presets = list(dict.fromkeys(r["preset"] for r in rows))
    keys = list(dict.fromkeys(k for r in rows for k in r))  # diagnosed or not: every column
    rows = [{k: r.get(k, float("nan")) for k in keys} for r in rows]
    write_csv(out / "sweep.csv", rows)
    value_keys = [k for k in keys if k not in ("preset", "seed", "meets_bar")
                  and not k.startswith(("family", "drives"))]
    head = ["preset", "seeds", *[f"{k} (95 % CI)" for k in value_keys],
            f"meets bar (>= {BAR_RATIO}, drift <= {BAR_DRIFT})"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for preset in presets:
        sel = [r for r in rows if r["preset"] == preset]
        cells = [preset, f"{len(sel)}"]
        for k in value_keys:
            v = np.array([r.get(k, np.nan) for r in sel], dtype=float)
            v = v[np.isfinite(v)]
            lo, hi = bootstrap_interval(v)
            cells.append(f"{v.mean():.3f} ({lo:.3f}-{hi:.3f})" if v.size else "-")
        k = sum(r["meets_bar"] for r in sel)
        lo, hi = wilson_interval(k, len(sel))
        cells.append(f"{k}/{len(sel)} ({lo:.2f}-{hi:.2f})")
        lines.append("| " + " | ".join(cells) + " |")
    text = "\n".join(lines) + "\n"
    (out / "sweep.md").write_text(text)
    from qdsega import plots

    runs = {p: [read_csv(run_dir(out, p, r["seed"]) / "metrics.csv") for r in rows
                if r["preset"] == p] for p in presets}
    before = int(read_json(run_dir(out, rows[0]["preset"], rows[0]["seed"]) / CONFIG)
                 ["experiment_config"]["generations_before"])
    plots.plot_sweep(runs, out / "sweep.png", change_after=before)
    return text


def parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="python -m experiments.legged_sweep",
                      description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=out_dir, required=True)
    p.add_argument("--presets", type=_presets, default=["selective"],
                   help=f"comma-separated, of {', '.join(PRESETS)} (default selective)")
    p.add_argument("--seeds", type=_seeds, default=list(range(10)),
                   help="e.g. 0-9 (default) or 0,2,5")
    p.add_argument("--generations-before", type=generations_before_int,
                   default=SCHEDULE.generations_before,
                   help=f"intact generations (default {SCHEDULE.generations_before})")
    p.add_argument("--generations-after", type=generations_after_int,
                   default=SCHEDULE.generations_after,
                   help=f"generations with legs 1, 3 broken (default "
                        f"{SCHEDULE.generations_after})")
    p.add_argument("--trials", type=trials_int, default=None,
                   help="trials per generation (default: the preset's)")
    p.add_argument("--diagnose", type=bounded_int(0, 100_000), default=0, metavar="N",
                   help="structure ceiling and optimal family every N generations (0: off)")
    p.add_argument("--plant", type=bounded_int(0, 66), default=0, metavar="K",
                   help="K copies of each action of the optimal gait in the first "
                        "population (0: none)")
    p.add_argument("--override", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                   help="change one field of every preset (repeatable), e.g. ga.elite=20, "
                        "as the experiment's --override does; needs --tag")
    p.add_argument("--tag", default="", help="the name of the overridden presets: runs go "
                   "to OUT/PRESET-TAG")
    p.add_argument("--table", default="", metavar="NAMES",
                   help="run nothing: tabulate the finished runs OUT/NAME/seedN of these "
                        "comma-separated names (e.g. elitist,elitist-no-ga)")
    p.add_argument("--jobs", type=bounded_int(1, MAX_JOBS), default=os.cpu_count() or 1,
                   help="runs in parallel (default: the CPUs)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    prog = parser().prog
    try:
        check_writable(args.out)
    except RunDirError as err:
        fail(str(err), prog=prog)
    if args.table:
        names = [n for n in args.table.split(",") if n]
        missing = [str(run_dir(args.out, n, s)) for n in names for s in args.seeds
                   if not (run_dir(args.out, n, s) / SUMMARY).exists()]
        if missing:
            fail(f"not finished: {missing[0]} (and {len(missing) - 1} more)", prog=prog)
        print(summarise(args.out, names, args.seeds))
        return 0
    if bool(args.override) != bool(args.tag):
        fail("--override and --tag go together", prog=prog)
    try:
        for preset in args.presets:
            apply_overrides(PRESETS, preset, args.override)
    except ValueError as err:
        fail(str(err), prog=prog)
    args.out.mkdir(parents=True, exist_ok=True)
    names = [f"{p}-{args.tag}" if args.tag else p for p in args.presets]
    schedule = (args.generations_before, args.generations_after)
    jobs = [(p, s, run_dir(args.out, name, s), args.diagnose, args.plant, args.trials,
             args.override, schedule)
            for p, name in zip(args.presets, names, strict=True) for s in args.seeds]
    done = 0
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        futures = {pool.submit(_run, job): job for job in jobs}
        for f in as_completed(futures):
            try:
                f.result()
            except (ValueError, RunDirError) as err:  # a run that cannot go on: say which
                pool.shutdown(wait=True, cancel_futures=True)  # and start no other
                preset, seed = futures[f][:2]
                fail(f"{preset} seed {seed}: {err} (the finished runs are kept)", prog=prog)
            done += 1
            preset, seed = futures[f][:2]
            print(f"runs: {done}/{len(jobs)} done ({preset} seed {seed}), "
                  f"{min(args.jobs, len(jobs) - done)} running, "
                  f"{max(len(jobs) - done - args.jobs, 0)} waiting", file=sys.stderr,
                  flush=True)
    print(summarise(args.out, names, args.seeds))
    return 0


if __name__ == "__main__":
    sys.exit(main())
