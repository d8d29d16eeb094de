"""The run directory's guards (lock, write test, emptiness), progress lines, CLI number types."""

import argparse
import errno
import os
import subprocess
import sys
from pathlib import Path

import pytest

from qdsega import cli, rundir, runner
from qdsega.rundir import LOCK, RunDirError, RunLock, check_out_dir, check_writable


def test_the_lock_refuses_a_second_holder_and_is_released_on_exit(tmp_path):
    with RunLock(tmp_path):
        assert (tmp_path / LOCK).read_text().strip() == str(os.getpid())
        with pytest.raises(RunDirError, match=rf"in use by another process \(pid {os.getpid()}\)"):
            with RunLock(tmp_path):
                pass
    with RunLock(tmp_path):  # released: taken again
        pass


def test_a_lock_held_by_another_process_refuses_the_directory(tmp_path):
    holder = subprocess.Popen(
        [sys.executable, "-c", "import fcntl, os, sys, time; fd = os.open(sys.argv[1], "
         "os.O_RDWR | os.O_CREAT); fcntl.flock(fd, fcntl.LOCK_EX); print('held', flush=True); "
         "time.sleep(60)", str(tmp_path / LOCK)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(RunDirError, match="in use by another process"):
            check_out_dir(tmp_path, {}, resume=True)
        with pytest.raises(RunDirError, match="in use by another process"):
            RunLock(tmp_path).__enter__()
    finally:
        holder.kill()
        holder.wait()
    check_out_dir(tmp_path, {}, resume=True)  # the holder died: its lock went with it


def test_the_lock_file_alone_does_not_make_a_directory_foreign(tmp_path):
    (tmp_path / LOCK).write_text("123\n")
    (tmp_path / "config.json.tmp").write_bytes(b"{")  # a process killed at its first write
    check_out_dir(tmp_path, {"seed": 0}, resume=False)
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(RunDirError, match="not empty and holds no run"):
        check_out_dir(tmp_path, {"seed": 0}, resume=False)


def test_unwritable_places_are_refused_and_nothing_is_left(tmp_path, monkeypatch):
    regular = tmp_path / "file"
    regular.write_text("x")
    with pytest.raises(RunDirError, match="is not a directory"):
        check_writable(regular / "run" / "deeper")
    if os.path.isdir("/proc/self"):
        with pytest.raises(RunDirError, match="cannot write in /proc"):
            check_writable("/proc/qdsega-test-run")

    def read_only(*args, **kwargs):
        raise OSError(errno.EROFS, os.strerror(errno.EROFS))

    monkeypatch.setattr(rundir.tempfile, "mkdtemp", read_only)
    with pytest.raises(RunDirError, match="Read-only file system"):
        check_writable(tmp_path / "new")
    monkeypatch.undo()
    check_writable(tmp_path / "new" / "run")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]  # the test left nothing


def test_progress_is_one_line_a_generation_off_a_terminal_and_nothing_when_quiet(capsys):
    row = {"generation": 3, "phase": "after", "gain": -1.25, "n_actions": 17, "wall_s": 0.5}
    progress = runner._Progress("arm goal seed 0", 5, 2, quiet=False)
    progress.update(row)
    progress.close()
    quiet = runner._Progress("arm goal seed 0", 5, 2, quiet=True)
    quiet.update(row)
    quiet.close()
    assert capsys.readouterr().err == ("arm goal seed 0: generation 3/5 (after), gain -1.250, "
                                       "actions 17, 0.50 s\n")


@pytest.mark.parametrize("text", ["-1", "0x10", "1_000", "1.0", "", "\u0661", "\uff15\uff10",
                                  str(cli.MAX_TRIALS + 1), str(2**64)])
def test_trials_are_ascii_integers_within_their_bound(text):
    with pytest.raises(argparse.ArgumentTypeError):
        cli.trials_int(text)


def test_counts_accept_their_bounds():
    assert cli.trials_int(str(cli.MAX_TRIALS)) == cli.MAX_TRIALS
    assert cli.seed_int(str(2**63 - 1)) == 2**63 - 1
    assert cli.generations_after_int("0") == 0
    assert cli.generations_before_int(" 7 ") == 7
    with pytest.raises(argparse.ArgumentTypeError, match="from 0 to 9223372036854775807"):
        cli.seed_int(str(2**63))
    with pytest.raises(argparse.ArgumentTypeError):
        cli.generations_before_int(str(cli.MAX_GENERATIONS + 1))


@pytest.mark.parametrize("text", ["\uff10.1,\uff10.9", "nan,1", "inf,0", "1e400,0", "1,2,3",
                                  "0.1", "0.1,,", "0,1_0"])
def test_number_lists_are_ascii_finite_and_of_their_length(text):
    with pytest.raises(argparse.ArgumentTypeError):
        cli.float_tuple(2, "--new-goal")(text)


def test_number_lists_and_negative_values():
    assert cli.float_tuple(2, "--new-goal")("-0.3, .9") == (-0.3, 0.9)
    p = cli.OneLineParser(prog="t")
    p.add_argument("--xy", type=cli.float_tuple(2, "--xy"))
    p.add_argument("--n", type=int)
    p.add_argument("--flag", action="store_true")
    args = p.parse_args(["--xy", "-0.3,-0.9", "--n", "-2", "--flag"])
    assert args.xy == (-0.3, -0.9) and args.n == -2 and args.flag
    assert p.parse_args(["--xy=-1,.5"]).xy == (-1.0, 0.5)


def test_an_empty_out_is_refused():
    with pytest.raises(argparse.ArgumentTypeError, match="empty"):
        cli.out_dir("")
    assert str(cli.out_dir("runs/a")) == "runs/a"


def test_a_generation_whose_metrics_ask_for_it_keeps_its_episode_and_no_column(
        tmp_path, monkeypatch):
    """``RECORD_EPISODE`` in a task's metrics (a physics generation whose continuous run
    disagrees with its cache) keeps that generation's greedy behaviour under ``episodes/``
    beside the scheduled ones, and is not a column of ``metrics.csv``."""
    from experiments import legged_leg_failure as legged_exp
    from qdsega.io import read_csv
    from qdsega.tasks.legged.task import LeggedTask

    original = LeggedTask.metrics

    def asking(self, *args, **kwargs):
        return {**original(self, *args, **kwargs), rundir.RECORD_EPISODE: True}

    monkeypatch.setattr(LeggedTask, "metrics", asking)
    out = tmp_path / "run"
    assert legged_exp.main(["--trials", "20", "--generations-before", "3",
                            "--generations-after", "1", "--out", str(out), "--quiet"]) == 0
    kept = sorted(p.name for p in (out / rundir.EPISODES).glob("gen*.json"))
    assert kept == [f"gen{g:03d}.json" for g in (1, 2, 3, 4)]
    assert rundir.RECORD_EPISODE not in read_csv(out / rundir.METRICS)[0]


def test_a_run_resumes_under_other_speed_only_settings_and_no_others(tmp_path):
    """Settings that change only how fast a run goes (``Run.speed_only``: threads, say) may
    differ on ``--resume``, or be missing from a run begun before they existed; any other
    setting refuses the directory. The run's ``config.json`` stays the one it began with,
    and the result is the uninterrupted run's."""
    from experiments.legged_leg_failure import LeggedExperimentConfig, build_run
    from qdsega.io import read_csv, read_json

    cfg = LeggedExperimentConfig(trials=20, generations_before=2, generations_after=1)

    def run(out, physics, *, speed_only=("physics.nthread",)):
        r = build_run(cfg, out)
        r.record = {**r.record, "physics": physics}
        r.speed_only = speed_only
        return r

    def work_free(rows):
        return [{k: v for k, v in row.items() if k != "wall_s"} for row in rows]

    run(tmp_path / "whole", {"lift_deg": 10, "nthread": 2}).run(quiet=True)
    whole = read_csv(tmp_path / "whole" / rundir.METRICS)
    for begun in ({"lift_deg": 10, "nthread": 2}, {"lift_deg": 10}):  # the latter: older
        out = tmp_path / f"run{len(begun)}"
        run(out, begun).run(stop_after=1, quiet=True)
        for other in ({"lift_deg": 11, "nthread": 2}, {"lift_deg": 10, "nthread": 1, "x": 0}):
            with pytest.raises(rundir.RunDirError, match="another configuration"):
                run(out, other).run(resume=True, quiet=True)
        with pytest.raises(rundir.RunDirError, match="another configuration"):
            run(out, {"lift_deg": 10, "nthread": 1}, speed_only=()).run(resume=True,
                                                                      quiet=True)
        run(out, {"lift_deg": 10, "nthread": 1}).run(resume=True, quiet=True)
        assert read_json(out / rundir.CONFIG)["physics"] == begun
        assert work_free(read_csv(out / rundir.METRICS)) == work_free(whole)


def test_a_run_begun_before_a_setting_existed_resumes_where_it_has_the_runs_value(tmp_path):
    """``Run.added_later``: a ``config.json`` written before a setting existed reads as
    having the value every run then had; it resumes under that value, and is refused under
    any other, as a changed setting is. The legged experiment names its added settings at
    their defaults."""
    from experiments.legged_leg_failure import LeggedExperimentConfig, build_run
    from qdsega.io import read_json
    from qdsega.tasks.legged.config import ADDED_LATER, LeggedConfig, LeggedPhysicsConfig

    cfg = LeggedExperimentConfig(trials=20, generations_before=2, generations_after=1)

    def run(out, physics, added):
        r = build_run(cfg, out)
        r.record = {**r.record, "physics": physics}
        r.added_later = added
        return r

    out = tmp_path / "run"
    run(out, {"lift_deg": 10}, {}).run(stop_after=1, quiet=True)  # before "band" existed
    with pytest.raises(rundir.RunDirError, match="another configuration"):
        run(out, {"lift_deg": 10, "band": 6}, {}).run(resume=True, quiet=True)
    with pytest.raises(rundir.RunDirError, match="another configuration"):
        run(out, {"lift_deg": 10, "band": 5}, {"physics.band": 6}).run(resume=True, quiet=True)
    run(out, {"lift_deg": 10, "band": 6}, {"physics.band": 6}).run(resume=True, quiet=True)
    assert read_json(out / rundir.CONFIG)["physics"] == {"lift_deg": 10}
    # the values the runs before them had, which are today's defaults too
    assert build_run(cfg, Path("unused")).added_later == ADDED_LATER == {
        "legged.heading_weight": 0.0, "physics.cached_touch_clearance_m": None,
        "physics.cached_starts": "settled"}
    assert LeggedConfig().heading_weight == 0.0
    assert LeggedPhysicsConfig().cached_touch_clearance_m is None
    assert LeggedPhysicsConfig().cached_starts == "settled"
    # a record without the section (a minimal run's physics: None) is left as it is
    minimal = {"physics": None, "seed": 0}
    assert rundir.with_added(minimal, {"physics.band": 6}) == minimal
    assert rundir.same_configuration(minimal, {**minimal}, added={"physics.band": 6})


def test_the_legged_experiment_names_its_speed_only_settings():
    from experiments.legged_leg_failure import LeggedExperimentConfig, build_run
    from qdsega.tasks.legged.config import SPEED_ONLY_PHYSICS

    run = build_run(LeggedExperimentConfig(trials=20), Path("unused"))
    # the settings themselves, and the record of --override's of them (not a variant)
    assert run.speed_only == (*(f"physics.{k}" for k in SPEED_ONLY_PHYSICS),
                              "experiment_config.speed_overrides")
