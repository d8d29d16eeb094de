"""Issue 16: every bad input and damaged run directory gets one line and exit status 2 with
nothing written or changed; a run killed anywhere (the figures and summary.json included)
resumes to exactly the files of an uninterrupted one; two processes cannot share a run."""

import dataclasses
import math
import os
import shutil
import signal
import time

import numpy as np
import pytest

from experiments import arm_environment_change as arm_exp
from experiments import legged_leg_failure as legged_exp
from qdsega import io, plots
from qdsega.io import read_json
from qdsega.tasks.arm.config import ArmConfig
from qdsega.tasks.arm.task import check_feasible
from qdsega.tasks.legged.config import LeggedConfig

# the paper's counts times 1000 (qdsega.cli.MAX_TRIALS, MAX_GENERATIONS), written out so
# this file also runs against the code before the bounds existed
MAX_TRIALS, MAX_GENERATIONS = 10_000_000, 100_000
LOCK = "run.lock"

TINY = ["--backend", "minimal", "--generations-before", "2", "--generations-after", "1",
        "--trials", "50", "--seed", "0", "--quiet"]
ARM = ["--case", "goal", *TINY]
LEGGED = [a for a in TINY if a not in ("--backend", "minimal")]


def arm(out, *extra, stop_after=None, case="goal"):
    argv = ["--case", case, *TINY, "--out", str(out), *extra]
    return arm_exp.main(argv, stop_after=stop_after)


def files(out):
    """Every file of a run as bytes, ``metrics.csv`` without ``wall_s`` and ``summary.json``
    without its time and memory (they differ between runs of one seed); not the lock."""
    out_files = {}
    for path in sorted(out.rglob("*")):
        rel = str(path.relative_to(out))
        if not path.is_file() or rel == LOCK:
            continue
        if rel == "metrics.csv":
            rows = io.read_csv(path)
            out_files[rel] = [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]
        elif rel == "summary.json":
            summary = io.read_json(path)
            assert summary["wall_s"] >= 0 and summary["peak_rss_mb"] > 0
            out_files[rel] = {k: v for k, v in summary.items()
                              if k not in ("wall_s", "peak_rss_mb")}
        else:
            out_files[rel] = path.read_bytes()
    return out_files


def all_bytes(where):
    return {str(p): p.read_bytes() for p in sorted(where.rglob("*")) if p.is_file()}


def refused(capsys, main, argv):
    """Runs ``main(argv)``: it must exit 2 with one line on stderr; returns that line."""
    capsys.readouterr()
    with pytest.raises(SystemExit) as err:
        main(argv)
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert err.value.code == 2 and len(lines) == 1 and "error:" in lines[0], captured.err
    assert captured.out == ""
    return lines[0]


@pytest.fixture
def cheap_figures(monkeypatch):
    """Figures as one small file made from what the real ones read (drawing takes seconds)."""

    def draw(out, cfg):
        (out / "figures").mkdir(exist_ok=True)
        seen = [files(out)["metrics.csv"], sorted(p.name for p in (out / "episodes").iterdir())]
        (out / "figures" / "stand-in.txt").write_text(repr(seen))

    monkeypatch.setattr(arm_exp, "make_figures", draw)


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """One uninterrupted tiny arm run (real figures), and a second seed's checkpoint."""
    where = tmp_path_factory.mktemp("finished")
    assert arm(where / "run") == 0
    assert arm(where / "other", "--seed", "1", stop_after=1) == 0
    return where


def unfinished(finished, tmp_path):
    """A copy of the finished run that was killed after its last checkpoint."""
    out = tmp_path / "run"
    shutil.copytree(finished / "run", out)
    (out / "summary.json").unlink()
    shutil.rmtree(out / "figures")
    return out


# -- 1. summary.json is the last thing written; resume finishes what is missing ------------

def test_summary_is_written_after_the_figures(tmp_path, monkeypatch):
    seen = []

    def draw(out, cfg):
        seen.append((out / "summary.json").exists())
        raise KeyboardInterrupt  # the process dies while drawing

    monkeypatch.setattr(arm_exp, "make_figures", draw)
    with pytest.raises(KeyboardInterrupt):
        arm(tmp_path / "run")
    assert seen == [False] and not (tmp_path / "run" / "summary.json").exists()


def test_resume_draws_the_missing_figures_then_writes_the_summary(finished, tmp_path):
    out = unfinished(finished, tmp_path)
    assert arm(out, "--resume") == 0
    assert files(out) == files(finished / "run")  # the figures too, byte for byte
    assert sorted(p.name for p in (out / "figures").iterdir()) == ["behaviour.png", "gain.png"]


# -- 2. damaged run directories -------------------------------------------------------------

def _truncate(out):
    data = (out / "checkpoint.npz").read_bytes()
    (out / "checkpoint.npz").write_bytes(data[: len(data) // 2])


def _flip(out):
    data = bytearray((out / "checkpoint.npz").read_bytes())
    data[len(data) // 2] ^= 0x10
    (out / "checkpoint.npz").write_bytes(bytes(data))


DAMAGE = {
    "truncated checkpoint": (_truncate, "checkpoint.npz is damaged"),
    "empty checkpoint": (lambda o: (o / "checkpoint.npz").write_bytes(b""),
                         "checkpoint.npz is damaged"),
    "random checkpoint": (lambda o: (o / "checkpoint.npz").write_bytes(
        np.random.default_rng(0).bytes(5000)), "checkpoint.npz is damaged"),
    "bit-flipped checkpoint": (_flip, "checkpoint.npz is damaged"),
    "another run's checkpoint": (None, "checkpoint.npz belongs to a run of another config"),
    "deleted metrics.csv": (lambda o: (o / "metrics.csv").unlink(), "metrics.csv is missing"),
    "short metrics.csv": (lambda o: (o / "metrics.csv").write_text(
        "".join((o / "metrics.csv").read_text().splitlines(True)[:2])),
        "metrics.csv holds 1 of the 3 generations"),
    "deleted episode": (lambda o: (o / "episodes" / "gen002.json").unlink(),
                        "gen002.json is missing"),
    "invalid config.json": (lambda o: (o / "config.json").write_text("{not json"),
                            "config.json is damaged"),
    "config.json not an object": (lambda o: (o / "config.json").write_text("[1, 2]"),
                                  "config.json is damaged"),
}


@pytest.mark.parametrize("kind", list(DAMAGE))
def test_a_damaged_run_is_refused_in_one_line_naming_the_file(finished, tmp_path, capsys, kind):
    out = unfinished(finished, tmp_path)
    damage, expected = DAMAGE[kind]
    if damage is None:
        shutil.copy(finished / "other" / "checkpoint.npz", out / "checkpoint.npz")
    else:
        damage(out)
    before = all_bytes(out)
    line = refused(capsys, arm_exp.main, [*ARM, "--out", str(out), "--resume"])
    assert str(out) in line and expected in line
    assert ("delete" in line and "--resume" in line) or "choose a new --out" in line
    assert all_bytes(out) == before


# -- 3. an --out that cannot be written ---------------------------------------------------

def test_an_unwritable_out_is_refused_before_any_work(tmp_path, capsys, monkeypatch):
    regular = tmp_path / "file"
    regular.write_text("a regular file\n")
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    line = refused(capsys, arm_exp.main, [*ARM, "--out", str(regular / "run")])
    assert "is not a directory" in line
    line = refused(capsys, arm_exp.main, [*ARM, "--out", ""])
    assert "empty" in line
    if os.path.isdir("/proc/self"):
        line = refused(capsys, arm_exp.main, [*ARM, "--out", "/proc/qdsega-test-run"])
        assert "cannot write in /proc" in line
    assert regular.read_text() == "a regular file\n" and not any(cwd.iterdir())


# -- 4. bounded counts ----------------------------------------------------------------------

@pytest.mark.parametrize("args", [
    ["--trials", str(2**64)], ["--trials", str(2**63 - 1)], ["--trials", str(MAX_TRIALS + 1)],
    ["--generations-before", str(10**25)], ["--generations-after", str(MAX_GENERATIONS + 1)],
    ["--seed", str(2**64)],
])
def test_counts_beyond_their_bound_are_refused_writing_nothing(tmp_path, capsys, args):
    out = tmp_path / "never"
    for main, base in ((arm_exp.main, ARM), (legged_exp.main, LEGGED)):
        line = refused(capsys, main, [*base, *args, "--out", str(out)])
        assert "expected an integer from" in line
    assert not out.exists()


def test_the_bounds_are_in_help():
    from experiments import reproduce
    from qdsega import cli

    assert (cli.MAX_TRIALS, cli.MAX_GENERATIONS) == (MAX_TRIALS, MAX_GENERATIONS)
    for p in (arm_exp.parser(), legged_exp.parser(), reproduce.parser()):
        assert f"1 to {MAX_TRIALS}" in " ".join(p.format_help().split())


@pytest.mark.parametrize("args", [["--seeds", f"0-{10**12}"], ["--seeds", "5-2"],
                                  ["--trials", str(2**64)], ["--workers", "0"]])
def test_sweep_counts_beyond_their_bound_are_refused(tmp_path, capsys, args):
    from experiments import reproduce

    refused(capsys, reproduce.main, [*args, "--out", str(tmp_path / "never")])
    assert not (tmp_path / "never").exists()


# -- 5. environment changes ------------------------------------------------------------

@pytest.mark.parametrize("orbit, expected", [
    ("0.5,0.5,1e9", "not a physical size"),
    ("1e308,1e308,1e308", "not a physical size"),
    ("-500,0.3,500.7501", "not a physical size"),  # would cross the straight arm
    ("0.75,-2.9,2.95", "within 0 m of the arm"),  # crosses the straight arm
    # 0.1099 m from the tip, between two of the old check's samples (0.1 deg apart)
    ("11.609896,0.008823,10", "within 0.1099 m of the arm"),
])
def test_orbits_the_obstacle_cannot_have_are_refused(tmp_path, capsys, orbit, expected):
    out = tmp_path / "never"
    line = refused(capsys, arm_exp.main,
                   ["--case", "orbit", *TINY, "--new-orbit", orbit, "--out", str(out)])
    assert line.split(": error: ")[1].startswith("--new-orbit: ") and expected in line
    assert not out.exists()


def sampled_clearances(cx, cy, r, length, n=50_001):
    phases = np.linspace(0.0, 2.0 * np.pi, n)
    ox, oy = cx + r * np.cos(phases), cy + r * np.sin(phases)
    arm = np.hypot(ox - np.clip(ox, 0.0, length), oy)
    return arm.min(), np.hypot(ox, oy).min()


def test_the_orbit_check_is_exact():
    base = ArmConfig()
    clear = base.obstacle_radius + base.link_radius
    rng = np.random.default_rng(7)
    decided = 0
    for _ in range(200):
        cx, cy = rng.uniform(-2.5, 3.5, 2)
        r = rng.uniform(0.05, 2.5)
        to_arm, to_base = sampled_clearances(cx, cy, r, base.arm_length)
        margins = (to_arm - clear, to_base - clear - base.link_length)
        if min(abs(m) for m in margins) < 2e-3:  # too close to call by sampling
            continue
        decided += 1
        config = dataclasses.replace(base, orbit_center=(cx, cy), orbit_radius=r)
        if min(margins) > 0:
            check_feasible(config)
        else:
            with pytest.raises(ValueError):
                check_feasible(config)
    assert decided > 150
    # at the threshold: 0.1099 m from the tip refused, 0.1101 m accepted
    for gap, ok in ((0.1099, False), (0.1101, True)):
        a = math.radians(0.05)
        cx, cy = 1.5 + (10 + gap) * math.cos(a), (10 + gap) * math.sin(a)
        config = dataclasses.replace(base, orbit_center=(cx, cy), orbit_radius=10.0)
        if ok:
            check_feasible(config)
        else:
            with pytest.raises(ValueError, match="0.1099 m"):
                check_feasible(config)


def test_the_arm_figure_shows_the_whole_orbit(finished):
    import matplotlib.pyplot as plt

    record = read_json(finished / "run" / "episodes" / "gen003.json")
    record["arm"].update(orbit_center=[4.0, -1.0], orbit_radius=3.5)
    fig, ax = plt.subplots()
    plots._draw_arm_record(ax, record)
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    plt.close(fig)
    assert x0 <= -0.6 and x1 >= 4.0 + 3.5 + 0.1 and y0 <= -1.0 - 3.6 and y1 >= 2.6


# -- 6. options that would do nothing, and negative numbers -----------------------------

def test_a_change_the_case_does_not_make_is_refused(tmp_path, capsys):
    out = tmp_path / "never"
    line = refused(capsys, arm_exp.main, [*ARM, "--new-orbit", "0.5,0.5,0.2", "--out", str(out)])
    assert "--new-orbit" in line and "--case goal" in line
    line = refused(capsys, arm_exp.main,
                   ["--case", "orbit", *TINY, "--new-goal", "0.1,0.9", "--out", str(out)])
    assert "--new-goal" in line and "--case orbit" in line
    assert not out.exists()


def test_negative_coordinates_parse_without_equals():
    args = arm_exp.parser().parse_args([*ARM, "--new-goal", "-0.3,0.9", "--out", "x"])
    assert arm_exp.config_from_args(args).new_goal == (-0.3, 0.9)
    args = arm_exp.parser().parse_args(["--case", "orbit", "--new-orbit", "-0.5,0.6,0.3",
                                        "--out", "x"])
    assert arm_exp.config_from_args(args).new_orbit == (-0.5, 0.6, 0.3)


def test_breaking_no_leg_is_refused(tmp_path, capsys):
    out = tmp_path / "never"
    line = refused(capsys, legged_exp.main, [*LEGGED, "--broken-legs", "", "--out", str(out)])
    assert "names no leg" in line
    assert not out.exists()


# -- 7. a body that cannot stand ------------------------------------------------------------

def test_a_body_that_cannot_stand_is_refused(tmp_path, capsys):
    out = tmp_path / "never"
    line = refused(capsys, legged_exp.main,
                   [*LEGGED, "--broken-legs", "1,2,3,4,5,6,7,8,9,10", "--out", str(out)])
    assert "cannot stand" in line and "legs 11,12" in line
    assert not out.exists()


def test_which_bodies_can_stand():
    from qdsega.tasks.legged.stance import check_can_stand

    config = LeggedConfig()
    for legs in [(), (1, 3), (1, 3, 5, 7, 9), (3, 4, 5, 6, 7, 8, 9, 10)]:
        check_can_stand(config, legs)  # the centre of gravity lies between the working feet
    for legs in [(1, 2, 3, 4, 5, 6, 7, 8),  # only the back pairs: all feet behind it
                 (1, 2, 3, 4, 5, 6, 7, 8, 9, 10), (2, 4, 6, 8, 10, 12)]:
        with pytest.raises(ValueError, match="cannot stand"):
            check_can_stand(config, legs)


# -- 10. digits of other scripts -----------------------------------------------------------

@pytest.mark.parametrize("main, args", [
    (legged_exp.main, [*LEGGED, "--broken-legs", "\u0661,\u0663"]),
    (arm_exp.main, [*ARM, "--new-goal", "\uff10.1,\uff10.9"]),
    (arm_exp.main, [*ARM, "--trials", "\uff15\uff10"]),
    (arm_exp.main, [*ARM, "--seed", "\u0663"]),
])
def test_digits_other_than_ascii_are_refused(tmp_path, capsys, main, args):
    line = refused(capsys, main, [*args, "--out", str(tmp_path / "never")])
    assert "0-9" in line
    assert not (tmp_path / "never").exists()


# -- progress off a terminal ---------------------------------------------------------------

def test_a_run_under_a_log_file_prints_a_line_a_generation(tmp_path, capsys, cheap_figures):
    assert arm_exp.main([a for a in ARM if a != "--quiet"] + ["--out", str(tmp_path / "a")]) == 0
    lines = [x for x in capsys.readouterr().err.splitlines() if x]
    assert [x.split(": generation ")[1].split(",")[0] for x in lines] == [
        "1/3 (before)", "2/3 (before)", "3/3 (after)"]
    assert all(" gain " in x and " actions " in x and x.endswith(" s") for x in lines)
    assert arm(tmp_path / "b") == 0  # --quiet: nothing but errors
    assert capsys.readouterr().err == ""


# -- 8. two processes, one run ------------------------------------------------------------

def test_a_second_process_is_refused_while_the_first_runs(tmp_path, capsys, cheap_figures):
    out = tmp_path / "run"
    longer = ["--generations-before", "12"]
    pid = os.fork()
    if pid == 0:  # the first process
        code = 1
        try:
            code = arm(out, *longer)
        finally:
            os._exit(code)
    try:
        deadline = time.monotonic() + 120
        while not (out / "metrics.csv").exists() and time.monotonic() < deadline:
            time.sleep(0.01)
        line = refused(capsys, arm_exp.main, [*ARM, *longer, "--out", str(out), "--resume"])
        assert f"in use by another process (pid {pid})" in line
        assert not (out / "summary.json").exists()  # refused while the first still ran
    finally:
        _, status = os.waitpid(pid, 0)
    assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0  # the first ran undisturbed
    assert (out / "summary.json").exists()


# -- a run killed anywhere resumes to the files of an uninterrupted one --------------------

class Killed(BaseException):
    """Stands for SIGKILL inside this process: nothing catches it."""


def test_a_crash_at_every_write_resumes_to_the_same_files(tmp_path, monkeypatch,
                                                          cheap_figures):
    def arm(out, *extra):  # one generation each side of the change
        return arm_exp.main(["--case", "goal", *TINY, "--generations-before", "1",
                             "--out", str(out), *extra])

    assert arm(tmp_path / "whole") == 0
    whole = files(tmp_path / "whole")
    write = io._atomic_write_bytes
    draw = arm_exp.make_figures
    calls = []

    def counting(path, payload):
        calls.append(path.name)
        write(path, payload)

    monkeypatch.setattr(io, "_atomic_write_bytes", counting)
    assert arm(tmp_path / "counted") == 0
    points = len(calls) + 1  # every file write, and the figures
    assert calls[0] == "config.json" and calls[-1] == "summary.json"
    for k in range(points):
        out = tmp_path / f"killed{k}"
        count = iter(range(points + 1))

        def crashing(path, payload, k=k, count=count):
            if next(count) == k:  # dies with a half-written .tmp beside the target
                path.with_name(path.name + ".tmp").write_bytes(payload[: len(payload) // 2])
                raise Killed
            write(path, payload)

        def crashing_figures(out, cfg, k=k, count=count):
            if next(count) == k:
                (out / "figures").mkdir(exist_ok=True)
                (out / "figures" / "stand-in.txt").write_text("half")
                raise Killed
            draw(out, cfg)

        monkeypatch.setattr(io, "_atomic_write_bytes", crashing)
        monkeypatch.setattr(arm_exp, "make_figures", crashing_figures)
        with pytest.raises(Killed):
            arm(out)
        assert not (out / "summary.json").exists()
        monkeypatch.setattr(io, "_atomic_write_bytes", write)
        monkeypatch.setattr(arm_exp, "make_figures", draw)
        assert arm(out, "--resume") == 0, f"killed at write {k}"
        assert files(out) == whole, f"killed at write {k}"


def test_sigkill_at_random_moments_then_resume_gives_the_same_files(finished, tmp_path):
    """A forked child runs the experiment (real figures: most of a run's time); it is killed
    at a random moment, resumed, killed again, three times, then resumed to the end."""
    rng = np.random.default_rng(16)
    out = tmp_path / "run"
    start = time.monotonic()
    assert arm(tmp_path / "timed") == 0
    wall = time.monotonic() - start  # how long a whole run takes here
    interrupted = 0
    for attempt in range(10):
        pid = os.fork()
        if pid == 0:
            code = 1
            try:
                code = arm(out, "--resume")  # on a new directory: a fresh start
            finally:
                os._exit(code)
        if attempt < 3:
            time.sleep(rng.uniform(0.0, 0.6 * wall))
            os.kill(pid, signal.SIGKILL)
        _, status = os.waitpid(pid, 0)
        if os.WIFEXITED(status):
            assert os.WEXITSTATUS(status) == 0
            break
        interrupted += 1
        if (out / "summary.json").exists():  # killed after its last write
            break
        assert time.monotonic() - start < 300
    assert interrupted >= 2 and (out / "summary.json").exists()
    assert files(out) == files(finished / "run")
