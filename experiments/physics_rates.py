"""The physics rates of ``experiments.benchmark``: the mj_step rate of each robot's
transition evaluation against plain ``mujoco.rollout`` on the same model, states, setpoints
and step counts, MuJoCo's own timers per stage of a step, render speed and the support
check's cost. Never timed in unit tests.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any


def mujoco_timers(model, initial, control) -> dict:
    """MuJoCo's own timers (``data.timer``) over one plain loop of ``mj_step``: microseconds
    a physics step per stage (step, forward and its position, collision, constraint,
    velocity, actuation; advance), from the states ``initial`` ``(n, nstate)``
    with the setpoints ``control`` ``(n, k, nu)``."""
    import mujoco

    data = mujoco.MjData(model)
    steps = 0
    start = time.perf_counter()
    for x, ctrl in zip(initial, control, strict=True):
        mujoco.mj_setState(model, data, x, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        for u in ctrl:
            data.ctrl[:] = u
            mujoco.mj_step(model, data)
        steps += len(ctrl)
    wall = time.perf_counter() - start
    out = {"python_loop_us": round(wall / steps * 1e6, 2)}
    for name in ("STEP", "FORWARD", "POSITION", "POS_KINEMATICS", "POS_INERTIA",
                 "POS_COLLISION", "COL_BROAD", "COL_NARROW", "POS_MAKE", "CONSTRAINT",
                 "VELOCITY", "ACTUATION", "ADVANCE"):
        timer = data.timer[getattr(mujoco.mjtTimer, f"mjTIMER_{name}")]
        out[name.lower() + "_us"] = round(timer.duration / steps * 1e6, 2)
    return out


def rollout_rate(model, datas, work: list) -> float:
    """mj_steps a second of plain ``mujoco.rollout`` over the batches ``work``, each
    ``(initial (n, nstate), control (n, k, nu))`` made before the clock starts: MuJoCo alone,
    the baseline of the physics rates."""
    from mujoco import rollout

    steps = 0
    start = time.perf_counter()
    for initial, control in work:
        rollout.rollout(model, datas, initial, control, nstep=control.shape[1],
                        persistent_pool=True)
        steps += control.shape[0] * control.shape[1]
    return steps / (time.perf_counter() - start)


#: rounds of ours and plain rollout timed next to each other: this machine's speed drifts by
#: up to x2 within minutes, so a ratio is only fair between neighbours in time
ROUNDS = 3


def evaluate_all(sim: Any, arrays: tuple, batch: int) -> Callable[[], int]:
    """``ours`` of ``interleaved_rates`` for either robot's simulator: ``sim.simulate`` over
    the transitions ``arrays`` (its positional arguments, one row a transition) in batches
    of ``batch``, returning the physics steps it took."""
    n = len(arrays[0])

    def ours() -> int:
        sim.batch.mj_steps = 0
        for i in range(0, n, batch):
            sim.simulate(*(x[i:i + batch] for x in arrays))
        return sim.batch.mj_steps

    return ours


def interleaved_rates(ours: Callable[[], int], work: list, model: Any, datas: list, *,
                      batch: int, rounds: int = ROUNDS) -> dict:
    """The transition evaluation's mj_step rate against plain ``mujoco.rollout``'s, timed
    in ``rounds`` (odd) neighbouring pairs, in the order ours, plain, plain, ours, ours, ...
    so that a steady drift favours neither. ``ours()`` evaluates every transition once and
    returns the physics steps it took; ``work`` is ``rollout_rate``'s. The ratio is the
    median of the rounds' ratios, with their range and the median round's two rates."""
    if rounds < 1 or rounds % 2 == 0:
        raise ValueError(f"rounds must be odd and >= 1 (a median round), got {rounds}")

    def our_rate() -> float:
        start = time.perf_counter()
        steps = ours()
        return steps / (time.perf_counter() - start)

    pairs = []
    for k in range(rounds):
        if k % 2 == 0:
            pairs.append((our_rate(), rollout_rate(model, datas, work)))
        else:
            raw = rollout_rate(model, datas, work)
            pairs.append((our_rate(), raw))
    ratios = [a / b for a, b in pairs]
    mid = sorted(range(rounds), key=ratios.__getitem__)[rounds // 2]
    return {f"batch{batch}_mj_steps_per_s": round(pairs[mid][0]),
            f"batch{batch}_rollout_mj_steps_per_s": round(pairs[mid][1]),
            f"batch{batch}_ratio": round(ratios[mid], 3),
            f"batch{batch}_ratio_range": [round(min(ratios), 3), round(max(ratios), 3)]}


def bench_arm_physics_rates(n_moves: int = 256, frames: int = 120) -> dict:
    """mj_step rate of the transition evaluation against plain mujoco.rollout; render FPS."""
    import mujoco
    import numpy as np

    from qdsega.sim.render import OffscreenRenderer
    from qdsega.tasks.arm.config import ArmConfig
    from qdsega.tasks.arm.physics import ArmPhysics
    from qdsega.tasks.arm.servo import ramp
    from qdsega.tasks.arm.task import gene_angles

    arm = ArmConfig()
    physics = ArmPhysics(arm)
    sim = physics.simulator
    rng = np.random.default_rng(0)
    q0 = gene_angles(rng.integers(0, 9, (n_moves, 10)), arm)
    q1 = gene_angles(rng.integers(0, 9, (n_moves, 10)), arm)
    out = {"benchmark": "arm physics: transition evaluation and rendering",
           "nthread": sim.config.nthread, "moves": n_moves}
    for batch in (1, 64):
        sim.simulate(q0[:batch], q1[:batch])  # warm the thread pool
        # plain rollout: the same initial states, controls and step counts, made before the
        # clock starts: what is timed is MuJoCo alone
        omega = arm.joint_speed
        work = []
        for i in range(0, n_moves, batch):
            a, b = q0[i:i + batch], q1[i:i + batch]
            n = int(np.ceil((np.abs(b - a).max() / omega + sim.config.first_settle_s)
                            / sim.batch.dt)) + 1
            t = np.arange(n) * sim.batch.dt
            work.append((np.stack([sim.initial_state(x) for x in a]),
                         np.stack([ramp(x, y, omega, t) for x, y in zip(a, b, strict=True)])))
        out.update(interleaved_rates(evaluate_all(sim, (q0, q1), batch), work, sim.model,
                                     sim.batch.datas, batch=batch))
    t = np.arange(400) * sim.batch.dt
    out["mujoco_timers"] = mujoco_timers(
        sim.model, np.stack([sim.initial_state(x) for x in q0[:16]]),
        np.stack([ramp(x, y, arm.joint_speed, t) for x, y in zip(q0[:16], q1[:16], strict=True)]))
    renderer = OffscreenRenderer(physics.model, 640, 480)
    data = mujoco.MjData(physics.model)
    mujoco.mj_forward(physics.model, data)
    renderer.render(data)
    start = time.perf_counter()
    for k in range(frames):
        data.qpos[:] = 0.01 * k
        mujoco.mj_forward(physics.model, data)
        renderer.render(data)
    out["render_fps_640x480"] = round(frames / (time.perf_counter() - start), 1)
    out["render_backend"] = renderer.backend
    renderer.close()
    return out


def bench_legged_physics_rates(n_steps: int = 256) -> dict:
    """Legged robot: mj_step rate of step evaluation against plain mujoco.rollout (same
    model, initial states, controls, step counts and threads), and the support-polygon
    check's cost per physics step."""
    import numpy as np
    from mujoco import rollout

    from qdsega.tasks.legged.config import LeggedConfig
    from qdsega.tasks.legged.physics import LeggedPhysics
    from qdsega.tasks.legged.presets import PRESETS

    physics = LeggedPhysics(LeggedConfig(),
                            evaluation_steps=PRESETS["paper"].qdsega.max_steps_per_trial)
    sim = physics.simulator
    rng = np.random.default_rng(0)
    before = rng.integers(1, 5, (n_steps, 12))
    before[: n_steps // 2] = 1  # half the steps from the initial stance, as trials start
    after = rng.integers(1, 5, (n_steps, 12))
    initial = np.stack([physics.rest_state(b) for b in before])
    out = {"benchmark": "legged physics: step evaluation and support check",
           "nthread": sim.config.nthread, "steps": n_steps, "timestep_s": sim.dt}
    for batch in (1, 64):
        sim.simulate(initial[:batch], before[:batch], after[:batch])  # warm the pool
        # plain rollout of the same steps to the end of their first stage, its setpoints
        # made before the clock starts: what is timed is MuJoCo alone
        work = []
        for i in range(0, n_steps, batch):
            b, a = before[i:i + batch], after[i:i + batch]
            ramp_end = max(sim.plan(x, y).end for x, y in zip(b, a, strict=True))
            n = int(np.ceil((ramp_end + sim.config.first_settle_s) / sim.dt)) + 1
            work.append((initial[i:i + batch],
                         np.stack([sim.control(x, y, n) for x, y in zip(b, a, strict=True)])))
        out.update(interleaved_rates(evaluate_all(sim, (initial, before, after), batch), work,
                                     sim.model, sim.batch.datas, batch=batch))
    # the support check alone, on the robot standing on all 12 feet (every row is read,
    # and the hull has the most points)
    stand = sim.control(before[0], before[0], 500)[None]
    _, sensordata = rollout.rollout(sim.model, sim.batch.datas, initial[:8], stand, nstep=500,
                                    persistent_pool=True)
    held_up = sim.held_up(stand[0])
    sim.tumble_step(sensordata[0], held_up)  # compiled
    rows = 0
    start = time.perf_counter()
    for _ in range(20):
        for k in range(sensordata.shape[0]):
            fall = sim.tumble_step(sensordata[k], held_up)  # stops at a tumble: count what it read
            rows += fall + 1 if fall >= 0 else sensordata.shape[1]
    per_step = (time.perf_counter() - start) / rows
    out["mujoco_timers"] = mujoco_timers(sim.model, initial[:32], np.stack([
        sim.control(b, a, 120) for b, a in zip(before[:32], after[:32], strict=True)]))
    out["support_check_rows"] = rows
    out["support_check_us_per_physics_step"] = round(per_step * 1e6, 3)
    raw = out["batch64_rollout_mj_steps_per_s"]  # the last batch size: both threads busy
    out["mj_step_us_per_physics_step"] = round(1e6 * sim.config.nthread / raw, 2)
    return out
