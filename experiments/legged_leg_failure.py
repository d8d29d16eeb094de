"""The 12-legged robot walking on after legs break (paper 3.2, Figs. 12-15).

``--generations-before`` generations with the intact robot, then the legs of
``--broken-legs`` break (they no longer move nor hold the body), then
``--generations-after`` more. After each generation a greedy trial (argmax Q, fixed length,
from the initial pose) measures the distance walked per step.

    python -m experiments.legged_leg_failure --seed 0 --out runs/legged-0
"""

from __future__ import annotations

import argparse
import dataclasses
import re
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
    out_dir,
    print_configuration,
    run_and_report,
    run_record,
    seed_int,
    speed_only_paths,
    speed_settings,
)
from qdsega.config import pick_minimal_model
from qdsega.rundir import RunDirError
from qdsega.runner import Run
from qdsega.tasks.legged.config import ADDED_LATER, SPEED_ONLY_PHYSICS, parse_legs
from qdsega.tasks.legged.presets import DEFAULT_PRESET, MINIMAL_MODELS, PRESETS
from qdsega.tasks.legged.stance import check_can_stand
from qdsega.tasks.legged.task import LeggedTask

DEFAULT_BROKEN_LEGS = (1, 3)  # paper: legs 1 and 3 (both on the left)


@dataclass(frozen=True)
class LeggedExperimentConfig:
    """One run of the leg-failure experiment (the CLI's arguments)."""

    seed: int = 0
    backend: Literal["minimal", "physics"] = "minimal"
    generations_before: int = 100  # paper: 100 reproductions with the normal robot
    generations_after: int = 100  # paper: another 100 after the failure
    trials: int | None = None  # None: the preset's (paper: 10000 per learning dynamics)
    broken_legs: tuple[int, ...] = DEFAULT_BROKEN_LEGS
    preset: str = DEFAULT_PRESET
    minimal_model: str = "svinin"  # the minimal backend's constants (MINIMAL_MODELS)
    video: bool = False  # render the greedy gaits before the failure and at the end
    #: ``physics.FIELD=VALUE`` overrides of settings that change only how fast a run goes
    #: (``SPEED_ONLY_PHYSICS``): applied to the preset's physics section without naming a
    #: variant, so that a run resumes under other values of them or none (they are left out
    #: of the run's digest, with those fields themselves)
    speed_overrides: tuple[str, ...] = ()

    @property
    def n_generations(self) -> int:
        return self.generations_before + self.generations_after

    def recorded_generations(self) -> set[int]:
        """Fig. 14's generations 10, 50, 100, 101, 150, 200 on this schedule."""
        b, n = self.generations_before, self.n_generations
        marks = {10, 50, b, b + 1, b + self.generations_after // 2, n}
        return {g for g in marks if 1 <= g <= n}


def build_run(cfg: LeggedExperimentConfig, out: Path) -> Run:
    if cfg.preset not in PRESETS:
        raise ValueError(f"unknown preset {cfg.preset!r}; known: {', '.join(PRESETS)}")
    preset = PRESETS[cfg.preset]
    qd = preset.qdsega if cfg.trials is None else dataclasses.replace(
        preset.qdsega, trials_per_generation=cfg.trials)
    if cfg.video and cfg.backend != "physics":
        raise ValueError("--video renders the MuJoCo model: it needs --backend physics")
    minimal_model = pick_minimal_model(MINIMAL_MODELS, cfg.minimal_model, backend=cfg.backend)
    legged = minimal_model.apply(preset.legged)
    check_can_stand(legged, cfg.broken_legs)  # a side without a leg, or no standing stance
    check_physics_section(preset, cfg.backend, cfg.speed_overrides)
    physics = None
    if cfg.backend == "physics":
        physics = dataclasses.replace(
            preset.physics, **speed_settings(cfg.speed_overrides, preset, SPEED_ONLY_PHYSICS))

        def make(legs):
            return LeggedTask.physics(legged, legs, physics,
                                      evaluation_steps=qd.max_steps_per_trial)
    else:
        def make(legs):
            return LeggedTask.minimal(legged, legs,
                                      evaluation_steps=qd.max_steps_per_trial)
    intact, broken = make(()), make(cfg.broken_legs)
    record = run_record(
        "legged_leg_failure", cfg, preset, qd, cfg.seed, legged=legged, physics=physics,
        minimal_model=minimal_model.describe(),
        optimal_distance_per_step={"intact": intact.optimal_distance_per_step(),
                                   "broken": broken.optimal_distance_per_step()},
        reference={"intact": intact.describe(), "broken": broken.describe()})
    return Run.with_change(
        before=intact, after=broken, generations_before=cfg.generations_before,
        n_generations=cfg.n_generations, out=out, record=record, qdsega=qd, ga=preset.ga,
        seed=cfg.seed, record_at=cfg.recorded_generations(),
        label=f"legged seed {cfg.seed} ({cfg.backend})",
        speed_only=speed_only_paths(SPEED_ONLY_PHYSICS), added_later=dict(ADDED_LATER),
        on_record=_video_hook(out, {cfg.generations_before, cfg.n_generations})
        if cfg.video else None,
    )


def _video_hook(out: Path, generations: set[int]):
    """Renders the greedy gait of the given generations into ``videos/genNNN.mp4``.

    The gait is run as one continuous MuJoCo simulation (not from cached steps), from the
    tracking camera; broken legs are drawn red.
    """

    def render(generation: int, task, subset, q) -> None:
        if generation not in generations:
            return
        from qdsega.sim.render import OffscreenRenderer, write_video
        from qdsega.tasks.legged.reference import episode_frames

        episode = task.greedy(subset, q)
        path = [int(subset.next_state[a]) for a in episode.actions]
        renderer = OffscreenRenderer(task.backend.model, camera="track")
        try:
            frames, fps = episode_frames(task.backend, subset.states[path] + 1, renderer,
                                         fps=25.0)
        finally:
            renderer.close()
        write_video(out / "videos" / f"gen{generation:03d}.mp4", frames, fps=fps)

    return render


def make_figures(out: Path, cfg: LeggedExperimentConfig) -> list[Path]:
    from qdsega import plots

    figures = out / "figures"
    figures.mkdir(exist_ok=True)
    rows = plots.load_metrics(out)
    records = sorted((out / "episodes").glob("gen*.json"))
    patterns = [out / "episodes" / f"gen{g:03d}.json"
                for g in (cfg.generations_before, cfg.n_generations)]
    return [
        plots.plot_distance({f"seed {cfg.seed}": rows}, change_after=cfg.generations_before,
                            path=figures / "distance.png"),
        plots.plot_tracks(records, figures / "tracks.png"),
        plots.plot_leg_patterns([p for p in patterns if p.exists()], figures / "pattern.png"),
    ]


def broken_legs_arg(text: str) -> tuple[int, ...]:
    """An argparse type: distinct legs 1-12, comma-separated, in the digits 0-9."""
    if not text.strip():
        raise argparse.ArgumentTypeError("names no leg: give the legs that break, 1-12, e.g. "
                                         "1,3")
    if not re.fullmatch(r"[0-9, ]+", text):
        raise argparse.ArgumentTypeError(f"legs are comma-separated numbers 1-12 in the "
                                         f"digits 0-9, got {text!r}")
    try:
        return parse_legs(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="python -m experiments.legged_leg_failure",
                      description=__doc__.split("\n\n")[0])
    p.add_argument("--backend", choices=("minimal", "physics"), default="minimal",
                   help="minimal = Svinin's minimal model (default); physics = MuJoCo "
                        "(models/legged12)")
    p.add_argument("--seed", type=seed_int, default=0, help="0 to 2^63-1 (default 0)")
    p.add_argument("--out", type=out_dir, required=True, help="run directory (must be new, "
                   "or an unfinished run with --resume)")
    add_schedule_arguments(p, LeggedExperimentConfig(),
                           preset_trials=PRESETS[DEFAULT_PRESET].qdsega.trials_per_generation,
                           minimal_models=MINIMAL_MODELS, minimal_default="svinin")
    p.add_argument("--broken-legs", type=broken_legs_arg,
                   default=",".join(map(str, DEFAULT_BROKEN_LEGS)), metavar="LEGS",
                   help="legs that break, comma-separated, 1-12: odd left, even right, front "
                        "to back (default 1,3); the rest must be able to stand")
    p.add_argument("--preset", choices=tuple(PRESETS), default=DEFAULT_PRESET,
                   help=f"choices the paper leaves open (default {DEFAULT_PRESET}): " +
                   "; ".join(f"{k}: {v.summary}" for k, v in PRESETS.items()))
    p.add_argument("--video", action="store_true", help="render the greedy gaits of the "
                   "generation before the failure and of the last to videos/ (physics only)")
    add_override_argument(p)
    p.add_argument("--resume", action="store_true", help="continue an unfinished run in --out")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    return p


def config_from_args(args: argparse.Namespace) -> LeggedExperimentConfig:
    """The run's configuration: overrides of speed-only physics settings apart, the others
    naming a variant of the preset; raises ValueError on a bad override."""
    preset, speed = apply_overrides_apart_speed(PRESETS, args.preset, args.override,
                                                SPEED_ONLY_PHYSICS)
    return LeggedExperimentConfig(
        seed=args.seed, backend=args.backend, generations_before=args.generations_before,
        generations_after=args.generations_after, trials=args.trials,
        broken_legs=args.broken_legs, preset=preset,
        minimal_model=args.minimal_model, video=args.video, speed_overrides=speed)


def main(argv: list[str] | None = None, *, stop_after: int | None = None) -> int:
    args = parser().parse_args(argv)
    prog = parser().prog
    legs = args.broken_legs
    try:
        cfg = config_from_args(args)
        run = build_run(cfg, args.out)
        run.check(resume=args.resume)
    except ValueError as err:  # RunDirError included
        fail(str(err), prog=prog)
    if not args.quiet:
        preset = PRESETS[cfg.preset]
        print_configuration(
            f"legged experiment, broken legs {list(legs)}, preset {cfg.preset}, seed "
            f"{cfg.seed}, minimal model {cfg.minimal_model}, out {args.out}",
            {**preset.reasons, **MINIMAL_MODELS[cfg.minimal_model].reasons("legged")},
            {"qdsega": run.qdsega, "ga": run.ga, "legged": run.task_for(1).config,
             **({"physics": run.task_for(1).backend.config} if cfg.backend == "physics"
                else {})})

    def format_row(row: dict) -> str:
        ratio = float(row["distance_per_step"]) / float(row["optimal_distance_per_step"])
        return (f"distance/optimum {ratio:.2f}, lateral/step "
                f"{float(row['lateral_per_step']):+.4f}, tumble rate "
                f"{float(row['tumble_rate']):.3f}, actions {row['n_actions']}")

    b = cfg.generations_before
    try:
        return run_and_report(run, resume=args.resume, stop_after=stop_after, quiet=args.quiet,
                              make_figures=lambda: make_figures(args.out, cfg),
                              report_at={b, b + 1, cfg.n_generations}, format_row=format_row)
    except RunDirError as err:  # e.g. another process took the directory meanwhile
        fail(str(err), prog=prog)


if __name__ == "__main__":
    sys.exit(main())
