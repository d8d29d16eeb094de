"""Configuration of the 12-legged robot task (paper 3.2): the paper's numbers, our choices.

Legs are numbered 1-12: odd on the left, even on the right, front to back (the paper's
text puts legs 1 and 3 on the left and 2 and 8 on the right). Leg ``i`` sits in pair
``(i - 1) // 2`` (0 = front). Body frame: +x forward (toward the light), +y left.
Leg states (the genes' symbols 0-3 are states 1-4):

    1 forward + down    2 back + down    3 forward + up    4 back + up
"""

from __future__ import annotations

from dataclasses import dataclass

from qdsega.config import GAConfig, QDSEGAConfig, choice

N_LEGS = 12
FORWARD_DOWN, BACK_DOWN, FORWARD_UP, BACK_UP = 1, 2, 3, 4


def leg_side(leg: int) -> str:
    """'left' for odd legs, 'right' for even ones (1-based numbering)."""
    return "left" if leg % 2 == 1 else "right"


def leg_pair(leg: int) -> int:
    """0 for the front pair (legs 1, 2) .. 5 for the back pair (legs 11, 12)."""
    return (leg - 1) // 2


def parse_legs(text: str) -> tuple[int, ...]:
    """``"1,3"`` -> ``(1, 3)``; raises ValueError on anything but distinct legs 1-12."""
    if text.strip() == "":
        return ()
    try:
        legs = tuple(int(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"legs must be comma-separated numbers 1-{N_LEGS}, got {text!r}") from None
    bad = [leg for leg in legs if not 1 <= leg <= N_LEGS]
    if bad:
        raise ValueError(f"no such leg {bad[0]}: legs are numbered 1-{N_LEGS}")
    if len(set(legs)) != len(legs):
        raise ValueError(f"a leg is named twice in {text!r}")
    return tuple(sorted(legs))


@dataclass(frozen=True)
class LeggedConfig:
    """Svinin's minimal model (7)-(16), reward (17), body geometry and tumbling."""

    u: float = choice(1.0, "drive of one leg in (7): the unit of force")
    v: float = choice(1.0, "resistance of one standing leg in (8): a foot that stays put "
                      "holds as much as a stepping foot pushes")
    c_u: float = choice(
        0.015, "metres per unit force in (12): in the intact optimal gait 4 legs drive each "
        "step (F = 4), and the body then moves one foot stroke (2 x swing = 0.06 m), as a "
        "rigid stance would")
    c_theta: float = choice(
        0.1, "radians per unit moment in (13): 2 c_u / track width (0.30 m), so the feet of a "
        "side that pushes move that side by 2 c_u F^side, as in a differential drive")
    pair_spacing: float = choice(0.10, "distance between neighbouring leg pairs [m]")
    foot_lateral: float = choice(0.15, "|y| of every foot [m]: track width 0.30 m")
    swing: float = choice(0.03, "foot ahead (states 1, 3) or behind (2, 4) its hip [m]")
    stability_margin: float = choice(
        0.0, "the centre of gravity must lie strictly inside the support polygon (by this "
        "much [m]); fewer than 3 non-collinear feet hold nothing")
    light_distance: float = choice(100.0, "the light on +x [m]: 'far enough' that its "
                                   "bearing barely changes within a trial")
    tumble_penalty: float = choice(-100.0, "paper: -100 and the trial ends", paper=True)
    reward_scale: float = choice(100.0, "paper: 100 (d(t-1) - d(t)) in (17)", paper=True)
    initial_leg_state: int = choice(FORWARD_DOWN, "every leg forward and down at the start "
                                    "of a trial: a stable stance, ready to drive")
    heading_bins_deg: tuple[float, ...] = choice(
        (-45.0, -15.0, 15.0, 45.0), "paper: 'from -45 to 45 deg each 30 deg': three 30-deg "
        "states in [-45, 45) by the light's bearing, the fourth state for |bearing| >= 45",
        paper=True)

    def __post_init__(self) -> None:
        if self.u <= 0 or self.v < 0 or self.c_u <= 0 or self.c_theta < 0:
            raise ValueError("u, c_u must be > 0 and v, c_theta >= 0")
        if self.initial_leg_state not in (1, 2, 3, 4):
            raise ValueError(f"initial_leg_state must be 1-4, got {self.initial_leg_state}")
        if len(self.heading_bins_deg) != 4 or list(self.heading_bins_deg) != sorted(
                self.heading_bins_deg):
            raise ValueError("heading_bins_deg must be 4 increasing boundaries")

    @property
    def n_exterior(self) -> int:
        return len(self.heading_bins_deg)


@dataclass(frozen=True)
class LeggedPreset:
    """A named set of the choices the paper leaves open, for the leg-failure experiment."""

    name: str
    summary: str
    qdsega: QDSEGAConfig
    ga: GAConfig
    legged: LeggedConfig
    reasons: dict[str, str]


_PAPER_QDSEGA = QDSEGAConfig(trials_per_generation=10_000, max_steps_per_trial=30, p=0.5,
                             temperature=1.0)
_PAPER_GA = GAConfig(crossover="uniform", crossover_prob=0.2, mutation_prob=0.001)
_PAPER_REASONS = {
    "qdsega.trials_per_generation": "paper: 10000 trials per learning dynamics",
    "qdsega.max_steps_per_trial": "30 steps a trial: ten gait cycles of three steps",
    "qdsega.p": "the reward has no fixed size (it is paid every step): reward and penalty "
                "halves of Q' weigh alike",
    "qdsega.temperature": "a step pays about 100 x a few cm = O(1-10): T = 1 separates actions "
                          "whose Q differs by one step's reward",
    "ga.crossover": "paper: uniform crossover",
    "ga.crossover_prob": "paper: 0.2",
    "ga.mutation_prob": "paper: 0.001",
}

PAPER = LeggedPreset(
    name="paper",
    summary="the literal reading: Q-table rebuilt every generation, every state of the "
            "closed subset in (4), copies of a phenotype share one fitness",
    qdsega=_PAPER_QDSEGA, ga=_PAPER_GA, legged=LeggedConfig(), reasons=_PAPER_REASONS)

SELECTIVE = LeggedPreset(
    name="selective",
    summary="copies split their phenotype's fitness, fitness from visited states only, "
            "frequency of use weighs more, the Q-table is kept and new actions start "
            "optimistic",
    qdsega=QDSEGAConfig(trials_per_generation=10_000, max_steps_per_trial=30, p=0.5,
                        temperature=1.0, k_f=100.0, keep_q=True, fitness_states="visited",
                        new_action_q="state_max"),
    ga=GAConfig(crossover="uniform", crossover_prob=0.2, mutation_prob=0.001,
                duplicate_fitness="split"),
    legged=LeggedConfig(),
    reasons={
        **_PAPER_REASONS,
        "ga.duplicate_fitness": "with full fitness per copy the least-used action of a gait "
                                "cycle loses copies until the gait breaks (prototype); split "
                                "fitness keeps every action of the cycle",
        "qdsega.k_f": "every action is best in some rarely visited state, so fit_Q barely "
                      "separates actions and fit_u carries the signal (prototype: ~100)",
        "qdsega.fitness_states": "never-visited states regulate to p for every action",
        "qdsega.keep_q": "what a surviving (state, action) pair learned is kept: holds a gait "
                         "once found and carries it across the failure",
        "qdsega.new_action_q": "under a kept table a new action at Q = 0 is never chosen "
                               "(Q of a gait ~ 20-60, T = 1), so it dies unjudged; starting "
                               "at its state's best value it gets tried",
    },
)

PRESETS: dict[str, LeggedPreset] = {p.name: p for p in (PAPER, SELECTIVE)}
DEFAULT_PRESET = "paper"
