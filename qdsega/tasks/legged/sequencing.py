"""The 12-legged robot's lower agents: servo targets of leg states and a step's ramps.

Each leg has a swing and a lift servo (``models/legged12``); a leg state maps to a
(swing, lift) target (``StepSequencer.targets``). A step from leg states ``i`` to ``j`` is
sequenced in up to three phases, each with cosine setpoint ramps:

    lift   legs that go from down (1, 2) to up (3, 4) raise their feet,
    swing  legs whose swing changes turn (a down leg pushes on the ground: 1 -> 2 drives),
    lower  legs that go from up to down put their feet on the ground.

Lifting before swinging and lowering after it is what keeps a returning foot from
dragging on the ground (a 2 -> 3 leg swings in the air); a phase that no leg needs is
skipped. A step in which no planted leg swings (nothing drives, the body stays) is run
*support first* instead (``StepSequencer.plan``, ``LeggedPhysicsConfig.still_step_order``):
feet in the air swing and land before others lift.

Nothing here steps the physics: ``qdsega.tasks.legged.simulator`` runs the setpoints in
MuJoCo and judges the step.
"""

from __future__ import annotations

import math
import threading
from typing import NamedTuple

import mujoco
import numpy as np

from qdsega.tasks.legged.config import LeggedConfig, LeggedPhysicsConfig
from qdsega.tasks.legged.ramps import KeptRamps, fill_setpoints


def swing_angle(model: mujoco.MjModel, config: LeggedConfig) -> float:
    """Swing [rad] that puts a foot ``config.swing`` ahead of its hip (from the thigh length)."""
    thigh = float(np.linalg.norm(model.geom("foot1").pos[:2]))
    if config.swing >= thigh:
        raise ValueError(f"swing {config.swing} m does not fit a {thigh} m thigh")
    return math.asin(config.swing / thigh)


class StepPlan(NamedTuple):
    """Ramp start times [s] of one step's working legs (``StepSequencer.plan``)."""

    swing_start: np.ndarray  # (n_working,)
    lift_start: np.ndarray  # (n_working,) the lift or lower ramp
    lift_time: np.ndarray  # (n_working,) its duration
    end: float  # the end of the last ramp
    support_first: bool  # no planted leg swings: feet land before others lift


class StepSequencer:
    """The working legs' servo targets and the setpoints of a step, for ``model`` (its
    actuators by name, its time step)."""

    def __init__(self, model: mujoco.MjModel, legged: LeggedConfig,
                 config: LeggedPhysicsConfig, broken: np.ndarray) -> None:
        self.model = model
        self.config = config
        self.dt = float(model.opt.timestep)
        self.working = np.flatnonzero(~np.asarray(broken, dtype=bool))
        self.swing = swing_angle(model, legged)
        self.lift = math.radians(config.lift_deg)
        # targets of leg states 1-4 (index 0 unused): forward in 1 and 3, up in 3 and 4
        self._swing_of_state = np.array([np.nan, self.swing, -self.swing, self.swing,
                                         -self.swing])
        self._lift_of_state = np.array([np.nan, 0.0, 0.0, self.lift, self.lift])
        legs = [leg + 1 for leg in self.working]
        self.ctrl_swing = np.array([model.actuator(f"swing{leg}").id for leg in legs])
        self.ctrl_lift = np.array([model.actuator(f"lift{leg}").id for leg in legs])
        self._ramps = KeptRamps(self.dt)
        self._ramps_lock = threading.Lock()
        self._swing_time = np.full(len(self.working), config.swing_time_s)

    def targets(self, leg_states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(swing, lift) targets [rad] of the working legs for leg states 1-4 ``(..., 12)``."""
        st = np.asarray(leg_states)[..., self.working]
        return self._swing_of_state[st], self._lift_of_state[st]

    def joint_targets(self, leg_states: np.ndarray) -> np.ndarray:
        """Targets in the order (swing, lift) per working leg."""
        swing, lift = self.targets(leg_states)
        return np.stack([swing, lift], axis=-1).reshape(*swing.shape[:-1], -1)

    def plan(self, before: np.ndarray, after: np.ndarray) -> StepPlan:
        """When each working leg's swing and lift ramps start in the step before -> after.

        A step in which a planted leg swings (a drive, 1 <-> 2) is *lift first*: lift,
        swing, lower, so that while the body moves only the legs down before and after are
        on the ground (a planted leg that does not drive resists, paper (8)). A step in
        which no planted leg swings moves the body nowhere, so it is *support first*: the
        legs in the air swing and land, then the legs that go up lift, and a leg that
        lifts and changes swing swings last; the feet down are always the stance before or
        the stance after the step (the minimal model's support rule). Without it a side of
        four working legs in three phase groups has no foot down in a step where it does
        not drive, and no gait of a body with legs 1 and 3 broken stands (issue 12).
        """
        cfg = self.config
        s0, l0 = self.targets(before)
        s1, l1 = self.targets(after)
        up0, up1, turns = l0 > 0, l1 > 0, s1 != s0
        lifting, lowering = ~up0 & up1, up0 & ~up1
        if np.any(~up0 & ~up1 & turns) or cfg.still_step_order == "lift_first":
            t_swing = cfg.lift_time_s if lifting.any() else 0.0
            t_lower = t_swing + (cfg.swing_time_s if turns.any() else 0.0)
            end = t_lower + (cfg.lower_time_s if lowering.any() else 0.0)
            swing_start = np.full(s0.size, t_swing)
            lift_start = np.where(lifting, 0.0, t_lower)
            return StepPlan(swing_start, lift_start, np.where(
                lifting, cfg.lift_time_s, cfg.lower_time_s), end, support_first=False)
        air_swing, late_swing = up0 & turns, ~up0 & up1 & turns
        t_lower = cfg.swing_time_s if air_swing.any() else 0.0
        t_lift = t_lower + (cfg.lower_time_s if lowering.any() else 0.0)
        t_late = t_lift + (cfg.lift_time_s if lifting.any() else 0.0)
        end = t_late + (cfg.swing_time_s if late_swing.any() else 0.0)
        swing_start = np.where(late_swing, t_late, 0.0)
        lift_start = np.where(lowering, t_lower, t_lift)
        return StepPlan(swing_start, lift_start, np.where(
            lowering, cfg.lower_time_s, cfg.lift_time_s), end, support_first=True)

    def control(self, before: np.ndarray, after: np.ndarray, n_steps: int,
                plan: StepPlan | None = None, *, out: np.ndarray | None = None) -> np.ndarray:
        """``(n_steps, nu)`` setpoints of the step before -> after (``plan``, made here if
        not given): ``cosine_ramp`` of each working leg's swing and lift, bit for bit.
        Written into ``out`` ``(n_steps, nu)`` if given, which must hold zeros where no
        working leg's servo is (a broken leg's)."""
        s0, l0 = self.targets(before)
        s1, l1 = self.targets(after)
        plan = self.plan(before, after) if plan is None else plan
        if out is not None and out.shape != (n_steps, self.model.nu):
            raise ValueError(f"out must be ({n_steps}, {self.model.nu}), got {out.shape}")
        ctrl = np.zeros((n_steps, self.model.nu)) if out is None else out
        with self._ramps_lock:  # the kept ramps grow; steps are made on the worker threads
            swing = self._ramps.columns(plan.swing_start, self._swing_time, n_steps)
            lift = self._ramps.columns(plan.lift_start, plan.lift_time, n_steps)
            ramps = self._ramps.matrix
        fill_setpoints(ramps, swing, lift, s0, s1, l0, l1, self.ctrl_swing, self.ctrl_lift,
                       ctrl)
        return ctrl

    def held_up(self, control: np.ndarray) -> np.ndarray:
        """``(n_steps, n_working)``: whether each working foot is held up at each row of
        ``control`` ``(n_steps, nu)``: its lift setpoint past half the lift."""
        return np.ascontiguousarray(control[:, self.ctrl_lift] > 0.5 * self.lift)
