"""Gaits run in MuJoCo: the physics reference speed, continuous runs and their videos."""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from qdsega.io import json_text, read_json
from qdsega.layered import LowerAgentReason
from qdsega.sim.rollout import STATE_SPEC
from qdsega.tasks.legged.physics import LeggedPhysics
from qdsega.tasks.legged.simulator import body_delta, torso_pose
from qdsega.tasks.legged.task import broken_mask, keep_broken


def reached(physics: LeggedPhysics, leg_states: np.ndarray) -> np.ndarray:
    """Desired leg states ``(n, 12)`` (1-4) as the body realises them: broken legs keep
    the initial state (``LeggedTask.reach``)."""
    return keep_broken(leg_states, broken_mask(physics.broken_legs),
                       physics.legged.initial_leg_state)


def initial_stance(physics: LeggedPhysics) -> np.ndarray:
    return np.full(12, physics.legged.initial_leg_state, dtype=np.int64)


#: where the references measured on this machine are kept (``ReferenceStore``); the
#: default is beside numba's cache, in a folder of the package's sources
REFERENCES_DIR_ENV = "QDSEGA_REFERENCES_DIR"


class ReferenceStore:
    """References measured by earlier processes, one JSON file each, named by the sha256 of
    the key (``LeggedPhysics.reference_key``), which the file repeats. A measurement is
    deterministic (a step's result does not depend on its batch, tested), so a reference
    read back is the one this process would measure; a file that does not read back, or
    whose key differs, is measured again and rewritten. Written through a unique temporary
    file: two processes measuring the same body write the same bytes."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)

    def _path(self, key: str) -> Path:
        return self.root / f"{hashlib.sha256(key.encode()).hexdigest()[:24]}.json"

    #: what a stored reference must hold to be read back
    FIELDS = ("kind", "source", "targets", "poses", "distance_per_step", "lateral_per_step",
              "heading_deg", "minimal_distance_per_step")

    def load(self, key: str) -> dict[str, Any] | None:
        try:
            stored = read_json(self._path(key))
            if stored["key"] != key or any(f not in stored["reference"] for f in self.FIELDS):
                return None
            ref = dict(stored["reference"])
            ref["targets"] = np.array(ref["targets"], dtype=np.int64)
            ref["poses"] = np.array(ref["poses"], dtype=np.float64)
            return ref
        except (OSError, ValueError, KeyError, TypeError):
            return None

    def save(self, key: str, reference: dict[str, Any]) -> None:
        """Keep ``reference``; where it cannot be written, nothing is kept (and no
        temporary file is left)."""
        tmp = None
        try:
            text = json_text({"key": key, "reference": reference}, indent=None)
            self.root.mkdir(parents=True, exist_ok=True)
            with tempfile.NamedTemporaryFile("w", dir=self.root, suffix=".tmp",
                                             delete=False) as fh:
                tmp = fh.name
                fh.write(text)
            os.replace(tmp, self._path(key))
        except (OSError, TypeError, ValueError):
            if tmp is not None:
                Path(tmp).unlink(missing_ok=True)


def reference_store() -> ReferenceStore:
    """``$QDSEGA_REFERENCES_DIR`` where set, else ``$XDG_CACHE_HOME`` (or ``~/.cache``)
    ``/qdsega/references``, in a folder of the sources' digest: an edit of any source
    measures anew."""
    from qdsega.numba_cache import package_digest

    where = os.environ.get(REFERENCES_DIR_ENV)
    base = Path(where) if where else \
        Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "qdsega" / "references"
    return ReferenceStore(base / package_digest())


def farthest_walking(physics: LeggedPhysics, gaits: list[np.ndarray], n_continuous: int
                     ) -> tuple[tuple[int, dict[str, Any]] | None, int]:
    """Of the gaits (desired leg states ``(n, 12)`` each, reached), the one that walks
    farthest in one continuous simulation: each is chained on cached steps from the initial
    stance, and of those that stand the ``n_continuous`` that go farthest (ties: the first
    given) are run continuously. Returns ``(index, continuous run)`` of the farthest that
    stands there (None if none does) and how many stood on cached steps."""
    start = initial_stance(physics)
    standing = []
    for k, legs in enumerate(gaits):
        run = physics.chain(legs, start)
        if run["stopped_at"] is None:
            standing.append((float(run["poses"][-1, 0]), k))
    farthest = [k for _, k in sorted(standing, key=lambda c: (-c[0], c[1]))[:n_continuous]]
    found = best_continuous(physics, [gaits[k] for k in farthest],
                            lambda poses: float(poses[-1, 0]))
    return (None if found is None else (farthest[found[0]], found[1])), len(standing)


def best_continuous(physics: LeggedPhysics, gaits: list[np.ndarray],
                    value: Callable[[np.ndarray], float]
                    ) -> tuple[int, dict[str, Any], float] | None:
    """Each gait (reached desired states ``(n, 12)``) run continuously; of those that walk
    (no tumble, no lower-agent failure), ``(index, run, value)`` of the one whose poses
    ``(n + 1, 3)`` have the highest ``value`` (ties: the first), None if none walks."""
    best = None
    for k, legs in enumerate(gaits):
        run = continuous_run(physics, legs)
        if run["stopped_at"] is None:
            v = value(run["poses"])
            if best is None or v > best[2]:
                best = (k, run, v)
    return best


def intact_optimum(physics: LeggedPhysics) -> np.ndarray:
    """The intact body's minimal optimum (``gait.scripted_gait``, a gait that drives in
    every step) over the trial, with this body's broken legs held: a start of the climb."""
    from qdsega.tasks.legged.gait import scripted_gait
    from qdsega.tasks.legged.task import LeggedTask

    n = physics.evaluation_steps
    return reached(physics, scripted_gait(LeggedTask.minimal(physics.legged, (),
                                                             evaluation_steps=n)))


def reference_gait(physics: LeggedPhysics) -> dict[str, Any]:
    """The physics reference speed of this body: the farthest gait found that walks in
    MuJoCo, run as one continuous simulation (``kind`` "measured").

    Three sources, each judged by one continuous simulation of its farthest gaits on
    cached steps (``farthest_walking``): the minimal model's balanced optimal family
    (``gait.balanced_gaits``, its 4 farthest), the wider search of periodic gaits
    (``search.search_reference``), and a hill climb over periodic gaits in physics
    (``search.climb_reference``) from the better of those two and from the intact body's
    minimal optimum with this body's broken legs held (a gait that drives in every step).
    The reference is the farthest there without a tumble or a lower-agent failure, and says
    where it came from (``source``). The minimal model's bound for this body stays beside
    it (``minimal_distance_per_step``): in physics it is no bound, as the minimal model's
    step grows with the number of drivers and a foot's stroke does not (legs 1, 3 broken:
    0.040 m in the minimal model, 0.0544 m found in physics).

    Raises:
        ValueError: no gait found stands in physics (the command line says so in a line).
    """
    from qdsega.tasks.legged.gait import balanced_gaits
    from qdsega.tasks.legged.search import PERIOD, climb_reference, search_reference
    from qdsega.tasks.legged.task import LeggedTask

    cfg = physics.config
    n = physics.evaluation_steps
    minimal = LeggedTask.minimal(physics.legged, physics.broken_legs, evaluation_steps=n)
    bound = minimal.optimal_distance_per_step()
    family = [reached(physics, targets) for _, targets in balanced_gaits(minimal, n)]
    found, standing = farthest_walking(physics, family, 4)
    best = None if found is None else (family[found[0]], found[1]["poses"])
    search = search_reference(physics, n_physics=cfg.reference_search_physics,
                              n_continuous=cfg.reference_search_continuous)
    source = "minimal optimal family"
    if search["targets"] is not None and (best is None or search["poses"][-1, 0] >
                                          best[1][-1, 0]):
        best, source = (search["targets"], search["poses"]), "search"
    intact = intact_optimum(physics)
    starts = {"intact minimal optimum": intact}
    if best is not None and not np.array_equal(best[0], intact):
        starts = {source: best[0], **starts}
    climb = climb_reference(physics, list(starts.values()),
                            max_iterations=cfg.reference_climb_iterations,
                            n_continuous=cfg.reference_climb_continuous)
    if climb["targets"] is not None and (best is None or climb["poses"][-1, 0] >
                                         best[1][-1, 0]):
        best, source = (climb["targets"], climb["poses"]), "climb"
    ref: dict[str, Any] = {
        "kind": "measured", "minimal_distance_per_step": bound, "family_size": len(family),
        "family_fallen": len(family) - standing,
        "search": {k: v for k, v in search.items() if k not in ("targets", "poses")},
        "climb": {"start_names": list(starts),
                  **{k: v for k, v in climb.items() if k not in ("targets", "poses")}}}
    if best is None:
        raise ValueError(f"no gait found stands in physics with legs "
                         f"{', '.join(map(str, physics.broken_legs)) or 'none'} broken: this "
                         f"body has no physics reference")
    end = best[1][-1]
    ref.update(source=source, targets=best[0], poses=best[1],
               period=best[0][:PERIOD].T.tolist(),  # each leg's states over a period, legs 1-12
               distance_per_step=float(end[0]) / n, lateral_per_step=float(end[1]) / n,
               heading_deg=float(np.degrees(end[2])))
    return ref


def continuous_run(physics: LeggedPhysics, leg_states: np.ndarray, *,
                   keep_states: bool = False, stop_at_tumble: bool = True) -> dict[str, Any]:
    """The desired leg states ``(n, 12)`` (1-4) as one continuous MuJoCo simulation.

    Each step starts where the last one ended (not from a settled stance, as cached steps
    do); the torso's poses after each step are measured relative to the settled initial
    stance, so they compare with ``LeggedPhysics.chain``. Returns the poses, the step it
    stopped at (a tumble or the lower agents' failure; None if neither) and, with
    ``keep_states``, every physics state. A step that tumbles ends where the support rule
    saw the fall, or with ``stop_at_tumble=False`` at the step's own end (a video shows the
    fall).
    """
    sim = physics.simulator
    legs = reached(physics, leg_states)
    before = initial_stance(physics)
    state = physics.rest_state(before)
    origin = torso_pose(state, sim.root_qpos)
    poses = [np.zeros(3)]
    trajectory = [state[None]]
    stopped = None
    for k, after in enumerate(legs):
        res = sim.simulate(state[None], before[None], after[None], keep_states=keep_states,
                           stop_at_tumble=stop_at_tumble, rule="continuous")[0]
        state = res.end_state
        poses.append(np.array(body_delta(origin, torso_pose(state, sim.root_qpos))))
        if keep_states:
            trajectory.append(res.states)
        if res.tumbled or res.reason != LowerAgentReason.REACHED:
            stopped = k + 1
            break
        before = after
    out = {"poses": np.array(poses), "stopped_at": stopped}
    if keep_states:
        out["states"] = np.concatenate(trajectory)
    return out


def episode_frames(physics: LeggedPhysics, leg_states: np.ndarray, renderer, *,
                   fps: float = 25.0) -> tuple[list[np.ndarray], float]:
    """Frames of the desired leg states ``(n, 12)`` run continuously in MuJoCo.

    Returns the frames and their true rate (a whole number of physics steps per frame,
    nearest to ``fps``), so that the video plays in real time.
    """
    run = continuous_run(physics, leg_states, keep_states=True, stop_at_tumble=False)
    model = physics.model
    data = mujoco.MjData(model)
    every = max(1, round(1.0 / (fps * model.opt.timestep)))
    frames = []
    for row in run["states"][::every]:
        mujoco.mj_setState(model, data, row, STATE_SPEC)
        mujoco.mj_forward(model, data)
        frames.append(renderer.render(data))
    return frames, 1.0 / (every * model.opt.timestep)
