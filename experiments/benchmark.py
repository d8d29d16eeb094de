"""Speed benchmarks (never timed in unit tests).

    python -m experiments.benchmark --out runs/benchmark

``arm``: one case of the arm experiment at paper scale (50 generations x 1000 trials) on
the minimal backend; ``legged``: the paper's leg-failure schedule (200 generations x 10000
trials) on the minimal backend; ``physics-rates`` / ``legged-physics-rates``: the mj_step
rate inside transition evaluation against plain ``mujoco.rollout``, render speed, the
support check's cost (``experiments.physics_rates``); ``arm-physics`` / ``legged-physics``:
one paper-scale run on the physics backend (cold). The minimal-backend runs are timed
twice: *cold* in a fresh process (imports and numba compilation included, what a user waits
for) and *warm* in this process after a small run has compiled everything. Results go to
``benchmark.json``.
"""

from __future__ import annotations

import csv
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from experiments import arm_environment_change as arm
from experiments import legged_leg_failure as legged
from experiments.physics_rates import bench_arm_physics_rates, bench_legged_physics_rates
from qdsega.cli import OneLineParser, versions
from qdsega.io import read_json, write_json

#: the figures before the work on speed (README at 5104a7c, 2 cores; the machine's own mj_step
#: speed is printed beside, as machines differ): (benchmark key, field) -> (figure, target).
#: The two ratios were measured with the plain rollout's setpoints made inside its clock;
#: they are made before it since 2026-12-17, which lowers every ratio measured since.
BEFORE = {
    ("legged_physics", "cold_wall_s"): (1586.0, 780.0),
    ("arm_physics", "cold_wall_s"): (506.0, 240.0),
    ("arm_physics", "peak_rss_mb"): (1600.0, 1000.0),
    ("legged_physics", "peak_rss_mb"): (None, 1000.0),
    ("legged", "cold_wall_s"): (75.0, 45.0),
    ("legged", "warm_wall_s"): (73.0, 45.0),
    ("arm", "cold_wall_s"): (9.5, None),
    ("arm", "warm_wall_s"): (3.9, 2.0),
    ("legged_physics_rates", "mj_step_us_per_physics_step"): (27.0, None),
    ("legged_physics_rates", "batch1_ratio"): (0.93, 0.9),
    ("physics_rates", "batch1_ratio"): (0.77, 0.9),
}


#: the run the physics figures of ``BEFORE`` were measured on: a run of another preset, seed
#: or case is not set beside them (twice a README paragraph did, for `paper` against these)
BEFORE_RUN = {"legged_physics": {"preset": "selective", "seed": 0},
              "arm_physics": {"preset": "selective", "seed": 0, "case": "goal"}}


def _physics_run(module, argv: list[str], keep: Path | None = None) -> dict:
    """Wall time, peak RSS and the last generation's work of one run in a fresh process, as
    a machine's first run: no reference of an earlier process stored (the legged robot
    measures its references, ``reference_store``). ``keep``: where the run's directory is
    moved to (its metrics, to compare with another run of the same seed), else deleted."""
    from qdsega.tasks.legged.reference import REFERENCES_DIR_ENV

    work = Path(tempfile.mkdtemp(prefix="qdsega-bench-"))
    try:
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", module.__name__, *argv, "--out",
                        str(work / "run")], check=True,
                       env={**os.environ, REFERENCES_DIR_ENV: str(work / "references")})
        out = {"cold_wall_s": round(time.perf_counter() - start, 1),
               "peak_rss_mb": read_json(work / "run" / "summary.json")["peak_rss_mb"]}
        with open(work / "run" / "metrics.csv") as f:
            last = list(csv.DictReader(f))[-1]
        for column in ("cached_steps", "mj_steps"):
            if column in last:
                out[column] = int(last[column])
        if keep is not None:
            keep.parent.mkdir(parents=True, exist_ok=True)
            shutil.move(work / "run", keep)
            out["kept_run"] = str(keep)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return out


def _bench(module, argv: list[str], small: list[str]) -> tuple[float, float]:
    """(cold, warm) wall seconds of one run of ``module`` with ``argv``."""
    work = Path(tempfile.mkdtemp(prefix="qdsega-bench-"))
    try:
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", module.__name__, *argv, "--out",
                        str(work / "cold")], check=True)
        cold = time.perf_counter() - start
        module.main([*argv, *small, "--out", str(work / "warmup")])
        start = time.perf_counter()
        module.main([*argv, "--out", str(work / "warm")])
        warm = time.perf_counter() - start
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return cold, warm


def bench_arm(case: str, preset: str, seed: int) -> dict:
    argv = ["--case", case, "--preset", preset, "--seed", str(seed), "--backend", "minimal",
            "--quiet"]
    cold, warm = _bench(arm, argv, ["--trials", "20", "--generations-before", "1",
                                    "--generations-after", "1"])
    return {"benchmark": "arm paper scale, minimal backend", "case": case, "preset": preset,
            "seed": seed, "generations": 50, "trials_per_generation": 1000,
            "cold_wall_s": round(cold, 2), "warm_wall_s": round(warm, 2), "target_wall_s": 30}


def bench_legged(preset: str, seed: int) -> dict:
    argv = ["--preset", preset, "--seed", str(seed), "--quiet"]
    cold, warm = _bench(legged, argv, ["--trials", "20", "--generations-before", "1",
                                       "--generations-after", "1"])
    return {"benchmark": "legged paper schedule, minimal backend", "preset": preset,
            "seed": seed, "generations": 200, "trials_per_generation": 10_000,
            "cold_wall_s": round(cold, 2), "warm_wall_s": round(warm, 2), "target_wall_s": 180}


def _overriding(overrides: tuple[str, ...]) -> list[str]:
    return [arg for o in overrides for arg in ("--override", o)]


def _arm_physics_argv(case: str, preset: str, seed: int, overrides: tuple[str, ...]) -> list:
    return ["--case", case, "--preset", preset, "--seed", str(seed), "--backend", "physics",
            "--quiet", *_overriding(overrides)]


def _legged_physics_argv(preset: str, seed: int, overrides: tuple[str, ...]) -> list:
    return ["--preset", preset, "--seed", str(seed), "--backend", "physics", "--quiet",
            *_overriding(overrides)]


def bench_arm_physics(case: str, preset: str, seed: int,
                      overrides: tuple[str, ...] = (), keep: Path | None = None) -> dict:
    argv = _arm_physics_argv(case, preset, seed, overrides)
    return {"benchmark": "arm paper scale, physics backend", "case": case, "preset": preset,
            "seed": seed, "overrides": list(overrides), "generations": 50,
            "trials_per_generation": 1000, **_physics_run(arm, argv, keep),
            "target_wall_s": 240}


def bench_legged_physics(preset: str, seed: int, overrides: tuple[str, ...] = (),
                         keep: Path | None = None) -> dict:
    argv = _legged_physics_argv(preset, seed, overrides)
    return {"benchmark": "legged paper schedule, physics backend", "preset": preset,
            "seed": seed, "overrides": list(overrides), "generations": 200,
            "trials_per_generation": 10_000, **_physics_run(legged, argv, keep),
            "target_wall_s": 780}


def bench_compare_models(robot: str) -> dict:
    """One whole ``compare_models`` run (defaults, no runs) in a fresh process."""
    work = Path(tempfile.mkdtemp(prefix="qdsega-bench-"))
    try:
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "experiments.compare_models", "--robot", robot,
                        "--quiet", "--out", str(work / "cmp")], check=True)
        wall = time.perf_counter() - start
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return {"benchmark": f"compare_models --robot {robot} (defaults)",
            "cold_wall_s": round(wall, 1), "target_wall_s": 600}


#: the sweep benchmark's runs: the arm on the minimal backend at paper scale, both cases,
#: seeds 0-3, both presets (16 runs of 3-10 s: long enough that the cluster's start is
#: not all there is, short enough to time both worker counts in minutes)
SWEEP_RUNS = ["--experiments", "arm", "--backend", "minimal", "--seeds", "0-3",
              "--presets", "paper,selective"]
NOOP_TASKS = 200  # tasks of the per-task overhead measurement


def _noop() -> None:
    return None


def bench_sweep(workers: tuple[int, ...] = (1, 2)) -> dict:
    """``experiments.reproduce`` over ``SWEEP_RUNS`` in a fresh process with each number of
    workers (wall time, cluster start and numba's loading included: what a user waits
    for), the speed-up of the largest against one; and Dask's own cost a task: a
    ``LocalCluster``'s start, and ``NOOP_TASKS`` empty tasks submitted at once, per task."""
    from dask.distributed import Client, LocalCluster

    out: dict = {"benchmark": "sweep (Dask), arm minimal paper scale, seeds 0-3, paper and "
                              "selective: 16 runs", "runs": 16}
    for n in workers:
        work = Path(tempfile.mkdtemp(prefix="qdsega-bench-"))
        try:
            start = time.perf_counter()
            subprocess.run([sys.executable, "-m", "experiments.reproduce", *SWEEP_RUNS,
                            "--workers", str(n), "--out", str(work / "sweep")], check=True,
                           stdout=subprocess.DEVNULL)
            out[f"workers_{n}_wall_s"] = round(time.perf_counter() - start, 1)
        finally:
            shutil.rmtree(work, ignore_errors=True)
    out["speedup"] = round(out[f"workers_{workers[0]}_wall_s"]
                           / out[f"workers_{workers[-1]}_wall_s"], 2)
    start = time.perf_counter()
    with LocalCluster(n_workers=workers[-1], threads_per_worker=1, processes=True,
                      dashboard_address=":0") as cluster, Client(cluster) as client:
        out["cluster_start_s"] = round(time.perf_counter() - start, 2)
        client.gather([client.submit(_noop, pure=False) for _ in range(10)])  # warm
        start = time.perf_counter()
        client.gather([client.submit(_noop, pure=False) for _ in range(NOOP_TASKS)])
        out["overhead_ms_per_task"] = round(1000 * (time.perf_counter() - start)
                                            / NOOP_TASKS, 2)
    return out


def main(argv: list[str] | None = None) -> int:
    p = OneLineParser(prog="python -m experiments.benchmark", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=Path("runs/benchmark"))
    p.add_argument("--which", default="arm,legged,physics-rates,legged-physics-rates",
                   help="comma-separated: arm, legged, physics-rates, legged-physics-rates, "
                        "arm-physics, legged-physics (a paper-scale physics experiment: about "
                        "10 and 30 minutes), compare-arm, compare-legged (compare_models), "
                        "sweep (experiments.reproduce on 1 and 2 Dask workers, and Dask's "
                        "cost a task)")
    p.add_argument("--case", choices=("goal", "orbit"), default="goal")
    p.add_argument("--preset", choices=sorted(set(arm.PRESETS) | set(legged.PRESETS)),
                   default="paper", help="the experiments' preset (centred: legged only; "
                   "elitist is each robot's own)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--override", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                   help="passed to the arm-physics and legged-physics runs (repeatable), e.g. "
                        "the arm's speed variant physics.timestep_s=0.004 and "
                        "physics.record_every=2")
    p.add_argument("--keep-runs", action="store_true",
                   help="keep the arm-physics and legged-physics runs' directories in "
                        "OUT/runs/PART (else deleted): their metrics, to compare a run with "
                        "another of the same seed")
    args = p.parse_args(argv)
    which = [w for w in args.which.split(",") if w]
    known = ("arm", "legged", "physics-rates", "legged-physics-rates", "arm-physics",
             "legged-physics", "compare-arm", "compare-legged", "sweep")
    if not which or any(w not in known for w in which):
        p.error(f"--which takes {', '.join(known)}, got {args.which!r}")
    if args.override and not any(w.endswith("-physics") for w in which):
        p.error("--override is for the arm-physics and legged-physics runs: add one to --which")
    if args.preset not in arm.PRESETS and any(w.startswith("arm") for w in which):
        p.error(f"--preset {args.preset} is the legged robot's only: leave arm out of --which")
    # each physics run's settings as its own command line reads them, before anything
    # runs: an override the second run refuses must not cost the first run's minutes
    for part, module, run_argv in (
            ("arm-physics", arm, lambda: _arm_physics_argv(args.case, args.preset, args.seed,
                                                           tuple(args.override))),
            ("legged-physics", legged, lambda: _legged_physics_argv(args.preset, args.seed,
                                                                    tuple(args.override)))):
        if part in which and args.override:
            try:
                module.config_from_args(module.parser().parse_args(
                    [*run_argv(), "--out", str(args.out / "unused")]))
            except (ValueError, SystemExit) as err:
                p.error(f"--override for {part}: {err}")

    def kept(part: str) -> Path | None:
        return args.out / "runs" / part if args.keep_runs else None

    for part in ("arm-physics", "legged-physics"):
        if part in which and args.keep_runs and kept(part).exists():
            p.error(f"--keep-runs: {kept(part)} exists; move it away or choose another --out")
    result = {"machine": {"cpus": os.cpu_count(), "processor": platform.processor()},
              "versions": versions()}
    args.out.mkdir(parents=True, exist_ok=True)
    parts = {
        "arm": ("arm", lambda: bench_arm(args.case, args.preset, args.seed)),
        "legged": ("legged", lambda: bench_legged(args.preset, args.seed)),
        "physics-rates": ("physics_rates", bench_arm_physics_rates),
        "legged-physics-rates": ("legged_physics_rates", bench_legged_physics_rates),
        "arm-physics": ("arm_physics",
                        lambda: bench_arm_physics(args.case, args.preset, args.seed,
                                                  tuple(args.override), kept("arm-physics"))),
        "legged-physics": ("legged_physics",
                           lambda: bench_legged_physics(args.preset, args.seed,
                                                        tuple(args.override),
                                                        kept("legged-physics"))),
        "sweep": ("sweep", bench_sweep),
        "compare-arm": ("compare_arm", lambda: bench_compare_models("arm")),
        "compare-legged": ("compare_legged", lambda: bench_compare_models("legged")),
    }
    todo = [w for w in known if w in which]
    # which parts this file holds, so one that a late failure cut short says so
    result["parts"] = {"asked": todo, "done": []}
    for i, part in enumerate(todo, start=1):
        name, bench = parts[part]
        print(f"[{i}/{len(todo)}] {part} ...", flush=True)
        start = time.perf_counter()
        r = result[name] = bench()
        # each part's line as it ends, and the file so far: a long benchmark that fails
        # late keeps what it measured
        print(f"[{i}/{len(todo)}] {r['benchmark']} ({time.perf_counter() - start:.0f} s): "
              + ", ".join(f"{k} {v}" for k, v in r.items() if k != "benchmark"), flush=True)
        result["parts"]["done"].append(part)
        write_json(args.out / "benchmark.json", result)
    print(before_and_now(result))
    return 0


def before_and_now(result: dict) -> str:
    """The figures of ``BEFORE`` that this benchmark measured, beside what it measured."""
    lines = ["| benchmark | figure | before | now | target |", "| --- | --- | --- | --- | --- |"]
    for (name, field), (before, target) in BEFORE.items():
        if name in result and field in result[name]:
            # a variant's figure is not the default's: its preset and overrides stand in
            # the row, and a figure before of another preset only in brackets
            preset = result[name].get("preset")
            label = result[name]["benchmark"] + (f", preset {preset}" if preset else "") + \
                "".join(f" --override {o}" for o in result[name].get("overrides", ()))
            then = "-" if before is None else str(before)
            measured_on = BEFORE_RUN.get(name, {})
            if before is not None and any(result[name].get(k, v) != v
                                          for k, v in measured_on.items()):
                then = f"- ({', '.join(f'{k} {v}' for k, v in measured_on.items())}: {before})"
            lines.append(f"| {label} | {field} | {then} | {result[name][field]} | "
                         f"{'-' if target is None else target} |")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
