"""Momentum Kalman filter: exact propagation (against an ODE solver and the matrix exponential), the
update against the Gaussian posterior, the noise model, and on synthetic data with known truth it
beats low-pass-filtered kinematics and pure wrench integration with less lag."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

from toro_gym.constants import GRAVITY, LEFT, RIGHT, TOTAL_MASS
from toro_gym.control.momentum_model import skew, u_to_wrenches, wrenches_for_cop
from toro_gym.estimation.momentum_kf import LowPassMomentum, MomentumKF, MomentumKFConfig, WrenchIntegrator

M = TOTAL_MASS
DT = 0.001
P_FEET = np.array([[0.03, 0.1, 0.01], [-0.02, -0.1, 0.0]])
WRENCH = np.array([[12.0, -5.0, 380.0, 2.0, 3.0, 1.0], [-4.0, 8.0, 400.0, -1.0, 2.0, 0.5]])


def _model_rhs(x: np.ndarray, wrenches: np.ndarray, p_feet: np.ndarray) -> np.ndarray:
    """The filter's documented continuous model on [c, l, k, b_f, b_tau]."""
    c, l, b_f, b_tau = x[0:3], x[3:6], x[9:12], x[12:15]
    f = wrenches[:, 0:3]
    xdot = np.zeros(15)
    xdot[0:3] = l / M
    xdot[3:6] = f.sum(0) - b_f + M * np.array([0, 0, -GRAVITY])
    xdot[6:9] = sum(np.cross(p_feet[i] - c, f[i]) + wrenches[i, 3:6] for i in (LEFT, RIGHT)) - b_tau
    return xdot


def _state(rng: np.random.Generator) -> np.ndarray:
    sigmas = [2.0, 1.0, 5.0, 1.0]  # l, k, b_f, b_tau
    return np.concatenate([[0.01, -0.02, 0.87], *(rng.normal(0, s, 3) for s in sigmas)])


def test_mean_propagation_is_exact():
    rng = np.random.default_rng(0)
    kf = MomentumKF()
    for dt in (DT, 0.01):
        x0 = _state(rng)
        kf.x_hat[:] = x0
        kf.predict(WRENCH, P_FEET, dt)
        sol = scipy.integrate.solve_ivp(
            lambda t, x: _model_rhs(x, WRENCH, P_FEET), (0, dt), x0, rtol=1e-12, atol=1e-12
        )
        np.testing.assert_allclose(kf.x_hat, sol.y[:, -1], rtol=1e-10, atol=1e-10)


def test_transition_is_the_matrix_exponential():
    """Mean differences of perturbed starts are propagated by expm(A dt), A the model's Jacobian."""
    rng = np.random.default_rng(1)
    A = np.zeros((15, 15))
    A[0:3, 3:6] = np.eye(3) / M
    A[3:6, 9:12] = -np.eye(3)
    A[6:9, 0:3] = skew(WRENCH[:, 0:3].sum(0))
    A[6:9, 12:15] = -np.eye(3)
    dt = 0.005
    kf = MomentumKF()
    x0 = _state(rng)
    kf.x_hat[:] = x0
    kf.predict(WRENCH, P_FEET, dt)
    base = kf.x_hat.copy()
    for _ in range(3):
        d = rng.normal(0, 1, 15)
        kf.x_hat[:] = x0 + d
        kf.predict(WRENCH, P_FEET, dt)
        np.testing.assert_allclose(kf.x_hat - base, scipy.linalg.expm(A * dt) @ d, atol=1e-10)


def test_process_noise_follows_the_documented_input_map():
    cfg = MomentumKFConfig()
    kf = MomentumKF(cfg)
    x0 = _state(np.random.default_rng(2))
    kf.x_hat[:] = x0
    kf.P[:] = 0.0
    kf.predict(WRENCH, P_FEET, DT)
    G = np.zeros((15, 12))
    for j, i in enumerate((LEFT, RIGHT)):
        G[3:6, 6 * j : 6 * j + 3] = np.eye(3)
        G[6:9, 6 * j : 6 * j + 3] = skew(P_FEET[i] - x0[0:3])
        G[6:9, 6 * j + 3 : 6 * j + 6] = np.eye(3)
    sigma2 = np.tile([cfg.sigma_force**2] * 3 + [cfg.sigma_torque**2] * 3, 2)
    names = ("sigma_model_c", "sigma_model_l", "sigma_model_k", "sigma_force_bias", "sigma_torque_bias")
    walks = np.repeat([getattr(cfg, name) for name in names], 3)
    Q = G @ np.diag(sigma2) @ G.T * DT**2 + np.diag(walks**2) * DT
    np.testing.assert_allclose(kf.P, Q, rtol=1e-12, atol=1e-18)


def test_update_is_the_gaussian_posterior():
    rng = np.random.default_rng(3)
    cfg = MomentumKFConfig()
    kf = MomentumKF(cfg)
    L = rng.normal(0, 0.1, (15, 15))
    P0 = L @ L.T + np.eye(15) * 1e-3
    x0 = _state(rng)
    kf.x_hat[:], kf.P[:] = x0, P0
    z = x0[0:9] + rng.normal(0, 0.5, 9)
    kf.update(z[0:3], z[3:6], z[6:9])
    H = np.hstack([np.eye(9), np.zeros((9, 6))])
    R_inv = np.diag(1.0 / np.repeat([cfg.sigma_meas_c, cfg.sigma_meas_l, cfg.sigma_meas_k], 3) ** 2)
    info = np.linalg.inv(P0) + H.T @ R_inv @ H
    P1 = np.linalg.inv(info)
    x1 = P1 @ (np.linalg.solve(P0, x0) + H.T @ R_inv @ z)
    np.testing.assert_allclose(kf.x_hat, x1, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(kf.P, P1, rtol=1e-6, atol=1e-12)


def _smoothstep(t: np.ndarray, t0: float, duration: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    s = np.clip((t - t0) / duration, 0.0, 1.0)
    return (
        s**3 * (10 - 15 * s + 6 * s * s),
        30 * s * s * (1 - s) ** 2 / duration,
        60 * s * (1 - s) * (1 - 2 * s) / duration**2,
    )


def _truth(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Swaying robot: closed-form c(t), k(t) (a quick CoM shift at 2 s, a k step at 3 s, single support
    on the left foot in [2.5, 3.3] s) and foot wrenches that produce them exactly."""
    amp, om = np.array([0.02, 0.03, 0.005]), 2 * np.pi * np.array([0.5, 0.4, 0.8])
    c = np.array([0.0, 0.0, 0.87]) + amp * np.sin(om * t[:, None])
    cd = amp * om * np.cos(om * t[:, None])
    cdd = -amp * om**2 * np.sin(om * t[:, None])
    s, sd, sdd = _smoothstep(t, 2.0, 0.3)
    c[:, 0] += 0.02 * s
    cd[:, 0] += 0.02 * sd
    cdd[:, 0] += 0.02 * sdd
    amp_k, om_k = np.array([1.5, 2.0, 0.5]), 2 * np.pi * np.array([0.7, 0.9, 1.3])
    k = amp_k * np.sin(om_k * t[:, None] + [0, 1, 2])
    kd = amp_k * om_k * np.cos(om_k * t[:, None] + [0, 1, 2])
    s, sd, _ = _smoothstep(t, 3.0, 0.1)
    k[:, 1] += 3 * s
    kd[:, 1] += 3 * sd
    force = M * cdd + [0, 0, M * GRAVITY]
    cop = c[:, 0:2] - c[:, 2:3] * cdd[:, 0:2] / (cdd[:, 2:3] + GRAVITY)
    contact = np.ones((len(t), 2), bool)
    contact[(t > 2.5) & (t < 3.3), RIGHT] = False
    p_feet = np.broadcast_to(P_FEET * [1, 1, 0], (len(t), 2, 3))
    w = u_to_wrenches(wrenches_for_cop(force, cop, p_feet, contact))
    r = np.concatenate([cop, np.zeros((len(t), 1))], axis=1)
    extra = kd - np.cross(r - c, force)  # the moment about the CoM the CoP leaves out
    w[:, :, 3:] += contact[:, :, None] * (extra / contact.sum(1)[:, None])[:, None, :]
    return np.concatenate([c, M * cd, k], axis=1), w


@pytest.fixture(scope="module")
def synthetic():
    """1 kHz truth, biased noisy wrenches (sampled at each tick's start) and noisy kinematics (tick end)."""
    rng = np.random.default_rng(4)
    n = 4000
    x_true, w_true = _truth(DT * np.arange(n + 1))
    bias = np.array([[6.0, -4.0, 10.0, 0.8, -0.5, 0.2], [3.0, 2.0, -5.0, -0.3, 0.6, 0.0]])
    w_meas = w_true[:-1] + bias + rng.normal(0, 1, (n, 2, 6)) * [5, 5, 5, 0.5, 0.5, 0.5]
    z = x_true[1:] + rng.normal(0, 1, (n, 9)) * np.repeat([2e-3, 1.5, 1.0], 3)
    p_feet = P_FEET * [1, 1, 0]
    kf = MomentumKF()
    kf.reset(z[0, 0:3], z[0, 3:6], z[0, 6:9])
    integ = WrenchIntegrator(x_true[0])
    est = {"kf": np.empty((n, 9)), "int": np.empty((n, 9))}
    for i in range(n):
        kf.predict(w_meas[i], p_feet, DT)
        kf.update(z[i, 0:3], z[i, 3:6], z[i, 6:9])
        est["kf"][i] = kf.x_hat[0:9]
        est["int"][i] = integ.predict(w_meas[i], p_feet, DT)
    for cutoff in (2.0, 5.0, 10.0, 20.0, 50.0):
        lp = LowPassMomentum(cutoff, DT)
        est[f"lp{cutoff:g}"] = np.array([lp.update(zi[0:3], zi[3:6], zi[6:9]).copy() for zi in z])
    return x_true[1:], est, kf, bias


def _rms(err: np.ndarray) -> np.ndarray:
    """RMS error norm of c, l, k (3,) after a 0.2 s start-up."""
    e = err[200:]
    sq = np.stack([np.sum(e[:, 3 * g : 3 * g + 3] ** 2, axis=1) for g in range(3)])
    return np.sqrt(np.mean(sq, axis=1))


def _lag_ms(est: np.ndarray, truth: np.ndarray, group: int) -> int:
    """Delay (ticks = ms) that best aligns the estimate with the truth for c, l or k."""
    cols = slice(3 * group, 3 * group + 3)
    errs = [np.sum((est[200 + s :, cols] - truth[200 : len(truth) - s, cols]) ** 2) / (len(truth) - 200 - s)
            for s in range(120)]
    return int(np.argmin(errs))


def test_kf_beats_low_pass_and_integration_with_less_lag(synthetic):
    truth, est, _, _ = synthetic
    rms_kf = _rms(est["kf"] - truth)
    rms_lp = {name: _rms(e - truth) for name, e in est.items() if name.startswith("lp")}
    best_lp = np.min(np.stack(list(rms_lp.values())), axis=0)
    assert np.all(rms_kf < 0.7 * best_lp), (rms_kf, rms_lp)
    assert np.all(rms_kf < 0.1 * _rms(est["int"] - truth))
    for g in range(3):
        lp_best = min(rms_lp, key=lambda name, g=g: rms_lp[name][g])
        assert _lag_ms(est["kf"], truth, g) < _lag_ms(est[lp_best], truth, g), (g, lp_best)


def test_kf_estimates_the_wrench_offsets(synthetic):
    truth, _, kf, bias = synthetic
    np.testing.assert_allclose(kf.x_hat[9:12], bias[:, 0:3].sum(0), atol=1.5)
    # the moment offset about the CoM: sensor torque offsets plus the force offsets' moments
    c = truth[-1, 0:3]
    p_feet = P_FEET * [1, 1, 0]
    b_tau = sum(np.cross(p_feet[i] - c, bias[i, 0:3]) + bias[i, 3:6] for i in (LEFT, RIGHT))
    np.testing.assert_allclose(kf.x_hat[12:15], b_tau, atol=0.5)


@pytest.mark.parametrize("field", ["mass", "sigma_force", "sigma_meas_l"])
def test_config_validation(field):
    with pytest.raises(ValueError, match=f"MomentumKFConfig.{field}"):
        MomentumKFConfig(**{field: -1.0})
    with pytest.raises(ValueError, match="cutoff_hz"):
        LowPassMomentum(0.0, DT)
