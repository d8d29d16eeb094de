"""A learned greedy policy as a plain file: the closed subset's states and actions and the
Q-table, so it can be run again, on the same backend or another (``compare_models``).

``episodes/genNNN.policy.npz`` (no pickle) holds ``states`` ``(n_states, n_state_dims)``,
``actions`` ``(n_actions, n_genes)``, ``next_state`` ``(n_actions,)`` and ``q``
``(n_states, n_exterior, n_actions)``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from qdsega.io import read_npz, write_npz
from qdsega.subset import ClosedSubset


def policy_path(run_dir: Path, generation: int) -> Path:
    return Path(run_dir) / "episodes" / f"gen{generation:03d}.policy.npz"


def save_policy(path: Path, subset: ClosedSubset, q: np.ndarray) -> None:
    write_npz(path, {"states": subset.states, "actions": subset.actions,
                     "next_state": subset.next_state, "q": q})


def load_policy(path: Path) -> tuple[ClosedSubset, np.ndarray]:
    """The policy's closed subset (copies unknown: one each) and its Q-table."""
    data = read_npz(path)
    n = data["actions"].shape[0]
    subset = ClosedSubset(data["actions"], np.arange(n), np.ones(n, dtype=np.int64),
                          data["states"], data["next_state"])
    return subset, data["q"]
