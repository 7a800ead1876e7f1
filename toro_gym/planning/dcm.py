"""Closed-form DCM / VRP / CoM reference over a piecewise-linear VRP (paper Section II-A).

Definitions (paper eqs. (1)-(3), world frame, 3-vectors)::

    xi = x + b xdot          (1)  divergent component of motion (DCM)
    v  = x - b^2 xddot       (2)  virtual repellent point (VRP)
    v  = xi - b xidot        (3)  so  xidot = (xi - v) / b,   xdot = (xi - x) / b
    b  = sqrt(dz / g)        dz = GaitConfig.com_height

The VRP is a continuous piecewise-linear function through knots ``(t_j, V_j)``, j = 0..K
(Englsberger et al., the paper's refs [10], [11]). On the segment j, with local time
``tau = t - t_j`` in ``[0, T_j]``, ``T_j = t_{j+1} - t_j`` and slope ``vd_j = (V_{j+1} - V_j)/T_j``::

    v(tau)  = V_j + vd_j tau

**DCM, solved backward.** ``xidot = (xi - v)/b`` is unstable forward in time, so it is integrated
backward from a terminal value. A particular solution of the linear VRP is ``v + b vd`` (check:
its rate ``vd`` equals ``((v + b vd) - v)/b``), and the homogeneous solution is ``exp(tau/b)``::

    xi(tau) = v(tau) + b vd_j + alpha_j exp((tau - T_j)/b),
    alpha_j = xi_{j+1} - V_{j+1} - b vd_j                       (xi(T_j) = xi_{j+1})

Evaluated at ``tau = 0`` this is the backward recursion over the knots, with
``e_j = exp(-T_j/b)`` and ``beta_j = b (1 - e_j)/T_j``::

    xi_j = (1 - beta_j) V_j + (beta_j - e_j) V_{j+1} + e_j xi_{j+1},     xi_K = V_K

The terminal constraint ``xi_K = V_K`` (final DCM on the final VRP waypoint) makes the DCM come to
rest at the end (``xidot = 0`` by (3)).

**CoM, solved forward.** ``xdot = (xi - x)/b`` is stable forward. Its particular solutions are
``v(tau)`` for the linear part (``vdot = vd = ((v + b vd) - v)/b``) and ``alpha/2 exp((tau-T)/b)``
for the exponential part; the homogeneous one is ``exp(-tau/b)``::

    x(tau)     = v(tau) + alpha_j/2 exp((tau - T_j)/b) + gamma_j exp(-tau/b),
    gamma_j    = x_j - V_j - alpha_j/2 e_j                       (x(0) = x_j)
    x_{j+1}    = V_{j+1} + alpha_j/2 (1 - e_j^2) - e_j V_j + e_j x_j
    xdot(tau)  = vd_j + alpha_j/(2b) exp((tau - T_j)/b) - gamma_j/b exp(-tau/b)
    xddot(tau) = alpha_j/(2b^2) exp((tau - T_j)/b) + gamma_j/b^2 exp(-tau/b)  = (x - v)/b^2

All six outputs are linear in the basis ``[1, tau, exp((tau - T_j)/b), exp(-tau/b)]`` (both
exponents are <= 0 inside a segment, so nothing overflows), so one ``(4,) @ (4, 18)`` product
per sample gives CoM position, velocity, acceleration, DCM, DCM rate and VRP.

**Continuity.** The VRP is continuous, so ``xi`` is C^1 (``xidot = (xi - v)/b``), and the CoM is
C^2: ``xddot = (x - v)/b^2`` is continuous; only the jerk ``(xdot - vd)/b^2`` steps at knots.

**Boundary conditions by extra waypoints.** ``xi`` is fixed by the future VRP, ``x`` by its start
value. To start at rest at a given CoM ``x0`` we need ``v(0) = x0`` (so ``xddot(0) = 0``) and
``xi(0) = x0`` (so ``xdot(0) = 0``). The first holds by making ``x0`` the first knot; the second by
inserting one extra knot after it whose value is free (the paper's standing-to-walking waypoint).
Because everything is linear in the knot values, ``xi(0)`` is affine in that free value with a
scalar coefficient (``kappa > 0``: the DCM is the exponentially weighted future average of the
VRP, ``xi(t) = 1/b int_t^inf exp(-(s-t)/b) v(s) ds``, and the free knot is a positive hat), so it
is solved exactly. ``anchored_solution`` generalises this: an anchor at time ``t_a`` with given
``x(t_a)``, ``xi(t_a)`` and ``v(t_a)``, and free waypoint amplitudes (each a column of knot
weights: one knot, or a hat sampled at the knots it covers) for up to two conditions
(``xi(t_a)`` and, optionally, ``x(t_K) = V_K``, i.e. the CoM also at rest at the end). Replanning
(``reference.py``) uses the same anchor at the replanning instant.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Sequence

import numpy as np

_BLOCK = 64
"""Knots per dense block in the scans: O(K * _BLOCK) work, exact for any plan length."""

N_OUT = 18
"""Floats in one sample: com_pos, com_vel, com_acc, dcm, dcm_vel, vrp (3 each, in this order)."""

SLICES = {
    "com_pos": slice(0, 3),
    "com_vel": slice(3, 6),
    "com_acc": slice(6, 9),
    "dcm": slice(9, 12),
    "dcm_vel": slice(12, 15),
    "vrp": slice(15, 18),
}


def merge_knots(times: np.ndarray, tol: float = 1e-6) -> np.ndarray:
    """Sorted knot times with neighbours closer than ``tol`` merged (the first one is kept)."""
    t = np.sort(np.asarray(times, dtype=float))
    keep = np.ones(t.shape, dtype=bool)
    keep[1:] = np.diff(t) > tol
    return t[keep]


def _segment_terms(t: np.ndarray, b: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    T = np.diff(t)
    if np.any(T <= 0.0):
        raise ValueError("VRP knot times must be strictly increasing")
    e = np.exp(-T / b)
    beta = -b * np.expm1(-T / b) / T
    return T, e, beta


def backward_dcm(t: np.ndarray, V: np.ndarray, b: float, terms: tuple | None = None) -> np.ndarray:
    """DCM at every knot, solved backward from ``xi_K = V_K``.

    ``t`` is (K+1,), ``V`` is (K+1, m) with any number of independent columns m.
    """
    t = np.asarray(t, dtype=float)
    V = np.asarray(V, dtype=float)
    _, e, beta = _segment_terms(t, b) if terms is None else terms
    c = (1.0 - beta)[:, None] * V[:-1] + (beta - e)[:, None] * V[1:]
    xi = np.empty_like(V)
    xi[-1] = V[-1]
    hi = len(t) - 1  # knot index whose DCM is known
    while hi > 0:
        lo = max(0, hi - _BLOCK)
        tb = t[lo : hi + 1]
        # xi_j = sum_{k=j}^{hi-1} exp(-(t_k - t_j)/b) c_k + exp(-(t_hi - t_j)/b) xi_hi
        G = np.triu(np.exp(-np.abs(tb[None, :-1] - tb[:-1, None]) / b))
        xi[lo:hi] = G @ c[lo:hi] + np.exp(-(tb[-1] - tb[:-1]) / b)[:, None] * xi[hi]
        hi = lo
    return xi


def forward_com(
    t: np.ndarray, V: np.ndarray, xi: np.ndarray, x_start: np.ndarray, b: float, terms: tuple | None = None
) -> np.ndarray:
    """CoM at every knot, integrated forward from ``x(t_0) = x_start`` (closed form per segment)."""
    t = np.asarray(t, dtype=float)
    V = np.asarray(V, dtype=float)
    T, e, _ = _segment_terms(t, b) if terms is None else terms
    vd = (V[1:] - V[:-1]) / T[:, None]
    alpha = xi[1:] - V[1:] - b * vd
    f = V[1:] + 0.5 * alpha * (1.0 - e * e)[:, None] - e[:, None] * V[:-1]
    x = np.empty_like(V)
    x[0] = x_start
    lo = 0
    n = len(t) - 1
    while lo < n:
        hi = min(n, lo + _BLOCK)
        tb = t[lo : hi + 1]
        # x_j = sum_{k=lo}^{j-1} exp(-(t_j - t_{k+1})/b) f_k + exp(-(t_j - t_lo)/b) x_lo,  j in (lo, hi]
        G = np.tril(np.exp(-np.abs(tb[1:, None] - tb[None, 1:]) / b))
        x[lo + 1 : hi + 1] = G @ f[lo:hi] + np.exp(-(tb[1:] - tb[0]) / b)[:, None] * x[lo]
        lo = hi
    return x


def segment_table(
    t: np.ndarray, V: np.ndarray, xi: np.ndarray, x: np.ndarray, b: float, terms: tuple | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-segment sampling coefficients.

    Returns ``(t0 (K,), T (K,), C (K, 4, 18))``: on segment j the sample is
    ``[1, tau, exp((tau - T_j)/b), exp(-tau/b)] @ C[j]`` with ``tau = t - t0[j]``.
    """
    t = np.asarray(t, dtype=float)
    T, e, _ = _segment_terms(t, b) if terms is None else terms
    K = len(T)
    v0 = V[:-1, :3]
    vd = (V[1:, :3] - V[:-1, :3]) / T[:, None]
    alpha = xi[1:, :3] - V[1:, :3] - b * vd
    gamma = x[:-1, :3] - v0 - 0.5 * alpha * e[:, None]
    C = np.zeros((K, 4, 6, 3))
    # com_pos
    C[:, 0, 0] = v0
    C[:, 1, 0] = vd
    C[:, 2, 0] = 0.5 * alpha
    C[:, 3, 0] = gamma
    # com_vel
    C[:, 0, 1] = vd
    C[:, 2, 1] = alpha / (2.0 * b)
    C[:, 3, 1] = -gamma / b
    # com_acc
    C[:, 2, 2] = alpha / (2.0 * b * b)
    C[:, 3, 2] = gamma / (b * b)
    # dcm
    C[:, 0, 3] = v0 + b * vd
    C[:, 1, 3] = vd
    C[:, 2, 3] = alpha
    # dcm_vel
    C[:, 0, 4] = vd
    C[:, 2, 4] = alpha / b
    # vrp
    C[:, 0, 5] = v0
    C[:, 1, 5] = vd
    return t[:-1].copy(), T, C.reshape(K, 4, N_OUT)


def anchored_solution(
    t: np.ndarray,
    V_base: np.ndarray,
    shapes: Sequence[np.ndarray],
    b: float,
    x_start: np.ndarray,
    xi_start: np.ndarray | None = None,
    rest_at_end: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Knot values, DCM and CoM meeting boundary conditions through free waypoint amplitudes.

    ``V = V_base + sum_i shapes[i] h_i``: each shape is a ``(K+1,)`` column of knot weights (a
    unit vector for a single free knot, or a hat sampled at several knots) and each ``h_i`` an
    unknown 3-vector, chosen so that ``xi(t_0) = xi_start`` (if given) and ``x(t_K) = V_K`` (if
    ``rest_at_end``). The number of conditions must equal ``len(shapes)``. Everything is linear
    in the knot values, so the shape columns are solved alongside the base in one pass and the
    conditions form a small scalar system shared by the three axes.

    Returns ``(V, xi, x, h)``, ``h`` being ``(len(shapes), 3)``.
    """
    t = np.asarray(t, dtype=float)
    V_base = np.asarray(V_base, dtype=float)
    x_start = np.asarray(x_start, dtype=float)
    n_free = len(shapes)
    n_cond = int(xi_start is not None) + int(rest_at_end)
    if n_cond != n_free:
        raise ValueError(f"{n_cond} boundary conditions need {n_cond} free waypoints, got {n_free}")
    terms = _segment_terms(t, b)
    if n_free == 0:
        xi = backward_dcm(t, V_base, b, terms)
        return V_base, xi, forward_com(t, V_base, xi, x_start, b, terms), np.zeros((0, 3))
    E = np.stack([np.asarray(s, dtype=float) for s in shapes], axis=1)
    V_aug = np.hstack([V_base, E])
    xi_aug = backward_dcm(t, V_aug, b, terms)
    x_aug = forward_com(t, V_aug, xi_aug, np.concatenate([x_start, np.zeros(n_free)]), b, terms)
    rows, rhs = [], []
    if xi_start is not None:
        rows.append(xi_aug[0, 3:])
        rhs.append(np.asarray(xi_start, dtype=float) - xi_aug[0, :3])
    if rest_at_end:
        # x_K(h) - V_K(h) = 0
        rows.append(x_aug[-1, 3:] - E[-1])
        rhs.append(V_base[-1] - x_aug[-1, :3])
    M, R = np.array(rows), np.array(rhs)
    if n_free == 2:  # Cramer's rule: a 2x2 solve without LAPACK's call overhead
        det = M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]
        h = np.array([M[1, 1] * R[0] - M[0, 1] * R[1], M[0, 0] * R[1] - M[1, 0] * R[0]]) / det
    else:
        h = np.linalg.solve(M, R)
    V = V_base + E @ h
    xi = xi_aug[:, :3] + xi_aug[:, 3:] @ h
    x = x_aug[:, :3] + x_aug[:, 3:] @ h
    return V, xi, x, h


def hat_gain(tau: float, b: float) -> float:
    """DCM change at a hat's start per unit hat amplitude (hat 0 -> 1 -> 0 over [0, tau, 2 tau]).

    ``kappa = 1/b int_0^{2 tau} exp(-u/b) hat(u) du`` (infinite-horizon DCM); it peaks at
    ``tau ~= 1.25 b`` (``kappa ~= 0.40``): a DCM mismatch ``d`` needs a VRP deviation ``d / kappa``.
    """
    a = tau / b
    # int_0^a e^{-s} s/a ds + int_a^{2a} e^{-s} (2 - s/a) ds
    first = (1.0 - math.exp(-a) * (1.0 + a)) / a
    second = (math.exp(-a) * (a - 1.0) + math.exp(-2.0 * a)) / a
    return first + second


class DcmTrajectory:
    """The piecewise closed form: segments ``(t0, T, C)`` plus the knots they came from.

    ``sample_into`` clamps ``t`` to ``[t_start, t_end]``; the plan starts and ends at rest, so
    the clamped values are the standing states.
    """

    __slots__ = ("b", "inv_b", "t0", "_t0_list", "T", "C", "t_end", "knot_t", "knot_v", "_basis")

    def __init__(
        self, t0: np.ndarray, T: np.ndarray, C: np.ndarray, b: float, knot_t: np.ndarray, knot_v: np.ndarray
    ):
        self.b = float(b)
        self.inv_b = 1.0 / self.b
        self.t0 = np.asarray(t0, dtype=float)
        self._t0_list = self.t0.tolist()
        self.T = np.asarray(T, dtype=float)
        self.C = np.ascontiguousarray(C)
        self.t_end = float(self.t0[-1] + self.T[-1])
        self.knot_t = knot_t
        self.knot_v = knot_v
        self._basis = np.ones(4)

    @classmethod
    def from_knots(
        cls, t: np.ndarray, V: np.ndarray, xi: np.ndarray, x: np.ndarray, b: float
    ) -> DcmTrajectory:
        t0, T, C = segment_table(t, V, xi, x, b)
        return cls(t0, T, C, b, np.asarray(t, dtype=float).copy(), np.asarray(V, dtype=float)[:, :3].copy())

    def sample_into(self, t: float, out: np.ndarray) -> None:
        """Write the 18 outputs (see ``SLICES``) at time ``t`` into ``out``."""
        t0 = self._t0_list
        if t <= t0[0]:
            t = t0[0]
            j = 0
        else:
            if t > self.t_end:
                t = self.t_end
            j = bisect_right(t0, t) - 1
        tau = t - t0[j]
        basis = self._basis
        basis[1] = tau
        basis[2] = math.exp((tau - self.T[j]) * self.inv_b)
        basis[3] = math.exp(-tau * self.inv_b)
        np.dot(basis, self.C[j], out=out)

    def sample(self, t: float) -> np.ndarray:
        out = np.empty(N_OUT)
        self.sample_into(t, out)
        return out

    def spliced(self, t_cut: float, tail: DcmTrajectory) -> DcmTrajectory:
        """This trajectory before ``t_cut`` followed by ``tail`` (which must start at ``t_cut``).

        The segment containing ``t_cut`` is kept whole: its coefficients stay valid on the part
        before ``t_cut`` and ``tail`` takes over from ``t_cut`` (exponents stay <= 0).
        """
        n_keep = bisect_right(self._t0_list, t_cut - 1e-12)
        n_knots = int(np.searchsorted(self.knot_t, t_cut - 1e-12, side="right"))
        return DcmTrajectory(
            np.concatenate([self.t0[:n_keep], tail.t0]),
            np.concatenate([self.T[:n_keep], tail.T]),
            np.concatenate([self.C[:n_keep], tail.C]),
            self.b,
            np.concatenate([self.knot_t[:n_knots], tail.knot_t]),
            np.concatenate([self.knot_v[:n_knots], tail.knot_v]),
        )
