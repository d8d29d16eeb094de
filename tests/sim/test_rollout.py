"""The shared simulation layer: health check, verdicts, two-stage batches, and both robots'
physics failures answered the same way."""

import math

import mujoco
import numpy as np
import pytest
from mujoco import rollout
from numba import njit

from qdsega.layered import LowerAgentReason
from qdsega.sim.rollout import BatchRollout, healthy_rows, saturated
from qdsega.sim.stepper import CAN_STEP_COMPILED, restart_stage, step_row

PENDULUM = """
<mujoco>
  <option timestep="0.01"/>
  <worldbody>
    <body>
      <joint name="hinge" type="hinge" axis="0 1 0" damping="0.1"/>
      <geom type="capsule" fromto="0 0 0 0 0 -0.5" size="0.02" mass="1"/>
    </body>
  </worldbody>
  <actuator><position name="servo" joint="hinge" kp="20" kv="2"/></actuator>
  <sensor><actuatorfrc name="force" actuator="servo"/></sensor>
</mujoco>
"""


def rows(times, bad=None):
    out = np.zeros((len(times), 3))
    out[:, 0] = times
    if bad is not None:
        out[bad, 1] = np.nan
    return out


def test_health_is_finite_state_and_time_going_forward():
    assert healthy_rows(rows([0.1, 0.2, 0.3])).all()
    np.testing.assert_array_equal(healthy_rows(rows([0.1, 0.2, 0.3, 0.4], bad=1)),
                                  [True, False, False, False])
    # MuJoCo's reset after a bad acceleration sends time back: unhealthy from there on
    np.testing.assert_array_equal(healthy_rows(rows([0.1, 0.2, 0.0, 0.1])),
                                  [True, True, False, False])
    assert not healthy_rows(rows([0.1, 0.2]), t_start=0.5)[0]  # reset before the first row


def test_verdict_reached_diverged_saturated_timeout():
    batch = BatchRollout(mujoco.MjModel.from_xml_string(PENDULUM), nthread=1)
    ok = np.ones(5, dtype=bool)
    arrived = np.array([False, False, True, True, False])
    assert batch.verdict(arrived, ok, lambda row: True) == (2, LowerAgentReason.REACHED)
    # an arrival after the physics failed does not count; the step ends at the last
    # healthy row
    sick = np.array([True, True, False, False, False])
    assert batch.verdict(arrived, sick, lambda row: False) == (1, LowerAgentReason.DIVERGED)
    assert batch.failures == 1
    never = np.zeros(5, dtype=bool)
    assert batch.verdict(never, ok, lambda row: row == 4) == (4, LowerAgentReason.SATURATED)
    assert batch.verdict(never, ok, lambda row: False) == (4, LowerAgentReason.TIMEOUT)
    assert batch.failures == 1
    assert saturated(np.array([0.0, -3.96]), np.array([1]), np.array([4.0]), 0.99)
    assert not saturated(np.array([0.0, -3.9]), np.array([1]), np.array([4.0]), 0.99)


def test_staged_stops_each_transition_once_done_and_runs_late_ones_to_their_timeout():
    model = mujoco.MjModel.from_xml_string(PENDULUM)
    batch = BatchRollout(model, nthread=2, chunk_steps=4)
    data = mujoco.MjData(model)
    initial = np.stack([batch.state(data)] * 3)
    control = np.zeros((3, 60, 1))
    control[1], control[2] = 0.5, 3.0
    first, total = np.array([10, 10, 10]), np.array([60, 60, 40])
    asked = []

    def done(i, states, sensordata):  # 0: at once; 1: from 13 rows on; 2: never (late)
        asked.append((i, len(states)))
        assert len(sensordata) == len(states)
        return i == 0 or (i == 1 and len(states) >= 13)

    runs = batch.staged(initial, control, first_steps=first, total_steps=total, done=done)
    # done is asked after each chunk; a chunk never crosses the first stage's end
    assert [n for i, n in asked if i == 0] == [4]
    assert [n for i, n in asked if i == 1] == [4, 8, 10, 14]
    assert [n for i, n in asked if i == 2] == [4, 8, 10, 14, 18, 22, 26, 30, 34, 38, 40]
    assert [len(st) for st, _ in runs] == [4, 14, 40]
    assert batch.mj_steps == sum(len(st) for st, _ in runs)
    times = runs[2][0][:, 0]
    np.testing.assert_allclose(np.diff(times), model.opt.timestep)  # one continuous run
    # within the first stage the chunks are one rollout, bit for bit (the warm start goes
    # on); the second stage restarts from the first's last state without it
    whole, whole_sensors = batch.run(initial[2:], control[2:, :10])
    np.testing.assert_array_equal(runs[2][0][:10], whole[0])
    np.testing.assert_array_equal(runs[2][1][:10], whole_sensors[0])
    rest, _ = batch.run(runs[2][0][9][None], control[2:, 10:40])
    np.testing.assert_array_equal(runs[2][0][10:], rest[0])


def test_staged_results_do_not_depend_on_threads_batch_or_chunks():
    model = mujoco.MjModel.from_xml_string(PENDULUM)
    data = mujoco.MjData(model)
    control = np.linspace(0.1, 2.0, 5)[:, None, None] * np.ones((5, 50, 1))
    steps = dict(first_steps=np.full(5, 20), total_steps=np.full(5, 50),
                 done=lambda i, st, sd: bool(abs(st[-1, 1] - control[i, 0, 0]) < 0.01))
    one = BatchRollout(model, nthread=1, chunk_steps=3)
    initial = np.stack([one.state(data)] * 5)
    alone = [one.staged(initial[i:i + 1], control[i:i + 1], first_steps=steps["first_steps"][:1],
                        total_steps=steps["total_steps"][:1],
                        done=lambda _, st, sd, i=i: steps["done"](i, st, sd))[0]
             for i in range(5)]
    together = BatchRollout(model, nthread=2, chunk_steps=3).staged(initial, control, **steps)
    coarse = BatchRollout(model, nthread=2, chunk_steps=50).staged(initial, control, **steps)
    for (a, sa), (b, sb), (c, sc) in zip(alone, together, coarse, strict=True):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(sa, sb)
        # a coarser check runs on to its chunk's end (or the first stage's), same rows
        np.testing.assert_array_equal(c[:len(a)], a)
        np.testing.assert_array_equal(sc[:len(a)], sa)


def test_a_schedule_of_checks_changes_no_row():
    # a robot's own schedule (next_check) asks for the verdict at other rows: the same rows
    model = mujoco.MjModel.from_xml_string(PENDULUM)
    control = np.linspace(0.1, 2.0, 5)[:, None, None] * np.ones((5, 50, 1))
    batch = BatchRollout(model, nthread=2, chunk_steps=3)
    initial = np.stack([batch.state(mujoco.MjData(model))] * 5)
    asked = []

    def done(i, st, sd):
        asked.append((i, len(st)))
        return bool(abs(st[-1, 1] - control[i, 0, 0]) < 0.01)

    steps = dict(first_steps=np.full(5, 20), total_steps=np.full(5, 50), done=done)
    chunks = batch.staged(initial, control, **steps)
    asked.clear()
    irregular = batch.staged(initial, control, **steps,
                             next_check=lambda i, k: k + 3 + 2 * ((i + k) % 3))
    for i, (st, _) in enumerate(irregular):
        # the schedule by hand, cut at the first stage's end (20) and at the timeout (50)
        k, expected = 0, []
        while k < len(st):
            k = min(k + 3 + 2 * ((i + k) % 3), 20 if k < 20 else 50)
            expected.append(k)
        assert sorted(n for j, n in asked if j == i) == expected
    for (a, sa), (b, sb) in zip(chunks, irregular, strict=True):
        n = min(len(a), len(b))
        np.testing.assert_array_equal(a[:n], b[:n])
        np.testing.assert_array_equal(sa[:n], sb[:n])
    with pytest.raises(ValueError, match="must move on"):
        batch.staged(initial, control, **steps, next_check=lambda i, k: k)
    with pytest.raises(ValueError, match="not both"):
        batch.staged(initial, control, **steps, first_check=np.zeros(5, dtype=int),
                     next_check=lambda i, k: k + 1)


def test_the_threads_take_transitions_in_the_order_given_and_the_rows_do_not_change():
    model = mujoco.MjModel.from_xml_string(PENDULUM)
    control = np.linspace(0.1, 2.0, 5)[:, None, None] * np.ones((5, 50, 1))
    started = []

    def done(i, st, sd):
        if len(st) == 3:  # its first check: the order in which the transitions begin
            started.append(i)
        return bool(abs(st[-1, 1] - control[i, 0, 0]) < 0.01)

    steps = dict(first_steps=np.full(5, 20), total_steps=np.full(5, 50), done=done)
    one = BatchRollout(model, nthread=1, chunk_steps=3)
    initial = np.stack([one.state(mujoco.MjData(model))] * 5)
    given = one.staged(initial, control, **steps)
    assert started == [0, 1, 2, 3, 4]
    started.clear()
    reordered = one.staged(initial, control, **steps, order=[3, 0, 4, 1, 2])
    assert started == [3, 0, 4, 1, 2]
    two = BatchRollout(model, nthread=2, chunk_steps=3).staged(initial, control, **steps,
                                                                order=[4, 3, 2, 1, 0])
    for (a, sa), (b, sb), (c, sc) in zip(given, reordered, two, strict=True):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(sa, sb)
        np.testing.assert_array_equal(a, c)
        np.testing.assert_array_equal(sa, sc)
    for bad in ([0, 1, 2, 3], [0, 1, 2, 3, 3], [0, 1, 2, 3, 5]):
        with pytest.raises(ValueError, match="permutation"):
            one.staged(initial, control, **steps, order=bad)
    with pytest.raises(TypeError):
        one.staged(initial, control, **steps, order=[0.0, 1, 2, 3, 4])
    started.clear()  # a one-shot iterable is read once
    once = one.staged(initial, control, **steps, order=(i for i in [2, 1, 0, 4, 3]))
    assert started == [2, 1, 0, 4, 3] and all(len(st) for st, _ in once)


def test_both_robots_answer_a_physics_failure_as_diverged_and_count_it():
    """MuJoCo warns and resets the state (time goes back) on an absurd time step (the arm)
    or a velocity past its limit (the legged robot, whose torso would touch the floor on
    the absurd step before its physics fails: a tumble); both robots' lower agents answer
    DIVERGED and count it (the arm once took it for TIMEOUT)."""
    from qdsega.tasks.arm.config import ArmConfig
    from qdsega.tasks.arm.physics import ArmPhysics
    from qdsega.tasks.legged.config import LeggedConfig
    from qdsega.tasks.legged.physics import LeggedPhysics

    arm = ArmPhysics(ArmConfig())
    arm.simulator.model.opt.timestep = 1.0
    q1 = np.zeros((1, 10))
    q1[0, 0] = math.radians(40)
    before = arm.simulator.batch.failures
    move = arm.simulator.simulate(np.zeros((1, 10)), q1)[0]
    assert move.reason == LowerAgentReason.DIVERGED
    assert arm.simulator.batch.failures == before + 1
    legged = LeggedPhysics(LeggedConfig(), evaluation_steps=30)
    sim = legged.simulator
    start = np.ones(12, dtype=np.int64)
    lift2 = start.copy()
    lift2[1] = 3
    state = sim.stance(start)
    state[sim.root_col] = 1e11  # forward at 1e11 m/s: past mjMAXVAL, reset at the first step
    step = sim.simulate(state[None], start[None], lift2[None])[0]
    assert step.reason == LowerAgentReason.DIVERGED and sim.batch.failures == 1


@njit(nogil=True)
def _rows_until(stepper, control, states, sensordata, first, stop_at):
    """A robot's compiled loop in small: row by row, the second stage from ``first``, done
    once the hinge passes ``stop_at`` (or its physics fails)."""
    for k in range(states.shape[0]):
        if k == first:
            restart_stage(stepper)
        if not step_row(stepper, control[k], states[k], sensordata[k]) or \
                states[k, 1] > stop_at:
            return k + 1
    return states.shape[0]


@pytest.mark.skipif(not CAN_STEP_COMPILED, reason="MuJoCo's library not found for numba")
def test_compiled_rows_are_mujoco_rollouts_rows_bit_for_bit():
    # a joint limit that the servo drives into: a constraint, so that the solver's warm
    # start (dropped at the second stage) changes the rows
    model = mujoco.MjModel.from_xml_string(PENDULUM.replace(
        'damping="0.1"', 'damping="0.1" limited="true" range="-40 40"'))
    batch = BatchRollout(model, nthread=2)
    initial = np.stack([batch.state(mujoco.MjData(model))] * 4)
    initial[:, 0] = [0.0, 0.3, 0.6, 0.9]  # start times
    control = np.linspace(0.5, 2.0, 4)[:, None, None] * np.ones((4, 60, 1))
    first = 25
    # mujoco.rollout: the first stage from the start state, the second from its last row
    # without the warm start (``staged``)
    want_st = np.empty((4, 60, batch.nstate))
    want_sd = np.empty((4, 60, model.nsensordata))
    data = mujoco.MjData(model)
    for i in range(4):
        rollout.rollout(model, data, initial[i][None], control[i][None, :first],
                        state=want_st[i][None, :first], sensordata=want_sd[i][None, :first])
        rollout.rollout(model, data, want_st[i][None, first - 1], control[i][None, first:],
                        state=want_st[i][None, first:], sensordata=want_sd[i][None, first:])
    stop_at = [10.0, 10.0, 0.4, 0.6]  # the last two stop once the hinge passes this

    def run(stepper, i):
        states = np.empty((60, batch.nstate))
        sensordata = np.empty((60, model.nsensordata))
        k = _rows_until(stepper, control[i], states, sensordata, first, stop_at[i])
        return k, (states[:k], sensordata[:k])

    got = batch.compiled(initial, run=run, order=[3, 1, 2, 0])
    for i, (st, sd) in enumerate(got):
        np.testing.assert_array_equal(st, want_st[i, :len(st)])
        np.testing.assert_array_equal(sd, want_sd[i, :len(st)])
        passed = np.flatnonzero(want_st[i, :, 1] > stop_at[i])
        assert len(st) == (passed[0] + 1 if len(passed) else 60)
    assert len(got[0][0]) == 60 and len(got[2][0]) < 60
    assert batch.mj_steps == sum(len(st) for st, _ in got)
    # MuJoCo warns and resets (and steps on from the reset): the row after is the state
    # again, unstepped, as in mujoco.rollout, and the time does not go forward there
    fast = initial[:1].copy()
    fast[0, 1 + model.nq] = 1e11  # the hinge's velocity past mjMAXVAL
    (st, sd), = batch.compiled(fast, run=run)
    want_st, want_sd = rollout.rollout(model, data, fast, control[:1, :2])
    np.testing.assert_array_equal(st, want_st[0])
    np.testing.assert_array_equal(sd, want_sd[0])
    np.testing.assert_array_equal(healthy_rows(st, 0.0), [True, False])


def test_nthread_and_chunk_are_checked():
    with pytest.raises(ValueError, match="nthread"):
        BatchRollout(mujoco.MjModel.from_xml_string(PENDULUM), nthread=0)
    with pytest.raises(ValueError, match="chunk_steps"):
        BatchRollout(mujoco.MjModel.from_xml_string(PENDULUM), nthread=1, chunk_steps=0)
