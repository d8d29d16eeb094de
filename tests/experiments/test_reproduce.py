"""The sweep (issue 14): on a Dask LocalCluster it writes the very files of the runs done by
hand, a killed sweep resumes to them, and its report is rebuilt from the runs' files."""

import json
import math
import os
import signal
import subprocess
import sys
import time

import pytest

from experiments import arm_environment_change as arm_exp
from experiments import dask_sweep, report, reproduce
from experiments import legged_leg_failure as legged_exp
from qdsega import io

SMOKE = ["--scale", "smoke", "--seeds", "0", "--presets", "selective"]
#: the arm on both backends at 5 trials a generation: the physics path (and its --from)
BOTH = [*SMOKE, "--experiments", "arm", "--backend", "both", "--trials", "5"]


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


def _by_hand(out, argv):
    """The runs a sweep with ``argv`` plans, each done by hand from generation 1 with the
    command sweep.json gives it."""
    args = reproduce.parser().parse_args([*argv, "--out", str(out)])
    runs = reproduce.plan(experiments=args.experiments, backends=args.backend,
                          presets=args.presets, seeds=args.seeds,
                          scale=reproduce.SCALES[args.scale], trials=args.trials)
    for run in runs:
        module = arm_exp if run.experiment == "arm" else legged_exp
        command = run.command().split()
        assert command[:3] == ["python", "-m", module.__name__]
        argv = [a.replace("OUT/", f"{out}/") for a in command[3:]]
        assert module.main([*argv, "--quiet"]) == 0
    return out, runs


@pytest.fixture(scope="module")
def by_hand(tmp_path_factory):
    return _by_hand(tmp_path_factory.mktemp("by-hand"), SMOKE)


def test_a_sweep_on_a_local_cluster_equals_the_runs_by_hand(tmp_path_factory, capsys):
    reference, runs = _by_hand(tmp_path_factory.mktemp("by-hand-both"), BOTH)
    assert {r.backend for r in runs} == {"minimal", "physics"}
    out = tmp_path_factory.mktemp("sweep") / "sweep"
    assert reproduce.main(["--out", str(out), *BOTH, "--workers", "2"]) == 0
    captured = capsys.readouterr()
    assert "runs: 4/4 done" in captured.err  # progress lines in a log (not a terminal)
    assert "| arm | normal task learned" in captured.out  # the claims table
    assert "minimal, selective | physics, selective |" in captured.out
    planned = json.loads((out / "sweep.json").read_text())["runs"]
    assert [r["path"] for r in planned] == [r.path for r in runs]
    for run in runs:
        assert run_files(out / run.path) == run_files(reference / run.path), run.path
    # the orbit runs took their generations before the change from the goal runs (--from)
    for backend in ("minimal", "physics"):
        assert (out / f"arm/{backend}/selective/orbit/seed0/checkpoint-gen003.npz").exists()

    text = (out / "report.md").read_text()
    assert "4 of 4 runs finished" in text and "--out OUT/arm/physics/selective/orbit" in text
    assert (out / "report-arm-gain-selective.png").stat().st_size > 10_000
    moved = out.parent / "moved"  # rebuilt from the runs' files alone, wherever they are
    out.rename(moved)
    (moved / "report.md").unlink()
    assert report.main(["--out", str(moved)]) == 0
    assert (moved / "report.md").read_text() == text

    # runs of other settings under the same names are refused before anything starts
    with pytest.raises(SystemExit):
        reproduce.main(["--out", str(moved), *SMOKE, "--experiments", "arm", "--backend",
                        "both"])  # 40 trials, not 5
    assert "holds a run of other settings (trials 5 (this sweep: 40))" in \
        capsys.readouterr().err
    # ... nor a finished run this code would configure otherwise (an older version's)
    config = moved / "arm/minimal/selective/goal/seed0/config.json"
    record = json.loads(config.read_text())
    record["qdsega"]["alpha"] = 0.25
    config.write_text(json.dumps(record))
    with pytest.raises(SystemExit):
        reproduce.main(["--out", str(moved), *BOTH])
    assert "its qdsega differ from what this code makes" in capsys.readouterr().err


def test_a_killed_sweep_resumes_on_a_cluster_by_address_to_the_runs_by_hand(tmp_path, by_hand,
                                                                           capsys):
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
    before_kill = {r.path: [row["wall_s"] for row in io.read_csv(out / r.path / "metrics.csv")]
                   for r in runs if (out / r.path / "metrics.csv").exists()}
    # resumed on a cluster of its own, by address (--scheduler: the same code path)
    from dask.distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, dashboard_address=":0") as cluster:
        assert reproduce.main(["--out", str(out), *SMOKE, "--scheduler",
                               cluster.scheduler_address]) == 0
        # a second sweep over the same runs keeps them all and runs nothing
        stamps = {r.path: (out / r.path / "summary.json").stat().st_mtime_ns for r in runs}
        capsys.readouterr()
        assert reproduce.main(["--out", str(out), *SMOKE, "--scheduler",
                               cluster.scheduler_address]) == 0
        assert "(3 finished before, kept)" in capsys.readouterr().err
        assert stamps == {r.path: (out / r.path / "summary.json").stat().st_mtime_ns
                          for r in runs}
    for run in runs:
        assert run_files(out / run.path) == run_files(reference / run.path), run.path
    # resumed, not redone: the rows before the kill are kept (the last one may be done
    # again: the kill can fall between a generation's metrics row and its checkpoint)
    assert any(len(walls) >= 2 for walls in before_kill.values())
    for path, walls in before_kill.items():
        rows = io.read_csv(out / path / "metrics.csv")
        assert [row["wall_s"] for row in rows[:len(walls) - 1]] == walls[:-1], path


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
    # learned and never negative: it does not turn negative, and "again" is not decided
    _fake_arm_run(tmp_path / "g3", [-1, 2, 5, 4, 4, 4, 4, 4])
    row = report.arm_row(tmp_path / "g3", tmp_path / "orbit")
    assert row["goal_turns_negative"] is False and row["goal_positive_again"] is None
    assert row["again_at"] == ""


def _fake_legged_run(path, ratios, lateral, tumbled, drives, before=3, heading=2.0):
    """A legged run's files as the report reads them: ratios per generation (bound 0.06 m),
    the last generation's lateral progress, heading and greedy tumble, and leg states in
    which each leg drives (1 -> 2) ``drives[leg]`` times."""
    path.mkdir(parents=True)
    io.write_json(path / "config.json", {"experiment_config": {"generations_before": before},
                                         "preset": {"name": "selective"}, "seed": 0,
                                         "legged": {}, "qdsega": {"gamma": 0.9}})
    io.write_csv(path / "metrics.csv", [
        {"generation": g, "distance_per_step": 0.06 * r, "lateral_per_step": lateral,
         "optimal_distance_per_step": 0.06, "greedy_tumbled": tumbled,
         "heading_deg": heading}
        for g, r in enumerate(ratios, start=1)])
    states = [[1] * 12]
    for k in range(max(drives)):
        states.append([2 if drives[leg] > k else 1 for leg in range(12)])
        states.append([1] * 12)
    (path / "episodes").mkdir()
    # the track: 0.05 m a step in x, then as far across (a turned walk: sqrt 2 times)
    env = [[0.05 * min(k, 5), 0.05 * max(k - 5, 0), 0.0] for k in range(len(states))]
    io.write_json(path / "episodes" / f"gen{len(ratios):03d}.json",
                  {"leg_states": states, "broken_legs": [1, 3], "episode": {"env": env}})
    io.write_json(path / "summary.json", {"finished": True})


def test_the_legged_claims_of_one_run(tmp_path):
    drives = [0, 1, 0, 5, 5, 5, 5, 1, 5, 5, 5, 5]  # legs 2 and 8 once, the others 5 times
    _fake_legged_run(tmp_path / "a", [0.5, 0.95, 0.95, 0.2, 0.9, 0.92], 0.003, 0, drives)
    row = report.legged_row(tmp_path / "a", report.ClaimReading(window=2))
    assert row["ratio_before"] == pytest.approx(0.95) and row["ratio_after"] == pytest.approx(0.91)
    assert row["near_optimal_intact"] and row["near_optimal_broken"] and row["moves_broken"]
    assert row["drift"] == pytest.approx(0.003 / (0.06 * 0.92))
    assert row["straight"] and row["no_tumble"] and row["legs_2_8_leave"]
    assert row["optimal_and_straight"] and row["heading_end"] == 2.0
    # 10 steps, every other one drives: left legs 5, 7, 9, 11 in each of the 5 (2 a step),
    # right 6, 10, 12 and 4 in all 5, 2 and 8 in the first (2.2 a step)
    assert (row["drivers_left"], row["drivers_right"], row["steps_driving"]) == (2.0, 2.2, 0.5)
    assert row["path_ratio"] == pytest.approx(0.05 / 0.06)  # every step 0.05 m, either way

    # (17) by hand, the light 100 m ahead: 5 steps of 0.05 toward it, 5 across, against 10
    # steps of 0.06 toward it, discounted by 0.9
    def r(x0, y0, x1, y1):
        return 100 * (math.hypot(100 - x0, y0) - math.hypot(100 - x1, y1)) - abs(y1 - y0)
    track = [(0.05 * min(k, 5), 0.05 * max(k - 5, 0)) for k in range(11)]
    steps = zip(track[:-1], track[1:], strict=True)
    ours = sum(0.9 ** t * r(*a, *b) for t, (a, b) in enumerate(steps))
    straight = sum(0.9 ** t * 100 * 0.06 for t in range(10))
    assert row["return_ratio"] == pytest.approx(ours / straight, rel=1e-9)
    # as far as the optimum but drifting: optimal, not straight, so not the paper's sentence
    _fake_legged_run(tmp_path / "c", [0.5, 0.95, 0.95, 0.2, 1.2, 1.2], 0.02, 0, drives)
    row = report.legged_row(tmp_path / "c", report.ClaimReading(window=2))
    assert row["near_optimal_broken"] and not row["straight"]
    assert row["optimal_and_straight"] is False
    # drifting, tumbling, legs 2 and 8 driving like the others, not near the optimum
    _fake_legged_run(tmp_path / "b", [0.5, 0.8, 0.8, 0.0, 0.5, 0.5], 0.01, 1, [5] * 12)
    row = report.legged_row(tmp_path / "b", report.ClaimReading(window=2))
    assert not (row["near_optimal_intact"] or row["near_optimal_broken"] or row["moves_broken"]
                or row["straight"] or row["no_tumble"] or row["legs_2_8_leave"]
                or row["optimal_and_straight"])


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


@pytest.mark.parametrize("plan, expected", [
    (None, "sweep.json is missing"), ('{"runs": 5}', "is damaged"),
    ('{"runs": [{}]}', "is damaged"), ("not json", "is damaged")])
def test_a_report_needs_a_sweep(tmp_path, capsys, plan, expected):
    if plan is not None:
        (tmp_path / "sweep.json").write_text(plan)
    # (a directory without sweep.json is a new sweep for reproduce: not started here)
    for main in (report.main, reproduce.main) if plan else (report.main,):
        with pytest.raises(SystemExit) as err:
            main(["--out", str(tmp_path)])
        lines = capsys.readouterr().err.strip().splitlines()
        assert err.value.code == 2 and len(lines) == 1 and expected in lines[0], lines
    assert sorted(p.name for p in tmp_path.iterdir()) == ([] if plan is None else ["sweep.json"])


class _FakeFuture:
    def __init__(self, key):
        self.key, self.status = key, "pending"

    def done(self):
        return self.status != "pending"


class _FakeClient:
    """Records what is submitted (a task's arguments must hold no future: Dask would then
    place it on the worker that holds the future's result, behind its next task)."""

    def __init__(self, threads=8):
        self.submitted, self.threads = [], threads

    def scheduler_info(self):
        return {"workers": {"w": {"nthreads": self.threads}}}

    def submit(self, fn, *args, key, pure, priority, **kwargs):
        assert not any(isinstance(v, _FakeFuture) for v in (*args, *kwargs.values()))
        self.submitted.append((key.split("@")[:-1], priority, kwargs))
        return _FakeFuture(key)


def test_runs_that_wait_for_a_first_part_are_submitted_when_it_ends(tmp_path):
    runs = reproduce.plan(experiments=["arm", "legged"], backends=["physics"],
                          presets=["selective"], seeds=[0], scale=reproduce.SCALES["paper"],
                          trials=None)
    client = _FakeClient(threads=1)
    tasks = dask_sweep.Tasks(client, tmp_path, runs)
    tasks.start()
    tasks.fill()  # one thread: one task, the longest run first
    assert [k for k, _, _ in client.submitted] == [["legged/physics/selective/seed0"]]
    (legged,) = tasks.in_flight
    legged.status = "finished"
    tasks.in_flight.clear()
    tasks.fill()  # then the arm goal run's first 30 generations
    assert client.submitted[1][0] == ["arm/physics/selective/goal/seed0", "30"]
    assert client.submitted[0][1] > client.submitted[1][1]
    (first,) = tasks.waiting
    first.status = "finished"
    tasks.in_flight.clear()
    assert tasks.first_part_ended(first) == []
    client.threads = 8
    tasks.fill()
    later = {k[0]: kw for k, _, kw in client.submitted[2:]}
    assert set(later) == {"arm/physics/selective/goal/seed0",
                          "arm/physics/selective/orbit/seed0"}
    assert later["arm/physics/selective/orbit/seed0"]["start_from"].case == "goal"
    assert later["arm/physics/selective/goal/seed0"]["start_from"] is None
    # a first part that failed fails its runs, and submits nothing
    client = _FakeClient()
    tasks = dask_sweep.Tasks(client, tmp_path, runs)
    tasks.start()
    tasks.fill()
    (first,) = tasks.waiting
    first.status = "error"
    failed = tasks.first_part_ended(first)
    tasks.fill()
    assert sorted(r.case for r, f in failed) == ["goal", "orbit"] and len(client.submitted) == 2


def test_finished_runs_and_first_parts_get_no_task(tmp_path):
    runs = reproduce.plan(experiments=["arm", "legged"], backends=["physics"],
                          presets=["selective"], seeds=[0], scale=reproduce.SCALES["paper"],
                          trials=None)
    legged = tmp_path / "legged/physics/selective/seed0"
    legged.mkdir(parents=True)
    io.write_json(legged / "summary.json", {"finished": True})
    goal = tmp_path / "arm/physics/selective/goal/seed0"  # stopped after its generation 30
    goal.mkdir(parents=True)
    io.write_csv(goal / "metrics.csv", [{"generation": g} for g in range(1, 31)])
    (goal / "checkpoint-gen030.npz").write_bytes(b"")
    client = _FakeClient()
    tasks = dask_sweep.Tasks(client, tmp_path, runs)
    tasks.start()
    tasks.fill()
    assert [r.path for r in tasks.kept] == ["legged/physics/selective/seed0"]
    assert not tasks.waiting  # the goal run's rest and the orbit run go at once
    assert sorted(k[0] for k, _, _ in client.submitted) == [
        "arm/physics/selective/goal/seed0", "arm/physics/selective/orbit/seed0"]


def test_the_report_shows_each_comparison_single_runs_pivoted_to_columns(tmp_path):
    # the arm's transfer rows are one per run; the legged robot's are already aggregated
    arm_rows = [{"run": f"seed{s}", "case": "goal", "learned_on": "minimal", "generation": g,
                 "evaluated_on": "physics", "greedy_success_rate": s / 10 + g / 1000}
                for s in (0, 1) for g in (30, 50)]
    legged_rows = [{"learned_on": "physics", "body": "broken", "evaluated_on": "minimal",
                    "gaits": 5, "mean_distance_per_step": 0.0123}]
    for robot, rows in (("arm", arm_rows), ("legged", legged_rows)):
        (tmp_path / "compare" / robot).mkdir(parents=True)
        io.write_json(tmp_path / "compare" / robot / "summary.json",
                      {"transitions": 7, "transfer": rows})
    lines = report._compare(tmp_path)
    assert "| case | learned_on | generation | evaluated_on | seed0 | seed1 |" in lines
    assert "| goal | minimal | 30 | physics | 0.030 | 0.130 |" in lines
    assert "| goal | minimal | 50 | physics | 0.050 | 0.150 |" in lines
    assert "| physics | broken | minimal | 5 | 0.012 |" in lines
