"""LIPM preview control: exact cart-table integration, the preview law against the batch least-squares
optimum of the same cost, zero steady-state error, and the closed-form LIPM response to a circle."""

from __future__ import annotations

import numpy as np
import pytest

from toro_gym.constants import GRAVITY
from toro_gym.control.lipm import LIPMPreview, LIPMPreviewConfig


def test_cart_table_integrates_constant_jerk_exactly():
    lipm = LIPMPreview(LIPMPreviewConfig(dt=0.01))
    dt = lipm.config.dt
    x0 = np.array([0.01, 0.2, -0.5])
    jerk = 3.0
    expected = [
        x0[0] + x0[1] * dt + x0[2] * dt**2 / 2 + jerk * dt**3 / 6,
        x0[1] + x0[2] * dt + jerk * dt**2 / 2,
        x0[2] + jerk * dt,
    ]
    np.testing.assert_allclose(lipm.A @ x0 + lipm.b * jerk, expected, rtol=1e-14)
    state = np.stack([x0, 2 * x0], axis=1)
    np.testing.assert_allclose(lipm.zmp(state), state[0] - 0.87 / GRAVITY * state[2])


def _batch_optimum(lipm: LIPMPreview, zmp_ref: np.ndarray, steps: int) -> np.ndarray:
    """Jerks minimizing sum q_e (p_k - p_ref_k)^2 + r (u_k - u_{k-1})^2, k = 1..steps, from rest."""
    cb = np.empty(steps)
    v = lipm.b.copy()
    for i in range(steps):
        cb[i] = lipm.c @ v
        v = lipm.A @ v
    Phi = np.zeros((steps, steps))  # p_{k+1} = sum_{j<=k} c A^{k-j} b u_j
    for k in range(steps):
        Phi[k, : k + 1] = cb[: k + 1][::-1]
    Dif = np.eye(steps) - np.eye(steps, k=-1)
    q, r = lipm.config.q_e, lipm.config.r
    lhs = np.vstack([np.sqrt(q) * Phi, np.sqrt(r) * Dif])
    rhs = np.concatenate([np.sqrt(q) * zmp_ref[1 : steps + 1], np.zeros(steps)])
    return np.linalg.lstsq(lhs, rhs, rcond=None)[0]


@pytest.mark.parametrize("preview_time, tol", [(1.6, 0.02), (2.4, 0.003)])
def test_preview_law_is_the_least_squares_optimum(preview_time, tol):
    """Infinite preview is the exact optimum; a finite window approaches it as it grows. The step
    lies beyond the first window, so both start from the same rest."""
    lipm = LIPMPreview(LIPMPreviewConfig(dt=0.01, preview_time=preview_time))
    steps = 500
    ref = np.zeros(steps + lipm.n_preview + 1)
    ref[260:] = 0.05
    state, _ = lipm.simulate(np.stack([ref, 0 * ref], axis=1), np.zeros(2))
    jerk = np.diff(state[:, 2, 0])[:steps] / lipm.config.dt
    u = _batch_optimum(lipm, ref, steps)
    assert np.abs(u - jerk)[:400].max() < tol * np.abs(jerk).max()


def test_step_is_tracked_with_preview_and_no_steady_state_error():
    lipm = LIPMPreview()
    steps = 1000
    ref = np.zeros((steps + lipm.n_preview, 2))
    ref[400:, 0] = 0.05
    ref[400:, 1] = -0.03
    state, zmp = lipm.simulate(ref, np.zeros(2))
    np.testing.assert_allclose(zmp[-1], [0.05, -0.03], atol=1e-5)
    np.testing.assert_allclose(state[-1, 0], [0.05, -0.03], atol=1e-4)
    assert np.abs(state[-1, 1:]).max() < 1e-3
    assert state[399, 0, 0] > 0.005  # the CoM starts moving before the step (preview)


def test_circle_matches_the_lipm_closed_form():
    """Steady state on a ZMP circle: the CoM runs a circle of radius r / (1 + omega^2 z_c / g)."""
    cfg = LIPMPreviewConfig(dt=0.01, com_height=0.87)
    lipm = LIPMPreview(cfg)
    radius, omega = 0.04, np.pi
    t = cfg.dt * np.arange(800 + lipm.n_preview)
    ramp = np.clip(t / 2.0, 0, 1)
    ref = radius * ramp[:, None] * np.stack([np.cos(omega * t), np.sin(omega * t)], axis=1)
    state, zmp = lipm.simulate(ref, np.zeros(2))
    tail = slice(500, 800)
    com_radius = np.linalg.norm(state[tail, 0], axis=1)
    np.testing.assert_allclose(com_radius, radius / (1 + omega**2 * cfg.com_height / GRAVITY), rtol=0.01)
    assert np.linalg.norm(zmp[tail] - ref[tail], axis=1).max() < 0.02 * radius


def test_config_validation():
    with pytest.raises(ValueError, match="LIPMPreviewConfig.com_height"):
        LIPMPreviewConfig(com_height=0.0)
    with pytest.raises(ValueError, match="LIPMPreviewConfig.preview_time"):
        LIPMPreviewConfig(dt=0.01, preview_time=0.005)
    with pytest.raises(ValueError, match="N_L"):
        LIPMPreview().simulate(np.zeros((10, 2)), np.zeros(2))
