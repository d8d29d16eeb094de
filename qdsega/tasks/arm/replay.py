"""The arm's greedy episodes replayed from the stored moves, for the videos."""

from __future__ import annotations

import mujoco
import numpy as np

from qdsega.tasks.arm.physics import ArmPhysics, ArmPhysicsData, follow
from qdsega.tasks.arm.simulator import ARM_Z


def episode_frames(physics: ArmPhysics, data: ArmPhysicsData, episode, renderer, *,
                   fps: float = 30.0) -> list[np.ndarray]:
    """Frames of a greedy episode replayed from the stored moves, the obstacle on its orbit."""
    model, cfg = physics.model, physics.arm
    mj = mujoco.MjData(model)
    mocap = model.body("obstacle").mocapid[0]
    frames = []
    s = 0
    for k, a in enumerate(episode.actions):
        a = int(a)
        phase0 = float(episode.env[k, 0])
        _, t_end = follow(int(data.pair_index[s, a]), data.moves, phase0, data.params)
        tr = physics.trajectory(data, s, a)
        for t in np.arange(0.0, t_end + 1e-9, 1.0 / fps):
            mj.qpos[physics.simulator.joint_qpos] = [np.interp(t, tr.times, tr.angles[:, j])
                                                    for j in range(cfg.n_links)]
            phase = phase0 + cfg.obstacle_speed * t
            mj.mocap_pos[mocap] = [cfg.orbit_center[0] + cfg.orbit_radius * np.cos(phase),
                                   cfg.orbit_center[1] + cfg.orbit_radius * np.sin(phase), ARM_Z]
            mujoco.mj_forward(model, mj)
            frames.append(renderer.render(mj))
        s = int(data.next_state[a])
    return frames
