"""The task interface: what a robot supplies to the robot-agnostic QDSEGA core.

A task is one robot in one environment on one backend (``minimal`` or ``physics``). The
core sees genes, interior states, exterior states, rewards and outcome codes only.
Environment changes (a moved goal, broken legs) are new task objects: tasks are
immutable, so a run can be rebuilt exactly from its configuration on resume.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import numpy as np

from qdsega.qlearning import Episode, LearningStats
from qdsega.subset import ClosedSubset


class Task(ABC):
    """A robot task behind the compiled trial loop of ``qdsega.qlearning``."""

    #: ``(n_genes,)`` number of symbols of each gene.
    alphabet_sizes: np.ndarray
    #: ``(n_state_dims,)`` interior state every trial starts from.
    initial_state: np.ndarray
    #: number of exterior states.
    n_exterior: int
    #: length of the float ``env`` vector the kernels share.
    env_size: int

    @abstractmethod
    def is_lethal(self, genes: np.ndarray) -> np.ndarray:
        """``(n,)`` True where the genome ``(n, n_genes)`` is lethal (extinguished)."""

    @abstractmethod
    def reach(self, actions: np.ndarray) -> np.ndarray:
        """Interior states ``(n, n_state_dims)`` the actions ``(n, n_genes)`` lead to."""

    @abstractmethod
    def kernels(self) -> tuple:
        """The compiled ``(step, reset, observe)`` kernels (see ``qdsega.qlearning``)."""

    @abstractmethod
    def data(self, subset: ClosedSubset) -> tuple:
        """The arrays the kernels need for this generation's closed subset."""

    def provide(self, data: tuple, s: int, a: int) -> tuple:
        """The kernels' data with the transition (s, a) computed (see ``run_trials``).

        Only a task whose step kernel can answer ``Outcome.MISSING`` needs this.
        """
        raise RuntimeError(f"{type(self).__name__} computes every transition in its kernel")

    def metrics(
        self, subset: ClosedSubset, q: np.ndarray, stats: LearningStats,
        rng: np.random.Generator,
    ) -> dict[str, Any]:
        """Task-specific columns of ``metrics.csv`` for one generation."""
        return {}

    def record(self, subset: ClosedSubset, q: np.ndarray) -> dict[str, Any]:
        """A JSON-ready record of this generation's greedy behaviour, for the figures."""
        return {}

    def describe(self) -> dict[str, Any]:
        """JSON-ready description of the task (its configuration)."""
        return {}


def episode_summary(episode: Episode) -> dict[str, Any]:
    """Plain-JSON form of a greedy episode."""
    return {
        "actions": episode.actions.tolist(),
        "rewards": episode.rewards.tolist(),
        "exterior": episode.exterior.tolist(),
        "env": episode.env.tolist(),
        "outcome": episode.outcome.name,
    }
