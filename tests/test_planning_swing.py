"""Quintic swing-foot trajectories: boundary conditions, apex, C^2 pieces."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from toro_gym.planning import FootPose, SwingTrajectory, quintic_coefficients, rpy_matrix, rpy_to_world_rates
from toro_gym.planning.swing import poly_eval

coord = st.floats(-1.0, 1.0)
angle = st.floats(-0.5, 0.5)
poses = st.builds(FootPose, coord, coord, st.floats(-0.1, 0.1), angle, angle, st.floats(-3.0, 3.0))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-2, 2), min_size=6, max_size=6), st.floats(0.1, 3.0))
def test_quintic_meets_its_boundary_conditions(bc, T):
    c = quintic_coefficients(*bc, T)
    p0, d0, dd0 = poly_eval(c, 0.0)
    p1, d1, dd1 = poly_eval(c, T)
    np.testing.assert_allclose([p0, d0, dd0, p1, d1, dd1], bc, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(poses, poses, st.floats(0.0, 0.2), st.floats(0.2, 0.8), st.floats(0.2, 1.5))
def test_swing_boundaries_apex_and_continuity(start, end, height, apex, T):
    sw = SwingTrajectory(start, end, height, apex, t_start=1.0, duration=T)
    for t, pose in ((1.0, start), (1.0 + T, end)):
        q, qd, qdd = sw.evaluate(t)
        np.testing.assert_allclose(q, pose.as_vector(), atol=1e-12)
        np.testing.assert_allclose(qd, 0.0, atol=1e-9)
        np.testing.assert_allclose(qdd, 0.0, atol=1e-7)
    q, qd, qdd = sw.evaluate(1.0 + apex * T)
    assert q[2] == pytest.approx(max(start.z, end.z) + height, abs=1e-12)
    assert qd[2] == pytest.approx(0.0, abs=1e-9)
    # C^2 at the apex, where the two pieces meet
    # (the jerk there can reach 60 dz / (f T)^3 ~ 2e4 m/s^3: over 2e-11 s that is 4e-7 m/s^2)
    a, b = sw.evaluate(1.0 + apex * T - 1e-11), sw.evaluate(1.0 + apex * T + 1e-11)
    for u, v in zip(a, b):
        np.testing.assert_allclose(u, v, atol=1e-5)
    # x, y and the angles are one quintic over the whole swing: monotone between the end values
    qs = np.array([sw.evaluate(1.0 + f * T)[0] for f in np.linspace(0, 1, 41)])
    q0, q1 = start.as_vector(), end.as_vector()
    for i in (0, 1, 3, 4, 5):
        lo, hi = min(q0[i], q1[i]), max(q0[i], q1[i])
        assert qs[:, i].min() >= lo - 1e-12 and qs[:, i].max() <= hi + 1e-12
    # vertical: never below the lower end, never above the apex
    assert qs[:, 2].min() >= min(q0[2], q1[2]) - 1e-12
    assert qs[:, 2].max() <= max(q0[2], q1[2]) + height + 1e-12


def test_swing_rejects_bad_parameters():
    p = FootPose(0, 0)
    with pytest.raises(ValueError, match="apex"):
        SwingTrajectory(p, p, 0.05, apex=1.0)
    with pytest.raises(ValueError, match="height"):
        SwingTrajectory(p, p, -0.01)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=9, max_size=9))
def test_world_rates_match_rotation_matrix_derivatives(x):
    rpy0, rpyd, rpydd = np.array(x[0:3]), np.array(x[3:6]), np.array(x[6:9])

    def rpy(t):
        return rpy0 + rpyd * t + 0.5 * rpydd * t * t

    h = 1e-5
    W = (rpy_matrix(rpy(h)) - rpy_matrix(rpy(-h))) / (2 * h) @ rpy_matrix(rpy0).T
    w, dw = rpy_to_world_rates(rpy0, rpyd, rpydd)
    np.testing.assert_allclose(W, -W.T, atol=1e-8)
    np.testing.assert_allclose(w, [W[2, 1], W[0, 2], W[1, 0]], atol=1e-8)
    wp, _ = rpy_to_world_rates(rpy(h), rpyd + rpydd * h, rpydd)
    wm, _ = rpy_to_world_rates(rpy(-h), rpyd - rpydd * h, rpydd)
    np.testing.assert_allclose(dw, (wp - wm) / (2 * h), atol=1e-7)


def test_early_horizontal_end_lands_vertically_and_stays_c2():
    """horizontal_end < 1: x, y, yaw at the target from then on; C^2 across every piece boundary."""
    start = FootPose.from_arrays([0.0, 0.1, 0.0], yaw=0.0)
    end = FootPose.from_arrays([0.3, 0.15, 0.02], yaw=0.2)
    sw = SwingTrajectory(start, end, 0.15, apex=0.5, t_start=1.0, duration=1.0, horizontal_end=0.7)
    assert len(sw.pieces) == 3
    for t in (1.7, 1.8, 1.95, 2.0):
        q, qd, qdd = sw.evaluate(t)
        np.testing.assert_allclose(q[[0, 1, 5]], end.as_vector()[[0, 1, 5]], atol=1e-12)
        np.testing.assert_allclose(qd[[0, 1, 5]], 0.0, atol=1e-10)
    q1, qd1, qdd1 = sw.evaluate(2.0)
    np.testing.assert_allclose(q1, end.as_vector(), atol=1e-12)
    np.testing.assert_allclose(np.abs(qd1).max() + np.abs(qdd1).max(), 0.0, atol=1e-9)
    assert sw.evaluate(1.7)[0][2] > 0.1  # still high when the horizontal motion is done
    h = 1e-6
    for t_b in (1.5, 1.7):  # the apex and the horizontal end
        qm, dm, am = sw.evaluate(t_b - h)
        qp, dp, ap = sw.evaluate(t_b + h)
        np.testing.assert_allclose(qp, qm, atol=1e-5)  # differences over 2 h: O(h) terms only
        np.testing.assert_allclose(dp, dm, atol=1e-4)
        np.testing.assert_allclose(ap, am, atol=2e-3)


def test_late_horizontal_start_lifts_vertically_first_and_stays_c2():
    """horizontal_start > 0: x, y, yaw at the lift-off pose until then while z rises; the horizontal
    motion is one rest-to-rest quintic over [start, end] (its midpoint halfway); C^2 at every boundary."""
    start = FootPose.from_arrays([0.0, 0.1, 0.0], yaw=0.0)
    end = FootPose.from_arrays([0.3, 0.15, 0.02], yaw=0.2)
    sw = SwingTrajectory(start, end, 0.12, apex=0.5, t_start=1.0, duration=1.0, horizontal_end=0.7,
                         horizontal_start=0.25)
    assert len(sw.pieces) == 4
    z_prev = -1.0
    for t in (1.0, 1.1, 1.2, 1.25):
        q, qd, _ = sw.evaluate(t)
        np.testing.assert_allclose(q[[0, 1, 5]], start.as_vector()[[0, 1, 5]], atol=1e-12)
        np.testing.assert_allclose(qd[[0, 1, 5]], 0.0, atol=1e-10)
        assert q[2] > z_prev
        z_prev = q[2]
    # half way up (the up quintic at half its time, r(1/2) = 1/2) before the foot moves forward
    np.testing.assert_allclose(sw.evaluate(1.25)[0][2], 0.5 * (0.02 + 0.12), atol=1e-12)
    mid = sw.evaluate(1.475)[0]
    halfway = 0.5 * (start.as_vector() + end.as_vector())
    np.testing.assert_allclose(mid[[0, 1, 5]], halfway[[0, 1, 5]], atol=1e-12)
    np.testing.assert_allclose(sw.evaluate(2.0)[0], end.as_vector(), atol=1e-12)
    h = 1e-6
    for t_b in (1.25, 1.5, 1.7):
        qm, dm, am = sw.evaluate(t_b - h)
        qp, dp, ap = sw.evaluate(t_b + h)
        np.testing.assert_allclose(qp, qm, atol=1e-5)
        np.testing.assert_allclose(dp, dm, atol=1e-4)
        np.testing.assert_allclose(ap, am, atol=5e-3)
    with pytest.raises(ValueError, match="horizontal_start"):
        SwingTrajectory(start, end, 0.1, apex=0.5, horizontal_start=0.6)
