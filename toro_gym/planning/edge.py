"""Edge contacts (paper Section II-B): the rear foot rolls onto its front edge, pivots on it, lifts off.

With ``GaitConfig.edge_contacts``, the double support before the lift-off of a foot at least a sole length
behind the stance foot (the rear foot; never the first step, from side by side) is split at
``cop_shift``::

    t_shift = t_lo - t_ds        t_pivot = t_lo - T_p,  T_p = (1 - cop_shift) t_ds        t_lo
    |-- CoP shift: the foot flat, --|-- pivot: the foot turns about its front edge, --|-- swing
    |   its CoP's rear bound moves  |   pitch theta(t) the first half of a quintic      |
    |   to the front edge (cop_edge |   0 -> 2 theta_lo over 2 T_p (pivot weight        |
    |   0 -> 1, linear)             |   0 -> 1 over min(t_a, T_p / 2))                   |

The foot lifts off at the quintic's midpoint, where the pitch rate is largest (``1.875 theta_lo / T_p``,
``theta_lo = toe_off_pitch``) and its acceleration zero: "at the moment of maximum angular velocity,
which corresponds to the maximum translational velocity of the foot center". The swing then starts from
the pivot's pose, velocity and acceleration (``WalkingReference``: the swing's quintics plus a
correction quintic that carries the pivot's rates at lift-off to rest at touchdown), so the foot's
reference is C^2 through lift-off.

**Pivot kinematics.** The front edge's centre ``e = c_0 + R_0 (L/2, 0, 0)`` (``c_0``, ``R_0`` the flat
stance pose, ``L = FOOT_LENGTH``) stays fixed and the sole turns by ``theta`` about the sole's own y axis
``a = R_0 e_y``::

    R = R_0 Ry(theta),   c = e + d,  d = -R (L/2, 0, 0),
    omega = theta' a,    c' = omega x d,    omega' = theta'' a,    c'' = omega' x d + omega x (omega x d).

**Contact constraints** (:mod:`toro_gym.control.contact_qp`): the CoP's x bounds in the foot frame go from
the (shrunk) sole ``[-c_y, c_y]`` to the edge line ``[L/2, L/2]`` as ``cop_edge`` goes 0 -> 1, so the
contact is a line contact (5 wrench components: ``m_grf`` between 6 and 12 in the paper's footnote) when
the pivot starts; the moment about the edge, which a line contact cannot resist, is the swing
impedance's (24) with the pivot weight, so the foot's pitch tracks its quintic.

**The VRP is left as planned.** In the double support the VRP moves linearly from the rear foot's centre
to the front foot's; at the pivot's start (half way with ``cop_shift`` = 0.5) it is ``S / 2`` ahead of the
rear centre for a step ``S``, which is at least ``min(L/2, S - L/2)``: ahead of the rear foot's front edge
or of the front foot's heel. So while the rear foot can push only at its edge, the VRP lies in the hull of
that edge and the front sole, and the QP can realize it without moving a waypoint.
"""

from __future__ import annotations

import math

import numpy as np

from toro_gym.constants import FOOT_LENGTH
from toro_gym.planning.swing import REST_TO_REST, matrix_rpy, rpy_matrix, world_rates

PEAK_RATE = 1.875
"""The unit rest-to-rest quintic's slope at its midpoint, r'(1/2): the pivot's pitch rate at lift-off is
``PEAK_RATE * toe_off_pitch / T_p``."""


def pivot_pitch(tau: float, theta_lo: float, T_p: float) -> tuple[float, float, float]:
    """The pivot's pitch ``theta`` and its first and second time derivatives ``tau`` seconds into a pivot
    of ``T_p`` seconds that reaches ``theta_lo`` at lift-off (``tau = T_p``): the first half of the
    rest-to-rest quintic from 0 to ``2 theta_lo`` over ``2 T_p``."""
    T = 2.0 * T_p
    s = min(max(tau / T, 0.0), 0.5)
    r = REST_TO_REST
    th = 2.0 * theta_lo * (r[3] * s**3 + r[4] * s**4 + r[5] * s**5)
    dth = 2.0 * theta_lo * (3 * r[3] * s**2 + 4 * r[4] * s**3 + 5 * r[5] * s**4) / T
    ddth = 2.0 * theta_lo * (6 * r[3] * s + 12 * r[4] * s**2 + 20 * r[5] * s**3) / T**2
    return th, dth, ddth


def pivot_state(pos, rpy, theta: float, dtheta: float, ddtheta: float) -> tuple[np.ndarray, ...]:
    """The sole centre's reference while it pivots by ``theta`` (rate ``dtheta``, acceleration
    ``ddtheta``) on the front edge of the flat pose ``(pos, rpy)``: ``(position, velocity, acceleration,
    rpy, angular velocity, angular acceleration)``, each (3,), world (module docstring)."""
    R0 = rpy_matrix(rpy)
    half = 0.5 * FOOT_LENGTH
    edge = np.asarray(pos, dtype=float) + half * R0[:, 0]
    c, s = math.cos(theta), math.sin(theta)
    x_axis = c * R0[:, 0] - s * R0[:, 2]  # R_0 Ry(theta) e_x
    d = -half * x_axis
    a = R0[:, 1]
    w = dtheta * a
    dw = ddtheta * a
    v = np.cross(w, d)
    acc = np.cross(dw, d) + np.cross(w, v)
    R = np.column_stack([x_axis, a, np.cross(x_axis, a)])
    return edge + d, v, acc, np.array(matrix_rpy(R)), w, dw


def rpy_rates(rpy, w, dw) -> tuple[np.ndarray, np.ndarray]:
    """The roll-pitch-yaw rates and second rates of a frame with angles ``rpy`` (R = Rz Ry Rx),
    world angular velocity ``w`` and acceleration ``dw``: the inverse of
    :func:`~toro_gym.planning.swing.world_rates` (singular at pitch +-pi/2)."""
    th, ps = float(rpy[1]), float(rpy[2])
    cps, sps, cth, sth = math.cos(ps), math.sin(ps), math.cos(th), math.sin(th)
    # columns: the roll, pitch and yaw rates' contributions to omega
    E = np.array([[cps * cth, -sps, 0.0], [sps * cth, cps, 0.0], [-sth, 0.0, 1.0]])
    rates = np.linalg.solve(E, np.asarray(w, dtype=float))
    _, dw_rates_only = world_rates(th, ps, rates[0], rates[1], rates[2], 0.0, 0.0, 0.0)
    second = np.linalg.solve(E, np.asarray(dw, dtype=float) - np.asarray(dw_rates_only))
    return rates, second


def reexpand(coef: np.ndarray, a: float, w: float) -> np.ndarray:
    """Coefficients in ``sigma`` of ``p(a + w sigma)``, ``p(s) = sum_k coef[k] s^k`` (``coef`` (6, n)):
    a polynomial of a swing's normalised time on one of its pieces."""
    out = np.zeros_like(coef, dtype=float)
    power = np.array([1.0])  # coefficients of (a + w sigma)^k
    for k in range(coef.shape[0]):
        out[: k + 1] += np.outer(power, coef[k])
        power = np.convolve(power, [a, w])
    return out
