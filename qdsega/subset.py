"""Action set and closed subset of the exploration space (paper 2.4, 2.7).

*Action set*: the distinct phenotypes of the population; individuals with one phenotype
are one action, share one Q-table column and one fitness (2.7).

*Closed subset*: the initial interior state plus the interior state each action leads to.
Every action's target lies in the set, so a trial that starts at the initial state never
leaves it ("closed", 2.4). The Q-table is over (interior, exterior) states x actions.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


def _row_keys(rows: np.ndarray) -> list[bytes]:
    rows = np.ascontiguousarray(rows, dtype=np.int64)
    return [r.tobytes() for r in rows]


@dataclass(frozen=True)
class ClosedSubset:
    """One generation's exploration space.

    Attributes:
        actions: ``(n_actions, n_genes)`` distinct phenotypes (sorted rows).
        action_of_individual: ``(population_size,)`` column of each individual.
        copies: ``(n_actions,)`` how many individuals carry each phenotype.
        states: ``(n_states, n_state_dims)`` interior states; row 0 is the initial state.
        next_state: ``(n_actions,)`` index into ``states`` of the state each action reaches.
    """

    actions: np.ndarray
    action_of_individual: np.ndarray
    copies: np.ndarray
    states: np.ndarray
    next_state: np.ndarray

    @property
    def n_actions(self) -> int:
        return int(self.actions.shape[0])

    @property
    def n_states(self) -> int:
        return int(self.states.shape[0])


def build_closed_subset(
    population: np.ndarray,
    initial_state: np.ndarray,
    reach: Callable[[np.ndarray], np.ndarray],
) -> ClosedSubset:
    """The action set of ``population`` and the closed subset its actions span.

    Args:
        population: ``(n, n_genes)`` genes.
        initial_state: ``(n_state_dims,)`` interior state every trial starts from.
        reach: maps distinct actions ``(n_actions, n_genes)`` to the interior states
            ``(n_actions, n_state_dims)`` they lead to when the lower agents realise them
            (the task's rule; it may differ from the phenotype, e.g. broken legs do not move).
    """
    actions, inverse, copies = np.unique(
        population, axis=0, return_inverse=True, return_counts=True
    )
    reached = np.asarray(reach(actions), dtype=np.int64)
    if reached.shape[0] != actions.shape[0]:
        raise ValueError("reached must give one state per distinct action")
    initial = np.asarray(initial_state, dtype=np.int64)[None, :]
    others = np.unique(reached, axis=0)
    others = others[~np.all(others == initial, axis=1)]
    states = np.concatenate([initial, others], axis=0)
    index = {k: i for i, k in enumerate(_row_keys(states))}
    next_state = np.array([index[k] for k in _row_keys(reached)], dtype=np.int64)
    return ClosedSubset(
        actions=actions.astype(np.int64),
        action_of_individual=inverse.reshape(-1).astype(np.int64),
        copies=copies.astype(np.int64),
        states=states.astype(np.int64),
        next_state=next_state,
    )


def match_rows(old: np.ndarray, new: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs ``(new_index, old_index)`` of the rows of ``new`` that also occur in ``old``."""
    old_index = {k: i for i, k in enumerate(_row_keys(old))}
    pairs = [(i, old_index[k]) for i, k in enumerate(_row_keys(new)) if k in old_index]
    if not pairs:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    new_i, old_i = np.array(pairs, dtype=np.int64).T
    return new_i, old_i


def carry_table(
    old_states: np.ndarray,
    old_actions: np.ndarray,
    old_table: np.ndarray,
    new_states: np.ndarray,
    new_actions: np.ndarray,
    fill: float,
    new_actions_from_state_max: bool = False,
    new_states_fill: float | np.ndarray | None = None,
) -> np.ndarray:
    """Re-index a ``(n_states, n_exterior, n_actions)`` table onto a new subset.

    Entries whose interior state and action both exist in the old subset keep their
    value; all others are ``fill``, except that with ``new_actions_from_state_max`` the
    entries of actions new to the table start at the best kept value of their state
    (states with nothing kept stay at ``fill``), and with ``new_states_fill`` every entry
    of an interior state new to the table starts at that value (a number, or one number
    per exterior state: shape ``(n_exterior,)``). Used to keep the Q-table between
    generations.
    """
    n_ext = old_table.shape[1]
    out = np.full((new_states.shape[0], n_ext, new_actions.shape[0]), fill, dtype=old_table.dtype)
    new_s, old_s = match_rows(old_states, new_states)
    new_a, old_a = match_rows(old_actions, new_actions)
    every_ext = np.arange(n_ext)
    out[np.ix_(new_s, every_ext, new_a)] = old_table[np.ix_(old_s, every_ext, old_a)]
    if new_actions_from_state_max and 0 < new_a.size < new_actions.shape[0] and new_s.size:
        fresh = np.ones(new_actions.shape[0], dtype=bool)
        fresh[new_a] = False
        kept = out[np.ix_(new_s, every_ext, new_a)]
        out[np.ix_(new_s, every_ext, np.flatnonzero(fresh))] = kept.max(axis=2, keepdims=True)
    if new_states_fill is not None:
        unseen = np.ones(new_states.shape[0], dtype=bool)
        unseen[new_s] = False
        per_exterior = np.asarray(new_states_fill, dtype=out.dtype)
        if per_exterior.ndim > 1:
            raise ValueError(f"new_states_fill is a number or one per exterior state, got "
                             f"shape {per_exterior.shape}")
        if per_exterior.ndim == 1:  # (n_ext,) -> (n_ext, 1): along the exterior axis
            if per_exterior.shape[0] != n_ext:
                raise ValueError(f"new_states_fill has {per_exterior.shape[0]} values for "
                                 f"{n_ext} exterior states")
            per_exterior = per_exterior[:, None]
        out[unseen] = per_exterior
    return out
