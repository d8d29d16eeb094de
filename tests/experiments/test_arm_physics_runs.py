"""Headless rendering (EGL, or OSMesa as fallback), videos, and physics runs end to end."""

import mujoco
import numpy as np
import pytest

from experiments import arm_environment_change as exp
from qdsega.io import read_csv, read_json
from qdsega.sim.models import model_dir
from qdsega.sim.render import OffscreenRenderer, read_video, write_video

MODEL_DIR = model_dir("arm10")


def test_a_frame_is_not_blank_and_a_video_reads_back(tmp_path):
    m = mujoco.MjModel.from_xml_path(str(MODEL_DIR / "scene.xml"))
    d = mujoco.MjData(m)
    renderer = OffscreenRenderer(m, 320, 240)
    frames = []
    for k in range(12):
        d.qpos[:] = 0.05 * k
        mujoco.mj_forward(m, d)
        frames.append(renderer.render(d))
    renderer.close()
    first = frames[0]
    assert first.shape == (240, 320, 3) and first.dtype == np.uint8
    assert first.std() > 5  # floor, arm, obstacle and goal: not one flat colour
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).sum() > 0  # the arm moved
    path = write_video(tmp_path / "clip.mp4", frames, fps=12)
    back = read_video(path)
    assert back.shape == (12, 240, 320, 3)
    assert np.abs(back.astype(float) - np.array(frames, dtype=float)).mean() < 12  # lossy codec


def test_physics_run_end_to_end_with_video(tmp_path):
    out = tmp_path / "phys"
    assert exp.main(["--case", "orbit", "--seed", "0", "--out", str(out), "--trials", "20",
                     "--generations-before", "1", "--generations-after", "1", "--backend",
                     "physics", "--video", "--quiet"]) == 0
    rows = read_csv(out / "metrics.csv")
    assert len(rows) == 2 and "lower_agent_penalty_rate" in rows[0]
    config = read_json(out / "config.json")
    assert config["experiment_config"]["backend"] == "physics" and config["physics"]
    for g in (1, 2):
        video = out / "videos" / f"gen{g:03d}.mp4"
        assert read_video(video).shape[1:] == (480, 640, 3)


def test_physics_resume_equals_uninterrupted(tmp_path):
    # the cache of moves starts empty after a resume: results must not depend on it
    args = ["--case", "goal", "--seed", "4", "--trials", "25", "--generations-before", "2",
            "--generations-after", "1", "--backend", "physics", "--preset", "selective",
            "--quiet"]
    exp.main([*args, "--out", str(tmp_path / "whole")])
    # begun under other speed-only settings, resumed under the preset's: they name no
    # variant, so the resumed run is the same run
    speed = ["--override", "physics.nthread=1", "--override", "physics.prefetch=3",
             "--override", "physics.check_every_steps=10"]
    exp.main([*args, *speed, "--out", str(tmp_path / "killed")], stop_after=1)
    begun = read_json(tmp_path / "killed" / "config.json")
    assert begun["physics"]["prefetch"] == 3 and begun["preset"]["name"] == "selective"
    assert exp.main([*args, "--out", str(tmp_path / "killed"), "--resume"]) == 0

    def rows(name):
        return [{k: v for k, v in r.items() if k != "wall_s"}
                for r in read_csv(tmp_path / name / "metrics.csv")]

    assert rows("killed") == rows("whole")


def test_a_shadowed_physics_run_is_the_run_with_shadow_columns(tmp_path):
    args = ["--case", "goal", "--seed", "2", "--trials", "25", "--generations-before", "1",
            "--generations-after", "1", "--backend", "physics", "--preset", "selective",
            "--quiet"]
    assert exp.main([*args, "--out", str(tmp_path / "plain")]) == 0
    assert exp.main([*args, "--out", str(tmp_path / "shadowed"), "--shadow"]) == 0
    plain, shadowed = (read_csv(tmp_path / n / "metrics.csv") for n in ("plain", "shadowed"))
    for a, b in zip(plain, shadowed, strict=True):
        assert {k: v for k, v in a.items() if k != "wall_s"} == \
            {k: v for k, v in b.items() if k in a and k != "wall_s"}
        assert 0 <= float(b["shadow_goal_rate"]) <= 1 and "shadow_gain" in b


def test_a_physics_run_with_tracking_servos(tmp_path):
    args = ["--case", "goal", "--seed", "0", "--trials", "20", "--generations-before", "1",
            "--generations-after", "1", "--backend", "physics", "--quiet"]
    assert exp.main([*args, "--out", str(tmp_path / "tracking"), "--servo-profile",
                     "tracking"]) == 0
    assert exp.main([*args, "--out", str(tmp_path / "ramp")]) == 0
    assert read_json(tmp_path / "tracking" / "config.json")["physics"]["servo_profile"] \
        == "tracking"
    # the same trials meet moves of other durations: the obstacle is elsewhere after them

    def rows(name):
        return [{k: v for k, v in r.items() if k != "wall_s"}
                for r in read_csv(tmp_path / name / "metrics.csv")]

    assert rows("tracking") != rows("ramp")


def test_a_run_of_an_edited_model_is_not_resumed(tmp_path, monkeypatch, capsys):
    # config.json holds the digest of the MJCF each arm compiles from: a run interrupted
    # before the model changed is refused, not continued on another robot
    from qdsega.tasks.arm import physics

    out = tmp_path / "run"
    args = ["--case", "goal", "--seed", "0", "--trials", "5", "--generations-before", "2",
            "--generations-after", "1", "--backend", "physics", "--quiet", "--out", str(out)]
    exp.main(args, stop_after=1)
    config = read_json(out / "config.json")
    before, after = config["model_before"]["mjcf_sha256"], config["model_after"]["mjcf_sha256"]
    assert before != after  # the goal site moved

    scene = physics.scene

    def stiffer_servos(arm):
        root = scene(arm)
        root.find("default", "arm_motor").position.kp = 900
        return root

    monkeypatch.setattr(physics, "scene", stiffer_servos)
    with pytest.raises(SystemExit) as err:
        exp.main([*args, "--resume"])
    assert err.value.code == 2
    assert "another configuration" in capsys.readouterr().err
    monkeypatch.undo()
    assert exp.main([*args, "--resume"]) == 0  # the unedited model goes on


def test_an_override_of_the_physics_section_reaches_the_backend(tmp_path, capsys):
    out = tmp_path / "run"
    args = exp.parser().parse_args(["--case", "goal", "--backend", "physics", "--out", str(out),
                                    "--override", "physics.tolerance_deg=0.4"])
    cfg = exp.config_from_args(args)
    run = exp.build_run(cfg, out)
    assert cfg.preset == "paper+physics.tolerance_deg=0.4"
    assert run.task_for(1).backend.config.tolerance_deg == 0.4
    assert run.task_for(31).backend.config.tolerance_deg == 0.4
    assert run.record["physics"]["tolerance_deg"] == 0.4
    # the minimal backend has no physics to change: one line, nothing written
    with pytest.raises(SystemExit) as err:
        exp.main(["--case", "goal", "--backend", "minimal", "--out", str(tmp_path / "minimal"),
                  "--override", "physics.tolerance_deg=0.4"])
    assert err.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "--backend physics" in lines[0]
    assert not (tmp_path / "minimal").exists()


def test_a_run_begun_before_the_time_step_setting_resumes_at_the_models_step(tmp_path, capsys):
    # physics.timestep_s came later (ADDED_LATER): a run begun without it reads as the
    # model's 2 ms, so it goes on; asked to go on at another step it is refused
    out = tmp_path / "run"
    args = ["--case", "goal", "--seed", "0", "--trials", "5", "--generations-before", "2",
            "--generations-after", "1", "--backend", "physics", "--quiet", "--out", str(out)]
    before = exp.build_run(exp.config_from_args(exp.parser().parse_args(args)), out)
    physics = dict(before.record["physics"])
    assert physics.pop("timestep_s") is None
    before.record = {**before.record, "physics": physics}
    before.run(stop_after=1, quiet=True)
    assert "timestep_s" not in read_json(out / "config.json")["physics"]
    with pytest.raises(SystemExit) as err:
        exp.main([*args, "--resume", "--override", "physics.timestep_s=0.001"])
    assert err.value.code == 2
    assert "another configuration" in capsys.readouterr().err
    assert exp.main([*args, "--resume"]) == 0
    assert len(read_csv(out / "metrics.csv")) == 3


def test_from_takes_a_physics_source_begun_before_the_time_step_setting(tmp_path):
    # --from compares the two records before the change: a source without
    # physics.timestep_s (ADDED_LATER) is the same run at the model's 2 ms, not another
    from qdsega.io import read_npz, write_json, write_npz
    from qdsega.rundir import config_digest

    small = ["--seed", "0", "--trials", "5", "--generations-before", "2",
             "--generations-after", "1", "--backend", "physics", "--quiet"]
    goal = tmp_path / "goal"
    assert exp.main(["--case", "goal", *small, "--out", str(goal)]) == 0
    record = read_json(goal / "config.json")
    assert record["physics"].pop("timestep_s") is None
    write_json(goal / "config.json", record)
    for name in ("checkpoint.npz", "checkpoint-gen002.npz"):
        arrays = read_npz(goal / name)
        arrays["config_digest"] = np.array(config_digest(record))
        write_npz(goal / name, arrays)
    orbit = ["--case", "orbit", *small]
    assert exp.main([*orbit, "--out", str(tmp_path / "from"), "--from", str(goal)]) == 0
    with pytest.raises(SystemExit):  # at another step it is another run
        exp.main([*orbit, "--out", str(tmp_path / "other"), "--from", str(goal),
                  "--override", "physics.timestep_s=0.001"])
