"""Swing-foot trajectories: fifth-order polynomials per Cartesian coordinate (paper Section II-B).

The six coordinates ``(x, y, z, roll, pitch, yaw)`` of the sole centre move from the lift-off
pose to the touchdown pose over the swing time T. x, y, roll, pitch and yaw each follow one
rest-to-rest quintic over the whole swing (normalised time ``s = (t - t_lo)/T``)::

    p(s) = p0 + (p1 - p0) (10 s^3 - 15 s^4 + 6 s^5)       p', p'' = 0 at s = 0 and s = 1

The vertical motion is two rest-to-rest quintics: up from the lift-off height to the apex
``max(z0, z1) + step_height`` over ``[0, f T]`` and down to the touchdown height over
``[f T, T]`` (``f = swing_apex``). Velocity and acceleration are zero at lift-off, at
touchdown and (vertically) at the apex, so the foot reference is C^2 across the whole step.

The swing is stored as two pieces (up, down), each a ``(6 powers, 6 coordinates)`` matrix of
coefficients in the piece's own normalised time ``sigma in [0, 1]``. The x, y and angle
coefficients of the down piece are the whole-swing quintic re-expanded about ``s = f`` (a
quintic fit to its position, velocity and acceleration at both ends is that polynomial
exactly; here it is computed by binomial expansion). Coefficients in normalised time do not
depend on T, so retiming a step (replanning) only changes the piece durations.

Angular velocity and acceleration are returned in the WORLD frame, consistent with the rpy
angles (R = Rz(yaw) Ry(pitch) Rx(roll))::

    omega = e_z yaw' + Rz(yaw) e_y pitch' + Rz(yaw) Ry(pitch) e_x roll'
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from toro_gym.planning.footsteps import FootPose

REST_TO_REST = np.array([0.0, 0.0, 0.0, 10.0, -15.0, 6.0])
"""Coefficients of the unit rest-to-rest quintic 10 s^3 - 15 s^4 + 6 s^5."""


def quintic_coefficients(p0, v0, a0, p1, v1, a1, T: float) -> np.ndarray:
    """Coefficients ``c (6, ...)`` of ``p(t) = sum_k c_k t^k`` meeting position, velocity and
    acceleration at ``t = 0`` and ``t = T`` (arguments broadcast, e.g. one column per coordinate)."""
    p0, v0, a0, p1, v1, a1 = (np.asarray(a, dtype=float) for a in (p0, v0, a0, p1, v1, a1))
    d = p1 - p0
    c3 = (20.0 * d - (8.0 * v1 + 12.0 * v0) * T - (3.0 * a0 - a1) * T**2) / (2.0 * T**3)
    c4 = (-30.0 * d + (14.0 * v1 + 16.0 * v0) * T + (3.0 * a0 - 2.0 * a1) * T**2) / (2.0 * T**4)
    c5 = (12.0 * d - 6.0 * (v1 + v0) * T - (a0 - a1) * T**2) / (2.0 * T**5)
    return np.stack(np.broadcast_arrays(p0, v0, 0.5 * a0, c3, c4, c5))


def poly_eval(c: np.ndarray, s: float, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, first and second derivative of ``sum_k c_k s^k`` (``c`` is (6, n)); the
    derivatives are multiplied by ``scale`` and ``scale**2`` (time = s / scale)."""
    k = np.arange(6)
    p = np.array([s**i for i in k]) @ c
    dp = np.array([i * s ** max(i - 1, 0) for i in k]) @ c
    ddp = np.array([i * (i - 1) * s ** max(i - 2, 0) for i in k]) @ c
    return p, dp * scale, ddp * scale * scale


@lru_cache(maxsize=64)
def _split_rest_to_rest(f: float) -> tuple[np.ndarray, np.ndarray]:
    """Coefficients in sigma of r(f sigma) and r(f + (1 - f) sigma), r the unit rest-to-rest
    quintic: the whole-swing quintic re-expanded on the up and down pieces (binomial expansion)."""
    g = 1.0 - f
    up = REST_TO_REST * f ** np.arange(6)
    down = np.zeros(6)
    for j in range(6):
        down[j] = g**j * sum(REST_TO_REST[k] * math.comb(k, j) * f ** (k - j) for k in range(j, 6))
    up.flags.writeable = False
    down.flags.writeable = False
    return up, down


class SwingTrajectory:
    """One swing from ``start`` to ``end`` over ``[t_start, t_start + duration]``."""

    def __init__(
        self,
        start: FootPose,
        end: FootPose,
        height: float,
        apex: float = 0.5,
        t_start: float = 0.0,
        duration: float = 1.0,
    ):
        if not 0.0 < apex < 1.0:
            raise ValueError(f"SwingTrajectory.apex = {apex!r}: must be in (0, 1)")
        if height < 0.0:
            raise ValueError(f"SwingTrajectory.height = {height!r}: must be >= 0")
        self.start, self.end = start, end
        self.apex = float(apex)
        self.height = float(height)
        self.t_start = float(t_start)
        self.duration = float(duration)
        q0, q1 = start.as_vector(), end.as_vector()
        f = self.apex
        g = 1.0 - f
        up_r, down_r = _split_rest_to_rest(f)
        dq = q1 - q0
        up = up_r[:, None] * dq[None, :]  # (6 powers, 6 coords) in the piece's own sigma
        down = down_r[:, None] * dq[None, :]
        up[0] += q0
        down[0] += q0
        z_apex = max(q0[2], q1[2]) + self.height
        up[:, 2] = REST_TO_REST * (z_apex - q0[2])
        up[0, 2] = q0[2]
        down[:, 2] = REST_TO_REST * (q1[2] - z_apex)
        down[0, 2] = z_apex
        self.pieces = (up, down)
        """Coefficient matrices (6 powers, 6 coords) of the up and down pieces in sigma."""
        self.fractions = (f, g)
        """Duration of each piece as a fraction of the swing time."""
        self.planar_rotation = bool(q0[3] == q1[3] and q0[4] == q1[4])
        """Roll and pitch constant: omega = (0, 0, yaw') exactly."""

    def evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(q, qd, qdd)``, each ``[x, y, z, roll, pitch, yaw]`` and its time derivatives
        (rpy rates, not angular velocity); clamped to the end poses outside the swing."""
        s = (t - self.t_start) / self.duration
        s = min(max(s, 0.0), 1.0)
        f, g = self.fractions
        if s <= f:
            return poly_eval(self.pieces[0], s / f, 1.0 / (f * self.duration))
        return poly_eval(self.pieces[1], (s - f) / g, 1.0 / (g * self.duration))


def rpy_to_world_rates(rpy, rpy_d, rpy_dd) -> tuple[np.ndarray, np.ndarray]:
    """World-frame angular velocity and acceleration from roll-pitch-yaw and their rates."""
    _, th, ps = (float(v) for v in rpy)
    phd, thd, psd = (float(v) for v in rpy_d)
    phdd, thdd, psdd = (float(v) for v in rpy_dd)
    w, dw = world_rates(th, ps, phd, thd, psd, phdd, thdd, psdd)
    return np.array(w), np.array(dw)


def world_rates(
    th, ps, phd, thd, psd, phdd, thdd, psdd
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Scalar kernel of ``rpy_to_world_rates`` (the roll angle itself does not enter)."""
    cps, sps = math.cos(ps), math.sin(ps)
    cth, sth = math.cos(th), math.sin(th)
    w = (-sps * thd + cps * cth * phd, cps * thd + sps * cth * phd, psd - sth * phd)
    dw = (
        -cps * psd * thd - sps * thdd + (-sps * psd * cth - cps * sth * thd) * phd + cps * cth * phdd,
        -sps * psd * thd + cps * thdd + (cps * psd * cth - sps * sth * thd) * phd + sps * cth * phdd,
        psdd - cth * thd * phd - sth * phdd,
    )
    return w, dw


def rpy_matrix(rpy) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )
