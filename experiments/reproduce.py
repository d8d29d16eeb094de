"""Reproduce the paper's experiments at paper scale: several seeds, two presets, figures.

    python -m experiments.reproduce --out runs/reproduce

Runs the arm experiment (both cases) and the leg-failure experiment for every seed and
preset (by default ``paper`` and ``selective``; each run in its own directory, resumed if
unfinished, skipped if finished), then
draws Fig. 11 (the gain of every seed and their mean, per case and preset) and the legged
robot's distance per step, and writes ``arm_summary.*`` (the gain at the generations the
paper discusses) and ``legged_summary.*`` (distance / optimum at generations 100, 101,
200, drift, tumbling, and how often legs 2 and 8 drive), per seed.
"""

from __future__ import annotations

import argparse
import os
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from tqdm import tqdm

from experiments import arm_environment_change as arm
from experiments import legged_leg_failure as legged
from qdsega.cli import (
    MAX_SEED,
    MAX_TRIALS,
    OneLineParser,
    ascii_int,
    bounded_int,
    fail,
    out_dir,
    trials_int,
)
from qdsega.io import read_csv, read_json, write_csv
from qdsega.rundir import CONFIG, SUMMARY, RunDirError, check_writable
from qdsega.tasks.arm.config import PRESETS as ARM_PRESETS
from qdsega.tasks.legged.config import PRESETS as LEGGED_PRESETS
from qdsega.tasks.legged.task import leg_transition_counts, legs_2_and_8_drives

ARM_CASES = ("goal", "orbit")
MAX_SEEDS = 1000  # seeds in one sweep
MAX_JOBS = 1024


def _seeds(text: str) -> list[int]:
    try:
        if "-" in text:
            lo, hi = (ascii_int(v) for v in text.split("-"))
            if not 0 <= lo <= hi:
                raise ValueError
            count = hi - lo + 1
        else:
            values = [ascii_int(v) for v in text.split(",")]
            lo, hi, count = min(values), max(values), len(values)
    except ValueError:
        raise argparse.ArgumentTypeError(f"seeds look like 0-4 or 0,2,5 (digits 0-9, the "
                                         f"first <= the last); got {text!r}") from None
    if lo < 0 or hi > MAX_SEED or count > MAX_SEEDS:
        raise argparse.ArgumentTypeError(f"seeds must be 0 to 2^63-1, at most {MAX_SEEDS} of "
                                         f"them; got {text!r}")
    return list(range(lo, hi + 1)) if "-" in text else values


EXPERIMENTS = ("arm", "legged")


def _experiments(text: str) -> list[str]:
    names = [v for v in text.split(",") if v]
    if not names or any(n not in EXPERIMENTS for n in names):
        raise argparse.ArgumentTypeError(f"experiments are {', '.join(EXPERIMENTS)}; got {text!r}")
    return names


#: the main job's presets: the paper's literal reading and its variant
DEFAULT_PRESETS = ("paper", "selective")


def _presets(text: str) -> list[str]:
    names = [v for v in text.split(",") if v]
    unknown = [n for n in names if n not in ARM_PRESETS or n not in LEGGED_PRESETS]
    if unknown or not names:
        both = [n for n in ARM_PRESETS if n in LEGGED_PRESETS]
        raise argparse.ArgumentTypeError(f"unknown preset(s) {unknown}; both robots have: "
                                         f"{', '.join(both)}")
    return names


def arm_run_dir(out: Path, preset: str, case: str, seed: int) -> Path:
    return out / "arm" / preset / case / f"seed{seed}"


def legged_run_dir(out: Path, preset: str, seed: int) -> Path:
    return out / "legged" / preset / f"seed{seed}"


def _run(job: tuple[str, Path, list[str]]) -> Path:
    """One experiment run; finished ones are skipped, unfinished ones resumed."""
    experiment, run_dir, argv = job
    if (run_dir / SUMMARY).exists():
        return run_dir
    argv = [*argv, "--out", str(run_dir), "--quiet"]
    if (run_dir / CONFIG).exists():
        argv.append("--resume")
    (arm if experiment == "arm" else legged).main(argv)
    return run_dir


def summarise_legged(out: Path, presets: list[str], seeds: list[int], before: int,
                     total: int) -> list[dict]:
    """Per seed: distance / optimum at 100, 101, 200; drift; tumbling; legs 2 and 8."""
    from qdsega import plots

    rows = []
    for preset in presets:
        runs = {}
        for seed in seeds:
            run_dir = legged_run_dir(out, preset, seed)
            metrics = read_csv(run_dir / "metrics.csv")
            runs[f"seed {seed}"] = metrics
            by_gen = {int(r["generation"]): r for r in metrics}

            def ratio(g, by_gen=by_gen):
                r = by_gen[g]
                return float(r["distance_per_step"]) / float(r["optimal_distance_per_step"])

            states = read_json(run_dir / "episodes" / f"gen{total:03d}.json")["leg_states"]
            returns = leg_transition_counts(states, 2, 1)
            broken = read_json(run_dir / "config.json")["experiment_config"]["broken_legs"]
            leg2, leg8, others = legs_2_and_8_drives(states, broken)
            rows.append({
                "preset": preset, "seed": seed,
                f"ratio_{before}": ratio(before), f"ratio_{before + 1}": ratio(before + 1),
                f"ratio_{total}": ratio(total),
                f"lateral_per_step_{total}": float(by_gen[total]["lateral_per_step"]),
                f"tumble_rate_{total}": float(by_gen[total]["tumble_rate"]),
                "drives_leg2": leg2, "drives_leg8": leg8, "drives_other_working_mean": others,
                "ground_returns_total": int(returns.sum()),
            })
        plots.plot_distance(runs, change_after=before, path=out / f"legged_distance_{preset}.png",
                            mean=True, title=f"Legged robot, preset {preset}: greedy distance "
                                             "per step")
    write_csv(out / "legged_summary.csv", rows)
    if rows:
        head = list(rows[0])
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for r in rows:
            lines.append("| " + " | ".join(f"{v:.3f}" if isinstance(v, float) else str(v)
                                           for v in r.values()) + " |")
        (out / "legged_summary.md").write_text("\n".join(lines) + "\n")
    return rows


def summarise_arm(out: Path, presets: list[str], seeds: list[int], before: int) -> list[dict]:
    """Per-seed gains at the generations the paper discusses, and figures per preset."""
    from qdsega import plots

    marks = (before, before + 1, before + 2, before + 5, before + 20)
    rows = []
    for preset in presets:
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(1, 2, figsize=(13, 4.5), sharey=True)
        for ax, case in zip(axes, ARM_CASES, strict=True):
            runs = {}
            for seed in seeds:
                metrics = read_csv(arm_run_dir(out, preset, case, seed) / "metrics.csv")
                runs[f"seed {seed}"] = metrics
                gain = {int(r["generation"]): float(r["gain"]) for r in metrics}
                after = [g for g in sorted(gain) if g > before and gain[g] > 0]
                first_before = [g for g in sorted(gain) if g <= before and gain[g] > 0]
                rows.append({
                    "preset": preset, "case": case, "seed": seed,
                    **{f"gain_{g}": gain.get(g, float("nan")) for g in marks},
                    "first_positive_before": first_before[0] if first_before else "",
                    "first_positive_after": after[0] if after else "",
                })
            plots.plot_gain(runs, change_after=before, path=None, mean=True, ax=ax,
                            title=f"{case} change, preset {preset}")
        fig.suptitle("Arm: transition of gains (Fig. 11)")
        fig.tight_layout()
        fig.savefig(out / f"arm_gain_{preset}.png", dpi=120)
        plt.close(fig)
    write_csv(out / "arm_summary.csv", rows)
    (out / "arm_summary.md").write_text(_markdown(rows, marks))
    return rows


def _markdown(rows: list[dict], marks: tuple[int, ...]) -> str:
    head = ["preset", "case", "seed", *[f"gain {g}" for g in marks], "first > 0 before",
            "first > 0 after"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [r["preset"], r["case"], str(r["seed"]),
                 *[f"{r[f'gain_{g}']:+.2f}" for g in marks],
                 str(r["first_positive_before"]), str(r["first_positive_after"])]
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    for preset in dict.fromkeys(r["preset"] for r in rows):
        for case in ARM_CASES:
            sel = [r for r in rows if r["preset"] == preset and r["case"] == case]
            learned = [r for r in sel if r[f"gain_{marks[0]}"] > 0]
            stays = sum(1 for r in learned if r[f"gain_{marks[1]}"] > 0)
            again = [r["first_positive_after"] for r in learned if r["first_positive_after"] != ""]
            lines.append(f"- {preset}/{case}: learned the normal task (gain > 0 at generation "
                         f"{marks[0]}) in {len(learned)}/{len(sel)} seeds; of those, gain > 0 at "
                         f"generation {marks[1]} in {stays}/{len(learned)}, and gain > 0 again "
                         f"after the change in {len(again)}/{len(learned)} (first at "
                         f"{', '.join(map(str, again)) or '-'})")
    return "\n".join(lines) + "\n"


def parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="python -m experiments.reproduce", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=out_dir, required=True)
    p.add_argument("--seeds", type=_seeds, default=list(range(5)),
                   help=f"e.g. 0-4 (default) or 0,2,5; 0 to 2^63-1, at most {MAX_SEEDS}")
    p.add_argument("--presets", type=_presets, default=list(DEFAULT_PRESETS),
                   help=f"comma-separated, presets both robots have (default "
                        f"{','.join(DEFAULT_PRESETS)}: the literal reading and the variant "
                        "the paper's claims are reported with)")
    p.add_argument("--experiments", type=_experiments, default=list(EXPERIMENTS),
                   help=f"comma-separated (default {','.join(EXPERIMENTS)})")
    p.add_argument("--trials", type=trials_int, default=None,
                   help=f"trials per generation, 1 to {MAX_TRIALS} (default: the paper's, "
                        "1000 arm, 10000 legged)")
    p.add_argument("--jobs", type=bounded_int(1, MAX_JOBS), default=os.cpu_count() or 1,
                   help=f"runs in parallel, 1 to {MAX_JOBS} (default: the CPUs)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    if args.out.exists() and not args.out.is_dir():
        fail(f"--out {args.out} is not a directory", prog=parser().prog)
    try:
        check_writable(args.out)
    except RunDirError as err:
        fail(str(err), prog=parser().prog)
    args.out.mkdir(parents=True, exist_ok=True)
    trials = [] if args.trials is None else ["--trials", str(args.trials)]
    jobs = []
    if "legged" in args.experiments:  # the long runs first, so the pool stays busy
        jobs += [("legged", legged_run_dir(args.out, preset, seed),
                  ["--seed", str(seed), "--preset", preset, *trials])
                 for preset in args.presets for seed in args.seeds]
    if "arm" in args.experiments:
        jobs += [("arm", arm_run_dir(args.out, preset, case, seed),
                  ["--case", case, "--seed", str(seed), "--preset", preset, "--backend",
                   "minimal", *trials])
                 for preset in args.presets for case in ARM_CASES for seed in args.seeds]
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        futures = [pool.submit(_run, job) for job in jobs]
        for f in tqdm(as_completed(futures), total=len(futures), desc="runs",
                      disable=not sys.stderr.isatty()):
            f.result()
    if "arm" in args.experiments:
        summarise_arm(args.out, args.presets, args.seeds, before=30)
        print((args.out / "arm_summary.md").read_text())
    if "legged" in args.experiments:
        summarise_legged(args.out, args.presets, args.seeds, before=100, total=200)
        print((args.out / "legged_summary.md").read_text())
    print(f"figures and tables in {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
