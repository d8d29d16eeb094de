"""The 12-legged robot in MuJoCo: position servos as the lower agents, physics backend.

Lower agents. Each leg has a swing and a lift servo (``models/legged12``); a leg state
maps to a (swing, lift) target (``leg_targets``). A step from leg states ``i`` to ``j`` is
sequenced in up to three phases, each with cosine setpoint ramps:

    lift   legs that go from down (1, 2) to up (3, 4) raise their feet,
    swing  legs whose swing changes turn (a down leg pushes on the ground: 1 -> 2 drives),
    lower  legs that go from up to down put their feet on the ground.

Lifting before swinging and lowering after it is what keeps a returning foot from
dragging on the ground (a 2 -> 3 leg swings in the air); a phase that no leg needs is
skipped. After the ramps the lower agents report *reached* when every working joint is
within ``tolerance_deg`` of its target and turns slower than ``velocity_tolerance`` and the
torso is at rest (``body_speed_tolerance``); otherwise, ``settle_timeout_s`` after the
ramps, the step fails with the lower agents' penalty and a reason: ``SATURATED`` if a servo
sits at its force limit, ``TIMEOUT`` otherwise, ``DIVERGED`` for a non-finite state or a
physics warning (MuJoCo resets the state on a bad acceleration, seen as time going back).

Tumbling, checked at every physics step of a step (``support_check``): the support polygon
is the convex hull of the feet whose floor contacts carry at least ``load_threshold_n`` of
normal force (MuJoCo touch sensors, which sum ``mj_contactForce`` over a foot's contacts;
a sphere foot on the flat floor touches it right below its centre), and the centre of mass
is the whole robot's (subtree COM of the torso) projected on the floor. The robot tumbles
when the COM is outside that polygon (``support_margin``) for ``tumble_persist_s`` net of
the time it is back inside since (a leaky count: each physics step outside adds one, each
inside takes one back, never below zero), when the torso tilts past ``max_tilt_deg``, or
when the torso touches the floor. Why a persistence time: a foot that carries 1-2 N
flickers on and off by fractions of a millimetre while the body does not tilt at all
(PROTOTYPE-NOTES), and a real fall lasts. Why leaky: with a count that any inside step
restarts, learned gaits stood a third of a step's time on two feet with the COM outside,
reset by a third foot tapping the floor (31-37 steps outside of ~100; the minimal model's
optimal gaits at most 15, README).

Why transitions can be cached (``DESIGN.md``): the upper agent waits until every lower
agent has arrived and the robot stands still, so on flat, uniform ground the body-frame
displacement, rotation and tumble flag of a step depend on (i, j) only. Each distinct step
is simulated once, in ``mujoco.rollout``, from the robot at rest in stance ``i`` (the stance
settled from a drop of 1 mm, ``rest_settle_s``), when a trial first needs it. The compiled
trial loop composes the stored displacements into the torso's pose. The error this
accepts is measured against one continuous simulation in the tests.

Broken legs (PyMJCF, ``scene``): their servos and joints are removed, the leg is folded
up (lift ``broken_fold_deg``) and its foot collides with nothing, so it neither moves nor
carries load, as in the minimal model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from mujoco import rollout
from numba import njit

from qdsega.config import choice
from qdsega.geometry import inside_convex_hull
from qdsega.layered import LowerAgentReason, Outcome
from qdsega.qlearning import Episode, greedy_episode
from qdsega.subset import ClosedSubset
from qdsega.tasks.legged.config import LeggedConfig
from qdsega.tasks.legged.minimal import (
    N_PARAMS,
    P_LIGHT,
    P_PENALTY,
    P_SCALE,
    LeggedMinimalTask,
    _observe,
    _reset,
)

MODEL_DIR = Path(__file__).resolve().parents[3] / "models" / "legged12"
P_LOWER_PENALTY = N_PARAMS  # appended to the minimal model's parameters
BROKEN_RGBA = (0.85, 0.15, 0.15, 1.0)

_CONTINUE = int(Outcome.CONTINUE)
_PENALTY = int(Outcome.PENALTY)
_LOWER = int(Outcome.LOWER_AGENT_PENALTY)
_MISSING = int(Outcome.MISSING)
_REACHED = int(LowerAgentReason.REACHED)


@dataclass(frozen=True)
class LeggedPhysicsConfig:
    """The lower agents' rule, the tumble rule and the transition cache."""

    lift_deg: float = choice(20.0, "lift of an up leg: its foot 3.9 cm clear of the floor "
                             "(README); a rolling body lands on it only past ~13 deg")
    lift_time_s: float = choice(0.10, "ramp time of the lift phase")
    swing_time_s: float = choice(0.20, "ramp time of the swing phase: a 35 deg turn, a 6 cm "
                                 "stroke, at ~0.3 m/s")
    lower_time_s: float = choice(0.10, "ramp time of the lower phase")
    tolerance_deg: float = choice(2.0, "a joint has arrived within 2 deg of its target (a lift "
                                  "servo sags ~1 deg under a 10 N foot, README)")
    velocity_tolerance: float = choice(0.2, "... and turns slower than 0.2 rad/s")
    body_speed_tolerance: float = choice(0.02, "... and the torso moves slower than 2 cm/s: "
                                         "the robot stands (quasi-static; 1 cm/s cost 40 % "
                                         "more settling for the same gaits)")
    settle_timeout_s: float = choice(0.5, "time after the ramps for every joint to arrive, "
                                     "else the lower agents return the penalty")
    first_settle_s: float = choice(0.10, "the first stage of a batch runs this long past its "
                                   "ramps (measured arrival <= 0.104 s after them); a late "
                                   "step continues to the timeout")
    rest_settle_s: float = choice(0.3, "a stance settles this long from a 1 mm drop before "
                                  "its steps are simulated")
    saturation_fraction: float = choice(0.99, "a servo at >= 99 % of its force range counts "
                                        "as saturated when a step fails")
    load_threshold_n: float = choice(0.5, "a foot is in the support polygon while its floor "
                                     "contacts carry >= 0.5 N (1.5 % of the 32.6 N weight)")
    support_margin: float = choice(0.0, "the COM may come as close as this to the polygon's "
                                   "edge [m]")
    tumble_persist_s: float = choice(
        0.05, "the COM outside the polygon this long (12 steps of 4 ms), net of the steps "
        "back inside since, is a tumble: a real fall lasts, a flickering light foot does not")
    max_tilt_deg: float = choice(10.0, "a torso tilted past 10 deg has fallen (a lifted foot "
                                 "would touch the floor at ~13 deg)")
    broken_fold_deg: float = choice(60.0, "a broken leg is folded up this far: out of the way")
    lower_agent_penalty: float = choice(-100.0, "a step the lower agents cannot finish ends "
                                        "the trial like a tumble")
    nthread: int = choice(2, "threads of mujoco.rollout: the machine's 2 cores")

    def __post_init__(self) -> None:
        if min(self.lift_time_s, self.swing_time_s, self.lower_time_s) <= 0:
            raise ValueError("phase times must be > 0")
        if min(self.tolerance_deg, self.settle_timeout_s, self.rest_settle_s,
               self.first_settle_s) <= 0 or self.nthread < 1:
            raise ValueError("tolerances, settling times, the timeout and nthread must be > 0")


def scene(broken_legs: tuple[int, ...] = (), physics: LeggedPhysicsConfig | None = None):
    """The scene as a PyMJCF model, the given legs broken (see the module docstring)."""
    from dm_control import mjcf

    physics = physics or LeggedPhysicsConfig()
    root = mjcf.from_path(str(MODEL_DIR / "scene.xml"))
    for leg in broken_legs:
        for kind in ("swing", "lift"):
            root.find("sensor", f"{kind}{leg}_torque").remove()
            root.find("actuator", f"{kind}{leg}").remove()
            root.find("joint", f"{kind}{leg}").remove()
        sign = 1.0 if leg % 2 == 1 else -1.0  # the lift axes are mirrored
        root.find("body", f"thigh{leg}").euler = [sign * physics.broken_fold_deg, 0.0, 0.0]
        foot = root.find("geom", f"foot{leg}")
        foot.contype, foot.conaffinity = 0, 0
        for name in (f"thigh{leg}", f"shank{leg}", f"foot{leg}"):
            root.find("geom", name).rgba = list(BROKEN_RGBA)
    return root


def compile_scene(root) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())


def swing_angle(model: mujoco.MjModel, config: LeggedConfig) -> float:
    """Swing [rad] that puts a foot ``config.swing`` ahead of its hip (from the thigh length)."""
    thigh = float(np.linalg.norm(model.geom("foot1").pos[:2]))
    if config.swing >= thigh:
        raise ValueError(f"swing {config.swing} m does not fit a {thigh} m thigh")
    return math.asin(config.swing / thigh)


def cosine_ramp(q0: np.ndarray, q1: np.ndarray, t: np.ndarray, start: np.ndarray,
                duration: float) -> np.ndarray:
    """Setpoints ``(len(t), n)`` moving from q0 to q1 over [start, start + duration]."""
    tau = np.clip((np.asarray(t)[:, None] - start[None, :]) / duration, 0.0, 1.0)
    return q0 + (q1 - q0) * 0.5 * (1.0 - np.cos(np.pi * tau))


@njit(cache=True)
def support_check(sensordata, force_adr, pos_adr, com_adr, torso_adr, up_adr, f_min, margin,
                  persist, cos_tilt):
    """First physics step (row of ``sensordata``) at which the robot tumbles, or -1.

    See the module docstring for the rule; ``persist`` is in physics steps: the robot
    tumbles when its rows outside the polygon, less its rows inside since, reach it.
    """
    n_feet = force_adr.shape[0]
    xs = np.empty(n_feet)
    ys = np.empty(n_feet)
    outside = 0
    for k in range(sensordata.shape[0]):
        row = sensordata[k]
        if row[torso_adr] > 0.0 or row[up_adr + 2] < cos_tilt:
            return k
        m = 0
        for f in range(n_feet):
            if row[force_adr[f]] >= f_min:
                xs[m] = row[pos_adr[f]]
                ys[m] = row[pos_adr[f] + 1]
                m += 1
        if inside_convex_hull(xs[:m], ys[:m], row[com_adr], row[com_adr + 1], margin):
            # leaky: a row inside takes back one row outside; a single inside row (a foot
            # flickering onto the floor) does not restart the count
            outside = max(outside - 1, 0)
        else:
            outside += 1
            if outside >= persist:
                return k
    return -1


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
class StepResult:
    """One simulated step: the lower agents' answer, a tumble, and where the robot ended."""

    reason: LowerAgentReason
    tumbled: bool
    end_state: np.ndarray  # FULLPHYSICS state at the end of the step
    duration: float
    states: np.ndarray | None = None  # the trajectory, when asked for (video, tests)


class LeggedSimulator:
    """Steps of the legged robot in MuJoCo, many at a time in ``mujoco.rollout``."""

    def __init__(self, model: mujoco.MjModel, legged: LeggedConfig,
                 config: LeggedPhysicsConfig, broken: np.ndarray) -> None:
        self.model = model
        self.config = config
        self.broken = np.asarray(broken, dtype=bool)
        self.datas = [mujoco.MjData(model) for _ in range(config.nthread)]
        self.spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self.nstate = mujoco.mj_stateSize(model, self.spec)
        self.dt = model.opt.timestep
        self.working = np.flatnonzero(~self.broken)
        self.swing = swing_angle(model, legged)
        self.lift = math.radians(config.lift_deg)
        # named access, once: actuators, joints and sensors of the working legs
        self.ctrl_swing = np.array([model.actuator(f"swing{leg + 1}").id for leg in self.working])
        self.ctrl_lift = np.array([model.actuator(f"lift{leg + 1}").id for leg in self.working])
        jnt = [model.joint(f"{kind}{leg + 1}").id for leg in self.working
               for kind in ("swing", "lift")]
        self.joint_qpos = np.array([model.jnt_qposadr[j] for j in jnt])
        self.joint_qvel = np.array([model.jnt_dofadr[j] for j in jnt])
        root = model.joint("root").id
        self.root_qpos = int(model.jnt_qposadr[root])
        self.root_qvel = int(model.jnt_dofadr[root])

        def adr(name):
            return int(model.sensor_adr[model.sensor(name).id])

        self.force_adr = np.array([adr(f"foot{leg + 1}_force") for leg in self.working])
        self.pos_adr = np.array([adr(f"foot{leg + 1}_pos") for leg in self.working])
        self.com_adr, self.torso_adr, self.up_adr = adr("com"), adr("torso_force"), adr("torso_up")
        self.torque_adr = np.array([adr(f"{kind}{leg + 1}_torque") for leg in self.working
                                    for kind in ("swing", "lift")])
        self.torque_limit = np.array([model.actuator_forcerange[model.actuator(
            f"{kind}{leg + 1}").id, 1] for leg in self.working for kind in ("swing", "lift")])
        self.mj_steps = 0  # physics steps simulated (for the benchmark)
        self.check_steps = 0  # physics steps the support test looked at
        # simulated steps whose physics failed (a MuJoCo warning or a non-finite state), over
        # this simulator's life (reference gait and videos included); the trials' own count
        # is the DIVERGED reason in the run's statistics
        self.warnings = 0

    # -- leg states -> servo targets --------------------------------------------------
    def targets(self, leg_states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(swing, lift) targets [rad] of the working legs for leg states 1-4 ``(..., 12)``."""
        st = np.asarray(leg_states)[..., self.working]
        swing = np.where((st == 1) | (st == 3), self.swing, -self.swing)
        lift = np.where(st >= 3, self.lift, 0.0)
        return swing, lift

    def joint_targets(self, leg_states: np.ndarray) -> np.ndarray:
        """Targets in the order of ``joint_qpos`` (swing, lift per working leg)."""
        swing, lift = self.targets(leg_states)
        return np.stack([swing, lift], axis=-1).reshape(*swing.shape[:-1], -1)

    def schedule(self, before: np.ndarray, after: np.ndarray) -> tuple[float, float, float, float]:
        """Start times of the lift, swing and lower phases and the end of the ramps [s]."""
        cfg = self.config
        s0, l0 = self.targets(before)
        s1, l1 = self.targets(after)
        t = 0.0
        t_lift = t
        t += cfg.lift_time_s if np.any(l1 > l0) else 0.0
        t_swing = t
        t += cfg.swing_time_s if np.any(s1 != s0) else 0.0
        t_lower = t
        t += cfg.lower_time_s if np.any(l1 < l0) else 0.0
        return t_lift, t_swing, t_lower, t

    def control(self, before: np.ndarray, after: np.ndarray, n_steps: int) -> np.ndarray:
        """``(n_steps, nu)`` setpoints of the step before -> after (see the module docstring)."""
        cfg = self.config
        s0, l0 = self.targets(before)
        s1, l1 = self.targets(after)
        t_lift, t_swing, t_lower, _ = self.schedule(before, after)
        times = np.arange(n_steps) * self.dt
        n = s0.size
        lift_start = np.where(l1 > l0, t_lift, t_lower)
        lift_time = np.where(l1 > l0, cfg.lift_time_s, cfg.lower_time_s)
        ctrl = np.zeros((n_steps, self.model.nu))
        ctrl[:, self.ctrl_swing] = cosine_ramp(s0, s1, times, np.full(n, t_swing),
                                               cfg.swing_time_s)
        tau = np.clip((times[:, None] - lift_start[None, :]) / lift_time[None, :], 0.0, 1.0)
        ctrl[:, self.ctrl_lift] = l0 + (l1 - l0) * 0.5 * (1.0 - np.cos(np.pi * tau))
        return ctrl

    # -- physics ------------------------------------------------------------------------
    def _rollout(self, initial: np.ndarray, control: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # MuJoCo's warning counters are reset with each rollout, so a warning is seen in the
        # states instead: its reset sends time back (or the state is non-finite), _arrived
        state, sensordata = rollout.rollout(self.model, self.datas, initial, control,
                                            nstep=control.shape[1], persistent_pool=True)
        self.mj_steps += control.shape[0] * control.shape[1]
        return state, sensordata

    def tumble_step(self, sensordata: np.ndarray) -> int:
        """First row of ``sensordata`` at which the robot tumbles, or -1 (``support_check``)."""
        cfg = self.config
        self.check_steps += sensordata.shape[0]
        return int(support_check(
            sensordata, self.force_adr, self.pos_adr, self.com_adr, self.torso_adr,
            self.up_adr, cfg.load_threshold_n, cfg.support_margin,
            max(1, round(cfg.tumble_persist_s / self.dt)),
            math.cos(math.radians(cfg.max_tilt_deg))))

    def stance(self, leg_states: np.ndarray) -> np.ndarray:
        """The robot standing in ``leg_states``, dropped from 1 mm, not yet settled."""
        model, data = self.model, self.datas[0]
        mujoco.mj_resetData(model, data)
        data.qpos[self.root_qpos + 2] += 0.001
        data.qpos[self.joint_qpos] = self.joint_targets(leg_states)
        mujoco.mj_forward(model, data)
        state = np.empty(self.nstate)
        mujoco.mj_getState(model, data, state, self.spec)
        return state

    def rest_states(self, leg_states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each stance ``(n, 12)`` settled for ``rest_settle_s``: states, and whether it fell."""
        n_steps = int(round(self.config.rest_settle_s / self.dt))
        initial = np.stack([self.stance(st) for st in leg_states])
        control = np.zeros((len(leg_states), n_steps, self.model.nu))
        for i, st in enumerate(leg_states):
            swing, lift = self.targets(st)
            control[i, :, self.ctrl_swing] = swing[:, None]
            control[i, :, self.ctrl_lift] = lift[:, None]
        state, sensordata = self._rollout(initial, control)
        # a stance that falls, or whose settling fails in physics, holds nothing
        fell = np.array([self.tumble_step(sensordata[i]) >= 0 or not np.all(
            np.isfinite(state[i])) or np.any(np.diff(state[i, :, 0]) <= 0)
            for i in range(len(leg_states))])
        return state[:, -1].copy(), fell

    def simulate(self, initial: np.ndarray, before: np.ndarray, after: np.ndarray, *,
                 keep_states: bool = False) -> list[StepResult]:
        """Simulate the steps ``before[i] -> after[i]`` (leg states 1-4) from ``initial[i]``.

        In two stages, to spend no physics on steps that are over: every step runs until
        ``first_settle_s`` past its own ramps; those not yet arrived continue, from where
        they are, to the timeout. Each step's horizons are its own, so its result does not
        depend on the batch it is in.
        """
        cfg = self.config
        n = len(initial)
        ramp_end = np.array([self.schedule(b, a)[3] for b, a in zip(before, after, strict=True)])
        own_n1 = np.ceil((ramp_end + min(cfg.first_settle_s, cfg.settle_timeout_s)) / self.dt)
        own_n1 = own_n1.astype(int) + 1
        own_total = np.ceil((ramp_end + cfg.settle_timeout_s) / self.dt).astype(int) + 1
        n_total = int(own_total.max())
        control = np.stack([self.control(b, a, n_total) for b, a in
                            zip(before, after, strict=True)])
        n1 = int(own_n1.max())
        state, sensordata = self._rollout(np.asarray(initial), control[:, :n1])
        first = [(state[i, :own_n1[i]], sensordata[i, :own_n1[i]]) for i in range(n)]
        goal = [self.joint_targets(a) for a in after]
        late = [i for i in range(n)
                if not self._arrived(first[i][0], goal[i], ramp_end[i])[0].any()]
        tails = {}
        if late:
            steps = int(max(own_total[i] - own_n1[i] for i in late))
            ctrl2 = np.stack([control[i, own_n1[i]:own_n1[i] + steps] if own_n1[i] + steps
                              <= n_total else np.pad(control[i, own_n1[i]:],
                                                     ((0, own_n1[i] + steps - n_total), (0, 0)),
                                                     mode="edge") for i in late])
            st2, sd2 = self._rollout(np.stack([first[i][0][-1] for i in late]), ctrl2)
            tails = {i: (st2[k, :own_total[i] - own_n1[i]], sd2[k, :own_total[i] - own_n1[i]])
                     for k, i in enumerate(late)}
        out = []
        for i in range(n):
            st, sd = first[i]
            if i in tails:
                st = np.concatenate([st, tails[i][0]])
                sd = np.concatenate([sd, tails[i][1]])
            arrived, healthy = self._arrived(st, goal[i], ramp_end[i], float(initial[i][0]))
            fall = self.tumble_step(sd)
            if not healthy.all():
                end = max(int(np.argmin(healthy)) - 1, 0)
                reason = LowerAgentReason.DIVERGED
                self.warnings += 1
            elif arrived.any():
                end, reason = int(np.argmax(arrived)), LowerAgentReason.REACHED
            else:
                end = st.shape[0] - 1
                saturated = np.abs(sd[-1, self.torque_adr]) >= \
                    cfg.saturation_fraction * self.torque_limit
                reason = LowerAgentReason.SATURATED if saturated.any() else \
                    LowerAgentReason.TIMEOUT
            tumbled = 0 <= fall <= end or (fall >= 0 and reason != LowerAgentReason.REACHED)
            out.append(StepResult(reason=reason, tumbled=bool(tumbled), end_state=st[end].copy(),
                                  duration=float(st[end, 0] - st[0, 0]) + self.dt,
                                  states=st[:end + 1].copy() if keep_states else None))
        return out

    def _arrived(self, st: np.ndarray, goal: np.ndarray, ramp_end: float,
                 t_start: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Per row: every lower agent arrived and the robot at rest; the state healthy."""
        cfg = self.config
        nq = self.model.nq
        t = st[:, 0]
        qpos = st[:, 1:1 + nq]
        qvel = st[:, 1 + nq:1 + nq + self.model.nv]
        # a non-finite state, or time going back (MuJoCo resets the state on a bad
        # acceleration, with a warning): the physics failed
        healthy = np.all(np.isfinite(st), axis=1)
        healthy[1:] &= np.diff(t) > 0
        if t_start is not None:
            healthy[0] &= t[0] > t_start
        healthy = np.logical_and.accumulate(healthy)
        tol = math.radians(cfg.tolerance_deg)
        elapsed = t - t[0] + self.dt
        body_speed = np.linalg.norm(qvel[:, self.root_qvel:self.root_qvel + 3], axis=1)
        with np.errstate(invalid="ignore"):
            ok = (elapsed >= ramp_end - 1e-9) & \
                np.all(np.abs(qpos[:, self.joint_qpos] - goal) < tol, axis=1) & \
                np.all(np.abs(qvel[:, self.joint_qvel]) < cfg.velocity_tolerance, axis=1) & \
                (body_speed < cfg.body_speed_tolerance) & healthy
        return ok, healthy


class StepCache:
    """Simulated steps keyed by (leg states before, after), in flat arrays for numba.

    One cache per body: the keys do not name the broken legs.

    Holds the body-frame displacement (forward, left, turn), the tumble flag and the lower
    agents' reason of each step, and the settled rest state of each stance it started from.
    """

    def __init__(self) -> None:
        self.index: dict[bytes, int] = {}
        self.n = 0
        self._delta = np.zeros((1024, 3))
        self._tumbled = np.zeros(1024, dtype=np.int64)
        self._reason = np.zeros(1024, dtype=np.int64)
        self.rest: dict[bytes, tuple[np.ndarray, bool]] = {}

    @staticmethod
    def key(before: np.ndarray, after: np.ndarray | None = None) -> bytes:
        k = np.ascontiguousarray(before, np.int64).tobytes()
        return k if after is None else k + np.ascontiguousarray(after, np.int64).tobytes()

    def add(self, key: bytes, delta: tuple[float, float, float], tumbled: bool,
            reason: LowerAgentReason) -> int:
        if self.n == self._delta.shape[0]:
            self._delta = np.concatenate([self._delta, np.zeros_like(self._delta)])
            self._tumbled = np.concatenate([self._tumbled, np.zeros_like(self._tumbled)])
            self._reason = np.concatenate([self._reason, np.zeros_like(self._reason)])
        i = self.n
        self._delta[i] = delta
        self._tumbled[i] = int(tumbled)
        self._reason[i] = int(reason)
        self.index[key] = i
        self.n += 1
        return i

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self._delta[:self.n], self._tumbled[:self.n], self._reason[:self.n]


@njit(cache=True)
def _phys_step(data, s, a, s_next, env, rng):
    pair_index, delta, tumbled, reason, prm = data
    pair = pair_index[s, a]
    if pair < 0:
        return 0.0, _MISSING, 0, _REACHED
    x0, y0, th0 = env[0], env[1], env[2]
    c, sn = math.cos(th0), math.sin(th0)
    x = x0 + c * delta[pair, 0] - sn * delta[pair, 1]
    y = y0 + sn * delta[pair, 0] + c * delta[pair, 1]
    env[0] = x
    env[1] = y
    env[2] = th0 + delta[pair, 2]
    e2 = _observe(data, env)
    if tumbled[pair] != 0:
        return prm[P_PENALTY], _PENALTY, e2, reason[pair]
    if reason[pair] != _REACHED:
        return prm[P_LOWER_PENALTY], _LOWER, e2, reason[pair]
    d0 = math.hypot(prm[P_LIGHT] - x0, y0)
    d1 = math.hypot(prm[P_LIGHT] - x, y)
    return prm[P_SCALE] * (d0 - d1) - abs(y - y0), _CONTINUE, e2, _REACHED  # (17)


class LeggedPhysicsTask(LeggedMinimalTask):
    """The 12-legged robot of paper 3.2 in MuJoCo, behind the minimal model's interface."""

    backend = "physics"

    def __init__(self, config: LeggedConfig, broken_legs: tuple[int, ...] = (),
                 physics: LeggedPhysicsConfig | None = None, *, evaluation_steps: int = 30,
                 cache: StepCache | None = None) -> None:
        super().__init__(config, broken_legs, evaluation_steps=evaluation_steps)
        self.physics = physics or LeggedPhysicsConfig()
        self.mjcf = scene(self.broken_legs, self.physics)
        self.model = compile_scene(self.mjcf)
        self.simulator = LeggedSimulator(self.model, config, self.physics, self.broken)
        self.cache = cache if cache is not None else StepCache()
        self._params = np.concatenate([self._params, [self.physics.lower_agent_penalty]])
        self._subset: ClosedSubset | None = None
        self._pairs: np.ndarray | None = None
        self._reference: dict[str, Any] | None = None

    # -- the cache ----------------------------------------------------------------------
    def rest(self, leg_states: list[np.ndarray]) -> None:
        """Settle every stance of ``leg_states`` (rows 1-4) that is not in the cache yet."""
        todo = {}
        for st in leg_states:
            k = StepCache.key(st)
            if k not in self.cache.rest and k not in todo:
                todo[k] = st
        if todo:
            states, fell = self.simulator.rest_states(np.array(list(todo.values())))
            for k, state, f in zip(todo, states, fell, strict=True):
                self.cache.rest[k] = (state, bool(f))

    def steps(self, pairs: list[tuple[np.ndarray, np.ndarray]]) -> list[int]:
        """Cache indices of the steps (before, after) in leg states 1-4, simulating new ones."""
        keys = [StepCache.key(b, a) for b, a in pairs]
        todo = {}
        for key, (b, a) in zip(keys, pairs, strict=True):
            if key not in self.cache.index and key not in todo:
                todo[key] = (b, a)
        if todo:
            self.rest([b for b, _ in todo.values()])
            sim = self.simulator
            fallen = {k: v for k, v in todo.items() if self.cache.rest[StepCache.key(v[0])][1]}
            for key in fallen:  # a stance that falls on its own: every step from it tumbles
                self.cache.add(key, (0.0, 0.0, 0.0), True, LowerAgentReason.REACHED)
            run = {k: v for k, v in todo.items() if k not in fallen}
            if run:
                before = np.array([b for b, _ in run.values()])
                after = np.array([a for _, a in run.values()])
                initial = np.stack([self.cache.rest[StepCache.key(b)][0] for b in before])
                results = sim.simulate(initial, before, after)
                for key, init, res in zip(run, initial, results, strict=True):
                    delta = (0.0, 0.0, 0.0) if res.reason == LowerAgentReason.DIVERGED else \
                        body_delta(torso_pose(init, sim.root_qpos),
                                   torso_pose(res.end_state, sim.root_qpos))
                    self.cache.add(key, delta, res.tumbled, res.reason)
        return [self.cache.index[k] for k in keys]

    def _subset_pairs(self, pairs: list[tuple[int, int]]) -> None:
        sub = self._subset
        legs = sub.states + 1
        idx = self.steps([(legs[s], legs[sub.next_state[a]]) for s, a in pairs])
        for (s, a), i in zip(pairs, idx, strict=True):
            self._pairs[s, a] = i

    # -- the Task interface -------------------------------------------------------------
    def kernels(self) -> tuple:
        return _phys_step, _reset, _observe

    def data(self, subset: ClosedSubset) -> tuple:
        if self._subset is not subset:
            self._subset = subset
            self._pairs = np.full((subset.n_states, subset.n_actions), -1, dtype=np.int64)
            index = self.cache.index
            legs = subset.states + 1
            keys = [StepCache.key(st) for st in legs]
            for s in range(subset.n_states):
                for a in range(subset.n_actions):
                    pair = index.get(keys[s] + keys[subset.next_state[a]])
                    if pair is not None:
                        self._pairs[s, a] = pair
            # every trial starts in the initial stance: its steps are one batch
            self._subset_pairs([(0, a) for a in range(subset.n_actions)
                                if self._pairs[0, a] < 0])
        return (self._pairs, *self.cache.arrays(), self._params)

    def provide(self, data: tuple, s: int, a: int) -> tuple:
        self._subset_pairs([(s, a)])
        return (self._pairs, *self.cache.arrays(), self._params)

    def greedy(self, subset: ClosedSubset, q: np.ndarray) -> Episode:
        return greedy_episode(self.kernels(), self.data(subset), q, subset.next_state,
                              initial=0, max_steps=self.evaluation_steps, env0=np.zeros(3),
                              rng=np.random.default_rng(0), provide=self.provide)

    def metrics(self, subset: ClosedSubset, q: np.ndarray, stats, rng: np.random.Generator
                ) -> dict[str, Any]:
        episode = self.greedy(subset, q)
        out = self.episode_metrics(episode, stats)
        # the greedy gait once more as one continuous simulation: the cache assumes every
        # step starts from its stance at rest, which a gait near the support rule's edge
        # can depend on (README, "The legged robot in MuJoCo")
        path = [int(subset.next_state[a]) for a in episode.actions]
        run = continuous_run(self, subset.states[path] + 1)
        out.update(continuous_distance_per_step=float(run["poses"][-1, 0])
                   / self.evaluation_steps,
                   continuous_stopped_at=int(run["stopped_at"] or 0))
        sim = self.simulator
        out.update(cached_steps=self.cache.n, mj_steps=sim.mj_steps,
                   physics_warnings=sim.warnings,
                   lower_agent_failure_rate=stats.rate(Outcome.LOWER_AGENT_PENALTY),
                   diverged_steps=int(stats.reason_counts[int(LowerAgentReason.DIVERGED)]),
                   reference_kind=self.reference_gait()["kind"])
        return out

    def chain(self, leg_states: np.ndarray) -> dict[str, Any]:
        """Follow desired leg states ``(n, 12)`` (1-4) from the initial stance on cached steps.

        Returns the torso's poses after each step and the step at which it tumbled or the
        lower agents failed (None if neither), as the trial loop would compose them.
        """
        legs = self.reach(np.asarray(leg_states) - 1) + 1
        before = np.vstack([self.initial_state + 1, legs[:-1]])
        pose = np.zeros(3)
        poses = [pose.copy()]
        stopped = None
        chunk = 5  # steps simulated at a time: most gaits that fall do so in the first few
        for k0 in range(0, len(legs), chunk):
            idx = self.steps(list(zip(before[k0:k0 + chunk], legs[k0:k0 + chunk], strict=True)))
            delta, tumbled, reason = self.cache.arrays()
            for k, i in enumerate(idx, start=k0):
                c, s = math.cos(pose[2]), math.sin(pose[2])
                pose = pose + [c * delta[i, 0] - s * delta[i, 1],
                               s * delta[i, 0] + c * delta[i, 1], delta[i, 2]]
                poses.append(pose.copy())
                if tumbled[i] or reason[i] != _REACHED:
                    stopped = k + 1
                    break
            if stopped is not None:
                break
        return {"poses": np.array(poses), "stopped_at": stopped}

    def reference_gait(self) -> dict[str, Any]:
        """The minimal model's optimal gait run in physics: the physics reference speed.

        Every gait of the minimal model's balanced optimal family (``gait.balanced_gaits``)
        is chained on cached steps from the initial stance; the reference is the one that
        goes farthest without a tumble or a lower-agent failure (``kind`` "measured").
        Where none stands (in this model, legs 1 and 3 broken: each gait of the family has
        a step in which only two feet are on the ground during the swing, and the robot
        falls), the reference is the minimal bound for this body scaled by the intact
        body's measured efficiency (``kind`` "scaled"), and says so.
        """
        if self._reference is None:
            from qdsega.tasks.legged.gait import balanced_gaits

            minimal = LeggedMinimalTask(self.config, self.broken_legs,
                                        evaluation_steps=self.evaluation_steps)
            bound = minimal.optimal_distance_per_step()
            n = self.evaluation_steps
            best, fallen = None, 0
            family = balanced_gaits(minimal, n)
            size = len(family)
            for _, targets in family:
                run = self.chain(targets)
                if run["stopped_at"] is not None:
                    fallen += 1
                elif best is None or run["poses"][-1, 0] > best[1]["poses"][-1, 0]:
                    best = (targets, run)
            ref: dict[str, Any] = {"minimal_distance_per_step": bound, "family_size": size,
                                   "family_fallen": fallen}
            if best is not None:
                end = best[1]["poses"][-1]
                ref.update(kind="measured", targets=best[0], poses=best[1]["poses"],
                           distance_per_step=float(end[0]) / n,
                           lateral_per_step=float(end[1]) / n)
            elif not self.broken_legs:
                raise RuntimeError("no gait of the minimal model's optimal family stands in "
                                   "physics with the intact body")
            else:
                intact = LeggedPhysicsTask(self.config, (), self.physics,
                                           evaluation_steps=n).reference_gait()
                efficiency = intact["distance_per_step"] / intact["minimal_distance_per_step"]
                ref.update(kind="scaled", efficiency=efficiency,
                           distance_per_step=bound * efficiency)
            self._reference = ref
        return self._reference

    def optimal_distance_per_step(self) -> float:
        """The physics reference speed of this body (see ``reference_gait``)."""
        return self.reference_gait()["distance_per_step"]

    def describe(self) -> dict[str, Any]:
        ref = self.reference_gait()
        return {"reference_gait": {k: v for k, v in ref.items()
                                   if k not in ("targets", "poses")}}


def continuous_run(task: LeggedPhysicsTask, leg_states: np.ndarray, *,
                   keep_states: bool = False) -> dict[str, Any]:
    """The desired leg states ``(n, 12)`` (1-4) as one continuous MuJoCo simulation.

    Each step starts where the last one ended (not from a settled stance, as cached steps
    do); the torso's poses after each step are measured relative to the settled initial
    stance, so they compare with ``LeggedPhysicsTask.chain``.
    """
    sim = task.simulator
    legs = task.reach(np.asarray(leg_states) - 1) + 1
    task.rest([task.initial_state + 1])
    state, _ = task.cache.rest[StepCache.key(task.initial_state + 1)]
    origin = torso_pose(state, sim.root_qpos)
    before = task.initial_state + 1
    poses = [np.zeros(3)]
    trajectory = [state[None]]
    stopped = None
    for k, after in enumerate(legs):
        res = sim.simulate(state[None], before[None], after[None], keep_states=keep_states)[0]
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


def episode_frames(task: LeggedPhysicsTask, leg_states: np.ndarray, renderer, *,
                   fps: float = 25.0) -> tuple[list[np.ndarray], float]:
    """Frames of the desired leg states ``(n, 12)`` run continuously in MuJoCo.

    Returns the frames and their true rate (a whole number of physics steps per frame,
    nearest to ``fps``), so that the video plays in real time.
    """
    run = continuous_run(task, leg_states, keep_states=True)
    data = mujoco.MjData(task.model)
    every = max(1, round(1.0 / (fps * task.model.opt.timestep)))
    frames = []
    for row in run["states"][::every]:
        mujoco.mj_setState(task.model, data, row, task.simulator.spec)
        mujoco.mj_forward(task.model, data)
        frames.append(renderer.render(data))
    return frames, 1.0 / (every * task.model.opt.timestep)
