"""The 10-link arm's lower agents in MuJoCo: position servos, their moves and verdicts.

Lower agents. Each joint has a MuJoCo position servo (``models/arm10``). For an action the
servos' setpoints ramp toward the desired angles at the stepping motors' common angular
velocity (each stops at its target); a lower agent reports *reached* when its joint is
within ``tolerance_deg`` of the target and turns slower than ``velocity_tolerance``, after
its ramp has ended. The verdicts otherwise (``SATURATED``, ``TIMEOUT``, ``DIVERGED``) and
the simulation of each move until its verdict is known are the shared layer's
(``qdsega.sim.rollout``).

The physics backend that caches these moves is ``qdsega.tasks.arm.physics``.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from qdsega.layered import LowerAgentReason
from qdsega.sim.models import load_mjcf
from qdsega.sim.rollout import BatchRollout, Progress, saturated
from qdsega.tasks.arm.config import ArmConfig, ArmPhysicsConfig
from qdsega.tasks.arm.servo import ramp, tracking_setpoints

ARM_Z = 0.05  # height of the arm's plane in the model [m]


def scene(arm: ArmConfig):
    """The scene as a PyMJCF model with the task's goal, orbit and radii applied."""
    root = load_mjcf("arm10")
    goal = root.find("site", "goal")
    goal.pos = [arm.goal_center[0], arm.goal_center[1], ARM_Z]
    goal.size = [arm.goal_radius, 0.002]
    root.find("numeric", "orbit").data = [arm.orbit_center[0], arm.orbit_center[1],
                                          arm.orbit_radius]
    root.find("geom", "obstacle").size = [arm.obstacle_radius]
    root.find("default", "arm_link").geom.size = [arm.link_radius]
    return root


def read_environment(model: mujoco.MjModel) -> dict[str, Any]:
    """Goal, orbit and radii as the compiled model holds them (the source of truth)."""
    goal = model.site("goal")
    orbit = model.numeric("orbit").data
    return {"goal_center": (float(goal.pos[0]), float(goal.pos[1])),
            "goal_radius": float(goal.size[0]),
            "orbit_center": (float(orbit[0]), float(orbit[1])), "orbit_radius": float(orbit[2]),
            "obstacle_radius": float(model.geom("obstacle").size[0]),
            "link_radius": float(model.geom("link1").size[0])}


@dataclass
class Transition:
    """One simulated move: samples of the joint angles, and the lower agents' answer."""

    times: np.ndarray  # (k,) from 0 to the end of the move
    angles: np.ndarray  # (k, n_joints)
    reason: LowerAgentReason
    duration: float  # when every lower agent had arrived (or the timeout)


class TransitionSimulator:
    """Moves of the arm in MuJoCo, many at a time (``qdsega.sim.rollout.BatchRollout``)."""

    def __init__(self, model: mujoco.MjModel, arm: ArmConfig, config: ArmPhysicsConfig) -> None:
        # the moves are simulated with the arm alone: the obstacle's geom does not collide
        # here (its first touch ends a trial and is found by the trial loop, see above)
        config.check_sample_interval(model.opt.timestep)
        model = copy.copy(model)
        if config.timestep_s is not None:
            model.opt.timestep = config.timestep_s
        obstacle = model.geom("obstacle").id
        model.geom_contype[obstacle] = 0
        model.geom_conaffinity[obstacle] = 0
        if config.servo_profile == "tracking":
            # the feedforward setpoint runs ahead of the joint's range while the joint
            # approaches its limit (the joint's own range still holds it)
            model.actuator_ctrllimited[:] = 0
            model.actuator_forcerange[:] = [-config.tracking_force_limit,
                                            config.tracking_force_limit]
        self.model = model
        self.arm = arm
        self.config = config
        self.batch = BatchRollout(model, nthread=config.nthread,
                                  chunk_steps=config.check_every_steps)
        self.joint_qpos = np.array([model.jnt_qposadr[model.joint(f"joint{k}").id]
                                    for k in range(1, arm.n_links + 1)])
        self.force_limit = model.actuator_forcerange[:, 1].copy()
        self.scratch = mujoco.MjData(model)  # the feedforward's inverse dynamics
        self.force_sensor = np.array([model.sensor_adr[model.sensor(f"force{k}").id]
                                      for k in range(1, arm.n_links + 1)])

    def setpoints(self, q0: np.ndarray, q1: np.ndarray, times: np.ndarray) -> np.ndarray:
        """``(len(times), n_joints)`` the servos' controls of the move ``q0 -> q1``, step k's
        acting from ``times[k]`` (``ArmPhysicsConfig.servo_profile``, ``servo``)."""
        if self.config.servo_profile == "ramp":
            return ramp(q0, q1, self.arm.joint_speed, times)
        return tracking_setpoints(self.model, self.scratch, self.joint_qpos, q0, q1,
                                  self.arm.joint_speed, self.config.accel_time_s, times,
                                  self.batch.dt,
                                  dynamics_every=self.config.feedforward_every_steps)

    def initial_state(self, q0: np.ndarray) -> np.ndarray:
        """``(nstate,)`` the arm at rest at the angles ``q0``, time 0."""
        data = self.batch.datas[0]
        mujoco.mj_resetData(self.model, data)
        data.qpos[self.joint_qpos] = q0
        mujoco.mj_forward(self.model, data)
        return self.batch.state(data)

    def simulate(self, q0s: np.ndarray, q1s: np.ndarray) -> list[Transition]:
        """Simulate the moves ``q0s[i] -> q1s[i]`` ``(n, n_joints)`` from rest, each alone
        until its verdict is known (``BatchRollout.staged``), so its result does not depend
        on its batch."""
        cfg = self.config
        omega, dt = self.arm.joint_speed, self.batch.dt
        ramps = np.abs(q1s - q0s).max(axis=1) / omega
        first = np.ceil((ramps + min(cfg.first_settle_s, cfg.settle_timeout_s)) / dt)
        first = first.astype(int) + 1
        total = np.ceil((ramps + cfg.settle_timeout_s) / dt).astype(int) + 1
        times = np.arange(int(total.max())) * dt  # control of step k acts from time k dt
        control = np.stack([self.setpoints(q0, q1, times)
                            for q0, q1 in zip(q0s, q1s, strict=True)])
        initial = np.stack([self.initial_state(q0) for q0 in q0s])
        nq, nv = self.model.nq, self.model.nv
        qpos_col, qvel_col = 1 + self.joint_qpos, np.arange(1 + nq, 1 + nq + nv)
        tolerance = math.radians(cfg.tolerance_deg)
        seen = Progress(len(q0s))

        def done(i: int, st: np.ndarray, sd: np.ndarray) -> bool:
            # arrived: past the ramp (t >= ramp - 1e-12, from time 0), every joint within
            # tolerance of its target and every joint at rest; or the physics failed
            seen.scan(i, st, 0.0, 0.0, 0.0, ramps[i] - 1e-12, qpos_col, q1s[i], tolerance,
                      qvel_col, cfg.velocity_tolerance, -1, 0.0)
            return seen.done(i)

        # nothing can be known before the ramp ends but a failure, which is rare: the
        # first check comes there
        runs = self.batch.staged(initial, control, first_steps=first, total_steps=total,
                                 done=done, first_check=np.floor(ramps / dt).astype(int))
        out = []
        for i, (st, sd) in enumerate(runs):
            end, reason = self.batch.verdict(
                *seen.rows(i, len(st)),
                lambda row, sd=sd: saturated(sd[row], self.force_sensor, self.force_limit,
                                             cfg.saturation_fraction))
            keep = np.append(np.arange(cfg.record_every - 1, end, cfg.record_every), end)
            qpos = st[:, 1:][:, self.joint_qpos]
            out.append(Transition(times=np.concatenate([[0.0], st[keep, 0]]),
                                  angles=np.concatenate([q0s[i][None], qpos[keep]]),
                                  reason=reason, duration=float(st[end, 0])))
        return out
