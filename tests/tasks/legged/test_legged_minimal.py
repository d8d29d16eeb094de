"""Svinin's minimal model (7)-(17), the support polygon, broken legs, and the optimum."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.spatial import Delaunay

from qdsega.geometry import inside_convex_hull
from qdsega.layered import Outcome
from qdsega.subset import build_closed_subset
from qdsega.tasks.legged.config import LeggedConfig, parse_legs
from qdsega.tasks.legged.gait import scripted_gait, simulate
from qdsega.tasks.legged.minimal import _step, body_step, side_forces, support_stable
from qdsega.tasks.legged.presets import PRESETS
from qdsega.tasks.legged.task import LeggedTask, observe_bearing

CFG = LeggedConfig()
STEPS = PRESETS["paper"].qdsega.max_steps_per_trial


def LeggedMinimalTask(config, broken_legs=()):  # noqa: N802 - reads as the task it builds
    return LeggedTask.minimal(config, broken_legs, evaluation_steps=STEPS)


def kernel_data(task, states):
    """The minimal kernel's data for a closed subset whose states are ``states`` (1-4):
    row 0 the first, every action leading to a later one."""
    genes = np.asarray(states) - 1
    subset = build_closed_subset(genes[1:], genes[0], task.reach)
    return task.data(subset)


INTACT = LeggedMinimalTask(CFG)
SIDE = INTACT.side
NONE_BROKEN = np.zeros(12, dtype=bool)
LEFT = np.arange(0, 12, 2)  # legs 1, 3, .., 11 (0-based indices 0, 2, ..)
RIGHT = np.arange(1, 12, 2)


def legs(left: int, right: int) -> np.ndarray:
    out = np.zeros(12, dtype=np.int64)
    out[LEFT], out[RIGHT] = left, right
    return out


def test_legs_are_numbered_odd_left_even_right():
    assert list(SIDE[[0, 2, 10]]) == [0, 0, 0] and list(SIDE[[1, 7, 11]]) == [1, 1, 1]


def test_only_the_right_side_driving_turns_left():
    before = legs(1, 1)
    after = legs(3, 2)  # left lifts (no drive, no resistance), right drives 1 -> 2
    f_l, f_r = side_forces(before, after, SIDE, NONE_BROKEN, 1.0, 1.0)
    assert (f_l, f_r) == (0.0, 6.0)
    x, y, th = body_step(0.0, 0.0, 0.0, f_l, f_r, 0.015, 0.1)
    # F = 6, M = 6: du = 0.09 along the old heading 0, dtheta = +0.6 (counter-clockwise)
    assert (x, y, th) == pytest.approx((0.09, 0.0, 0.6))
    x2, y2, th2 = body_step(x, y, th, f_l, f_r, 0.015, 0.1)
    assert (x2, y2, th2) == pytest.approx((0.09 + 0.09 * math.cos(0.6), 0.09 * math.sin(0.6), 1.2))


def test_drive_against_resistance_by_9():
    before = np.ones(12, dtype=np.int64)
    after = np.ones(12, dtype=np.int64)  # left legs stay put: 6 resist, no drive -> F^l = 0
    after[RIGHT[:3]] = 2  # right: three drive,
    after[RIGHT[5]] = 3  # one lifts; two stay (resist)
    assert side_forces(before, after, SIDE, NONE_BROKEN, 1.0, 1.0) == (0.0, 1.0)  # 3u - 2v
    assert side_forces(before, after, SIDE, NONE_BROKEN, 1.0, 2.0) == (0.0, 0.0)  # |3| <= 4
    back_before = np.full(12, 2, dtype=np.int64)
    back_after = back_before.copy()
    back_after[RIGHT[:3]] = 1  # three drive backwards (2 -> 1),
    back_after[RIGHT[4:]] = 4  # two lift, one stays on 2 (resists): -3u + v
    back_after[LEFT] = 4
    assert side_forces(back_before, back_after, SIDE, NONE_BROKEN, 1.0, 1.0) == (0.0, -2.0)


def test_broken_legs_contribute_nothing():
    broken = np.zeros(12, dtype=bool)
    broken[[0, 2]] = True  # legs 1 and 3
    f_l, f_r = side_forces(legs(1, 1), legs(2, 2), SIDE, broken, 1.0, 1.0)
    assert (f_l, f_r) == (4.0, 6.0)
    f_l, _ = side_forces(legs(1, 1), legs(1, 1), SIDE, broken, 1.0, 1.0)
    assert f_l == 0.0  # standing broken legs do not resist either
    task = LeggedMinimalTask(CFG, (1, 3))
    reached = task.reach(np.full((1, 12), 1))  # symbol 1 = state 2 asked of every leg
    assert list(reached[0, [0, 2]]) == [0, 0] and np.all(reached[0, [1, 3, 4]] == 1)
    # a stance whose only left feet are broken holds nothing
    every_left_broken = np.zeros(12, dtype=bool)
    every_left_broken[LEFT] = True
    assert not support_stable(legs(1, 1), every_left_broken, CFG)[0]


def test_reward_17_by_hand():
    task = LeggedMinimalTask(CFG)
    states = np.array([legs(1, 1), legs(2, 2)])
    data = kernel_data(task, states)
    env = np.array([0.0, 0.0, 0.0])
    reward, code, ext, _ = _step(data, 0, 0, 1, env, np.random.default_rng(0))
    # all 12 legs drive: F = 12, M = 0, du = 0.18; d falls by 0.18: r = 100 * 0.18
    assert code == Outcome.CONTINUE and env == pytest.approx([0.18, 0.0, 0.0])
    assert reward == pytest.approx(18.0)
    env = np.array([0.0, 0.0, 0.5])  # heading 0.5 rad: the step also moves sideways
    reward, _, _, _ = _step(data, 0, 0, 1, env, np.random.default_rng(0))
    dx, dy = 0.18 * math.cos(0.5), 0.18 * math.sin(0.5)
    d_drop = 100.0 - math.hypot(100.0 - dx, dy)
    assert reward == pytest.approx(100.0 * d_drop - abs(dy))
    heavy = LeggedMinimalTask(dataclasses.replace(CFG, lateral_weight=100.0))
    env = np.array([0.0, 0.0, 0.5])  # the variant weighs the lateral term of (17) x 100
    reward, _, _, _ = _step(kernel_data(heavy, states), 0, 0, 1, env, np.random.default_rng(0))
    assert reward == pytest.approx(100.0 * d_drop - 100.0 * abs(dy))


def test_the_turn_term_charges_a_steps_turn_at_any_heading():
    """The variant's - w |theta(t) - theta(t-1)|: a step that turns pays w x its turn [rad]
    more than under (17) as written, whatever the heading it starts from; a straight step
    pays nothing more."""
    turning = np.array([legs(1, 1), legs(1, 2)])  # only the right side drives: it turns
    straight = np.array([legs(1, 1), legs(2, 2)])
    plain, charged = (LeggedMinimalTask(dataclasses.replace(CFG, turn_weight=w))
                      for w in (0.0, 30.0))
    for heading in (0.0, 0.7, -1.2):
        env = np.array([0.0, 0.0, heading])
        r0, _, _, _ = _step(kernel_data(plain, turning), 0, 0, 1, env, np.random.default_rng(0))
        turn = env[2] - heading
        assert abs(turn) > 1e-3
        env = np.array([0.0, 0.0, heading])
        r1, _, _, _ = _step(kernel_data(charged, turning), 0, 0, 1, env,
                            np.random.default_rng(0))
        assert r1 == pytest.approx(r0 - 30.0 * abs(turn), abs=1e-12)
        env = np.array([0.0, 0.0, heading])
        r0, _, _, _ = _step(kernel_data(plain, straight), 0, 0, 1, env, np.random.default_rng(0))
        env = np.array([0.0, 0.0, heading])
        r1, _, _, _ = _step(kernel_data(charged, straight), 0, 0, 1, env,
                            np.random.default_rng(0))
        assert r1 == r0


def test_the_heading_term_charges_a_turn_away_and_pays_the_turn_back():
    """The variant's - w (|theta(t)| - |theta(t-1)|): a step that turns the body away from
    straight ahead pays w x its turn less than under (17) as written, the same step from a
    heading it turns back towards pays w x its turn more (undiscounted, a wobble that comes
    back costs nothing); a straight step pays the same."""
    turning = np.array([legs(1, 1), legs(1, 2)])  # only the right side drives: it turns left
    straight = np.array([legs(1, 1), legs(2, 2)])
    plain, charged = (LeggedMinimalTask(dataclasses.replace(CFG, heading_weight=w))
                      for w in (0.0, 30.0))

    def reward(task, states, heading):
        env = np.array([0.0, 0.0, heading])
        r, _, _, _ = _step(kernel_data(task, states), 0, 0, 1, env, np.random.default_rng(0))
        return r, env[2] - heading

    for heading in (0.0, 0.7, -1.2):
        (r0, turn), (r1, _) = reward(plain, turning, heading), reward(charged, turning, heading)
        assert turn > 1e-3
        away = abs(heading + turn) - abs(heading)  # +turn from 0 and 0.7, -turn from -1.2
        assert r1 == pytest.approx(r0 - 30.0 * away, abs=1e-12)
        assert reward(charged, straight, heading)[0] == reward(plain, straight, heading)[0]


def test_the_heading_term_of_a_wobble_is_nothing_undiscounted_and_its_heading_discounted():
    from qdsega.tasks.legged.task import discounted_return, legged_params

    params = legged_params(dataclasses.replace(CFG, heading_weight=50.0))
    wobble = np.array([[0.0, 0.0, 0.0], [0.05, 0.0, 0.02], [0.10, 0.0, -0.01],
                       [0.15, 0.0, 0.0]])
    drift = wobble.copy()
    drift[:, 2] = [0.0, 0.02, 0.04, 0.06]
    plain = legged_params(CFG)
    assert discounted_return(wobble, params, 1.0) == pytest.approx(
        discounted_return(wobble, plain, 1.0), abs=1e-12)
    assert discounted_return(drift, params, 1.0) == pytest.approx(
        discounted_return(drift, plain, 1.0) - 50.0 * 0.06, abs=1e-12)
    # discounted, it is shaping plus - (1 - gamma) w |theta(t)| a step: a wobble out and
    # back costs (1 - gamma) w x its heading, discounted
    heading = np.abs(wobble[:, 2])
    charge = sum(0.9 ** t * 50.0 * (heading[t + 1] - heading[t]) for t in range(3))
    assert discounted_return(wobble, params, 0.9) == pytest.approx(
        discounted_return(wobble, plain, 0.9) - charge, abs=1e-12)
    assert charge == pytest.approx(50.0 * 0.1 * (0.02 + 0.01 * 0.9), abs=1e-12)
    with pytest.raises(ValueError, match="headings"):
        discounted_return(wobble[:, :2], params, 0.9)


@pytest.mark.parametrize("field", ["turn_weight", "heading_weight"])
@pytest.mark.parametrize("weight", [-1.0, float("nan"), float("inf")])
def test_a_turn_or_heading_weight_that_is_not_a_finite_nonnegative_number_is_refused(
        field, weight):
    with pytest.raises(ValueError, match=field):
        dataclasses.replace(CFG, **{field: weight})


def test_a_return_with_a_turn_term_needs_headings():
    from qdsega.tasks.legged.task import discounted_return, legged_params

    params = legged_params(dataclasses.replace(CFG, turn_weight=10.0))
    track = np.array([[0.0, 0.0, 0.0], [0.05, 0.0, 0.1], [0.10, 0.0, 0.1]])
    plain = discounted_return(track, legged_params(CFG), 0.9)
    assert discounted_return(track, params, 0.9) == pytest.approx(plain - 10.0 * 0.1)
    with pytest.raises(ValueError, match="headings"):
        discounted_return(track[:, :2], params, 0.9)


def test_tumble_ends_the_trial_with_the_penalty():
    states = np.array([legs(1, 1), legs(1, 3)])  # the right side lifts every leg
    task = LeggedMinimalTask(CFG)
    stable = support_stable(states, task.broken, CFG)
    assert list(stable) == [True, False]
    data = kernel_data(task, states)
    reward, code, _, _ = _step(data, 0, 0, 1, np.zeros(3), np.random.default_rng(0))
    assert code == Outcome.PENALTY and reward == -100.0


@pytest.mark.parametrize("states, stands", [
    (legs(1, 1), True),  # every foot down
    (legs(3, 1), False),  # a whole side in the air
    (np.array([1, 1, 1, 1, 3, 3, 3, 3, 3, 3, 3, 3]), False),  # only the front two pairs down
    (np.array([3, 3, 3, 3, 3, 3, 3, 3, 2, 2, 2, 2]), False),  # only the back two pairs down
    (np.array([1, 1, 3, 3, 3, 3, 3, 3, 3, 3, 2, 2]), True),  # front and back pairs down
    (np.array([1, 3, 3, 2, 2, 3, 3, 1, 1, 3, 3, 2]), True),  # two tripods of every third leg
])
def test_support_polygon_on_hand_drawn_stances(states, stands):
    assert support_stable(states, NONE_BROKEN, CFG)[0] == stands


def test_inside_hull_agrees_with_scipy():
    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(400):
        n = int(rng.integers(3, 10))
        pts = rng.uniform(-1, 1, size=(n, 2))
        p = rng.uniform(-1, 1, size=2)
        try:
            expected = Delaunay(pts).find_simplex(p) >= 0
        except Exception:  # degenerate set (collinear): skip
            continue
        got = inside_convex_hull(pts[:, 0], pts[:, 1], p[0], p[1], 0.0)
        near = inside_convex_hull(pts[:, 0], pts[:, 1], p[0], p[1], -1e-9) != got
        if not near:
            assert got == expected
            checked += 1
    assert checked > 300


@pytest.mark.parametrize("theta_deg, expected", [
    (0.0, 1), (30.0, 0), (-30.0, 2), (60.0, 3), (-60.0, 3), (14.0, 1), (16.0, 0),
])
def test_heading_states(theta_deg, expected):
    # the light is far ahead on +x: its bearing is minus the heading
    data = kernel_data(INTACT, np.ones((2, 12), dtype=np.int64))
    assert observe_bearing(data, np.array([0.0, 0.0, math.radians(theta_deg)])) == expected


@pytest.mark.parametrize("theta_deg, expected", [
    (0.0, 2), (-1.0, 2), (1.0, 1), (29.0, 1), (31.0, 0), (170.0, 0), (-29.0, 2), (-31.0, 3),
    (-170.0, 3),
])
def test_centred_heading_states_tell_the_sides_apart(theta_deg, expected):
    # 'centred': states centred on -45, -15, 15, 45 deg of bearing, split at -30, 0, 30 and
    # open beyond, so a robot turned left (bearing < 0) is never in a right-turned state
    config = dataclasses.replace(CFG, heading_states="centred")
    data = kernel_data(LeggedMinimalTask(config, ()), np.ones((2, 12), dtype=np.int64))
    assert observe_bearing(data, np.array([0.0, 0.0, math.radians(theta_deg)])) == expected


@pytest.mark.parametrize("reading, centres, theta_deg, expected", [
    ("centred", (-20.0, -6.0, -2.0, 2.0, 6.0, 20.0), 0.0, 3),
    ("centred", (-20.0, -6.0, -2.0, 2.0, 6.0, 20.0), 3.0, 2),  # bearing -3: in [-4, 0)
    ("centred", (-20.0, -6.0, -2.0, 2.0, 6.0, 20.0), 5.0, 1),
    ("centred", (-20.0, -6.0, -2.0, 2.0, 6.0, 20.0), -90.0, 5),
    ("centred", (-20.0, -6.0, -2.0, 2.0, 6.0, 20.0), 14.0, 0),
    ("outside", (-10.0, 0.0, 10.0), -5.0, 1),  # bearing 5: between 0 and 10
    ("outside", (-10.0, 0.0, 10.0), 5.0, 0),
    ("outside", (-10.0, 0.0, 10.0), 50.0, 2),
])
def test_any_number_of_heading_states(reading, centres, theta_deg, expected):
    # one exterior state per angle of heading_bins_deg, whichever reading
    config = dataclasses.replace(CFG, heading_states=reading, heading_bins_deg=centres)
    task = LeggedMinimalTask(config, ())
    assert task.n_exterior == len(centres)
    data = kernel_data(task, np.ones((2, 12), dtype=np.int64))
    assert observe_bearing(data, np.array([0.0, 0.0, math.radians(theta_deg)])) == expected


@pytest.mark.parametrize("broken", [(), (1, 3), (2,), (1, 2), (5, 6, 9)])
def test_scripted_gait_reaches_the_bound(broken):
    task = LeggedMinimalTask(CFG, broken)
    left, right = task.working_per_side
    assert task.optimal_distance_per_step() == pytest.approx(2 * min(left, right) * 0.015 / 3)
    run = simulate(task, scripted_gait(task, 30))
    poses = run["poses"]
    assert run["tumbled_at"] is None
    np.testing.assert_allclose(poses[:, 2], 0.0, atol=1e-12)  # straight
    steady = (poses[30, 0] - poses[3, 0]) / 27  # after the first cycle from the start stance
    assert steady == pytest.approx(task.optimal_distance_per_step(), rel=1e-9)
    assert poses[30, 0] / 30 >= 0.95 * task.optimal_distance_per_step()


def test_bound_values():
    assert INTACT.optimal_distance_per_step() == pytest.approx(4 * 0.015)
    assert LeggedMinimalTask(CFG, (1, 3)).optimal_distance_per_step() == pytest.approx(
        8 / 3 * 0.015)


def test_no_gait_without_a_side():
    with pytest.raises(ValueError, match="side"):
        scripted_gait(LeggedMinimalTask(CFG, (1, 3, 5, 7, 9, 11)))


def test_leg_parsing():
    assert parse_legs("3,1") == (1, 3)
    for bad in ("0", "13", "a", "1,1", "1,,3"):
        with pytest.raises(ValueError):
            parse_legs(bad)


def test_config_validation():
    with pytest.raises(ValueError):
        dataclasses.replace(CFG, initial_leg_state=5)
    with pytest.raises(ValueError):
        LeggedMinimalTask(CFG, (13,))


def _compositions(total, parts):
    if parts == 1:
        yield (total,)
        return
    for i in range(total + 1):
        for rest in _compositions(total - i, parts - 1):
            yield (i, *rest)


def _best_mean_side_force(n: int, u: float, v: float) -> float:
    """Largest long-run mean of F^side over every gait of one side with n legs.

    Independent of the derivation: the side's configuration is how many legs are in each
    state; every way of moving the legs is an edge weighted by (7)-(9); Karp's algorithm
    gives the best mean cycle. It allows everything the model allows, returns along the
    ground (2 -> 1) swallowed by standing legs included.
    """
    import itertools

    nodes = list(_compositions(n, 4))
    index = {c: k for k, c in enumerate(nodes)}
    w = np.full((len(nodes), len(nodes)), -np.inf)
    for c in nodes:
        for moves in itertools.product(*[list(_compositions(ci, 4)) for ci in c]):
            dest = tuple(sum(moves[i][j] for i in range(4)) for j in range(4))
            f_drv = u * (moves[0][1] - moves[1][0])
            f_res = v * (moves[0][0] + moves[1][1])
            f = 0.0 if abs(f_drv) <= f_res else (f_drv - f_res if f_drv > 0 else f_drv + f_res)
            w[index[c], index[dest]] = max(w[index[c], index[dest]], f)
    size = len(nodes)
    d = np.full((size + 1, size), -np.inf)
    d[0] = 0.0
    for k in range(1, size + 1):
        d[k] = np.max(d[k - 1][:, None] + w, axis=0)
    best = -np.inf
    for node in range(size):
        if np.isfinite(d[size, node]):
            best = max(best, min((d[size, node] - d[k, node]) / (size - k)
                                 for k in range(size) if np.isfinite(d[k, node])))
    return best


@pytest.mark.parametrize("n", [1, 2, 3, 4])
@pytest.mark.parametrize("v", [1.0, 0.5])
def test_a_side_gives_at_most_n_u_over_3_per_step(n, v):
    # the bound's core claim, checked against an exhaustive search of one side's gaits
    assert _best_mean_side_force(n, 1.0, v) == pytest.approx(n / 3.0)


def test_the_centred_preset_is_elitist_with_centred_heading_states_only():
    elitist, centred = PRESETS["elitist"], PRESETS["centred"]
    assert centred.qdsega == elitist.qdsega and centred.ga == elitist.ga
    assert centred.legged == dataclasses.replace(elitist.legged, heading_states="centred")
    assert set(centred.reasons) - set(elitist.reasons) == {"legged.heading_states"}
