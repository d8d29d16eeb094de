"""The arm's minimal model: ideal stepping motors as the lower agents (paper 3.1.2).

All joints move toward their desired angles at one common constant angular velocity; each
stops when it arrives; the step ends when the last one arrives, after ``max_k |dq_k| /
omega``. A motor can only fail (a lower-agent penalty) on a desired angle outside its
range, which the gene range never asks for; the path exists so the penalty is tested.

The obstacle moves on its orbit during the step; touching and the goal are tested
continuously over the motion (``qdsega.tasks.arm.contact.sweep``, conservative
advancement: no tunnelling).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from numba import njit

from qdsega.layered import (
    CONTINUE,
    GOAL,
    LOWER_AGENT_PENALTY,
    OUT_OF_RANGE,
    PENALTY,
    REACHED,
)
from qdsega.subset import ClosedSubset
from qdsega.tasks.arm.config import ArmConfig
from qdsega.tasks.arm.contact import (
    MET_GOAL,
    MET_NOTHING,
    MET_OBSTACLE,
    ArmParams,
    pose_at,
    sweep,
)
from qdsega.tasks.arm.task import gene_angles, observe_sector


class StepperData(NamedTuple):
    """What the stepping-motor step kernel reads."""

    angles: np.ndarray  # (n_states, n_joints) joint angles of the closed subset's states
    next_state: np.ndarray  # (n_actions,) the state each action leads to
    params: ArmParams


@njit(cache=True)
def stepping_motors(q0: np.ndarray, q1: np.ndarray, omega: float,
                    limit: float) -> tuple[float, int, int]:
    """The lower agents' answer: (duration of the move, reason code, failing joint or -1)."""
    duration = 0.0
    for k in range(q0.shape[0]):
        if abs(q1[k]) > limit + 1e-12:
            return 0.0, OUT_OF_RANGE, k
        duration = max(duration, abs(q1[k] - q0[k]) / omega)
    return duration, REACHED, -1


@njit(cache=True)
def move(q0, q1, phase0, prm):
    """Carry out one step; returns (outcome, time the step ended, phase then, motor reason).

    Touching is tested continuously over the motion (and over ``settle_time`` at rest after
    it), the goal where the step ends (``goal_test = end``) or along the way (``motion``).
    """
    omega = prm.joint_speed
    duration, reason, _ = stepping_motors(q0, q1, omega, prm.joint_limit)
    if reason != REACHED:
        return LOWER_AGENT_PENALTY, 0.0, phase0, reason
    rates = np.full(q0.shape[0], omega)
    settles = prm.settle_time > 0.0
    code, t = sweep(q0, q1, rates, 0.0, duration, phase0, prm, prm.goal_along_motion,
                    not settles)
    if code == MET_NOTHING and settles:  # at rest at the target while the obstacle moves on
        code, t = sweep(q1, q1, np.zeros(q0.shape[0]), duration, duration + prm.settle_time,
                        phase0, prm, prm.goal_along_motion, True)
    phase = phase0 + prm.obstacle_speed * t
    if code == MET_OBSTACLE:
        return PENALTY, t, phase, reason
    if code == MET_GOAL:
        return GOAL, t, phase, reason
    return CONTINUE, t, phase, reason


@njit(cache=True)
def stepper_step(data, s, a, s_next, env, rng):
    """The minimal model's step kernel: any data with the states' ``angles`` and ``params``
    (the physics backend's guess of a missing move, ``ArmPhysics.guess``, calls it too)."""
    prm = data.params
    code, _, phase, reason = move(data.angles[s], data.angles[s_next], env[0], prm)
    env[0] = phase
    e2 = observe_sector(data, env)
    if code == GOAL:
        return prm.goal_reward, code, e2, reason
    if code == PENALTY:
        return prm.collision_penalty, code, e2, reason
    if code == LOWER_AGENT_PENALTY:
        return prm.lower_agent_penalty, code, e2, reason
    return 0.0, code, e2, reason


class StepperMotors:
    """The arm's minimal backend: every transition computed in the kernel."""

    name = "minimal"

    def __init__(self, config: ArmConfig) -> None:
        self.config = config

    def step_kernel(self) -> Any:
        return stepper_step

    def data(self, subset: ClosedSubset, params: ArmParams) -> StepperData:
        return StepperData(gene_angles(subset.states, self.config), subset.next_state, params)

    def provide(self, data: StepperData, s: int, a: int) -> StepperData:
        raise RuntimeError("the minimal arm computes every transition in its kernel")

    def end_pose(self, data: StepperData, s: int, a: int, phase0: float) -> np.ndarray:
        """Joint angles where the move (s, a) from obstacle phase ``phase0`` ended."""
        q0, q1 = data.angles[s], data.angles[data.next_state[a]]
        _, t_end, _, _ = move(q0, q1, phase0, data.params)
        out = np.empty_like(q0)
        pose_at(q0, q1, np.full(q0.shape[0], data.params.joint_speed), t_end, out)
        return out

    def describe(self) -> dict[str, Any]:
        return {}
