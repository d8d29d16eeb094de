"""The legged robot's two backends side by side: transitions, calibration and transfer.

A *transition* is one step (leg states before -> after, 1-4) of one body. On the minimal
model (7)-(16) it moves the body ``du`` along its heading and turns it ``dtheta``; it
tumbles if the centre of gravity lies outside the polygon of the feet down *after* the
step. In physics (``LeggedPhysics``) the same step runs from the stance at rest; it moves
the torso (forward, left, turn) in its start frame, and it tumbles if the support rule
(``qdsega.tasks.legged.support``) fires at any physics step of it. ``transition_rows``
puts both side by side, one row a transition.

*Calibration* fits the minimal model's open constants (``v``, ``c_u``, ``c_theta``; ``u``
stays the unit of force, since (7)-(13) only know ``c_u u``, ``c_u v``, ``c_theta u`` and
``c_theta v``) to the physics rows by least squares: for each ``v`` on a grid the best
``c_u`` and ``c_theta`` are linear, closed form; the ``v`` of least error wins.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable
from typing import Any

import numpy as np

from qdsega.geometry import hull_margin
from qdsega.sim.cache import transition_key
from qdsega.tasks.legged.config import N_LEGS, LeggedConfig
from qdsega.tasks.legged.gait import balanced_gaits
from qdsega.tasks.legged.minimal import side_forces, support_stable
from qdsega.tasks.legged.support import TUMBLE_KINDS
from qdsega.tasks.legged.task import LeggedTask, broken_mask, foot_positions

Pair = tuple[tuple[int, ...], np.ndarray, np.ndarray, str]  # body, before, after, source


def random_pairs(rng: np.random.Generator, n: int, broken_legs: tuple[int, ...]) -> list[Pair]:
    """``n`` random steps with about half the legs planted (state 1 before and after), as
    in the cache's test; broken legs keep the initial state."""
    out = []
    broken = broken_mask(broken_legs)
    for _ in range(n):
        before = rng.integers(1, 5, N_LEGS)
        after = rng.integers(1, 5, N_LEGS)
        planted = (rng.random(N_LEGS) < 0.5) | broken
        before[planted] = after[planted] = 1
        out.append((broken_legs, before, after, "random"))
    return out


def family_pairs(config: LeggedConfig, broken_legs: tuple[int, ...], n_steps: int) -> list[Pair]:
    """Every distinct step of the minimal model's optimal family (``gait.balanced_gaits``),
    chained from the initial stance."""
    task = LeggedTask.minimal(config, broken_legs, evaluation_steps=n_steps)
    start = task.initial_state + 1
    return distinct([(broken_legs, b, a, "family")
                     for _, targets in balanced_gaits(task, n_steps)
                     for b, a in chain_pairs(task.reach(targets - 1) + 1, start)])


def chain_pairs(legs: np.ndarray, start: np.ndarray) -> Iterable[tuple[np.ndarray, np.ndarray]]:
    """The steps of reached leg states ``(n, 12)`` followed from ``start``."""
    before = np.vstack([start, legs[:-1]])
    return zip(before, legs, strict=True)


def distinct(pairs: list[Pair]) -> list[Pair]:
    seen, out = set(), []
    for body, before, after, source in pairs:
        key = (body, tuple(before), tuple(after))
        if key not in seen:
            seen.add(key)
            out.append((body, np.asarray(before), np.asarray(after), source))
    return out


def minimal_step(config: LeggedConfig, broken_legs: tuple[int, ...], before: np.ndarray,
                 after: np.ndarray) -> dict[str, float]:
    """The minimal model's answer for one step, in the body frame at its start."""
    broken = broken_mask(broken_legs)
    hip_x, foot_y, side = foot_positions(config)
    f_l, f_r = side_forces(np.asarray(before), np.asarray(after), side, broken, config.u,
                           config.v)
    forward = (after == 1) | (after == 3)
    down = ((after == 1) | (after == 2)) & ~broken
    foot_x = hip_x + np.where(forward, config.swing, -config.swing)
    return {"dx": config.c_u * (f_l + f_r), "dy": 0.0, "dtheta": config.c_theta * (f_r - f_l),
            "tumbled": int(not support_stable(after[None], broken, config)[0]),
            "support_margin": float(hull_margin(foot_x[down], foot_y[down], 0.0, 0.0))}


def physics_steps(physics: Any, pairs: list[Pair]) -> list[dict[str, Any]]:
    """Each step in MuJoCo from its stance at rest (``LeggedPhysics``), as a row."""
    from qdsega.tasks.legged.simulator import body_delta, torso_pose

    sim = physics.simulator
    before = np.array([b for _, b, _, _ in pairs])
    after = np.array([a for _, _, a, _ in pairs])
    physics.rest(list(before))
    initial = np.stack([physics.rest_state(b) for b in before])
    fell = [physics.stances[transition_key(b)][1] for b in before]
    out = []
    for init, res, stance_fell in zip(initial, sim.simulate(initial, before, after), fell,
                                      strict=True):
        dx, dy, dth = body_delta(torso_pose(init, sim.root_qpos),
                                 torso_pose(res.end_state, sim.root_qpos))
        out.append({"dx": dx, "dy": dy, "dtheta": dth,
                    "tumbled": int(res.tumbled or stance_fell), "reason": res.reason.name,
                    "fall_s": res.fall_time, "fall_kind": TUMBLE_KINDS[res.fall_kind],
                    "duration_s": res.duration, "stance_fell": int(stance_fell)})
    return out


def transition_rows(config: LeggedConfig, pairs: list[Pair], physics_for: Any
                    ) -> list[dict[str, Any]]:
    """One row a pair: its source and body, both states, both backends' answers.

    ``physics_for(body)`` gives the ``LeggedPhysics`` of a body (broken legs).
    """
    rows = []
    for body in dict.fromkeys(p[0] for p in pairs):
        group = [p for p in pairs if p[0] == body]
        phys = physics_steps(physics_for(body), group)
        for (_, before, after, source), ph in zip(group, phys, strict=True):
            mini = minimal_step(config, body, before, after)
            rows.append({"source": source, "broken_legs": ",".join(map(str, body)),
                         "before": "".join(map(str, before)), "after": "".join(map(str, after)),
                         **{f"minimal_{k}": v for k, v in mini.items()},
                         **{f"physics_{k}": v for k, v in ph.items()}})
    return rows


# -- calibration --------------------------------------------------------------------------
def _counts(rows: list[dict[str, Any]]) -> np.ndarray:
    """``(n, 2, 2)`` per row and side: (u-drive n12 - n21, resisting n11 + n22)."""
    out = np.zeros((len(rows), 2, 2))
    side = np.arange(N_LEGS) % 2  # 0 left (odd legs), 1 right
    for k, r in enumerate(rows):
        b = np.array([int(c) for c in r["before"]])
        a = np.array([int(c) for c in r["after"]])
        work = ~broken_mask(tuple(int(x) for x in r["broken_legs"].split(",") if x))
        for s in (0, 1):
            m = work & (side == s)
            out[k, s, 0] = np.sum(m & (b == 1) & (a == 2)) - np.sum(m & (b == 2) & (a == 1))
            out[k, s, 1] = np.sum(m & (((b == 1) & (a == 1)) | ((b == 2) & (a == 2))))
    return out


def _side_force(drive: np.ndarray, resist: np.ndarray) -> np.ndarray:
    """(9) with u = 1: nothing while the resistance holds, else the excess."""
    return np.where(np.abs(drive) <= resist, 0.0, drive - np.sign(drive) * resist)


def fit_minimal(rows: list[dict[str, Any]], *, v_grid: np.ndarray | None = None
                ) -> dict[str, float]:
    """Least-squares ``v``, ``c_u``, ``c_theta`` (``u`` = 1) of the minimal model to the
    physics answers of ``rows`` (those that neither tumbled nor failed)."""
    rows = [r for r in rows if not r["physics_tumbled"] and r["physics_reason"] == "REACHED"]
    if len(rows) < 3:
        raise ValueError("calibration needs at least 3 steps that stand in physics")
    counts = _counts(rows)
    dx = np.array([r["physics_dx"] for r in rows])
    dth = np.array([r["physics_dtheta"] for r in rows])
    sx, st = max(dx.std(), 1e-12), max(dth.std(), 1e-12)
    best = None
    for v in (np.arange(0.0, 3.0001, 0.01) if v_grid is None else v_grid):
        f = _side_force(counts[:, :, 0], v * counts[:, :, 1])
        total, moment = f[:, 0] + f[:, 1], f[:, 1] - f[:, 0]
        # each a one-dimensional least squares; the minimal model's domain (c_u, c_theta
        # >= 0) is a bound, and a convex quadratic's minimum on a half-line is its clip
        c_u = max(float(total @ dx / (total @ total)), 0.0) if total @ total > 0 else 0.0
        c_th = max(float(moment @ dth / (moment @ moment)), 0.0) if moment @ moment > 0 else 0.0
        err = np.mean(((c_u * total - dx) / sx) ** 2) + np.mean(((c_th * moment - dth) / st) ** 2)
        if best is None or err < best[0]:
            best = (err, float(v), c_u, c_th)
    if best[2] <= 0:
        raise ValueError(f"calibration: the {len(rows)} steps that stand in physics do not "
                         "move forward with the drive force (c_u would be <= 0)")
    return {"u": 1.0, "v": best[1], "c_u": best[2], "c_theta": best[3], "n_rows": len(rows)}


def calibrated(config: LeggedConfig, fit: dict[str, float]) -> LeggedConfig:
    return dataclasses.replace(config, u=1.0, v=fit["v"], c_u=fit["c_u"],
                               c_theta=fit["c_theta"])


def errors(rows: list[dict[str, Any]], config: LeggedConfig) -> dict[str, Any]:
    """Minimal (under ``config``) against physics on ``rows``: mean and 95th percentile of
    the absolute dx [m], dy [m], dtheta [deg] of the steps that stand in both, and the
    tumble verdicts' confusion matrix over all."""
    out: dict[str, Any] = {"n": len(rows)}
    mini = [minimal_step(config, tuple(int(x) for x in r["broken_legs"].split(",") if x),
                         np.array([int(c) for c in r["before"]]),
                         np.array([int(c) for c in r["after"]])) for r in rows]
    both = [(m, r) for m, r in zip(mini, rows, strict=True)
            if not m["tumbled"] and not r["physics_tumbled"] and r["physics_reason"] == "REACHED"]
    for q, scale in (("dx", 1.0), ("dy", 1.0), ("dtheta", 180.0 / math.pi)):
        e = np.array([abs(m[q] - r[f"physics_{q}"]) * scale for m, r in both])
        out[q] = {"mean": float(e.mean()) if e.size else None,  # None: no such step
                  "p95": float(np.percentile(e, 95)) if e.size else None}
    confusion = {"both_stand": 0, "both_tumble": 0, "minimal_only_tumbles": 0,
                 "physics_only_tumbles": 0}
    for m, r in zip(mini, rows, strict=True):
        key = {(0, 0): "both_stand", (1, 1): "both_tumble", (1, 0): "minimal_only_tumbles",
               (0, 1): "physics_only_tumbles"}[(int(m["tumbled"]), int(r["physics_tumbled"]))]
        confusion[key] += 1
    out["tumble_verdicts"] = confusion
    out["verdict_agreement"] = (confusion["both_stand"] + confusion["both_tumble"]) / max(
        len(rows), 1)
    out["standing_in_both"] = len(both)
    return out
