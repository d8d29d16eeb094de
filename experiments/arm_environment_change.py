"""The arm adapting to a changed environment (paper 3.1, Figs. 8-11).

``--case goal``: the goal moves after ``--generations-before`` generations; the old
actions cannot end in the new goal, so the GA must build new ones.
``--case orbit``: the obstacle's orbit changes; the old actions still reach the goal,
and only the timing of their use must change (Q-learning alone can do it).

    python -m experiments.arm_environment_change --case goal --seed 0 --out runs/arm-goal-0
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from qdsega.cli import (
    OneLineParser,
    add_override_argument,
    add_schedule_arguments,
    apply_overrides_apart_speed,
    check_physics_section,
    fail,
    float_tuple,
    out_dir,
    print_configuration,
    run_and_report,
    run_record,
    seed_int,
    speed_only_paths,
    speed_settings,
)
from qdsega.config import pick_minimal_model
from qdsega.rundir import RunDirError, with_added
from qdsega.runner import Run
from qdsega.tasks.arm.config import (
    ADDED_LATER,
    DEFAULT_PRESET,
    MINIMAL_MODELS,
    PRESETS,
    SPEED_ONLY_PHYSICS,
    ArmConfig,
)
from qdsega.tasks.arm.task import ArmTask, check_feasible

#: The goal after the change: above and left of the orbit, outside the obstacle's sweep
#: (0.2 .. 0.4 from the orbit's centre) and 0.64 from the old goal, so no action that ends
#: in the old goal ends here; reachable (0.92 from the base, the arm is 1.5 long).
DEFAULT_NEW_GOAL = (0.1, 0.9)
#: The orbit after the change: same centre, radius 0.3 -> 0.2. The obstacle now sweeps
#: 0.1 .. 0.3 from the goal's centre (before 0.2 .. 0.4), so the arm shapes that reached
#: the goal still do, but meet the obstacle at other phases: the timing must change.
DEFAULT_NEW_ORBIT = (0.5, 0.5, 0.2)


@dataclass(frozen=True)
class ArmExperimentConfig:
    """One run of the arm experiment (the CLI's arguments)."""

    case: Literal["goal", "orbit"]
    seed: int = 0
    backend: Literal["minimal", "physics"] = "physics"
    generations_before: int = 30  # paper: 30 reproductions in the normal environment
    generations_after: int = 20  # paper: another 20 after the change
    trials: int | None = None  # None: the preset's (paper: 1000 per learning dynamics)
    new_goal: tuple[float, float] = DEFAULT_NEW_GOAL
    new_orbit: tuple[float, float, float] = DEFAULT_NEW_ORBIT
    preset: str = DEFAULT_PRESET
    minimal_model: str = "stepper"  # the minimal backend's constants (MINIMAL_MODELS)
    servo_profile: Literal["ramp", "tracking"] = "ramp"  # physics: what the servos are told
    shadow: bool = False  # physics: each generation's trials also on the minimal model
    video: bool = False  # render the greedy episodes of the recorded generations
    #: ``physics.FIELD=VALUE`` overrides of speed-only settings (``SPEED_ONLY_PHYSICS``):
    #: applied without naming a variant, left out of the run's digest with those fields
    speed_overrides: tuple[str, ...] = ()

    @property
    def n_generations(self) -> int:
        return self.generations_before + self.generations_after

    def arms(self) -> tuple[ArmConfig, ArmConfig]:
        """The arm task's configuration before and after the change."""
        before = MINIMAL_MODELS[self.minimal_model].apply(PRESETS[self.preset].arm)
        if self.case == "goal":
            after = dataclasses.replace(before, goal_center=self.new_goal)
        else:
            cx, cy, r = self.new_orbit
            after = dataclasses.replace(before, orbit_center=(cx, cy), orbit_radius=r)
        return before, after


def build_run(cfg: ArmExperimentConfig, out: Path) -> Run:
    """The run of one experiment; raises ValueError on an impossible environment."""
    if cfg.preset not in PRESETS:
        raise ValueError(f"unknown preset {cfg.preset!r}; known: {', '.join(PRESETS)}")
    preset = PRESETS[cfg.preset]
    qd = preset.qdsega if cfg.trials is None else dataclasses.replace(
        preset.qdsega, trials_per_generation=cfg.trials)
    minimal_model = pick_minimal_model(MINIMAL_MODELS, cfg.minimal_model, backend=cfg.backend)
    arm_before, arm_after = cfg.arms()
    if cfg.video and cfg.backend != "physics":
        raise ValueError("--video renders the MuJoCo model: it needs --backend physics")
    if cfg.servo_profile != "ramp" and cfg.backend != "physics":
        raise ValueError("--servo-profile is the MuJoCo servos': it needs --backend physics")
    if cfg.shadow and cfg.backend != "physics":
        raise ValueError("--shadow runs the minimal model beside physics: it needs --backend "
                         "physics")
    check_physics_section(preset, cfg.backend, cfg.speed_overrides)
    physics = None
    if cfg.backend == "physics":
        from qdsega.tasks.arm.physics import transition_cache

        physics = dataclasses.replace(
            preset.physics, **speed_settings(cfg.speed_overrides, preset, SPEED_ONLY_PHYSICS))
        if cfg.servo_profile != "ramp":  # --servo-profile tracking: physics.servo_profile
            physics = dataclasses.replace(physics, servo_profile=cfg.servo_profile)
        cache = transition_cache(arm_before.n_links)  # moves do not depend on goal or orbit

        def make(arm):
            return ArmTask.physics(arm, physics, cache=cache,
                                   evaluation_steps=qd.max_steps_per_trial)
    else:
        def make(arm):
            return ArmTask.minimal(arm, evaluation_steps=qd.max_steps_per_trial)
    try:
        check_feasible(arm_before)
    except ValueError as err:
        raise ValueError(f"the preset's environment: {err}") from None
    try:
        check_feasible(arm_after)
    except ValueError as err:
        flag = "--new-goal" if cfg.case == "goal" else "--new-orbit"
        raise ValueError(f"{flag}: {err}") from None
    task_before, task_after = make(arm_before), make(arm_after)
    shadow_for = None
    if cfg.shadow:
        shadows = [ArmTask.minimal(arm, evaluation_steps=qd.max_steps_per_trial)
                   for arm in (arm_before, arm_after)]

        def shadow_for(g: int) -> ArmTask:
            return shadows[g > cfg.generations_before]
    record = run_record("arm_environment_change", cfg, preset, qd, cfg.seed,
                        arm_before=arm_before, arm_after=arm_after, physics=physics,
                        minimal_model=minimal_model.describe(),
                        model_before=task_before.describe(), model_after=task_after.describe())
    return Run.with_change(
        before=task_before, after=task_after, generations_before=cfg.generations_before,
        n_generations=cfg.n_generations, out=out, record=record, qdsega=qd, ga=preset.ga,
        seed=cfg.seed, record_at={cfg.generations_before, cfg.n_generations},
        keep_state_at={cfg.generations_before}, shadow_for=shadow_for,
        label=f"arm {cfg.case} seed {cfg.seed} ({cfg.backend})",
        speed_only=speed_only_paths(SPEED_ONLY_PHYSICS), added_later=dict(ADDED_LATER),
        on_record=_video_hook(out) if cfg.video else None,
    )


#: what may differ between two runs that share their generations before the change: what
#: the change is, and what is not a result (videos, package versions)
AFTER_THE_CHANGE = {"experiment_config": {"case", "new_goal", "new_orbit", "video"},
                    "arm_after": None, "model_after": None, "versions": None}


def differs_before_change(a: dict, b: dict, *, speed_only: tuple[str, ...] = ()) -> list[str]:
    """The entries of two runs' ``config.json`` that differ, but for what the change is and
    the ``speed_only`` settings (``"section.field"``; empty: the same seed, schedule and
    configuration; ``generations_after`` counts too, though it changes nothing before the
    change: the two runs are then one experiment's)."""
    out = []
    for key in sorted(set(a) | set(b)):
        ignore = AFTER_THE_CHANGE.get(key, set())
        if ignore is None:
            continue
        ignore = set(ignore) | {p.partition(".")[2] for p in speed_only
                                if p.partition(".")[0] == key}
        va, vb = a.get(key), b.get(key)
        if isinstance(va, dict) and isinstance(vb, dict):
            out += [f"{key}.{k}" for k in sorted(set(va) | set(vb))
                    if k not in ignore and va.get(k) != vb.get(k)]
        elif va != vb:
            out.append(key)
    return out


def adopt_before_change(run: Run, cfg: ArmExperimentConfig, source: Path) -> None:
    """Start ``run`` at the change from the run in ``source`` (``--from``)."""
    from qdsega.io import read_json

    try:
        theirs = read_json(source / "config.json")
    except Exception as err:
        raise ValueError(f"--from {source}: no readable config.json there ({err})") from None
    ours = json.loads(json.dumps(run.record))  # as config.json holds it
    # a setting added since reads, in a run without it, as the value every run then had
    ours, theirs = (with_added(r, run.added_later) for r in (ours, theirs))
    differ = differs_before_change(ours, theirs, speed_only=run.speed_only)
    if differ:
        raise ValueError(f"--from {source} is not this run before the change: "
                         f"{', '.join(differ[:4])} differ")
    # the videos of the recorded generations are a hook's (``_video_hook``): copied too
    run.adopt(source, cfg.generations_before,
              also=(lambda g: [f"videos/gen{g:03d}.mp4"]) if cfg.video else None)


def _video_hook(out: Path):
    """Renders the greedy episode of a recorded generation into ``videos/genNNN.mp4``."""

    def render(generation: int, task, subset, q) -> None:
        from qdsega.sim.render import OffscreenRenderer, write_video
        from qdsega.tasks.arm.replay import episode_frames

        chosen, data, _ = task.chosen_episode(subset, q)
        renderer = OffscreenRenderer(task.backend.model)
        try:
            frames = episode_frames(task.backend, data, chosen, renderer, fps=30.0)
        finally:
            renderer.close()
        write_video(out / "videos" / f"gen{generation:03d}.mp4", frames, fps=30.0)

    return render


def make_figures(out: Path, cfg: ArmExperimentConfig) -> list[Path]:
    from qdsega import plots

    figures = out / "figures"
    figures.mkdir(exist_ok=True)
    rows = plots.load_metrics(out)
    paths = [plots.plot_gain({f"seed {cfg.seed}": rows}, change_after=cfg.generations_before,
                             path=figures / "gain.png",
                             title=f"Arm, {cfg.case} change: gain per generation (Fig. 11)")]
    records = [out / "episodes" / f"gen{g:03d}.json"
               for g in (cfg.generations_before, cfg.n_generations)]
    paths.append(plots.plot_arm_behaviour([r for r in records if r.exists()],
                                          figures / "behaviour.png"))
    return paths


def parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="python -m experiments.arm_environment_change",
                      description=__doc__.split("\n\n")[0])
    p.add_argument("--case", choices=("goal", "orbit"), required=True,
                   help="which change happens after --generations-before")
    p.add_argument("--backend", choices=("minimal", "physics"), default="physics",
                   help="physics = the MJCF arm in MuJoCo with position servos (default); "
                        "minimal = the kinematic arm with ideal stepping motors")
    p.add_argument("--seed", type=seed_int, default=0, help="0 to 2^63-1 (default 0)")
    p.add_argument("--out", type=out_dir, required=True, help="run directory (must be new, "
                   "or an unfinished run with --resume)")
    add_schedule_arguments(p, ArmExperimentConfig(case="goal"),
                           preset_trials=PRESETS[DEFAULT_PRESET].qdsega.trials_per_generation,
                           minimal_models=MINIMAL_MODELS, minimal_default="stepper")
    p.add_argument("--new-goal", type=float_tuple(2, "--new-goal"), metavar="X,Y",
                   help=f"goal after the change, --case goal only (default {DEFAULT_NEW_GOAL})")
    p.add_argument("--new-orbit", type=float_tuple(3, "--new-orbit"), metavar="CX,CY,R",
                   help="obstacle orbit after the change, --case orbit only (default "
                        f"{DEFAULT_NEW_ORBIT})")
    p.add_argument("--preset", choices=tuple(PRESETS), default=DEFAULT_PRESET,
                   help=f"choices the paper leaves open (default {DEFAULT_PRESET}): " +
                   "; ".join(f"{k}: {v.summary}" for k, v in PRESETS.items()))
    add_override_argument(p)
    p.add_argument("--servo-profile", choices=("ramp", "tracking"), default="ramp",
                   help="physics: what the servos are told along a move: ramp = the stepping "
                        "motors' angle (they lag <= 3.3 deg, arrive <= 0.17 s late; default), "
                        "tracking = with feedforward (<= 0.5 deg, <= 0.005 s)")
    p.add_argument("--shadow", action="store_true",
                   help="physics: run each generation's trials also on the minimal model, "
                        "from the same Q-table, subset and random numbers (metrics' shadow_* "
                        "columns; the run is unchanged): do the backends' transitions make "
                        "the learning differ where it goes?")
    p.add_argument("--resume", action="store_true", help="continue an unfinished run in --out")
    p.add_argument("--from", dest="start_from", type=Path, metavar="DIR",
                   help="take the generations before the change from the run in DIR (e.g. "
                        "the other --case, same seed and configuration until the change: "
                        "they are the same generations) and run only those after it")
    p.add_argument("--video", action="store_true", help="render the greedy episodes of the "
                   "generation before the change and of the last to videos/ (physics only)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    return p


def config_from_args(args: argparse.Namespace) -> ArmExperimentConfig:
    """The run's configuration; raises ValueError on a change the case does not make."""
    other = {"goal": ("--new-orbit", args.new_orbit), "orbit": ("--new-goal", args.new_goal)}
    flag, value = other[args.case]
    if value is not None:
        raise ValueError(f"{flag} changes the {flag[6:]}, which --case {args.case} keeps: "
                         f"use --case {flag[6:]}, or drop {flag}")
    preset, speed = apply_overrides_apart_speed(PRESETS, args.preset, args.override,
                                                SPEED_ONLY_PHYSICS)
    return ArmExperimentConfig(
        case=args.case, seed=args.seed, backend=args.backend,
        generations_before=args.generations_before, generations_after=args.generations_after,
        trials=args.trials, new_goal=args.new_goal or DEFAULT_NEW_GOAL,
        new_orbit=args.new_orbit or DEFAULT_NEW_ORBIT,
        preset=preset, minimal_model=args.minimal_model, servo_profile=args.servo_profile,
        shadow=args.shadow, video=args.video, speed_overrides=speed)


def main(argv: list[str] | None = None, *, stop_after: int | None = None) -> int:
    args = parser().parse_args(argv)
    prog = parser().prog
    try:
        cfg = config_from_args(args)
        run = build_run(cfg, args.out)
        if args.start_from is not None:
            if args.resume:
                raise ValueError("--from starts a new run; --resume continues one: not both")
            adopt_before_change(run, cfg, args.start_from)
        run.check(resume=args.resume or args.start_from is not None)
    except ValueError as err:  # RunDirError included
        fail(str(err), prog=prog)
    if not args.quiet:
        sections = {"qdsega": run.qdsega, "ga": run.ga, "arm": run.task_for(1).config}
        if cfg.backend == "physics":
            sections["physics"] = run.task_for(1).backend.config
        print_configuration(f"arm experiment, case {cfg.case}, preset {cfg.preset}, seed "
                            f"{cfg.seed}, minimal model {cfg.minimal_model}, out {args.out}",
                            {**PRESETS[cfg.preset].reasons,
                             **MINIMAL_MODELS[cfg.minimal_model].reasons("arm")}, sections)

    def format_row(row: dict) -> str:
        return (f"gain {float(row['gain']):+.3f}, actions {row['n_actions']}, success "
                f"{float(row['success_rate']):.2f}")

    b = cfg.generations_before
    try:
        resume = args.resume or args.start_from is not None
        return run_and_report(run, resume=resume, stop_after=stop_after, quiet=args.quiet,
                              make_figures=lambda: make_figures(args.out, cfg),
                              report_at={b, b + 1, b + 2, b + 5, cfg.n_generations},
                              format_row=format_row)
    except RunDirError as err:  # e.g. another process took the directory meanwhile
        fail(str(err), prog=prog)


if __name__ == "__main__":
    sys.exit(main())
