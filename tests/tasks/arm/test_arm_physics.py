"""The MJCF arm, its position servos as lower agents, and the cached physics backend."""

import dataclasses
import math

import mujoco
import numpy as np
import pytest

from qdsega.layered import LowerAgentReason, Outcome
from qdsega.sim.models import compile_mjcf, model_dir
from qdsega.tasks.arm.config import PRESETS, ArmConfig, ArmPhysicsConfig
from qdsega.tasks.arm.contact import joint_positions, obstacle_clearance
from qdsega.tasks.arm.physics import ArmMoves, follow
from qdsega.tasks.arm.servo import ramp
from qdsega.tasks.arm.simulator import TransitionSimulator, read_environment, scene
from qdsega.tasks.arm.task import ArmTask

CFG = ArmConfig()
MODEL_DIR = model_dir("arm10")
STEPS = PRESETS["paper"].qdsega.max_steps_per_trial


@pytest.fixture(scope="module")
def task():
    return ArmTask.physics(CFG, evaluation_steps=STEPS)


def one_move(tr) -> ArmMoves:
    """A simulated move as the kernels' table of one move."""
    return ArmMoves(np.array([0]), np.array([tr.times.size]), np.array([int(tr.reason)]),
                    np.array([tr.duration]), tr.times, tr.angles.astype(np.float32))


def test_physics_tip_equals_the_minimal_kinematics():
    m = mujoco.MjModel.from_xml_path(str(MODEL_DIR / "scene.xml"))
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    for _ in range(100):
        q = rng.uniform(-math.radians(40), math.radians(40), size=10)
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        np.testing.assert_allclose(d.site_xpos[m.site("tip").id][:2],
                                   joint_positions(q, 0.15)[-1], atol=1e-12)


def test_a_ramp_reaches_its_target_within_the_timeout(task):
    q0 = np.zeros(10)
    q1 = np.full(10, math.radians(40))
    tr = task.backend.simulator.simulate(q0[None], q1[None])[0]
    ramp_time = math.radians(40) / CFG.joint_speed
    assert tr.reason == LowerAgentReason.REACHED
    assert ramp_time <= tr.duration <= ramp_time + task.backend.config.settle_timeout_s
    np.testing.assert_allclose(tr.angles[-1], q1, atol=math.radians(0.5))
    # the servos follow the ramp without overshooting the tolerance
    assert np.all(tr.angles <= q1 + math.radians(task.backend.config.tolerance_deg))


def test_moves_do_not_depend_on_their_batch(task):
    rng = np.random.default_rng(3)
    q0 = task.angles(rng.integers(0, 9, (6, 10)))
    q1 = task.angles(rng.integers(0, 9, (6, 10)))
    together = task.backend.simulator.simulate(q0, q1)
    for i in (0, 5):
        alone = task.backend.simulator.simulate(q0[i:i + 1], q1[i:i + 1])[0]
        np.testing.assert_array_equal(alone.angles, together[i].angles)
        assert alone.duration == together[i].duration


def test_contact_test_agrees_with_mujoco_collision():
    m = compile_mjcf(scene(CFG))
    d = mujoco.MjData(m)
    mocap = m.body("obstacle").mocapid[0]
    rng = np.random.default_rng(1)
    agree = 0
    for _ in range(600):
        q = rng.uniform(-math.radians(40), math.radians(40), size=10)
        ox, oy = rng.uniform(-0.3, 1.3, size=2)
        d.qpos[:] = q
        d.mocap_pos[mocap] = [ox, oy, 0.05]
        mujoco.mj_forward(m, d)
        clearance = obstacle_clearance(q, 0.15, 0.01, 0.1, ox, oy)
        if abs(clearance) < 1e-6:
            continue
        obstacle = m.geom("obstacle").id
        touching = any(obstacle in (c.geom1, c.geom2) for c in d.contact[:d.ncon])
        assert touching == (clearance < 0)
        agree += 1
    assert agree > 500


def test_the_obstacle_on_a_link_gives_the_contact_and_the_penalty(task):
    # MuJoCo sees the contact ...
    m, d = task.backend.model, mujoco.MjData(task.backend.model)
    d.mocap_pos[m.body("obstacle").mocapid[0]] = [0.45, 0.05, 0.05]  # over link 3
    mujoco.mj_forward(m, d)
    assert d.ncon > 0
    # ... and the backend's step returns the penalty for an obstacle there
    # an orbit whose bottom lies on link 3
    prm = task.params._replace(orbit_x=0.45, orbit_y=0.35, orbit_radius=0.30)
    q = np.zeros(10)
    tr = task.backend.simulator.simulate(q[None], q[None])[0]
    code, _ = follow(0, one_move(tr), -np.pi / 2, prm)
    assert code == 1


def test_a_joint_pushed_against_a_wall_fails_with_the_lower_agents_penalty():
    # the obstacle sphere held still at (0.8, 0.5) as a fixed wall, colliding in the moves:
    # joint 1 turning the straight arm to +40 deg meets it at about 30 deg
    sim = TransitionSimulator(compile_mjcf(scene(CFG)), CFG, ArmPhysicsConfig())
    wall = sim.model.geom("obstacle").id
    sim.model.geom_contype[wall], sim.model.geom_conaffinity[wall] = 2, 1
    q1 = np.zeros(10)
    q1[0] = math.radians(40)
    tr = sim.simulate(np.zeros((1, 10)), q1[None])[0]
    assert tr.reason == LowerAgentReason.SATURATED  # the servo sits at its force limit
    assert math.radians(25) < tr.angles[-1, 0] < math.radians(35)
    ramp_time = math.radians(40) / CFG.joint_speed
    assert tr.duration == pytest.approx(ramp_time + ArmPhysicsConfig().settle_timeout_s, abs=0.01)


def test_environment_changes_go_through_pymjcf():
    arm = dataclasses.replace(CFG, goal_center=(0.1, 0.9), orbit_center=(0.4, 0.6),
                              orbit_radius=0.25)
    env = read_environment(compile_mjcf(scene(arm)))
    assert env["goal_center"] == pytest.approx((0.1, 0.9))
    assert env["orbit_center"] == pytest.approx((0.4, 0.6)) and env["orbit_radius"] == 0.25


def test_cached_moves_chain_like_one_continuous_simulation(task):
    """A chain of cached moves against one MuJoCo run of the same actions, obstacle moving.

    Continuous: each move's ramp starts from the previous target while the arm is wherever
    the last move left it (within tolerance, not quite at rest), the obstacle a mocap body
    on its orbit, contacts from MuJoCo. Cached: every move from rest at its start state.
    Accepted: tips within 3 mm at each move's end; the same touching verdict except where
    the continuous run's closest approach is within 3 mm of touching.
    """
    m = task.backend.model
    d = mujoco.MjData(m)
    mocap = m.body("obstacle").mocapid[0]
    omega, w_obs = CFG.joint_speed, CFG.obstacle_speed
    rng = np.random.default_rng(5)
    checked = 0
    for _ in range(6):
        genes = rng.integers(0, 9, size=(4, 10))
        genes = genes[~task.is_lethal(genes)]
        path = [np.full(10, 4)] + list(genes)
        phase = rng.random() * 2 * np.pi
        mujoco.mj_resetData(m, d)
        for g0, g1 in zip(path[:-1], path[1:], strict=True):
            q0, q1 = task.angles(g0), task.angles(g1)
            # cached
            tr = task.backend.simulator.simulate(q0[None], q1[None])[0]
            code, _ = follow(0, one_move(tr), phase, task.params)
            # continuous, for as long as the cached move took
            touched, closest = False, np.inf
            t0 = d.time
            while d.time - t0 < tr.duration - 1e-9:
                d.ctrl[:] = ramp(q0, q1, omega, np.array([d.time - t0]))[0]
                ph = phase + w_obs * (d.time - t0)
                d.mocap_pos[mocap] = [CFG.orbit_center[0] + CFG.orbit_radius * np.cos(ph),
                                      CFG.orbit_center[1] + CFG.orbit_radius * np.sin(ph), 0.05]
                mujoco.mj_step(m, d)
                mujoco.mj_forward(m, d)
                closest = min(closest, obstacle_clearance(d.qpos, 0.15, 0.01, 0.1,
                                                          *d.mocap_pos[mocap][:2]))
                if d.ncon > 0:
                    touched = True
                    break
            cached_touch = code == 1
            if abs(closest) > 3e-3 or touched == cached_touch:
                assert touched == cached_touch
            if touched or cached_touch:
                break
            tip_cont = d.site_xpos[m.site("tip").id][:2]
            tip_cached = joint_positions(tr.angles[-1], 0.15)[-1]
            assert np.linalg.norm(tip_cont - tip_cached) < 3e-3
            phase += w_obs * tr.duration
            checked += 1
    assert checked >= 5


def test_backend_learns_through_the_same_interface(task):
    from qdsega.config import GAConfig, QDSEGAConfig
    from qdsega.ga import initial_population
    from qdsega.upper_agent import learn_generation

    rng = np.random.default_rng(0)
    ga = GAConfig(population_size=20)
    pop = initial_population(ga, task.alphabet_sizes, task.is_lethal, rng)
    gen = learn_generation(task, pop, QDSEGAConfig(trials_per_generation=30), rng)
    assert gen.stats.n_trials == 30
    assert gen.stats.outcome_counts[Outcome.LOWER_AGENT_PENALTY] == 0  # free space: all reach
    assert len(task.backend.cache) > 0


def test_moves_at_the_coarser_time_step_stay_within_the_lower_agents_tolerance(task):
    # the speed variant (timestep_s 4 ms, samples 8 ms apart) against the model's 2 ms, on
    # random moves: the same lower-agent verdicts, trajectories within half the 0.5 deg a
    # lower agent cannot tell apart, and touch verdicts at least as close to 2 ms as the
    # calibrated minimal model's 99.3 % (README); samples further apart than 10 ms are
    # refused
    from qdsega.tasks.arm.crosscheck import _physics_code, random_pairs, verdicts
    from qdsega.tasks.arm.task import arm_params

    pairs = random_pairs(np.random.default_rng(5), 40, task)
    q0 = task.angles(np.array([b for b, _, _ in pairs]))
    q1 = task.angles(np.array([a for _, a, _ in pairs]))
    fine = task.backend.simulator.simulate(q0, q1)
    variant = ArmPhysicsConfig(timestep_s=0.004, record_every=2)
    simulator = TransitionSimulator(task.backend.model, CFG, variant)
    # the simulator's own copy of the model, not the backend's (drawn, replayed at 2 ms)
    assert simulator.batch.dt == 0.004 and task.backend.simulator.batch.dt == 0.002
    assert task.backend.model.opt.timestep == 0.002
    coarse = simulator.simulate(q0, q1)
    prm, phases = arm_params(CFG), task.evaluation_phases()
    agree = 0
    for a, b in zip(fine, coarse, strict=True):
        assert a.reason == b.reason
        assert b.times[1] - b.times[0] == pytest.approx(0.008)
        t = a.times[a.times <= min(a.times[-1], b.times[-1])]
        worst = max(np.abs(np.interp(t, b.times, b.angles[:, j])
                           - np.interp(t, a.times, a.angles[:, j])).max() for j in range(10))
        assert math.degrees(worst) < 0.5 * variant.tolerance_deg
        touch = [verdicts(lambda p, tr=tr: _physics_code(one_move(tr), p, prm), phases)[0]
                 for tr in (a, b)]
        agree += sum(x == y for x, y in zip(*touch, strict=True))
    assert agree / (len(pairs) * len(phases)) >= 0.993
    with pytest.raises(ValueError, match="record_every"):
        TransitionSimulator(task.backend.model, CFG, ArmPhysicsConfig(timestep_s=0.004))
    with pytest.raises(ValueError, match="timestep_s"):
        ArmPhysicsConfig(timestep_s=0.0)
    with pytest.raises(ValueError, match="'ramp' only"):  # not measured under tracking
        ArmPhysicsConfig(timestep_s=0.004, record_every=2, servo_profile="tracking")


def test_physics_config_refuses_bad_values():
    from qdsega.tasks.arm.config import ArmPhysicsConfig

    for field in ("record_every", "nthread", "prefetch", "check_every_steps", "look_ahead"):
        with pytest.raises(ValueError, match=field):
            ArmPhysicsConfig(**{field: 0})


def test_shadow_trials_meet_the_same_choices_and_leave_the_run_unchanged(task):
    from qdsega.config import GAConfig, QDSEGAConfig
    from qdsega.ga import initial_population
    from qdsega.upper_agent import learn_generation

    ga = GAConfig(population_size=30)
    config = QDSEGAConfig(trials_per_generation=60)
    minimal = ArmTask.minimal(CFG, evaluation_steps=STEPS)
    pop = initial_population(ga, task.alphabet_sizes, task.is_lethal, np.random.default_rng(5))
    # a shadow on the same backend runs the very same trials
    rng = np.random.default_rng(1)
    same = learn_generation(minimal, pop, config, rng, shadow=minimal)
    for field in ("total_reward", "total_steps"):
        assert getattr(same.shadow, field) == getattr(same.stats, field)
    np.testing.assert_array_equal(same.shadow.outcome_counts, same.stats.outcome_counts)
    # physics shadowed by the minimal model: the run is what it is without the shadow
    runs = {}
    for shadow in (None, minimal):
        rng = np.random.default_rng(1)
        gen = learn_generation(task, pop, config, rng, shadow=shadow)
        runs[shadow is None] = (gen, rng.random())
    (alone, after_alone), (shadowed, after_shadowed) = runs[True], runs[False]
    np.testing.assert_array_equal(alone.q, shadowed.q)
    assert alone.stats.total_reward == shadowed.stats.total_reward
    assert after_alone == after_shadowed  # the shadow drew from a copy of the generator
    assert alone.shadow is None and shadowed.shadow.n_trials == 60


@pytest.mark.parametrize("look_ahead", [1, 3])
def test_moves_simulated_ahead_change_nothing_but_the_stops(look_ahead_trials, look_ahead
                                                            ) -> None:
    # simulate_ahead guesses a missing move with the minimal model's to find the trials' next
    # stop (look_ahead: next stops) and simulates those moves in the same batch: the same
    # learning, fewer stops
    genes = np.random.default_rng(3).integers(0, CFG.gene_symbols, (12, CFG.n_links))
    out = look_ahead_trials(
        lambda ahead: ArmTask.physics(CFG, ArmPhysicsConfig(simulate_ahead=ahead,
                                                            look_ahead=look_ahead),
                                      evaluation_steps=STEPS),
        genes, n_trials=40, max_steps=6)
    np.testing.assert_array_equal(out[True][0], out[False][0])
    assert out[True][1] == out[False][1]  # every count: they feed the fitness, the GA
    assert out[True][2] == out[False][2]
    assert set(out[False][3]) == {1} and len(out[False][3]) >= 15
    assert max(out[True][3]) == 1 + look_ahead
    assert len(out[True][3]) < (0.75 if look_ahead == 1 else 0.5) * len(out[False][3])
