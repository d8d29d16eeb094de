"""The arm's lower agents as servos: what each position servo is told along a move, and
how well it follows the stepping motor it stands in for.

The paper's stepping motors (3.1.2) turn every joint at one speed ``omega`` from the start
and stop at the target: joint k moves ``|dq_k|`` in ``|dq_k| / omega``. A MuJoCo position
servo (force ``kp (ctrl - q) - kv qdot``, clamped to its force range) can be told that
motion in two ways (``ArmPhysicsConfig.servo_profile``):

* ``ramp``: the setpoint is the stepping motor's angle. The servo lags behind it (it
  needs an error to push) and settles after the ramp has ended: up to 3.3 deg and 0.15 s
  (``models/arm10/README.md``).
* ``tracking``: the setpoint carries the feedforward a servo needs to follow the motion
  without an error: ``ctrl = q_ref + (kv v_ref + tau_ref) / kp``, so that the servo's force
  is ``kp (q_ref - q) + kv (v_ref - qdot) + tau_ref``, where ``tau_ref`` is the torque the
  arm's inverse dynamics (``mj_inverse``) asks for along the reference. A jump of speed
  would need an infinite torque, so the reference reaches and leaves ``omega`` over
  ``accel_time_s`` (constant acceleration) and cruises a little faster, so that each joint
  still arrives when its stepping motor does.

``tracking_table`` measures either against the stepping motor, per joint.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np


def ramp(q0: np.ndarray, q1: np.ndarray, omega: float, times: np.ndarray) -> np.ndarray:
    """``(len(times), n)`` the stepping motors' angles: each joint turns toward its target at
    ``omega`` from time 0 and stops there."""
    travel = omega * np.asarray(times)[:, None]
    delta = q1 - q0
    return np.where(np.abs(delta) <= travel, q1, q0 + np.sign(delta) * travel)


def smooth_ramp(q0: np.ndarray, q1: np.ndarray, omega: float, accel_time: float,
                times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Angle, speed and acceleration ``(len(times), n)`` of a stepping motor whose speed
    changes over ``accel_time`` instead of at once: joint k accelerates for ``tau_k =
    min(accel_time, T_k / 2)``, cruises at ``|dq_k| / (T_k - tau_k)`` and decelerates for
    ``tau_k``, so it arrives at ``T_k = |dq_k| / omega``, when its stepping motor does."""
    t = np.asarray(times, dtype=float)[:, None]
    delta = np.asarray(q1, float) - np.asarray(q0, float)
    dist = np.abs(delta)[None, :]
    end = dist / omega
    tau = np.minimum(accel_time, end / 2.0)
    cruise = np.divide(dist, end - tau, out=np.zeros_like(dist), where=end > 0)
    acc = np.divide(cruise, tau, out=np.zeros_like(dist), where=tau > 0)
    before_end = np.maximum(end - t, 0.0)
    s = np.where(t < tau, 0.5 * acc * t**2,
                 np.where(t < end - tau, 0.5 * acc * tau**2 + cruise * (t - tau),
                          dist - 0.5 * acc * before_end**2))
    v = np.where(t < tau, acc * t, np.where(t < end - tau, cruise, acc * before_end))
    a = np.where(t < tau, acc, np.where(t < end - tau, 0.0, np.where(t < end, -acc, 0.0)))
    s, v = np.where(t >= end, dist, s), np.where(t >= end, 0.0, v)
    sign = np.sign(delta)[None, :]
    return q0 + sign * s, sign * v, sign * a


def tracking_setpoints(model: mujoco.MjModel, data: mujoco.MjData, joint_qpos: np.ndarray,
                       q0: np.ndarray, q1: np.ndarray, omega: float, accel_time: float,
                       times: np.ndarray, dt: float, *, dynamics_every: int) -> np.ndarray:
    """``(len(times), n)`` setpoints of the ``tracking`` profile (module docstring): the
    control of step k, acting from ``times[k]`` for ``dt``, is the reference at mid-step.

    The feedforward torque is the arm's inverse dynamics along the reference, ``M(q_ref)
    a_ref + c(q_ref, v_ref)``: the acceleration exact at every step (it jumps where a joint
    starts or stops), the mass matrix and the bias forces, which change slowly with the
    pose, evaluated every ``dynamics_every`` steps (``mj_inverse``, ``mj_fullM``) and
    interpolated linearly: one evaluation a step cost twice the move's simulation.

    The servos' gains are read from the model (``gainprm[0] = kp``, ``biasprm[2] = -kv``);
    the model must have one position actuator per joint in ``joint_qpos`` order and no
    other degrees of freedom (the arm); ``data`` is scratch space of that model."""
    t = np.asarray(times) + dt / 2.0
    q, v, a = smooth_ramp(q0, q1, omega, accel_time, t)
    kp = model.actuator_gainprm[:, 0]
    kv = -model.actuator_biasprm[:, 2]
    n = len(joint_qpos)
    # past the stepping motors' end the reference rests at q1 (no feedforward there)
    moving = min(int(np.searchsorted(t, np.abs(q1 - q0).max() / omega)) + 1, len(t))
    grid = np.unique(np.append(np.arange(0, moving, dynamics_every), moving - 1))
    mass = np.empty((grid.size, n, n))
    bias = np.empty((grid.size, n))
    full = np.empty((model.nv, model.nv))
    rows, cols = np.ix_(joint_qpos, joint_qpos)
    for i, k in enumerate(grid):
        data.qpos[joint_qpos] = q[k]
        data.qvel[joint_qpos] = v[k]
        data.qacc[:] = 0.0
        mujoco.mj_inverse(model, data)  # with no acceleration: the bias forces alone
        bias[i] = data.qfrc_inverse[joint_qpos]
        mujoco.mj_fullM(model, data, full)
        mass[i] = full[rows, cols]
    # linear interpolation between the grid's points, for every step at once
    steps = np.arange(moving)
    if grid.size == 1:  # no motion (the move is one step long): that point alone
        left = right = np.zeros(moving, dtype=np.int64)
    else:
        right = np.clip(np.searchsorted(grid, steps, side="right"), 1, grid.size - 1)
        left = right - 1
    span = np.maximum(grid[right] - grid[left], 1)
    w = np.clip((steps - grid[left]) / span, 0.0, 1.0)
    m = mass[left] * (1.0 - w)[:, None, None] + mass[right] * w[:, None, None]
    c = bias[left] * (1.0 - w)[:, None] + bias[right] * w[:, None]
    torque = np.zeros_like(q)
    torque[:moving] = np.einsum("kij,kj->ki", m, a[:moving]) + c
    return q + (kv * v + torque) / kp


Move = tuple[np.ndarray, np.ndarray]  # joint angles from, to [rad]


def tracking_table(model: mujoco.MjModel, joint_qpos: np.ndarray, moves: list[Move],
                   setpoints: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray], *,
                   omega: float, tolerance: float,
                   velocity_tolerance: float, horizon: float = 0.5) -> dict[str, Any]:
    """How the servos follow the stepping motors on ``moves`` (pairs of joint angles from
    rest), simulated step by step with the controls ``setpoints(q0, q1, times)``.

    Per joint, over all moves: ``lag_deg`` the largest |angle - stepping motor's angle|,
    ``overshoot_deg`` the largest excursion past the target, ``late_s`` the largest time
    until the joint stays within ``tolerance`` of its target and
    below ``velocity_tolerance``, counted from the end of the move's stepping motors (the
    move's duration: a joint that is pushed off its angle while the others still move arrives
    again later), ``force`` the largest |servo force| [N m]; per move,
    ``duration_error_s``: when every joint has arrived (as the lower agents' rule) less the
    stepping motors' duration (NaN: not within ``horizon`` after it)."""
    data = mujoco.MjData(model)
    n = len(joint_qpos)
    lag, over, late, force = (np.zeros(n) for _ in range(4))
    duration_error = []
    dt = model.opt.timestep
    for q0, q1 in moves:
        q0, q1 = np.asarray(q0, float), np.asarray(q1, float)
        end = np.abs(q1 - q0) / omega
        steps = int(math.ceil((end.max() + horizon) / dt)) + 1
        times = np.arange(steps) * dt
        ctrl = setpoints(q0, q1, times)
        mujoco.mj_resetData(model, data)
        data.qpos[joint_qpos] = q0
        mujoco.mj_forward(model, data)
        settled = np.full(n, np.nan)  # since when each joint has stayed arrived
        arrived_all = math.nan
        direction = np.sign(q1 - q0)
        for k in range(steps):
            data.ctrl[:] = ctrl[k]
            mujoco.mj_step(model, data)
            q, qd, t = data.qpos[joint_qpos], data.qvel[joint_qpos], data.time
            lag = np.maximum(lag, np.abs(q - ramp(q0, q1, omega, np.array([t]))[0]))
            over = np.maximum(over, np.where(direction != 0, direction * (q - q1), 0.0))
            force = np.maximum(force, np.abs(data.actuator_force))
            ok = (np.abs(q - q1) <= tolerance) & (np.abs(qd) <= velocity_tolerance)
            settled = np.where(ok, np.where(np.isnan(settled), np.maximum(t, end), settled),
                               np.nan)
            if math.isnan(arrived_all) and ok.all() and t >= end.max() - 1e-12:
                arrived_all = t
        late = np.maximum(late, np.nan_to_num(np.maximum(settled - end.max(), 0.0),
                                              nan=horizon))
        duration_error.append(arrived_all - end.max())
    return {"lag_deg": np.degrees(lag), "overshoot_deg": np.degrees(over), "late_s": late,
            "force": force, "duration_error_s": np.array(duration_error)}


def tracking_moves(rng: np.random.Generator, n_random: int, *, n_joints: int,
                   gene_angles: Callable[[np.ndarray], np.ndarray], gene_symbols: int
                   ) -> list[Move]:
    """The moves of the servos' table: every joint 0 -> 40 deg (the straight arm started
    at once: the largest torque), and ``n_random`` moves between random gene angles."""
    out = [(np.zeros(n_joints), np.full(n_joints, math.radians(40.0)))]
    for _ in range(n_random):
        genes = rng.integers(0, gene_symbols, (2, n_joints))
        out.append((gene_angles(genes[0]), gene_angles(genes[1])))
    return out
