"""The second start of a cached legged step (``LeggedPhysicsConfig.cached_starts``).

Where the step before decides whether a step falls (friction holds the planted legs' joints
off their settled angles; issue 12), a step that stands from its settled stance is judged
again from where one step from the initial stance into that stance left the robot.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from qdsega.layered import LowerAgentReason
from qdsega.sim.cache import transition_key


def not_in(known: dict[bytes, Any], leg_states: list[np.ndarray]) -> dict[bytes, np.ndarray]:
    """The stances of ``leg_states`` (rows 1-4) whose keys ``known`` lacks, once each, in
    the order given (the cache's rows must not follow the hash seed)."""
    todo: dict[bytes, np.ndarray] = {}
    for st in leg_states:
        k = transition_key(st)
        if k not in known and k not in todo:
            todo[k] = st
    return todo


def stood(res: Any) -> bool:
    """A simulated step (``simulator.Transition``) that neither tumbled nor failed."""
    return not res.tumbled and res.reason == LowerAgentReason.REACHED


def arrive(physics: Any, leg_states: list[np.ndarray]) -> None:
    """Simulate on ``physics`` (a ``LeggedPhysics``) one step from the initial stance into
    every stance of ``leg_states`` (rows 1-4) not arrived at yet, under the continuous rule,
    and keep where it left the robot in ``physics.arrivals`` (None where it fell)."""
    from qdsega.tasks.legged.reference import initial_stance

    todo = not_in(physics.arrivals, leg_states)
    if not todo:
        return
    start = initial_stance(physics)
    n = len(todo)
    results = physics.simulator.simulate(np.repeat(physics.rest_state(start)[None], n, axis=0),
                                         np.repeat(start[None], n, axis=0),
                                         np.array(list(todo.values())), rule="continuous")
    for k, res in zip(todo, results, strict=True):
        physics.arrivals[k] = res.end_state if stood(res) else None


def worse_from_arrivals(physics: Any, before: np.ndarray, after: np.ndarray,
                        results: list[Any]) -> dict[int, tuple[bool, LowerAgentReason]]:
    """The verdicts (tumbled, the lower agents' answer) by index of the steps of
    ``results`` that stand from their settled stance and not from where one step from
    the initial stance into that stance left the robot (``arrive``; a stance whose
    arrival fell has no second start): there a tumble or the lower agents' failure."""
    standing = [i for i, r in enumerate(results) if stood(r)]
    arrive(physics, [before[i] for i in standing])
    starts = {i: physics.arrivals[transition_key(before[i])] for i in standing}
    again = [i for i in standing if starts[i] is not None]
    if not again:
        return {}
    redo = physics.simulator.simulate(np.stack([starts[i] for i in again]), before[again],
                                      after[again])
    return {i: (r.tumbled, r.reason) for i, r in zip(again, redo, strict=True)
            if not stood(r)}
