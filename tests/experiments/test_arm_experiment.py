"""The arm experiment end to end through its CLI: files, determinism, resume, refusals."""

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from experiments import arm_environment_change as exp
from qdsega.io import read_csv, read_json, read_npz

SMALL = ["--trials", "60", "--generations-before", "3", "--generations-after", "2", "--quiet",
         "--backend", "minimal"]


def run(out: Path, *extra: str, stop_after=None) -> int:
    return exp.main(["--case", "goal", "--seed", "3", "--out", str(out), *SMALL, *extra],
                    stop_after=stop_after)


def metrics_without_wall(out: Path) -> list[dict]:
    rows = read_csv(out / "metrics.csv")
    return [{k: v for k, v in row.items() if k != "wall_s"} for row in rows]


def test_small_run_writes_every_output(tmp_path):
    out = tmp_path / "run"
    assert run(out) == 0
    rows = read_csv(out / "metrics.csv")
    assert [int(r["generation"]) for r in rows] == [1, 2, 3, 4, 5]
    assert [r["phase"] for r in rows] == ["before"] * 3 + ["after"] * 2
    for col in ("gain", "n_actions", "n_states", "fitness_max", "fitness_mean", "wall_s",
                "success_rate", "steps_to_goal"):
        assert col in rows[0]
    config = read_json(out / "config.json")
    assert config["seed"] == 3 and config["qdsega"]["trials_per_generation"] == 60
    assert config["arm_after"]["goal_center"] == list(exp.DEFAULT_NEW_GOAL)
    assert "numpy" in config["versions"]
    ck = read_npz(out / "checkpoint.npz")  # loads with allow_pickle=False
    assert int(ck["generation"]) == 5 and ck["population"].shape == (200, 10)
    for name in ("gen003.json", "gen005.json"):
        assert (out / "episodes" / name).exists()
    for name in ("gain.png", "behaviour.png"):
        assert (out / "figures" / name).stat().st_size > 1000
    assert (out / "summary.json").exists()


def test_same_seed_same_metrics(tmp_path):
    run(tmp_path / "a")
    run(tmp_path / "b")
    assert metrics_without_wall(tmp_path / "a") == metrics_without_wall(tmp_path / "b")


def test_other_seed_other_metrics(tmp_path):
    run(tmp_path / "a")
    exp.main(["--case", "goal", "--seed", "4", "--out", str(tmp_path / "b"), *SMALL])
    assert metrics_without_wall(tmp_path / "a") != metrics_without_wall(tmp_path / "b")


@pytest.mark.parametrize("preset", ["paper", "selective"])
def test_resume_equals_uninterrupted(tmp_path, preset):
    run(tmp_path / "whole", "--preset", preset)
    killed = tmp_path / "killed"
    run(killed, "--preset", preset, stop_after=2)
    assert not (killed / "summary.json").exists()
    # a half-written checkpoint from the killed process must not matter
    (killed / "checkpoint.npz.tmp").write_bytes(b"garbage")
    assert run(killed, "--preset", preset, "--resume") == 0
    assert metrics_without_wall(killed) == metrics_without_wall(tmp_path / "whole")
    a, b = read_npz(killed / "checkpoint.npz"), read_npz(tmp_path / "whole" / "checkpoint.npz")
    assert set(a) == set(b)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])


def _files(out: Path) -> dict[str, bytes]:
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*"))
            if p.is_file() and p.suffix in (".npz", ".json") and p.name != "summary.json"}


@pytest.mark.parametrize("preset", ["paper", "selective"])
def test_an_orbit_run_from_a_goal_run_is_the_orbit_run(tmp_path, preset):
    # the two cases share the generations before the change: an orbit run that takes them
    # from a goal run (--from) is the orbit run done from generation 1, file for file
    orbit = ["--case", "orbit", "--seed", "3", *SMALL, "--preset", preset]
    run(tmp_path / "goal", "--preset", preset)
    assert (tmp_path / "goal" / "checkpoint-gen003.npz").exists()
    goal_files = _files(tmp_path / "goal")
    assert exp.main([*orbit, "--out", str(tmp_path / "hand")]) == 0
    assert exp.main([*orbit, "--out", str(tmp_path / "from"), "--from",
                     str(tmp_path / "goal")]) == 0
    assert metrics_without_wall(tmp_path / "from") == metrics_without_wall(tmp_path / "hand")
    a, b = _files(tmp_path / "from"), _files(tmp_path / "hand")
    assert set(a) == set(b) and all(a[k] == b[k] for k in a), \
        [k for k in a if a.get(k) != b.get(k)]
    assert _files(tmp_path / "goal") == goal_files  # the source is only read
    # a run stopped at the change will do (its checkpoint, no kept state)
    stopped = tmp_path / "stopped"
    run(stopped, "--preset", preset, stop_after=3)
    (stopped / "checkpoint-gen003.npz").unlink()
    assert exp.main([*orbit, "--out", str(tmp_path / "from2"), "--from", str(stopped)]) == 0
    assert metrics_without_wall(tmp_path / "from2") == metrics_without_wall(tmp_path / "hand")


def test_from_takes_a_source_begun_before_speed_overrides_were_recorded(tmp_path):
    # a run's record lacks experiment_config.speed_overrides where it was begun before the
    # field existed (its checkpoints name that record): a speed-only setting, so it is the
    # same run before the change
    from qdsega.io import write_json, write_npz
    from qdsega.rundir import config_digest

    run(tmp_path / "goal")
    record = read_json(tmp_path / "goal" / "config.json")
    del record["experiment_config"]["speed_overrides"]
    write_json(tmp_path / "goal" / "config.json", record)
    for name in ("checkpoint.npz", "checkpoint-gen003.npz"):
        arrays = read_npz(tmp_path / "goal" / name)
        arrays["config_digest"] = np.array(config_digest(record))
        write_npz(tmp_path / "goal" / name, arrays)
    orbit = ["--case", "orbit", "--seed", "3", *SMALL]
    assert exp.main([*orbit, "--out", str(tmp_path / "from"), "--from",
                     str(tmp_path / "goal")]) == 0


def test_a_speed_only_override_names_no_variant_and_needs_physics(tmp_path, capsys):
    from qdsega.tasks.arm.config import SPEED_ONLY_PHYSICS

    args = exp.parser().parse_args(["--case", "goal", "--out", str(tmp_path / "p"),
                                    "--override", "physics.prefetch=3",
                                    "--override", "ga.elite=2"])
    cfg = exp.config_from_args(args)
    assert cfg.preset == "paper+ga.elite=2" and cfg.speed_overrides == ("physics.prefetch=3",)
    run_ = exp.build_run(cfg, tmp_path / "p")
    assert run_.task_for(1).backend.config.prefetch == 3
    assert run_.speed_only == (*(f"physics.{k}" for k in SPEED_ONLY_PHYSICS),
                               "experiment_config.speed_overrides")
    with pytest.raises(SystemExit) as err:
        exp.main(["--case", "goal", *SMALL, "--out", str(tmp_path / "m"),
                  "--override", "physics.nthread=1"])
    lines = capsys.readouterr().err.strip().splitlines()
    assert err.value.code == 2 and len(lines) == 1 and "--backend physics" in lines[0]
    assert not (tmp_path / "m").exists()


def test_from_refuses_another_run_before_the_change(tmp_path, capsys):
    run(tmp_path / "goal")
    early = tmp_path / "early"
    run(early, stop_after=2)
    for extra, why in ((["--seed", "4"], "seed"), (["--trials", "61"], "trials"),
                       (["--generations-before", "4"], "generations_before")):
        out = tmp_path / "x"
        args = ["--case", "orbit", "--seed", "3", *SMALL, "--out", str(out),
                "--from", str(tmp_path / "goal"), *extra]
        with pytest.raises(SystemExit) as err:
            exp.main(args)
        assert err.value.code == 2 and why in capsys.readouterr().err
        assert not out.exists()
    with pytest.raises(SystemExit):
        exp.main(["--case", "orbit", "--seed", "3", *SMALL, "--out", str(tmp_path / "y"),
                  "--from", str(early)])
    assert "no state at generation 3" in capsys.readouterr().err
    assert not (tmp_path / "y").exists()
    # a source missing a record, or whose checkpoint is of another configuration: one line,
    # nothing written
    broken = tmp_path / "broken"
    shutil.copytree(tmp_path / "goal", broken)
    (broken / "episodes" / "gen003.policy.npz").unlink()
    other = tmp_path / "other"
    exp.main(["--case", "goal", "--seed", "3", *SMALL, "--trials", "61", "--out", str(other)])
    foreign = tmp_path / "foreign"
    shutil.copytree(tmp_path / "goal", foreign)
    shutil.copy(other / "checkpoint-gen003.npz", foreign / "checkpoint-gen003.npz")
    for source, why in ((broken, "gen003.policy.npz"), (foreign, "another configuration")):
        with pytest.raises(SystemExit) as err:
            exp.main(["--case", "orbit", "--seed", "3", *SMALL, "--out", str(tmp_path / "z"),
                      "--from", str(source)])
        lines = capsys.readouterr().err.strip().splitlines()
        assert err.value.code == 2 and len(lines) == 1 and why in lines[0]
        assert not (tmp_path / "z").exists()


def test_refusals_write_nothing(tmp_path, capsys):
    out = tmp_path / "run"
    run(out)
    before = sorted(p.name for p in out.rglob("*"))
    with pytest.raises(SystemExit) as err:
        run(out)  # a finished run is refused
    assert err.value.code == 2
    with pytest.raises(SystemExit):
        run(out, "--resume")  # even with --resume
    assert sorted(p.name for p in out.rglob("*")) == before

    unfinished = tmp_path / "unfinished"
    run(unfinished, stop_after=1)
    with pytest.raises(SystemExit) as err:
        run(unfinished)  # would overwrite: needs --resume
    assert err.value.code == 2
    with pytest.raises(SystemExit) as err:
        exp.main(["--case", "goal", "--seed", "9", "--out", str(unfinished), *SMALL, "--resume"])
    assert err.value.code == 2  # another configuration
    msg = capsys.readouterr().err.strip().splitlines()
    assert all(line.startswith("python -m experiments.arm_environment_change: error:")
               for line in msg)


@pytest.mark.parametrize("args", [
    ["--case", "elbow"],
    ["--case", "goal", "--new-goal", "5,5"],
    ["--case", "goal", "--new-goal", "0.5"],
    ["--case", "goal", "--new-goal", "1.5,0.0"],
    ["--case", "orbit", "--new-orbit", "0.5,0.1,0.1"],
    ["--case", "goal", "--trials", "0"],
    ["--case", "goal", "--seed", "-1"],
    ["--case", "goal", "--preset", "nonsense"],
    ["--case", "goal", "--backend", "minimal", "--servo-profile", "tracking"],
    ["--case", "goal", "--servo-profile", "torque"],
    ["--case", "orbit", "--from", "nowhere", "--resume"],
    ["--case", "goal", "--backend", "minimal", "--shadow"],
])
def test_bad_arguments_exit_2_in_one_line_and_write_nothing(tmp_path, capsys, args):
    out = tmp_path / "never"
    with pytest.raises(SystemExit) as err:
        exp.main([*args, "--out", str(out)])
    assert err.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "error:" in lines[0]
    assert not out.exists()


def test_command_line_entry_point(tmp_path):
    out = tmp_path / "cli"
    cmd = [sys.executable, "-m", "experiments.arm_environment_change", "--case", "orbit",
           "--seed", "1", "--out", str(out), "--trials", "30", "--generations-before", "1",
           "--generations-after", "1", "--backend", "minimal"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "generation   2 (after)" in done.stdout
    bad = subprocess.run(cmd[:-8] + ["--new-orbit", "x,y,z"], capture_output=True, text=True,
                         timeout=300)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1
