"""The compiled trial loop's source, specialised for each task's kernels.

numba cannot cache a function that takes compiled functions as arguments, so a generic loop
over ``(step, reset, observe)`` would be compiled again in every process (most of a small
run's time). ``qdsega.qlearning`` instead writes a copy of this file for each set of kernels
with the line marked ``SPECIALISE`` replaced by their imports, in numba's cache directory
(``qdsega.numba_cache``: one directory per version of the package's sources), and compiles
the copy's functions with ``cache=True``: a later process loads them. This file itself is
never imported; the kernels' contract is in ``qdsega.qlearning``.
"""

import numpy as np
from numba import njit

from qdsega.layered import CONTINUE, MISSING, STEP_LIMIT
from qdsega.qlearning import cached_boltzmann_choice, cached_q_update

CACHE = False  # SPECIALISE_CACHE: True in a copy whose kernels numba can cache
step = reset = observe = None  # SPECIALISE: the task's kernels


@njit(cache=CACHE)
def run_trials_loop(
    data, q, visits, uses, outcome_counts, outcome_steps, reason_counts, next_state, initial,
    n_trials, max_steps, alpha, gamma, temperature, env, rng, cursor, acc, top, weight,
    cumulative,
):
    """The trial loop; returns True when it stopped at a transition the task must provide.

    ``cursor`` = [trial, steps so far in it, s, e, pending action or -1] and ``acc`` =
    [total reward, total steps] carry the loop's state across such stops, so that a resumed
    loop draws exactly the random numbers an uninterrupted one would. ``top`` and ``weight``
    are the Boltzmann cache of ``q`` (``boltzmann_weights``): an action choice then costs
    additions instead of one exp per action.
    """
    while cursor[0] < n_trials:
        if cursor[1] == 0 and cursor[4] < 0:  # a new trial
            cursor[3] = reset(data, env, rng)
            cursor[2] = initial
        outcome = STEP_LIMIT
        while cursor[1] < max_steps:
            s = cursor[2]
            e = cursor[3]
            if cursor[4] >= 0:  # the action a stop left pending (an if statement: numba
                a = cursor[4]  # does not cache this loop with a conditional expression here)
            else:
                a = cached_boltzmann_choice(weight[s, e], cumulative, rng)
            s2 = next_state[a]
            reward, code, e2, reason = step(data, s, a, s2, env, rng)
            if code == MISSING:
                cursor[4] = a
                return True
            cursor[4] = -1
            reason_counts[reason] += 1
            terminal = code != CONTINUE
            cached_q_update(q, s, e, a, reward, s2, e2, terminal, alpha, gamma, temperature,
                            top, weight)
            visits[s, e] += 1
            uses[a] += 1
            acc[0] += reward
            cursor[1] += 1
            if terminal:
                outcome = code
                break
            cursor[2] = s2
            cursor[3] = e2
        acc[1] += cursor[1]
        outcome_counts[outcome] += 1
        outcome_steps[outcome] += cursor[1]
        cursor[0] += 1
        cursor[1] = 0
    return False


@njit(cache=CACHE)
def greedy_loop(data, q, next_state, initial, max_steps, env, rng, actions, exts, rewards,
                envs):
    """argmax-Q steps from ``initial``: (steps taken, last outcome code, last state)."""
    e = observe(data, env)
    s = initial
    envs[0] = env
    exts[0] = e
    for k in range(max_steps):
        a = np.argmax(q[s, e])
        reward, code, e2, _ = step(data, s, a, next_state[a], env, rng)
        if code == MISSING:
            actions[k] = a  # where it stopped: (s, a) is the transition to provide
            return k, code, s
        actions[k] = a
        rewards[k] = reward
        envs[k + 1] = env
        exts[k + 1] = e2
        if code != CONTINUE:
            return k + 1, code, s
        s = next_state[a]
        e = e2
    return max_steps, STEP_LIMIT, s
