"""Reproduce the paper's experiments at paper scale: several seeds, every preset, figures.

    python -m experiments.reproduce --out runs/reproduce

Runs the arm experiment (both cases) for every seed and preset (each run in its own
directory, resumed if unfinished, skipped if finished), then draws Fig. 11 (the gain of
every seed and their mean, per case and preset) and writes ``arm_summary.csv`` /
``arm_summary.md``: the gain at the generations the paper discusses, per seed.
"""

from __future__ import annotations

import argparse
import os
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from tqdm import tqdm

from experiments import arm_environment_change as arm
from qdsega.cli import OneLineParser, fail
from qdsega.io import read_csv, write_csv
from qdsega.runner import CONFIG, SUMMARY
from qdsega.tasks.arm.config import PRESETS as ARM_PRESETS

ARM_CASES = ("goal", "orbit")


def _seeds(text: str) -> list[int]:
    try:
        if "-" in text:
            lo, hi = (int(v) for v in text.split("-"))
            seeds = list(range(lo, hi + 1))
        else:
            seeds = [int(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"seeds look like 0-4 or 0,2,5; got {text!r}") from None
    if not seeds or min(seeds) < 0:
        raise argparse.ArgumentTypeError(f"seeds must be >= 0; got {text!r}")
    return seeds


def _presets(text: str) -> list[str]:
    names = [v for v in text.split(",") if v]
    unknown = [n for n in names if n not in ARM_PRESETS]
    if unknown or not names:
        raise argparse.ArgumentTypeError(f"unknown preset(s) {unknown}; known: "
                                         f"{', '.join(ARM_PRESETS)}")
    return names


def arm_run_dir(out: Path, preset: str, case: str, seed: int) -> Path:
    return out / "arm" / preset / case / f"seed{seed}"


def _run_arm(job: tuple[Path, str, str, int, int]) -> Path:
    run_dir, preset, case, seed, trials = job
    if (run_dir / SUMMARY).exists():
        return run_dir
    argv = ["--case", case, "--seed", str(seed), "--preset", preset, "--out", str(run_dir),
            "--trials", str(trials), "--quiet"]
    if (run_dir / CONFIG).exists():
        argv.append("--resume")
    arm.main(argv)
    return run_dir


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
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--seeds", type=_seeds, default=list(range(5)), help="e.g. 0-4 (default)")
    p.add_argument("--presets", type=_presets, default=list(ARM_PRESETS),
                   help=f"comma-separated (default {','.join(ARM_PRESETS)})")
    p.add_argument("--trials", type=int, default=1000, help="arm trials per generation")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="runs in parallel")
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    if args.trials < 1 or args.jobs < 1:
        fail("--trials and --jobs must be >= 1", prog=parser().prog)
    if args.out.exists() and not args.out.is_dir():
        fail(f"--out {args.out} is not a directory", prog=parser().prog)
    args.out.mkdir(parents=True, exist_ok=True)
    jobs = [(arm_run_dir(args.out, preset, case, seed), preset, case, seed, args.trials)
            for preset in args.presets for case in ARM_CASES for seed in args.seeds]
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        futures = [pool.submit(_run_arm, job) for job in jobs]
        for f in tqdm(as_completed(futures), total=len(futures), desc="arm runs",
                      disable=not sys.stderr.isatty()):
            f.result()
    summarise_arm(args.out, args.presets, args.seeds, before=30)
    print((args.out / "arm_summary.md").read_text())
    print(f"figures: {', '.join(str(args.out / f'arm_gain_{p}.png') for p in args.presets)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
