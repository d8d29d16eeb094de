"""Gaits run in MuJoCo: the physics reference speed, continuous runs and their videos."""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from qdsega.layered import LowerAgentReason
from qdsega.sim.rollout import STATE_SPEC
from qdsega.tasks.legged.physics import LeggedPhysics
from qdsega.tasks.legged.simulator import body_delta, torso_pose
from qdsega.tasks.legged.task import broken_mask, keep_broken


def reached(physics: LeggedPhysics, leg_states: np.ndarray) -> np.ndarray:
    """Desired leg states ``(n, 12)`` (1-4) as the body realises them: broken legs keep
    the initial state (``LeggedTask.reach``)."""
    return keep_broken(leg_states, broken_mask(physics.broken_legs),
                       physics.legged.initial_leg_state)


def initial_stance(physics: LeggedPhysics) -> np.ndarray:
    return np.full(12, physics.legged.initial_leg_state, dtype=np.int64)


def reference_gait(physics: LeggedPhysics) -> dict[str, Any]:
    """The minimal model's optimal gaits run in physics: the physics reference speed.

    Every gait of the minimal model's balanced optimal family (``gait.balanced_gaits``) is
    chained on cached steps from the initial stance; the reference is the one that goes
    farthest without a tumble or a lower-agent failure (``kind`` "measured"). Where none
    stands (in this model, legs 1 and 3 broken: each gait of the family has a step in which
    only two feet are on the ground during the swing, and the robot falls), the reference
    is the minimal bound for this body scaled by the intact body's measured efficiency
    (``kind`` "scaled"), and says so.
    """
    from qdsega.tasks.legged.gait import balanced_gaits
    from qdsega.tasks.legged.task import LeggedTask

    n = physics.evaluation_steps
    minimal = LeggedTask.minimal(physics.legged, physics.broken_legs, evaluation_steps=n)
    bound = minimal.optimal_distance_per_step()
    family = balanced_gaits(minimal, n)
    best, fallen = None, 0
    for _, targets in family:
        run = physics.chain(reached(physics, targets), initial_stance(physics))
        if run["stopped_at"] is not None:
            fallen += 1
        elif best is None or run["poses"][-1, 0] > best[1]["poses"][-1, 0]:
            best = (targets, run)
    ref: dict[str, Any] = {"minimal_distance_per_step": bound, "family_size": len(family),
                           "family_fallen": fallen}
    if best is not None:
        end = best[1]["poses"][-1]
        ref.update(kind="measured", targets=best[0], poses=best[1]["poses"],
                   distance_per_step=float(end[0]) / n, lateral_per_step=float(end[1]) / n)
    elif not physics.broken_legs:
        raise RuntimeError("no gait of the minimal model's optimal family stands in physics "
                           "with the intact body")
    else:
        intact = LeggedPhysics(physics.legged, (), physics.config, evaluation_steps=n).reference()
        efficiency = intact["distance_per_step"] / intact["minimal_distance_per_step"]
        ref.update(kind="scaled", efficiency=efficiency, distance_per_step=bound * efficiency)
    return ref


def continuous_run(physics: LeggedPhysics, leg_states: np.ndarray, *,
                   keep_states: bool = False, stop_at_tumble: bool = True) -> dict[str, Any]:
    """The desired leg states ``(n, 12)`` (1-4) as one continuous MuJoCo simulation.

    Each step starts where the last one ended (not from a settled stance, as cached steps
    do); the torso's poses after each step are measured relative to the settled initial
    stance, so they compare with ``LeggedPhysics.chain``. Returns the poses, the step it
    stopped at (a tumble or the lower agents' failure; None if neither) and, with
    ``keep_states``, every physics state. A step that tumbles ends where the support rule
    saw the fall, or with ``stop_at_tumble=False`` at the step's own end (a video shows the
    fall).
    """
    sim = physics.simulator
    legs = reached(physics, leg_states)
    before = initial_stance(physics)
    state = physics.rest_state(before)
    origin = torso_pose(state, sim.root_qpos)
    poses = [np.zeros(3)]
    trajectory = [state[None]]
    stopped = None
    for k, after in enumerate(legs):
        res = sim.simulate(state[None], before[None], after[None], keep_states=keep_states,
                           stop_at_tumble=stop_at_tumble)[0]
        state = res.end_state
        poses.append(np.array(body_delta(origin, torso_pose(state, sim.root_qpos))))
        if keep_states:
            trajectory.append(res.states)
        if res.tumbled or res.reason != LowerAgentReason.REACHED:
            stopped = k + 1
            break
        before = after
    out = {"poses": np.array(poses), "stopped_at": stopped}
    if keep_states:
        out["states"] = np.concatenate(trajectory)
    return out


def episode_frames(physics: LeggedPhysics, leg_states: np.ndarray, renderer, *,
                   fps: float = 25.0) -> tuple[list[np.ndarray], float]:
    """Frames of the desired leg states ``(n, 12)`` run continuously in MuJoCo.

    Returns the frames and their true rate (a whole number of physics steps per frame,
    nearest to ``fps``), so that the video plays in real time.
    """
    run = continuous_run(physics, leg_states, keep_states=True, stop_at_tumble=False)
    model = physics.model
    data = mujoco.MjData(model)
    every = max(1, round(1.0 / (fps * model.opt.timestep)))
    frames = []
    for row in run["states"][::every]:
        mujoco.mj_setState(model, data, row, STATE_SPEC)
        mujoco.mj_forward(model, data)
        frames.append(renderer.render(data))
    return frames, 1.0 / (every * model.opt.timestep)
