"""The legged robot's two backends side by side: transitions by hand, calibration, transfer."""

import dataclasses

import numpy as np
import pytest

from qdsega.tasks.legged.config import LeggedConfig
from qdsega.tasks.legged.crosscheck import (
    calibrated,
    errors,
    family_pairs,
    fit_minimal,
    minimal_step,
    random_pairs,
    transition_rows,
)
from qdsega.tasks.legged.presets import PRESETS

CFG = LeggedConfig()
STEPS = PRESETS["paper"].qdsega.max_steps_per_trial
STILL = np.ones(12, dtype=np.int64)
STROKE = 2 * CFG.swing  # a planted foot swinging from front to back [m]


@pytest.fixture(scope="module")
def physics():
    from qdsega.tasks.legged.physics import LeggedPhysics

    return LeggedPhysics(CFG, evaluation_steps=STEPS)


def test_standing_still_is_nothing_on_both(physics):
    (row,) = transition_rows(CFG, [((), STILL, STILL, "t")], lambda body: physics)
    assert (row["minimal_dx"], row["minimal_dtheta"], row["minimal_tumbled"]) == (0.0, 0.0, 0)
    assert row["physics_tumbled"] == 0 and row["physics_reason"] == "REACHED"
    assert abs(row["physics_dx"]) < 1e-4 and abs(row["physics_dtheta"]) < 1e-4


def test_driving_on_both_sides_moves_both_forward_and_straight(physics):
    # pairs 2-5 drive (1 -> 2) while pairs 1 and 6 lift: no foot resists on either side
    after = np.array([3, 3, 2, 2, 2, 2, 2, 2, 2, 2, 3, 3])
    (row,) = transition_rows(CFG, [((), STILL, after, "t")], lambda body: physics)
    # the minimal model: F = 4 a side, du = c_u 8 = 0.12 m, no moment
    assert row["minimal_dx"] == pytest.approx(8 * CFG.c_u) and row["minimal_dtheta"] == 0.0
    # physics: the torso moves about one foot stroke (measured 0.0535 m: the feet stay put
    # while the hips pass over them, less the servos' lag), straight, standing
    assert 0.8 * STROKE < row["physics_dx"] <= STROKE and row["physics_tumbled"] == 0
    assert abs(row["physics_dtheta"]) < 1e-3 and abs(row["physics_dy"]) < 1e-3


def test_the_minimal_support_margin_is_the_distance_to_the_polygon():
    m = minimal_step(CFG, (), STILL, STILL)
    assert m["support_margin"] == pytest.approx(CFG.foot_lateral)  # feet at |y| 0.15
    one_side_up = np.array([3, 1] * 6)  # every left leg lifted: the feet form a line
    m = minimal_step(CFG, (), STILL, one_side_up)
    assert m["tumbled"] == 1 and m["support_margin"] == pytest.approx(-CFG.foot_lateral)


def test_calibration_recovers_the_constants_the_minimal_model_generated():
    truth = dataclasses.replace(CFG, v=0.6, c_u=0.012, c_theta=0.03)
    pairs = random_pairs(np.random.default_rng(4), 300, ()) + family_pairs(CFG, (1, 3), 12)
    rows = []
    for body, before, after, source in pairs:
        m = minimal_step(truth, body, before, after)
        rows.append({"source": source, "broken_legs": ",".join(map(str, body)),
                     "before": "".join(map(str, before)), "after": "".join(map(str, after)),
                     "physics_tumbled": m["tumbled"], "physics_reason": "REACHED",
                     **{f"physics_{k}": m[k] for k in ("dx", "dy", "dtheta")}})
    fit = fit_minimal(rows)
    assert fit["v"] == pytest.approx(0.6, abs=1e-9)
    assert fit["c_u"] == pytest.approx(0.012, rel=1e-9)
    assert fit["c_theta"] == pytest.approx(0.03, rel=1e-9)
    after = errors(rows, calibrated(CFG, fit))
    assert after["dx"]["p95"] < 1e-12 and after["dtheta"]["p95"] < 1e-9
    before = errors(rows, CFG)
    assert before["dx"]["mean"] > 1e-3  # the paper's constants are not the truth here


def test_calibration_keeps_to_the_minimal_models_domain():
    # steps that turn against their moment (as a few physics steps can): the best c_theta
    # >= 0 is 0, not a negative constant LeggedConfig refuses; steps that never move
    # forward are refused in one line
    truth = dataclasses.replace(CFG, v=0.6, c_u=0.012, c_theta=0.03)
    rows = []
    for body, before, after, source in random_pairs(np.random.default_rng(5), 200, ()):
        m = minimal_step(truth, body, before, after)
        rows.append({"source": source, "broken_legs": "", "before": "".join(map(str, before)),
                     "after": "".join(map(str, after)), "physics_tumbled": m["tumbled"],
                     "physics_reason": "REACHED", "physics_dx": m["dx"], "physics_dy": m["dy"],
                     "physics_dtheta": -m["dtheta"]})
    fit = fit_minimal(rows)
    assert fit["c_theta"] == 0.0 and fit["c_u"] == pytest.approx(0.012, rel=1e-9)
    calibrated(CFG, fit)  # a valid configuration
    with pytest.raises(ValueError, match="do not move forward"):
        fit_minimal([{**r, "physics_dx": 0.0} for r in rows])


def test_a_scripted_gait_transfers(physics, tmp_path):
    """The best standing gait of the optimal family, replayed on both backends: the minimal
    model walks it at its bound, physics as one continuous run says, without a fall. (The
    physics reference is no longer of that family: the climb's gait walks a third of the
    bound on the minimal model, README.)"""
    from experiments.compare_legged import transfer_rows
    from qdsega.tasks.legged.gait import balanced_gaits
    from qdsega.tasks.legged.reference import farthest_walking, reached
    from qdsega.tasks.legged.task import LeggedTask

    minimal = LeggedTask.minimal(CFG, evaluation_steps=STEPS)
    family = [reached(physics, targets) for _, targets in balanced_gaits(minimal, STEPS)]
    (k, walked), standing = farthest_walking(physics, family, 4)
    assert standing >= 4
    legs = np.vstack([STILL, family[k]])
    episode = {"run": tmp_path / "scripted", "generation": 0,
               "backend": "script", "preset": "paper", "body": (), "legs": legs}
    rows = {r["evaluated_on"]: r for r in transfer_rows([episode], lambda body: physics,
                                                          {"minimal": CFG})}
    bound = minimal.optimal_distance_per_step()
    assert rows["minimal"]["stopped_at"] == 0
    assert rows["minimal"]["distance_per_step"] >= 0.95 * bound
    assert rows["physics"]["stopped_at"] == 0
    assert rows["physics"]["distance_per_step"] == pytest.approx(
        walked["poses"][-1, 0] / STEPS, rel=1e-12)
    assert rows["physics"]["distance_per_step"] <= physics.reference()["distance_per_step"]
