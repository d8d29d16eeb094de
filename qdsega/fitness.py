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
from numba import njit


def regulate(q: np.ndarray, p: float) -> np.ndarray:
    """The regulated Q-table Q' of (2) and (3), row by row in one compiled pass (the same
    arithmetic as ``regulate_reference``, so bit for bit its values, in a fraction of the
    time: the arrays of a masked numpy version were a tenth of a minimal arm run).

    Args:
        q: ``(n_states, n_actions)`` Q-table (one row per (interior, exterior) state).
        p: the ratio of reward to penalty, 0 < p < 1.
    Returns:
        ``(n_states, n_actions)`` values in [0, 1]: positive Q in (p, 1], negative in [0, p).
    """
    q = np.ascontiguousarray(q, dtype=np.float64)
    out = np.empty_like(q)
    if q.size:
        _regulate(q, float(p), out)
    return out


@njit(cache=True)
def _regulate(q, p, out):
    for i in range(q.shape[0]):
        v_max = q[i, 0]
        v_min = q[i, 0]
        for j in range(1, q.shape[1]):
            v_max = max(v_max, q[i, j])
            v_min = min(v_min, q[i, j])
        for j in range(q.shape[1]):
            x = q[i, j]
            if x > 0.0:  # (2); Q > 0 implies Vmax(s) > 0
                out[i, j] = (1.0 - p) * (x / v_max) + p
            elif x < 0.0:  # (3); Q < 0 implies Vmin(s) < 0
                out[i, j] = (-p) * (x / v_min) + p
            else:
                out[i, j] = p


def regulate_reference(q: np.ndarray, p: float) -> np.ndarray:
    """``regulate`` written with numpy's arrays (same arguments and values): the definition
    it is tested against."""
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


def fit_q(q_regulated: np.ndarray, weights: np.ndarray, *,
          common: float | None = None) -> np.ndarray:
    """fit_Q(a_i) of (4): sum_j w_j * (mean of the j largest Q'(., a_i)).

    ``common``: a value many entries share (``fitness`` passes p: every entry of a Q of 0,
    as of each state not visited, regulates to it). Where at most a tenth of the entries
    differ from it, only those are sorted, and each column's run of ``common`` is put
    between its larger and smaller values: the same descending column, summed in the
    same order as ``fit_q_reference``'s cumulative sum, so bit for bit its values (the
    paper arm's table has 99 % of its entries at p; sorting all of them was a quarter of a
    minimal run). Otherwise, and without ``common``, numpy sorts every column, as there.

    Args:
        q_regulated: ``(n_states, n_actions)`` regulated table Q'.
        weights: ``(n_states,)`` w_j.
    Returns:
        ``(n_actions,)`` fit_Q.
    """
    n_states = q_regulated.shape[0]
    if weights.shape != (n_states,):
        raise ValueError(f"weights must have shape ({n_states},), got {weights.shape}")
    q = np.ascontiguousarray(q_regulated, dtype=np.float64)
    prefix_means = np.empty_like(q)
    if common is None or q.size == 0 or not _prefix_means_around(q, float(common),
                                                                  prefix_means):
        return fit_q_reference(q, weights)
    return weights @ prefix_means


@njit(cache=True)
def _prefix_means_around(q, common, out):
    # out[k, a]: the mean of the k + 1 largest values of column a, summed high to low as a
    # cumulative sum of the sorted column does; only the values other than ``common`` are
    # sorted. Row by row (the table is row-major): each column's other values are gathered
    # into its own segment of one buffer, larger ones first. False, with ``out`` untouched,
    # where more than a tenth of the entries differ from ``common`` (numpy sorts faster)
    n, m = q.shape
    n_above = np.zeros(m, np.int64)
    n_below = np.zeros(m, np.int64)
    for k in range(n):
        for a in range(m):
            if q[k, a] > common:
                n_above[a] += 1
            elif q[k, a] < common:
                n_below[a] += 1
    start = np.zeros(m + 1, np.int64)
    for a in range(m):
        start[a + 1] = start[a] + n_above[a] + n_below[a]
    if 10 * start[m] > n * m:
        return False
    values = np.empty(start[m])
    fill_above = start[:m].copy()
    fill_below = start[:m] + n_above
    for k in range(n):
        for a in range(m):
            x = q[k, a]
            if x > common:
                values[fill_above[a]] = x
                fill_above[a] += 1
            elif x < common:
                values[fill_below[a]] = x
                fill_below[a] += 1
    for a in range(m):  # each part high to low
        lo, mid, hi = start[a], start[a] + n_above[a], start[a + 1]
        values[lo:mid] = np.sort(values[lo:mid])[::-1]
        values[mid:hi] = np.sort(values[mid:hi])[::-1]
    total = np.zeros(m)
    for k in range(n):
        for a in range(m):
            if k < n_above[a]:
                x = values[start[a] + k]
            elif k < n - n_below[a]:
                x = common
            else:
                x = values[start[a] + n_above[a] + k - (n - n_below[a])]
            total[a] += x
            out[k, a] = total[a] / (k + 1)
    return True


def fit_q_reference(q_regulated: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """``fit_q`` written with numpy's arrays: the definition it is tested against."""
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
    fq = fit_q(regulated, prefix_weights(q.shape[0], weights), common=p)
    fu = fit_u(uses)
    return fq + k_f * fu, fq, fu
