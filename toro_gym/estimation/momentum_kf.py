"""Momentum Kalman filter (seed 000, "Momentum Estimation"): fuse integrated contact wrenches with
model-based (kinematic) CoM and momentum estimates.

State ``x_hat`` (15,) = ``[c, l, k, b_f, b_tau]``: CoM (m), linear momentum (kg m/s), angular
momentum about the CoM (N m s), world frame, and the offsets of the measured net force (N) and of
the measured net moment about the CoM (N m) -- F/T calibration errors, which otherwise make pure
wrench integration drift. Process model, with the measured wrenches as inputs::

    c_dot = l / m
    l_dot = sum_i F_i - b_f + m g
    k_dot = sum_i (p_i - c) x F_i + tau_i - b_tau        b_f, b_tau: random walks

It is linear in the state for given wrenches (``k_dot`` depends on ``c`` through
``[sum F]x c``) and ``A^4 = 0``, so the discrete transition ``Phi = I + A dt + A^2 dt^2/2 +
A^3 dt^3/6`` and the mean propagation are exact for wrenches held over ``dt``. The per-foot sensor
noise enters through the input map ``G = [[0, 0], [I, 0], [[p_i - c]x, I]]`` (per foot):
``Q_k = G Sigma G' dt^2`` (white noise per sample) plus random-walk terms ``sigma^2 dt``.
Measurements ``c, l, k`` from the kinematics (pinocchio's centroidal quantities) with
independent noise. Also here: the two baselines it must beat, :class:`LowPassMomentum` (low-pass
filtered kinematics) and :class:`WrenchIntegrator` (pure wrench integration).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import lapack

from toro_gym._validate import check_range
from toro_gym.constants import GRAVITY, LEFT, RIGHT, TOTAL_MASS
from toro_gym.control.momentum_model import momentum_rollout, wrenches_to_u

N_STATE = 15


@dataclass(frozen=True)
class MomentumKFConfig:
    """Noise model of the momentum KF (standard deviations; defaults for 1 kHz F/T and joint data)."""

    mass: float = TOTAL_MASS
    """kg."""
    gravity: float = GRAVITY
    """m/s^2 (world -z)."""
    sigma_force: float = 5.0
    """White noise of each measured foot force component, per sample, N."""
    sigma_torque: float = 0.5
    """White noise of each measured foot torque component, per sample, N m."""
    sigma_force_bias: float = 1.0
    """Random walk of the net force offset b_f, N/sqrt(s)."""
    sigma_torque_bias: float = 0.5
    """Random walk of the net moment offset b_tau, N m/sqrt(s)."""
    sigma_model_c: float = 1e-3
    """Unmodelled CoM motion (random walk), m/sqrt(s)."""
    sigma_model_l: float = 0.5
    """Unmodelled linear-momentum change (random walk), kg m/s/sqrt(s)."""
    sigma_model_k: float = 0.5
    """Unmodelled angular-momentum change (random walk), N m s/sqrt(s)."""
    sigma_meas_c: float = 2e-3
    """Noise of the kinematic CoM estimate, m."""
    sigma_meas_l: float = 1.5
    """Noise of the kinematic linear momentum (differentiated joint positions), kg m/s."""
    sigma_meas_k: float = 1.0
    """Noise of the kinematic angular momentum, N m s."""
    init_sigma_bias_force: float = 20.0
    """Prior standard deviation of b_f, N."""
    init_sigma_bias_torque: float = 5.0
    """Prior standard deviation of b_tau, N m."""

    def __post_init__(self) -> None:
        owner = "MomentumKFConfig"
        check_range(owner, "mass", self.mass, 0.0, 1e4, "kg", lo_open=True)
        check_range(owner, "gravity", self.gravity, 0.0, 100.0, "m/s^2", lo_open=True)
        for name, unit in (
            ("sigma_force", "N"), ("sigma_torque", "N m"), ("sigma_force_bias", "N/sqrt(s)"),
            ("sigma_torque_bias", "N m/sqrt(s)"), ("sigma_model_c", "m/sqrt(s)"),
            ("sigma_model_l", "kg m/s/sqrt(s)"), ("sigma_model_k", "N m s/sqrt(s)"),
            ("init_sigma_bias_force", "N"), ("init_sigma_bias_torque", "N m"),
        ):
            check_range(owner, name, getattr(self, name), 0.0, 1e6, unit)
        for name, unit in (("sigma_meas_c", "m"), ("sigma_meas_l", "kg m/s"), ("sigma_meas_k", "N m s")):
            check_range(owner, name, getattr(self, name), 0.0, 1e6, unit, lo_open=True)


class MomentumKF:
    """Linear Kalman filter on ``[c, l, k, b_f, b_tau]``; ``predict`` each tick with the measured
    wrenches, ``update`` with the kinematic ``c, l, k``. Preallocated; ~tens of us per tick."""

    def __init__(self, config: MomentumKFConfig | None = None) -> None:
        self.config = cfg = config or MomentumKFConfig()
        self.x_hat = np.zeros(N_STATE)
        self.P = np.zeros((N_STATE, N_STATE))
        self._Phi = np.eye(N_STATE)
        self._Q = np.zeros((N_STATE, N_STATE))
        self._R = np.diag(np.repeat([cfg.sigma_meas_c, cfg.sigma_meas_l, cfg.sigma_meas_k], 3) ** 2)
        self._innov = np.zeros(9)
        self._g = np.zeros(N_STATE)
        self._dt = math.nan
        self._q_kk_diag = 0.0
        idx = np.arange(N_STATE * N_STATE).reshape(N_STATE, N_STATE)
        self._idx_phi = np.concatenate([idx[6:9, 0:3].ravel(), idx[6:9, 3:6].ravel(), idx[6:9, 9:12].ravel()])
        self._idx_q = np.concatenate([idx[3:6, 6:9].ravel(), idx[6:9, 3:6].ravel(), idx[6:9, 6:9].ravel()])
        self.reset(np.zeros(3), np.zeros(3), np.zeros(3))

    def reset(self, c: np.ndarray, l: np.ndarray, k: np.ndarray) -> None:
        """Start at ``(c, l, k)`` with zero offsets; the prior covariance is the measurement noise
        for ``c, l, k`` and the configured offset priors."""
        cfg = self.config
        self.x_hat[:] = 0.0
        self.x_hat[0:3], self.x_hat[3:6], self.x_hat[6:9] = c, l, k
        self.P[:] = 0.0
        self.P[0:9, 0:9] = self._R
        self.P[9:12, 9:12] = np.eye(3) * cfg.init_sigma_bias_force**2
        self.P[12:15, 12:15] = np.eye(3) * cfg.init_sigma_bias_torque**2

    def predict(self, wrenches: np.ndarray, p_feet: np.ndarray, dt: float) -> None:
        """Propagate over ``dt`` (s) with the measured ``wrenches`` (2, 6) ``[F, tau]`` on the robot
        at ``p_feet`` (2, 3) (sole centres / sensor points, world; LEFT=0, RIGHT=1)."""
        cfg = self.config
        m = cfg.mass
        w = wrenches.tolist()
        p = p_feet.tolist()
        c = self.x_hat[0:3].tolist()
        fx, fy, fz = (w[0][j] + w[1][j] for j in range(3))
        ax, ay, az = fx / m, fy / m, fz / m - cfg.gravity
        # moment of the measured wrenches about the world origin
        m0 = [w[0][3 + j] + w[1][3 + j] for j in range(3)]
        for (px, py, pz), (wx, wy, wz) in ((p[i], w[i][0:3]) for i in (LEFT, RIGHT)):
            m0[0] += py * wz - pz * wy
            m0[1] += pz * wx - px * wz
            m0[2] += px * wy - py * wx

        if dt != self._dt:
            self._set_dt(dt)
        dt2, dt3 = dt * dt / 2.0, dt**3 / 6.0
        # [sum F]x blocks of Phi (k <- c, l, b_f) and the input term of the exact solution
        sx = (0.0, -fz, fy, fz, 0.0, -fx, -fy, fx, 0.0)
        Phi = self._Phi
        Phi.flat[self._idx_phi] = [v * s for s in (dt, dt2 / m, -dt3 / m) for v in sx]
        g = self._g
        g[0:9] = (
            ax * dt2, ay * dt2, az * dt2, m * ax * dt, m * ay * dt, m * az * dt,
            m0[0] * dt + (fy * az - fz * ay) * dt3,
            m0[1] * dt + (fz * ax - fx * az) * dt3,
            m0[2] * dt + (fx * ay - fy * ax) * dt3,
        )
        self.x_hat = Phi @ self.x_hat + g

        # process noise of the foot wrench noise through G (lever arms r_i = p_i - c)
        sf2 = cfg.sigma_force**2 * dt * dt
        r = [[p[i][j] - c[j] for j in range(3)] for i in (LEFT, RIGHT)]
        rx, ry, rz = (r[0][j] + r[1][j] for j in range(3))
        q_lk = (0.0, rz * sf2, -ry * sf2, -rz * sf2, 0.0, rx * sf2, ry * sf2, -rx * sf2, 0.0)
        q_kk = [-sf2 * (r[0][a] * r[0][b] + r[1][a] * r[1][b]) for a in range(3) for b in range(3)]
        diag = sf2 * sum(v * v for ri in r for v in ri) + self._q_kk_diag
        q_kk[0] += diag
        q_kk[4] += diag
        q_kk[8] += diag
        Q = self._Q
        Q.flat[self._idx_q] = [*q_lk, *(-v for v in q_lk), *q_kk]
        self.P = Phi @ self.P @ Phi.T + Q

    def _set_dt(self, dt: float) -> None:
        """Cache the parts of Phi and Q that depend on ``dt`` only."""
        cfg = self.config
        m = cfg.mass
        self._dt = dt
        I3 = np.eye(3)
        Phi, Q = self._Phi, self._Q
        Phi[0:3, 3:6] = I3 * (dt / m)
        Phi[0:3, 9:12] = I3 * (-dt * dt / (2.0 * m))
        Phi[3:6, 9:12] = I3 * (-dt)
        Phi[6:9, 12:15] = I3 * (-dt)
        sf2, st2 = cfg.sigma_force**2 * dt * dt, cfg.sigma_torque**2 * dt * dt
        Q[0:3, 0:3] = I3 * (cfg.sigma_model_c**2 * dt)
        Q[3:6, 3:6] = I3 * (2.0 * sf2 + cfg.sigma_model_l**2 * dt)
        Q[9:12, 9:12] = I3 * (cfg.sigma_force_bias**2 * dt)
        Q[12:15, 12:15] = I3 * (cfg.sigma_torque_bias**2 * dt)
        self._q_kk_diag = 2.0 * st2 + cfg.sigma_model_k**2 * dt

    def update(self, c_meas: np.ndarray, l_meas: np.ndarray, k_meas: np.ndarray) -> None:
        """Correct with the kinematic CoM (m), linear (kg m/s) and angular (N m s) momentum, world."""
        innov = self._innov
        innov[0:3], innov[3:6], innov[6:9] = c_meas, l_meas, k_meas
        innov -= self.x_hat[0:9]
        P = self.P
        S = P[0:9, 0:9] + self._R
        _, Kt, info = lapack.dposv(S, P[0:9, :])  # K' = S^-1 H P (H selects c, l, k)
        if info != 0:
            raise np.linalg.LinAlgError("MomentumKF: innovation covariance not positive definite")
        self.x_hat += Kt.T @ innov
        P -= Kt.T @ P[0:9, :]
        self.P = 0.5 * (P + P.T)


class LowPassMomentum:
    """Baseline: first-order low-pass filter on the kinematic ``c, l, k`` (cut-off in Hz)."""

    def __init__(self, cutoff_hz: float, dt: float) -> None:
        check_range("LowPassMomentum", "cutoff_hz", cutoff_hz, 0.0, 0.5 / dt, "Hz", lo_open=True)
        tau = 1.0 / (2.0 * math.pi * cutoff_hz)
        self.alpha = dt / (dt + tau)
        self.x_hat: np.ndarray | None = None

    def update(self, c_meas: np.ndarray, l_meas: np.ndarray, k_meas: np.ndarray) -> np.ndarray:
        """Filter one sample; returns ``x_hat`` (9,) = ``[c, l, k]``."""
        z = np.concatenate([c_meas, l_meas, k_meas])
        if self.x_hat is None:
            self.x_hat = z
        else:
            self.x_hat += self.alpha * (z - self.x_hat)
        return self.x_hat


class WrenchIntegrator:
    """Baseline: dead reckoning of ``c, l, k`` from the measured wrenches (drifts with F/T offsets)."""

    def __init__(self, x0: np.ndarray, mass: float = TOTAL_MASS, gravity: float = GRAVITY) -> None:
        self.x_hat = np.array(x0, dtype=float)
        self.mass, self.gravity = mass, gravity

    def predict(self, wrenches: np.ndarray, p_feet: np.ndarray, dt: float) -> np.ndarray:
        """Integrate exactly over ``dt`` with ``wrenches`` (2, 6) at ``p_feet`` (2, 3); returns (9,)."""
        self.x_hat = momentum_rollout(
            self.x_hat, wrenches_to_u(wrenches)[None], p_feet[None], dt, self.mass, self.gravity
        )[1]
        return self.x_hat

