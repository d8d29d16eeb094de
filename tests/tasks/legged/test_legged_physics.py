"""The 12-legged robot in MuJoCo: the model, lower agents, support polygon, broken legs,
cached steps against continuous simulation, and the physics backend in the experiment."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from qdsega.layered import LowerAgentReason
from qdsega.sim.cache import transition_key
from qdsega.sim.models import model_dir
from qdsega.sim.rollout import STATE_SPEC
from qdsega.sim.stepper import CAN_STEP_COMPILED
from qdsega.tasks.legged.config import N_LEGS, LeggedConfig, LeggedPhysicsConfig
from qdsega.tasks.legged.physics import GUESS_STANDS, GUESS_TUMBLES, LeggedPhysics
from qdsega.tasks.legged.presets import PRESETS
from qdsega.tasks.legged.ramps import cosine_ramp
from qdsega.tasks.legged.reference import continuous_run, initial_stance, reached
from qdsega.tasks.legged.simulator import (
    BROKEN_RGBA,
    TransitionSimulator,
    body_delta,
    torso_pose,
)
from qdsega.tasks.legged.support import (
    COM_OUTSIDE,
    LIFTED_FOOT,
    NO_TUMBLE,
    TILT,
    TORSO_CONTACT,
    support_check,
    support_scan,
)
from qdsega.tasks.legged.task import LeggedTask

MODEL_DIR = model_dir("legged12")
STEPS = PRESETS["paper"].qdsega.max_steps_per_trial
CONFIG = LeggedConfig()


@pytest.fixture(scope="module")
def intact() -> LeggedPhysics:
    return LeggedPhysics(CONFIG, evaluation_steps=STEPS)


@pytest.fixture(scope="module")
def broken() -> LeggedPhysics:
    return LeggedPhysics(CONFIG, (1, 3), evaluation_steps=STEPS)


def stance(*up_legs: int) -> np.ndarray:
    """Leg states 1-4: every leg forward and down (1) but ``up_legs`` lifted (3)."""
    out = np.ones(N_LEGS, dtype=np.int64)
    out[[leg - 1 for leg in up_legs]] = 3
    return out


# -- the model ------------------------------------------------------------------------
def test_robot_stands_two_seconds_without_warning(intact: LeggedPhysics) -> None:
    """All legs in the initial state 1 (forward and down), servos holding it, for 2 s."""
    m, sim = intact.model, intact.simulator
    d = mujoco.MjData(m)
    mujoco.mj_setState(m, d, sim.stance(stance()), STATE_SPEC)  # dropped from 1 mm
    swing, lift = sim.targets(stance())
    d.ctrl[sim.ctrl_swing], d.ctrl[sim.ctrl_lift] = swing, lift
    heights = []
    for _ in range(int(round(2.0 / m.opt.timestep))):
        mujoco.mj_step(m, d)
        heights.append(d.qpos[2])
    heights = np.array(heights[int(round(0.2 / m.opt.timestep)):])  # after landing
    # the stated band: within 1 mm of the unloaded hip height 0.092 m, steady to 0.1 mm
    assert np.all(np.abs(heights - 0.092) < 1e-3)
    assert np.ptp(heights) < 1e-4
    assert all(w.number == 0 for w in d.warning)
    weight = mujoco.mj_getTotalmass(m) * -m.opt.gravity[2]
    load = sum(d.sensor(f"foot{leg}_force").data[0] for leg in range(1, N_LEGS + 1))
    assert load == pytest.approx(weight, rel=1e-3)
    # the COM sensor is the whole robot's centre of mass
    com = (m.body_mass[:, None] * d.xipos).sum(axis=0) / m.body_mass.sum()
    np.testing.assert_allclose(d.sensor("com").data, com, atol=1e-12)


# -- lower agents -----------------------------------------------------------------------
def test_each_leg_state_reaches_its_joint_targets(intact: LeggedPhysics) -> None:
    """Every leg into every state, one leg at a time (the others stand): the step arrives and
    the foot is where the state says, relative to its hip."""
    sim, m = intact.simulator, intact.model
    start = stance()
    init = intact.rest_state(start)
    targets = []
    for leg in range(N_LEGS):
        for state in (1, 2, 3, 4):
            t = stance()
            t[leg] = state
            targets.append(t)
    results = sim.simulate(np.repeat(init[None], len(targets), axis=0),
                           np.repeat(start[None], len(targets), axis=0), np.array(targets))
    data = mujoco.MjData(m)
    k = 0
    for leg in range(1, N_LEGS + 1):
        for state in (1, 2, 3, 4):
            res = results[k]
            k += 1
            assert res.reason == LowerAgentReason.REACHED and not res.tumbled, (leg, state)
            mujoco.mj_setState(m, data, res.end_state, STATE_SPEC)
            mujoco.mj_forward(m, data)
            torso = data.body("torso")
            rot = torso.xmat.reshape(3, 3)
            foot = rot.T @ (data.site(f"foot{leg}").xpos - torso.xpos)
            hip = m.body(f"hip{leg}").pos
            # down: the minimal model's +-swing; up: the foot is farther out (thigh 0.10 m and
            # shank 0.08 m turned up by the lift), so the same swing angle reaches farther
            reach = CONFIG.swing if state in (1, 2) else CONFIG.swing / 0.1 * (
                0.1 * math.cos(sim.lift) + 0.08 * math.sin(sim.lift))
            ahead = reach if state in (1, 3) else -reach
            assert foot[0] - hip[0] == pytest.approx(ahead, abs=3e-3), (leg, state)
            if state in (1, 2):
                assert data.site(f"foot{leg}").xpos[2] == pytest.approx(0.012, abs=1.5e-3)
            else:
                assert data.site(f"foot{leg}").xpos[2] > 0.012 + 0.03, (leg, state)


def test_step_sequence_lifts_before_swinging_and_lowers_after(intact: LeggedPhysics
                                                               ) -> None:
    sim = intact.simulator
    cfg = sim.config
    before, after = stance(), stance()
    before[0], after[0] = 2, 4  # leg 1 lifts (no swing)
    before[1], after[1] = 1, 2  # leg 2 drives on the ground
    before[2], after[2] = 4, 1  # leg 3 swings forward in the air and lands
    plan = sim.plan(before, after)
    t_swing, t_lower, end = cfg.lift_time_s, cfg.lift_time_s + cfg.swing_time_s, plan.end
    assert not plan.support_first
    assert end == pytest.approx(cfg.lift_time_s + cfg.swing_time_s + cfg.lower_time_s)
    ctrl = sim.control(before, after, int(round(end / sim.dt)) + 2)
    lift1 = ctrl[:, intact.model.actuator("lift1").id]
    swing3 = ctrl[:, intact.model.actuator("swing3").id]
    lift3 = ctrl[:, intact.model.actuator("lift3").id]
    k_swing, k_lower = int(round(t_swing / sim.dt)), int(round(t_lower / sim.dt))
    assert lift1[k_swing] == pytest.approx(sim.lift)  # up before any swing starts
    assert swing3[k_swing] == pytest.approx(-sim.swing) and lift3[k_lower] == pytest.approx(
        sim.lift)  # leg 3 still up and back when the lowering starts ...
    assert swing3[k_lower] == pytest.approx(sim.swing) and lift3[-1] == pytest.approx(0.0)
    # a phase no leg needs is skipped: a pure drive is a swing only
    drive = stance()
    drive[1] = 2
    assert sim.plan(stance(), drive).end == pytest.approx(cfg.swing_time_s)


def test_a_step_in_which_nothing_drives_lands_its_feet_before_others_lift(
        intact: LeggedPhysics) -> None:
    sim = intact.simulator
    cfg = sim.config
    before, after = stance(), stance()
    before[0], after[0] = 2, 4  # leg 1 lifts (no swing)
    before[2], after[2] = 4, 1  # leg 3 swings forward in the air and lands
    before[4], after[4] = 1, 4  # leg 5 lifts and swings back in the air
    plan = sim.plan(before, after)
    assert plan.support_first
    t_lower, t_lift = cfg.swing_time_s, cfg.swing_time_s + cfg.lower_time_s
    t_late = t_lift + cfg.lift_time_s
    assert plan.end == pytest.approx(t_late + cfg.swing_time_s)
    ctrl = sim.control(before, after, int(round(plan.end / sim.dt)) + 2)

    def at(name: str, t: float) -> float:
        return float(ctrl[int(round(t / sim.dt)), intact.model.actuator(name).id])

    # leg 3 has swung forward in the air and is down before leg 1 starts lifting
    assert at("swing3", t_lower) == pytest.approx(sim.swing)
    assert at("lift3", t_lift) == pytest.approx(0.0) and at("lift1", t_lift) == 0.0
    assert at("lift1", t_late) == pytest.approx(sim.lift)
    # leg 5 lifts with leg 1 and only then swings back
    assert at("swing5", t_late) == pytest.approx(sim.swing)
    assert at("lift5", t_late) == pytest.approx(sim.lift)
    assert at("swing5", plan.end) == pytest.approx(-sim.swing)
    # the old order, as a named choice: the same step lifts first
    old = TransitionSimulator(intact.model, intact.legged, dataclasses.replace(
        cfg, still_step_order="lift_first"), np.zeros(12, bool))
    assert not old.plan(before, after).support_first


def test_physics_failure_is_a_penalty_not_a_crash(intact: LeggedPhysics) -> None:
    sim = intact.simulator
    start = stance()
    init = intact.rest_state(start)
    state = init.copy()
    state[5] = np.nan  # a non-finite torso orientation
    res = sim.simulate(state[None], start[None], stance(2)[None])[0]
    assert res.reason == LowerAgentReason.DIVERGED


def test_physics_warning_is_a_penalty_not_a_crash() -> None:
    task = LeggedPhysics(CONFIG, evaluation_steps=STEPS)
    sim = task.simulator
    before = sim.batch.failures
    start = stance()
    init = sim.stance(start)
    init[sim.root_col + 2] = -1e11  # past mjMAXVAL: MuJoCo warns and resets at the first step
    res = sim.simulate(init[None], start[None], stance(2)[None])[0]
    assert res.reason == LowerAgentReason.DIVERGED
    assert sim.batch.failures == before + 1
    # on an absurd time step the torso touches the floor (at 2 s) before MuJoCo warns (at
    # 5 s): a step ends at its first verdict, here a tumble
    task.model.opt.timestep = 1.0
    for compiled in (True, False):
        sim.config = dataclasses.replace(sim.config, compiled_checks=compiled,
                                         first_check_steps=1, check_every_steps=1)
        res = sim.simulate(sim.stance(start)[None], start[None], stance(2)[None])[0]
        assert res.tumbled and res.reason == LowerAgentReason.REACHED
        assert res.fall_kind == TORSO_CONTACT and res.duration == 2.0


# -- the support polygon ----------------------------------------------------------------
def _sensors(n: int, feet: list[tuple[float, float]], com: tuple[float, float]) -> tuple:
    """Synthetic sensor rows: forces (12), positions (12 x 3), com, torso force, up axis."""
    force_adr = np.arange(12)
    pos_adr = 12 + 3 * np.arange(12)
    com_adr, torso_adr, up_adr = 48, 51, 52
    rows = np.zeros((n, 55))
    rows[:, pos_adr + 2] = 1.0  # the feet not named are unloaded, a metre up
    for k, (x, y) in enumerate(feet):
        rows[:, force_adr[k]] = 5.0
        rows[:, pos_adr[k]], rows[:, pos_adr[k] + 1], rows[:, pos_adr[k] + 2] = x, y, 0.0
    rows[:, com_adr], rows[:, com_adr + 1] = com
    rows[:, up_adr + 2] = 1.0
    return rows, force_adr, pos_adr, com_adr, torso_adr, up_adr


def test_support_check_rules() -> None:
    square = [(0.2, 0.15), (-0.2, 0.15), (-0.2, -0.15), (0.2, -0.15)]
    rows, fa, pa, ca, ta, ua = _sensors(100, square, (0.0, 0.0))
    cos10 = math.cos(math.radians(10))

    def check(r, persist=10, held_up=None, touch_z=-1.0):
        held = np.zeros((len(r), 12), bool) if held_up is None else held_up
        return support_check(r, held, fa, pa, ca, ta, ua, 0.5, touch_z, 0.0, persist, cos10)

    assert check(rows) == (-1, NO_TUMBLE)  # inside a square of loaded feet: stands
    out = rows.copy()
    out[40:, ca] = 0.3  # the COM leaves the polygon at row 40 and stays out
    assert check(out) == (49, COM_OUTSIDE)  # after the persistence time
    flicker = rows.copy()
    flicker[40:45, fa[:2]] = 0.1  # two feet unload briefly: a line, then the square again
    assert check(flicker) == (-1, NO_TUMBLE)
    tapping = rows.copy()  # the COM outside, back inside one row in four (a foot tapping)
    tapping[40:, ca] = 0.3
    tapping[43::4, ca] = 0.0
    # leaky: 3 rows out, 1 in, +2 every 4 rows: 8 at row 55 (in), 10 at row 57; a count
    # that the inside rows restarted would never reach 10
    assert check(tapping) == (57, COM_OUTSIDE)
    light = rows.copy()
    light[:, fa[:2]] = 0.4  # below the load threshold the feet do not count
    assert check(light) == (9, COM_OUTSIDE)
    tilt = rows.copy()
    tilt[30, ua + 2] = math.cos(math.radians(12))
    assert check(tilt) == (30, TILT)
    # a light foot resting on the floor (its centre at most touch_z high) is support
    assert check(light, touch_z=0.0) == (-1, NO_TUMBLE)
    lifted_light = light.copy()
    lifted_light[:, pa[:2] + 2] = 0.03  # ... a foot in the air is not
    assert check(lifted_light, touch_z=0.0) == (9, COM_OUTSIDE)
    # a foot the lower agents hold up is never support; loaded, the body has fallen onto it
    held = np.zeros((100, 12), bool)
    held[20:, 0] = True
    assert check(rows, held_up=held) == (20, LIFTED_FOOT)
    unloaded = rows.copy()
    unloaded[20:, fa[0]] = 0.0  # foot 0 lifted, resting on nothing
    unloaded[:, ca], unloaded[:, ca + 1] = 0.05, 0.05  # inside the square, not the triangle
    assert check(unloaded, touch_z=0.0) == (-1, NO_TUMBLE)  # on the floor, it holds
    assert check(unloaded, held_up=held, touch_z=0.0) == (29, COM_OUTSIDE)  # held up: not
    torso = rows.copy()
    torso[20, ta] = 1.0
    assert check(torso) == (20, TORSO_CONTACT)


def test_stable_stance_holds_and_one_side_lifted_tumbles(intact: LeggedPhysics) -> None:
    left, right = range(1, N_LEGS + 1, 2), range(2, N_LEGS + 1, 2)
    poses = [stance(), stance(1, 2, 11, 12), stance(*left), stance(*right)]
    intact.rest(poses)
    fell = [intact.stances[transition_key(p)][1] for p in poses]
    assert fell == [False, False, True, True]
    # and as a step from the initial stance: lifting one side tumbles, a tripod-like lift not
    idx = intact.steps([(stance(), p) for p in poses])
    steps = intact.table()
    tumbled, reason = steps.tumbled, steps.reason
    assert list(tumbled[idx]) == [0, 0, 1, 1]
    assert all(reason[i] == int(LowerAgentReason.REACHED) for i in idx[:2])


def test_a_step_stops_at_its_tumble_with_the_same_verdict(intact: LeggedPhysics) -> None:
    """Learning only needs to know that a step tumbled (the trial ends there, (17)): it is
    simulated up to the fall, not to its end, and says the same as the whole step does;
    a step that stands is the same to the bit either way."""
    sim = intact.simulator
    left = range(1, N_LEGS + 1, 2)
    start = stance()
    init = intact.rest_state(start)
    ends = np.array([stance(*left), stance(1, 2, 11, 12)])  # one side lifted; a tripod-like
    before = sim.batch.mj_steps
    full = sim.simulate(np.stack([init] * 2), np.stack([start] * 2), ends, stop_at_tumble=False)
    full_steps = sim.batch.mj_steps - before
    cut = sim.simulate(np.stack([init] * 2), np.stack([start] * 2), ends)
    cut_steps = sim.batch.mj_steps - before - full_steps
    assert [r.tumbled for r in full] == [r.tumbled for r in cut] == [True, False]
    assert cut[0].fall_time == full[0].fall_time and cut[0].fall_kind == full[0].fall_kind
    # the fallen step ends where the support rule saw the fall, the whole one later
    assert math.isclose(cut[0].duration, cut[0].fall_time)
    assert full[0].duration > cut[0].duration
    assert cut[0].reason == LowerAgentReason.REACHED
    np.testing.assert_array_equal(cut[1].end_state, full[1].end_state)
    assert cut[1].duration == full[1].duration and cut[1].reason == full[1].reason
    assert cut_steps < full_steps


# -- broken legs ------------------------------------------------------------------------
def test_broken_legs_carry_no_load_and_do_not_move(broken: LeggedPhysics) -> None:
    m = broken.model
    assert m.nu == 2 * (N_LEGS - 2)
    for leg in (1, 3):
        for kind in ("swing", "lift"):
            with pytest.raises(KeyError):
                m.actuator(f"{kind}{leg}")
        assert m.geom(f"foot{leg}").contype == 0 and m.geom(f"foot{leg}").conaffinity == 0
        np.testing.assert_allclose(m.geom_rgba[m.geom(f"shank{leg}").id], BROKEN_RGBA)
    gait = reached(broken, np.random.default_rng(3).integers(1, 5, (6, N_LEGS)))
    gait[:, [4, 6, 8, 10]] = 1  # the other left legs stand: the robot stays up longer
    run = continuous_run(broken, gait, keep_states=True)
    data = mujoco.MjData(m)
    rel = []
    for row in run["states"][::5]:
        mujoco.mj_setState(m, data, row, STATE_SPEC)
        mujoco.mj_forward(m, data)
        for leg in (1, 3):
            assert data.sensor(f"foot{leg}_force").data[0] == 0.0
        torso = data.body("torso")
        rel.append([torso.xmat.reshape(3, 3).T @ (data.site(f"foot{leg}").xpos - torso.xpos)
                    for leg in (1, 3)])
    rel = np.array(rel)
    assert np.abs(rel - rel[0]).max() < 1e-9  # folded and rigid on the torso
    assert rel[0][:, 2].min() > 0.0  # above the hips: out of the way


# -- cached steps against one continuous simulation ------------------------------------
def test_cached_steps_match_continuous_simulation(intact: LeggedPhysics) -> None:
    """The error the cache accepts: a step from the settled stance instead of from where the
    last one ended. Measured on random step sequences (20 sequences, legs half planted):
    mean 0.1 mm and 0.015 deg per step, at worst 2.3 mm and 1.1 deg; the tolerance here is
    the per-step worst case, 3 mm and 1.5 deg, and 0.5 mm / 0.05 deg on average."""
    rng = np.random.default_rng(1)
    pos_err, yaw_err, agree = [], [], 0
    for _ in range(20):
        seq = rng.integers(1, 5, size=(8, N_LEGS))
        seq[:, rng.random(N_LEGS) < 0.5] = 1
        chain = intact.chain(reached(intact, seq), initial_stance(intact))
        k = (chain["stopped_at"] or len(seq) + 1) - 1
        cont = continuous_run(intact, seq[: k + 1] if chain["stopped_at"] else seq)
        agree += int(cont["stopped_at"] == chain["stopped_at"])
        n = min(k, len(cont["poses"]) - 1)
        diff = chain["poses"][1:n + 1] - cont["poses"][1:n + 1]
        per_step = np.diff(np.vstack([np.zeros(3), diff]), axis=0)
        pos_err.extend(np.abs(per_step[:, :2]).max(axis=1))
        yaw_err.extend(np.abs(per_step[:, 2]))
    pos_err, yaw_err = np.array(pos_err), np.degrees(yaw_err)
    assert pos_err.size > 50
    assert pos_err.max() < 3e-3 and yaw_err.max() < 1.5
    assert pos_err.mean() < 5e-4 and yaw_err.mean() < 0.05
    assert agree >= 18  # the tumble verdict agrees but near the edge


def test_reference_gait_walks_the_intact_body_near_the_minimal_optimum(
        intact: LeggedPhysics) -> None:
    ref = intact.reference()
    assert ref["kind"] == "measured"
    assert 0.8 * ref["minimal_distance_per_step"] < ref["distance_per_step"] <= \
        1.05 * ref["minimal_distance_per_step"]
    cont = continuous_run(intact, ref["targets"])
    assert cont["stopped_at"] is None
    assert abs(cont["poses"][-1, 0] - ref["poses"][-1, 0]) < 0.01 * ref["poses"][-1, 0]


def test_a_reference_is_measured_once_a_process_for_the_same_body(intact: LeggedPhysics,
                                                                  monkeypatch, tmp_path
                                                                  ) -> None:
    ref = intact.reference()
    again = LeggedPhysics(CONFIG, evaluation_steps=STEPS)
    assert again.reference()["distance_per_step"] == ref["distance_per_step"]
    np.testing.assert_array_equal(again.reference()["targets"], ref["targets"])
    assert again.simulator.batch.mj_steps == 0  # nothing simulated: it was measured before
    again.reference()["targets"][:] = 0  # each run has its own copy
    assert LeggedPhysics(CONFIG, evaluation_steps=STEPS).reference()["targets"].all()
    # what the key holds: the same body measures once, anything it depends on anew
    import qdsega.tasks.legged.physics as physics_module
    import qdsega.tasks.legged.reference as reference_module

    measured = []
    monkeypatch.setattr(physics_module, "_REFERENCES", {})
    # and no earlier process's (test_a_reference_an_earlier_process_measured_...)
    monkeypatch.setenv(reference_module.REFERENCES_DIR_ENV, str(tmp_path / "none yet"))
    monkeypatch.setattr(reference_module, "reference_gait",
                        lambda physics: measured.append(physics) or {"n": len(measured)})
    slower = dataclasses.replace(LeggedPhysicsConfig(), swing_time_s=0.25)
    bodies = [((), None, STEPS), ((), None, STEPS), ((), slower, STEPS), ((1, 3), None, STEPS),
              ((), None, 20)]
    got = [LeggedPhysics(CONFIG, legs, config, evaluation_steps=n).reference()["n"]
           for legs, config, n in bodies]
    assert got == [1, 1, 2, 3, 4]


def test_a_reference_an_earlier_process_measured_is_read_back_as_it_was_measured(
        monkeypatch) -> None:
    import os

    import qdsega.tasks.legged.physics as physics_module
    from qdsega.io import json_text, read_json
    from qdsega.numba_cache import package_digest
    from qdsega.tasks.legged.reference import REFERENCES_DIR_ENV

    small = dataclasses.replace(LeggedPhysicsConfig(), reference_search_physics=8,
                                reference_search_continuous=2, reference_climb_iterations=1,
                                reference_climb_continuous=2)
    monkeypatch.setattr(physics_module, "_REFERENCES", {})
    first = LeggedPhysics(CONFIG, (1, 3), small, evaluation_steps=STEPS)
    measured = first.reference()
    (stored,) = Path(os.environ[REFERENCES_DIR_ENV]).rglob("*.json")
    assert stored.parent.name == package_digest()  # an edit of the sources measures anew
    assert read_json(stored)["key"] == first.reference_key()

    def later(config=small):  # a new process: nothing in its memory
        monkeypatch.setattr(physics_module, "_REFERENCES", {})
        physics = LeggedPhysics(CONFIG, (1, 3), config, evaluation_steps=STEPS)
        return physics, physics.reference()

    # read back under other speed-only settings: nothing simulated, the same reference
    again, ref = later(dataclasses.replace(small, nthread=1, batch_limit=16))
    assert again.simulator.batch.mj_steps == 0
    assert json_text(ref) == json_text(measured)
    assert ref["targets"].dtype == measured["targets"].dtype
    np.testing.assert_array_equal(ref["poses"], measured["poses"])
    # a damaged file is measured again, to the same reference, and rewritten
    stored.write_text("{")
    third, ref = later()
    assert third.simulator.batch.mj_steps > 0 and json_text(ref) == json_text(measured)
    assert read_json(stored)["key"] == first.reference_key()
    # what changes a result is another key
    slower = LeggedPhysics(CONFIG, (1, 3), dataclasses.replace(small, swing_time_s=0.25),
                           evaluation_steps=STEPS)
    assert slower.reference_key() != first.reference_key()


def test_broken_reference_is_a_measured_gait_that_walks_continuously(
        broken: LeggedPhysics) -> None:
    ref = broken.reference()
    # every gait of the minimal optimal family falls in this model (module docstring of
    # ``search``); the climb from the search's best and from the intact optimum finds one
    # that stands and drives in more steps
    assert ref["family_fallen"] == ref["family_size"] > 0
    assert ref["kind"] == "measured" and ref["source"] == "climb"
    assert ref["climb"]["moves"] > 0 and ref["distance_per_step"] > 0.0
    climb = ref["climb"]  # how it was found: from which start, after how many moves
    assert climb["start_names"] == ["search", "intact minimal optimum"]
    assert len(climb["climbs"]) == climb["starts"] == 2
    assert climb["from_start"] == 1  # the intact optimum's climb, which drives every step
    assert climb["stand_cached"] > climb["run_continuously"] == 16
    assert ref["period"] == ref["targets"][:6].T.tolist()
    assert np.all(ref["targets"][:, [0, 2]] == broken.legged.initial_leg_state)
    cont = continuous_run(broken, ref["targets"])
    assert cont["stopped_at"] is None
    assert cont["poses"][-1, 0] == pytest.approx(ref["poses"][-1, 0], abs=1e-12)
    # and on cached steps it stands too
    assert broken.chain(ref["targets"], initial_stance(broken))["stopped_at"] is None


def test_the_broken_reference_walks_as_far_as_a_gait_learning_found(broken: LeggedPhysics
                                                                    ) -> None:
    """The reference is the optimum every broken-phase ratio divides by: a greedy gait that
    learning found on this body (``data/``: ``centred``, seed 0, generation 150; 1.43 times
    the reference before the climb, issue 12), run continuously, must not walk farther."""
    record = json.loads((Path(__file__).parent / "data" /
                         "learned_gait_centred_seed0_gen150.json").read_text())
    assert tuple(record["broken_legs"]) == broken.broken_legs
    run = continuous_run(broken, reached(broken, np.array(record["leg_states"])))
    assert run["stopped_at"] is None
    learned = float(run["poses"][-1, 0]) / STEPS
    assert learned > 1.3 * broken.reference()["search"]["distance_per_step"]
    assert broken.reference()["distance_per_step"] >= learned


def test_step_result_does_not_depend_on_its_batch(intact: LeggedPhysics) -> None:
    sim = intact.simulator
    rng = np.random.default_rng(5)
    before = np.ones((6, N_LEGS), dtype=np.int64)
    after = rng.integers(1, 5, (6, N_LEGS))
    init = np.repeat(intact.rest_state(before[0])[None], 6, axis=0)
    together = sim.simulate(init, before, after)
    for i in (0, 3, 5):
        alone = sim.simulate(init[i:i + 1], before[i:i + 1], after[i:i + 1])[0]
        np.testing.assert_array_equal(alone.end_state, together[i].end_state)
        assert alone.reason == together[i].reason and alone.tumbled == together[i].tumbled


@pytest.mark.skipif(not CAN_STEP_COMPILED, reason="MuJoCo's library not found for numba")
def test_steps_expected_to_stand_go_first_longest_ramps_first_and_change_nothing(
        intact: LeggedPhysics, monkeypatch) -> None:
    # the threads take a batch's steps longest first (expect_fall: the guesses' hint), so
    # that a short one runs alone at the batch's end; the steps are the same in any order
    sim = intact.simulator
    rng = np.random.default_rng(9)
    before = np.ones((6, N_LEGS), dtype=np.int64)
    after = rng.integers(1, 5, (6, N_LEGS))
    init = np.repeat(intact.rest_state(before[0])[None], 6, axis=0)
    hint = np.array([True, False, True, False, False, True])
    orders = []
    compiled = sim.batch.compiled
    monkeypatch.setattr(sim.batch, "compiled", lambda *a, order, **k: (
        orders.append(list(order)), compiled(*a, order=order, **k))[1])
    plain, hinted = sim.simulate(init, before, after), sim.simulate(init, before, after,
                                                                    expect_fall=hint)
    ramp_end = [sim.plan(b, a).end for b, a in zip(before, after, strict=True)]
    assert orders[0] == sorted(range(6), key=lambda i: (-ramp_end[i], i))
    assert orders[1] == sorted(range(6), key=lambda i: (hint[i], -ramp_end[i], i))
    assert orders[0] != orders[1]
    for x, y in zip(plain, hinted, strict=True):
        np.testing.assert_array_equal(x.end_state, y.end_state)
        assert (x.reason, x.tumbled, x.duration, x.fall_kind) == \
            (y.reason, y.tumbled, y.duration, y.fall_kind)
        np.testing.assert_array_equal(x.fall_time, y.fall_time)  # nan where it stood
    with pytest.raises(ValueError, match="expect_fall must be"):
        sim.simulate(init, before, after, expect_fall=hint[:5])


def test_batches_cut_at_the_limit_give_the_same_steps_and_stances(intact: LeggedPhysics
                                                                    ) -> None:
    # the rows a batch holds are bounded by simulating at most batch_limit at a time
    whole, cut = (TransitionSimulator(intact.model, CONFIG, LeggedPhysicsConfig(batch_limit=n),
                                      np.zeros(N_LEGS, dtype=bool)) for n in (256, 2))
    rng = np.random.default_rng(6)
    before = rng.integers(1, 5, (5, N_LEGS))
    after = rng.integers(1, 5, (5, N_LEGS))
    stances_whole, fell_whole = whole.rest_states(before)
    stances_cut, fell_cut = cut.rest_states(before)
    np.testing.assert_array_equal(stances_cut, stances_whole)
    np.testing.assert_array_equal(fell_cut, fell_whole)
    for options in ({}, {"keep_states": True, "stop_at_tumble": False, "rule": "continuous"}):
        a = whole.simulate(stances_whole, before, after, **options)
        b = cut.simulate(stances_whole, before, after, **options)
        assert len(b) == 5
        for x, y in zip(a, b, strict=True):
            np.testing.assert_array_equal(x.end_state, y.end_state)
            assert (x.reason, x.tumbled, x.duration) == (y.reason, y.tumbled, y.duration)
            if options:
                np.testing.assert_array_equal(x.states, y.states)
    assert whole.batch.mj_steps == cut.batch.mj_steps


def test_the_check_schedule_changes_no_step_and_saves_rows(intact: LeggedPhysics) -> None:
    # checks in Python: the verdict asked for at 19 rows and often after the ramps (the
    # default) against every 25 rows (before 2026-12-24): the same steps, tumbling and
    # arriving, fewer rows simulated
    every25 = LeggedPhysicsConfig(first_check_steps=25, arrival_check_after_steps=10 ** 6,
                                  compiled_checks=False)
    sims = [TransitionSimulator(intact.model, CONFIG, config, np.zeros(N_LEGS, dtype=bool))
            for config in (LeggedPhysicsConfig(compiled_checks=False), every25)]
    rng = np.random.default_rng(12)
    before = rng.integers(1, 5, (16, N_LEGS))
    after = rng.integers(1, 5, (16, N_LEGS))
    stances, _ = sims[0].rest_states(before)
    settling = sims[0].batch.mj_steps
    for options in ({}, {"keep_states": True, "stop_at_tumble": False, "rule": "continuous"}):
        a, b = (sim.simulate(stances, before, after, **options) for sim in sims)
        for x, y in zip(a, b, strict=True):
            np.testing.assert_array_equal(x.end_state, y.end_state)
            assert (x.reason, x.tumbled, x.duration) == (y.reason, y.tumbled, y.duration)
            if options:
                np.testing.assert_array_equal(x.states, y.states)
        assert 0 < sum(x.tumbled for x in a) < len(a)  # both kinds of verdict
    assert sims[0].batch.mj_steps - settling < 0.97 * sims[1].batch.mj_steps


@pytest.mark.skipif(not CAN_STEP_COMPILED, reason="MuJoCo's library not found for numba")
def test_steps_judged_row_by_row_in_the_compiled_loop_are_the_python_checks_steps(
        intact: LeggedPhysics) -> None:
    # compiled_checks (the default) judges every row in one loop without the GIL; the checks
    # in Python judge chunks: the same rows and verdicts, and no row past the verdict
    sims = [TransitionSimulator(intact.model, CONFIG, LeggedPhysicsConfig(compiled_checks=c),
                                np.zeros(N_LEGS, dtype=bool)) for c in (True, False)]
    rng = np.random.default_rng(13)
    before = rng.integers(1, 5, (24, N_LEGS))
    after = rng.integers(1, 5, (24, N_LEGS))
    stances, _ = sims[1].rest_states(before)
    rows = [sim.batch.mj_steps for sim in sims]
    for options in ({}, {"rule": "continuous"},
                    {"keep_states": True, "stop_at_tumble": False, "rule": "continuous"}):
        a, b = (sim.simulate(stances, before, after, **options) for sim in sims)
        for x, y in zip(a, b, strict=True):
            np.testing.assert_array_equal(x.end_state, y.end_state)
            assert (x.reason, x.tumbled, x.duration, x.fall_kind) == \
                (y.reason, y.tumbled, y.duration, y.fall_kind)
            np.testing.assert_array_equal(x.fall_time, y.fall_time)  # nan where it stood
            if options.get("keep_states"):
                np.testing.assert_array_equal(x.states, y.states)
        assert 0 < sum(x.tumbled for x in a) < len(a)  # both kinds of verdict
    compiled, python = (sim.batch.mj_steps - r for sim, r in zip(sims, rows, strict=True))
    assert compiled < python
    assert sims[0].batch.failures == sims[1].batch.failures


def test_step_kernel_composes_body_frame_steps_and_pays_reward_17() -> None:
    from qdsega.layered import Outcome
    from qdsega.tasks.legged.physics import LeggedPhysicsData, LeggedSteps
    from qdsega.tasks.legged.physics import _step as _phys_step
    from qdsega.tasks.legged.task import legged_params

    pairs = np.array([[0, 1, 2, -1]])
    steps = LeggedSteps(delta=np.array([[0.1, 0.02, 0.1]] * 3), tumbled=np.array([0, 1, 0]),
                        reason=np.array([0, 0, int(LowerAgentReason.SATURATED)]))
    data = LeggedPhysicsData(np.ones((1, N_LEGS), dtype=np.int64), np.zeros(4, dtype=np.int64),
                             pairs, steps, legged_params(CONFIG), -77.0)
    rng = np.random.default_rng(0)
    env = np.array([1.0, 2.0, math.pi / 2])
    r, code, _, why = _phys_step(data, 0, 0, 0, env, rng)
    # facing +y: forward 0.1 goes to +y, left 0.02 goes to -x
    np.testing.assert_allclose(env, [0.98, 2.1, math.pi / 2 + 0.1], atol=1e-12)
    d0 = math.hypot(CONFIG.light_distance - 1.0, 2.0)
    d1 = math.hypot(CONFIG.light_distance - 0.98, 2.1)
    assert r == pytest.approx(CONFIG.reward_scale * (d0 - d1) - 0.1)
    assert code == int(Outcome.CONTINUE) and why == int(LowerAgentReason.REACHED)
    # the turn term's variant charges the cached step's turn (0.1 rad) x its weight
    turning = data._replace(params=legged_params(dataclasses.replace(CONFIG, turn_weight=30.0)))
    r_turn, _, _, _ = _phys_step(turning, 0, 0, 0, np.array([1.0, 2.0, math.pi / 2]), rng)
    assert r_turn == pytest.approx(r - 30.0 * 0.1, abs=1e-12)
    r, code, _, _ = _phys_step(data, 0, 1, 0, env.copy(), rng)
    assert (r, code) == (CONFIG.tumble_penalty, int(Outcome.PENALTY))
    r, code, _, why = _phys_step(data, 0, 2, 0, env.copy(), rng)
    assert (r, code, why) == (-77.0, int(Outcome.LOWER_AGENT_PENALTY),
                              int(LowerAgentReason.SATURATED))
    before = env.copy()
    _, code, _, _ = _phys_step(data, 0, 3, 0, env, rng)
    assert code == int(Outcome.MISSING)
    np.testing.assert_array_equal(env, before)  # a missing step moves nothing


def test_body_delta_is_in_the_start_frame() -> None:
    start = (1.0, 2.0, math.pi / 2)
    end = (1.0, 2.5, math.pi / 2 + 0.1)
    np.testing.assert_allclose(body_delta(start, end), (0.5, 0.0, 0.1), atol=1e-12)
    state = np.zeros(1 + 7)
    state[1:8] = [0.3, -0.2, 0.09, math.cos(0.2), 0, 0, math.sin(0.2)]  # yaw 0.4
    assert torso_pose(state, 0) == pytest.approx((0.3, -0.2, 0.4))


def test_physics_config_refuses_bad_values() -> None:
    with pytest.raises(ValueError):
        LeggedPhysicsConfig(swing_time_s=0.0)
    with pytest.raises(ValueError):
        LeggedPhysicsConfig(nthread=0)
    with pytest.raises(ValueError, match="check_every_steps"):
        LeggedPhysicsConfig(check_every_steps=0)
    for name in ("check_every_steps", "first_check_steps", "arrival_check_every_steps",
                 "look_ahead", "batch_limit"):
        with pytest.raises(ValueError, match=f"{name} must be >= 1, got 0"):
            LeggedPhysicsConfig(**{name: 0})
    LeggedPhysicsConfig(arrival_check_after_steps=0)  # checks from the ramps' end on
    with pytest.raises(ValueError, match="arrival_check_after_steps must be >= 0, got -1"):
        LeggedPhysicsConfig(arrival_check_after_steps=-1)


# -- the experiment on the physics backend -----------------------------------------------
def _run(tmp_path, name, *extra, stop_after=None):
    from experiments import legged_leg_failure as exp

    out = tmp_path / name
    argv = ["--backend", "physics", "--seed", "3", "--out", str(out), "--trials", "60",
            "--generations-before", "2", "--generations-after", "1", "--quiet", *extra]
    assert exp.main(argv, stop_after=stop_after) == 0
    return out


def test_experiment_runs_on_physics_and_resumes_exactly(tmp_path, intact, broken) -> None:
    broken_physics = broken  # the name is taken for a video below
    full = _run(tmp_path, "full", "--video")
    rows = (full / "metrics.csv").read_text().splitlines()
    assert len(rows) == 4 and "cached_steps" in rows[0]
    with open(full / "metrics.csv") as f:
        by_gen = {int(row["generation"]): row for row in csv.DictReader(f)}
    # the headline columns are the recorded greedy gait run without the cache; the
    # trial loop's own are the cached_* ones
    for gen, task in ((2, intact), (3, broken)):
        record = json.loads((full / "episodes" / f"gen{gen:03d}.json").read_text())
        run = continuous_run(task, np.array(record["leg_states"][1:]))
        row = by_gen[gen]
        assert int(row["continuous_stopped_at"]) == (run["stopped_at"] or 0)
        assert int(row["greedy_tumbled"]) == int(run["stopped_at"] is not None)
        assert float(row["distance_per_step"]) == pytest.approx(
            run["poses"][-1, 0] / 30, abs=1e-12)
        assert float(row["lateral_per_step"]) == pytest.approx(
            run["poses"][-1, 1] / 30, abs=1e-12)
        assert float(row["heading_deg"]) == pytest.approx(
            math.degrees(run["poses"][-1, 2]), abs=1e-9)
        assert float(row["cached_distance_per_step"]) == pytest.approx(
            record["episode"]["env"][-1][0] / 30, abs=1e-12)
        cached, continuous = float(row["cached_distance_per_step"]), float(row["distance_per_step"])
        unseen_stop = row["greedy_tumbled"] == "1" and row["cached_greedy_tumbled"] == "0"
        assert row["cache_agrees"] == str(int(
            not unseen_stop and abs(continuous - cached) <= 0.05 * abs(cached)))
    record = json.loads((full / "config.json").read_text())
    assert record["experiment_config"]["backend"] == "physics"
    assert record["reference"]["broken"]["reference_gait"]["kind"] == "measured"
    assert (full / "figures" / "tracks.png").exists()
    # --video: the generation before the failure (intact) and the last (legs 1, 3 red)
    from qdsega.sim.render import read_video

    intact, broken = (read_video(full / "videos" / f"gen{g:03d}.mp4") for g in (2, 3))
    assert intact.shape[1:] == broken.shape[1:] == (480, 640, 3)
    assert len(intact) > 1 and len(broken) > 1

    def red_pixels(video):  # the broken legs' colour, allowing for H.264 and shading
        r, g, b = (video[..., i].astype(int) for i in range(3))
        return int(((r > 120) & (r > 2 * g) & (r > 2 * b)).sum())

    # the red nose marks the front in both; two folded red legs add far more
    assert red_pixels(broken) / len(broken) > 3 * red_pixels(intact) / len(intact)
    # begun under other speed-only settings, resumed under the preset's: the same run (they
    # name no variant, so the resumed run is not refused as another's)
    _run(tmp_path, "part", "--override", "physics.nthread=1", "--override",
         "physics.batch_limit=16", stop_after=2)
    begun = json.loads((tmp_path / "part" / "config.json").read_text())
    assert begun["physics"]["nthread"] == 1 and begun["preset"]["name"] == "paper"
    _run(tmp_path, "part", "--resume")  # as a fresh process would: an empty step cache

    def results(path):  # what the cache holds, the physics done and the time differ
        with open(path / "metrics.csv") as f:
            return [{k: v for k, v in row.items()
                     if k not in ("cached_steps", "mj_steps", "physics_warnings", "peak_rss_mb",
                                  "wall_s")}
                    for row in csv.DictReader(f)]

    assert results(tmp_path / "part") == results(full)
    # why a gait turns: the learned gait beside what its action set allows, on this run
    from experiments import legged_turning

    row = legged_turning.run_row(full, 3)
    assert (row["broken_legs"], row["generation"], row["seed"]) == ("1,3", 3, 3)
    optimum = float(by_gen[3]["optimal_distance_per_step"])
    assert row["reference_m"] == round(optimum, 5)
    assert row["learned_ratio"] == round(float(by_gen[3]["distance_per_step"]) / optimum, 3)
    assert math.isfinite(row["ceiling_cached_ratio"])  # the broken body has a gait here
    assert row["ceiling_cached_steps"] == 30 and math.isfinite(row["ceiling_ratio"])
    assert row["optimal17_cached_steps"] <= 30
    # the farthest trials never take a step that ends them
    assert math.isnan(row["straight_cached_ratio"]) or row["straight_cached_steps"] == 30
    # relearning: no trials give back the run's own greedy gait (the same kernels, data and
    # table as the run); a generation's trials under a variant reward give a gait run on
    record = json.loads((full / "episodes" / "gen003.json").read_text())
    from qdsega.config import QDSEGAConfig
    from qdsega.policy import load_policy

    subset, q = load_policy(full / "episodes" / "gen003.policy.npz")
    task = LeggedTask(CONFIG, (1, 3), broken_physics, evaluation_steps=STEPS)  # the run's
    again = legged_turning.relearned_actions(
        task, subset, q, QDSEGAConfig(trials_per_generation=60), 0, np.random.default_rng(0))
    assert again["actions"] == record["episode"]["actions"]
    variant = legged_turning.run_row(full, 3, turn_weight=100.0, relearn=1, seed=5)
    assert variant["relearned_generations"] == 1 and variant["optimal17_turn_weight"] == 100.0
    assert variant["relearned_cached_steps"] <= 30 and math.isfinite(variant["relearned_ratio"])
    again = legged_turning.run_row(full, 3, turn_weight=100.0, relearn=1, seed=5)
    assert variant.keys() == again.keys()
    for key, value in variant.items():  # NaN where a trial does not exist
        assert value == again[key] or (value != value and again[key] != again[key]), key
    assert variant["relearned_from"] == "recorded table"
    fresh = legged_turning.run_row(full, 3, relearn=1, fresh=True, temperature=3.0,
                                   heading_angles=(-45.0, -15.0, -5.0, 5.0, 15.0, 45.0))
    assert fresh["relearned_from"] == "new table" and fresh["relearned_temperature"] == 3.0
    assert fresh["relearned_heading_angles"] == "-45,-15,-5,5,15,45"
    assert fresh["relearned_cached_steps"] <= 30 and math.isfinite(fresh["relearned_ratio"])
    with pytest.raises(ValueError, match="generation 1 was not recorded"):
        legged_turning.run_row(full, 1)
    with pytest.raises(ValueError, match="not a run directory"):
        legged_turning.run_row(tmp_path, 3)


def test_a_speed_only_override_needs_physics_and_a_speed_only_setting(tmp_path, capsys):
    from experiments import legged_leg_failure as exp

    for override, message in (("physics.nthread=1", "--backend physics"),
                              ("physics.nthread=0", "nthread")):
        with pytest.raises(SystemExit) as err:
            exp.main(["--seed", "0", "--out", str(tmp_path / "s"), "--override", override,
                      *(["--backend", "physics"] if "=0" in override else [])])
        assert err.value.code == 2 and message in capsys.readouterr().err
        assert not (tmp_path / "s").exists()


def test_video_needs_physics(tmp_path, capsys) -> None:
    from experiments import legged_leg_failure as exp

    with pytest.raises(SystemExit) as err:
        exp.main(["--seed", "0", "--out", str(tmp_path / "v"), "--video"])
    assert err.value.code == 2
    assert "--video" in capsys.readouterr().err
    assert not (tmp_path / "v").exists()


def test_episode_frames_render_headless(intact: LeggedPhysics) -> None:
    from qdsega.sim.render import OffscreenRenderer
    from qdsega.tasks.legged.reference import episode_frames

    renderer = OffscreenRenderer(intact.model, 160, 120, camera="track")
    try:
        frames, fps = episode_frames(intact, intact.reference()["targets"][:2], renderer,
                                     fps=10.0)
    finally:
        renderer.close()
    assert fps == pytest.approx(10.0) and len(frames) >= 5 and frames[0].shape == (120, 160, 3)
    assert frames[0].std() > 5  # not a blank image


def test_support_scan_in_pieces_is_one_scan() -> None:
    """The support rule run on a trajectory piece by piece (as a step's simulation checks
    it after each chunk), each piece with the count the last left, answers as one scan."""
    rng = np.random.default_rng(3)
    fa, pa = np.arange(0, 4), np.arange(4, 16, 3)
    ca, ta, ua = 16, 19, 20
    rows = np.zeros((60, 23))
    rows[:, fa] = 5.0
    rows[:, ua + 2] = 1.0
    rows[:, pa] = np.array([0.1, -0.1, 0.1, -0.1])
    rows[:, pa + 1] = np.array([0.1, 0.1, -0.1, -0.1])
    rows[:, ca] = np.where(rng.random(60) < 0.6, 0.3, 0.0)  # the COM in and out
    held = np.zeros((60, 4), bool)
    args = (fa, pa, ca, ta, ua, 0.5, -1.0, 0.0, 5, math.cos(math.radians(10)))

    def in_pieces(rows, held, args):
        k, outside = 0, 0
        for stop in (7, 13, 14, 30, 60):
            row, kind, outside = support_scan(rows[:stop], held, k, outside, *args)
            if row >= 0:
                break
            k = stop
        return row, kind

    whole = support_scan(rows, held, 0, 0, *args)
    assert whole[:2] == support_check(rows, held, *args)
    assert whole[1] == COM_OUTSIDE
    assert in_pieces(rows, held, args) == whole[:2]
    # the held-up rows are read by the row's number, whatever piece it is in: foot 3 is
    # light but rests on the floor, foot 0 is held up from row 20 and lands on row 33
    calm = rows.copy()
    calm[:, ca] = np.where(rng.random(60) < 0.2, 0.3, -0.05)  # inside: also without foot 0
    calm[:, ca + 1] = -0.05
    calm[:, fa[3]] = 0.1
    held[20:, 0] = True
    calm[20:33, fa[0]] = 0.0
    calm[20:33, pa[0] + 2] = 0.03
    resting = (fa, pa, ca, ta, ua, 0.5, 0.001, 0.0, 5, math.cos(math.radians(10)))
    whole = support_scan(calm, held, 0, 0, *resting)
    assert whole[:2] == (33, LIFTED_FOOT)
    assert in_pieces(calm, held, resting) == whole[:2]


def test_a_learned_step_that_rolls_onto_its_lifted_feet_falls_from_either_start(
        intact: LeggedPhysics) -> None:
    """Issue 12: the third step of a greedy gait learned under the old rule (seed 20,
    generation 10) rolls the body onto its lifted right feet (6.8 deg). Its verdict used to
    hang on the start: 11 rows outside from a settled stance (stands), 12 from where the
    step before left the robot (falls). It falls from both now."""
    sim = intact.simulator
    gait = np.array([[4, 4, 2, 3, 4, 1, 4, 2, 2, 4, 2, 3],
                     [1, 3, 2, 3, 4, 2, 1, 3, 4, 4, 1, 4],
                     [2, 4, 4, 4, 3, 4, 4, 2, 2, 4, 2, 4]])
    state, before = intact.rest_state(stance()), stance()
    for after in gait[:2]:
        res = sim.simulate(state[None], before[None], after[None])[0]
        assert not res.tumbled and res.reason == LowerAgentReason.REACHED
        state, before = res.end_state, after
    settled = intact.rest_state(before)
    for start in (settled, state):
        res = sim.simulate(start[None], before[None], gait[2][None])[0]
        assert res.tumbled
    assert intact.chain(gait, stance())["stopped_at"] == 3
    assert continuous_run(intact, gait)["stopped_at"] == 3


def test_cached_and_continuous_agree_on_a_recorded_learned_gait(intact: LeggedPhysics
                                                                ) -> None:
    """Issue 12: a greedy gait that learning produced (``data/``, seed 20, generation 20)
    walks as the cache says when run as one continuous simulation: no stop the cache did
    not see, the distance within 5 %, and every step's verdict the same from its settled
    stance and from where the step before ended."""
    record = json.loads((Path(__file__).parent / "data" /
                         "learned_gait_seed20_gen20.json").read_text())
    legs = reached(intact, np.array(record["leg_states"]))
    cached = intact.chain(legs, initial_stance(intact))
    run = continuous_run(intact, legs, keep_states=False)
    assert cached["stopped_at"] is None and run["stopped_at"] is None
    assert cached["poses"][-1, 0] / STEPS == pytest.approx(record["cached_distance_per_step"],
                                                           rel=1e-6)
    assert abs(run["poses"][-1, 0] - cached["poses"][-1, 0]) <= 0.05 * cached["poses"][-1, 0]
    sim = intact.simulator
    state, before = intact.rest_state(stance()), stance()
    for after in legs:
        settled = intact.rest_state(before)
        from_rest, from_last = sim.simulate(np.stack([settled, state]), np.stack([before] * 2),
                                            np.stack([after] * 2))
        assert from_rest.tumbled == from_last.tumbled == False  # noqa: E712
        assert from_rest.reason == from_last.reason == LowerAgentReason.REACHED
        state, before = from_last.end_state, after


def test_a_step_whose_verdict_depends_on_its_start_is_cached_as_the_worse() -> None:
    """Issue 12: step 6 of a greedy gait learned under the rule before the hysteresis (seed
    1, generation 10), with feet on the floor read as within 2 mm (the clearance then):
    it counts 8 physics steps outside its polygon from a settled stance and 13 from where
    step 5 left the robot, tipping 2.8-2.9 deg. Under a continuous run's rule (12 steps, 4
    deg) it stands from the first start and falls from the second; the cached step, the
    one learning meets, is judged by the stricter rule and falls: the worse of the two.
    (With today's 6 mm it stands from both starts in a continuous run.) The case is of the
    model before the elliptic friction cone, so it is built with the pyramidal one."""
    intact = LeggedPhysics(CONFIG, (), dataclasses.replace(LeggedPhysicsConfig(),
                                                           touch_clearance_m=0.002),
                           evaluation_steps=STEPS)
    intact.model.opt.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL  # nothing simulated yet
    sim = intact.simulator
    gait = np.array([[2, 2, 3, 2, 2, 3, 4, 1, 4, 2, 4, 4], [2, 3, 2, 4, 3, 1, 4, 1, 3, 3, 1, 2],
                     [2, 1, 2, 2, 1, 2, 1, 3, 4, 2, 2, 3], [4, 2, 4, 4, 2, 2, 2, 1, 1, 2, 2, 3],
                     [4, 2, 1, 4, 4, 2, 4, 2, 2, 2, 3, 2], [2, 3, 2, 4, 3, 1, 4, 1, 3, 3, 1, 2]])
    state, before = intact.rest_state(stance()), stance()
    for after in gait[:5]:
        res = sim.simulate(state[None], before[None], after[None], rule="continuous")[0]
        assert not res.tumbled
        state, before = res.end_state, after
    settled = intact.rest_state(before)
    both = (np.stack([settled, state]), np.stack([before] * 2), np.stack([gait[5]] * 2))
    from_rest, from_last = sim.simulate(*both, rule="continuous")
    assert not from_rest.tumbled and from_last.tumbled
    assert all(r.tumbled for r in sim.simulate(*both, rule="cached"))
    assert intact.chain(gait, stance())["stopped_at"] is not None


def test_a_narrower_cached_band_gives_a_start_dependent_step_the_worse_verdict(
        intact: LeggedPhysics) -> None:
    """Issue 12: steps 1-2 of a greedy gait learned under today's rule (lat100six seed 3,
    generation 99, README). Step 2 rolls the body 2.4 deg onto two loaded feet from its
    settled stance, 3.0 deg from where step 1 left it (the start shifts a learned step's
    tilt by up to 0.56 deg), and the far held-down feet leave the 6 mm band: it stands from
    the first start and falls from the second, so the cache said walk where the continuous
    run fell. The cached rule read with a band narrower by that shift (4.5 mm) judges it
    from its settled stance as a tumble, the worse of the two, and the cached gait stops
    where the continuous one does."""
    gait = np.array([[2, 2, 1, 2, 3, 2, 1, 1, 2, 2, 2, 3], [2, 2, 4, 2, 1, 3, 2, 2, 4, 3, 4, 1]])
    sim = intact.simulator
    settled = intact.rest_state(gait[0])
    assert not sim.simulate(settled[None], gait[:1], gait[1:])[0].tumbled
    assert intact.chain(gait, stance())["stopped_at"] is None
    assert continuous_run(intact, gait)["stopped_at"] == 2
    narrow = LeggedPhysics(CONFIG, (), LeggedPhysicsConfig(cached_touch_clearance_m=0.0045),
                           evaluation_steps=STEPS)
    res = narrow.simulator.simulate(narrow.rest_state(gait[0])[None], gait[:1], gait[1:])[0]
    assert res.tumbled and res.fall_kind == COM_OUTSIDE
    assert narrow.chain(gait, stance())["stopped_at"] == 2
    assert continuous_run(narrow, gait)["stopped_at"] == 2  # the continuous rule is unchanged


@pytest.mark.parametrize("gait", [
    # step 7 of the greedy gait of generation 66, exterior_max seed 2 (README)
    ["311123422311", "322444144332"],
    # steps 1-2 of lat100six seed 3, generation 99 (the test above)
    ["221232112223", "224213224341"],
])
def test_a_step_that_falls_only_after_a_previous_step_is_cached_as_a_tumble_from_two_starts(
        gait: list[str], intact: LeggedPhysics) -> None:
    """Issue 12: a learned step that stands from its settled stance and falls where the
    step before left the robot. cached_starts = settled_and_arrived simulates it also from
    where one step from the initial stance into its stance leaves the robot and keeps the
    worse verdict: the cached gait stops where the continuous run does. Steps that stand
    from both starts keep the settled start's displacement, bit for bit."""
    legs = np.array([[int(c) for c in g] for g in gait])
    assert intact.chain(legs, stance())["stopped_at"] is None  # the settled start alone
    assert continuous_run(intact, legs)["stopped_at"] == 2
    two = LeggedPhysics(CONFIG, (), LeggedPhysicsConfig(cached_starts="settled_and_arrived"),
                        evaluation_steps=STEPS)
    assert two.chain(legs, stance())["stopped_at"] == 2
    assert two.arrivals[transition_key(legs[0])] is not None
    standing = [(stance(), legs[0]), (legs[0], stance())]
    rows, rows_two = intact.steps(standing), two.steps(standing)
    one_table, two_table = intact.table(), two.table()
    for r, r2 in zip(rows, rows_two, strict=True):
        assert one_table.tumbled[r] == two_table.tumbled[r2] == 0
        np.testing.assert_array_equal(one_table.delta[r], two_table.delta[r2])
    assert continuous_run(two, legs)["stopped_at"] == 2  # the continuous run is unchanged
    with pytest.raises(ValueError, match="cached_starts must be"):
        LeggedPhysicsConfig(cached_starts="worst")


def test_the_cached_chain_of_a_recorded_gait_stops_no_later_than_its_continuous_run(
        intact: LeggedPhysics) -> None:
    """Issue 12: steps 1-7 of the greedy gait of generation 66, exterior_max seed 2. The
    continuous run falls at step 7, 311123422311 -> 322444144332, after 422314111234; the
    same step stood at step 4, after 323213411434. On the settled start alone the cache
    walks all seven; from two starts the step is a tumble wherever it comes, so the cached
    chain stops at its first use, step 4: a cache keyed by the step alone cannot follow
    the history, and the worse verdict errs on the side of the fall."""
    gait = np.array([[int(c) for c in g] for g in (
        "222234444222", "323213411434", "311123422311", "322444144332", "422314111234",
        "311123422311", "322444144332")])
    assert intact.chain(gait, stance())["stopped_at"] is None
    assert continuous_run(intact, gait)["stopped_at"] == 7
    two = LeggedPhysics(CONFIG, (), LeggedPhysicsConfig(cached_starts="settled_and_arrived"),
                        evaluation_steps=STEPS)
    assert two.chain(gait, stance())["stopped_at"] == 4


def test_the_cached_band_is_the_continuous_one_unless_set_and_never_wider() -> None:
    from qdsega.config import parse_override

    assert LeggedPhysicsConfig().cached_touch_clearance_m is None  # the continuous band
    sim = LeggedPhysics(CONFIG, (), LeggedPhysicsConfig(touch_clearance_m=0.004),
                        evaluation_steps=STEPS).simulator
    assert sim.cached_touch_z == sim.touch_z
    with pytest.raises(ValueError, match="cached_touch_clearance_m must be in"):
        LeggedPhysicsConfig(cached_touch_clearance_m=0.007)
    # an optional setting takes --override as the type it may have
    preset = PRESETS["centred"]
    assert parse_override("physics.cached_touch_clearance_m=0.0045", preset) == (
        "physics", "cached_touch_clearance_m", 0.0045)
    with pytest.raises(ValueError, match="takes a float"):
        parse_override("physics.cached_touch_clearance_m=wide", preset)


def _turned(state: np.ndarray, sim: TransitionSimulator, yaw: float) -> np.ndarray:
    """A FULLPHYSICS state with the whole robot turned by ``yaw`` about the world z axis."""
    out = state.copy()
    a, v = 1 + sim.root_qpos, 1 + sim.model.nq + sim.root_qvel
    c, s = math.cos(yaw), math.sin(yaw)
    out[a:a + 2] = [c * state[a] - s * state[a + 1], s * state[a] + c * state[a + 1]]
    turn = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
    mujoco.mju_mulQuat(out[a + 3:a + 7], turn, state[a + 3:a + 7].copy())
    # a free joint's linear velocity is in the world frame, its angular one in the body's
    out[v:v + 2] = [c * state[v] - s * state[v + 1], s * state[v] + c * state[v + 1]]
    return out


@pytest.mark.parametrize("body, before, after", [
    ((), "111111111111", "232323232323"),  # legs 2, 4, .. drive from the initial stance
    # a learned step of the broken body (seed 2, generation 200, issue 12): under the default
    # pyramidal friction cone its centre of mass left the feet for 3 physics steps at
    # heading 0 and for 12 (a tumble) turned by -5 deg
    ((1, 3), "111213133123", "111124311242"),
])
def test_a_step_is_the_same_at_any_heading(body, before, after, intact, broken):
    # what the transition cache stands on: every cached step is simulated heading +x, and a
    # continuous walk meets it at whatever heading the walk has turned to
    physics = intact if not body else broken
    sim = physics.simulator
    b, a = (np.array([int(c) for c in x]) for x in (before, after))
    rest = physics.rest_state(b)
    results = []
    for deg in (0.0, -5.0, 13.0, 45.0):
        yaw = math.radians(deg)
        start = _turned(rest, sim, yaw)
        res = sim.simulate(start[None], b[None], a[None])[0]
        results.append((body_delta(torso_pose(start, sim.root_qpos),
                                   torso_pose(res.end_state, sim.root_qpos)),
                        res.tumbled, res.duration, res.reason))
    delta0, tumbled0, duration0, reason0 = results[0]
    for delta, tumbled, duration, reason in results[1:]:
        np.testing.assert_allclose(delta, delta0, atol=1e-6)
        assert (tumbled, reason) == (tumbled0, reason0)
        assert duration == pytest.approx(duration0, abs=1e-9)


def test_the_mirror_image_of_a_step_is_the_mirror_image_of_its_simulation() -> None:
    """A physical invariant of the intact body: left and right legs swapped (1 <-> 2,
    3 <-> 4, ...; a leg state means the same on either side), a step moves the body as its
    mirror image, forward kept, left and turn negated, and gets the same verdict. MuJoCo
    keeps it to rounding (7e-17 m and 5e-16 rad over 1248 steps, 2026-12-21); an MJCF edit
    that breaks the symmetry fails here."""
    image = np.arange(N_LEGS) ^ 1
    rng = np.random.default_rng(11)
    pairs = list(zip(rng.integers(1, 5, (12, N_LEGS)), rng.integers(1, 5, (12, N_LEGS)),
                     strict=True))
    pairs += [(stance(), stance(3, 6)), (stance(3, 6), stance())]  # a leg a side lifts, lands
    body = LeggedPhysics(CONFIG, evaluation_steps=STEPS)  # its own cache: a fresh one
    rows = body.steps(pairs)
    rows_mirrored = body.steps([(b[image], a[image]) for b, a in pairs])
    steps = body.table()
    assert steps.tumbled[rows].tolist() == steps.tumbled[rows_mirrored].tolist()
    assert steps.reason[rows].tolist() == steps.reason[rows_mirrored].tolist()
    assert 0 < int(steps.tumbled[rows].sum()) < len(rows)  # both verdicts occur
    np.testing.assert_allclose(steps.delta[rows_mirrored], steps.delta[rows] * [1, -1, -1],
                               rtol=0, atol=1e-12)
    assert np.abs(steps.delta[rows][:, 1:]).max() > 1e-3  # sideways and turning steps


@pytest.mark.parametrize("order", ["support_first", "lift_first"])
def test_setpoints_from_kept_ramps_are_the_cosine_ramps_bit_for_bit(order, broken):
    # issue 15: the setpoints come from kept ramp columns, and results stay bit for bit
    sim = TransitionSimulator(broken.model, CONFIG, dataclasses.replace(
        LeggedPhysicsConfig(), still_step_order=order), np.isin(np.arange(N_LEGS), [0, 2]))
    rng = np.random.default_rng(7)
    for _ in range(300):
        b, a = rng.integers(1, 5, N_LEGS), rng.integers(1, 5, N_LEGS)
        n = int(rng.integers(20, 300))
        s0, l0 = sim.targets(b)
        s1, l1 = sim.targets(a)
        plan = sim.plan(b, a)
        t = np.arange(n) * sim.dt
        want = np.zeros((n, sim.model.nu))
        want[:, sim.ctrl_swing] = cosine_ramp(s0, s1, t, plan.swing_start,
                                              sim.config.swing_time_s)
        want[:, sim.ctrl_lift] = cosine_ramp(l0, l1, t, plan.lift_start, plan.lift_time[None, :])
        assert np.array_equal(sim.control(b, a, n), want)
        out = np.zeros((n, sim.model.nu))  # in place, as a batch's steps are written
        assert sim.control(b, a, n, plan, out=out) is out and np.array_equal(out, want)
    with pytest.raises(ValueError, match="out must be"):
        sim.control(b, a, n, out=np.zeros((n + 1, sim.model.nu)))
    assert sim._ramps.matrix.shape[0] < 600  # grown to the longest step asked, not per ramp


def test_an_override_of_the_physics_section_reaches_the_backend(tmp_path, monkeypatch,
                                                                capsys) -> None:
    from experiments import legged_leg_failure as exp
    from qdsega.tasks.legged.task import LeggedTask

    built = []

    def physics(legged, legs, config, *, evaluation_steps):
        built.append(config)  # the minimal model stands in: no reference search
        return LeggedTask.minimal(legged, legs, evaluation_steps=evaluation_steps)

    monkeypatch.setattr(LeggedTask, "physics", staticmethod(physics))
    out = tmp_path / "run"
    args = exp.parser().parse_args(["--backend", "physics", "--out", str(out),
                                    "--override", "physics.swing_time_s=0.15"])
    cfg = exp.config_from_args(args)
    run = exp.build_run(cfg, out)
    assert cfg.preset == "paper+physics.swing_time_s=0.15"
    assert [c.swing_time_s for c in built] == [0.15, 0.15]  # the intact and broken bodies
    assert built[0] == dataclasses.replace(LeggedPhysicsConfig(), swing_time_s=0.15)
    assert run.record["physics"]["swing_time_s"] == 0.15
    assert run.record["preset"]["reasons"]["physics.swing_time_s"].startswith("--override")
    # the minimal backend has no physics to change: one line, nothing written
    with pytest.raises(SystemExit) as err:
        exp.main(["--out", str(tmp_path / "minimal"), "--override", "physics.swing_time_s=0.15"])
    assert err.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "--backend physics" in lines[0]
    assert not (tmp_path / "minimal").exists()


def test_steps_simulated_ahead_change_nothing_but_the_stops(look_ahead_trials) -> None:
    # simulate_ahead guesses a missing step's verdict from the support screen to find the
    # trials' next stop and simulates it in the same batch: the same learning, fewer stops
    from qdsega.tasks.legged.task import LeggedTask

    genes = np.random.default_rng(3).integers(0, 4, (24, N_LEGS))
    out = look_ahead_trials(
        lambda ahead: LeggedTask.physics(CONFIG, (), LeggedPhysicsConfig(simulate_ahead=ahead),
                                         evaluation_steps=STEPS),
        genes, n_trials=150, max_steps=8)
    np.testing.assert_array_equal(out[True][0], out[False][0])
    assert out[True][1] == out[False][1]  # every count: they feed the fitness, the GA
    assert out[True][2] == out[False][2]
    assert set(out[False][3]) == {1} and len(out[False][3]) >= 20
    assert len(out[True][3]) < 0.65 * len(out[False][3])  # measured: 36 of 240 (3: 62, 1: 122)
    assert max(out[True][3]) == 1 + LeggedPhysicsConfig().look_ahead  # stops guessed on


def test_the_guesses_tell_the_batch_which_steps_should_fall_first(monkeypatch) -> None:
    # LeggedPhysics.guess keeps each guessed step's verdict, and the batch that simulates
    # them gets it as expect_fall (the order only; once used, it is dropped)
    from qdsega.subset import build_closed_subset
    from qdsega.tasks.legged.task import LeggedTask

    task = LeggedTask.physics(CONFIG, (), LeggedPhysicsConfig(), evaluation_steps=STEPS)
    physics = task.backend
    genes = np.random.default_rng(4).integers(0, 4, (12, N_LEGS))
    subset = build_closed_subset(genes, task.initial_state, task.reach)
    data = task.data(subset)
    missing = [(int(s), int(a)) for s, a in np.argwhere(data.pair_index < 0)[:6]]
    assert len(missing) == 6
    guessed = [physics.guess(data, s, a).pair_index[s, a] for s, a in missing]
    assert {GUESS_TUMBLES, GUESS_STANDS} <= set(guessed)  # both kinds among them
    hints = []
    simulate = physics.simulator.simulate
    monkeypatch.setattr(physics.simulator, "simulate", lambda *a, expect_fall=None, **k: (
        hints.append(expect_fall), simulate(*a, expect_fall=expect_fall, **k))[1])
    physics.provide(data, *missing[0], ahead=missing[1:])
    expected = {}  # the batch's steps: once each, not those from a stance that falls alone
    for (s, a), g in zip(missing, guessed, strict=True):
        before, after = data.states[s], data.states[data.next_state[a]]
        if not physics.stances[transition_key(before)][1]:
            expected.setdefault(transition_key(before, after), g == GUESS_TUMBLES)
    assert list(hints[0]) == list(expected.values())
    assert physics._guessed == {}
