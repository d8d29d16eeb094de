"""Configuration of the 10-link arm task (paper 3.1): the paper's numbers and our choices."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Literal

from qdsega.config import GAConfig, MinimalModel, QDSEGAConfig, choice


@dataclass(frozen=True)
class ArmConfig:
    """The arm, its stepping motors, the obstacle, the goal, rewards (paper 3.1.1-3.1.3)."""

    n_links: int = choice(10, "paper: 10-link manipulator", paper=True)
    link_length: float = choice(0.15, "paper: total length 1.5 over 10 links [m]", paper=True)
    link_radius: float = choice(
        0.01, "half-thickness of a link [m]: the MJCF capsule's radius, so both backends "
        "share one contact geometry")
    gene_symbols: int = choice(9, "paper: 9 characters per gene", paper=True)
    gene_min_deg: float = choice(-40.0, "paper: -40..40 deg", paper=True)
    gene_step_deg: float = choice(10.0, "paper: every 10 deg", paper=True)
    joint_speed_deg_s: float = choice(
        60.0, "common constant angular velocity of the stepping motors [deg/s] (prototype: "
        "30-120 matter little)")
    obstacle_radius: float = choice(0.1, "paper: obstacle radius 0.1", paper=True)
    orbit_center: tuple[float, float] = choice((0.5, 0.5), "paper: orbit centre", paper=True)
    orbit_radius: float = choice(0.3, "paper: orbit radius 0.3", paper=True)
    obstacle_period_s: float = choice(
        6.0, "time of one orbit [s]; kept when the orbit changes (constant angular speed); "
        "one step of the arm (<= 1.33 s) then moves the obstacle <= 80 deg")
    obstacle_direction: int = choice(1, "+1 counter-clockwise, -1 clockwise")
    goal_center: tuple[float, float] = choice((0.5, 0.5), "paper: goal centre", paper=True)
    goal_radius: float = choice(0.1, "paper: goal radius 0.1", paper=True)
    n_exterior: int = choice(
        20, "paper: 20 parts; taken as equal angular sectors of the orbit, sector 0 "
        "starting at +x, by the obstacle's phase when a step ends", paper=True)
    goal_reward: float = choice(100.0, "paper: +100 at the goal", paper=True)
    collision_penalty: float = choice(-50.0, "paper: -50 on touching", paper=True)
    lower_agent_penalty: float = choice(
        -50.0, "penalty when a lower agent cannot realise its desired angle (the paper "
        "gives none; the same as touching)")
    settle_time_s: float = choice(
        0.0, "time the arm rests at its target after the motors arrive, before the step ends "
        "(the obstacle moves on): 0, the paper's stepping motors stop there; the calibrated "
        "minimal model sets the servos' settling (experiments.compare_models)")
    joint_limit_deg: float = choice(
        40.0, "range of each joint [deg] a lower agent can realise; the gene range, so the "
        "ideal motors never fail")
    goal_test: Literal["end", "motion"] = choice(
        "end", "'end' = the tip is tested where the step ends (the motors stop there); "
        "'motion' = along the whole motion")
    touch_tolerance: float = choice(
        1e-6, "clearance [m] at or below which the obstacle counts as touching: ends the "
        "conservative advancement of the continuous collision test")

    def __post_init__(self) -> None:
        if self.n_links < 2 or self.link_length <= 0 or self.link_radius < 0:
            raise ValueError("the arm needs >= 2 links of positive length")
        if self.joint_speed_deg_s <= 0 or self.obstacle_period_s <= 0:
            raise ValueError("joint speed and obstacle period must be > 0")
        if not 0.0 <= self.settle_time_s <= 10.0:
            raise ValueError(f"settle_time_s must be in [0, 10] s, got {self.settle_time_s}")
        if self.obstacle_direction not in (-1, 1):
            raise ValueError(f"obstacle_direction must be +1 or -1, got {self.obstacle_direction}")
        if self.orbit_radius <= 0 or self.obstacle_radius <= 0 or self.goal_radius <= 0:
            raise ValueError("orbit, obstacle and goal radii must be > 0")
        if self.goal_test not in ("end", "motion"):
            raise ValueError(f"goal_test must be 'end' or 'motion', got {self.goal_test!r}")

    @property
    def arm_length(self) -> float:
        return self.n_links * self.link_length

    @property
    def joint_speed(self) -> float:
        """[rad/s]"""
        return math.radians(self.joint_speed_deg_s)

    @property
    def obstacle_speed(self) -> float:
        """Signed angular speed of the obstacle on its orbit [rad/s]."""
        return self.obstacle_direction * 2.0 * math.pi / self.obstacle_period_s


#: the coarsest time step and sample interval a move may be simulated and stored at [s]:
#: the servos are overdamped (damping ratio kv / (2 sqrt(kp I)) = 5.2 at the last joint,
#: I = 0.0104 kg m^2; undamped period 23 ms) and ``implicitfast`` integrates their damping
#: implicitly, so 8 ms stays stable (measured: 3 of 8000 touch verdicts change against 2 ms,
#: README); the contact test interpolates linearly between samples no further apart than
#: 10 ms
MAX_TIMESTEP_S = 0.008
MAX_SAMPLE_INTERVAL_S = 0.010

#: settings of ``ArmPhysicsConfig`` that came after runs were begun, at the value every
#: run before them had (``Run.added_later``: such a run resumes, and a sweep keeps it)
ADDED_LATER: Mapping[str, object] = MappingProxyType({
    "physics.timestep_s": None,  # 2026-12-24: the model's 2 ms
})

#: fields of ``ArmPhysicsConfig`` that change how fast a run goes and nothing it computes
#: (each tested: threads and the check interval leave a move the same, the prefetch and the
#: look-ahead only simulate moves earlier, keep_only_subset drops moves that are simulated
#: again exactly):
#: a run resumes under other values of them (``Run.speed_only``)
SPEED_ONLY_PHYSICS = ("nthread", "check_every_steps", "prefetch", "keep_only_subset",
                      "simulate_ahead", "look_ahead")


@dataclass(frozen=True)
class ArmPhysicsConfig:
    """The lower agents' rule and the transition cache."""

    tolerance_deg: float = choice(0.5, "a joint has arrived within 0.5 deg of its target "
                                  "(the servos overshoot a ramp by <= 0.3 deg, README)")
    velocity_tolerance: float = choice(0.05, "... and turns slower than 0.05 rad/s (at rest)")
    settle_timeout_s: float = choice(
        0.5, "time after the longest ramp for every joint to arrive (measured settling "
        "<= 0.15 s), else the lower agents return the penalty")
    first_settle_s: float = choice(
        0.25, "the first stage of a batch runs this long past its longest ramp: the measured "
        "settling (<= 0.17 s) fits, so the second stage (to the timeout) is rarely needed")
    saturation_fraction: float = choice(0.99, "a servo at >= 99 % of its force range counts "
                                        "as saturated when it fails")
    record_every: int = choice(5, "physics steps (2 ms at the model's step) between stored "
                               "trajectory samples: 10 ms; the contact test interpolates "
                               "between them")
    timestep_s: float | None = choice(
        None, "the time step moves are simulated at [s]; None: the model's 2 ms (models/arm10). "
        "A speed variant: 0.004 with record_every 2 (samples 8 ms apart) simulates a move in "
        "half the physics steps; on 400 random moves against 2 ms its trajectory stays within "
        "0.13 deg, no lower agent's verdict and 1 of 8000 (move, phase) touch verdicts "
        "change (README); measured under the 'ramp' servo profile only")
    nthread: int = choice(2, "threads a batch of moves runs on: the machine's 2 cores")
    keep_only_subset: bool = choice(
        True, "each generation the cache drops the moves not between two states of the "
        "closed subset: memory stays bounded (1.6 GB of moves by generation 50 without); "
        "exact: a dropped move simulated again is the same (tested)")
    check_every_steps: int = choice(
        25, "physics steps (50 ms at 2 ms) between checks of whether a move has arrived; results "
        "do not depend on it (tested)")
    prefetch: int = choice(
        1, "moves simulated when a trial meets a missing one: it and the state's next missing "
        "moves of the commonest actions (measured: 8 simulated 6x more moves, mostly unused)")
    simulate_ahead: bool = choice(
        True, "when the trials stop at a missing move, guess it with the minimal model's move "
        "(timed as the servos move), run a copy of the loop to its next stop and simulate both "
        "moves in one batch on the two threads (qlearning.run_trials): the same results "
        "(tested); a run alone otherwise keeps one core of two busy (80 % of its time is "
        "batches of one move)")
    look_ahead: int = choice(
        12, "with simulate_ahead, how many of the trials' next stops a copy of the loop finds "
        "and guesses, all simulated in one batch (qlearning.run_trials): the goal case's "
        "first 6 generations (selective, seed 0), alternated, took 0.74 of the time at 3 "
        "against 1, 0.92 at 6 against 3, 0.93 at 12 against 6 (README)")
    servo_profile: Literal["ramp", "tracking"] = choice(
        "ramp", "what the servos are told along a move (qdsega.tasks.arm.servo): 'ramp' = the "
        "stepping motor's angle (they lag <= 3.3 deg and arrive <= 0.17 s late); 'tracking' "
        "= a reference that arrives with the stepping motor, with velocity and "
        "inverse-dynamics feedforward (lag <= 0.5 deg, <= 0.005 s late)")
    accel_time_s: float = choice(
        0.014, "tracking: the reference reaches and leaves the motors' speed over this time "
        "[s]; its own lag behind the stepping motor is 60 deg/s x 0.014 s / 2 = 0.42 deg")
    tracking_force_limit: float = choice(
        120.0, "tracking: the servos' force range [N m] (the model's is 40): starting the "
        "straight arm's ten joints at once within 0.014 s takes ~123 N m at the base "
        "(mj_inverse), which sits at the limit for a few ms then")
    feedforward_every_steps: int = choice(
        10, "tracking: the arm's mass matrix and bias forces along the reference are "
        "evaluated every 10 physics steps (20 ms: the pose turns <= 1.2 deg) and "
        "interpolated; every step cost twice the move's simulation, the table is the same")

    def check_sample_interval(self, model_timestep_s: float) -> None:
        """Refuses stored samples further apart than ``MAX_SAMPLE_INTERVAL_S`` at a step of
        ``model_timestep_s`` (the model's, where ``timestep_s`` is None)."""
        step = self.timestep_s if self.timestep_s is not None else model_timestep_s
        if step * self.record_every > MAX_SAMPLE_INTERVAL_S + 1e-12:
            raise ValueError(f"moves would be stored every {step * self.record_every * 1e3:g} "
                             f"ms (time step {step * 1e3:g} ms x record_every "
                             f"{self.record_every}); the contact test needs samples at most "
                             f"{MAX_SAMPLE_INTERVAL_S * 1e3:g} ms apart: lower record_every")

    def __post_init__(self) -> None:
        if self.tolerance_deg <= 0 or self.velocity_tolerance <= 0 or self.settle_timeout_s <= 0:
            raise ValueError("tolerances and the timeout must be > 0")
        if min(self.record_every, self.nthread, self.prefetch, self.check_every_steps,
               self.feedforward_every_steps, self.look_ahead) < 1:
            raise ValueError("record_every, nthread, prefetch, check_every_steps, "
                             "feedforward_every_steps and look_ahead must be >= 1")
        if self.timestep_s is not None and not 0.0 < self.timestep_s <= MAX_TIMESTEP_S:
            raise ValueError(f"timestep_s must be in (0, {MAX_TIMESTEP_S}] s or None (the "
                             f"model's), got {self.timestep_s}")
        if self.timestep_s is not None and self.servo_profile != "ramp":
            raise ValueError("timestep_s is measured under servo_profile 'ramp' only (the "
                             "tracking feedforward is timed in physics steps): leave it None")
        if self.servo_profile not in ("ramp", "tracking"):
            raise ValueError(f"servo_profile must be 'ramp' or 'tracking', got "
                             f"{self.servo_profile!r}")
        if not 0.0 < self.accel_time_s <= 0.5 or not self.tracking_force_limit > 0:
            raise ValueError("accel_time_s must be in (0, 0.5] s and tracking_force_limit > 0")


@dataclass(frozen=True)
class ArmPreset:
    """A named set of the choices the paper leaves open, for the arm experiment."""

    name: str
    summary: str
    qdsega: QDSEGAConfig
    ga: GAConfig
    arm: ArmConfig
    reasons: dict[str, str]  # "section.field" -> why this preset sets it so
    #: the MuJoCo backend's settings (used with ``--backend physics`` only); every preset
    #: keeps the defaults, a variant changes them with ``--override physics.FIELD=VALUE``
    physics: ArmPhysicsConfig = ArmPhysicsConfig()


_PAPER_REASONS = {
    "qdsega.trials_per_generation": "paper: 1000 trials per learning dynamics",
    "qdsega.max_steps_per_trial": "a trial ends after 20 steps: a solution needs 2-5 steps",
    "qdsega.p": "p = |penalty| / (reward + |penalty|) = 50 / 150: the ratio of reward to "
                "penalty (2.8.1) carried into Q' (positive half 2/3, negative half 1/3)",
    "ga.crossover": "paper: one-point crossover",
    "ga.crossover_prob": "paper: 0.5",
    "ga.mutation_prob": "paper: 0.004",
}

PAPER = ArmPreset(
    name="paper",
    summary="the literal reading: Q-table rebuilt every generation, goal tested where a step "
            "ends, every state of the closed subset in (4), copies share one fitness",
    qdsega=QDSEGAConfig(trials_per_generation=1000, max_steps_per_trial=20, p=1.0 / 3.0),
    ga=GAConfig(crossover="one_point", crossover_prob=0.5, mutation_prob=0.004),
    arm=ArmConfig(),
    reasons=_PAPER_REASONS,
)

SELECTIVE = ArmPreset(
    name="selective",
    summary="stronger selection where the literal reading is nearly flat (only visited "
            "states enter (4), frequency of use weighs more, the Q-table is kept) and the goal "
            "counts when the tip passes through it",
    qdsega=dataclasses.replace(PAPER.qdsega, k_f=50.0, keep_q=True, fitness_states="visited"),
    ga=PAPER.ga,
    arm=dataclasses.replace(PAPER.arm, goal_test="motion"),
    reasons={
        **_PAPER_REASONS,
        "arm.goal_test": "'the top of the manipulator reaches the goal region' read as: at any "
                         "moment of the motion; gives the GA a far larger target to find "
                         "(prototype: recovery after the goal change became immediate)",
        "qdsega.fitness_states": "never-visited states regulate to p for every action and "
                                 "flatten fit_Q (prototype); only visited ones carry a signal",
        "qdsega.k_f": "fit_u carries the signal of which actions the learning relies on "
                      "(prototype: 9/10 seeds learn with k_f = 50, 1/6 with 10)",
        "qdsega.keep_q": "what a surviving (state, action) pair learned is not thrown away, "
                         "so the orbit change is met by Q-learning alone (2 dynamics, 3.1)",
    },
)

ELITIST = ArmPreset(
    name="elitist",
    summary="selective, and the 20 fittest phenotypes carried unchanged into the next "
            "generation",
    qdsega=SELECTIVE.qdsega,
    ga=dataclasses.replace(SELECTIVE.ga, elite=20),
    arm=SELECTIVE.arm,
    reasons={
        **SELECTIVE.reasons,
        "ga.elite": "the paper's simple GA can lose the one action that reaches the goal in a "
                    "generation's breeding; kept, it is learned from the next: learned by "
                    "generation 30 in 10/10 tuning seeds (0-9, minimal) against 8/10",
    },
)

PRESETS: dict[str, ArmPreset] = {p.name: p for p in (PAPER, SELECTIVE, ELITIST)}
DEFAULT_PRESET = "paper"


#: the stepping motors as the paper has them (ArmConfig's own values), and fit to the
#: MuJoCo servos' timing
MINIMAL_MODELS: dict[str, MinimalModel] = {m.name: m for m in (
    MinimalModel("stepper", "ArmConfig's values: the motors stop at the target", {}),
    MinimalModel(
        "calibrated",
        "python -m experiments.compare_models --robot arm --random 400 --seed 0 (no --runs): "
        "least squares of a move's duration on its largest joint travel, 200 moves; held-out "
        "mean duration error 0.111 -> 0.008 s",
        {"joint_speed_deg_s": 61.2, "settle_time_s": 0.129}),
)}
