"""The 12-legged robot's lower agents in MuJoCo: their setpoints run, and their verdicts.

A step's setpoints are ``qdsega.tasks.legged.sequencing``'s (the lift, swing and lower
phases). After the ramps the step has *arrived* when every working joint is within
``tolerance_deg`` of its target and turns slower than ``velocity_tolerance`` and the torso
is at rest (``body_speed_tolerance``). The simulation of each step until its verdict is
known (arrived, fallen, failed) and the verdicts otherwise (``SATURATED``, ``TIMEOUT``,
``DIVERGED``) are the shared layer's (``qdsega.sim.rollout``); tumbling is
``qdsega.tasks.legged.support``.

Broken legs (PyMJCF, ``scene``): their servos and joints are removed, the leg is folded
up (lift ``broken_fold_deg``) and its foot collides with nothing, so it neither moves nor
carries load, as in the minimal model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import mujoco
import numpy as np
from numba import njit

from qdsega.layered import LowerAgentReason
from qdsega.sim.models import load_mjcf
from qdsega.sim.rollout import (
    BatchRollout,
    Progress,
    arrival_scan,
    healthy_rows,
    saturated,
    verdict_rows,
)
from qdsega.sim.stepper import CAN_STEP_COMPILED, RowStepper, restart_stage, step_row
from qdsega.tasks.legged.config import LeggedConfig, LeggedPhysicsConfig
from qdsega.tasks.legged.sequencing import StepSequencer
from qdsega.tasks.legged.support import support_scan

BROKEN_RGBA = (0.85, 0.15, 0.15, 1.0)
#: which tumble rule judges a step: a cached step's (stricter) or a continuous run's
Rule = Literal["cached", "continuous"]


def scene(broken_legs: tuple[int, ...], physics: LeggedPhysicsConfig):
    """The scene as a PyMJCF model, the given legs broken (see the module docstring)."""
    root = load_mjcf("legged12")
    for leg in broken_legs:
        for kind in ("swing", "lift"):
            root.find("sensor", f"{kind}{leg}_torque").remove()
            root.find("actuator", f"{kind}{leg}").remove()
            root.find("joint", f"{kind}{leg}").remove()
        sign = 1.0 if leg % 2 == 1 else -1.0  # the lift axes are mirrored
        root.find("body", f"thigh{leg}").euler = [sign * physics.broken_fold_deg, 0.0, 0.0]
        foot = root.find("geom", f"foot{leg}")
        foot.contype, foot.conaffinity = 0, 0
        for name in (f"thigh{leg}", f"shank{leg}", f"foot{leg}", f"foot{leg}_visual"):
            root.find("geom", name).rgba = list(BROKEN_RGBA)
    return root


def torso_pose(state: np.ndarray, qpos_adr: int) -> tuple[float, float, float]:
    """(x, y, yaw) of the torso from a FULLPHYSICS state row (yaw of its forward axis)."""
    q = state[1 + qpos_adr:1 + qpos_adr + 7]
    w, x, y, z = q[3:7]
    fwd_x = 1.0 - 2.0 * (y * y + z * z)
    fwd_y = 2.0 * (x * y + w * z)
    return float(q[0]), float(q[1]), math.atan2(fwd_y, fwd_x)


def body_delta(start: tuple[float, float, float], end: tuple[float, float, float]
               ) -> tuple[float, float, float]:
    """End pose in the frame of the start pose: (forward, left, turn)."""
    x0, y0, th0 = start
    dxw, dyw = end[0] - x0, end[1] - y0
    c, s = math.cos(th0), math.sin(th0)
    turn = (end[2] - th0 + math.pi) % (2.0 * math.pi) - math.pi
    return c * dxw + s * dyw, -s * dxw + c * dyw, turn


@dataclass
class Transition:
    """One simulated step: the lower agents' answer, a tumble, and where the robot ended."""

    reason: LowerAgentReason
    tumbled: bool
    end_state: np.ndarray  # FULLPHYSICS state at the end of the step
    duration: float  # [s] from the start to the end of the step
    fall_time: float  # [s] into the step at which the support rule saw a tumble (nan: none)
    fall_kind: int  # which rule saw it (``qdsega.tasks.legged.support``)
    states: np.ndarray | None = None  # the trajectory, when asked for (video, tests)


class TransitionSimulator(StepSequencer):
    """Steps of the legged robot in MuJoCo, many at a time (``BatchRollout``): the lower
    agents' setpoints (``StepSequencer``) run and judged."""

    def __init__(self, model: mujoco.MjModel, legged: LeggedConfig,
                 config: LeggedPhysicsConfig, broken: np.ndarray) -> None:
        super().__init__(model, legged, config, broken)
        self.batch = BatchRollout(model, nthread=config.nthread,
                                  chunk_steps=config.check_every_steps)
        # named access, once: joints and sensors of the working legs, in the order of
        # ``joint_targets``
        legs = [leg + 1 for leg in self.working]
        jnt = [model.joint(f"{kind}{leg}").id for leg in legs for kind in ("swing", "lift")]
        self.joint_qpos = np.array([model.jnt_qposadr[j] for j in jnt])
        self.joint_qvel = np.array([model.jnt_dofadr[j] for j in jnt])
        self.root_qpos = int(model.jnt_qposadr[model.joint("root").id])
        self.root_qvel = int(model.jnt_dofadr[model.joint("root").id])
        # the same as columns of a FULLPHYSICS state row (time, qpos, qvel, ...)
        self.qpos_col = 1 + self.joint_qpos
        self.qvel_col = 1 + model.nq + self.joint_qvel
        self.root_col = 1 + model.nq + self.root_qvel

        def adr(name):
            return int(model.sensor_adr[model.sensor(name).id])

        self.force_adr = np.array([adr(f"foot{leg}_force") for leg in legs])
        self.pos_adr = np.array([adr(f"foot{leg}_pos") for leg in legs])
        self.com_adr, self.torso_adr, self.up_adr = adr("com"), adr("torso_force"), adr("torso_up")
        self.torque_adr = np.array([adr(f"{kind}{leg}_torque") for leg in legs
                                    for kind in ("swing", "lift")])
        # a foot whose centre is this low rests on the floor (its radius and a clearance):
        # in a continuous run, and (no higher) for a cached step
        radius = float(model.geom("foot1").size[0])
        self.touch_z = radius + config.touch_clearance_m
        cached = config.cached_touch_clearance_m
        self.cached_touch_z = self.touch_z if cached is None else radius + cached
        self.torque_limit = np.array([model.actuator_forcerange[model.actuator(
            f"{kind}{leg}").id, 1] for leg in legs for kind in ("swing", "lift")])

    # -- physics ------------------------------------------------------------------------
    def tumble_step(self, sensordata: np.ndarray, held_up: np.ndarray,
                    rule: Rule = "cached") -> int:
        """First row of ``sensordata`` at which the robot tumbles, or -1 (``support_check``)."""
        return self.tumble(sensordata, held_up, rule)[0]

    def tumble(self, sensordata: np.ndarray, held_up: np.ndarray, rule: Rule = "cached"
               ) -> tuple[int, int]:
        """``(row, kind)`` of the first tumble in ``sensordata`` (``support_check``)."""
        return self.tumble_scan(sensordata, held_up, 0, 0, rule)[:2]

    def tumble_scan(self, sensordata: np.ndarray, held_up: np.ndarray, start: int,
                    outside: int, rule: Rule = "cached") -> tuple[int, int, int]:
        """``support_scan`` of the rows from ``start`` on: ``(row, kind, outside)``;
        ``held_up`` as ``held_up`` gives it, a row for each row of ``sensordata``. ``rule``:
        the cached steps' (``cached_*`` of the config: stricter) or a continuous run's."""
        cfg = self.config
        persist, cos_tilt, touch_z = self._rule(rule)
        row, kind, outside = support_scan(
            sensordata, held_up, start, outside, self.force_adr, self.pos_adr, self.com_adr,
            self.torso_adr, self.up_adr, cfg.load_threshold_n, touch_z,
            cfg.support_margin, persist, cos_tilt)
        return int(row), int(kind), int(outside)

    def _rule(self, rule: Rule) -> tuple[int, float, float]:
        """``(persist [physics steps], cos of the tilt limit, touch_z [m])`` of ``rule``."""
        cfg = self.config
        persist, tilt, touch_z = (
            (cfg.cached_tumble_persist_s, cfg.cached_max_tilt_deg, self.cached_touch_z)
            if rule == "cached" else (cfg.tumble_persist_s, cfg.max_tilt_deg, self.touch_z))
        return max(1, round(persist / self.dt)), math.cos(math.radians(tilt)), touch_z

    def stance(self, leg_states: np.ndarray) -> np.ndarray:
        """The robot standing in ``leg_states``, dropped from 1 mm, not yet settled."""
        model, data = self.model, self.batch.datas[0]
        mujoco.mj_resetData(model, data)
        data.qpos[self.root_qpos + 2] += 0.001
        data.qpos[self.joint_qpos] = self.joint_targets(leg_states)
        mujoco.mj_forward(model, data)
        return self.batch.state(data)

    def rest_states(self, leg_states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each stance ``(n, 12)`` settled for ``rest_settle_s``: states, and whether it fell
        (at most ``batch_limit`` at a time: a stance's result does not depend on its batch)."""
        limit = self.config.batch_limit
        if len(leg_states) > limit:
            parts = [self.rest_states(leg_states[k:k + limit])
                     for k in range(0, len(leg_states), limit)]
            return (np.concatenate([states for states, _ in parts]),
                    np.concatenate([fell for _, fell in parts]))
        n_steps = int(round(self.config.rest_settle_s / self.dt))
        initial = np.stack([self.stance(st) for st in leg_states])
        control = np.zeros((len(leg_states), n_steps, self.model.nu))
        for i, st in enumerate(leg_states):
            swing, lift = self.targets(st)
            control[i, :, self.ctrl_swing] = swing[:, None]
            control[i, :, self.ctrl_lift] = lift[:, None]
        state, sensordata = self.batch.run(initial, control)
        # a stance that falls, or whose settling fails in physics, holds nothing
        fell = np.array([self.tumble_step(sensordata[i], self.held_up(control[i])) >= 0 or
                         not healthy_rows(state[i], float(initial[i, 0])).all()
                         for i in range(len(leg_states))])
        return state[:, -1].copy(), fell

    def simulate(self, initial: np.ndarray, before: np.ndarray, after: np.ndarray, *,
                 keep_states: bool = False, stop_at_tumble: bool = True,
                 rule: Rule = "cached", expect_fall: np.ndarray | None = None
                 ) -> list[Transition]:
        """Simulate the steps ``before[i] -> after[i]`` (leg states 1-4) from ``initial[i]``,
        each alone until its verdict is known (``BatchRollout.staged``): its result does not
        depend on the batch it is in.

        A step ends when it has arrived (``arrival_scan``), when its physics failed, or at
        its timeout; with ``stop_at_tumble`` also at a tumble (the trial ends there, paper
        (17): -100): its end state is where the support rule saw the fall and its lower
        agents' answer REACHED unless the physics failed first. Whether a step tumbles is
        the same either way; without it the fallen robot is simulated on to the step's end
        (videos).

        At most ``batch_limit`` steps are simulated at a time, so that the rows a batch
        holds stay bounded (a step's result does not depend on its batch, tested).

        ``expect_fall`` ``(n,)`` (optional): which steps are expected to tumble early (a
        guess; ``LeggedPhysics.guess``; a step not guessed counts as one that stands, the
        longer kind). The threads take the others first, the longest ramps first, so that a
        short step, not a long one, runs alone at a batch's end; the results are the same in
        any order.
        """
        if expect_fall is not None and np.shape(expect_fall) != (len(initial),):
            raise ValueError(f"expect_fall must be ({len(initial)},), got {np.shape(expect_fall)}")
        cfg = self.config
        n = len(initial)
        if n > cfg.batch_limit:
            return [t for k in range(0, n, cfg.batch_limit)
                    for t in self.simulate(initial[k:k + cfg.batch_limit],
                                           before[k:k + cfg.batch_limit],
                                           after[k:k + cfg.batch_limit],
                                           keep_states=keep_states,
                                           stop_at_tumble=stop_at_tumble, rule=rule,
                                           expect_fall=None if expect_fall is None else
                                           expect_fall[k:k + cfg.batch_limit])]
        plans = [self.plan(b, a) for b, a in zip(before, after, strict=True)]
        ramp_end = np.array([plan.end for plan in plans])
        first = np.ceil((ramp_end + min(cfg.first_settle_s, cfg.settle_timeout_s)) / self.dt)
        first = first.astype(int) + 1
        total = np.ceil((ramp_end + cfg.settle_timeout_s) / self.dt).astype(int) + 1
        t_start = [float(x[0]) for x in initial]
        falls = np.zeros(n, bool) if expect_fall is None else np.asarray(expect_fall, bool)
        # longest first: a step that stands runs to its ramps' end and settles (~140 rows),
        # one that falls mostly stops within ~20 (a batch's makespan 0.96 of the order given,
        # offline on recorded learning batches)
        order = sorted(range(n), key=lambda i: (bool(falls[i]), -ramp_end[i], i))
        tolerance = math.radians(cfg.tolerance_deg)
        if cfg.compiled_checks and CAN_STEP_COMPILED:
            persist, cos_tilt, touch_z = self._rule(rule)

            def run(stepper: RowStepper, i: int) -> tuple[int, Transition]:
                # on the worker thread: its Python runs while the other steps MuJoCo
                control = self.control(before[i], after[i], int(total[i]), plans[i])
                held_up = self.held_up(control)
                states = np.empty((int(total[i]), self.batch.nstate))
                sensordata = np.empty((int(total[i]), self.model.nsensordata))
                k, arrived, unhealthy, fall, kind = _run_step(
                    stepper, control, states, sensordata, int(first[i]), t_start[i], self.dt,
                    ramp_end[i] - 1e-9, self.qpos_col, self.joint_targets(after[i]),
                    tolerance, self.qvel_col, cfg.velocity_tolerance, self.root_col,
                    cfg.body_speed_tolerance, stop_at_tumble, held_up, self.force_adr,
                    self.pos_adr, self.com_adr, self.torso_adr, self.up_adr,
                    cfg.load_threshold_n, touch_z, cfg.support_margin, persist, cos_tilt)
                return k, self._result(states[:k], sensordata[:k], arrived, unhealthy, fall,
                                       kind, held_up, t_start[i], keep_states=keep_states,
                                       stop_at_tumble=stop_at_tumble, rule=rule)

            return self.batch.compiled(np.asarray(initial), run=run, order=order)

        control = np.zeros((n, int(total.max()), self.model.nu))
        for b, a, plan, out in zip(before, after, plans, control, strict=True):
            self.control(b, a, len(out), plan, out=out)
        goal = [self.joint_targets(a) for a in after]
        held_up = [self.held_up(c) for c in control]
        seen = Progress(n)  # rows checked, first arrived and first unhealthy row
        # and the support rule's fall, the rule that saw it and its leaky count
        fall, kind, outside = np.full(n, -1), np.zeros(n, np.int64), np.zeros(n, np.int64)

        def done(i: int, st: np.ndarray, sd: np.ndarray) -> bool:
            # only the new rows: the earlier ones had neither arrived nor failed nor fallen;
            # past the ramps: (t - t_first) + dt >= ramp_end - 1e-9, t_first the first row's
            k0 = seen.scan(i, st, t_start[i], float(st[0, 0]), self.dt,
                           ramp_end[i] - 1e-9, self.qpos_col, goal[i], tolerance,
                           self.qvel_col, cfg.velocity_tolerance, self.root_col,
                           cfg.body_speed_tolerance)
            if stop_at_tumble:
                # the rows after a physics failure are MuJoCo's reset, not the robot's
                sensed = sd if seen.unhealthy[i] < 0 else sd[:seen.unhealthy[i]]
                fall[i], kind[i], outside[i] = self.tumble_scan(sensed, held_up[i], k0,
                                                                int(outside[i]), rule)
            return seen.done(i) or fall[i] >= 0

        # the verdict is asked for first where half the tumbles are known, then every
        # check_every_steps, and often once the arrivals come (LeggedPhysicsConfig)
        fine = np.ceil(ramp_end / self.dt - 1e-9).astype(int) + cfg.arrival_check_after_steps

        def next_check(i: int, k: int) -> int:
            if k < cfg.first_check_steps:
                return cfg.first_check_steps
            if k < fine[i]:
                return min(k + cfg.check_every_steps, int(fine[i]))
            return k + cfg.arrival_check_every_steps

        runs = self.batch.staged(np.asarray(initial), control, first_steps=first,
                                 total_steps=total, done=done, next_check=next_check,
                                 order=order)
        return [self._result(st, sd, int(seen.arrived[i]), int(seen.unhealthy[i]),
                             int(fall[i]), int(kind[i]), held_up[i], t_start[i],
                             keep_states=keep_states, stop_at_tumble=stop_at_tumble, rule=rule)
                for i, (st, sd) in enumerate(runs)]

    def _result(self, st: np.ndarray, sd: np.ndarray, arrived: int, unhealthy: int, fall: int,
                kind: int, held_up: np.ndarray, t_start: float, *, keep_states: bool,
                stop_at_tumble: bool, rule: Rule) -> Transition:
        """The step's ``Transition`` from its rows ``st`` ``(k, nstate)``, ``sd`` and what
        the checks found in them: the first arrived and unhealthy row, the support rule's
        fall and the rule that saw it (-1: none), ``t_start`` the start state's time."""
        cfg = self.config
        reached, healthy = verdict_rows(len(st), arrived, unhealthy)
        end, reason = self.batch.verdict(
            reached, healthy, lambda row: saturated(sd[row], self.torque_adr, self.torque_limit,
                                                    cfg.saturation_fraction))
        if not stop_at_tumble:
            fall, kind = self.tumble(sd[:int(healthy.sum())], held_up, rule)
        tumbled = 0 <= fall <= end or (fall >= 0 and reason != LowerAgentReason.REACHED)
        if tumbled and stop_at_tumble and reason != LowerAgentReason.DIVERGED:
            end, reason = fall, LowerAgentReason.REACHED
        return Transition(
            reason=reason, tumbled=bool(tumbled), end_state=st[end].copy(),
            duration=float(st[end, 0]) - t_start,
            fall_time=float(st[fall, 0]) - t_start if tumbled else math.nan,
            fall_kind=kind if tumbled else 0,
            states=st[:end + 1].copy() if keep_states else None)


@njit(nogil=True, cache=True)
def _run_step(stepper, control, states, sensordata, first, t_start, dt, t_ready, qpos_col,
              goal, tolerance, qvel_col, velocity_tolerance, body_col, body_speed_tolerance,
              stop_at_tumble, held_up, force_adr, pos_adr, com_adr, torso_adr, up_adr, f_min,
              touch_z, margin, persist, cos_tilt):
    """One step, row by row, until its verdict is known (``BatchRollout.compiled``): after
    each physics step the arrival rule (``arrival_scan``) and, with ``stop_at_tumble``, the
    support rule (``support_scan``) judge the new row, as ``simulate``'s checks in Python
    judge each chunk's rows; a step ends at the row that arrives, falls or fails, or at its
    timeout (``states``' rows). Returns ``(rows, arrived, unhealthy, fall, kind)`` (-1:
    none), what the checks in Python leave in ``Progress`` and ``simulate``'s arrays."""
    arrived, unhealthy, fall, kind, outside = -1, -1, -1, 0, 0
    t_origin = 0.0
    for k in range(states.shape[0]):
        if k == first:
            restart_stage(stepper)
        step_row(stepper, control[k], states[k], sensordata[k])
        if k == 0:
            t_origin = states[0, 0]
        t_prev = t_start if k == 0 else states[k - 1, 0]
        arrived, unhealthy = arrival_scan(states[:k + 1], k, t_prev, t_origin, dt, t_ready,
                                          qpos_col, goal, tolerance, qvel_col,
                                          velocity_tolerance, body_col, body_speed_tolerance)
        if stop_at_tumble and unhealthy < 0:
            fall, kind, outside = support_scan(sensordata[:k + 1], held_up, k, outside,
                                               force_adr, pos_adr, com_adr, torso_adr, up_adr,
                                               f_min, touch_z, margin, persist, cos_tilt)
        if arrived >= 0 or unhealthy >= 0 or fall >= 0:
            return k + 1, arrived, unhealthy, fall, kind
    return states.shape[0], arrived, unhealthy, fall, kind
