"""Fitness of the actions from the learned Q-table: equations (2)-(6) of the paper.

Conventions where the paper is silent (tested in ``tests/test_fitness.py``):

* ``Q(s, a) == 0`` maps to ``Q' = p`` in every state. This is what (2) gives whenever
  ``Vmax(s) > 0``; when ``Vmax(s) == 0`` (no positive value in the state) (2) reads 0/0,
  and we take the same limit, so a zero (= nothing learned) always means "neutral".
* ``Vmin(s) == 0`` cannot meet the branch (3) (it needs ``Q < 0 <= Vmin``), so (3) never
  divides by zero.
* A never-visited state has every entry at its initial value; with ``q_init = 0`` all its
  entries regulate to ``p``. ``fitness_states = "all"`` keeps such states in the sort of
  (4) (N_s = the size of the closed subset, as written); ``"visited"`` leaves them out.
"""

from __future__ import annotations

import numpy as np


def regulate(q: np.ndarray, p: float) -> np.ndarray:
    """The regulated Q-table Q' of (2) and (3).

    Args:
        q: ``(n_states, n_actions)`` Q-table (one row per (interior, exterior) state).
        p: the ratio of reward to penalty, 0 < p < 1.
    Returns:
        ``(n_states, n_actions)`` values in [0, 1]: positive Q in (p, 1], negative in [0, p).
    """
    q = np.asarray(q, dtype=np.float64)
    v_max = q.max(axis=1, keepdims=True)
    v_min = q.min(axis=1, keepdims=True)
    out = np.full_like(q, p)
    pos = q > 0.0
    neg = q < 0.0
    # (2): Q >= 0 -> (1 - p) Q / Vmax(s) + p; Q > 0 implies Vmax(s) > 0.
    out[pos] = ((1.0 - p) * (q / np.where(v_max > 0.0, v_max, 1.0)) + p)[pos]
    # (3): Q < 0 -> -p Q / Vmin(s) + p; Q < 0 implies Vmin(s) < 0.
    out[neg] = (-p * (q / np.where(v_min < 0.0, v_min, -1.0)) + p)[neg]
    return out


def prefix_weights(n_states: int, kind: str) -> np.ndarray:
    """The weights w_1 .. w_Ns of (4)."""
    if n_states < 1:
        raise ValueError(f"n_states must be >= 1, got {n_states}")
    if kind == "uniform":
        return np.full(n_states, 1.0 / n_states)
    if kind == "ends":
        w = np.zeros(n_states)
        w[0] += 0.5
        w[-1] += 0.5
        return w
    raise ValueError(f"unknown weight kind {kind!r}")


def fit_q(q_regulated: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """fit_Q(a_i) of (4): sum_j w_j * (mean of the j largest Q'(., a_i)).

    Args:
        q_regulated: ``(n_states, n_actions)`` regulated table Q'.
        weights: ``(n_states,)`` w_j.
    Returns:
        ``(n_actions,)`` fit_Q.
    """
    n_states = q_regulated.shape[0]
    if weights.shape != (n_states,):
        raise ValueError(f"weights must have shape ({n_states},), got {weights.shape}")
    sorted_desc = -np.sort(-q_regulated, axis=0)  # Q'_s(k, a_i): column-wise high to low
    prefix_means = np.cumsum(sorted_desc, axis=0) / np.arange(1, n_states + 1)[:, None]
    return weights @ prefix_means


def fit_u(uses: np.ndarray) -> np.ndarray:
    """fit_u(a_i) of (5): the action's share of all uses in this generation's learning.

    If no action was used at all (impossible in a run, since every trial takes a step),
    every share is 0.
    """
    uses = np.asarray(uses, dtype=np.float64)
    total = uses.sum()
    return uses / total if total > 0 else np.zeros_like(uses)


def fitness(
    q: np.ndarray,
    uses: np.ndarray,
    *,
    p: float,
    k_f: float,
    weights: str = "uniform",
    state_mask: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """fit(a_i) = fit_Q(a_i) + k_f fit_u(a_i), equation (6).

    Args:
        q: ``(n_states, n_actions)`` Q-table, states flattened (interior x exterior).
        uses: ``(n_actions,)`` N_u(a_i), uses of each action in this generation.
        p: see ``regulate``.
        k_f: weight of fit_u, >= 0.
        weights: kind of w_j (see ``prefix_weights``).
        state_mask: ``(n_states,)`` states that enter (4); None = all.
    Returns:
        ``(fit, fit_Q, fit_u)``, each ``(n_actions,)``.
    """
    if k_f < 0:
        raise ValueError(f"k_f must be >= 0, got {k_f}")
    q = np.asarray(q, dtype=np.float64)
    if state_mask is not None:
        if not state_mask.any():
            raise ValueError("state_mask selects no state")
        q = q[state_mask]
    regulated = regulate(q, p)
    fq = fit_q(regulated, prefix_weights(q.shape[0], weights))
    fu = fit_u(uses)
    return fq + k_f * fu, fq, fu
