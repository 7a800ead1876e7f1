"""Whole-body controller pieces against closed-form ground truth."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from toro_gym.constants import GRAVITY
from toro_gym.control.wbc import WBCConfig, rotation_spring, rpy_to_matrix


def test_gain_coupling_gives_dcm_error_dynamics():
    """(20) D_c = m/b I + b K_c turns the CoM impedance (19) into the DCM controller (21):
    d/dt (xi - xi^d) = -(b/m) K_c (xi - xi^d). Point-mass check with an exact integrator."""
    m, cfg = 76.4, WBCConfig(com_height=0.9, k_xi=(2.5, 4.0, 6.0))
    b = cfg.b
    K_c = m / b * np.asarray(cfg.k_xi)
    D_c = m / b + b * K_c

    def f(t, s):  # error state (e, edot), m eddot = -K_c e - D_c edot  (19) with x^d feed-forward
        e, ed = s[:3], s[3:]
        return np.concatenate([ed, (-K_c * e - D_c * ed) / m])

    e0, ed0 = np.array([0.02, -0.01, 0.005]), np.array([0.1, 0.05, -0.02])
    sol = solve_ivp(f, (0, 2.0), np.concatenate([e0, ed0]), rtol=1e-11, atol=1e-13, dense_output=True)
    for t in (0.1, 0.5, 1.0, 2.0):
        e, ed = sol.sol(t)[:3], sol.sol(t)[3:]
        xi_err = e + b * ed
        expected = (e0 + b * ed0) * np.exp(-(b / m) * K_c * t)
        np.testing.assert_allclose(xi_err, expected, rtol=1e-7, atol=1e-10)
    assert cfg.b == pytest.approx(math.sqrt(0.9 / GRAVITY))


@pytest.mark.parametrize("axis", np.eye(3))
def test_rotation_spring_matches_small_angle_stiffness(axis):
    """tau_r ~ Sigma theta for a small rotation past the reference, in the world frame, for any R_d."""
    rng = np.random.default_rng(0)
    K = np.array([300.0, 200.0, 100.0])
    out = np.zeros(3)
    for _ in range(5):
        R_d = Rotation.random(random_state=rng).as_matrix()
        theta = 1e-4
        R = R_d @ Rotation.from_rotvec(theta * axis).as_matrix()  # rotated about the body axis
        tau = rotation_spring(R, R_d, K, out)
        np.testing.assert_allclose(tau, R_d @ (K * theta * axis), rtol=1e-3, atol=1e-12)
        assert np.allclose(rotation_spring(R_d, R_d, K, out), 0.0)


def test_rotation_spring_is_a_potential_gradient():
    """The spring is the gradient of V = 2 eps^T Sigma eps (finite differences on SO(3)), so it is passive."""
    rng = np.random.default_rng(1)
    K = np.array([150.0, 250.0, 350.0])
    out = np.zeros(3)

    def V(R, R_d):
        q = Rotation.from_matrix(R.T @ R_d).as_quat()  # (x, y, z, w)
        eps = q[:3] * np.sign(q[3])
        return 2.0 * eps @ (K * eps)

    for _ in range(5):
        R_d = Rotation.random(random_state=rng).as_matrix()
        R = R_d @ Rotation.from_rotvec(rng.normal(scale=0.5, size=3)).as_matrix()
        tau = rotation_spring(R, R_d, K, out).copy()
        h = 1e-6
        grad = np.zeros(3)
        for j in range(3):
            dR = Rotation.from_rotvec(h * np.eye(3)[j]).as_matrix()  # world-frame perturbation
            grad[j] = (V(dR @ R, R_d) - V(dR.T @ R, R_d)) / (2 * h)
        np.testing.assert_allclose(tau, grad, rtol=1e-5, atol=1e-6)


def test_rpy_to_matrix_convention():
    rng = np.random.default_rng(2)
    out = np.zeros((3, 3))
    for _ in range(10):
        rpy = rng.uniform(-1, 1, 3)
        expected = Rotation.from_euler("ZYX", rpy[::-1]).as_matrix()  # Rz(yaw) Ry(pitch) Rx(roll)
        np.testing.assert_allclose(rpy_to_matrix(rpy, out), expected, atol=1e-12)


def test_config_errors_name_the_field():
    with pytest.raises(ValueError, match="WBCConfig.com_height"):
        WBCConfig(com_height=-1.0)
    with pytest.raises(ValueError, match=r"WBCConfig.k_xi\[1\]"):
        WBCConfig(k_xi=(1.0, -2.0, 1.0))
    with pytest.raises(ValueError, match="WBCConfig.k_waist"):
        WBCConfig(k_waist=(1.0, 2.0))
