"""Momentum model: the linearization against finite differences of the nonlinear model, the exact
rollout and discretization, the input layout and the wrenches that place a CoP."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

from toro_gym.constants import GRAVITY, LEFT, RIGHT, TOTAL_MASS
from toro_gym.control import momentum_model as mm

M = TOTAL_MASS


def _random_point(rng: np.random.Generator, contact: tuple[bool, bool], z_feet=(0.0, 0.0)):
    """A nominal (x_bar, u_bar, p_feet) near standing, with generic (non-symmetric) numbers."""
    p_feet = np.array([[0.02, 0.1, z_feet[0]], [-0.03, -0.1, z_feet[1]]]) + rng.normal(0, 0.01, (2, 3))
    p_feet[:, 2] = z_feet
    c_bar = [0.01, 0.0, 0.87] + rng.normal(0, 0.02, 3)
    x_bar = np.concatenate([c_bar, rng.normal(0, 2, 3), rng.normal(0, 1, 3)])
    u_bar = np.zeros(12)
    for foot in (LEFT, RIGHT):
        if contact[foot]:
            sl = mm.U_FOOT[foot]
            u_bar[sl] = rng.normal(0, [20, 20, 40, 5, 5, 2]) + [0, 0, M * GRAVITY / sum(contact), 0, 0, 0]
    return x_bar, u_bar, p_feet


def _fd_jacobian(f, x0: np.ndarray, eps: float) -> np.ndarray:
    cols = []
    for j in range(len(x0)):
        dx = np.zeros_like(x0)
        dx[j] = eps
        cols.append((f(x0 + dx) - f(x0 - dx)) / (2 * eps))
    return np.stack(cols, axis=-1)


@pytest.mark.parametrize("contact", [(True, True), (True, False), (False, True)])
def test_linearization_matches_finite_differences(contact):
    rng = np.random.default_rng(1)
    for z_feet in ((0.0, 0.0), (0.04, 0.04), (0.03, -0.02)):
        x_bar, u_bar, p_feet = _random_point(rng, contact, z_feet)
        A, B, C, D = mm.linearize(x_bar, u_bar, p_feet, np.array(contact))
        keep = mm.input_mask(np.array(contact))
        assert B.shape == (9, 6 * sum(contact)) and D.shape == (2, 6 * sum(contact))
        h = mm.support_height(p_feet, np.array(contact))

        def rhs_x(x, u_bar=u_bar, p_feet=p_feet):
            return mm.momentum_rhs(x, u_bar, p_feet)

        def rhs_u(u_active, x_bar=x_bar, p_feet=p_feet, keep=keep):
            u = np.zeros(12)
            u[keep] = u_active
            return mm.momentum_rhs(x_bar, u, p_feet)

        def cop_x(x, u_bar=u_bar, p_feet=p_feet, h=h):
            return mm.cop_nonlinear(x[0:3], u_bar, p_feet, h)

        def cop_u(u_active, x_bar=x_bar, p_feet=p_feet, h=h, keep=keep):
            u = np.zeros(12)
            u[keep] = u_active
            return mm.cop_nonlinear(x_bar[0:3], u, p_feet, h)

        np.testing.assert_allclose(A, _fd_jacobian(rhs_x, x_bar, 1e-5), atol=1e-6)
        np.testing.assert_allclose(B, _fd_jacobian(rhs_u, u_bar[keep], 1e-3), atol=1e-7)
        np.testing.assert_allclose(C, _fd_jacobian(cop_x, x_bar, 1e-5), atol=1e-9)
        np.testing.assert_allclose(D, _fd_jacobian(cop_u, u_bar[keep], 1e-3), atol=1e-9, rtol=1e-6)


def test_D_entries_where_the_seed_listing_slips():
    """Double support, feet on the plane: the entries the seed's listing gets wrong."""
    rng = np.random.default_rng(2)
    x_bar, u_bar, p_feet = _random_point(rng, (True, True))
    _, _, C, D = mm.linearize(x_bar, u_bar, p_feet, np.array([True, True]))
    s = u_bar[2] + u_bar[8]
    assert np.all(C == 0.0)  # the seed has 2 and -2 sum F_x / sum F_z
    assert D[0, 0] == 0.0 and D[1, 1] == 0.0  # seed: (p_Rz - 2 c_z) / sum F_z
    assert D[0, 4] == pytest.approx(-1 / s) and D[0, 10] == pytest.approx(-1 / s)  # tau_y, seed: +1/S
    assert D[1, 3] == pytest.approx(1 / s) and D[1, 9] == pytest.approx(1 / s)  # tau_x: seed's D_{1,10}
    assert D[0, 9] == 0.0


def test_rollout_is_the_exact_solution_for_held_wrenches():
    rng = np.random.default_rng(3)
    n, dt = 4, 0.03
    x0 = np.concatenate([[0.0, 0.0, 0.87], rng.normal(0, 2, 3), rng.normal(0, 1, 3)])
    u = np.stack([_random_point(rng, (True, True))[1] for _ in range(n)])
    p = np.stack([_random_point(rng, (True, True))[2] for _ in range(n)])
    x = mm.momentum_rollout(x0, u, p, dt)
    xi = x0
    for i in range(n):
        sol = scipy.integrate.solve_ivp(
            lambda t, x, i=i: mm.momentum_rhs(x, u[i], p[i]), (0, dt), xi, rtol=1e-12, atol=1e-12
        )
        xi = sol.y[:, -1]
        np.testing.assert_allclose(x[i + 1], xi, rtol=1e-9, atol=1e-9)


def test_discretization():
    rng = np.random.default_rng(4)
    x_bar, u_bar, p_feet = _random_point(rng, (True, True))
    A, B, _, _ = mm.linearize(x_bar, u_bar, p_feet, np.array([True, True]))
    dt = 0.03
    A_k, B_k = mm.discretize(A, B, dt, "expm")
    # A^3 = 0 here, so the series of the block exponential ends after the cubic term
    Z = np.zeros((21, 21))
    Z[:9, :9], Z[:9, 9:] = A * dt, B * dt
    E = np.eye(21) + Z + Z @ Z / 2 + Z @ Z @ Z / 6
    np.testing.assert_allclose(A_k, E[:9, :9], atol=1e-12)
    np.testing.assert_allclose(B_k, E[:9, 9:], atol=1e-12)
    E_scipy = scipy.linalg.expm(Z)  # and scipy's block-matrix exponential itself
    np.testing.assert_allclose(A_k, E_scipy[:9, :9], atol=1e-10)
    np.testing.assert_allclose(B_k, E_scipy[:9, 9:], atol=1e-10)
    # the seed's first-order form converges to it as O(dt^2)
    errs = []
    for h in (0.02, 0.01):
        A1, B1 = mm.discretize(A, B, h, "first_order")
        A2, B2 = mm.discretize(A, B, h, "expm")
        errs.append(np.abs(np.hstack([A1 - A2, B1 - B2])).max())
    assert 3.5 < errs[0] / errs[1] < 4.5


def test_u_layout_and_wrench_conversion():
    w = np.arange(12.0).reshape(2, 6)
    u = mm.wrenches_to_u(w)
    np.testing.assert_array_equal(u[0:6], w[RIGHT])  # seed order: right foot first
    np.testing.assert_array_equal(u[6:12], w[LEFT])
    np.testing.assert_array_equal(mm.u_to_wrenches(u), w)
    np.testing.assert_array_equal(mm.input_mask(np.array([True, False])), [False] * 6 + [True] * 6)


@pytest.mark.parametrize("contact", [(True, True), (True, False), (False, True)])
def test_wrenches_for_cop(contact):
    rng = np.random.default_rng(5)
    p_feet = np.array([[0.05, 0.11, 0.02], [-0.04, -0.09, 0.02]])
    force = np.array([30.0, -20.0, 700.0])
    for _ in range(3):
        cop = rng.normal(0, 0.05, 2)
        u = mm.wrenches_for_cop(force, cop, p_feet, np.array(contact))
        w = mm.u_to_wrenches(u)
        np.testing.assert_allclose(w[:, :3].sum(0), force)
        assert np.all(w[~np.array(contact)] == 0.0)
        r = np.array([*cop, 0.02])
        moment = sum(np.cross(p_feet[i] - r, w[i, :3]) + w[i, 3:] for i in (LEFT, RIGHT))
        np.testing.assert_allclose(moment, 0.0, atol=1e-10)
        np.testing.assert_allclose(mm.cop_nonlinear(rng.normal(0, 0.1, 3), u, p_feet, 0.02), cop, atol=1e-12)
