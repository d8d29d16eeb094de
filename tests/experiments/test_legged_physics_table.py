"""legged_physics_table on hand-written runs: the ratios, their conversion to another
reference, agreement from generation 50, issue 12's target, and refusals."""

import pytest

from experiments import legged_physics_table as exp
from qdsega.io import read_csv, write_csv, write_json

BEFORE, AFTER = 100, 100
INTACT_REF, BROKEN_REF = 0.050, 0.040  # what the runs divided by
PHYSICS = {"swing_time_s": 0.2, "tumble_persist_s": 0.05}


def intact_distance(g: int) -> float:
    return 0.040 + 0.00002 * g  # 0.042 at 100: 0.84 of the reference


def broken_distance(g: int, start: float) -> float:
    return start + 0.00005 * (g - BEFORE)  # start + 0.005 at 200


def make_run(path, *, broken_start=0.030, heading_last=-5.0, heading_before=3.0,
             disagree=(), unseen=(), cached_stop=(), last=200, backend="physics"):
    path.mkdir()
    write_json(path / "config.json", {
        "experiment": "legged_leg_failure", "seed": 7, "qdsega": {"max_steps_per_trial": 30},
        "physics": PHYSICS,  # a run before the reference_* fields existed
        "experiment_config": {"backend": backend, "preset": "centred", "seed": 7,
                              "generations_before": BEFORE, "generations_after": AFTER,
                              "broken_legs": [1, 3]}})
    rows = []
    for g in range(1, last + 1):
        intact = g <= BEFORE
        rows.append({"generation": g,
                     "distance_per_step": intact_distance(g) if intact
                     else broken_distance(g, broken_start),
                     "optimal_distance_per_step": INTACT_REF if intact else BROKEN_REF,
                     "heading_deg": heading_last if g == last
                     else heading_before if g == BEFORE else 0.0,
                     "tumble_rate": 0.25, "cache_agrees": int(g not in disagree),
                     # an unseen stop: the continuous run tumbles, the cached chain walks
                     "greedy_tumbled": int(g in unseen),
                     "cached_greedy_tumbled": int(g in cached_stop)})
    write_csv(path / "metrics.csv", rows)
    return path


def references(path, **physics):
    write_json(path, {"trial_steps": 30,
                      "physics": {**PHYSICS, "reference_climb_iterations": 100, **physics},
                      "bodies": [{"broken_legs": [], "distance_per_step": 0.060},
                                 {"broken_legs": [1, 3], "distance_per_step": 0.054}]})
    return path


def test_a_runs_row_holds_issue_12s_numbers(tmp_path):
    run = make_run(tmp_path / "run", disagree=(10, 60, 150, 170, 180), unseen=(10, 150),
                   cached_stop=(180,))
    row = exp.run_row(run)
    assert row["ratio_before"] == pytest.approx(0.042 / INTACT_REF)
    assert row["ratio_after"] == pytest.approx(0.03005 / BROKEN_REF)
    assert row["ratio_last"] == pytest.approx(0.035 / BROKEN_REF)
    # generations 191-200: 0.030 + 0.00005 x 95.5 on average
    assert row["ratio_last_10"] == pytest.approx(0.034775 / BROKEN_REF)
    assert row["agree_from_50"] == "147 of 151"  # generation 10 is before 50
    assert (row["misses_unseen_stop"], row["misses_cached_stop"], row["misses_distance"]) \
        == (1, 1, 2)
    assert row["heading_before_deg"] == 3.0 and row["heading_last_deg"] == -5.0
    assert row["target_met"]
    # over other references (the same rules but the search's settings): the distances
    # are the same, the ratios scale
    today = exp.run_row(run, exp.read_references(references(tmp_path / "refs.json")))
    assert today["ratio_before_today"] == pytest.approx(0.042 / 0.060)
    assert today["ratio_after_today"] == pytest.approx(0.03005 / 0.054)
    assert today["ratio_last_10_today"] == pytest.approx(0.034775 / 0.054)
    assert not today["target_met"]  # 0.70 before the failure: judged on the table's numbers


def test_settings_of_speed_alone_do_not_stop_a_conversion(tmp_path):
    # a run whose physics section has fields that change no result (SPEED_ONLY_PHYSICS,
    # e.g. the steps simulated ahead, added after the table) converts over an older table
    run = make_run(tmp_path / "run")
    config = exp.read_json(run / "config.json")
    config["physics"] = {**PHYSICS, "nthread": 1, "simulate_ahead": True,
                         "ahead_tumble_margin_m": 0.01}
    write_json(run / "config.json", config)
    refs = exp.read_references(references(tmp_path / "refs.json", nthread=2))
    assert exp.run_row(run, refs)["ratio_before_today"] == pytest.approx(0.042 / 0.060)


def test_a_field_one_side_predates_compares_at_its_added_later_value(tmp_path):
    # a run that records cached_starts (added 2026-12-24) converts over a table older than
    # it when the run used the value every run before had, and not when it used another
    run = make_run(tmp_path / "run")
    config = exp.read_json(run / "config.json")
    refs = exp.read_references(references(tmp_path / "refs.json"))
    for value, converts in (("settled", True), ("settled_and_arrived", False)):
        config["physics"] = {**PHYSICS, "cached_starts": value}
        write_json(run / "config.json", config)
        if converts:
            assert exp.run_row(run, refs)["ratio_before_today"] == pytest.approx(0.042 / 0.060)
        else:
            with pytest.raises(ValueError, match="differs from --references' in cached_starts"):
                exp.run_row(run, refs)
    # and the other way: a run that predates the field against a table that records it
    config["physics"] = PHYSICS
    write_json(run / "config.json", config)
    for value, converts in (("settled", True), ("settled_and_arrived", False)):
        refs = exp.read_references(references(tmp_path / f"{value}.json", cached_starts=value))
        if converts:
            assert exp.run_row(run, refs)["ratio_before_today"] == pytest.approx(0.042 / 0.060)
        else:
            with pytest.raises(ValueError, match="differs from --references' in cached_starts"):
                exp.run_row(run, refs)


@pytest.mark.parametrize("kwargs", [{"heading_last": 12.0}, {"heading_before": -11.0},
                                    {"broken_start": 0.026}, {"last": 150}])
def test_the_target_needs_the_ratio_the_heading_and_a_finished_run(tmp_path, kwargs):
    assert exp.run_row(make_run(tmp_path / "good"))["target_met"]
    assert not exp.run_row(make_run(tmp_path / "run", **kwargs))["target_met"]


def test_the_table_prints_and_writes_csv(tmp_path, capsys):
    runs = [make_run(tmp_path / f"s{k}") for k in range(2)]
    assert exp.main(["--runs", *map(str, runs), "--out", str(tmp_path / "t.csv")]) == 0
    printed = capsys.readouterr().out.splitlines()
    assert printed[0].startswith("| run | preset | seed |") and len(printed) == 4
    assert len(read_csv(tmp_path / "t.csv")) == 2


def test_bad_runs_and_tables_are_refused_in_a_line(tmp_path, capsys):
    minimal = make_run(tmp_path / "minimal", backend="minimal")
    good = make_run(tmp_path / "good")
    intact_only = tmp_path / "intact.json"
    write_json(intact_only, {"trial_steps": 30, "physics": PHYSICS,
                             "bodies": [{"broken_legs": [], "distance_per_step": 0.06}]})
    other_rules = references(tmp_path / "other.json", swing_time_s=0.25)
    not_a_table = tmp_path / "list.json"
    not_a_table.write_text("[1, 2]")
    for argv, message in (
            (["--runs", str(minimal)], "is not a physics run"),
            (["--runs", str(tmp_path / "nowhere")], "No such file"),
            (["--runs", str(good), "--references", str(intact_only)],
             "no body with legs 1,3 broken"),
            (["--runs", str(good), "--references", str(other_rules)],
             "differs from --references' in swing_time_s"),
            (["--runs", str(good), "--references", str(not_a_table)],
             "is not a table of experiments.legged_references"),
            (["--runs", str(good), "--out", str(tmp_path / "no" / "t.csv")], "no directory")):
        with pytest.raises(SystemExit) as err:
            exp.main(argv)
        assert err.value.code == 2
        captured = capsys.readouterr()
        line = captured.err.strip()
        assert message in line and "\n" not in line and captured.out == ""
