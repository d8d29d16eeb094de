"""The task interface: what a robot supplies to the robot-agnostic QDSEGA core.

A task is one robot in one environment on one backend (``minimal`` or ``physics``). The
core sees genes, interior states, exterior states, rewards and outcome codes only.
Environment changes (a moved goal, broken legs) are new task objects: a task's
configuration never changes, so a run can be rebuilt exactly from it on resume. A
physics backend keeps caches of simulated transitions (in plain view, ``backend.cache``);
they only grow, and what they hold never changes a result.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import Any, NamedTuple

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

    def provide(self, data: tuple, s: int, a: int, *,
                ahead: Sequence[tuple[int, int]] = ()) -> tuple:
        """The kernels' data with the transition (s, a) computed (see ``run_trials``), and
        the transitions ``ahead`` too (the trials' likely next stops, from ``guess``).

        Only a task whose step kernel can answer ``Outcome.MISSING`` needs this.
        """
        raise RuntimeError(f"{type(self).__name__} computes every transition in its kernel")

    def guess(self, data: tuple, s: int, a: int) -> tuple | None:
        """The kernels' data with a guess of the missing transition (s, a) filled in, with
        which the trials find their next stop to compute ahead (``run_trials``); None: no
        guess (the default)."""
        return None

    @property
    def look_ahead(self) -> int:
        """How many stops ahead the trials may guess with ``guess`` (``run_trials``)."""
        return 1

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


class BackendTask(Task):
    """A task whose transitions come from a *backend*, a component: the minimal model or
    the MuJoCo physics. The backend supplies the step kernel, the kernels' data of a closed
    subset (``backend.data(subset, params)``), missing transitions (``backend.provide``)
    and its description; the task supplies its exterior kernels and its ``params``."""

    backend: Any
    #: the task's numbers the kernels read (``data.params``)
    params: NamedTuple

    @abstractmethod
    def exterior_kernels(self) -> tuple:
        """The compiled ``(reset, observe)`` kernels of the task's exterior state."""

    def kernels(self) -> tuple:
        return (self.backend.step_kernel(), *self.exterior_kernels())

    def data(self, subset: ClosedSubset) -> NamedTuple:
        return self.backend.data(subset, self.params)

    def provide(self, data: NamedTuple, s: int, a: int, *,
                ahead: Sequence[tuple[int, int]] = ()) -> NamedTuple:
        if ahead:  # only a backend that guesses is given transitions ahead
            return self.backend.provide(data, s, a, ahead=ahead)
        return self.backend.provide(data, s, a)

    def guess(self, data: NamedTuple, s: int, a: int) -> NamedTuple | None:
        guess = getattr(self.backend, "guess", None)
        return guess(data, s, a) if guess is not None else None

    @property
    def look_ahead(self) -> int:
        return int(getattr(self.backend, "look_ahead", 1))

    def describe(self) -> dict[str, Any]:
        return self.backend.describe()


def episode_summary(episode: Episode) -> dict[str, Any]:
    """Plain-JSON form of a greedy episode."""
    return {
        "actions": episode.actions.tolist(),
        "rewards": episode.rewards.tolist(),
        "exterior": episode.exterior.tolist(),
        "env": episode.env.tolist(),
        "outcome": episode.outcome.name,
    }
