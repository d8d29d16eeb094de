"""The benchmark's own pieces (never timed here): the before/now table and MuJoCo's timers."""

import mujoco
import numpy as np

from experiments.benchmark import BEFORE, before_and_now
from experiments.physics_rates import mujoco_timers

PENDULUM = """
<mujoco><worldbody><body><joint name="hinge" type="hinge" axis="0 1 0"/>
<geom type="capsule" fromto="0 0 0 0 0 -0.5" size="0.02" mass="1"/></body></worldbody>
<actuator><position joint="hinge" kp="10"/></actuator></mujoco>
"""


def test_table_shows_what_was_measured_beside_the_figure_before():
    result = {"legged_physics": {"benchmark": "legged paper schedule, physics backend",
                                 "cold_wall_s": 700.0, "peak_rss_mb": 400.0}}
    table = before_and_now(result).splitlines()
    assert table[0].startswith("| benchmark |")
    assert "| legged paper schedule, physics backend | cold_wall_s | 1586.0 | 700.0 | 780.0 |" \
        in table
    assert any("peak_rss_mb | - | 400.0 | 1000.0" in line for line in table)
    assert len(table) == 4  # only what ran
    assert all(target is None or target > 0 for _, target in BEFORE.values())


def test_mujoco_timers_split_a_step_into_its_stages():
    model = mujoco.MjModel.from_xml_string(PENDULUM)
    data = mujoco.MjData(model)
    state = np.empty(mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS))
    mujoco.mj_getState(model, data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    out = mujoco_timers(model, state[None], np.full((1, 200, 1), 0.3))
    assert out["step_us"] > 0 and out["forward_us"] <= out["step_us"]
    assert out["position_us"] <= out["forward_us"]
    assert out["python_loop_us"] >= out["step_us"]
