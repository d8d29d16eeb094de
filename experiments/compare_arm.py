"""``compare_models --robot arm``: the arm's moves, calibration, and policy transfer."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from qdsega.config import from_record
from qdsega.io import read_csv, read_json, read_npz, write_csv
from qdsega.layered import Outcome
from qdsega.rundir import with_added
from qdsega.tasks.arm.config import ADDED_LATER, PRESETS, ArmConfig, ArmPhysicsConfig
from qdsega.tasks.arm.crosscheck import (
    calibrated,
    errors,
    fit_timing,
    move_rows,
    policy_subset,
    random_pairs,
)
from qdsega.tasks.arm.task import ArmTask

if TYPE_CHECKING:
    from qdsega.tasks.arm.physics import ArmPhysics


def arm_config(record: dict[str, Any]) -> ArmConfig:
    return from_record(ArmConfig, record)


def learned_physics_config(section: dict[str, Any]) -> ArmPhysicsConfig:
    """The physics a run learned on, from its ``config.json`` section: a field the run
    predates takes the value every run before it had (``ADDED_LATER``), not today's
    default, which may differ; a field of a later version is dropped."""
    return from_record(ArmPhysicsConfig, with_added({"physics": section}, ADDED_LATER)["physics"],
                       known_only=True)


def saved_policies(runs: list[Path]) -> list[dict[str, Any]]:
    """The policies (states, actions, Q-table) the runs saved: at recorded generations
    (``episodes/genNNN.policy.npz``) and, with a kept Q-table, at the last (checkpoint)."""
    out = []
    for run in runs:
        config = read_json(run / "config.json")
        if config.get("experiment") != "arm_environment_change":
            raise ValueError(f"--runs {run} is not an arm run")
        exp = config["experiment_config"]
        found = {int(p.name[3:6]): read_npz(p) for p in sorted(
            (run / "episodes").glob("gen*.policy.npz"))}  # qdsega.policy
        ck = run / "checkpoint.npz"
        if ck.exists() and "mem_q" in (ck_data := read_npz(ck)):
            # the state after its last generation done (a run may have stopped early)
            last = int(ck_data["generation"])
            found.setdefault(last, {"states": ck_data["mem_states"],
                                    "actions": ck_data["mem_actions"], "q": ck_data["mem_q"]})
        for gen, pol in sorted(found.items()):
            section = "arm_before" if gen <= exp["generations_before"] else "arm_after"
            # a physics run is judged on the physics it learned on (its time step, its
            # servo profile), a minimal run on the comparison's
            learned_physics = (learned_physics_config(config["physics"])
                               if exp["backend"] == "physics" and "physics" in config else None)
            out.append({"run": run, "generation": gen, "backend": exp["backend"],
                        "preset": config["preset"]["name"], "case": exp["case"],
                        "arm": arm_config(config[section]), "physics": learned_physics,
                        "max_steps": config["qdsega"]["max_steps_per_trial"],
                        **pol})
    return out


def episode_pairs(runs: list[Path]) -> list[tuple]:
    """Every move of the runs' recorded greedy episodes."""
    out = []
    for run in runs:
        for path in sorted((run / "episodes").glob("gen*.json")):
            poses = np.array(read_json(path)["poses_genes"], dtype=np.int64)
            out += [(b, a, f"episode:{run.name}:{path.stem}") for b, a in
                    zip(poses[:-1], poses[1:], strict=True) if not np.array_equal(b, a)]
    return out


def transfer_rows(policies: list[dict[str, Any]], fit: dict[str, float],
                  physics: ArmPhysicsConfig) -> list[dict[str, Any]]:
    """Each saved policy's greedy success over the 20 obstacle phases on every backend: on
    physics with the run's own physics settings where it learned on physics (its
    ``physics.timestep_s`` among them), else with ``physics``."""
    out = []
    for pol in policies:
        steps = pol["max_steps"]  # the run's (its preset's name may carry overrides)
        on_physics = pol["physics"] if pol.get("physics") is not None else physics
        tasks = {"minimal": ArmTask.minimal(pol["arm"], evaluation_steps=steps),
                 "minimal_calibrated": ArmTask.minimal(calibrated(pol["arm"], fit),
                                                       evaluation_steps=steps),
                 "physics": ArmTask.physics(pol["arm"], on_physics, evaluation_steps=steps)}
        for name, task in tasks.items():
            subset = policy_subset(pol["states"], pol["actions"], task)
            episodes, _ = task.greedy_episodes(subset, pol["q"])
            out.append({"run": pol["run"].name, "case": pol["case"], "preset": pol["preset"],
                        "learned_on": pol["backend"], "generation": pol["generation"],
                        "evaluated_on": name, "policy": "Q-table (closed loop)",
                        "physics_timestep_s": (on_physics.timestep_s if name == "physics"
                                               else None),
                        "physics_servo_profile": (on_physics.servo_profile
                                                  if name == "physics" else None),
                        "greedy_success_rate": float(np.mean(
                            [e.outcome == Outcome.GOAL for e in episodes]))})
    return out


def servo_tracking(physics: ArmPhysics, config: ArmConfig, seed: int) -> dict[str, Any]:
    """The servos against the stepping motors on 20 moves (every joint 0 -> 40 deg, and 19
    random ones), per joint (``qdsega.tasks.arm.servo.tracking_table``)."""
    from qdsega.tasks.arm.servo import tracking_moves, tracking_table
    from qdsega.tasks.arm.task import gene_angles

    sim = physics.simulator
    moves = tracking_moves(np.random.default_rng(seed), 19, n_joints=config.n_links,
                           gene_angles=lambda g: gene_angles(g, config),
                           gene_symbols=config.gene_symbols)
    table = tracking_table(sim.model, sim.joint_qpos, moves, sim.setpoints,
                           omega=config.joint_speed,
                           tolerance=math.radians(physics.config.tolerance_deg),
                           velocity_tolerance=physics.config.velocity_tolerance)
    return {k: [round(float(x), 4) for x in v] for k, v in table.items()}


def figures(rows: list[dict[str, Any]], fit: dict[str, float], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    (out / "figures").mkdir(parents=True, exist_ok=True)
    ok = [r for r in rows if r["physics_reason"] == "REACHED"]
    travel = np.array([float(r["travel_deg"]) for r in ok])
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.3))
    axes[0].scatter(travel, [float(r["physics_duration_s"]) for r in ok], s=8, label="physics")
    axes[0].scatter(travel, [float(r["minimal_duration_s"]) for r in ok], s=8,
                    label="minimal (stepping motors)")
    grid = np.linspace(0, travel.max() if travel.size else 1, 50)
    axes[0].plot(grid, grid / fit["joint_speed_deg_s"] + fit["settle_time_s"], "k--",
                 label="calibrated minimal")
    axes[0].set_xlabel("largest joint travel [deg]")
    axes[0].set_ylabel("move duration [s]")
    axes[0].legend()
    axes[1].scatter(travel, [float(r["physics_max_lag_deg"]) for r in ok], s=8)
    axes[1].set_xlabel("largest joint travel [deg]")
    axes[1].set_ylabel("servo lag behind the stepping motor [deg]")
    fig.suptitle("One move on both backends")
    fig.tight_layout()
    fig.savefig(out / "figures" / "moves.png", dpi=110)
    plt.close(fig)


def compare(args: argparse.Namespace) -> dict[str, Any]:
    from experiments.compare_models import simulate_in_chunks
    from qdsega.tasks.arm.physics import ArmPhysics

    config = PRESETS["paper"].arm
    task = ArmTask.minimal(config, evaluation_steps=1)
    policies = saved_policies(args.runs)
    pairs = random_pairs(np.random.default_rng(args.seed), args.random, task)
    pairs += episode_pairs(args.runs)
    physics_config = ArmPhysicsConfig(servo_profile=args.servo_profile)
    physics = ArmPhysics(config, physics_config)
    args.out.mkdir(parents=True, exist_ok=True)
    rows = simulate_in_chunks(pairs, lambda chunk: move_rows(config, chunk, physics), args.out,
                              resume=args.resume, quiet=args.quiet)
    write_csv(args.out / "transitions.csv", rows)
    rows = read_csv(args.out / "transitions.csv")
    split = np.random.default_rng(args.seed + 1).permutation(len(rows))
    train = [rows[i] for i in split[: len(rows) // 2]]
    held_out = [rows[i] for i in split[len(rows) // 2:]]
    fit = fit_timing(train)
    summary: dict[str, Any] = {
        "robot": "arm", "transitions": len(rows), "servo_profile": args.servo_profile,
        "servo_tracking": servo_tracking(physics, config, args.seed),
        "sources": {s: sum(1 for r in rows if r["source"].split(":")[0] == s)
                    for s in ("random", "episode")},
        "calibration": {"fit": fit, "trained_on": len(train), "held_out": len(held_out),
                        "held_out_before": errors(held_out, config),
                        "held_out_after": errors(held_out, calibrated(config, fit))},
        "lag_deg": {"mean": float(np.mean([float(r["physics_max_lag_deg"]) for r in rows])),
                    "max": float(np.max([float(r["physics_max_lag_deg"]) for r in rows]))},
    }
    if policies:
        moved = transfer_rows(policies, fit, physics_config)
        write_csv(args.out / "transfer.csv", moved)
        summary["transfer"] = moved
    figures(rows, fit, args.out)
    return summary
