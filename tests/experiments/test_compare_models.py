"""compare_models end to end, on tiny runs: the files, the summary, resume, refusals."""

import dataclasses

import pytest

from experiments import arm_environment_change as arm_exp
from experiments import compare_arm
from experiments import compare_models as exp
from experiments import legged_leg_failure as legged_exp
from qdsega.io import read_csv, read_json
from qdsega.tasks.arm.config import ArmPhysicsConfig


@pytest.fixture(scope="module")
def legged_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "legged"
    legged_exp.main(["--backend", "minimal", "--preset", "selective", "--seed", "1", "--trials",
                     "40", "--generations-before", "2", "--generations-after", "1", "--quiet",
                     "--out", str(out)])
    return out


def test_legged_comparison_writes_every_output_and_resumes(tmp_path, legged_run, monkeypatch):
    monkeypatch.setattr(exp, "CHUNK", 40)
    args = ["--robot", "legged", "--random", "10", "--runs", str(legged_run), "--quiet"]
    whole = tmp_path / "whole"
    assert exp.main([*args, "--out", str(whole)]) == 0
    summary = read_json(whole / "summary.json")
    assert summary["sources"]["random"] == 20 and summary["sources"]["episode"] > 0
    fit = summary["calibration"]["fit"]
    assert fit["c_u"] > 0 and 0 <= fit["v"] <= 3
    assert set(summary["calibration"]["held_out_before"]["tumble_verdicts"]) == {
        "both_stand", "both_tumble", "minimal_only_tumbles", "physics_only_tumbles"}
    moved = read_csv(whole / "transfer.csv")
    assert {r["evaluated_on"] for r in moved} == {"minimal", "minimal_calibrated", "physics"}
    assert {r["policy"] for r in moved} == {"recorded actions (open loop)",
                                            "Q-table (closed loop)"}
    # the saved policy, run again on its own backend, walks what the run measured
    metrics = {int(r["generation"]): r for r in read_csv(legged_run / "metrics.csv")}
    for r in moved:
        if r["policy"].startswith("Q-table") and r["evaluated_on"] == "minimal":
            measured = metrics[int(r["generation"])]["distance_per_step"]
            assert float(r["distance_per_step"]) == float(measured)
    # transfer.md: one column per run, one row per (learned on, body, generation, backend)
    table = (whole / "transfer.md").read_text()
    for r in moved:
        if r["policy"].startswith("Q-table"):
            stopped = f" ({r['stopped_at']})" if int(r["stopped_at"]) else ""
            body = r["broken_legs"] or "none"
            assert (f"| minimal (selective) | {body} | {r['generation']} | {r['evaluated_on']} "
                    f"| {float(r['distance_per_step']):.3f}{stopped} |") in table
    for name in ("transitions.png", "tumble_vs_margin.png"):
        assert (whole / "figures" / name).stat().st_size > 0
    # killed after two chunks: the resumed comparison simulates the rest, same table
    part = tmp_path / "part"
    part.mkdir()
    rows = (whole / "transitions.csv").read_text().splitlines(keepends=True)
    (part / "transitions.partial.csv").write_text("".join(rows[:81]))
    assert exp.main([*args, "--out", str(part), "--resume"]) == 0
    assert (part / "transitions.csv").read_text() == (whole / "transitions.csv").read_text()
    assert read_json(part / "summary.json")["calibration"] == summary["calibration"]


def test_a_comparison_resumes_only_with_its_own_options(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(exp, "CHUNK", 4)
    out = tmp_path / "cmp"
    args = ["--robot", "arm", "--random", "8", "--quiet", "--out", str(out)]
    real = exp.simulate_in_chunks

    def killed(pairs, rows_of, out, **kw):  # dies after the first chunk is kept
        real(pairs[:4], rows_of, out, **kw)
        raise SystemExit(9)

    monkeypatch.setattr(exp, "simulate_in_chunks", killed)
    with pytest.raises(SystemExit):
        exp.main(args)
    monkeypatch.setattr(exp, "simulate_in_chunks", real)
    before = sorted(p.name for p in out.iterdir())
    for other in (["--servo-profile", "tracking"], ["--random", "9"], ["--seed", "1"]):
        with pytest.raises(SystemExit) as err:
            exp.main([*args, "--resume", *other])
        assert err.value.code == 2 and "other options" in capsys.readouterr().err
        assert sorted(p.name for p in out.iterdir()) == before
    assert exp.main([*args, "--resume"]) == 0


def test_arm_comparison_carries_a_kept_q_table_to_both_backends(tmp_path):
    run = tmp_path / "arm"
    arm_exp.main(["--case", "orbit", "--backend", "minimal", "--preset", "selective", "--seed",
                  "2", "--trials", "60", "--generations-before", "2", "--generations-after",
                  "1", "--quiet", "--out", str(run)])
    out = tmp_path / "cmp"
    assert exp.main(["--robot", "arm", "--random", "8", "--runs", str(run), "--quiet",
                     "--out", str(out)]) == 0
    summary = read_json(out / "summary.json")
    assert summary["transitions"] >= 8 and summary["calibration"]["fit"]["joint_speed_deg_s"] > 0
    moved = {r["evaluated_on"]: r for r in read_csv(out / "transfer.csv")}
    assert set(moved) == {"minimal", "minimal_calibrated", "physics"}
    # on its own backend the kept policy does what the run measured at its last generation
    last = read_csv(run / "metrics.csv")[-1]
    assert float(moved["minimal"]["greedy_success_rate"]) == float(last["greedy_success_rate"])
    # the servos' table is in the summary: the ramp servos lag the stepping motors
    assert summary["servo_profile"] == "ramp" and max(summary["servo_tracking"]["lag_deg"]) > 2


def test_a_physics_policy_is_judged_on_the_physics_it_learned_on(tmp_path):
    # learned at the 4 ms variant: carried to physics at 4 ms, not the model's 2 ms, and its
    # preset's name (which carries the overrides) is no preset's
    run = tmp_path / "arm"
    arm_exp.main(["--case", "goal", "--backend", "physics", "--preset", "selective", "--seed",
                  "1", "--trials", "10", "--generations-before", "1", "--generations-after",
                  "1", "--override", "physics.timestep_s=0.004", "--override",
                  "physics.record_every=2", "--quiet", "--out", str(run)])
    out = tmp_path / "cmp"
    assert exp.main(["--robot", "arm", "--random", "4", "--runs", str(run), "--quiet",
                     "--out", str(out)]) == 0
    from experiments.compare_arm import saved_policies

    assert {p["physics"].timestep_s for p in saved_policies([run])} == {0.004}
    moved = [r for r in read_csv(out / "transfer.csv") if r["evaluated_on"] == "physics"]
    assert moved and {r["physics_timestep_s"] for r in moved} == {"0.004"}
    assert {r["physics_servo_profile"] for r in moved} == {"ramp"}
    last = read_csv(run / "metrics.csv")[-1]
    kept = [r for r in moved if int(r["generation"]) == int(last["generation"])]
    assert float(kept[0]["greedy_success_rate"]) == float(last["greedy_success_rate"])


def test_a_stopped_runs_kept_table_is_named_by_its_own_generation(tmp_path):
    from experiments.compare_arm import saved_policies

    run = tmp_path / "arm"
    arm_exp.main(["--case", "goal", "--backend", "minimal", "--preset", "selective", "--seed",
                  "2", "--trials", "40", "--generations-before", "3", "--generations-after",
                  "2", "--quiet", "--out", str(run)], stop_after=2)
    assert [p["generation"] for p in saved_policies([run])] == [2]  # not the schedule's 5


def test_arm_comparison_with_tracking_servos(tmp_path):
    out = tmp_path / "cmp"
    assert exp.main(["--robot", "arm", "--random", "8", "--servo-profile", "tracking",
                     "--quiet", "--out", str(out)]) == 0
    summary = read_json(out / "summary.json")
    table = summary["servo_tracking"]
    assert summary["servo_profile"] == "tracking" and max(table["lag_deg"]) <= 0.5
    assert max(abs(e) for e in table["duration_error_s"]) <= 0.02
    # the stepping motors' own timing then fits the servos': nothing left to calibrate
    assert summary["calibration"]["held_out_before"]["duration_s"]["mean"] <= 0.01


def test_refusals(tmp_path, capsys):
    for argv, words in ((["--robot", "legged", "--out", str(tmp_path / "x"), "--runs",
                          str(tmp_path)], "not a run directory"),
                        (["--robot", "arm", "--out", str(tmp_path / "y"), "--random", "-1"],
                         "--random"),
                        (["--robot", "legged", "--out", str(tmp_path / "x"), "--servo-profile",
                          "tracking"], "--robot arm")):
        with pytest.raises(SystemExit) as err:
            exp.main(argv)
        assert err.value.code == 2 and words in capsys.readouterr().err
        assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


def test_the_calibrated_minimal_model_is_a_named_choice_recorded_with_its_source(tmp_path,
                                                                                  capsys):
    from qdsega.tasks.arm.config import MINIMAL_MODELS as ARM_MODELS
    from qdsega.tasks.legged.presets import MINIMAL_MODELS

    out = tmp_path / "cal"
    assert legged_exp.main(["--minimal-model", "calibrated", "--trials", "20",
                            "--generations-before", "1", "--generations-after", "1", "--quiet",
                            "--out", str(out)]) == 0
    record = read_json(out / "config.json")
    assert record["minimal_model"]["name"] == "calibrated"
    assert "compare_models" in record["minimal_model"]["source"]
    for k, v in MINIMAL_MODELS["calibrated"].constants.items():
        assert record["legged"][k] == v
    assert record["experiment_config"]["minimal_model"] == "calibrated"
    arm_out = tmp_path / "arm"
    assert arm_exp.main(["--case", "goal", "--backend", "minimal", "--minimal-model",
                         "calibrated", "--trials", "10", "--generations-before", "1",
                         "--generations-after", "1", "--quiet", "--out", str(arm_out)]) == 0
    arm_record = read_json(arm_out / "config.json")
    assert arm_record["arm_before"]["settle_time_s"] == ARM_MODELS["calibrated"].constants[
        "settle_time_s"] > 0
    # the physics backend has no minimal constants to calibrate
    with pytest.raises(SystemExit) as err:
        legged_exp.main(["--backend", "physics", "--minimal-model", "calibrated", "--out",
                         str(tmp_path / "no")])
    assert err.value.code == 2 and "--minimal-model" in capsys.readouterr().err
    assert not (tmp_path / "no").exists()


def test_transfer_table_keeps_the_generations_every_run_of_its_kind_recorded():
    from experiments.compare_legged import transfer_markdown

    def row(run, learned_on, generation, distance):
        return {"run": run, "learned_on": learned_on, "preset": "selective",
                "broken_legs": "", "generation": generation, "evaluated_on": "physics",
                "policy": "Q-table (closed loop)", "distance_per_step": distance,
                "stopped_at": 0, "heading_deg": 0.0}

    # two physics runs record 100; one also 37 (a disagreement); one minimal run records 50
    rows = [row("p0", "physics", 100, 0.011), row("p1", "physics", 100, 0.012),
            row("p1", "physics", 37, 0.013), row("m0", "minimal", 50, 0.014)]
    table = transfer_markdown(rows)
    assert "| physics (selective) | none | 100 | physics | - | 0.011 | 0.012 |" in table
    assert "| minimal (selective) | none | 50 | physics | 0.014 | - | - |" in table
    assert "0.013" not in table and "| 37 |" not in table


def test_a_physics_field_a_run_predates_takes_the_value_runs_before_it_had(monkeypatch):
    # a run written before a physics field existed learned at the value ADDED_LATER names,
    # which need not be today's default: here the default is 2 ms (None), the earlier 4 ms
    monkeypatch.setattr(compare_arm, "ADDED_LATER", {"physics.timestep_s": 0.004})
    section = dataclasses.asdict(ArmPhysicsConfig())
    del section["timestep_s"]
    section["a_field_of_a_later_version"] = 1
    assert compare_arm.learned_physics_config(section).timestep_s == 0.004
    assert compare_arm.learned_physics_config({**section, "timestep_s": None}).timestep_s is None
