"""The closed-form DCM/CoM solver against direct recursions and numerical integration."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from toro_gym.planning.dcm import (
    SLICES,
    DcmTrajectory,
    anchored_solution,
    backward_dcm,
    forward_com,
    hat_gain,
    merge_knots,
)

B = math.sqrt(0.9 / 9.81)


def naive(t, V, x0, b):
    """Knot-by-knot recursions written straight from the module docstring."""
    K = len(t) - 1
    xi = np.zeros_like(V)
    xi[K] = V[K]
    for j in range(K - 1, -1, -1):
        T = t[j + 1] - t[j]
        vd = (V[j + 1] - V[j]) / T
        xi[j] = V[j] + b * vd + math.exp(-T / b) * (xi[j + 1] - V[j + 1] - b * vd)
    x = np.zeros_like(V)
    x[0] = x0
    for j in range(K):
        T = t[j + 1] - t[j]
        e = math.exp(-T / b)
        vd = (V[j + 1] - V[j]) / T
        alpha = xi[j + 1] - V[j + 1] - b * vd
        gamma = x[j] - V[j] - 0.5 * alpha * e
        x[j + 1] = V[j + 1] + 0.5 * alpha + gamma * e
    return xi, x


@settings(max_examples=30, deadline=None)
@given(st.integers(1, 200), st.integers(0, 2**31 - 1))
def test_blocked_scans_match_the_naive_recursions(K, seed):
    rng = np.random.default_rng(seed)
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(1e-3, 1.5, K))])
    V = rng.normal(size=(K + 1, 3))
    x0 = rng.normal(size=3)
    xi = backward_dcm(t, V, B)
    x = forward_com(t, V, xi, x0, B)
    xi_n, x_n = naive(t, V, x0, B)
    np.testing.assert_allclose(xi, xi_n, atol=1e-12)
    np.testing.assert_allclose(x, x_n, atol=1e-11)


def test_closed_form_solves_the_odes():
    """RK4 on xidot = (xi - v)/b backward and xdot = (xi - x)/b forward, along the sampled VRP."""
    rng = np.random.default_rng(3)
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.1, 0.8, 12))])
    V = rng.normal(size=(13, 3)) * 0.1
    x0 = np.array([0.05, -0.02, 0.0])
    xi = backward_dcm(t, V, B)
    x = forward_com(t, V, xi, x0, B)
    traj = DcmTrajectory.from_knots(t, V, xi, x, B)

    def vrp(s):
        return np.array([np.interp(s, t, V[:, d]) for d in range(3)])

    n = int(math.ceil(t[-1] / 1e-3))
    h = t[-1] / n
    # backward DCM from the terminal value
    y = V[-1].copy()
    s = t[-1]
    worst = 0.0
    for _ in range(n):
        f = lambda tt, yy: (yy - vrp(tt)) / B  # noqa: E731
        k1 = f(s, y)
        k2 = f(s - h / 2, y - h / 2 * k1)
        k3 = f(s - h / 2, y - h / 2 * k2)
        k4 = f(s - h, y - h * k3)
        y = y - h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        s -= h
        worst = max(worst, np.abs(y - traj.sample(s)[SLICES["dcm"]]).max())
    assert worst < 1e-6  # RK4 steps that straddle a VRP kink are only second order
    # forward CoM along the closed-form DCM
    y = x0.copy()
    s = 0.0
    worst = 0.0
    for _ in range(n):
        f = lambda tt, yy: (traj.sample(tt)[SLICES["dcm"]] - yy) / B  # noqa: E731
        k1 = f(s, y)
        k2 = f(s + h / 2, y + h / 2 * k1)
        k3 = f(s + h / 2, y + h / 2 * k2)
        k4 = f(s + h, y + h * k3)
        y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        s += h
        worst = max(worst, np.abs(y - traj.sample(s)[SLICES["com_pos"]]).max())
    assert worst < 1e-9


def test_sample_outputs_are_consistent_derivatives():
    rng = np.random.default_rng(5)
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.2, 0.6, 8))])
    V = rng.normal(size=(9, 3)) * 0.1
    xi = backward_dcm(t, V, B)
    x = forward_com(t, V, xi, np.zeros(3), B)
    traj = DcmTrajectory.from_knots(t, V, xi, x, B)
    h = 1e-6
    for s in np.linspace(0.01, t[-1] - 0.01, 57):
        a, c, m = traj.sample(s - h), traj.sample(s + h), traj.sample(s)
        for q, dq in (("com_pos", "com_vel"), ("com_vel", "com_acc"), ("dcm", "dcm_vel")):
            np.testing.assert_allclose((c[SLICES[q]] - a[SLICES[q]]) / (2 * h), m[SLICES[dq]], atol=1e-6)
    # clamping outside [t_0, t_K]
    np.testing.assert_array_equal(traj.sample(-5.0), traj.sample(0.0))
    np.testing.assert_array_equal(traj.sample(t[-1] + 5.0), traj.sample(t[-1]))


def test_anchored_solution_meets_start_and_end_conditions():
    t = np.array([0.0, 0.5, 1.0, 1.7, 2.0, 2.7, 3.2, 3.45, 3.7])
    V = np.array(
        [[0, 0, 0.9], [0, 0, 0.9], [0, -0.1, 0.9], [0, -0.1, 0.9], [0.15, 0.1, 0.9], [0.15, 0.1, 0.9]]
        + [[0.15, 0, 0.9]] * 3
    )
    V = V.astype(float)
    x0 = np.array([0.01, 0.005, 0.9])
    V[0] = x0
    start = np.zeros(len(t))
    start[1] = 1.0
    rest = np.zeros(len(t))
    rest[7] = 1.0
    Vs, xi, x, h = anchored_solution(t, V, [start, rest], B, x0, x0, rest_at_end=True)
    np.testing.assert_allclose(xi[0], x0, atol=1e-12)
    np.testing.assert_allclose(x[-1], Vs[-1], atol=1e-12)
    np.testing.assert_allclose(Vs[1], V[1] + h[0], atol=1e-15)
    assert h.shape == (2, 3)
    with pytest.raises(ValueError, match="boundary conditions"):
        anchored_solution(t, V, [start], B, x0, x0, rest_at_end=True)


@pytest.mark.parametrize("a", [0.2, 0.7, 1.25, 2.0, 4.0])
def test_hat_gain_is_the_dcm_response_to_a_hat(a):
    tau = a * B
    t = np.array([0.0, tau, 2 * tau, 2 * tau + 30 * B])
    V = np.zeros((4, 1))
    V[1] = 1.0
    assert backward_dcm(t, V, B)[0, 0] == pytest.approx(hat_gain(tau, B), rel=1e-12)
    assert hat_gain(1.25 * B, B) == pytest.approx(0.4073, abs=1e-4)


def test_merge_knots_and_strict_times():
    np.testing.assert_array_equal(merge_knots([0.0, 1.0, 1.0 + 1e-9, 0.5]), [0.0, 0.5, 1.0])
    with pytest.raises(ValueError, match="strictly increasing"):
        backward_dcm(np.array([0.0, 1.0, 1.0]), np.zeros((3, 3)), B)


def test_splicing_keeps_the_history():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    V = np.array([[0.0, 0, 0], [0.1, 0, 0], [0.1, 0.1, 0], [0.2, 0.1, 0]])
    xi = backward_dcm(t, V, B)
    x = forward_com(t, V, xi, np.zeros(3), B)
    a = DcmTrajectory.from_knots(t, V, xi, x, B)
    t2 = np.array([1.5, 2.5, 4.0])
    s = a.sample(1.5)
    V2 = np.array([s[SLICES["vrp"]], [0.3, 0, 0], [0.3, 0, 0]])
    xi2 = backward_dcm(t2, V2, B)
    x2 = forward_com(t2, V2, xi2, s[SLICES["com_pos"]], B)
    c = a.spliced(1.5, DcmTrajectory.from_knots(t2, V2, xi2, x2, B))
    for q in np.linspace(0, 1.49, 20):
        np.testing.assert_array_equal(c.sample(q), a.sample(q))
    np.testing.assert_allclose(c.knot_t, [0.0, 1.0, 1.5, 2.5, 4.0])
    assert c.t_end == 4.0
