"""The sweep (issue 14): on a Dask LocalCluster it writes the very files of the runs done by
hand, a killed sweep resumes to them, and its report is rebuilt from the runs' files."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from experiments import arm_environment_change as arm_exp
from experiments import legged_leg_failure as legged_exp
from experiments import report, reproduce
from qdsega import io

SMOKE = ["--scale", "smoke", "--seeds", "0", "--presets", "selective"]


def run_files(run_dir):
    """A run's files as bytes, but for the wall times and peak memory (they differ between
    two runs of one seed) and the lock."""
    out = {}
    for path in sorted(run_dir.rglob("*")):
        rel = str(path.relative_to(run_dir))
        if not path.is_file() or rel == "run.lock":
            continue
        if rel == "metrics.csv":
            out[rel] = [{k: v for k, v in r.items() if k != "wall_s"} for r in io.read_csv(path)]
        elif rel == "summary.json":
            out[rel] = {k: v for k, v in io.read_json(path).items()
                        if k not in ("wall_s", "peak_rss_mb")}
        else:
            out[rel] = path.read_bytes()
    return out


@pytest.fixture(scope="module")
def by_hand(tmp_path_factory):
    """The smoke sweep's runs, each done by hand from generation 1 with its own command."""
    out = tmp_path_factory.mktemp("by-hand")
    runs = reproduce.plan(experiments=["arm", "legged"], backends=["minimal"],
                          presets=["selective"], seeds=[0], scale=reproduce.SCALES["smoke"],
                          trials=None)
    for run in runs:
        module = arm_exp if run.experiment == "arm" else legged_exp
        assert module.main([*run.argv(), "--out", str(out / run.path), "--quiet"]) == 0
    return out, runs


def test_the_smoke_sweep_on_a_local_cluster_equals_the_runs_by_hand(tmp_path, by_hand, capsys):
    reference, runs = by_hand
    out = tmp_path / "sweep"
    assert reproduce.main(["--out", str(out), *SMOKE, "--workers", "2"]) == 0
    captured = capsys.readouterr()
    assert "runs: 3/3 done" in captured.err  # progress lines in a log (not a terminal)
    assert "| arm | normal task learned" in captured.out  # the claims table
    planned = json.loads((out / "sweep.json").read_text())["runs"]
    assert [r["path"] for r in planned] == [r.path for r in runs]
    for run in runs:
        assert run_files(out / run.path) == run_files(reference / run.path), run.path
    # the orbit run took its generations before the change from the goal run (--from)
    assert (out / "arm/minimal/selective/orbit/seed0/checkpoint-gen003.npz").exists()

    text = (out / "report.md").read_text()
    assert "3 of 3 runs finished" in text and "`python -m experiments.legged_leg_failure" in text
    for name in ("report-arm-gain-selective.png", "report-legged-distance-selective.png"):
        assert (out / name).stat().st_size > 10_000
    (out / "report.md").unlink()  # rebuilt from the runs' files alone
    assert report.main(["--out", str(out)]) == 0
    assert (out / "report.md").read_text() == text

    # a second sweep over the same runs keeps them all and runs nothing
    stamps = {r.path: (out / r.path / "summary.json").stat().st_mtime_ns for r in runs}
    assert reproduce.main(["--out", str(out), *SMOKE, "--workers", "1"]) == 0
    assert "(3 finished before, kept)" in capsys.readouterr().err
    assert stamps == {r.path: (out / r.path / "summary.json").stat().st_mtime_ns for r in runs}


def test_a_killed_sweep_resumes_on_a_cluster_by_address_to_the_runs_by_hand(tmp_path, by_hand):
    reference, runs = by_hand
    out = tmp_path / "sweep"
    cmd = [sys.executable, "-m", "experiments.reproduce", "--out", str(out), *SMOKE,
           "--workers", "1"]
    sweep = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL, env={**os.environ, "MUJOCO_GL": "egl"})
    deadline = time.monotonic() + 240

    def midway():  # a run with generations done and not finished
        for run in runs:
            d = out / run.path
            if not (d / "summary.json").exists() and (d / "metrics.csv").exists() \
                    and len(io.read_csv(d / "metrics.csv")) >= 2:
                return run
        return None

    try:
        while midway() is None:
            assert sweep.poll() is None, "the sweep ended before it could be killed"
            assert time.monotonic() < deadline
            time.sleep(0.05)
    finally:
        os.killpg(sweep.pid, signal.SIGKILL)  # the sweep and its Dask workers
        sweep.wait()
    assert any(not (out / r.path / "summary.json").exists() for r in runs)
    # resumed on a cluster of its own, by address (--scheduler: the same code path)
    from dask.distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, dashboard_address=None) as cluster:
        assert reproduce.main(["--out", str(out), *SMOKE, "--scheduler",
                               cluster.scheduler_address]) == 0
    for run in runs:
        assert run_files(out / run.path) == run_files(reference / run.path), run.path


def _fake_arm_run(path, gains, before=3):
    path.mkdir(parents=True)
    io.write_json(path / "config.json", {"experiment_config": {"generations_before": before}})
    io.write_csv(path / "metrics.csv", [{"generation": g, "gain": v}
                                        for g, v in enumerate(gains, start=1)])
    io.write_json(path / "summary.json", {"finished": True})


def test_the_arm_claims_of_one_seed(tmp_path):
    # learned by 3; the goal change drops at 4, positive three in a row from 5
    _fake_arm_run(tmp_path / "goal", [-1, 2, 5, -3, 1, 2, 3, 4])
    _fake_arm_run(tmp_path / "orbit", [-1, 2, 5, 4, 4, 4, 4, 4])
    row = report.arm_row(tmp_path / "goal", tmp_path / "orbit")
    assert row["learned"] and row["orbit_stays_positive"] and row["goal_turns_negative"]
    assert row["again_at"] == 5 and row["goal_positive_again"]  # 5 <= 3 + 5
    strict = report.ClaimReading(few_generations=1)
    assert not report.arm_row(tmp_path / "goal", tmp_path / "orbit", strict)["goal_positive_again"]
    # not learned: the change claims are not decided; an unfinished orbit decides nothing
    _fake_arm_run(tmp_path / "g2", [-1, 2, -5, -3, 1, 2, 3, 4])
    row = report.arm_row(tmp_path / "g2", tmp_path / "missing")
    assert not row["learned"] and row["goal_turns_negative"] is None
    assert row["orbit_stays_positive"] is None
    assert report.again_at({1: 1.0, 4: 1.0, 5: 1.0}, 3, 3) is None  # 6 missing


@pytest.mark.parametrize("args, expected", [
    (["--backend", "mujoco"], "backends are minimal, physics"),
    (["--workers", "0"], "expected an integer from 1"),
    (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "not allowed with argument"),
    (["--scale", "huge"], "invalid choice"),
    (["--presets", "centred"], "presets both robots have"),
])
def test_bad_sweeps_are_refused_in_one_line_writing_nothing(tmp_path, capsys, args, expected):
    with pytest.raises(SystemExit) as err:
        reproduce.main([*args, "--out", str(tmp_path / "never")])
    lines = capsys.readouterr().err.strip().splitlines()
    assert err.value.code == 2 and len(lines) == 1 and expected in lines[0], lines
    assert not (tmp_path / "never").exists()


def test_a_report_needs_a_sweep(tmp_path, capsys):
    with pytest.raises(SystemExit) as err:
        report.main(["--out", str(tmp_path)])
    assert err.value.code == 2 and "sweep.json is missing" in capsys.readouterr().err
