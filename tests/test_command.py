"""The closed loop's typed boundary: ``Command`` in, ``LoopState`` out, and nothing else."""

from __future__ import annotations

import dataclasses
import re
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from toro_gym.command import Command, Landing, StepPlan
from toro_gym.control.mpc import WEIGHT_GROUPS
from toro_gym.rules import dcm_stepping
from toro_gym.scenarios import default_config
from toro_gym.sensors import SensorConfig
from toro_gym.sim import ClosedLoop

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        (dict(t_ss=0.0), "t_ss"),
        (dict(t_ds=11.0), "t_ds"),
        (dict(step_offset=(0.0, 0.6)), "step_offset[1]"),
        (dict(step_offset=(0.1,)), "step_offset"),
        (dict(mpc_weights=(1.0, 1.0)), "mpc_weights"),
        (dict(mpc_weights=(1.0, 1.0, 1.0, 1.0, 0.0)), "mpc_weights['effort']"),
        (dict(posture=(("left_elbow", 4.0),)), "posture['left_elbow']"),
    ],
)
def test_command_rejects_bad_fields_by_name(kwargs, field):
    with pytest.raises(ValueError, match=re.escape(f"Command.{field}")):
        Command(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        (dict(t_land=0.0, foothold=(0.1, 0.1)), "t_land"),
        (dict(t_land=1.0, foothold=(0.1,)), "foothold"),
        (dict(t_land=1.0, foothold=(0.1, float("nan"))), "foothold"),
        (dict(t_land=1.0, foothold=(0.1, 0.1), anchor=((0.0, 0.0, 0.9),)), "anchor"),
    ],
)
def test_landing_rejects_bad_fields_by_name(kwargs, field):
    with pytest.raises(ValueError, match=re.escape(f"Landing.{field}")):
        Landing(**kwargs)
    with pytest.raises(ValueError, match=re.escape("Command.landing")):
        Command(landing=(1.0, (0.1, 0.1)))


def _run(loop: ClosedLoop, ticks: int, cmd: Command | None = None) -> np.ndarray:
    for k in range(ticks):
        if cmd is not None and k % 20 == 0:
            loop.command(cmd)
        loop.tick()
    return loop.data.qpos.copy()


def test_default_command_is_the_unmodified_controller_state_for_state():
    cfg = default_config("flat", 3.0)
    plain = _run(ClosedLoop(cfg, 0), 1500)
    commanded = _run(ClosedLoop(cfg, 0), 1500, Command())
    np.testing.assert_array_equal(plain, commanded)


def test_command_reaches_the_planner_mpc_and_posture():
    loop = ClosedLoop(default_config("flat", 3.0), 0)
    for _ in range(300):
        loop.tick()
    st = loop.state
    cmd = Command(t_ss=0.8004, t_ds=0.25, step_offset=(0.0204, -0.01), mpc_weights=(2.0, 1.0, 1.0, 1.0, 0.5),
                  posture=(("left_elbow", -0.3),))
    loop.command(cmd)
    assert loop.commanded_timing == (0.8, 0.25)  # rounded to 1 ms
    np.testing.assert_array_equal(loop.commanded_offset, [0.02, -0.01])  # and 1 mm
    assert loop.reference.t_ss[-1] == pytest.approx(0.8)
    assert loop.mpc.mpc.multipliers == (2.0, 1.0, 1.0, 1.0, 0.5)
    col = st.posture_joints.index("left_elbow")
    assert loop.wbc.q_pose_ref[col] == -0.3
    others = np.arange(len(st.posture_joints)) != col
    np.testing.assert_array_equal(loop.wbc.q_pose_ref[others], st.posture_nominal[others])
    revision = loop.reference.revision
    loop.command(cmd)  # unchanged after rounding: no replan
    assert loop.reference.revision == revision
    with pytest.raises(ValueError, match="unknown joint 'left_knee'; valid: "):
        loop.command(Command(posture=(("left_knee", 0.1),)))


def test_loop_state_steps_are_the_plan_in_force():
    """``LoopState.steps`` against the planner's own schedule and footholds, before and after a replan
    (which moves every later touchdown and foothold)."""
    loop = ClosedLoop(default_config("flat", 8.0), 0)
    ref = loop.reference

    def expected():
        out = []
        for lo, td, k in ref.single_support_intervals():
            step = ref.footsteps[k]
            stance = ref.plan.feet_before(k)[1 - step.foot]
            out.append(StepPlan(k, step.foot, lo, td, tuple(step.pose.pos), tuple(stance.pos)))
        return tuple(out)

    assert loop.state.steps == expected() and len(expected()) > 2
    for _ in range(1200):
        loop.tick()
    before = loop.state.steps
    loop.command(Command(t_ss=0.9, step_offset=(0.03, 0.0)))
    assert loop.state.steps == expected() and loop.state.steps != before
    assert loop.state.steps[-1].touchdown > before[-1].touchdown


def test_landing_command_is_the_planners_cut_state_for_state():
    """``Command(landing=...)`` is ``WalkingReference.cut_swing`` at that tick, applied once: the same
    simulator state as the planner called directly, and holding the command changes nothing more."""
    cfg = default_config("flat", 8.0)
    loops = [ClosedLoop(cfg, 0), ClosedLoop(cfg, 0)]
    for loop in loops:
        while not (loop.state.steps[1].lift_off + 0.1 <= loop.t):
            loop.tick()
    step = loops[0].state.steps[1]
    t_land, xy = loops[0].t + 0.12, (step.foothold[0] - 0.05, step.foothold[1])
    landing = Landing(t_land, xy)
    assert loops[1].reference.cut_swing(loops[1].t, t_land, xy)
    for k in range(1000):
        if k % 20 == 0:
            loops[0].command(Command(landing=landing))
        for loop in loops:
            loop.tick()
    np.testing.assert_array_equal(loops[0].data.qpos, loops[1].data.qpos)
    assert loops[0].state.steps[1].touchdown == pytest.approx(t_land)
    assert loops[0].state.steps[1].foothold[:2] == pytest.approx(xy)


def test_loop_state_agrees_with_the_simulator_under_the_ideal_estimator():
    cfg = dataclasses.replace(default_config("flat", 3.0), base_estimator="ideal",
                              sensors=SensorConfig.perfect(),
                              ft_noise_force=0.0, ft_noise_torque=0.0)
    loop = ClosedLoop(cfg, 0)
    for _ in range(650):  # mid single support
        loop.tick()
    m, d = loop.model, loop.data
    mujoco.mj_forward(m, d)  # the sensors at the simulator's state now (a tick reads the last step's)
    loop.read_state()
    loop.dyn.update(loop.q, loop.v)
    loop.tick_count += 1  # a new tick for the state's per-tick caches
    st = loop.state
    torso = m.body("torso").id
    np.testing.assert_allclose(st.R_torso, d.xmat[torso].reshape(3, 3), atol=1e-9)
    np.testing.assert_allclose(st.com_pos, d.subtree_com[loop.pelvis_id], atol=1e-4)
    np.testing.assert_array_equal(st.dcm, st.com_pos + st.b * st.com_vel)
    assert st.b == pytest.approx(np.sqrt(0.88 / 9.81), rel=0.05)
    names = ["left_shoulder_roll", "right_shoulder_roll", "left_hip_pitch"]
    axes = st.joint_axes[[st.joint_names.index(n) for n in names]]
    np.testing.assert_allclose(axes, d.xaxis[[m.joint(n).id for n in names]], atol=1e-9)
    assert st.single_support == (st.plan.contact.sum() == 1)
    np.testing.assert_array_equal(st.contact_measured, st.wrench[:, 2] > 9.81 * 76.4 * 0.05)
    with pytest.raises(ValueError):
        st.com_pos[0] = 0.0  # read-only


def test_the_mpc_writes_its_own_output_not_the_planners_sample():
    loop = ClosedLoop(default_config("flat", 3.0), 0)
    for _ in range(433):
        loop.tick()
    st = loop.state
    fresh = loop.reference.sample(loop.t - 0.001)  # the planner at the last tick's time
    np.testing.assert_array_equal(st.plan.com_pos, fresh.com_pos)
    assert np.abs(st.com_ref[0] - st.plan.com_pos).max() > 0.0  # the MPC's CoM reference, beside it


def test_dcm_stepping_rule_closed_form():
    loop = ClosedLoop(default_config("flat", 3.0), 0)
    for _ in range(700):
        loop.tick()
    st = loop.state
    cmd = Command(step_offset=(0.01, 0.0))
    assert dcm_stepping(st, cmd, 0.0, np.array([0.2, 0.06])) is cmd
    err = st.dcm[:2] - st.plan.dcm[:2]
    out = dcm_stepping(st, cmd, 50.0, np.array([0.2, 0.06]))
    expected = np.clip(np.array([0.01, 0.0]) + 50.0 * err, [-0.2, -0.06], [0.2, 0.06])
    np.testing.assert_array_equal(out.step_offset, expected)
    wide = dcm_stepping(st, cmd, 1e4, np.array([0.2, 0.06]))
    assert np.all(np.abs(wide.step_offset) == [0.2, 0.06])  # the clip reached


def test_no_attribute_chain_into_the_loops_parts_outside_sim():
    """The env, the rules, eval's commands and the studies reach the loop through ``command`` and
    ``state`` only."""
    chain = re.compile(r"\bloop\.(reference|mpc|wbc|dyn|sample|kf|ft_wrench|bridge|q|v|x_momentum)\b")
    # studies.estimate_channels overwrites the controller's base state with the truth: a diagnostic
    studies = [f for f in ROOT.glob("studies/*.py") if f.name != "estimate_channels.py"]
    files = [*ROOT.glob("toro_gym/envs/*.py"), *ROOT.glob("toro_gym/rules/*.py"), *ROOT.glob("eval/*.py"),
             *studies, ROOT / "toro_gym/metrics.py"]
    hits = [f"{f.relative_to(ROOT)}:{i}: {line.strip()}" for f in files
            for i, line in enumerate(f.read_text().splitlines(), 1) if chain.search(line)]
    assert not hits, "\n".join(hits)


def _fresh(code: str) -> str:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                          cwd=ROOT).stdout.strip()


def test_stages_import_no_gymnasium_and_set_no_environment():
    out = _fresh("import os, sys; before = dict(os.environ); import toro_gym.planning, toro_gym.control, "
                 "toro_gym.rules, toro_gym.sim; "
                 "print('gymnasium' in sys.modules, dict(os.environ) == before)")
    assert out == "False True"


@pytest.mark.parametrize("code", [
    "import gymnasium as gym; print(gym.make('toro_gym:toro_gym/WalkFlat-v0').spec.id)",
    "import toro_gym.planning; import gymnasium as gym; "
    "print(gym.make('toro_gym:toro_gym/WalkFlat-v0').spec.id)",
    "import toro_gym; import gymnasium as gym; print(gym.make('toro_gym/WalkFlat-v0').spec.id)",
])
def test_module_id_form_and_either_import_order_register_the_ids(code):
    assert _fresh(code) == "toro_gym/WalkFlat-v0"


def test_weight_groups_order_of_the_command():
    assert len(Command().mpc_weights) == len(WEIGHT_GROUPS)
