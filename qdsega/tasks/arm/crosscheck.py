"""The arm's two backends side by side: moves, calibration, and learned policies carried
from one backend to the other.

A *transition* is one move (joint angles q0 -> q1). The minimal model's stepping motors
turn every joint at the common speed and stop at the target; the move lasts
``max |dq| / omega``. In physics the servos track the same ramps with a lag and arrive
later; the move ends when every lower agent has arrived (``ArmPhysics``). For each move
both backends are also asked, for the obstacle starting at each of the 20 sector centres,
whether it touches the arm and whether the tip reaches the goal.

*Calibration* fits the minimal model's timing to the servos': a move of the largest joint
travel ``d`` lasts ``d / omega' + settle`` (``joint_speed_deg_s``, ``settle_time_s``), by
least squares on the physics moves that arrived.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from qdsega.subset import ClosedSubset
from qdsega.tasks.arm.config import ArmConfig
from qdsega.tasks.arm.contact import MET_GOAL, MET_OBSTACLE, joint_positions, pose_at
from qdsega.tasks.arm.kinematic import move
from qdsega.tasks.arm.task import ArmTask, arm_params, gene_angles

Pair = tuple[np.ndarray, np.ndarray, str]  # genes before, genes after, source


def random_pairs(rng: np.random.Generator, n: int, task: ArmTask) -> list[Pair]:
    """``n`` random moves between viable (not self-crossing) poses."""
    out: list[Pair] = []
    while len(out) < n:
        genes = rng.integers(0, task.config.gene_symbols, (2, task.config.n_links))
        if not task.is_lethal(genes).any():
            out.append((genes[0], genes[1], "random"))
    return out


def verdicts(code_of, phases: np.ndarray) -> tuple[str, str]:
    """For each phase, whether the move touches the obstacle and whether it reaches the
    goal, as two strings of 0 and 1 (one character a phase)."""
    codes = [code_of(p) for p in phases]
    return ("".join("1" if c == MET_OBSTACLE else "0" for c in codes),
            "".join("1" if c == MET_GOAL else "0" for c in codes))


def move_rows(config: ArmConfig, pairs: list[Pair], physics: Any) -> list[dict[str, Any]]:
    """One row a move: both backends' duration, the physics end error and lag, and the
    touch and goal verdicts over the 20 sector-centre obstacle phases."""
    from qdsega.tasks.arm.physics import ArmMoves

    task = ArmTask.minimal(config, evaluation_steps=1)
    prm = arm_params(config)
    phases = task.evaluation_phases()
    q0s = gene_angles(np.array([b for b, _, _ in pairs]), config)
    q1s = gene_angles(np.array([a for _, a, _ in pairs]), config)
    rows = []
    for (b, a, source), q0, q1, tr in zip(pairs, q0s, q1s, physics.simulator.simulate(q0s, q1s),
                                         strict=True):
        table = ArmMoves(np.array([0]), np.array([tr.times.size]), np.array([int(tr.reason)]),
                         np.array([tr.duration]), tr.times, tr.angles.astype(np.float32))
        m_touch, m_goal = verdicts(lambda p, q0=q0, q1=q1: _minimal_code(q0, q1, p, prm), phases)
        p_touch, p_goal = verdicts(lambda p, table=table: _physics_code(table, p, prm), phases)
        tip_end = joint_positions(tr.angles[-1], config.link_length)[-1]
        tip_target = joint_positions(q1, config.link_length)[-1]
        rows.append({
            "source": source, "before": "".join(map(str, b)), "after": "".join(map(str, a)),
            "travel_deg": float(np.degrees(np.abs(q1 - q0).max())),
            "minimal_duration_s": float(np.abs(q1 - q0).max() / config.joint_speed),
            "physics_duration_s": tr.duration, "physics_reason": tr.reason.name,
            "physics_tip_error_m": float(np.linalg.norm(tip_end - tip_target)),
            "physics_max_lag_deg": max_lag_deg(tr, q0, q1, config.joint_speed),
            "minimal_touch": m_touch, "physics_touch": p_touch,
            "minimal_goal": m_goal, "physics_goal": p_goal})
    return rows


def _minimal_code(q0, q1, phase, prm) -> int:
    from qdsega.layered import GOAL, PENALTY

    code = move(q0, q1, phase, prm)[0]
    return MET_OBSTACLE if code == PENALTY else MET_GOAL if code == GOAL else 0


def _physics_code(table, phase, prm) -> int:
    from qdsega.tasks.arm.physics import _end_in_goal, follow

    code, _ = follow(0, table, phase, prm)
    if code == 0 and not prm.goal_along_motion and _end_in_goal(0, table, prm):
        return MET_GOAL
    return int(code)


def max_lag_deg(tr: Any, q0: np.ndarray, q1: np.ndarray, omega: float) -> float:
    """Largest |servo angle - stepping motor's angle| at the same time over the move [deg]."""
    rates = np.full(q0.shape[0], omega)
    pose = np.empty_like(q0)
    worst = 0.0
    for t, q in zip(tr.times, tr.angles, strict=True):
        pose_at(q0, q1, rates, float(t), pose)
        worst = max(worst, float(np.abs(q - pose).max()))
    return math.degrees(worst)


def fit_timing(rows: list[dict[str, Any]]) -> dict[str, float]:
    """Least-squares ``joint_speed_deg_s`` and ``settle_time_s`` of the stepping motors to
    the physics moves of ``rows`` that arrived (and moved)."""
    ok = [r for r in rows if r["physics_reason"] == "REACHED" and float(r["travel_deg"]) > 0]
    if len(ok) < 3:
        raise ValueError("calibration needs at least 3 physics moves that arrived")
    travel = np.array([float(r["travel_deg"]) for r in ok])
    duration = np.array([float(r["physics_duration_s"]) for r in ok])
    slope, settle = np.linalg.lstsq(np.stack([travel, np.ones_like(travel)], axis=1), duration,
                                    rcond=None)[0]
    return {"joint_speed_deg_s": float(1.0 / slope), "settle_time_s": float(max(settle, 0.0)),
            "n_rows": len(ok)}


def calibrated(config: ArmConfig, fit: dict[str, float]) -> ArmConfig:
    return dataclasses.replace(config, joint_speed_deg_s=fit["joint_speed_deg_s"],
                               settle_time_s=fit["settle_time_s"])


def errors(rows: list[dict[str, Any]], config: ArmConfig) -> dict[str, Any]:
    """The minimal model (under ``config``) against physics: duration error (mean and 95th
    percentile of |physics - minimal|, moves that arrived), the physics tip error, and the
    share of (move, phase) whose touch and goal verdicts agree."""
    ok = [r for r in rows if r["physics_reason"] == "REACHED"]
    dur = np.array([abs(float(r["physics_duration_s"]) - (
        float(r["travel_deg"]) / config.joint_speed_deg_s + config.settle_time_s)) for r in ok])
    tip = np.array([float(r["physics_tip_error_m"]) for r in ok])
    prm = arm_params(config)
    phases = ArmTask.minimal(config, evaluation_steps=1).evaluation_phases()
    touch_agree = goal_agree = total = 0
    for r in rows:
        q0 = gene_angles(np.array([int(c) for c in r["before"]]), config)
        q1 = gene_angles(np.array([int(c) for c in r["after"]]), config)
        touch, goal = verdicts(lambda p, q0=q0, q1=q1: _minimal_code(q0, q1, p, prm), phases)
        touch_agree += sum(x == y for x, y in zip(touch, r["physics_touch"], strict=True))
        goal_agree += sum(x == y for x, y in zip(goal, r["physics_goal"], strict=True))
        total += len(phases)

    def stats(e):
        return {"mean": float(e.mean()) if e.size else None,  # None: no such move
                "p95": float(np.percentile(e, 95)) if e.size else None}

    return {"n": len(rows), "arrived": len(ok), "duration_s": stats(dur), "tip_m": stats(tip),
            "touch_agreement": touch_agree / max(total, 1),
            "goal_agreement": goal_agree / max(total, 1)}


def policy_subset(states: np.ndarray, actions: np.ndarray, task: ArmTask) -> ClosedSubset:
    """The closed subset of a saved policy (its states and actions; copies unknown: 1)."""
    reached = task.reach(actions)
    index = {tuple(s): i for i, s in enumerate(np.asarray(states).tolist())}
    next_state = np.array([index[tuple(r)] for r in reached.tolist()], dtype=np.int64)
    n = len(actions)
    return ClosedSubset(np.asarray(actions, np.int64), np.arange(n), np.ones(n, np.int64),
                        np.asarray(states, np.int64), next_state)
