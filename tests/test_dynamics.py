"""CoM-coordinate dynamics against pinocchio's own algorithms and finite differences."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from toro_gym.constants import GRAVITY, TOTAL_MASS
from toro_gym.control.dynamics import CentroidalDynamics
from toro_gym.robot import load_pinocchio_model


@pytest.fixture(scope="module")
def dyn():
    return CentroidalDynamics(load_pinocchio_model())


def random_state(model: pin.Model, rng: np.random.Generator):
    q = pin.randomConfiguration(model, -np.ones(model.nq), np.ones(model.nq))
    q[7:] = rng.uniform(model.lowerPositionLimit[7:], model.upperPositionLimit[7:])
    return q, rng.normal(size=model.nv), rng.normal(size=model.nv)


def transforms(dyn: CentroidalDynamics) -> tuple[np.ndarray, np.ndarray]:
    """Dense T and T^-1 (nu = T v) rebuilt from the rank-6 update, for checking only."""
    Tinv = np.eye(dyn.nv)
    Tinv[0:6] += dyn.Delta
    return np.linalg.inv(Tinv), Tinv


def test_structure_of_M_and_C(dyn):
    """Paper Section III-B: top-left block of M is m I, the CoM decouples, C's first 3 rows/cols vanish."""
    rng = np.random.default_rng(1)
    for _ in range(10):
        q, v, _ = random_state(dyn.model, rng)
        dyn.update(q, v)
        np.testing.assert_allclose(dyn.mass_matrix()[0:3, 0:3], TOTAL_MASS * np.eye(3), atol=1e-9)
        np.testing.assert_allclose(dyn.mass_matrix()[0:3, 3:], 0.0, atol=1e-9)
        np.testing.assert_allclose(dyn.mass_matrix(), dyn.mass_matrix().T, atol=1e-9)
        np.testing.assert_array_equal(dyn.M_pin, dyn.M_pin.T)  # crba fills both triangles
        scale = np.abs(dyn.coriolis_matrix()).max()
        np.testing.assert_allclose(dyn.coriolis_matrix()[0:3, :], 0.0, atol=1e-9 * scale)
        np.testing.assert_allclose(dyn.coriolis_matrix()[:, 0:3], 0.0, atol=1e-9 * scale)


def test_equations_of_motion_match_rnea(dyn):
    """M nu_dot + C nu + (-w_g, 0) = T^-T rnea(q, v, a): eq. (4) with tau_ext = 0."""
    rng = np.random.default_rng(2)
    model, data = dyn.model, dyn.model.createData()
    for _ in range(10):
        q, v, a = random_state(model, rng)
        dyn.update(q, v)
        tau = pin.rnea(model, data, q, v, a)
        T, Tinv = transforms(dyn)
        nu_dot = T @ a + np.concatenate([dyn.Tdot @ v, np.zeros(dyn.nv - 6)])
        lhs = dyn.mass_matrix() @ nu_dot + dyn.coriolis_matrix() @ dyn.nu
        lhs[2] += TOTAL_MASS * GRAVITY
        np.testing.assert_allclose(lhs, Tinv.T @ tau, rtol=1e-8, atol=1e-8 * np.abs(tau).max())
        np.testing.assert_allclose(dyn.nu, T @ v, atol=1e-10)


def test_Mdot_minus_2C_is_skew(dyn):
    """Finite differences of M along the motion: Mdot - 2 C is skew-symmetric."""
    rng = np.random.default_rng(3)
    h = 1e-6
    for _ in range(5):
        q, v, _ = random_state(dyn.model, rng)
        dyn.update(pin.integrate(dyn.model, q, v * h), v)
        M_plus = dyn.mass_matrix().copy()
        dyn.update(pin.integrate(dyn.model, q, -v * h), v)
        M_minus = dyn.mass_matrix().copy()
        dyn.update(q, v)
        Mdot = (M_plus - M_minus) / (2 * h)
        S = Mdot - 2 * dyn.coriolis_matrix()
        np.testing.assert_allclose(S, -S.T, atol=1e-5 * np.abs(Mdot).max())


def test_foot_jacobians_and_drift(dyn):
    """Sole twist = J nu, sole acceleration = J nu_dot + Jdot nu (pinocchio's classical acceleration)."""
    rng = np.random.default_rng(4)
    model, data = dyn.model, dyn.model.createData()
    for _ in range(10):
        q, v, a = random_state(model, rng)
        dyn.update(q, v)
        T, _ = transforms(dyn)
        nu_dot = T @ a + np.concatenate([dyn.Tdot @ v, np.zeros(dyn.nv - 6)])
        pin.forwardKinematics(model, data, q, v, a)
        pin.updateFramePlacements(model, data)
        for i, fid in enumerate(dyn.foot_frames):
            twist = pin.getFrameVelocity(model, data, fid, pin.LOCAL_WORLD_ALIGNED).vector
            acc = pin.getFrameClassicalAcceleration(model, data, fid, pin.LOCAL_WORLD_ALIGNED).vector
            np.testing.assert_allclose(dyn.J_feet[i] @ dyn.nu, twist, atol=1e-9)
            np.testing.assert_allclose(dyn.nu_feet[i], twist, atol=1e-9)
            np.testing.assert_allclose(dyn.J_feet[i] @ nu_dot + dyn.Jdot_nu_feet[i], acc, atol=1e-8)
            np.testing.assert_allclose(dyn.p_feet[i], data.oMf[fid].translation, atol=1e-12)


def test_feedforward_equals_matrix_products(dyn):
    """The hot-path products equal M nudot + C nu with the explicit CoM-coordinate matrices."""
    rng = np.random.default_rng(5)
    out = np.zeros(dyn.nv)
    for _ in range(5):
        q, v, _ = random_state(dyn.model, rng)
        dyn.update(q, v)
        nudot_d, nu_d = rng.normal(size=dyn.nv), rng.normal(size=dyn.nv)
        expected = dyn.mass_matrix() @ nudot_d + dyn.coriolis_matrix() @ nu_d
        np.testing.assert_allclose(dyn.feedforward(nudot_d, nu_d, out), expected, rtol=1e-9, atol=1e-9)
