"""Speed benchmarks (never timed in unit tests).

    python -m experiments.benchmark --out runs/benchmark

``arm``: one case of the arm experiment at paper scale (50 generations x 1000 trials) on
the minimal backend, timed twice: *cold* in a fresh process (imports and numba
compilation included, what a user waits for) and *warm* in this process after a small
run has compiled everything. Results go to ``benchmark.json``.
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
from qdsega.cli import OneLineParser, versions
from qdsega.io import write_json


def bench_arm(case: str, preset: str, seed: int) -> dict:
    work = Path(tempfile.mkdtemp(prefix="qdsega-bench-"))
    try:
        argv = ["--case", case, "--preset", preset, "--seed", str(seed), "--quiet"]
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "experiments.arm_environment_change", *argv,
                        "--out", str(work / "cold")], check=True)
        cold = time.perf_counter() - start
        arm.main([*argv, "--out", str(work / "warmup"), "--trials", "20",
                  "--generations-before", "1", "--generations-after", "1"])
        start = time.perf_counter()
        arm.main([*argv, "--out", str(work / "warm")])
        warm = time.perf_counter() - start
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return {"benchmark": "arm paper scale, minimal backend", "case": case, "preset": preset,
            "seed": seed, "generations": 50, "trials_per_generation": 1000,
            "cold_wall_s": round(cold, 2), "warm_wall_s": round(warm, 2), "target_wall_s": 30}


def main(argv: list[str] | None = None) -> int:
    p = OneLineParser(prog="python -m experiments.benchmark", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=Path("runs/benchmark"))
    p.add_argument("--case", choices=("goal", "orbit"), default="goal")
    p.add_argument("--preset", default="paper")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    result = {"machine": {"cpus": os.cpu_count(), "processor": platform.processor()},
              "versions": versions(), "arm": bench_arm(args.case, args.preset, args.seed)}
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
