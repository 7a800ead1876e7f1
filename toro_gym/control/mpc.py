"""Momentum (centroidal) MPC with CoP output, after the momentum-MPC notes (seed 000).

State ``x = [c, l, k]`` (9,): CoM position (m), linear momentum (kg m/s), angular momentum about
the CoM (N m s), world frame. Input ``u = [F_R, tau_R, F_L, tau_L]`` (12,): the ground reaction
forces (N) and torques (N m) acting on the robot at the sole centres ``p_feet``, world frame, in
the seed's order (right foot first). :func:`u_to_wrenches` / :func:`wrenches_to_u` convert to and
from the project's ``(2, 6)`` wrenches indexed ``LEFT = 0, RIGHT = 1``. Output ``y`` (2,): the CoP
on the support plane ``z = h`` (``h`` = mean sole height of the feet in contact).

Nonlinear model (the seed's momentum dynamics)::

    c_dot = l / m,   l_dot = F_R + F_L + m g,   k_dot = sum_i (p_i - c) x F_i + tau_i
    x_cop = c_x - ((c_z - h) sum F_x + k_dot_y) / sum F_z
    y_cop = c_y - ((c_z - h) sum F_y - k_dot_x) / sum F_z

Linearized about ``(x_bar, u_bar)`` (derived here and checked against finite differences in the
tests; the seed's listing has slips): ``A`` has ``I/m`` (c <- l) and ``[sum F_bar]x`` (k <- c; the
seed's minus sign is a slip), ``B`` is the seed's. ``C = 0`` exactly: the ``-c x F`` part of
``k_dot`` cancels the explicit ``c`` terms, so the CoP depends on the wrenches alone (the seed's
``C`` with entries 2 and ``-2 sum F_x / sum F_z`` is a slip). With ``S = sum F_bar_z`` and the
nominal CoP ``(x_bar_cop, y_bar_cop)``, the non-zero entries of ``D`` for a foot ``i`` in contact:

    dx/dF_ix = (h - p_iz) / S    dx/dF_iz = (p_ix - x_bar_cop) / S    dx/dtau_iy = -1 / S
    dy/dF_iy = (h - p_iz) / S    dy/dF_iz = (p_iy - y_bar_cop) / S    dy/dtau_ix = +1 / S

(the horizontal-force entries vanish for feet on the support plane). A foot out of contact has its
six inputs removed (:func:`linearize`); inside the MPC its columns of ``B`` and ``D`` are zeroed,
which with the block-diagonal ``R`` is the same problem, and its planned wrench is zero.

Discretization (zero-order hold, ``dt`` = the MPC interval): ``expm([[A, B], [0, 0]] dt)`` or the
seed's first-order form ``A_k = I + A dt, B_k = B dt``.

Horizon and timing: stage ``i = 0..N-1`` covers ``[t0 + i dt, t0 + (i+1) dt)``; ``u_i``,
``p_feet[i]``, ``contact[i]`` and ``u_bar[i]`` belong to it. ``x_ref[i]`` and ``cop_ref[i]`` are
the targets at its end, ``t0 + (i+1) dt``: ``x_{i+1}`` and ``y_{i+1} = C_i x_{i+1} + D_i u_i``
(the CoP the input held over stage ``i`` produces; the seed's listing pairs ``y_{k+1}`` with
``u_{k+1}`` and so leaves the last CoP sample uncontrolled). Cost::

    1/2 sum_i |y_{i+1} - cop_ref_i|^2_{Q_y} + |x_{i+1} - x_ref_i|^2_{Q_x} + |u_i - u_bar_i|^2_R

with the seed's nonlinear correction: the free response ``f(x0, u_bar)`` is simulated with the
nonlinear dynamics (exact for piecewise-constant wrenches) and only the deviations from it are
linear. Solved by a Riccati recursion (:meth:`MomentumMPC.solve`, linear in ``N``) or by the
seed's condensed least squares (:meth:`MomentumMPC.solve_condensed`, ``K_Y``, ``K_X``).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from toro_gym._jit import kernel
from toro_gym._validate import check_choice, check_range
from toro_gym.constants import GRAVITY, LEFT, RIGHT, TOTAL_MASS

N_X = 9
N_U = 12
N_Y = 2

U_FOOT = {RIGHT: slice(0, 6), LEFT: slice(6, 12)}
"""Columns of ``u`` holding each foot's wrench ``[F, tau]`` (seed order: right foot first)."""
_F_R, _TAU_R, _F_L, _TAU_L = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12)

WEIGHT_GROUPS = ("cop", "com", "linmom", "angmom", "effort")


def u_to_wrenches(u: np.ndarray) -> np.ndarray:
    """``(..., 12)`` seed-ordered inputs -> ``(..., 2, 6)`` wrenches ``[F, tau]``, LEFT=0, RIGHT=1."""
    u = np.asarray(u, dtype=float)
    w = np.empty((*u.shape[:-1], 2, 6))
    w[..., LEFT, :] = u[..., U_FOOT[LEFT]]
    w[..., RIGHT, :] = u[..., U_FOOT[RIGHT]]
    return w


def wrenches_to_u(wrenches: np.ndarray) -> np.ndarray:
    """``(..., 2, 6)`` wrenches (LEFT=0, RIGHT=1) -> ``(..., 12)`` seed-ordered inputs."""
    wrenches = np.asarray(wrenches, dtype=float)
    u = np.empty((*wrenches.shape[:-2], N_U))
    u[..., U_FOOT[LEFT]] = wrenches[..., LEFT, :]
    u[..., U_FOOT[RIGHT]] = wrenches[..., RIGHT, :]
    return u


def input_mask(contact: np.ndarray) -> np.ndarray:
    """``(..., 2)`` contact flags (LEFT, RIGHT) -> ``(..., 12)`` bool mask of the active inputs."""
    contact = np.asarray(contact, dtype=bool)
    return np.repeat(contact[..., [RIGHT, LEFT]], 6, axis=-1)


def support_height(p_feet: np.ndarray, contact: np.ndarray) -> np.ndarray:
    """Height ``h`` (m) of the support plane: mean sole-centre z of the feet in contact.

    ``p_feet`` (..., 2, 3), ``contact`` (..., 2) -> (...). The CoP is defined on the horizontal
    plane ``z = h``; in double support both soles are assumed at that height (on uneven ground
    the result is the point of zero horizontal moment on that plane)."""
    shape, (p_feet, contact) = _flat_batch((p_feet, 2, float), (contact, 1, bool))
    h = np.empty(len(p_feet))
    _check_support(_support_height(p_feet, contact, h))
    return h.reshape(shape)


def _check_support(ok: bool) -> None:
    if not ok:
        raise ValueError("contact: every stage needs at least one foot in contact (no flight phases)")


def _flat_batch(*specs: tuple) -> tuple[tuple[int, ...], list[np.ndarray]]:
    """``(array, core ndim, dtype)`` triples -> the broadcast batch shape and each array broadcast to
    it and flattened to ``(n, *core)``, contiguous: the layout the kernels take."""
    arrays = [np.asarray(a, dtype=dt) for a, _, dt in specs]
    shape = np.broadcast_shapes(*(a.shape[: a.ndim - k] for a, (_, k, _) in zip(arrays, specs)))
    flat = []
    for a, (_, k, _) in zip(arrays, specs):
        core = a.shape[a.ndim - k :]
        flat.append(np.ascontiguousarray(np.broadcast_to(a, shape + core).reshape(-1, *core)))
    return shape, flat


@kernel
def _stage_height(p_feet, contact, i):  # pragma: no cover
    """Support height of stage ``i`` (mean sole z of the feet in contact); NaN without contact."""
    n = 0
    acc = 0.0
    for f in range(2):
        if contact[i, f]:
            n += 1
            acc += p_feet[i, f, 2]
    return acc / n if n > 0 else np.nan


@kernel
def _support_height(p_feet, contact, h):  # pragma: no cover
    """:func:`support_height` over (n, 2, 3) / (n, 2) into ``h`` (n,); False if a stage has no contact."""
    for i in range(p_feet.shape[0]):
        h[i] = _stage_height(p_feet, contact, i)
        if np.isnan(h[i]):
            return False
    return True


def skew(v: np.ndarray) -> np.ndarray:
    """``[v]x`` (..., 3, 3) with ``[v]x w = v x w``."""
    v = np.asarray(v, dtype=float)
    s = np.zeros((*v.shape[:-1], 3, 3))
    s[..., 0, 1], s[..., 0, 2] = -v[..., 2], v[..., 1]
    s[..., 1, 0], s[..., 1, 2] = v[..., 2], -v[..., 0]
    s[..., 2, 0], s[..., 2, 1] = -v[..., 1], v[..., 0]
    return s


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` over the last axis; np.cross costs ~20 us of axis juggling on small arrays."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _gravity_vec(gravity: float) -> np.ndarray:
    return np.array([0.0, 0.0, -gravity])


def momentum_rhs(
    x: np.ndarray, u: np.ndarray, p_feet: np.ndarray, mass: float = TOTAL_MASS, gravity: float = GRAVITY
) -> np.ndarray:
    """Continuous momentum dynamics ``x_dot`` (..., 9) for state ``x`` (..., 9), inputs ``u`` (..., 12)
    at sole centres ``p_feet`` (..., 2, 3), world frame."""
    c, l = x[..., 0:3], x[..., 3:6]
    f_r, f_l = u[..., _F_R], u[..., _F_L]
    xdot = np.empty((*np.broadcast_shapes(x.shape[:-1], u.shape[:-1], p_feet.shape[:-2]), N_X))
    xdot[..., 0:3] = l / mass
    xdot[..., 3:6] = f_r + f_l + mass * _gravity_vec(gravity)
    xdot[..., 6:9] = (
        _cross(p_feet[..., RIGHT, :] - c, f_r)
        + _cross(p_feet[..., LEFT, :] - c, f_l)
        + u[..., _TAU_R]
        + u[..., _TAU_L]
    )
    return xdot


def momentum_rollout(
    x0: np.ndarray,
    u: np.ndarray,
    p_feet: np.ndarray,
    dt: float,
    mass: float = TOTAL_MASS,
    gravity: float = GRAVITY,
) -> np.ndarray:
    """Exact solution of the nonlinear momentum dynamics for wrenches held constant over each step.

    ``x0`` (9,), ``u`` (N, 12), ``p_feet`` (N, 2, 3), ``dt`` s -> states ``x_0..x_N`` (N+1, 9).
    With constant forces ``c`` is quadratic in time, so ``k`` integrates in closed form."""
    u = np.ascontiguousarray(u, dtype=float)
    x = np.empty((len(u) + 1, N_X))
    _rollout(np.asarray(x0, dtype=float), u, np.ascontiguousarray(p_feet, dtype=float), dt, mass, gravity, x)
    return x


@kernel
def _rollout(x0, u, p_feet, dt, mass, gravity, x):  # pragma: no cover
    """:func:`momentum_rollout` into ``x`` (N+1, 9): per stage, with ``F = F_R + F_L``,
    ``a = F / m + g``: ``l += m a dt``, ``c += l dt / m + a dt^2 / 2`` and
    ``k += (m_0 - (int c dt) x F)`` with ``m_0`` the moment of the wrenches about the world origin."""
    for k in range(9):
        x[0, k] = x0[k]
    h2 = 0.5 * dt * dt
    h3 = dt * dt * dt / 6.0
    for i in range(u.shape[0]):
        fs = np.empty(3)
        a = np.empty(3)
        for k in range(3):
            fs[k] = u[i, k] + u[i, 6 + k]
            a[k] = fs[k] / mass
        a[2] -= gravity
        pr = p_feet[i, RIGHT]
        pl = p_feet[i, LEFT]
        m0 = np.empty(3)  # p_R x F_R + p_L x F_L + tau_R + tau_L
        m0[0] = pr[1] * u[i, 2] - pr[2] * u[i, 1] + pl[1] * u[i, 8] - pl[2] * u[i, 7] + u[i, 3] + u[i, 9]
        m0[1] = pr[2] * u[i, 0] - pr[0] * u[i, 2] + pl[2] * u[i, 6] - pl[0] * u[i, 8] + u[i, 4] + u[i, 10]
        m0[2] = pr[0] * u[i, 1] - pr[1] * u[i, 0] + pl[0] * u[i, 7] - pl[1] * u[i, 6] + u[i, 5] + u[i, 11]
        ci = np.empty(3)  # int c dt over the stage
        for k in range(3):
            c0 = x[i, k]
            l0 = x[i, 3 + k]
            x[i + 1, 3 + k] = l0 + mass * dt * a[k]
            x[i + 1, k] = c0 + l0 * (dt / mass) + a[k] * h2
            ci[k] = c0 * dt + l0 * (h2 / mass) + a[k] * h3
        x[i + 1, 6] = x[i, 6] + m0[0] * dt - (ci[1] * fs[2] - ci[2] * fs[1])
        x[i + 1, 7] = x[i, 7] + m0[1] * dt - (ci[2] * fs[0] - ci[0] * fs[2])
        x[i + 1, 8] = x[i, 8] + m0[2] * dt - (ci[0] * fs[1] - ci[1] * fs[0])


def cop_nonlinear(c: np.ndarray, u: np.ndarray, p_feet: np.ndarray, h: np.ndarray | float) -> np.ndarray:
    """CoP (..., 2) on the plane ``z = h`` from CoM ``c`` (..., 3) and wrenches ``u`` (..., 12) at
    ``p_feet`` (..., 2, 3): the seed's expression with ``k_dot`` computed from the wrenches."""
    shape, (c, u, p_feet, h) = _flat_batch((c, 1, float), (u, 1, float), (p_feet, 2, float), (h, 0, float))
    out = np.empty((len(c), N_Y))
    _cop(c, u, p_feet, h, out)
    return out.reshape(*shape, N_Y)


@kernel
def _cop_point(c, u, p, h):  # pragma: no cover
    """The CoP ``(x, y)`` of one stage: CoM ``c`` (3,), inputs ``u`` (12,), soles ``p`` (2, 3)."""
    kx = 0.0
    ky = 0.0
    for f, j in ((RIGHT, 0), (LEFT, 6)):
        r0 = p[f, 0] - c[0]
        r1 = p[f, 1] - c[1]
        r2 = p[f, 2] - c[2]
        kx += r1 * u[j + 2] - r2 * u[j + 1] + u[j + 3]
        ky += r2 * u[j] - r0 * u[j + 2] + u[j + 4]
    lever = c[2] - h
    fz = u[2] + u[8]
    return c[0] - (lever * (u[0] + u[6]) + ky) / fz, c[1] - (lever * (u[1] + u[7]) - kx) / fz


@kernel
def _cop(c, u, p_feet, h, out):  # pragma: no cover
    """:func:`cop_nonlinear` over (n, ...) arrays into ``out`` (n, 2)."""
    for i in range(c.shape[0]):
        out[i, 0], out[i, 1] = _cop_point(c[i], u[i], p_feet[i], h[i])


def wrenches_for_cop(
    force: np.ndarray, cop: np.ndarray, p_feet: np.ndarray, contact: np.ndarray
) -> np.ndarray:
    """Foot inputs ``u`` (..., 12) with total force ``force`` (..., 3), CoP ``cop`` (..., 2) and no
    moment about the CoP (vertical moment included).

    The force is split between the feet in contact by projecting the CoP on the segment between
    the sole centres; ankle torques, shared in the same ratio, place the CoP exactly."""
    shape, (force, cop, p_feet, contact) = _flat_batch(
        (force, 1, float), (cop, 1, float), (p_feet, 2, float), (contact, 1, bool)
    )
    u = np.empty((len(force), N_U))
    _check_support(_wrenches_for_cop(force, cop, p_feet, contact, u))
    return u.reshape(*shape, N_U)


@kernel
def _wrenches_for_cop(force, cop, p_feet, contact, u):  # pragma: no cover
    """:func:`wrenches_for_cop` over (n, ...) arrays into ``u`` (n, 12); False on a stage without
    contact. The right foot's share is the CoP's projection on the segment L -> R, clipped to [0, 1]
    (1 / 0 when only the right / left foot is in contact); the torque is ``-(p_w - r) x F`` about the
    CoP ``r = (cop, h)`` with ``p_w`` the share-weighted sole centre."""
    for i in range(force.shape[0]):
        h = _stage_height(p_feet, contact, i)
        if np.isnan(h):
            return False
        pl = p_feet[i, LEFT]
        pr = p_feet[i, RIGHT]
        d0, d1 = pr[0] - pl[0], pr[1] - pl[1]
        t = ((cop[i, 0] - pl[0]) * d0 + (cop[i, 1] - pl[1]) * d1) / max(d0 * d0 + d1 * d1, 1e-12)
        if not contact[i, LEFT]:
            w_r = 1.0
        elif not contact[i, RIGHT]:
            w_r = 0.0
        else:
            w_r = min(max(t, 0.0), 1.0)
        w_l = 1.0 - w_r
        q0 = w_l * pl[0] + w_r * pr[0] - cop[i, 0]
        q1 = w_l * pl[1] + w_r * pr[1] - cop[i, 1]
        q2 = w_l * pl[2] + w_r * pr[2] - h
        F0, F1, F2 = force[i, 0], force[i, 1], force[i, 2]
        t0 = -(q1 * F2 - q2 * F1)
        t1 = -(q2 * F0 - q0 * F2)
        t2 = -(q0 * F1 - q1 * F0)
        for j, w in ((0, w_r), (6, w_l)):  # seed order: right foot first
            u[i, j], u[i, j + 1], u[i, j + 2] = w * F0, w * F1, w * F2
            u[i, j + 3], u[i, j + 4], u[i, j + 5] = w * t0, w * t1, w * t2
    return True


def nominal_wrenches(
    p_feet: np.ndarray,
    contact: np.ndarray,
    cop: np.ndarray,
    mass: float = TOTAL_MASS,
    gravity: float = GRAVITY,
) -> np.ndarray:
    """Static nominal inputs ``u_bar`` (..., 12): the robot's weight carried with the CoP at ``cop``."""
    return wrenches_for_cop(np.array([0.0, 0.0, mass * gravity]), cop, p_feet, contact)


def reference_wrenches(
    x_ref: np.ndarray,
    cop_ref: np.ndarray,
    p_feet: np.ndarray,
    contact: np.ndarray,
    dt: float,
    mass: float = TOTAL_MASS,
    gravity: float = GRAVITY,
) -> np.ndarray:
    """Inputs ``u_bar`` (N, 12) that realize a reference: total force ``l_dot_ref - m g`` from the
    differences of ``x_ref``'s linear momentum (stage 0 reuses stage 1's), CoP at ``cop_ref``, no
    moment about the CoP (:func:`wrenches_for_cop`). Arrays as in :meth:`MomentumMPC.solve`."""
    l_ref = x_ref[:, 3:6]
    force = np.empty_like(l_ref)
    force[1:] = (l_ref[1:] - l_ref[:-1]) / dt
    force[0] = force[1] if len(force) > 1 else 0.0
    force[:, 2] += mass * gravity
    u = np.empty((len(force), N_U))  # the kernel directly: the (N, ...) arrays need no broadcasting
    _check_support(_wrenches_for_cop(
        force, np.ascontiguousarray(cop_ref, dtype=float), np.ascontiguousarray(p_feet, dtype=float),
        np.ascontiguousarray(contact, dtype=bool), u,
    ))
    return u


def _linearize_masked(
    x_bar: np.ndarray,
    u_bar: np.ndarray,
    p_feet: np.ndarray,
    contact: np.ndarray,
    mass: float,
    mask_inputs: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Stacked ``A`` (N, 9, 9), ``B`` (N, 9, 12), ``C`` (N, 2, 9), ``D`` (N, 2, 12); see the module
    docstring for the entries. The nominal wrench of a foot out of contact is taken as zero, and with
    ``mask_inputs`` its columns of ``B`` and ``D`` are zeroed too."""
    n = len(x_bar)
    A = np.zeros((n, N_X, N_X))
    B = np.zeros((n, N_X, N_U))
    C = np.zeros((n, N_Y, N_X))  # exactly zero, see the module docstring
    D = np.zeros((n, N_Y, N_U))
    status = _linearize(
        np.ascontiguousarray(x_bar, dtype=float), np.ascontiguousarray(u_bar, dtype=float),
        np.ascontiguousarray(p_feet, dtype=float), np.ascontiguousarray(contact, dtype=bool),
        mass, mask_inputs, A, B, D,
    )
    _check_support(status != 1)
    if status == 2:
        raise ValueError("u_bar: the nominal total normal force must be positive at every stage")
    return A, B, C, D


@kernel
def _linearize(x_bar, u_bar, p_feet, contact, mass, mask_inputs, A, B, D):  # pragma: no cover
    """:func:`_linearize_masked` into zeroed ``A``, ``B``, ``D``; returns 0, or 1 for a stage without
    contact, 2 for a non-positive nominal normal force."""
    for i in range(x_bar.shape[0]):
        h = _stage_height(p_feet, contact, i)
        if np.isnan(h):
            return 1
        ub = np.empty(12)  # the swing foot's nominal wrench is zero
        for j in range(12):
            ub[j] = u_bar[i, j] if contact[i, RIGHT if j < 6 else LEFT] else 0.0
        fx, fy, fz = ub[0] + ub[6], ub[1] + ub[7], ub[2] + ub[8]
        if fz <= 0.0:
            return 2
        y0, y1 = _cop_point(x_bar[i, 0:3], ub, p_feet[i], h)  # the nominal CoP
        for k in range(3):
            A[i, k, 3 + k] = 1.0 / mass
        # A[6:9, 0:3] = skew(F)
        A[i, 6, 1], A[i, 6, 2] = -fz, fy
        A[i, 7, 0], A[i, 7, 2] = fz, -fx
        A[i, 8, 0], A[i, 8, 1] = -fy, fx
        for f, j in ((RIGHT, 0), (LEFT, 6)):
            if mask_inputs and not contact[i, f]:
                continue
            p = p_feet[i, f]
            r0, r1, r2 = p[0] - x_bar[i, 0], p[1] - x_bar[i, 1], p[2] - x_bar[i, 2]
            for k in range(3):
                B[i, 3 + k, j + k] = 1.0
                B[i, 6 + k, j + 3 + k] = 1.0
            # B[6:9, f] = skew(p - c)
            B[i, 6, j + 1], B[i, 6, j + 2] = -r2, r1
            B[i, 7, j], B[i, 7, j + 2] = r2, -r0
            B[i, 8, j], B[i, 8, j + 1] = -r1, r0
            lev = (h - p[2]) / fz
            D[i, 0, j] = lev
            D[i, 1, j + 1] = lev
            D[i, 0, j + 2] = (p[0] - y0) / fz
            D[i, 1, j + 2] = (p[1] - y1) / fz
            D[i, 0, j + 4] = -1.0 / fz
            D[i, 1, j + 3] = 1.0 / fz
    return 0


def linearize(
    x_bar: np.ndarray, u_bar: np.ndarray, p_feet: np.ndarray, contact: np.ndarray, mass: float = TOTAL_MASS
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Continuous ``A`` (9, 9), ``B`` (9, m), ``C`` (2, 9), ``D`` (2, m) about ``(x_bar, u_bar)``.

    ``m = 12`` in double support; in single support (``contact`` (2,) with one foot) the swing
    foot's six inputs are removed and ``m = 6`` (columns ordered as in ``u``)."""
    A, B, C, D = _linearize_masked(
        np.asarray(x_bar, float)[None], np.asarray(u_bar, float)[None], np.asarray(p_feet, float)[None],
        np.asarray(contact, bool)[None], mass,
    )
    keep = input_mask(contact)
    return A[0], B[0][:, keep], C[0], D[0][:, keep]


def discretize(
    A: np.ndarray, B: np.ndarray, dt: float, method: str = "expm"
) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold ``(A_k, B_k)`` of ``(A, B)`` (stackable: (..., n, n), (..., n, m)).

    ``'expm'``: ``expm([[A, B], [0, 0]] dt) = [[A_k, B_k], [0, I]]`` (``scipy.linalg.expm``);
    ``'first_order'``: the seed's ``e^{A dt} ~ I + A dt`` in the same block, ``B_k = B dt``."""
    check_choice("discretize", "method", method, ("expm", "first_order"))
    n, m = B.shape[-2], B.shape[-1]
    if method == "first_order":
        return np.eye(n) + A * dt, B * dt
    A_k = np.empty(A.shape)
    B_k = np.empty(B.shape)
    # the momentum model's A is nilpotent (A^3 = 0: c <- l <- nothing, k <- c), so the block
    # exponential's series ends after the cubic term: exact, and ~20x cheaper than expm
    A_flat = np.ascontiguousarray(A, dtype=float).reshape(-1, n, n)
    B_flat = np.ascontiguousarray(B, dtype=float).reshape(-1, n, m)
    if _discretize_nilpotent(A_flat, B_flat, dt, A_k.reshape(-1, n, n), B_k.reshape(-1, n, m)):
        return A_k, B_k
    Z = np.zeros((*A.shape[:-2], n + m, n + m))
    Z[..., :n, :n] = A * dt
    Z[..., :n, n:] = B * dt
    E = scipy.linalg.expm(Z)
    return E[..., :n, :n], E[..., :n, n:]


@kernel
def _discretize_nilpotent(A, B, dt, A_k, B_k):  # pragma: no cover
    """``A_k = I + A dt + A^2 dt^2 / 2``, ``B_k = (I dt + A dt^2 / 2 + A^2 dt^3 / 6) B`` over stacked
    (n, 9, 9) / (n, 9, m): the exact block exponential when ``A^3 = 0``; returns False (and leaves the
    outputs partly written) as soon as a stage's ``A^3`` is not zero."""
    n = A.shape[1]
    m = B.shape[2]
    A2 = np.empty((n, n))
    S = np.empty((n, n))
    for i in range(A.shape[0]):
        for r in range(n):
            for c in range(n):
                acc = 0.0
                for k in range(n):
                    acc += A[i, r, k] * A[i, k, c]
                A2[r, c] = acc
        for r in range(n):
            for c in range(n):
                acc = 0.0
                for k in range(n):
                    acc += A2[r, k] * A[i, k, c]
                if acc != 0.0:
                    return False
        for r in range(n):
            for c in range(n):
                eye = 1.0 if r == c else 0.0
                A_k[i, r, c] = eye + A[i, r, c] * dt + A2[r, c] * (dt * dt / 2)
                S[r, c] = eye * dt + A[i, r, c] * (dt * dt / 2) + A2[r, c] * (dt * dt * dt / 6)
        for r in range(n):
            for c in range(m):
                acc = 0.0
                for k in range(n):
                    acc += S[r, k] * B[i, k, c]
                B_k[i, r, c] = acc
    return True


@dataclass(frozen=True)
class MomentumMPCConfig:
    """Momentum MPC settings. Weights are absolute, in SI: the cost of one stage is
    ``w_cop |dCoP|^2 + w_com |dc|^2 + w_linmom |dl|^2 + w_angmom |dk|^2 + w_effort (|dF|^2 +
    torque_effort_ratio |dtau|^2)`` (halved); the defaults make 1 cm of CoP or CoM error, 1 kg m/s,
    0.3 N m s, 100 N and 10 N m cost about the same (a receding-horizon test recovers a push with
    them; a CoP weight much above the state weights makes the angular momentum carry the state
    feedback and diverge, the seed's observation)."""

    horizon: int = 20
    """N, stages."""
    dt: float = 0.02
    """The MPC's own interval, s."""
    w_cop: float = 1e4
    """Q_y, 1/m^2."""
    w_com: float = 1e4
    """Q_x on c, 1/m^2."""
    w_linmom: float = 1.0
    """Q_x on l, 1/(kg m/s)^2."""
    w_angmom: float = 10.0
    """Q_x on k, 1/(N m s)^2."""
    w_effort: float = 1e-4
    """R on the forces (deviation from u_bar), 1/N^2."""
    torque_effort_ratio: float = 100.0
    """R on the torques / R on the forces, 1/m^2 (100: a 10 cm lever)."""
    discretization: str = "expm"
    """'expm' (block-matrix exponential) or 'first_order' (the seed's approximation)."""
    linearize_once: bool = False
    """False: stage i linearized at (x_ref[i], u_bar[i], p_feet[i], contact[i]) (time-varying).
    True: one model for all stages, at (x0, u_bar[0], p_feet[0], contact[0]) (the seed's
    time-invariant form, meant for fixed contacts; per-stage contact still removes swing-foot inputs,
    a foot lifted at stage 0 keeps its stage-0 position in the model)."""
    mass: float = TOTAL_MASS
    """kg."""
    gravity: float = GRAVITY
    """m/s^2 (world -z)."""

    def __post_init__(self) -> None:
        owner = "MomentumMPCConfig"
        if not isinstance(self.horizon, int) or isinstance(self.horizon, bool):
            raise ValueError(f"{owner}.horizon = {self.horizon!r}: must be an integer in [1, 5000]")
        check_range(owner, "horizon", self.horizon, 1, 5000)
        check_range(owner, "dt", self.dt, 0.0, 1.0, "s", lo_open=True)
        for name in ("w_cop", "w_com", "w_linmom", "w_angmom"):
            check_range(owner, name, getattr(self, name), 0.0, 1e12)
        check_range(owner, "w_effort", self.w_effort, 0.0, 1e12, lo_open=True)
        check_range(owner, "torque_effort_ratio", self.torque_effort_ratio, 0.0, 1e12, "1/m^2", lo_open=True)
        check_choice(owner, "discretization", self.discretization, ("expm", "first_order"))
        check_choice(owner, "linearize_once", self.linearize_once, (False, True))
        check_range(owner, "mass", self.mass, 0.0, 1e4, "kg", lo_open=True)
        check_range(owner, "gravity", self.gravity, 0.0, 100.0, "m/s^2", lo_open=True)


@dataclass
class _Problem:
    """One horizon's linear-quadratic data (deviations from the nonlinear free response)."""

    A: np.ndarray  # (N, 9, 9) discrete
    B: np.ndarray  # (N, 9, 12) discrete, swing-foot columns zero
    C: np.ndarray  # (N, 2, 9)
    D: np.ndarray  # (N, 2, 12)
    u_bar: np.ndarray  # (N, 12), swing-foot inputs zero
    mask: np.ndarray  # (N, 12) active inputs
    cop_ref: np.ndarray  # (N, 2)
    x_ref: np.ndarray  # (N, 9)
    p_feet: np.ndarray  # (N, 2, 3)
    h: np.ndarray  # (N,) support heights
    x_free: np.ndarray  # (N+1, 9) f~(x0, u_bar), by _free_response
    y_free: np.ndarray  # (N, 2) f(x0, u_bar)


class MomentumMPC:
    """Linear time-varying momentum MPC (see the module docstring for the formulation).

    ``solve`` returns the planned inputs (N, 12); after it, ``x_pred`` (N+1, 9) and ``cop_pred``
    (N, 2) hold the linear prediction and ``K`` (N, 12, 9) the Riccati feedback gains
    (``u_i = u_plan_i + K_i (x_i - x_pred_i)``); these are buffers overwritten by the next solve.
    ``solve`` = :meth:`prepare` (state-independent) + :meth:`feedback` (from ``x0``)."""

    def __init__(self, config: MomentumMPCConfig | None = None) -> None:
        self.config = config or MomentumMPCConfig()
        cfg = self.config
        n = cfg.horizon
        self._mult = dict.fromkeys(WEIGHT_GROUPS, 1.0)
        self._weight_arrays()
        # Riccati data of the last prepare (see _riccati_quadratic)
        self._J_y = np.zeros((n, N_Y, N_U + N_X))
        self._L = np.zeros((n, N_U, N_U))
        self._Kfb = np.zeros((n, N_U, N_X))
        self._G_xu = np.zeros((n, N_X, N_U))
        self._du = np.zeros((n, N_U))
        self._P = np.zeros((N_X, N_X))
        self._pr: _Problem | None = None
        self.x_pred = np.zeros((n + 1, N_X))
        self.cop_pred = np.zeros((n, N_Y))

    # ---- weights ---------------------------------------------------------------------------
    def set_weights(
        self,
        *,
        cop: float | None = None,
        com: float | None = None,
        linmom: float | None = None,
        angmom: float | None = None,
        effort: float | None = None,
    ) -> None:
        """Set weight-group *multipliers* on the config's absolute weights (1 = the config's value;
        a group left ``None`` keeps its multiplier). Cheap; takes effect at the next solve.
        Multipliers must be in [0, 1e6]; ``effort`` in (0, 1e6] so that ``R`` stays positive."""
        for name, value in (("cop", cop), ("com", com), ("linmom", linmom), ("angmom", angmom)):
            if value is not None:
                check_range("MomentumMPC.set_weights", name, value, 0.0, 1e6)
                self._mult[name] = float(value)
        if effort is not None:
            check_range("MomentumMPC.set_weights", "effort", effort, 0.0, 1e6, lo_open=True)
            self._mult["effort"] = float(effort)
        self._weight_arrays()

    def _weight_arrays(self) -> None:
        """The solve's weights from the multipliers: ``q_y``, diag(Q_x) (9,), diag(R) (12,)."""
        w = self.weights
        self._qy = w["cop"]
        self._qx_diag = np.repeat([w["com"], w["linmom"], w["angmom"]], 3)
        rho = self.config.torque_effort_ratio
        self._r_diag = w["effort"] * np.tile([1.0, 1.0, 1.0, rho, rho, rho], 2)

    @property
    def multipliers(self) -> tuple[float, ...]:
        """The weight-group multipliers, in ``WEIGHT_GROUPS`` order."""
        return tuple(self._mult.values())

    @property
    def weights(self) -> dict[str, float]:
        """Current absolute weights per group (SI, as in the config)."""
        cfg = self.config
        base = dict(
            cop=cfg.w_cop, com=cfg.w_com, linmom=cfg.w_linmom, angmom=cfg.w_angmom, effort=cfg.w_effort
        )
        return {g: base[g] * self._mult[g] for g in WEIGHT_GROUPS}

    @property
    def Q_y(self) -> np.ndarray:
        """(2, 2) CoP weight."""
        return self.weights["cop"] * np.eye(N_Y)

    @property
    def Q_x(self) -> np.ndarray:
        """(9, 9) state weight (diagonal)."""
        return np.diag(self._q_x())

    @property
    def R(self) -> np.ndarray:
        """(12, 12) effort weight (diagonal)."""
        return np.diag(self._r())

    def _q_x(self) -> np.ndarray:
        return self._qx_diag

    def _r(self) -> np.ndarray:
        return self._r_diag

    # ---- problem set-up ----------------------------------------------------------------------
    def _stage_data(
        self,
        cop_ref: np.ndarray,
        x_ref: np.ndarray,
        p_feet: np.ndarray,
        contact: np.ndarray,
        u_bar: np.ndarray | None,
        x_lin: np.ndarray | None,
    ) -> _Problem:
        """The horizon's models and references (everything but the free response from ``x0``);
        ``x_lin`` is the linearization state of ``linearize_once``."""
        return self._discretized(*self._stage_models(cop_ref, x_ref, p_feet, contact, u_bar, x_lin))

    def _stage_models(self, cop_ref, x_ref, p_feet, contact, u_bar, x_lin) -> tuple:
        """First half of :meth:`_stage_data`: checked inputs, ``u_bar``, the input mask and the
        continuous-time models (linearize_once: already discretized)."""
        cfg = self.config
        n = cfg.horizon
        cop_ref = np.ascontiguousarray(cop_ref, dtype=float)
        x_ref = np.ascontiguousarray(x_ref, dtype=float)
        p_feet = np.ascontiguousarray(p_feet, dtype=float)
        contact = np.ascontiguousarray(contact, dtype=bool)
        for name, arr, shape in (
            ("cop_ref", cop_ref, (n, N_Y)), ("x_ref", x_ref, (n, N_X)),
            ("p_feet", p_feet, (n, 2, 3)), ("contact", contact, (n, 2)),
        ):
            if arr.shape != shape:
                raise ValueError(f"MomentumMPC.solve: {name} has shape {arr.shape}, expected {shape}")
        if u_bar is None:
            u_bar = reference_wrenches(x_ref, cop_ref, p_feet, contact, cfg.dt, cfg.mass, cfg.gravity)
        else:
            u_bar = np.ascontiguousarray(u_bar, dtype=float)
            if u_bar.shape != (n, N_U):
                raise ValueError(f"MomentumMPC.solve: u_bar has shape {u_bar.shape}, expected {(n, N_U)}")
        mask = input_mask(contact)
        u_bar = np.where(mask, u_bar, 0.0)

        if cfg.linearize_once:
            if x_lin is None:
                raise ValueError("MomentumMPC.prepare: linearize_once needs x_lin (the current state)")
            A, B, C, D = _linearize_masked(
                self._check_x0(x_lin)[None], u_bar[:1], p_feet[:1], contact[:1], cfg.mass, mask_inputs=False
            )
            A_k, B_k = discretize(A[0], B[0], cfg.dt, cfg.discretization)
            A = np.broadcast_to(A_k, (n, N_X, N_X))
            B = np.where(mask[:, None, :], B_k, 0.0)
            C = np.broadcast_to(C[0], (n, N_Y, N_X))
            D = np.where(mask[:, None, :], D[0], 0.0)
            return A, B, C, D, False, u_bar, mask, cop_ref, x_ref, p_feet, contact
        A, B, C, D = _linearize_masked(x_ref, u_bar, p_feet, contact, cfg.mass)
        return A, B, C, D, True, u_bar, mask, cop_ref, x_ref, p_feet, contact

    def _discretized(self, A, B, C, D, continuous, u_bar, mask, cop_ref, x_ref, p_feet, contact) -> _Problem:
        """Second half of :meth:`_stage_data`: the discrete models and the support heights."""
        cfg = self.config
        n = cfg.horizon
        A_k, B_k = discretize(A, B, cfg.dt, cfg.discretization) if continuous else (A, B)
        h = np.empty(n)
        _check_support(_support_height(p_feet, contact, h))
        return _Problem(A_k, B_k, C, D, u_bar, mask, cop_ref, x_ref, p_feet, h,
                        np.empty((n + 1, N_X)), np.empty((n, N_Y)))

    @staticmethod
    def _check_x0(x0: np.ndarray) -> np.ndarray:
        x0 = np.ascontiguousarray(x0, dtype=float)
        if x0.shape != (N_X,):
            raise ValueError(f"MomentumMPC.solve: x0 has shape {x0.shape}, expected {(N_X,)}")
        return x0

    def _free_response(self, pr: _Problem, x0: np.ndarray) -> None:
        """The seed's nonlinear correction: ``x_free = f~(x0, u_bar)``, ``y_free`` its CoPs."""
        cfg = self.config
        _rollout(x0, pr.u_bar, pr.p_feet, cfg.dt, cfg.mass, cfg.gravity, pr.x_free)
        _cop(np.ascontiguousarray(pr.x_free[1:, 0:3]), pr.u_bar, pr.p_feet, pr.h, pr.y_free)

    def _prepare(self, x0, cop_ref, x_ref, p_feet, contact, u_bar) -> _Problem:
        x0 = self._check_x0(x0)
        pr = self._stage_data(cop_ref, x_ref, p_feet, contact, u_bar, x0)
        self._free_response(pr, x0)
        return pr

    # ---- Riccati -----------------------------------------------------------------------------
    def solve(
        self,
        x0: np.ndarray,
        cop_ref: np.ndarray,
        x_ref: np.ndarray,
        p_feet: np.ndarray,
        contact: np.ndarray,
        u_bar: np.ndarray | None = None,
    ) -> np.ndarray:
        """Plan the inputs ``u`` (N, 12) (absolute wrenches, zero for feet out of contact):
        :meth:`prepare` then :meth:`feedback`.

        ``x0`` (9,) current state; ``cop_ref`` (N, 2) m; ``x_ref`` (N, 9); ``p_feet`` (N, 2, 3) sole
        centres, world, LEFT=0/RIGHT=1; ``contact`` (N, 2) bool; ``u_bar`` (N, 12) nominal inputs
        (default: :func:`reference_wrenches`). Timing: see the module docstring."""
        self.prepare(cop_ref, x_ref, p_feet, contact, u_bar, x_lin=x0)
        return self.feedback(x0)

    def prepare(
        self,
        cop_ref: np.ndarray,
        x_ref: np.ndarray,
        p_feet: np.ndarray,
        contact: np.ndarray,
        u_bar: np.ndarray | None = None,
        x_lin: np.ndarray | None = None,
    ) -> None:
        """Preparation phase (real-time iteration, Diehl et al.): the part of the solve that does not
        depend on the measured state. The stage models are linearized along the reference, so the
        Hessians, the Riccati matrices and the feedback gains are known before ``x0`` is; only the
        free response and the affine terms of the recursion wait for it (:meth:`feedback`, ~10x
        cheaper). Arrays as in :meth:`solve`; ``x_lin`` = ``x0`` is needed with ``linearize_once``.
        :meth:`prepare_steps` is the same work in pieces."""
        for _ in self.prepare_steps(cop_ref, x_ref, p_feet, contact, u_bar, x_lin, stages_per_step=0):
            pass

    def prepare_steps(
        self,
        cop_ref: np.ndarray,
        x_ref: np.ndarray,
        p_feet: np.ndarray,
        contact: np.ndarray,
        u_bar: np.ndarray | None = None,
        x_lin: np.ndarray | None = None,
        stages_per_step: int = 5,
    ) -> Iterator[None]:
        """:meth:`prepare` as a generator that yields after the continuous stage models, after their
        discretization and after every ``stages_per_step`` stages of the backward recursion (0: no
        pauses), so that a real-time loop can spread it over several ticks
        (``2 + ceil(N / stages_per_step)`` pieces). The preparation is complete (and :meth:`feedback`
        usable) when the generator is exhausted."""
        self._pr = None
        models = self._stage_models(cop_ref, x_ref, p_feet, contact, u_bar, x_lin)
        if stages_per_step:
            yield
        pr = self._discretized(*models)
        if stages_per_step:
            yield
        n = self.config.horizon
        P = self._P
        P[:] = 0.0
        hi = n
        while hi > 0:
            lo = max(0, hi - stages_per_step) if stages_per_step else 0
            if not _riccati_quadratic(pr.A, pr.B, pr.C, pr.D, self._qy, self._qx_diag, self._r_diag,
                                      hi, lo, P, self._J_y, self._L, self._Kfb, self._G_xu):
                raise np.linalg.LinAlgError("MomentumMPC: a stage Hessian is not positive definite")
            hi = lo
            if hi > 0:
                yield
        self._pr = pr

    def feedback(self, x0: np.ndarray) -> np.ndarray:
        """Feedback phase: the inputs (N, 12) from the state ``x0`` (9,) for the last :meth:`prepare`;
        also sets ``x_pred``, ``cop_pred`` and ``K``."""
        pr = self._pr
        if pr is None:
            raise RuntimeError("MomentumMPC.feedback called before a complete prepare")
        x0 = self._check_x0(x0)
        self._free_response(pr, x0)
        _riccati_affine(pr.A, pr.B, self._J_y, self._qy, self._qx_diag, self._L, self._Kfb, self._G_xu,
                        pr.y_free - pr.cop_ref, pr.x_free[1:] - pr.x_ref, pr.x_free, pr.y_free,
                        self._du, self.x_pred, self.cop_pred)
        return np.where(pr.mask, pr.u_bar + self._du, 0.0)

    @property
    def K(self) -> np.ndarray:
        """(N, 12, 9) Riccati feedback gains of the last :meth:`prepare`."""
        return self._Kfb

    # ---- the seed's condensed least squares ----------------------------------------------------
    def solve_condensed(
        self,
        x0: np.ndarray,
        cop_ref: np.ndarray,
        x_ref: np.ndarray,
        p_feet: np.ndarray,
        contact: np.ndarray,
        u_bar: np.ndarray | None = None,
    ) -> np.ndarray:
        """Same problem as :meth:`solve`, by the seed's condensed form (O(N^3); a cross-check)::

            X = f~(x0, u_bar) + P~_u dU,   Y = f(x0, u_bar) + P_u dU
            dU* = K_Y (Y_ref - f) + K_X (X_ref - f~),  K_Y = H^-1 P_u' Q_y,  K_X = H^-1 P~_u' Q_x
            H = P_u' Q_y P_u + P~_u' Q_x P~_u + R   (Cholesky)

        (the seed's ``P_x x_k`` is the free response, here from the nonlinear dynamics)."""
        pr = self._prepare(x0, cop_ref, x_ref, p_feet, contact, u_bar)
        n = self.config.horizon
        P_u_tilde = np.zeros((n, N_X, n, N_U))
        for j in range(n):
            block = pr.B[j]
            for i in range(j, n):
                P_u_tilde[i, :, j] = block
                if i + 1 < n:
                    block = pr.A[i + 1] @ block
        P_u = np.einsum("iyx,ixjm->iyjm", pr.C, P_u_tilde)
        P_u[np.arange(n), :, np.arange(n)] += pr.D
        P_u = P_u.reshape(n * N_Y, n * N_U)
        P_u_tilde = P_u_tilde.reshape(n * N_X, n * N_U)
        Q_y = np.full(n * N_Y, self.weights["cop"])
        Q_x = np.tile(self._q_x(), n)
        R = np.tile(self._r(), n)
        H = P_u.T @ (Q_y[:, None] * P_u) + P_u_tilde.T @ (Q_x[:, None] * P_u_tilde) + np.diag(R)
        cho = scipy.linalg.cho_factor(H)
        K_Y = scipy.linalg.cho_solve(cho, P_u.T * Q_y)
        K_X = scipy.linalg.cho_solve(cho, P_u_tilde.T * Q_x)
        dU = K_Y @ (pr.cop_ref - pr.y_free).ravel() + K_X @ (pr.x_ref - pr.x_free[1:]).ravel()
        return np.where(pr.mask, pr.u_bar + dU.reshape(n, N_U), 0.0)


@kernel
def _riccati_quadratic(A, B, C, D, q_y, q_x, r, hi, lo, P, J_y, L, Kfb, G_xu):  # pragma: no cover
    """Quadratic part of the Riccati recursion of :meth:`MomentumMPC.solve`.

    Stage ``i`` has the variable ``z = [du (12), dx (9)]``, the map ``dx_{i+1} = [B A] z``, and the
    cost ``1/2 q_y |J_y z + y_res|^2 + 1/2 |[B A] z + x_res|^2_{Q_x} + 1/2 |du|^2_R`` with
    ``J_y = [C B + D, C A]`` (the residuals enter only the affine part, :func:`_riccati_affine`).
    With ``P`` the value function's Hessian on ``dx`` (``P_N = 0``):
    ``G = W + [B A]' P [B A]``, ``W = q_y J_y' J_y + [B A]' Q_x [B A] + diag(R, 0)``,
    ``G_uu = L L'`` (Cholesky), ``Kfb = -G_uu^-1 G_ux``, ``P <- G_xx + G_xu Kfb``.
    Runs stages ``hi - 1`` down to ``lo`` with ``P`` (9, 9) carried in and out (zero before stage
    N - 1). Stores ``J_y`` (N, 2, 21), ``L`` (N, 12, 12), ``Kfb`` (N, 12, 9), ``G_xu`` (N, 9, 12);
    returns False if a ``G_uu`` is not positive definite."""
    Mz = np.empty((9, 21))  # [B A]
    PM = np.empty((9, 21))
    G = np.empty((21, 21))
    for i in range(hi - 1, lo - 1, -1):
        for row in range(9):
            for c in range(12):
                Mz[row, c] = B[i, row, c]
            for c in range(9):
                Mz[row, 12 + c] = A[i, row, c]
        for row in range(2):
            for c in range(21):
                acc = D[i, row, c] if c < 12 else 0.0
                for k in range(9):
                    acc += C[i, row, k] * Mz[k, c]
                J_y[i, row, c] = acc
        for row in range(9):  # (P + Q_x) [B A]
            for c in range(21):
                acc = q_x[row] * Mz[row, c]
                for k in range(9):
                    acc += P[row, k] * Mz[k, c]
                PM[row, c] = acc
        for p in range(21):
            for q in range(p, 21):
                acc = q_y * (J_y[i, 0, p] * J_y[i, 0, q] + J_y[i, 1, p] * J_y[i, 1, q])
                for k in range(9):
                    acc += Mz[k, p] * PM[k, q]
                G[p, q] = acc
                G[q, p] = acc
        for p in range(12):
            G[p, p] += r[p]
        for row in range(12):  # Cholesky G_uu = L L'
            for c in range(row + 1):
                acc = G[row, c]
                for k in range(c):
                    acc -= L[i, row, k] * L[i, c, k]
                if row == c:
                    if acc <= 0.0:
                        return False
                    L[i, row, row] = np.sqrt(acc)
                else:
                    L[i, row, c] = acc / L[i, c, c]
            for c in range(row + 1, 12):
                L[i, row, c] = 0.0
        for c in range(9):
            y = np.empty(12)
            for k in range(12):
                y[k] = G[k, 12 + c]
            _cho_solve(L[i], y)
            for k in range(12):
                Kfb[i, k, c] = -y[k]
        for row in range(9):
            for c in range(12):
                G_xu[i, row, c] = G[12 + row, c]
        for row in range(9):
            for c in range(9):
                acc = G[12 + row, 12 + c]
                for k in range(12):
                    acc += G[12 + row, k] * Kfb[i, k, c]
                P[row, c] = acc
    return True


@kernel
def _cho_solve(L, y):  # pragma: no cover
    """``y <- (L L')^-1 y`` in place (``L`` lower triangular)."""
    m = y.shape[0]
    for r in range(m):
        acc = y[r]
        for k in range(r):
            acc -= L[r, k] * y[k]
        y[r] = acc / L[r, r]
    for r in range(m - 1, -1, -1):
        acc = y[r]
        for k in range(r + 1, m):
            acc -= L[k, r] * y[k]
        y[r] = acc / L[r, r]


@kernel
def _riccati_affine(A, B, J_y, q_y, q_x, L, Kfb, G_xu, y_res, x_res, x_free, y_free,
                    du, x_pred, cop_pred):  # pragma: no cover
    """Affine part of the recursion and the forward pass, from :func:`_riccati_quadratic`'s data.

    With ``p`` the value function's gradient on ``dx`` (``p_N = 0``):
    ``g = q_y J_y' y_res + [B A]' (Q_x x_res + p)``, ``k = -G_uu^-1 g_u``, ``p <- g_x + G_xu k``;
    forward from ``dx_0 = 0``: ``du_i = Kfb_i dx_i + k_i``, ``dx_{i+1} = B du_i + A dx_i``.
    Writes ``du`` (N, 12), ``x_pred = x_free + dx`` (N+1, 9) and ``cop_pred = y_free + J_y z``."""
    n = A.shape[0]
    p = np.zeros(9)
    kff = np.empty((n, 12))
    g = np.empty(21)
    v = np.empty(9)
    for i in range(n - 1, -1, -1):
        for k in range(9):
            v[k] = q_x[k] * x_res[i, k] + p[k]
        for c in range(21):
            acc = q_y * (J_y[i, 0, c] * y_res[i, 0] + J_y[i, 1, c] * y_res[i, 1])
            for k in range(9):
                acc += (B[i, k, c] if c < 12 else A[i, k, c - 12]) * v[k]
            g[c] = acc
        y = g[0:12].copy()
        _cho_solve(L[i], y)
        for k in range(12):
            kff[i, k] = -y[k]
        for row in range(9):
            acc = g[12 + row]
            for k in range(12):
                acc += G_xu[i, row, k] * kff[i, k]
            p[row] = acc
    dx = np.zeros(9)
    nxt = np.empty(9)
    for k in range(9):
        x_pred[0, k] = x_free[0, k]
    for i in range(n):
        for r in range(12):
            acc = kff[i, r]
            for k in range(9):
                acc += Kfb[i, r, k] * dx[k]
            du[i, r] = acc
        for row in range(2):
            acc = y_free[i, row]
            for c in range(12):
                acc += J_y[i, row, c] * du[i, c]
            for c in range(9):
                acc += J_y[i, row, 12 + c] * dx[c]
            cop_pred[i, row] = acc
        for row in range(9):
            acc = 0.0
            for c in range(12):
                acc += B[i, row, c] * du[i, c]
            for c in range(9):
                acc += A[i, row, c] * dx[c]
            nxt[row] = acc
        for row in range(9):
            dx[row] = nxt[row]
            x_pred[i + 1, row] = x_free[i + 1, row] + dx[row]
