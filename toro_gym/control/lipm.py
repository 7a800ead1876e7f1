"""LIPM / cart-table ZMP preview control (Kajita et al. 2003), the CoP-tracking baseline.

Per horizontal axis the cart-table state ``x = [c, c_dot, c_ddot]`` (m, m/s, m/s^2) is driven by
the CoM jerk ``u`` (m/s^3) held over ``dt``; the ZMP (= CoP) is ``p = c - (z_c / g) c_ddot``. The
preview servo of Katayama et al. (integrated ZMP error, preview of ``N_L`` future references)::

    u_k = -G_I sum_{i<=k} (p_i - p_ref_i) - G_x x_k - sum_{j=1}^{N_L} G_d(j) p_ref_{k+j}

minimizes ``sum Q_e e^2 + R du^2`` over the incremental system; the gains come from the discrete
algebraic Riccati equation. The same gains act on both axes (columns x, y of every array).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from toro_gym._validate import check_range
from toro_gym.constants import GRAVITY


@dataclass(frozen=True)
class LIPMPreviewConfig:
    """Cart-table preview controller settings (Kajita 2003 used dt 5 ms, 1.6 s preview, R/Q 1e-6)."""

    dt: float = 0.005
    """Control interval, s."""
    com_height: float = 0.87
    """Constant CoM height above the support plane z_c, m."""
    preview_time: float = 1.6
    """Preview window N_L dt, s."""
    q_e: float = 1.0
    """Weight on the ZMP error, 1/m^2."""
    r: float = 1e-6
    """Weight on the jerk increment, s^6/m^2."""
    gravity: float = GRAVITY
    """m/s^2."""

    def __post_init__(self) -> None:
        owner = "LIPMPreviewConfig"
        check_range(owner, "dt", self.dt, 0.0, 0.1, "s", lo_open=True)
        check_range(owner, "com_height", self.com_height, 0.0, 5.0, "m", lo_open=True)
        check_range(owner, "preview_time", self.preview_time, 0.0, 10.0, "s", lo_open=True)
        check_range(owner, "q_e", self.q_e, 0.0, 1e12, lo_open=True)
        check_range(owner, "r", self.r, 0.0, 1e12, lo_open=True)
        check_range(owner, "gravity", self.gravity, 0.0, 100.0, "m/s^2", lo_open=True)
        if self.preview_time < self.dt:
            raise ValueError(f"{owner}.preview_time = {self.preview_time!r}: must be >= dt = {self.dt!r} s")


class LIPMPreview:
    """Cart-table model and preview gains ``G_I`` (scalar), ``G_x`` (3,), ``G_d`` (N_L,)."""

    def __init__(self, config: LIPMPreviewConfig | None = None) -> None:
        self.config = cfg = config or LIPMPreviewConfig()
        dt = cfg.dt
        self.A = np.array([[1.0, dt, dt * dt / 2], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
        self.b = np.array([dt**3 / 6, dt * dt / 2, dt])
        self.c = np.array([1.0, 0.0, -cfg.com_height / cfg.gravity])
        self.n_preview = int(round(cfg.preview_time / dt))

        # incremental system: [e_k; dx_k] with e = p - p_ref
        A1 = np.eye(4)
        A1[0, 1:] = self.c @ self.A
        A1[1:, 1:] = self.A
        b1 = np.concatenate([[self.c @ self.b], self.b])[:, None]
        Q1 = np.diag([cfg.q_e, 0.0, 0.0, 0.0])
        P = scipy.linalg.solve_discrete_are(A1, b1, Q1, np.array([[cfg.r]]))
        s = cfg.r + (b1.T @ P @ b1).item()
        K = (b1.T @ P @ A1).ravel() / s
        self.G_I = float(K[0])
        self.G_x = K[1:]
        A_c = A1 - b1 * K
        X = -A_c.T @ P[:, :1]
        self.G_d = np.empty(self.n_preview)
        self.G_d[0] = -self.G_I
        for j in range(1, self.n_preview):
            self.G_d[j] = (b1.T @ X).item() / s
            X = A_c.T @ X

    def zmp(self, state: np.ndarray) -> np.ndarray:
        """ZMP (..., 2) of cart-table states (..., 3, 2)."""
        return np.einsum("i,...ij->...j", self.c, state)

    def simulate(self, zmp_ref: np.ndarray, com0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Track ``zmp_ref`` (T + N_L, 2) from rest at ``com0`` (2,) for T steps.

        Returns the states ``x_0..x_T`` (T+1, 3, 2) and the ZMP ``p_0..p_{T-1}`` (T, 2)."""
        zmp_ref = np.asarray(zmp_ref, dtype=float)
        n_l = self.n_preview
        steps = len(zmp_ref) - n_l
        if steps < 1:
            raise ValueError(f"LIPMPreview.simulate: zmp_ref needs more than N_L = {n_l} samples")
        x = np.zeros((steps + 1, 3, 2))
        x[0, 0] = com0
        p = np.empty((steps, 2))
        err_sum = np.zeros(2)
        for k in range(steps):
            p[k] = self.c @ x[k]
            err_sum += p[k] - zmp_ref[k]
            jerk = -self.G_I * err_sum - self.G_x @ x[k] - self.G_d @ zmp_ref[k + 1 : k + 1 + n_l]
            x[k + 1] = self.A @ x[k] + np.outer(self.b, jerk)
        return x, p
