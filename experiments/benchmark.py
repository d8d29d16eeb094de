"""Speed benchmarks (never timed in unit tests).

    python -m experiments.benchmark --out runs/benchmark

``arm``: one case of the arm experiment at paper scale (50 generations x 1000 trials) on
the minimal backend; ``legged``: the paper's leg-failure schedule (200 generations x
10000 trials) on the minimal backend. Each is timed twice: *cold* in a fresh process
(imports and numba compilation included, what a user waits for) and *warm* in this
process after a small run has compiled everything. Results go to ``benchmark.json``.
"""

from __future__ import annotations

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
from qdsega.cli import OneLineParser, versions
from qdsega.io import write_json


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
    argv = ["--case", case, "--preset", preset, "--seed", str(seed), "--quiet"]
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


def main(argv: list[str] | None = None) -> int:
    p = OneLineParser(prog="python -m experiments.benchmark", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=Path("runs/benchmark"))
    p.add_argument("--which", default="arm,legged", help="comma-separated: arm, legged")
    p.add_argument("--case", choices=("goal", "orbit"), default="goal")
    p.add_argument("--preset", choices=("paper", "selective"), default="paper")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    which = [w for w in args.which.split(",") if w]
    if not which or any(w not in ("arm", "legged") for w in which):
        p.error(f"--which takes arm and/or legged, got {args.which!r}")
    result = {"machine": {"cpus": os.cpu_count(), "processor": platform.processor()},
              "versions": versions()}
    if "arm" in which:
        result["arm"] = bench_arm(args.case, args.preset, args.seed)
    if "legged" in which:
        result["legged"] = bench_legged(args.preset, args.seed)
    args.out.mkdir(parents=True, exist_ok=True)
    write_json(args.out / "benchmark.json", result)
    for name, r in result.items():
        if name in ("machine", "versions"):
            continue
        print(f"{r['benchmark']}: cold {r['cold_wall_s']} s, warm {r['warm_wall_s']} s "
              f"(target <= {r['target_wall_s']} s) on {os.cpu_count()} cores")
    return 0


if __name__ == "__main__":
    sys.exit(main())
