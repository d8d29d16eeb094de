"""The benchmark's own pieces (never timed here): the before/now table and MuJoCo's timers."""

import types

import mujoco
import numpy as np
import pytest

from experiments import physics_rates
from experiments.benchmark import BEFORE, before_and_now
from experiments.physics_rates import mujoco_timers
from qdsega.io import read_json

PENDULUM = """
<mujoco><worldbody><body><joint name="hinge" type="hinge" axis="0 1 0"/>
<geom type="capsule" fromto="0 0 0 0 0 -0.5" size="0.02" mass="1"/></body></worldbody>
<actuator><position joint="hinge" kp="10"/></actuator></mujoco>
"""


def test_table_shows_what_was_measured_beside_the_figure_before():
    result = {"legged_physics": {"benchmark": "legged paper schedule, physics backend",
                                 "cold_wall_s": 700.0, "peak_rss_mb": 400.0}}
    table = before_and_now(result).splitlines()
    assert table[0].startswith("| benchmark |")
    assert "| legged paper schedule, physics backend | cold_wall_s | 1586.0 | 700.0 | 780.0 |" \
        in table
    assert any("peak_rss_mb | - | 400.0 | 1000.0" in line for line in table)
    assert len(table) == 4  # only what ran
    # a run of the preset the figure before was measured under stands beside it
    selective = {"legged_physics": {**result["legged_physics"], "preset": "selective"}}
    assert "| legged paper schedule, physics backend, preset selective | cold_wall_s | " \
        "1586.0 | 700.0 | 780.0 |" in before_and_now(selective).splitlines()
    seed3 = {"legged_physics": {**selective["legged_physics"], "seed": 3}}
    assert "| - (preset selective, seed 0: 1586.0) | 700.0 |" in before_and_now(seed3)
    assert all(target is None or target > 0 for _, target in BEFORE.values())


def test_mujoco_timers_split_a_step_into_its_stages():
    model = mujoco.MjModel.from_xml_string(PENDULUM)
    data = mujoco.MjData(model)
    state = np.empty(mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS))
    mujoco.mj_getState(model, data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    out = mujoco_timers(model, state[None], np.full((1, 200, 1), 0.3))
    assert out["step_us"] > 0 and out["forward_us"] <= out["step_us"]
    assert out["position_us"] <= out["forward_us"]
    assert out["python_loop_us"] >= out["step_us"]


def test_each_part_is_reported_and_kept_as_it_ends(tmp_path, monkeypatch, capsys):
    import pytest

    from experiments import benchmark

    def failing():
        raise RuntimeError("the machine went away")

    monkeypatch.setattr(benchmark, "bench_arm_physics_rates",
                        lambda: {"benchmark": "arm rates", "batch1_ratio": 0.8})
    monkeypatch.setattr(benchmark, "bench_legged_physics_rates", failing)
    with pytest.raises(RuntimeError):
        benchmark.main(["--which", "physics-rates,legged-physics-rates", "--out", str(tmp_path)])
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "[1/2] physics-rates ..."
    assert out[1].startswith("[1/2] arm rates (") and out[1].endswith("batch1_ratio 0.8")
    assert out[2] == "[2/2] legged-physics-rates ..."
    kept = read_json(tmp_path / "benchmark.json")
    assert kept["physics_rates"]["batch1_ratio"] == 0.8
    # the file says it was cut short
    assert kept["parts"] == {"asked": ["physics-rates", "legged-physics-rates"],
                             "done": ["physics-rates"]}


def test_overrides_reach_the_physics_runs_and_are_recorded(tmp_path, monkeypatch, capsys):
    import pytest

    from experiments import benchmark

    seen = []
    monkeypatch.setattr(benchmark, "_physics_run",
                        lambda module, argv, keep=None: seen.append(argv) or
                        {"cold_wall_s": 1.0})
    benchmark.main(["--which", "arm-physics", "--override", "physics.timestep_s=0.004",
                    "--override", "physics.record_every=2", "--out", str(tmp_path)])
    assert seen[0][-4:] == ["--override", "physics.timestep_s=0.004",
                            "--override", "physics.record_every=2"]
    assert read_json(tmp_path / "benchmark.json")["arm_physics"]["overrides"] == [
        "physics.timestep_s=0.004", "physics.record_every=2"]
    # nothing to pass them to: one line, nothing run
    with pytest.raises(SystemExit) as err:
        benchmark.main(["--which", "arm", "--override", "physics.timestep_s=0.004",
                        "--out", str(tmp_path / "none")])
    assert err.value.code == 2
    assert "--override" in capsys.readouterr().err.strip().splitlines()[-1]
    # a setting one of the runs asked for does not have: refused before either runs
    with pytest.raises(SystemExit) as err:
        benchmark.main(["--which", "arm-physics,legged-physics", "--override",
                        "physics.timestep_s=0.004", "--out", str(tmp_path / "both")])
    assert err.value.code == 2
    assert "legged-physics" in capsys.readouterr().err.strip().splitlines()[-1]
    assert len(seen) == 1 and not (tmp_path / "both").exists()
    # the variant's row says it is one
    row = [line for line in before_and_now(read_json(tmp_path / "benchmark.json")).splitlines()
           if "cold_wall_s" in line]
    # (and its preset, paper, is not the one the figure before was measured under)
    assert row == ["| arm paper scale, physics backend, preset paper --override "
                   "physics.timestep_s=0.004 --override physics.record_every=2 | cold_wall_s "
                   "| - (preset selective, seed 0, case goal: 506.0) | 1.0 | 240.0 |"]


def test_a_physics_run_is_kept_where_asked(tmp_path):
    # --keep-runs: the timed run's directory stays, with the metrics it was timed on
    import csv

    from experiments import benchmark
    from experiments import legged_leg_failure as legged

    argv = ["--backend", "minimal", "--trials", "5", "--generations-before", "1",
            "--generations-after", "1", "--quiet"]
    out = benchmark._physics_run(legged, argv, keep=tmp_path / "runs" / "legged-physics")
    kept = tmp_path / "runs" / "legged-physics"
    assert out["kept_run"] == str(kept)
    assert len(list(csv.DictReader(open(kept / "metrics.csv")))) == 2
    assert benchmark._physics_run(legged, argv).get("kept_run") is None
    # a kept run is never overwritten: one line, before anything runs
    import pytest

    with pytest.raises(SystemExit) as err:
        benchmark.main(["--which", "legged-physics", "--keep-runs", "--out", str(tmp_path)])
    assert err.value.code == 2


def test_rate_ratio_is_the_median_of_neighbouring_pairs(monkeypatch):
    # a fake clock (1 s a reading): our rates 100, 150, 600 steps a second against plain
    # rollout's 100, 100, 200 give ratios 1, 1.5 and 3: the median (1.5) is neither the
    # first, the last, the largest nor the mean (1.83)
    clock = iter(range(100))
    calls = []
    monkeypatch.setattr(physics_rates, "time",
                        types.SimpleNamespace(perf_counter=lambda: float(next(clock))))
    plain = iter([100.0, 100.0, 200.0])
    monkeypatch.setattr(physics_rates, "rollout_rate",
                        lambda model, datas, work: calls.append("plain") or next(plain))
    steps = iter([100, 150, 600])
    out = physics_rates.interleaved_rates(lambda: calls.append("ours") or next(steps), [],
                                          None, None, batch=64)
    assert out == {"batch64_mj_steps_per_s": 150, "batch64_rollout_mj_steps_per_s": 100,
                   "batch64_ratio": 1.5, "batch64_ratio_range": [1.0, 3.0]}
    # neighbours in time, and a steady drift favours neither
    assert calls == ["ours", "plain", "plain", "ours", "ours", "plain"]
    with pytest.raises(ValueError, match="odd"):
        physics_rates.interleaved_rates(lambda: 1, [], None, None, batch=1, rounds=2)
