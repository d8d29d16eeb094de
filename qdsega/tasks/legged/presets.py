"""The legged robot's named presets (the choices the paper leaves open, for the
leg-failure experiment) and its named minimal models; the settings themselves, with
their reasons, live in ``qdsega.tasks.legged.config``."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from qdsega.config import GAConfig, MinimalModel, QDSEGAConfig
from qdsega.tasks.legged.config import LeggedConfig, LeggedPhysicsConfig


@dataclass(frozen=True)
class LeggedPreset:
    """A named set of the choices the paper leaves open, for the leg-failure experiment."""

    name: str
    summary: str
    qdsega: QDSEGAConfig
    ga: GAConfig
    legged: LeggedConfig
    reasons: dict[str, str]
    #: the MuJoCo backend's settings (used with ``--backend physics`` only); every preset
    #: keeps the defaults, a variant changes them with ``--override physics.FIELD=VALUE``
    physics: LeggedPhysicsConfig = LeggedPhysicsConfig()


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
    qdsega=dataclasses.replace(_PAPER_QDSEGA, k_f=100.0, keep_q=True, fitness_states="visited",
                               new_action_q="state_max"),
    ga=dataclasses.replace(_PAPER_GA, duplicate_fitness="split"),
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

ELITIST = LeggedPreset(
    name="elitist",
    summary="selective, and the GA keeps the 50 fittest phenotypes and mutates ten times the "
            "paper's rate (0.01; a variant of a number the paper gives), and states new to "
            "the kept Q-table start at its best value",
    qdsega=dataclasses.replace(SELECTIVE.qdsega, new_state_q="table_max"),
    ga=dataclasses.replace(SELECTIVE.ga, elite=50, mutation_prob=0.01),
    legged=SELECTIVE.legged,
    reasons={
        **SELECTIVE.reasons,
        "ga.elite": "diagnosis (README, issue 13): the optimal gait's actions planted in the "
                    "first population were gone by generation 10, and under roulette alone "
                    "the population offers at most 0.72-0.79 of the bound; tuned on seeds "
                    "0-1 among 20, 50 and 100",
        "ga.mutation_prob": "a variant of the paper's 0.001: at 0.001 about 2 genes change a "
                            "generation, too few to assemble a better gait; tuned on seeds 0-1 "
                            "among 0.01 and 0.03",
        "qdsega.new_state_q": "a mutant's new state at Q = 0 looks worse than any learned path "
                              "(T = 1), so the learning never walks through it; tuned on seeds "
                              "0-1: the greedy gait then walks 0.94-1.02 of the bound, as far "
                              "as its action set allows (structure ceiling)",
    },
)

CENTRED = LeggedPreset(
    name="centred",
    summary="elitist, and the four heading states centred on the paper's four angles "
            "(-45, -15, 15, 45 deg), so each side of straight ahead is its own state",
    qdsega=ELITIST.qdsega,
    ga=ELITIST.ga,
    legged=dataclasses.replace(ELITIST.legged, heading_states="centred"),
    reasons={
        **ELITIST.reasons,
        "legged.heading_states": "the paper leaves open where the fourth state lies; read "
                                 "as the states' centres, the learner tells a left turn "
                                 "from a right one and a far turn keeps its side; tuned on "
                                 "seeds 0-4: the broken body 0.72 -> 0.87 of its bound at "
                                 "191-200, drift 0.86 -> 0.31, the intact body unchanged "
                                 "(0.99)",
    },
)

STRAIGHT = LeggedPreset(
    name="straight",
    summary="centred, and a heading term in the reward (w = 100, a variant of (17)), "
            "states new to the kept Q-table start at the best value of their own exterior "
            "state, and the paper's mutation rate (0.001)",
    qdsega=dataclasses.replace(CENTRED.qdsega, new_state_q="exterior_max"),
    ga=dataclasses.replace(CENTRED.ga, mutation_prob=0.001),
    legged=dataclasses.replace(CENTRED.legged, heading_weight=100.0),
    reasons={
        **CENTRED.reasons,
        "legged.heading_weight": "a variant of (17): in MuJoCo every step turns a little "
                                 "either way and (17) does not charge the heading, so "
                                 "centred's physics gaits ended at -37 to +22 deg (seeds 0-4); "
                                 "tuned on the minimal model at physics' c_theta (seeds 20-23, "
                                 "among 30 and 100: at 30 the reward's optimum still drifts, "
                                 "at 100 it is straight), checked there on seeds 10-19 "
                                 "(heading 0 at 200 in 9 of 10) and in physics on seeds 1-2",
        "qdsega.new_state_q": "table_max under the heading term copies the far-turned "
                              "exterior states' values (potential - w |theta|, 2-3x a gait's "
                              "in physics) into every new state, the trials chase the mutants "
                              "and the broken body's gait is lost (physics seeds 1-2: 0.06, "
                              "0.07 over 191-200); bounded per exterior state it is kept "
                              "(tuned on physics seeds 1-2, 0.87 and 0.97 over 191-200)",
        "ga.mutation_prob": "paper: 0.001; at elitist's 0.01 the physics caches of a run's "
                            "two bodies held 1.39-1.42 M steps (seeds 1-2: 3220-3284 s) and "
                            "seed 2's intact body stalled at 0.65; at 0.001 0.78-0.84 M "
                            "(2602-2757 s), 0.94 / 0.82 at 100 and 0.89 / 0.96 over 191-200 "
                            "(tuned on physics seeds 1-2)",
    },
)

PRESETS: dict[str, LeggedPreset] = {
    p.name: p for p in (PAPER, SELECTIVE, ELITIST, CENTRED, STRAIGHT)}
DEFAULT_PRESET = "paper"


#: the minimal model as the paper's task leaves it (LeggedConfig's own values), and fit to
#: the MuJoCo robot's steps
MINIMAL_MODELS: dict[str, MinimalModel] = {m.name: m for m in (
    MinimalModel("svinin", "LeggedConfig's values (README: u the unit, v = u, c_u a foot "
                 "stroke at F = 4, c_theta = 2 c_u / track)", {}),
    MinimalModel(
        "calibrated",
        "python -m experiments.compare_models --robot legged --random 400 --seed 0 (no "
        "--runs; the lower agents and tumble rule of 2026-12-17, the elliptic friction "
        "cone): least squares of (7)-(13) on the training half, 464 steps standing in "
        "physics; held-out mean |dtheta| 0.49 -> 0.35 deg, mean |dx| 2.0 -> 1.8 mm",
        {"u": 1.0, "v": 0.60, "c_u": 0.013329, "c_theta": 0.033326}),
)}
