"""Gait validation, parametric and explicit footstep plans, contact schedule."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from toro_gym.constants import LEFT, RIGHT
from toro_gym.planning import DS, SS, ContactSchedule, FootPose, FootstepPlan, GaitConfig


@pytest.mark.parametrize(
    "field,value",
    [
        ("step_length", 1.0),
        ("step_width", 0.0),
        ("n_steps", -1),
        ("n_steps", 2.5),
        ("n_steps", True),
        ("t_ss", 0.0),
        ("t_ds", -0.1),
        ("t_init", 0.05),
        ("t_final", math.nan),
        ("first_swing", "middle"),
        ("yaw_per_step", 2.0),
        ("step_height", -0.01),
        ("com_height", 0.0),
        ("t_a", 0.5),
        ("swing_apex", 1.0),
    ],
)
def test_gait_config_names_the_bad_field(field, value):
    with pytest.raises(ValueError, match=rf"^GaitConfig\.{field} = "):
        GaitConfig(**{field: value})


def test_gait_config_defaults_and_t_a_bound():
    cfg = GaitConfig()
    assert (cfg.t_ss, cfg.t_ds, cfg.t_a, cfg.step_height) == (0.7, 0.3, 0.1, 0.05)
    GaitConfig(t_ds=0.1, t_a=0.1)
    with pytest.raises(ValueError, match=r"GaitConfig\.t_a = 0\.1: must be in \[0, 0\.08\]"):
        GaitConfig(t_ds=0.08)
    with pytest.raises(AttributeError):
        cfg.t_ss = 1.0  # frozen


def test_straight_plan_geometry():
    cfg = GaitConfig(step_length=0.15, step_width=0.2, n_steps=5, first_swing="left")
    plan = FootstepPlan.from_gait(cfg, FootPose(0.0, 0.11, 0.01), FootPose(0.02, -0.09, 0.03))
    feet = [s.foot for s in plan.steps]
    assert feet == [LEFT, RIGHT, LEFT, RIGHT, LEFT]
    xs = [s.pose.x for s in plan.steps]
    c0x = 0.01
    np.testing.assert_allclose(xs, [c0x + 0.15, c0x + 0.3, c0x + 0.45, c0x + 0.6, c0x + 0.6])
    ys = [s.pose.y for s in plan.steps]
    np.testing.assert_allclose(ys, [0.11, -0.09, 0.11, -0.09, 0.11])  # centre y 0.01 +- w/2
    assert all(s.pose.z == pytest.approx(0.02) for s in plan.steps)  # flat ground at the mean height
    fl, fr = plan.final
    assert fl.x == pytest.approx(fr.x) and fl.y - fr.y == pytest.approx(0.2)  # side by side


def test_backward_turning_and_in_place_plans():
    left, right = FootPose(0, 0.1), FootPose(0, -0.1)
    back = FootstepPlan.from_gait(GaitConfig(step_length=-0.1, n_steps=3), left, right)
    assert [round(s.pose.x, 9) for s in back.steps] == [-0.1, -0.2, -0.2]
    turn = FootstepPlan.from_gait(GaitConfig(step_length=0.0, n_steps=5, yaw_per_step=0.3), left, right)
    yaws = [s.pose.yaw for s in turn.steps]
    np.testing.assert_allclose(yaws, [0.3, 0.6, 0.9, 1.2, 1.2])
    for s in turn.steps:  # turning in place: every foot stays w/2 from the start centre
        assert math.hypot(s.pose.x, s.pose.y) == pytest.approx(0.1)
    one = FootstepPlan.from_gait(GaitConfig(n_steps=1, step_width=0.25), left, right)
    assert one.steps[0].pose.y == pytest.approx(0.125) and one.steps[0].pose.x == 0.0
    assert FootstepPlan.from_gait(GaitConfig(n_steps=0), left, right).steps == ()


@settings(max_examples=50, deadline=None)
@given(st.floats(-math.pi, math.pi), st.floats(-0.3, 0.5), st.floats(0.12, 0.4), st.integers(2, 8))
def test_rotated_start_plans_keep_length_and_width(yaw0, L, w, n):
    c, s = math.cos(yaw0), math.sin(yaw0)
    left, right = (
        FootPose(-s * w / 2, c * w / 2, 0, 0, 0, yaw0),
        FootPose(s * w / 2, -c * w / 2, 0, 0, 0, yaw0),
    )
    plan = FootstepPlan.from_gait(GaitConfig(step_length=L, step_width=w, n_steps=n), left, right)
    prev = list(plan.initial)
    for k, st_ in enumerate(plan.steps):
        other = prev[1 - st_.foot]
        d = np.array([st_.pose.x - other.x, st_.pose.y - other.y])
        heading = np.array([c, s])
        side = np.array([-s, c])
        along = float(d @ heading)
        assert along == pytest.approx(L if k < n - 1 else 0.0, abs=1e-9)
        assert abs(float(d @ side)) == pytest.approx(w, abs=1e-9)
        prev[st_.foot] = st_.pose


def test_explicit_plan_unwraps_yaw_and_validates_feet():
    initial = (FootPose(0, 0.1, yaw=3.0), FootPose(0, -0.1, yaw=-3.0))
    plan = FootstepPlan.from_poses(
        initial, [("left", FootPose(0.1, 0.1, yaw=-3.0)), (1, FootPose(0.1, -0.1, yaw=3.1))]
    )
    assert plan.steps[0].pose.yaw == pytest.approx(-3.0 + 2 * math.pi)
    assert plan.steps[1].pose.yaw == pytest.approx(3.1 - 2 * math.pi)
    with pytest.raises(ValueError, match="foot"):
        FootstepPlan.from_poses(initial, [("middle", FootPose(0, 0))])
    with pytest.raises(ValueError, match="foot"):
        FootstepPlan.from_poses(initial, [(2, FootPose(0, 0))])
    with pytest.raises(ValueError, match="finite"):
        FootPose.from_arrays([0, math.inf, 0])
    p = FootPose.from_arrays(np.array([1.0, 2.0, 3.0]), yaw=0.5)
    np.testing.assert_array_equal(p.as_vector(), [1, 2, 3, 0, 0, 0.5])


def test_contact_schedule_phases_and_windows():
    plan = FootstepPlan.from_gait(GaitConfig(n_steps=2), FootPose(0, 0.1), FootPose(0, -0.1))
    sched = ContactSchedule(plan.steps, 1.0, [0.7, 0.8], [0.3], 1.2, 0.1)
    assert sched.kinds == [DS, SS, DS, SS, DS]
    np.testing.assert_allclose(sched.phase_times, [0, 1.0, 1.7, 2.0, 2.8, 4.0])
    assert sched.in_contact(1.2) == (False, True) and sched.in_contact(2.5) == (True, False)
    assert sched.in_contact(1.7) == (True, True)  # touchdown instant: in contact
    assert sched.in_contact(1.0) == (False, True)  # lift-off instant: swinging
    w = sched.transition_windows()
    assert [(x.foot, x.kind) for x in w] == [
        (LEFT, "liftoff"),
        (LEFT, "touchdown"),
        (RIGHT, "liftoff"),
        (RIGHT, "touchdown"),
    ]
    np.testing.assert_allclose(
        [(x.t_start, x.t_end) for x in w], [(0.9, 1.0), (1.7, 1.8), (1.9, 2.0), (2.8, 2.9)]
    )
    assert sched.contact_weight(1.75, LEFT) == pytest.approx(0.5)
    assert sched.contact_weight(1.95, RIGHT) == pytest.approx(0.5)
    assert sched.contact_weight(1.5, RIGHT) == 1.0 and sched.contact_weight(1.5, LEFT) == 0.0
    with pytest.raises(ValueError, match="single-support"):
        ContactSchedule(plan.steps, 1.0, [0.7], [0.3], 1.0, 0.1)
