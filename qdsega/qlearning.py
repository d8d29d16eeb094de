"""The learning dynamics: Q-learning (1) with Boltzmann roulette action choice, compiled.

The trial loop knows no robot. A task supplies three compiled (numba ``njit``) kernels
that share one ``data`` record (a ``typing.NamedTuple`` of arrays and numbers, read by
name) and a float ``env`` vector (the continuous part of the world the Q-table only sees
through the exterior state, e.g. the obstacle's phase or the robot's pose):

* ``reset(data, env, rng) -> exterior``: put ``env`` at a trial's start, return its
  exterior state;
* ``observe(data, env) -> exterior``: the exterior state of ``env``;
* ``step(data, s, a, s_next, env, rng) -> (reward, outcome, exterior_next, reason)``:
  carry out action ``a`` from interior state ``s`` (its target is ``s_next``), update
  ``env``, and report the reward, an ``Outcome`` code and the lower agents' answer, a
  ``LowerAgentReason`` code (``qdsega.layered``; ``REACHED`` unless the outcome is
  ``LOWER_AGENT_PENALTY``).

The Q-table is ``q[interior, exterior, action]``. Random numbers come from the one
``numpy.random.Generator`` of the run, passed in (numba advances its state in place).
"""

from __future__ import annotations

import copy
import hashlib
import importlib.util
import os
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, fields
from pathlib import Path
from types import ModuleType

import numpy as np
from numba import njit

from qdsega import numba_cache
from qdsega.layered import MISSING, LowerAgentReason, Outcome

N_OUTCOMES = int(Outcome.STEP_LIMIT) + 1  # MISSING is never counted
N_REASONS = len(LowerAgentReason)


@njit(cache=True)
def boltzmann_choice(q_row: np.ndarray, temperature: float, rng: np.random.Generator) -> int:
    """Roulette selection with probabilities proportional to exp(Q(s, a) / T)."""
    n = q_row.shape[0]
    top = q_row.max()
    weights = np.empty(n)
    for i in range(n):  # each weight as the trial loop's cache holds it (_refresh_row)
        weights[i] = np.exp((q_row[i] - top) / temperature)
    return cached_boltzmann_choice(weights, np.empty(n), rng)


@njit(cache=True)
def boltzmann_weights(q: np.ndarray, temperature: float, top: np.ndarray,
                      weight: np.ndarray) -> None:
    """Fill the Boltzmann cache of ``q`` ``(n_states, n_exterior, n_actions)``: ``top[s, e]``
    the row's max and ``weight[s, e, a] = exp((Q(s, e, a) - top) / T)``, the very numbers
    ``boltzmann_choice`` computes, so choices from the cache are the same bit for bit."""
    for s in range(q.shape[0]):
        for e in range(q.shape[1]):
            _refresh_row(q, s, e, temperature, top, weight)


@njit(cache=True)
def _refresh_row(q: np.ndarray, s: int, e: int, temperature: float, top: np.ndarray,
                 weight: np.ndarray) -> None:
    row = q[s, e]
    t = row.max()
    top[s, e] = t
    for i in range(row.shape[0]):
        # an entry at the row's max weighs exp(0) = 1 exactly: most entries of a young
        # table are (Q = 0 everywhere in a state not visited), and exp was most of the
        # cache's making (0.45 s of a minimal arm run)
        d = row[i] - t
        weight[s, e, i] = 1.0 if d == 0.0 else np.exp(d / temperature)


@njit(cache=True)
def cached_boltzmann_choice(weight_row: np.ndarray, cumulative: np.ndarray,
                            rng: np.random.Generator) -> int:
    """``boltzmann_choice`` from the row's cached weights (same sums, same order, same pick)."""
    n = weight_row.shape[0]
    total = 0.0
    for i in range(n):
        total += weight_row[i]
        cumulative[i] = total
    u = rng.random() * total
    for i in range(n):
        if u < cumulative[i]:
            return i
    return n - 1


@njit(cache=True)
def cached_q_update(q: np.ndarray, s: int, e: int, a: int, reward: float, s2: int, e2: int,
                    terminal: bool, alpha: float, gamma: float, temperature: float,
                    top: np.ndarray, weight: np.ndarray) -> None:
    """Equation (1): Q(s,a) <- (1 - alpha) Q(s,a) + alpha (r + gamma max_a' Q(s',a')), and the
    Boltzmann cache kept in step: one weight changes unless the row's max does, and then the
    row is refreshed.

    A terminal step (goal, penalty) has no successor: its target is the reward alone.
    """
    target = reward
    if not terminal:
        target += gamma * top[s2, e2]  # the row's max, as q[s2, e2].max()
    old = q[s, e, a]
    new = (1.0 - alpha) * old + alpha * target
    q[s, e, a] = new
    if new > top[s, e] or (old == top[s, e] and new < old):
        _refresh_row(q, s, e, temperature, top, weight)
    else:
        weight[s, e, a] = np.exp((new - top[s, e]) / temperature)


#: the trial loop's source (``qdsega.trial_loop``), and its two lines a copy replaces
_LOOP_SOURCE = Path(__file__).with_name("trial_loop.py")
_KERNELS_LINE = "step = reset = observe = None  # SPECIALISE: the task's kernels\n"
_CACHE_LINE = "CACHE = False  # SPECIALISE_CACHE: True in a copy whose kernels numba can cache\n"
_LOOPS: dict[tuple, ModuleType] = {}  # the loops of this process, by kernels


def _kernel_import(kernel: Callable) -> str | None:
    """``from M import N`` for a kernel that a cached loop may call: a module-level function
    of this package, so that the package's cache directory changes when its file does."""
    module, name = getattr(kernel, "__module__", ""), getattr(kernel, "__name__", "")
    if module.startswith("qdsega.") and getattr(sys.modules.get(module), name, None) is kernel:
        return f"from {module} import {name}"
    return None


def specialised_loops(kernels: tuple) -> ModuleType:
    """The trial and greedy loops (``run_trials_loop``, ``greedy_loop``) compiled for the
    task's ``(step, reset, observe)``: a copy of ``qdsega.trial_loop`` that imports them,
    written once into numba's cache directory and compiled with ``cache=True``, so a later
    process loads it instead of compiling. Kernels defined elsewhere (a test's) get an
    uncached copy, compiled in this process."""
    if kernels in _LOOPS:
        return _LOOPS[kernels]
    source = _LOOP_SOURCE.read_text()
    if _KERNELS_LINE not in source or _CACHE_LINE not in source:  # an edit of trial_loop.py
        raise RuntimeError(f"{_LOOP_SOURCE} lacks the lines a specialised copy replaces")
    imports = [_kernel_import(k) for k in kernels]
    folder = numba_cache.loops_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        folder = None
    if all(imports) and folder is not None:
        lines = "".join(f"{imp} as {role}\n" for imp, role in
                        zip(imports, ("step", "reset", "observe"), strict=True))
        source = source.replace(_KERNELS_LINE, lines).replace(_CACHE_LINE, "CACHE = True\n")
        digest = hashlib.sha256(source.encode()).hexdigest()[:16]
        path = folder / f"trial_loop_{digest}.py"
        # an unchanged copy is not rewritten: it keeps its time stamp, which numba checks
        if not path.exists() or path.read_text() != source:
            with tempfile.NamedTemporaryFile("w", dir=folder, suffix=".tmp",
                                             delete=False) as tmp:
                tmp.write(source)
            os.replace(tmp.name, path)
        name = f"qdsega._trial_loop_{digest}"
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    else:
        module = ModuleType("qdsega._trial_loop_uncached")
        exec(compile(source, str(_LOOP_SOURCE), "exec"), module.__dict__)  # noqa: S102
        module.step, module.reset, module.observe = kernels  # read when first compiled
    _LOOPS[kernels] = module
    return module


@dataclass(eq=False)
class LearningStats:
    """What one generation's learning trials did (equal: every count the same)."""

    total_reward: float
    total_steps: int
    uses: np.ndarray  # (n_actions,) N_u of (5)
    visits: np.ndarray  # (n_states, n_exterior) visits in this generation
    outcome_counts: np.ndarray  # (N_OUTCOMES,) trials per Outcome (STEP_LIMIT included)
    outcome_steps: np.ndarray  # (N_OUTCOMES,) steps of the trials with each outcome
    reason_counts: np.ndarray  # (N_REASONS,) steps per lower agents' answer (LowerAgentReason)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, LearningStats):
            return NotImplemented
        return all(np.array_equal(getattr(self, f.name), getattr(other, f.name))
                   for f in fields(self))

    __hash__ = None  # mutable arrays: not a dict key

    @property
    def gain(self) -> float:
        """The paper's gain: total reward / total steps of the generation (3.1.3)."""
        return self.total_reward / self.total_steps if self.total_steps else 0.0

    @property
    def n_trials(self) -> int:
        return int(self.outcome_counts.sum())

    def rate(self, outcome: Outcome) -> float:
        return float(self.outcome_counts[outcome]) / max(self.n_trials, 1)

    def mean_steps(self, outcome: Outcome) -> float:
        n = self.outcome_counts[outcome]
        return float(self.outcome_steps[outcome]) / n if n else float("nan")


def run_trials(
    kernels: tuple, data: tuple, q: np.ndarray, next_state: np.ndarray, *, initial: int,
    n_trials: int, max_steps: int, alpha: float, gamma: float, temperature: float,
    env_size: int, rng: np.random.Generator,
    provide: Callable[..., tuple] | None = None,
    guess: Callable[[tuple, int, int], tuple | None] | None = None,
    look_ahead: int = 1,
) -> LearningStats:
    """Run ``n_trials`` Q-learning trials in place on ``q`` ``(n_states, n_exterior, n_actions)``.

    Every trial starts from interior state ``initial`` and ends at the goal, at a penalty
    (task or lower agent), or after ``max_steps`` steps. A step kernel may answer
    ``Outcome.MISSING`` for a transition it has not got yet (physics computed on first
    use): the loop stops there, ``provide(data, s, a)`` returns the data with it, and the
    loop resumes where it stopped, so the result does not depend on when transitions are
    computed.

    ``guess(data, s, a)`` (optional) returns the data with a guess of the missing (s, a)
    filled in, or None. The loop is then run on a copy of its state with the guess to its
    next stop (s', a'), and ``provide(data, s, a, ahead=[(s', a')])`` computes both in one
    batch: where the guess was right, the real loop passes (s', a') without stopping. With
    ``look_ahead`` > 1 the copy goes on the same way, guessing each stop it meets, to at most
    ``look_ahead`` stops ahead, all computed in the one batch. Only copies see the guesses;
    the learning is the same bit for bit with or without them.
    """
    if look_ahead < 1:
        raise ValueError(f"look_ahead must be >= 1, got {look_ahead}")
    n_states, n_ext, n_actions = q.shape
    if next_state.shape != (n_actions,):
        raise ValueError("next_state must have one entry per action")
    visits = np.zeros((n_states, n_ext), dtype=np.int64)
    uses = np.zeros(n_actions, dtype=np.int64)
    counts = np.zeros(N_OUTCOMES, dtype=np.int64)
    steps = np.zeros(N_OUTCOMES, dtype=np.int64)
    reasons = np.zeros(N_REASONS, dtype=np.int64)
    env = np.zeros(env_size)
    cursor = np.array([0, 0, initial, 0, -1], dtype=np.int64)
    acc = np.zeros(2)
    top = np.empty((n_states, n_ext))
    weight = np.empty(q.shape)
    boltzmann_weights(q, temperature, top, weight)  # q changes only in the loop from here
    cumulative = np.empty(n_actions)
    loop = specialised_loops(kernels).run_trials_loop
    state = (q, visits, uses, counts, steps, reasons, env, cursor, acc, top, weight)
    copies = None  # the look-ahead's copy of ``state``, made once and refilled at each stop
    rng2 = None  # and of the generator
    while loop(data, q, visits, uses, counts, steps, reasons, next_state, initial, n_trials,
               max_steps, alpha, gamma, temperature, env, rng, cursor, acc, top, weight,
               cumulative):
        if provide is None:
            raise RuntimeError("a step kernel asked for a transition and no provider was given")
        s, a = int(cursor[2]), int(cursor[4])
        guessed = guess(data, s, a) if guess is not None else None
        if guessed is None:
            data = provide(data, s, a)
            continue
        # refilled, not allocated: the arm's Q-table and its weights are 13 MB, and fresh
        # arrays of that size cost their page faults at every stop
        if copies is None:
            copies = tuple(np.empty_like(x) for x in state)
        for dst, src in zip(copies, state, strict=True):
            np.copyto(dst, src)
        q2, visits2, uses2, counts2, steps2, reasons2, env2, cursor2, acc2, top2, weight2 = copies
        if rng2 is None:
            rng2 = copy.deepcopy(rng)
        else:  # refilled, as the copies are: a deep copy a stop cost 50 us
            rng2.bit_generator.state = rng.bit_generator.state
        ahead: list[tuple[int, int]] = []
        # the copy resumes where it stopped, each time with the stop it met guessed too
        while loop(guessed, q2, visits2, uses2, counts2, steps2, reasons2, next_state,
                   initial, n_trials, max_steps, alpha, gamma, temperature, env2, rng2, cursor2,
                   acc2, top2, weight2, cumulative):
            stop = (int(cursor2[2]), int(cursor2[4]))
            if stop == (s, a) or stop in ahead:
                break
            ahead.append(stop)
            if len(ahead) == look_ahead:
                break
            guessed = guess(guessed, *stop)
            if guessed is None:
                break
        data = provide(data, s, a, ahead=ahead) if ahead else provide(data, s, a)
    return LearningStats(float(acc[0]), int(acc[1]), uses, visits, counts, steps, reasons)


@dataclass
class Episode:
    """A greedy episode: argmax-Q actions from the initial state and a given ``env``."""

    actions: np.ndarray  # (n_steps,) action indices
    rewards: np.ndarray  # (n_steps,)
    exterior: np.ndarray  # (n_steps + 1,) exterior state before each step, and at the end
    env: np.ndarray  # (n_steps + 1, env_size) env before each step, and at the end
    outcome: Outcome


def greedy_episode(
    kernels: tuple, data: tuple, q: np.ndarray, next_state: np.ndarray, *, initial: int,
    max_steps: int, env0: np.ndarray, rng: np.random.Generator,
    provide: Callable[[tuple, int, int], tuple] | None = None, return_data: bool = False,
) -> Episode | tuple[Episode, tuple]:
    """Follow argmax Q (ties: the lowest action index) for at most ``max_steps`` steps.

    A missing transition is provided (see ``run_trials``) and the episode is run again from
    its start; it is deterministic, so nothing changes but the time it takes. With
    ``return_data`` the kernels' data the episode ended with (every transition it needed
    provided) comes back too: ``(episode, data)``.
    """
    loop = specialised_loops(kernels).greedy_loop
    while True:
        env = np.array(env0, dtype=np.float64)
        actions = np.zeros(max_steps, dtype=np.int64)
        rewards = np.zeros(max_steps)
        exts = np.zeros(max_steps + 1, dtype=np.int64)
        envs = np.zeros((max_steps + 1, env.size))
        n, code, stopped_at = loop(data, q, next_state, initial, max_steps, env, rng, actions,
                                   exts, rewards, envs)
        if code != MISSING:
            episode = Episode(actions[:n], rewards[:n], exts[: n + 1], envs[: n + 1],
                              Outcome(code))
            return (episode, data) if return_data else episode
        if provide is None:
            raise RuntimeError("a step kernel asked for a transition and no provider was given")
        data = provide(data, int(stopped_at), int(actions[n]))
