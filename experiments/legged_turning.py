"""Why a learned gait turns (issue 12): the learned gait beside what its action set allows.

    python -m experiments.legged_turning --runs runs/phys/seed2 runs/phys/seed3
    python -m experiments.legged_turning --runs DIR ... --generation 100 --out turning.csv

For one recorded generation of each physics run (``episodes/genNNN.policy.npz``; 200 by
default), every (state, action) step of its closed subset is simulated in MuJoCo, and three
trials from the initial stance are found on those cached steps and then run once more as
one continuous simulation (``qdsega.tasks.legged.physics_ceiling``): the optimal policy of
reward (17) were the heading known exactly (``optimal17``), the trial that walks farthest
at any heading (``ceiling``), and the farthest whose heading ends within 10 deg on the
programme's lattice (``straight``). Each is given as its continuous distance a step over
the body's reference (the run's own) and its heading after the trial, its cached ratio and
the steps it walks on cached steps before one ends it (the two farthest walk them all),
beside the learned greedy gait's (the run's ``metrics.csv``). Reading: if ``straight``
walks as far as the learned gait, the actions allow straight walking at no cost; if
``optimal17`` turns too, the reward does not ask for it; if it does not, the learner
misses it.

``--relearn K`` adds what the learner itself makes of the same actions under the reward
of ``--lateral-weight`` / ``--turn-weight``: K generations' trials of Q-learning (the run's
alpha, gamma, temperature and trial length, its four heading states) on the generation's
closed subset, from its recorded Q-table, the random numbers from ``--seed``; its greedy
gait is run continuously (``relearned_*``). Under the run's own reward it stays near the
learned gait; where ``optimal17`` walks straight under a variant and ``relearned`` does
not, the heading states hide what the reward asks for. ``--heading-angles A,B,...``
relearns with other (centred) heading states instead, each new state's row of the table
copied from the old state its centre lies in; ``--fresh`` starts from a new table (the
run's ``q_init`` everywhere) instead of the recorded one, and ``--temperature T`` explores
with another Boltzmann temperature than the run's. Prints a Markdown table; ``--out
FILE`` also writes it as CSV.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from experiments.legged_physics_table import markdown
from qdsega.cli import OneLineParser, bounded_int, fail, seed_int
from qdsega.config import QDSEGAConfig, from_record
from qdsega.io import read_csv, read_json, write_csv
from qdsega.layered import Outcome
from qdsega.policy import load_policy
from qdsega.qlearning import run_trials
from qdsega.rundir import EPISODES
from qdsega.tasks.legged import physics_ceiling
from qdsega.tasks.legged.config import LeggedConfig, LeggedPhysicsConfig
from qdsega.tasks.legged.physics import LeggedPhysics
from qdsega.tasks.legged.reference import continuous_run
from qdsega.tasks.legged.task import LeggedTask, legged_params, wrapped_deg

PROG = "python -m experiments.legged_turning"
STRAIGHT_DEG = 10.0  # issue 12: |heading| <= 10 deg after the trial


def parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", type=Path, nargs="+", required=True, metavar="DIR",
                   help="run directories of experiments.legged_leg_failure --backend physics")
    p.add_argument("--generation", type=int, default=200,
                   help="a recorded generation (episodes/genNNN.policy.npz; default 200)")
    p.add_argument("--lateral-weight", type=float, default=None, metavar="W",
                   help="the optimum of (17) with this weight of its lateral term instead of "
                        "the run's (a variant of the reward; the learned gait stays the run's)")
    p.add_argument("--turn-weight", type=float, default=None, metavar="W",
                   help="the same with this weight of a turn term, - W |turn| [rad] a step "
                        "(a variant; the run's own by default, 0 in the paper)")
    # K <= 1000: 1000 generations of 10000 trials are hours even on cached steps
    p.add_argument("--relearn", type=bounded_int(0, 1000), default=0, metavar="K",
                   help="also relearn K generations' trials on the actions under that reward "
                        "(module docstring; default 0: not)")
    p.add_argument("--seed", type=seed_int, default=0,
                   help="the relearning's random numbers")
    p.add_argument("--temperature", type=float, default=None, metavar="T",
                   help="relearn with this Boltzmann temperature (default: the run's)")
    p.add_argument("--fresh", action="store_true",
                   help="relearn from a new table (the run's q_init) instead of the recorded")
    p.add_argument("--heading-angles", type=_angles, default=None, metavar="A,B,...",
                   help="relearn with centred heading states on these angles [deg] "
                        "(default: the run's)")
    p.add_argument("--out", type=Path, default=None, metavar="FILE", help="also write a CSV")
    p.add_argument("--quiet", action="store_true", help="print nothing but the table")
    return p


def _angles(text: str) -> tuple[float, ...]:
    """An argparse type: comma-separated increasing angles [deg], at least two."""
    try:
        angles = tuple(float(a) for a in text.split(","))
        LeggedConfig(heading_bins_deg=angles, heading_states="centred")
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected at least two increasing angles [deg], e.g. -45,-15,15,45; got {text!r}"
        ) from None
    return angles


def state_centres(config: LeggedConfig) -> np.ndarray:
    """``(n_exterior,)`` a bearing [rad] inside each heading state of ``config``: the angle a
    centred state is centred on; the middle of an ``outside`` state, and straight behind for
    the one beyond both ends."""
    angles = np.radians(config.heading_bins_deg)
    if config.heading_states == "centred":
        return angles
    return np.append(0.5 * (angles[:-1] + angles[1:]), np.pi)


def heading_state_of(config: LeggedConfig, bearings: np.ndarray) -> np.ndarray:
    """The heading state of each light bearing [rad] under ``config``, by the rule of
    ``task.observe_bearing`` (a bearing on a boundary belongs to the state above it)."""
    bins = legged_params(config).heading_bins
    bearings = np.asarray(bearings, dtype=float)
    if config.heading_states == "centred":
        return np.searchsorted(bins, bearings, side="right")
    inside = (bearings >= bins[0]) & (bearings < bins[-1])
    return np.where(inside, np.searchsorted(bins, bearings, side="right") - 1, len(bins) - 1)


def carry_heading_states(q: np.ndarray, old: LeggedConfig, new: LeggedConfig) -> np.ndarray:
    """``q`` ``(n_states, old.n_exterior, n_actions)`` as a table over ``new``'s heading
    states: each new state's rows are the old state its centre lies in."""
    return np.ascontiguousarray(q[:, heading_state_of(old, state_centres(new)), :])


def run_row(run: Path, generation: int, *, lateral_weight: float | None = None,
            turn_weight: float | None = None, relearn: int = 0, seed: int = 0,
            heading_angles: tuple[float, ...] | None = None, fresh: bool = False,
            temperature: float | None = None) -> dict[str, Any]:
    """The table's row of one run (module docstring); ``lateral_weight`` and ``turn_weight``
    replace the run's in the optimum of (17) and in ``relearn`` generations' Q-learning
    (0: none) with random numbers from ``seed``, on centred heading states on
    ``heading_angles`` where given (``carry_heading_states``), from a new table where
    ``fresh``, at ``temperature`` where given. Raises ValueError on a run
    that is not a legged physics run or has no policy of that generation."""
    try:
        config = read_json(run / "config.json")
        metrics = {int(r["generation"]): r for r in read_csv(run / "metrics.csv")}
    except (OSError, ValueError) as err:
        raise ValueError(f"{run}: not a run directory ({err})") from None
    exp = config.get("experiment_config", {})
    if config.get("experiment") != "legged_leg_failure" or exp.get("backend") != "physics":
        raise ValueError(f"{run}: not a legged_leg_failure run on physics")
    policy = run / EPISODES / f"gen{generation:03d}.policy.npz"
    if not policy.exists() or generation not in metrics:
        raise ValueError(f"{run}: generation {generation} was not recorded")
    legged = from_record(LeggedConfig, config["legged"])
    physics_config = from_record(LeggedPhysicsConfig, config["physics"], known_only=True)
    broken = tuple(exp["broken_legs"]) if generation > exp["generations_before"] else ()
    n = int(config["qdsega"]["max_steps_per_trial"])
    physics = LeggedPhysics(legged, broken, physics_config, evaluation_steps=n)
    subset, q = load_policy(policy)
    row = metrics[generation]
    reference = float(row["optimal_distance_per_step"])
    steps = physics_ceiling.step_table(physics, subset)
    weight = legged.lateral_weight if lateral_weight is None else lateral_weight
    turn = legged.turn_weight if turn_weight is None else turn_weight

    def measured(trial: dict[str, Any] | None) -> tuple[float, float, float, float]:
        """Continuous ratio and heading, the cached ratio and the steps walked on cached
        steps, of a found trial (NaN where none exists)."""
        if trial is None:
            return float("nan"), float("nan"), float("nan"), float("nan")
        path = [int(subset.next_state[a]) for a in trial["actions"]]
        end = continuous_run(physics, subset.states[path] + 1)["poses"][-1]
        return (float(end[0]) / n / reference, wrapped_deg(float(end[2])),
                trial["x"] / n / reference, trial["walked"])

    trials = {
        "optimal17": physics_ceiling.optimal_policy_trial(
            steps, subset, n, gamma=float(config["qdsega"]["gamma"]),
            reward_scale=legged.reward_scale, lateral_weight=weight, turn_weight=turn,
            heading_weight=legged.heading_weight),
        "ceiling": physics_ceiling.best_trial(steps, subset, n),
        "straight": physics_ceiling.best_trial(steps, subset, n, final_heading_deg=STRAIGHT_DEG),
    }
    out: dict[str, Any] = {
        "run": str(run), "preset": config["preset"]["name"], "seed": config["seed"],
        "generation": generation, "broken_legs": ",".join(map(str, broken)) or "none",
        "n_states": subset.n_states, "n_actions": subset.n_actions,
        "reference_m": round(reference, 5),
        "learned_ratio": round(float(row["distance_per_step"]) / reference, 3),
        "learned_heading_deg": round(float(row["heading_deg"]), 1),
        "optimal17_lateral_weight": weight, "optimal17_turn_weight": turn,
        "optimal17_heading_weight": legged.heading_weight,
    }
    if relearn:
        variant = dataclasses.replace(legged, lateral_weight=weight, turn_weight=turn)
        if heading_angles is not None:
            variant = dataclasses.replace(variant, heading_bins_deg=heading_angles,
                                          heading_states="centred")
            q = carry_heading_states(q, legged, variant)
        qd = from_record(QDSEGAConfig, config["qdsega"])
        if temperature is not None:
            qd = dataclasses.replace(qd, temperature=temperature)
        if fresh:
            q = np.full((subset.n_states, variant.n_exterior, subset.n_actions), qd.q_init)
        trials["relearned"] = relearned_actions(
            LeggedTask(variant, broken, physics, evaluation_steps=n), subset, q, qd, relearn,
            np.random.default_rng(seed))
        out["relearned_generations"] = relearn
        out["relearned_from"] = "new table" if fresh else "recorded table"
        out["relearned_temperature"] = qd.temperature
        out["relearned_heading_angles"] = ",".join(f"{a:g}" for a in variant.heading_bins_deg)
    for name, trial in trials.items():
        ratio, heading, cached, walked = measured(trial)
        out[f"{name}_ratio"] = round(ratio, 3)
        out[f"{name}_heading_deg"] = round(heading, 1)
        out[f"{name}_cached_ratio"] = round(cached, 3)
        out[f"{name}_cached_steps"] = walked
    return out


def relearned_actions(task: LeggedTask, subset: Any, q: np.ndarray, qd: QDSEGAConfig,
                      generations: int, rng: np.random.Generator) -> dict[str, Any]:
    """The greedy trial's actions, x and steps walked (a step that ends it: where) on the
    cached steps after ``generations`` x ``qd.trials_per_generation`` Q-learning trials of
    ``task`` (its reward and heading states) on ``subset``, from a copy of ``q``."""
    q = np.array(q, dtype=np.float64, copy=True)
    for _ in range(generations):
        run_trials(task.kernels(), task.data(subset), q, subset.next_state, initial=0,
                   n_trials=qd.trials_per_generation, max_steps=qd.max_steps_per_trial,
                   alpha=qd.alpha, gamma=qd.gamma, temperature=qd.temperature,
                   env_size=task.env_size, rng=rng, provide=task.provide, guess=task.guess,
                   look_ahead=task.look_ahead)
    episode = task.greedy(subset, q)
    walked = len(episode.actions) - int(episode.outcome in (Outcome.PENALTY,
                                                            Outcome.LOWER_AGENT_PENALTY))
    return {"actions": [int(a) for a in episode.actions], "x": float(episode.env[-1, 0]),
            "walked": walked}


def check_options(args: argparse.Namespace) -> None:
    """Refuses (ValueError) weights and temperatures that are not numbers the reward and the
    learning take, and relearning options without ``--relearn``."""
    for flag, value in (("--lateral-weight", args.lateral_weight),
                        ("--turn-weight", args.turn_weight)):
        if value is not None and not (math.isfinite(value) and value >= 0.0):
            raise ValueError(f"{flag} must be a finite number >= 0, got {value}")
    if args.temperature is not None and not (math.isfinite(args.temperature)
                                             and args.temperature > 0.0):
        raise ValueError(f"--temperature must be a finite number > 0, got {args.temperature}")
    if not args.relearn:
        given = [flag for flag, on in (("--fresh", args.fresh),
                                       ("--temperature", args.temperature is not None),
                                       ("--heading-angles", args.heading_angles is not None),
                                       ("--seed", args.seed != 0)) if on]
        if given:
            raise ValueError(f"{given[0]} sets the relearning: it needs --relearn K")


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        check_options(args)
    except ValueError as err:
        fail(str(err), PROG)
    if args.out is not None and not args.out.parent.is_dir():
        fail(f"--out {args.out}: no such directory {args.out.parent}", PROG)
    rows = []
    for i, run in enumerate(args.runs, start=1):
        start = time.perf_counter()
        try:
            rows.append(run_row(run, args.generation, lateral_weight=args.lateral_weight,
                                turn_weight=args.turn_weight, relearn=args.relearn,
                                seed=args.seed, heading_angles=args.heading_angles,
                                fresh=args.fresh, temperature=args.temperature))
        except ValueError as err:
            fail(str(err), PROG)
        if not args.quiet:
            print(f"[{i}/{len(args.runs)}] {run}: {time.perf_counter() - start:.0f} s",
                  file=sys.stderr, flush=True)
    print(markdown(rows, cell=str))  # the rows are rounded already
    if args.out is not None:
        write_csv(args.out, rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
