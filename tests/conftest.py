"""Every test measures the legged references it needs anew: the store of references that
later processes on this machine read (``qdsega.tasks.legged.reference.reference_store``)
goes to a folder of the test's own. And the look-ahead comparison both robots' physics
tests run (``look_ahead_trials``)."""

import numpy as np
import pytest

from qdsega.tasks.legged.reference import REFERENCES_DIR_ENV


@pytest.fixture(autouse=True)
def _own_reference_store(tmp_path_factory, monkeypatch):
    monkeypatch.setenv(REFERENCES_DIR_ENV, str(tmp_path_factory.mktemp("references")))


def _look_ahead_trials(task_for, genes, *, n_trials: int, max_steps: int) -> dict:
    """The same Q-learning trials on ``task_for(simulate_ahead)``'s closed subset of
    ``genes``, without and with the look-ahead (``qlearning.run_trials``' ``guess``):
    ``{ahead: (Q-table, LearningStats, the trials' generator's next number, the size of each
    batch the trials asked for)}``."""
    from qdsega.qlearning import run_trials
    from qdsega.subset import build_closed_subset

    out = {}
    for ahead in (False, True):
        task = task_for(ahead)
        subset = build_closed_subset(genes, task.initial_state, task.reach)
        batches = []

        def provide(data, s, a, ahead=(), task=task, batches=batches):
            batches.append(1 + len(ahead))
            return task.provide(data, s, a, ahead=ahead)

        q = np.zeros((subset.n_states, task.n_exterior, subset.n_actions))
        trials = np.random.default_rng(8)
        stats = run_trials(task.kernels(), task.data(subset), q, subset.next_state, initial=0,
                           n_trials=n_trials, max_steps=max_steps, alpha=0.5, gamma=0.9,
                           temperature=5.0, env_size=task.env_size, rng=trials,
                           provide=provide, guess=task.guess, look_ahead=task.look_ahead)
        out[ahead] = (q, stats, trials.random(), batches)
    return out


@pytest.fixture
def look_ahead_trials():
    return _look_ahead_trials
