"""One cycle of the upper agent's learning process (paper Fig. 4, 2.5-2.9).

population -> action set and closed subset (2.4, 2.7) -> Q-table (kept or new) ->
Q-learning trials (1) -> fitness (2)-(6) -> the individuals' roulette weights.
Reproduction (2.9) is ``qdsega.ga.reproduce``.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any

import numpy as np

from qdsega.config import QDSEGAConfig
from qdsega.fitness import fitness
from qdsega.layered import Outcome
from qdsega.qlearning import LearningStats, run_trials
from qdsega.subset import ClosedSubset, build_closed_subset, carry_table, match_rows
from qdsega.tasks.base import Task


@dataclass
class Memory:
    """What the upper agent carries from one generation to the next (with ``keep_q``)."""

    states: np.ndarray  # (n_states, n_state_dims)
    actions: np.ndarray  # (n_actions, n_genes)
    q: np.ndarray  # (n_states, n_exterior, n_actions)
    visits: np.ndarray  # (n_states, n_exterior) visits summed over the kept generations


@dataclass
class Generation:
    """The result of one generation's learning."""

    subset: ClosedSubset
    q: np.ndarray
    stats: LearningStats
    visits_total: np.ndarray  # (n_states, n_exterior) visits incl. carried ones
    fit: np.ndarray  # (n_actions,) fit of (6)
    fit_q: np.ndarray  # (n_actions,) fit_Q of (4)
    fit_u: np.ndarray  # (n_actions,) fit_u of (5)
    #: the same trials (same Q-table, subset and random numbers) on a shadow task, e.g. the
    #: minimal backend beside physics; None without one (``learn_generation``)
    shadow: LearningStats | None = None

    def memory(self) -> Memory:
        return Memory(self.subset.states, self.subset.actions, self.q, self.visits_total)

    def elite_individuals(self, k: int) -> np.ndarray:
        """``(k,)`` one individual of each of the ``k`` fittest phenotypes (ties: the lower
        action index first), best first."""
        best = np.argsort(-self.fit, kind="stable")[:k]
        # every action has an individual, so the first of each is indexed by action
        _, first = np.unique(self.subset.action_of_individual, return_index=True)
        return first[best].astype(np.int64)

    def individual_fitness(self, duplicate_fitness: str) -> np.ndarray:
        """Roulette weight of each individual: its phenotype's fitness, whole or split."""
        f = self.fit[self.subset.action_of_individual]
        if duplicate_fitness == "split":
            f = f / self.subset.copies[self.subset.action_of_individual]
        return f


def new_state_values(rule: str, kept: np.ndarray) -> float | np.ndarray | None:
    """The Q of an interior state new to the table under ``QDSEGAConfig.new_state_q``
    (``carry_table``'s ``new_states_fill``) from the kept ``(n_states, n_exterior,
    n_actions)`` table: None for ``q_init`` (or nothing kept), its max for ``table_max``,
    ``(n_exterior,)`` maxima for ``exterior_max``."""
    if rule == "q_init" or kept.size == 0:
        return None
    if rule == "table_max":
        return float(kept.max())
    if rule == "exterior_max":
        return kept.max(axis=(0, 2))
    raise ValueError(f"new_state_q must be 'q_init', 'table_max' or 'exterior_max', got "
                     f"{rule!r}")


def learn_generation(
    task: Task,
    population: np.ndarray,
    config: QDSEGAConfig,
    rng: np.random.Generator,
    memory: Memory | None = None,
    *,
    shadow: Task | None = None,
) -> Generation:
    """Build this generation's exploration space, learn in it, and score its actions.

    With a ``shadow`` task (another backend of the same task), its trials are run first
    from copies of this generation's Q-table and random generator: the same table, subset
    and random numbers, which stay in step for as long as the two backends' trials do (a
    move of another duration puts the obstacle elsewhere; from the first outcome that
    differs the draws part). The run itself is unchanged (tested). The two trial statistics
    side by side say whether the backends' transitions, at the states and actions this
    generation's learning visits, make its learning differ.
    """
    subset = build_closed_subset(population, task.initial_state, task.reach)
    shape = (subset.n_states, task.n_exterior, subset.n_actions)
    if config.keep_q and memory is not None:
        q = carry_table(memory.states, memory.actions, memory.q, subset.states, subset.actions,
                        fill=config.q_init,
                        new_actions_from_state_max=config.new_action_q == "state_max",
                        new_states_fill=new_state_values(config.new_state_q, memory.q))
        old_visits = np.zeros(shape[:2], dtype=np.int64)
        new_s, old_s = match_rows(memory.states, subset.states)
        old_visits[new_s] = memory.visits[old_s]
    else:
        q = np.full(shape, config.q_init, dtype=np.float64)
        old_visits = np.zeros(shape[:2], dtype=np.int64)
    def trials(on: Task, table: np.ndarray, generator: np.random.Generator) -> LearningStats:
        return run_trials(
            on.kernels(), on.data(subset), table, subset.next_state, initial=0,
            n_trials=config.trials_per_generation, max_steps=config.max_steps_per_trial,
            alpha=config.alpha, gamma=config.gamma, temperature=config.temperature,
            env_size=on.env_size, rng=generator, provide=on.provide, guess=on.guess,
            look_ahead=on.look_ahead,
        )

    shadowed = trials(shadow, q.copy(), copy.deepcopy(rng)) if shadow is not None else None
    stats = trials(task, q, rng)
    visits_total = old_visits + stats.visits
    mask = None
    if config.fitness_states == "visited":
        mask = visits_total.reshape(-1) > 0
    fit, fq, fu = fitness(q.reshape(-1, subset.n_actions), stats.uses, p=config.p, k_f=config.k_f,
                          weights=config.fitness_weights, state_mask=mask)
    return Generation(subset, q, stats, visits_total, fit, fq, fu, shadowed)


def shadow_columns(stats: LearningStats | None) -> dict[str, Any]:
    """A generation's shadow trials as metric columns (none without a shadow)."""
    if stats is None:
        return {}
    return {"shadow_gain": stats.gain, "shadow_goal_rate": stats.rate(Outcome.GOAL),
            "shadow_penalty_rate": stats.rate(Outcome.PENALTY),
            "shadow_lower_agent_penalty_rate": stats.rate(Outcome.LOWER_AGENT_PENALTY)}
