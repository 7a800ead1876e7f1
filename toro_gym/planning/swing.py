"""Swing-foot trajectories: fifth-order polynomials per Cartesian coordinate (paper Section II-B).

The six coordinates ``(x, y, z, roll, pitch, yaw)`` of the sole centre move from the lift-off
pose to the touchdown pose over the swing time T. x, y, roll, pitch and yaw each follow one
rest-to-rest quintic over the whole swing (normalised time ``s = (t - t_lo)/T``)::

    p(s) = p0 + (p1 - p0) (10 s^3 - 15 s^4 + 6 s^5)       p', p'' = 0 at s = 0 and s = 1

The vertical motion is two rest-to-rest quintics: up from the lift-off height to the apex
``max(z0, z1) + step_height`` over ``[0, f T]`` and down to the touchdown height over
``[f T, T]`` (``f = swing_apex``); optionally the horizontal motion starts late
(``horizontal_start``) and ends early (``horizontal_end``). Velocity and acceleration are zero at lift-off, at
touchdown and (vertically) at the apex, so the foot reference is C^2 across the whole step.

The swing is stored as pieces split at the apex (and at ``horizontal_start``, ``horizontal_end``),
each a ``(6 powers, 6 coordinates)`` matrix of coefficients in the piece's own normalised time
``sigma in [0, 1]``: the quintics re-expanded on each piece by binomial expansion. Coefficients in
normalised time do not depend on T, so retiming a step (replanning) only changes the piece durations.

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


@lru_cache(maxsize=256)
def _rest_to_rest_on(a: float, b: float) -> np.ndarray:
    """Coefficients in sigma of r(a + b sigma), r the unit rest-to-rest quintic (binomial expansion):
    the quintic re-expanded on a piece of its own normalised time."""
    c = np.zeros(6)
    for j in range(6):
        c[j] = b**j * sum(REST_TO_REST[k] * math.comb(k, j) * a ** (k - j) for k in range(j, 6))
    c.flags.writeable = False
    return c


_HOLD = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0])
"""The unit quintic after its end: constant 1."""
_WAIT = np.zeros(6)
"""The unit quintic before its start: constant 0."""


class SwingTrajectory:
    """One swing from ``start`` to ``end`` over ``[t_start, t_start + duration]``.

    ``horizontal_end`` (fraction of the swing, >= ``apex``; 1 = the paper's single quintic) ends the
    horizontal and angular motion early, so the foot comes down vertically over the rest of the
    swing: clears the edge of a raised surface ahead (the mattress) that a foot arriving on a
    diagonal would catch. ``horizontal_start`` (<= ``apex``; 0 = the paper's) starts it late, so the
    foot first rises vertically: a trailing foot lifting next to the edge of a raised surface ahead
    (a mattress patch of the mixed course) clears it instead of tripping on it. The swing is split
    at the apex, ``horizontal_start`` and ``horizontal_end`` into up to four polynomial pieces."""

    def __init__(
        self,
        start: FootPose,
        end: FootPose,
        height: float,
        apex: float = 0.5,
        t_start: float = 0.0,
        duration: float = 1.0,
        horizontal_end: float = 1.0,
        horizontal_start: float = 0.0,
    ):
        if not 0.0 < apex < 1.0:
            raise ValueError(f"SwingTrajectory.apex = {apex!r}: must be in (0, 1)")
        if height < 0.0:
            raise ValueError(f"SwingTrajectory.height = {height!r}: must be >= 0")
        if not apex <= horizontal_end <= 1.0:
            raise ValueError(f"SwingTrajectory.horizontal_end = {horizontal_end!r}: must be in [apex, 1]")
        if not 0.0 <= horizontal_start <= apex:
            raise ValueError(f"SwingTrajectory.horizontal_start = {horizontal_start!r}: must be in [0, apex]")
        self.start, self.end = start, end
        self.apex = float(apex)
        self.height = float(height)
        self.t_start = float(t_start)
        self.duration = float(duration)
        q0, q1 = start.as_vector(), end.as_vector()
        f, h0, h = self.apex, float(horizontal_start), float(horizontal_end)
        dq = q1 - q0
        z_apex = max(q0[2], q1[2]) + self.height
        bounds = sorted({0.0, h0, f, h, 1.0})
        pieces = []
        for a, b in zip(bounds[:-1], bounds[1:]):
            w = b - a
            # horizontal and angles: r((s - h0) / (h - h0)) on [h0, h], at rest before and after
            if b <= h0:
                r_xy = _WAIT
            elif b <= h:
                r_xy = _rest_to_rest_on((a - h0) / (h - h0), w / (h - h0))
            else:
                r_xy = _HOLD
            piece = r_xy[:, None] * dq[None, :]
            piece[0] += q0
            # vertical: up quintic on [0, f], down quintic on [f, 1]
            if b <= f:
                piece[:, 2] = _rest_to_rest_on(a / f, w / f) * (z_apex - q0[2])
                piece[0, 2] += q0[2]
            else:
                piece[:, 2] = _rest_to_rest_on((a - f) / (1 - f), w / (1 - f)) * (q1[2] - z_apex)
                piece[0, 2] += z_apex
            pieces.append(piece)
        self.pieces = tuple(pieces)
        """Coefficient matrices (6 powers, 6 coords) of the pieces in their own sigma in [0, 1]."""
        self.fractions = tuple(b - a for a, b in zip(bounds[:-1], bounds[1:]))
        """Duration of each piece as a fraction of the swing time."""
        self._ends = tuple(bounds[1:])
        self.planar_rotation = bool(q0[3] == q1[3] and q0[4] == q1[4])
        """Roll and pitch constant: omega = (0, 0, yaw') exactly."""

    def evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(q, qd, qdd)``, each ``[x, y, z, roll, pitch, yaw]`` and its time derivatives
        (rpy rates, not angular velocity); clamped to the end poses outside the swing."""
        s = (t - self.t_start) / self.duration
        s = min(max(s, 0.0), 1.0)
        a = 0.0
        for piece, w, b in zip(self.pieces, self.fractions, self._ends):
            if s <= b or b == 1.0:
                return poly_eval(piece, (s - a) / w, 1.0 / (w * self.duration))
            a = b
        raise AssertionError("unreachable")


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


def matrix_rpy(R) -> tuple[float, float, float]:
    """``(roll, pitch, yaw)`` of ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (the inverse of :func:`rpy_matrix`;
    pitch in [-pi/2, pi/2])."""
    return (math.atan2(R[2, 1], R[2, 2]), -math.asin(max(-1.0, min(1.0, R[2, 0]))),
            math.atan2(R[1, 0], R[0, 0]))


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
