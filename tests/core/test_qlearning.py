"""Q-learning (1) reaches the known optimal Q of a tiny deterministic MDP."""

import subprocess
import sys

import numpy as np
import pytest
from numba import njit

from qdsega import qlearning
from qdsega.layered import Outcome
from qdsega.qlearning import (
    LearningStats,
    boltzmann_choice,
    greedy_episode,
    run_trials,
    specialised_loops,
)

# States 0 (start), 1, 2; action a leads to state NEXT[a]. From 1, action 1 reaches the
# goal (+10, terminal); from 0, action 1 is a penalty (-5, terminal); the rest pay 0.
NEXT = np.array([1, 2, 0])
REWARD = np.array([[0.0, -5.0, 0.0], [0.0, 10.0, 0.0], [0.0, 0.0, 0.0]])
CODE = np.array([[0, 2, 0], [0, 1, 0], [0, 0, 0]])
# Q*: V1 = 10, V0 = 0.9 * 10 = 9; Q*(0,a0) = Q*(1,a0) = 0.9 V1, Q*(.,a2) = 0.9 V0.
Q_STAR = np.array([[9.0, -5.0, 8.1], [9.0, 10.0, 8.1]])


@njit
def _step(data, s, a, s_next, env, rng):
    return data[0][s, a], data[1][s, a], 0, 0


@njit
def _reset(data, env, rng):
    return 0


@njit
def _observe(data, env):
    return 0


KERNELS = (_step, _reset, _observe)


def test_q_learning_converges_to_q_star():
    q = np.zeros((3, 1, 3))
    rng = np.random.default_rng(0)
    stats = run_trials(KERNELS, (REWARD, CODE), q, NEXT, initial=0, n_trials=3000, max_steps=30,
                       alpha=0.5, gamma=0.9, temperature=20.0, env_size=1, rng=rng)
    np.testing.assert_allclose(q[:2, 0], Q_STAR, atol=1e-6)
    assert stats.n_trials == 3000
    assert stats.outcome_counts[Outcome.GOAL] + stats.outcome_counts[Outcome.PENALTY] + \
        stats.outcome_counts[Outcome.STEP_LIMIT] == 3000
    assert stats.uses.sum() == stats.total_steps


def test_greedy_episode_follows_the_optimum():
    q = np.concatenate([Q_STAR, np.zeros((1, 3))])[:, None, :]  # (3 states, 1 exterior, 3)
    ep = greedy_episode(KERNELS, (REWARD, CODE), q, NEXT, initial=0, max_steps=10,
                        env0=np.zeros(1), rng=np.random.default_rng(0))
    assert ep.actions.tolist() == [0, 1] and ep.outcome == Outcome.GOAL


def test_boltzmann_probabilities():
    rng = np.random.default_rng(1)
    row = np.array([0.0, np.log(3.0)])  # T = 1: odds 1 : 3
    picks = np.array([boltzmann_choice(row, 1.0, rng) for _ in range(20_000)])
    assert abs(picks.mean() - 0.75) < 4 * np.sqrt(0.75 * 0.25 / 20_000)


def test_same_generator_state_gives_the_same_learning():
    out = []
    for _ in range(2):
        q = np.zeros((3, 1, 3))
        rng = np.random.default_rng(42)
        run_trials(KERNELS, (REWARD, CODE), q, NEXT, initial=0, n_trials=50, max_steps=5,
                   alpha=0.5, gamma=0.9, temperature=3.0, env_size=1, rng=rng)
        out.append((q, rng.random()))
    np.testing.assert_array_equal(out[0][0], out[1][0])
    assert out[0][1] == out[1][1]  # numba advanced the caller's generator identically


@njit
def _lazy_step(data, s, a, s_next, env, rng):
    if not data[2][s, a]:
        return 0.0, -1, 0, 0  # Outcome.MISSING: not computed yet
    env[0] += 1.0
    return data[0][s, a], data[1][s, a], 0, 0


def test_transitions_computed_on_first_use_give_the_same_learning():
    def provide(data, s, a):
        known = data[2].copy()
        known[s, a] = True
        asked.append((s, a))
        return (data[0], data[1], known)

    results = []
    for known in (np.ones((3, 3), bool), np.zeros((3, 3), bool)):
        asked = []
        q = np.zeros((3, 1, 3))
        rng = np.random.default_rng(7)
        stats = run_trials((_lazy_step, _reset, _observe), (REWARD, CODE, known), q, NEXT,
                           initial=0, n_trials=200, max_steps=6, alpha=0.5, gamma=0.9,
                           temperature=5.0, env_size=1, rng=rng, provide=provide)
        results.append((q, stats.total_reward, stats.total_steps, rng.random(), len(asked)))
    np.testing.assert_array_equal(results[0][0], results[1][0])
    assert results[0][1:4] == results[1][1:4]
    assert results[0][4] == 0 and 0 < results[1][4] <= 6  # each pair asked for once


def _reference_trials(q, n_trials, max_steps, alpha, gamma, temperature, rng):
    """The trial loop written out: every choice recomputes its exps (boltzmann_choice),
    every update is (1) as printed."""
    for _ in range(n_trials):
        s = 0
        for _ in range(max_steps):
            a = boltzmann_choice(q[s, 0], temperature, rng)
            reward, code, s2 = REWARD[s, a], CODE[s, a], NEXT[a]
            target = reward if code != 0 else reward + gamma * q[s2, 0].max()
            q[s, 0, a] = (1.0 - alpha) * q[s, 0, a] + alpha * target
            if code != 0:
                break
            s = s2


def test_the_boltzmann_cache_chooses_and_learns_as_recomputed_exps_do():
    # the compiled loop keeps exp((Q - max) / T) per row and refreshes a row only when its
    # max changes: Q and the generator must end bit for bit where the written-out loop does,
    # from a table at zero (maxima rise) and an optimistic one (maxima fall)
    for temperature, start in ((0.3, 0.0), (3.0, 0.0), (float("inf"), 0.0), (1.0, 20.0)):
        cached, plain = np.full((3, 1, 3), start), np.full((3, 1, 3), start)
        rng_c, rng_p = np.random.default_rng(5), np.random.default_rng(5)
        run_trials(KERNELS, (REWARD, CODE), cached, NEXT, initial=0, n_trials=400,
                   max_steps=30, alpha=0.5, gamma=0.9, temperature=temperature, env_size=1,
                   rng=rng_c)
        _reference_trials(plain, 400, 30, 0.5, 0.9, temperature, rng_p)
        np.testing.assert_array_equal(cached, plain)
        assert rng_c.random() == rng_p.random()


_CACHED_LOOP_SCRIPT = """
import numpy as np
from qdsega.qlearning import run_trials, specialised_loops
from qdsega.subset import build_closed_subset
from qdsega.tasks.legged.config import LeggedConfig
from qdsega.tasks.legged.task import LeggedTask
task = LeggedTask.minimal(LeggedConfig(), (), evaluation_steps=30)
genes = np.array([[0] * 12, [1, 0] * 6, [0, 1] * 6])  # leg states 1 and 2, alternating sides
subset = build_closed_subset(genes[1:], genes[0], task.reach)
q = np.zeros((subset.n_states, task.n_exterior, subset.n_actions))
run_trials(task.kernels(), task.data(subset), q, subset.next_state, initial=0, n_trials=20,
           max_steps=5, alpha=0.5, gamma=0.9, temperature=1.0, env_size=task.env_size,
           rng=np.random.default_rng(0))
stats = specialised_loops(task.kernels()).run_trials_loop.stats
print(sum(stats.cache_hits.values()), sum(stats.cache_misses.values()), float(q.sum()))
"""


def test_a_tasks_trial_loop_is_compiled_once_and_loaded_by_later_processes():
    # numba cannot cache a loop that takes kernels as arguments; the loop specialised for a
    # task's kernels (qdsega.trial_loop) can: the second process loads what the first compiled
    runs = [subprocess.run([sys.executable, "-c", _CACHED_LOOP_SCRIPT], check=True,
                           capture_output=True, text=True).stdout.split() for _ in range(2)]
    hits, misses, total = runs[1]
    assert (int(hits), int(misses)) == (1, 0)
    assert total == runs[0][2] and float(total) != 0.0  # the same learning, and some learning


def test_kernels_from_outside_the_package_get_a_loop_of_their_own():
    # a test's kernels are not cached (an edit to the test would not change the package's
    # cache directory), and each set of kernels has its own loop
    own = specialised_loops(KERNELS)
    assert own is specialised_loops(KERNELS)
    assert own is not specialised_loops((_lazy_step, _reset, _observe))
    assert own.step is _step and own.run_trials_loop.stats.cache_path is None


def test_a_trial_loop_without_the_lines_a_copy_replaces_is_refused(tmp_path, monkeypatch):
    # an edit of trial_loop.py that drops a marked line would leave a copy without its
    # kernels or uncached, silently
    edited = tmp_path / "trial_loop.py"
    edited.write_text(qlearning._LOOP_SOURCE.read_text().replace(qlearning._CACHE_LINE, ""))
    monkeypatch.setattr(qlearning, "_LOOP_SOURCE", edited)
    monkeypatch.setattr(qlearning, "_LOOPS", {})
    with pytest.raises(RuntimeError, match="lacks the lines"):
        specialised_loops(KERNELS)


def test_learning_stats_are_equal_only_where_every_count_is():
    def stats():
        return LearningStats(1.0, 2, np.zeros(3), np.zeros((2, 2)), np.zeros(4), np.zeros(4),
                             np.zeros(5))

    assert stats() == stats()
    for name in ("uses", "visits", "reason_counts"):
        other = stats()
        getattr(other, name).flat[0] = 1
        assert other != stats(), name


@njit
def _guessing_step(data, s, a, s_next, env, rng):
    # data[2][s, a]: 1 known, 0 missing, 2 guessed (the guess: data[3], data[4])
    if data[2][s, a] == 0:
        return 0.0, -1, 0, 0  # Outcome.MISSING
    if data[2][s, a] == 2:
        return data[3][s, a], data[4][s, a], 0, 0
    return data[0][s, a], data[1][s, a], 0, 0


def test_a_guess_of_missing_transitions_changes_nothing_but_the_stops():
    # a right guess lets the loop find its next stop and have it computed in the same
    # batch; a wrong one costs a transition computed ahead; the learning is the same
    def run(guess_kind, look_ahead=1):
        batches = []

        def provide(data, s, a, ahead=()):
            batches.append([(s, a), *ahead])
            known = data[2].copy()
            for s_, a_ in batches[-1]:
                known[s_, a_] = 1
            return (*data[:2], known, *data[3:])

        def guess(data, s, a):
            known = data[2].copy()
            known[s, a] = 2
            return (*data[:2], known, *data[3:])

        wrong = (np.zeros_like(REWARD), np.zeros_like(CODE))  # never terminal, pays 0
        data = (REWARD, CODE, np.zeros((3, 3), np.int64),
                *((REWARD, CODE) if guess_kind == "right" else wrong))
        q = np.zeros((3, 1, 3))
        rng = np.random.default_rng(11)
        stats = run_trials((_guessing_step, _reset, _observe), data, q, NEXT, initial=0,
                           n_trials=300, max_steps=6, alpha=0.5, gamma=0.9, temperature=5.0,
                           env_size=1, rng=rng, provide=provide,
                           guess=None if guess_kind == "none" else guess,
                           look_ahead=look_ahead)
        return q, stats, rng.random(), batches

    plain, right, wrong = run("none"), run("right"), run("wrong")
    # three stops ahead: the copy guesses each stop it meets and goes on
    right3, wrong3 = run("right", look_ahead=3), run("wrong", look_ahead=3)
    for other in (right, wrong, right3, wrong3):
        np.testing.assert_array_equal(other[0], plain[0])
        assert other[1] == plain[1]  # every count: visits and uses feed the fitness
        assert other[2] == plain[2]
    asked = {p for b in plain[3] for p in b}
    assert all(len(b) == 1 for b in plain[3]) and len(plain[3]) == len(asked) >= 4
    assert len(right[3]) < len(plain[3])  # stops saved: a batch of two where guessed right
    assert any(len(b) == 2 for b in wrong[3])
    assert max(len(b) for b in right3[3]) == 4 and len(right3[3]) < len(right[3])
    assert max(len(b) for b in right[3]) == 2
    # right guesses and an exact copy of the generator: the copy meets the real loop's
    # stops, so every batch but the trials' last is full
    assert all(len(b) == 4 for b in right3[3][:-1])
    assert all(len(b) == 2 for b in right[3][:-1])


def test_look_ahead_must_be_positive():
    with pytest.raises(ValueError, match="look_ahead"):
        run_trials((_guessing_step, _reset, _observe), (REWARD, CODE), np.zeros((3, 1, 3)),
                   NEXT, initial=0, n_trials=1, max_steps=1, alpha=0.5, gamma=0.9,
                   temperature=1.0, env_size=1, rng=np.random.default_rng(0), look_ahead=0)
