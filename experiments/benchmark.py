"""Speed benchmarks (never timed in unit tests).

    python -m experiments.benchmark --out runs/benchmark

``arm``: one case of the arm experiment at paper scale (50 generations x 1000 trials) on
the minimal backend; ``legged``: the paper's leg-failure schedule (200 generations x
10000 trials) on the minimal backend; ``physics-rates`` / ``legged-physics-rates``: the
mj_step rate inside transition evaluation against plain ``mujoco.rollout``, render speed,
the support check's cost; ``arm-physics`` / ``legged-physics``: one paper-scale run on the
physics backend (cold). The minimal-backend runs are timed twice: *cold* in a fresh process
(imports and numba compilation included, what a user waits for) and *warm* in this
process after a small run has compiled everything. Results go to ``benchmark.json``.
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


def _physics_run(module, argv: list[str]) -> dict:
    """Wall time, peak RSS and the last generation's work of one run in a fresh process."""
    work = Path(tempfile.mkdtemp(prefix="qdsega-bench-"))
    try:
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", module.__name__, *argv, "--out",
                        str(work / "run")], check=True)
        out = {"cold_wall_s": round(time.perf_counter() - start, 1),
               "peak_rss_mb": read_json(work / "run" / "summary.json")["peak_rss_mb"]}
        with open(work / "run" / "metrics.csv") as f:
            last = list(csv.DictReader(f))[-1]
        for column in ("cached_steps", "mj_steps"):
            if column in last:
                out[column] = int(last[column])
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return out


def mujoco_timers(model, initial, control) -> dict:
    """MuJoCo's own timers (``data.timer``) over one plain loop of ``mj_step``: microseconds
    a physics step per stage (step, forward and its position, collision, constraint,
    velocity, actuation; advance), from the states ``initial`` ``(n, nstate)``
    with the setpoints ``control`` ``(n, k, nu)``."""
    import mujoco

    data = mujoco.MjData(model)
    steps = 0
    start = time.perf_counter()
    for x, ctrl in zip(initial, control, strict=True):
        mujoco.mj_setState(model, data, x, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        for u in ctrl:
            data.ctrl[:] = u
            mujoco.mj_step(model, data)
        steps += len(ctrl)
    wall = time.perf_counter() - start
    out = {"python_loop_us": round(wall / steps * 1e6, 2)}
    for name in ("STEP", "FORWARD", "POSITION", "POS_KINEMATICS", "POS_INERTIA",
                 "POS_COLLISION", "COL_BROAD", "COL_NARROW", "POS_MAKE", "CONSTRAINT",
                 "VELOCITY", "ACTUATION", "ADVANCE"):
        timer = data.timer[getattr(mujoco.mjtTimer, f"mjTIMER_{name}")]
        out[name.lower() + "_us"] = round(timer.duration / steps * 1e6, 2)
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


def bench_arm_physics_rates(n_moves: int = 256, frames: int = 120) -> dict:
    """mj_step rate of the transition evaluation against plain mujoco.rollout; render FPS."""
    import mujoco
    import numpy as np
    from mujoco import rollout

    from qdsega.sim.render import OffscreenRenderer
    from qdsega.tasks.arm.config import ArmConfig
    from qdsega.tasks.arm.physics import ArmPhysics, ramp
    from qdsega.tasks.arm.task import gene_angles

    arm = ArmConfig()
    physics = ArmPhysics(arm)
    sim = physics.simulator
    rng = np.random.default_rng(0)
    q0 = gene_angles(rng.integers(0, 9, (n_moves, 10)), arm)
    q1 = gene_angles(rng.integers(0, 9, (n_moves, 10)), arm)
    out = {"benchmark": "arm physics: transition evaluation and rendering",
           "nthread": sim.config.nthread, "moves": n_moves}
    for batch in (1, 64):
        sim.simulate(q0[:batch], q1[:batch])  # warm the thread pool
        sim.batch.mj_steps = 0
        start = time.perf_counter()
        for i in range(0, n_moves, batch):
            sim.simulate(q0[i:i + batch], q1[i:i + batch])
        ours = sim.batch.mj_steps / (time.perf_counter() - start)
        # plain rollout: the same initial states, controls and step counts, made before the
        # clock starts: what is timed is MuJoCo alone
        omega = arm.joint_speed
        work = []
        for i in range(0, n_moves, batch):
            a, b = q0[i:i + batch], q1[i:i + batch]
            n = int(np.ceil((np.abs(b - a).max() / omega + sim.config.first_settle_s)
                            / sim.batch.dt)) + 1
            t = np.arange(n) * sim.batch.dt
            work.append((np.stack([sim.initial_state(x) for x in a]),
                         np.stack([ramp(x, y, omega, t) for x, y in zip(a, b, strict=True)])))
        steps = 0
        start = time.perf_counter()
        for initial, control in work:
            rollout.rollout(sim.model, sim.batch.datas, initial, control,
                            nstep=control.shape[1], persistent_pool=True)
            steps += control.shape[0] * control.shape[1]
        raw = steps / (time.perf_counter() - start)
        out[f"batch{batch}_mj_steps_per_s"] = round(ours)
        out[f"batch{batch}_rollout_mj_steps_per_s"] = round(raw)
        out[f"batch{batch}_ratio"] = round(ours / raw, 3)
    t = np.arange(400) * sim.batch.dt
    out["mujoco_timers"] = mujoco_timers(
        sim.model, np.stack([sim.initial_state(x) for x in q0[:16]]),
        np.stack([ramp(x, y, arm.joint_speed, t) for x, y in zip(q0[:16], q1[:16], strict=True)]))
    renderer = OffscreenRenderer(physics.model, 640, 480)
    data = mujoco.MjData(physics.model)
    mujoco.mj_forward(physics.model, data)
    renderer.render(data)
    start = time.perf_counter()
    for k in range(frames):
        data.qpos[:] = 0.01 * k
        mujoco.mj_forward(physics.model, data)
        renderer.render(data)
    out["render_fps_640x480"] = round(frames / (time.perf_counter() - start), 1)
    out["render_backend"] = renderer.backend
    renderer.close()
    return out


def bench_arm_physics(case: str, preset: str, seed: int) -> dict:
    argv = ["--case", case, "--preset", preset, "--seed", str(seed), "--backend", "physics",
            "--quiet"]
    return {"benchmark": "arm paper scale, physics backend", "case": case, "preset": preset,
            "seed": seed, "generations": 50, "trials_per_generation": 1000,
            **_physics_run(arm, argv), "target_wall_s": 240}


def bench_legged_physics_rates(n_steps: int = 256) -> dict:
    """Legged robot: mj_step rate of step evaluation against plain mujoco.rollout (same
    model, initial states, controls, step counts and threads), and the support-polygon
    check's cost per physics step."""
    import numpy as np
    from mujoco import rollout

    from qdsega.tasks.legged.config import PRESETS, LeggedConfig
    from qdsega.tasks.legged.physics import LeggedPhysics

    physics = LeggedPhysics(LeggedConfig(),
                            evaluation_steps=PRESETS["paper"].qdsega.max_steps_per_trial)
    sim = physics.simulator
    rng = np.random.default_rng(0)
    before = rng.integers(1, 5, (n_steps, 12))
    before[: n_steps // 2] = 1  # half the steps from the initial stance, as trials start
    after = rng.integers(1, 5, (n_steps, 12))
    initial = np.stack([physics.rest_state(b) for b in before])
    out = {"benchmark": "legged physics: step evaluation and support check",
           "nthread": sim.config.nthread, "steps": n_steps, "timestep_s": sim.dt}
    for batch in (1, 64):
        sim.simulate(initial[:batch], before[:batch], after[:batch])  # warm the pool
        sim.batch.mj_steps = 0
        start = time.perf_counter()
        for i in range(0, n_steps, batch):
            sim.simulate(initial[i:i + batch], before[i:i + batch], after[i:i + batch])
        ours = sim.batch.mj_steps / (time.perf_counter() - start)
        # plain rollout of the same steps to the end of their first stage, its setpoints
        # made before the clock starts: what is timed is MuJoCo alone
        controls = []
        for i in range(0, n_steps, batch):
            b, a = before[i:i + batch], after[i:i + batch]
            ramp_end = max(sim.plan(x, y).end for x, y in zip(b, a, strict=True))
            n = int(np.ceil((ramp_end + sim.config.first_settle_s) / sim.dt)) + 1
            controls.append(np.stack([sim.control(x, y, n) for x, y in zip(b, a, strict=True)]))
        steps = 0
        start = time.perf_counter()
        for i, control in zip(range(0, n_steps, batch), controls, strict=True):
            rollout.rollout(sim.model, sim.batch.datas, initial[i:i + batch], control,
                            nstep=control.shape[1], persistent_pool=True)
            steps += control.shape[0] * control.shape[1]
        raw = steps / (time.perf_counter() - start)
        out[f"batch{batch}_mj_steps_per_s"] = round(ours)
        out[f"batch{batch}_rollout_mj_steps_per_s"] = round(raw)
        out[f"batch{batch}_ratio"] = round(ours / raw, 3)
    # the support check alone, on the robot standing on all 12 feet (every row is read,
    # and the hull has the most points)
    stand = sim.control(before[0], before[0], 500)[None]
    _, sensordata = rollout.rollout(sim.model, sim.batch.datas, initial[:8], stand, nstep=500,
                                    persistent_pool=True)
    held_up = sim.held_up(stand[0])
    sim.tumble_step(sensordata[0], held_up)  # compiled
    rows = 0
    start = time.perf_counter()
    for _ in range(20):
        for k in range(sensordata.shape[0]):
            fall = sim.tumble_step(sensordata[k], held_up)  # stops at a tumble: count what it read
            rows += fall + 1 if fall >= 0 else sensordata.shape[1]
    per_step = (time.perf_counter() - start) / rows
    out["mujoco_timers"] = mujoco_timers(sim.model, initial[:32], np.stack([
        sim.control(b, a, 120) for b, a in zip(before[:32], after[:32], strict=True)]))
    out["support_check_rows"] = rows
    out["support_check_us_per_physics_step"] = round(per_step * 1e6, 3)
    out["mj_step_us_per_physics_step"] = round(1e6 * sim.config.nthread / raw, 2)
    return out


def bench_legged_physics(preset: str, seed: int) -> dict:
    argv = ["--preset", preset, "--seed", str(seed), "--backend", "physics", "--quiet"]
    return {"benchmark": "legged paper schedule, physics backend", "preset": preset,
            "seed": seed, "generations": 200, "trials_per_generation": 10_000,
            **_physics_run(legged, argv), "target_wall_s": 780}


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
    args = p.parse_args(argv)
    which = [w for w in args.which.split(",") if w]
    known = ("arm", "legged", "physics-rates", "legged-physics-rates", "arm-physics",
             "legged-physics", "compare-arm", "compare-legged", "sweep")
    if not which or any(w not in known for w in which):
        p.error(f"--which takes {', '.join(known)}, got {args.which!r}")
    if args.preset not in arm.PRESETS and any(w.startswith("arm") for w in which):
        p.error(f"--preset {args.preset} is the legged robot's only: leave arm out of --which")
    result = {"machine": {"cpus": os.cpu_count(), "processor": platform.processor()},
              "versions": versions()}
    if "arm" in which:
        result["arm"] = bench_arm(args.case, args.preset, args.seed)
    if "legged" in which:
        result["legged"] = bench_legged(args.preset, args.seed)
    if "physics-rates" in which:
        result["physics_rates"] = bench_arm_physics_rates()
    if "legged-physics-rates" in which:
        result["legged_physics_rates"] = bench_legged_physics_rates()
    if "arm-physics" in which:
        result["arm_physics"] = bench_arm_physics(args.case, args.preset, args.seed)
    if "legged-physics" in which:
        result["legged_physics"] = bench_legged_physics(args.preset, args.seed)
    if "sweep" in which:
        result["sweep"] = bench_sweep()
    for robot in ("arm", "legged"):
        if f"compare-{robot}" in which:
            result[f"compare_{robot}"] = bench_compare_models(robot)
    args.out.mkdir(parents=True, exist_ok=True)
    write_json(args.out / "benchmark.json", result)
    for name, r in result.items():
        if name in ("machine", "versions"):
            continue
        print(f"{r['benchmark']}: " + ", ".join(f"{k} {v}" for k, v in r.items()
                                                 if k != "benchmark"))
    print(before_and_now(result))
    return 0


def before_and_now(result: dict) -> str:
    """The figures of ``BEFORE`` that this benchmark measured, beside what it measured."""
    lines = ["| benchmark | figure | before | now | target |", "| --- | --- | --- | --- | --- |"]
    for (name, field), (before, target) in BEFORE.items():
        if name in result and field in result[name]:
            lines.append(f"| {result[name]['benchmark']} | {field} | "
                         f"{'-' if before is None else before} | {result[name][field]} | "
                         f"{'-' if target is None else target} |")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
