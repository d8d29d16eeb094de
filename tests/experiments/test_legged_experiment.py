"""The leg-failure experiment end to end through its CLI: files, determinism, resume, input."""

import numpy as np
import pytest

from experiments import legged_leg_failure as exp
from qdsega.io import read_csv, read_json, read_npz

SMALL = ["--trials", "40", "--generations-before", "3", "--generations-after", "2", "--quiet"]


def run(out, *extra, stop_after=None):
    return exp.main(["--seed", "2", "--out", str(out), *SMALL, *extra], stop_after=stop_after)


def metrics_without_wall(out):
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in read_csv(out / "metrics.csv")]


def test_small_run_end_to_end(tmp_path):
    out = tmp_path / "run"
    assert run(out) == 0
    rows = read_csv(out / "metrics.csv")
    assert [r["phase"] for r in rows] == ["before"] * 3 + ["after"] * 2
    for col in ("distance_per_step", "lateral_per_step", "tumble_rate",
                "optimal_distance_per_step", "gain", "n_actions"):
        assert col in rows[0]
    optimum = [float(r["optimal_distance_per_step"]) for r in rows]
    assert optimum[:3] == [pytest.approx(0.06)] * 3 and optimum[3:] == [pytest.approx(0.04)] * 2
    config = read_json(out / "config.json")
    assert config["experiment_config"]["broken_legs"] == [1, 3]
    assert read_json(out / "episodes" / "gen004.json")["broken_legs"] == [1, 3]
    assert read_json(out / "episodes" / "gen003.json")["broken_legs"] == []
    for name in ("distance.png", "tracks.png", "pattern.png"):
        assert (out / "figures" / name).stat().st_size > 1000


def test_broken_legs_do_not_move_in_the_greedy_trial(tmp_path):
    out = tmp_path / "run"
    run(out, "--broken-legs", "2,7")
    rec = read_json(out / "episodes" / "gen005.json")
    states = np.array(rec["leg_states"])
    assert rec["broken_legs"] == [2, 7]
    assert np.all(states[:, [1, 6]] == 1)  # legs 2 and 7 keep their initial state


def test_same_seed_same_metrics_and_resume(tmp_path):
    run(tmp_path / "a")
    run(tmp_path / "b")
    assert metrics_without_wall(tmp_path / "a") == metrics_without_wall(tmp_path / "b")
    killed = tmp_path / "killed"
    run(killed, stop_after=3)  # killed right after the failure generation's checkpoint
    run(killed, "--resume")
    assert metrics_without_wall(killed) == metrics_without_wall(tmp_path / "a")
    a, b = read_npz(killed / "checkpoint.npz"), read_npz(tmp_path / "a" / "checkpoint.npz")
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])


@pytest.mark.parametrize("legs", ["0", "13", "1,x", "3,3", "1,3,5,7,9,11", "2,4,6,8,10,12"])
def test_invalid_broken_legs_are_refused(tmp_path, capsys, legs):
    out = tmp_path / "never"
    with pytest.raises(SystemExit) as err:
        exp.main(["--out", str(out), "--broken-legs", legs])
    assert err.value.code == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert not out.exists()


def test_an_override_makes_a_named_variant_and_a_bad_one_is_one_line(tmp_path, capsys):
    import json

    from experiments import legged_leg_failure

    out = tmp_path / "v"
    assert legged_leg_failure.main(["--out", str(out), "--preset", "selective", "--override",
                                    "ga.elite=3", "--override", "qdsega.temperature=2",
                                    "--override", "legged.heading_bins_deg=-45,-5,5,45",
                                    "--generations-before", "2", "--generations-after", "1",
                                    "--trials", "50", "--quiet"]) == 0
    config = json.loads((out / "config.json").read_text())
    assert config["preset"]["name"] == ("selective+ga.elite=3+qdsega.temperature=2.0"
                                        "+legged.heading_bins_deg=-45.0,-5.0,5.0,45.0")
    assert config["ga"]["elite"] == 3 and config["qdsega"]["temperature"] == 2.0
    assert config["legged"]["heading_bins_deg"] == [-45.0, -5.0, 5.0, 45.0]
    assert config["preset"]["reasons"]["ga.elite"] == "--override of preset selective"
    for bad, message in (("ga.nope=1", "expected section.field=value"),
                         ("ga.elite=x", "ga.elite takes a int"),
                         ("ga.elite=500", "elite must be in"),
                         ("ga.evolve=maybe", "ga.evolve takes a bool"),
                         ("legged.lateral_weight=nan", "takes a float"),
                         ("legged.heading_bins_deg=1", "at least 2 increasing angles"),
                         ("legged.heading_bins_deg=-45,5,-5,45", "at least 2 increasing"),
                         ("legged.heading_bins_deg=-45,-5,nan,45", "takes comma-separated"),
                         ("legged.heading_bins_deg=-45,,45", "takes comma-separated"),
                         ("qdsega.new_state_q=table_max", "needs keep_q")):
        with pytest.raises(SystemExit):
            legged_leg_failure.main(["--out", str(tmp_path / "bad"), "--override", bad])
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0]
        assert not (tmp_path / "bad").exists()


def test_the_straight_preset_is_centred_with_its_three_choices(tmp_path):
    # the physics runs of README's straight table were begun as centred with overrides:
    # the named preset must learn the same, and record its reasons
    run(tmp_path / "named", "--preset", "straight")
    run(tmp_path / "overridden", "--preset", "centred",
        "--override", "legged.heading_weight=100", "--override", "qdsega.new_state_q=exterior_max",
        "--override", "ga.mutation_prob=0.001")
    assert metrics_without_wall(tmp_path / "named") == metrics_without_wall(
        tmp_path / "overridden")
    config = read_json(tmp_path / "named" / "config.json")
    assert config["legged"]["heading_weight"] == 100.0
    assert config["qdsega"]["new_state_q"] == "exterior_max"
    assert config["ga"]["mutation_prob"] == 0.001
    reasons = config["preset"]["reasons"]
    assert reasons["ga.mutation_prob"].startswith("paper: 0.001")
    assert "heading" in reasons["legged.heading_weight"]
