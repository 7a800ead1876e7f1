"""Linearized centroidal momentum model with CoP output, after the momentum-MPC notes (seed 000).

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
six inputs removed (:func:`linearize`), or in the stacked form the MPC uses (``mask_inputs``) its
columns of ``B`` and ``D`` zeroed.

Discretization (zero-order hold, ``dt`` = the MPC interval): ``expm([[A, B], [0, 0]] dt)`` or the
seed's first-order form ``A_k = I + A dt, B_k = B dt``.

Used by the MPC (:mod:`toro_gym.control.mpc`) and the momentum Kalman filter
(:mod:`toro_gym.estimation.momentum_kf`).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from toro_gym._jit import kernel
from toro_gym._validate import check_choice
from toro_gym.constants import GRAVITY, LEFT, RIGHT, TOTAL_MASS

N_X = 9
N_U = 12
N_Y = 2

U_FOOT = {RIGHT: slice(0, 6), LEFT: slice(6, 12)}
"""Columns of ``u`` holding each foot's wrench ``[F, tau]`` (seed order: right foot first)."""
_F_R, _TAU_R, _F_L, _TAU_L = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12)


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
    moment about the CoP (:func:`wrenches_for_cop`). Arrays as in
    :meth:`toro_gym.control.mpc.MomentumMPC.solve` (its default ``u_bar``)."""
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
