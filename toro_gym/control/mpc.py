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
    contact = np.asarray(contact, dtype=bool)
    n = contact.sum(axis=-1)
    if np.any(n == 0):
        raise ValueError("contact: every stage needs at least one foot in contact (no flight phases)")
    return (np.asarray(p_feet)[..., 2] * contact).sum(axis=-1) / n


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
    f_r, f_l = u[:, _F_R], u[:, _F_L]
    f_sum = f_r + f_l
    a = f_sum / mass + _gravity_vec(gravity)
    m0 = (  # moment about the world origin
        _cross(p_feet[:, RIGHT], f_r) + _cross(p_feet[:, LEFT], f_l) + u[:, _TAU_R] + u[:, _TAU_L]
    )
    x = np.empty((len(u) + 1, N_X))
    x[0] = x0
    x[1:, 3:6] = mass * dt * a
    x[:, 3:6] = np.cumsum(x[:, 3:6], axis=0)
    l_start = x[:-1, 3:6]
    x[1:, 0:3] = l_start * (dt / mass) + a * (0.5 * dt * dt)
    x[:, 0:3] = np.cumsum(x[:, 0:3], axis=0)
    c_int = x[:-1, 0:3] * dt + l_start * (0.5 * dt * dt / mass) + a * (dt**3 / 6.0)  # int c dt
    x[1:, 6:9] = m0 * dt - _cross(c_int, f_sum)
    x[:, 6:9] = np.cumsum(x[:, 6:9], axis=0)
    return x


def cop_nonlinear(c: np.ndarray, u: np.ndarray, p_feet: np.ndarray, h: np.ndarray | float) -> np.ndarray:
    """CoP (..., 2) on the plane ``z = h`` from CoM ``c`` (..., 3) and wrenches ``u`` (..., 12) at
    ``p_feet`` (..., 2, 3): the seed's expression with ``k_dot`` computed from the wrenches."""
    f_r, f_l = u[..., _F_R], u[..., _F_L]
    r_r, r_l = p_feet[..., RIGHT, :] - c, p_feet[..., LEFT, :] - c
    kdot_x = (
        r_r[..., 1] * f_r[..., 2] - r_r[..., 2] * f_r[..., 1] + u[..., _TAU_R.start]
        + r_l[..., 1] * f_l[..., 2] - r_l[..., 2] * f_l[..., 1] + u[..., _TAU_L.start]
    )
    kdot_y = (
        r_r[..., 2] * f_r[..., 0] - r_r[..., 0] * f_r[..., 2] + u[..., _TAU_R.start + 1]
        + r_l[..., 2] * f_l[..., 0] - r_l[..., 0] * f_l[..., 2] + u[..., _TAU_L.start + 1]
    )
    f_sum = f_r + f_l
    lever = c[..., 2] - h
    x_cop = c[..., 0] - (lever * f_sum[..., 0] + kdot_y) / f_sum[..., 2]
    y_cop = c[..., 1] - (lever * f_sum[..., 1] - kdot_x) / f_sum[..., 2]
    return np.stack([x_cop, y_cop], axis=-1)


def wrenches_for_cop(
    force: np.ndarray, cop: np.ndarray, p_feet: np.ndarray, contact: np.ndarray
) -> np.ndarray:
    """Foot inputs ``u`` (..., 12) with total force ``force`` (..., 3), CoP ``cop`` (..., 2) and no
    moment about the CoP (vertical moment included).

    The force is split between the feet in contact by projecting the CoP on the segment between
    the sole centres; ankle torques, shared in the same ratio, place the CoP exactly."""
    force = np.asarray(force, dtype=float)
    cop = np.asarray(cop, dtype=float)
    p_feet = np.asarray(p_feet, dtype=float)
    contact = np.asarray(contact, dtype=bool)
    shape = np.broadcast_shapes(force.shape[:-1], cop.shape[:-1], p_feet.shape[:-2], contact.shape[:-1])
    d = p_feet[..., RIGHT, :2] - p_feet[..., LEFT, :2]
    t = np.einsum("...i,...i", cop - p_feet[..., LEFT, :2], d)
    t = t / np.maximum(np.einsum("...i,...i", d, d), 1e-12)
    w_right = np.where(contact[..., LEFT], np.where(contact[..., RIGHT], np.clip(t, 0.0, 1.0), 0.0), 1.0)
    w = np.stack([1.0 - w_right, w_right], axis=-1)  # (..., 2), LEFT, RIGHT
    h = np.broadcast_to(support_height(p_feet, contact), shape)
    r = np.concatenate([np.broadcast_to(cop, (*shape, 2)), h[..., None]], axis=-1)
    tau_total = -_cross(np.einsum("...i,...ij->...j", w, p_feet) - r, force)
    wrenches = np.empty((*shape, 2, 6))
    wrenches[..., :3] = w[..., None] * force[..., None, :]
    wrenches[..., 3:] = w[..., None] * tau_total[..., None, :]
    return wrenches_to_u(wrenches)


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
    force -= mass * _gravity_vec(gravity)
    return wrenches_for_cop(force, cop_ref, p_feet, contact)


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
    mask = input_mask(contact)
    u_bar = np.where(mask, u_bar, 0.0)
    h = support_height(p_feet, contact)
    f_sum = u_bar[:, _F_R] + u_bar[:, _F_L]
    s = f_sum[:, 2]
    if np.any(s <= 0.0):
        raise ValueError("u_bar: the nominal total normal force must be positive at every stage")
    y_bar = cop_nonlinear(x_bar[:, 0:3], u_bar, p_feet, h)

    A = np.zeros((n, N_X, N_X))
    A[:, 0:3, 3:6] = np.eye(3) / mass
    A[:, 6:9, 0:3] = skew(f_sum)
    B = np.zeros((n, N_X, N_U))
    D = np.zeros((n, N_Y, N_U))
    for foot, (f, tau) in ((RIGHT, (_F_R, _TAU_R)), (LEFT, (_F_L, _TAU_L))):
        p = p_feet[:, foot]
        B[:, 3:6, f] = np.eye(3)
        B[:, 6:9, f] = skew(p - x_bar[:, 0:3])
        B[:, 6:9, tau] = np.eye(3)
        lever = (h - p[:, 2]) / s
        D[:, 0, f.start + 0] = lever
        D[:, 1, f.start + 1] = lever
        D[:, 0, f.start + 2] = (p[:, 0] - y_bar[:, 0]) / s
        D[:, 1, f.start + 2] = (p[:, 1] - y_bar[:, 1]) / s
        D[:, 0, tau.start + 1] = -1.0 / s
        D[:, 1, tau.start + 0] = 1.0 / s
    if mask_inputs:
        B *= mask[:, None, :]
        D *= mask[:, None, :]
    C = np.zeros((n, N_Y, N_X))  # exactly zero, see the module docstring
    return A, B, C, D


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
    A2 = A @ A
    if not np.any(A2 @ A):
        # the momentum model's A is nilpotent (A^3 = 0: c <- l <- nothing, k <- c), so the block
        # exponential's series ends after the cubic term: exact, and ~20x cheaper than expm
        A_k = np.eye(n) + A * dt + A2 * (dt * dt / 2)
        B_k = (B * dt + A @ B * (dt * dt / 2) + A2 @ B * (dt**3 / 6))
        return A_k, B_k
    Z = np.zeros((*A.shape[:-2], n + m, n + m))
    Z[..., :n, :n] = A * dt
    Z[..., :n, n:] = B * dt
    E = scipy.linalg.expm(Z)
    return E[..., :n, :n], E[..., :n, n:]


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
    x_free: np.ndarray  # (N+1, 9) f~(x0, u_bar)
    y_free: np.ndarray  # (N, 2) f(x0, u_bar)
    cop_ref: np.ndarray  # (N, 2)
    x_ref: np.ndarray  # (N, 9)


class MomentumMPC:
    """Linear time-varying momentum MPC (see the module docstring for the formulation).

    ``solve`` returns the planned inputs (N, 12); after it, ``x_pred`` (N+1, 9) and ``cop_pred``
    (N, 2) hold the linear prediction and ``K`` (N, 12, 9) the Riccati feedback gains
    (``u_i = u_plan_i + K_i (x_i - x_pred_i)``); these are buffers overwritten by the next solve."""

    def __init__(self, config: MomentumMPCConfig | None = None) -> None:
        self.config = config or MomentumMPCConfig()
        cfg = self.config
        n = cfg.horizon
        self._mult = dict.fromkeys(WEIGHT_GROUPS, 1.0)
        # stage variable xi = [du (12), dx (9), 1]; value function on s = [dx, 1]
        self._W = np.zeros((n, 22, 22))
        self._M = np.zeros((n, 10, 22))
        self._M[:, 9, 21] = 1.0
        self._Kfull = np.zeros((n, N_U, 10))
        self._J_y = np.zeros((n, N_Y, 22))
        self._J_x = np.zeros((n, N_X, 22))
        self._xi = np.zeros((n, 22))
        self._xi[:, 21] = 1.0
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
        w = self.weights
        return np.repeat([w["com"], w["linmom"], w["angmom"]], 3)

    def _r(self) -> np.ndarray:
        rho = self.config.torque_effort_ratio
        return self.weights["effort"] * np.tile([1.0, 1.0, 1.0, rho, rho, rho], 2)

    # ---- problem set-up ----------------------------------------------------------------------
    def _prepare(
        self,
        x0: np.ndarray,
        cop_ref: np.ndarray,
        x_ref: np.ndarray,
        p_feet: np.ndarray,
        contact: np.ndarray,
        u_bar: np.ndarray | None,
    ) -> _Problem:
        cfg = self.config
        n = cfg.horizon
        x0 = np.asarray(x0, dtype=float)
        cop_ref = np.asarray(cop_ref, dtype=float)
        x_ref = np.asarray(x_ref, dtype=float)
        p_feet = np.asarray(p_feet, dtype=float)
        contact = np.asarray(contact, dtype=bool)
        for name, arr, shape in (
            ("x0", x0, (N_X,)), ("cop_ref", cop_ref, (n, N_Y)), ("x_ref", x_ref, (n, N_X)),
            ("p_feet", p_feet, (n, 2, 3)), ("contact", contact, (n, 2)),
        ):
            if arr.shape != shape:
                raise ValueError(f"MomentumMPC.solve: {name} has shape {arr.shape}, expected {shape}")
        if u_bar is None:
            u_bar = reference_wrenches(x_ref, cop_ref, p_feet, contact, cfg.dt, cfg.mass, cfg.gravity)
        else:
            u_bar = np.asarray(u_bar, dtype=float)
            if u_bar.shape != (n, N_U):
                raise ValueError(f"MomentumMPC.solve: u_bar has shape {u_bar.shape}, expected {(n, N_U)}")
        mask = input_mask(contact)
        u_bar = np.where(mask, u_bar, 0.0)

        if cfg.linearize_once:
            A, B, C, D = _linearize_masked(
                x0[None], u_bar[:1], p_feet[:1], contact[:1], cfg.mass, mask_inputs=False
            )
            A_k, B_k = discretize(A[0], B[0], cfg.dt, cfg.discretization)
            A_k = np.broadcast_to(A_k, (n, N_X, N_X))
            B_k = np.where(mask[:, None, :], B_k, 0.0)
            C = np.broadcast_to(C[0], (n, N_Y, N_X))
            D = np.where(mask[:, None, :], D[0], 0.0)
        else:
            A, B, C, D = _linearize_masked(x_ref, u_bar, p_feet, contact, cfg.mass)
            A_k, B_k = discretize(A, B, cfg.dt, cfg.discretization)

        x_free = momentum_rollout(x0, u_bar, p_feet, cfg.dt, cfg.mass, cfg.gravity)
        y_free = cop_nonlinear(x_free[1:, 0:3], u_bar, p_feet, support_height(p_feet, contact))
        return _Problem(A_k, B_k, C, D, u_bar, mask, x_free, y_free, cop_ref, x_ref)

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
        """Plan the inputs ``u`` (N, 12) (absolute wrenches, zero for feet out of contact).

        ``x0`` (9,) current state; ``cop_ref`` (N, 2) m; ``x_ref`` (N, 9); ``p_feet`` (N, 2, 3) sole
        centres, world, LEFT=0/RIGHT=1; ``contact`` (N, 2) bool; ``u_bar`` (N, 12) nominal inputs
        (default: :func:`reference_wrenches`). Timing: see the module docstring."""
        pr = self._prepare(x0, cop_ref, x_ref, p_feet, contact, u_bar)
        J_y, J_x, W, M, Kfull = self._J_y, self._J_x, self._W, self._M, self._Kfull
        q_y = self.weights["cop"]
        q_x = self._q_x()

        # stage cost 1/2 xi' W xi, xi = [du, dx, 1]: residuals r_y = J_y xi, r_x = J_x xi
        np.matmul(pr.C, pr.B, out=J_y[:, :, 0:12])
        J_y[:, :, 0:12] += pr.D
        np.matmul(pr.C, pr.A, out=J_y[:, :, 12:21])
        J_y[:, :, 21] = pr.y_free - pr.cop_ref
        J_x[:, :, 0:12] = pr.B
        J_x[:, :, 12:21] = pr.A
        J_x[:, :, 21] = pr.x_free[1:] - pr.x_ref
        np.matmul(J_y.transpose(0, 2, 1), J_y, out=W)
        W *= q_y
        W += np.matmul(J_x.transpose(0, 2, 1), J_x * q_x[:, None])
        r = self._r()
        W[:, np.arange(12), np.arange(12)] += r
        # value-function map [dx_{i+1}, 1] = M xi
        M[:, 0:9, 0:12] = pr.B
        M[:, 0:9, 12:21] = pr.A

        if not _riccati(W, M, Kfull, self._xi):
            raise np.linalg.LinAlgError("MomentumMPC: a stage Hessian is not positive definite")
        xi = self._xi  # rows xi_i = [du_i, dx_i, 1]; dx_0 = 0
        self.x_pred[0] = pr.x_free[0]
        self.x_pred[1:] = pr.x_free[1:] + np.einsum("ijk,ik->ij", M[:, 0:9], xi)
        self.cop_pred[:] = pr.cop_ref + np.einsum("ijk,ik->ij", J_y, xi)
        self.K = Kfull[:, :, 0:9]
        du = xi[:, 0:12]
        return np.where(pr.mask, pr.u_bar + du, 0.0)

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
def _riccati(W, M, Kfull, xi):  # pragma: no cover
    """Backward Riccati recursion and forward pass of :meth:`MomentumMPC.solve`.

    Stage ``i`` has the variable ``xi_i = [du_i (12), dx_i (9), 1]``, cost ``1/2 xi' W_i xi`` and
    the map ``[dx_{i+1}, 1] = M_i xi_i``; the value function is ``1/2 s' P s`` on ``s = [dx, 1]``
    (``P_N = 0``). Backward: ``G = W_i + M_i' P M_i``, ``du_i = -G_uu^-1 G_us s`` (Cholesky),
    ``P <- G_ss - G_su G_uu^-1 G_us``. Forward from ``dx_0 = 0``. Fills ``Kfull`` (N, 12, 10) with
    the affine gains and ``xi`` (N, 22); returns False if a ``G_uu`` is not positive definite."""
    n = W.shape[0]
    P = np.zeros((10, 10))
    PM = np.empty((10, 22))
    G = np.empty((22, 22))
    L = np.empty((12, 12))
    for i in range(n - 1, -1, -1):
        Mi = M[i]
        for r in range(10):
            for c in range(22):
                acc = 0.0
                for k in range(10):
                    acc += P[r, k] * Mi[k, c]
                PM[r, c] = acc
        for r in range(22):
            for c in range(r, 22):
                acc = W[i, r, c]
                for k in range(10):
                    acc += Mi[k, r] * PM[k, c]
                G[r, c] = acc
                G[c, r] = acc
        # Cholesky G_uu = L L'
        for r in range(12):
            for c in range(r + 1):
                acc = G[r, c]
                for k in range(c):
                    acc -= L[r, k] * L[c, k]
                if r == c:
                    if acc <= 0.0:
                        return False
                    L[r, r] = np.sqrt(acc)
                else:
                    L[r, c] = acc / L[c, c]
        # K = G_uu^-1 G_us (12 x 10), by the two triangular solves; Kfull = -K
        for c in range(10):
            y = np.empty(12)
            for r in range(12):
                acc = G[r, 12 + c]
                for k in range(r):
                    acc -= L[r, k] * y[k]
                y[r] = acc / L[r, r]
            for r in range(11, -1, -1):
                acc = y[r]
                for k in range(r + 1, 12):
                    acc -= L[k, r] * y[k]
                y[r] = acc / L[r, r]
            for r in range(12):
                Kfull[i, r, c] = -y[r]
        for r in range(10):
            for c in range(10):
                acc = G[12 + r, 12 + c]
                for k in range(12):
                    acc += G[12 + r, k] * Kfull[i, k, c]
                P[r, c] = acc
    for r in range(9):
        xi[0, 12 + r] = 0.0
    for i in range(n):
        for r in range(12):
            acc = 0.0
            for k in range(10):
                acc += Kfull[i, r, k] * xi[i, 12 + k]
            xi[i, r] = acc
        if i + 1 < n:
            for r in range(9):
                acc = 0.0
                for k in range(22):
                    acc += M[i, r, k] * xi[i, k]
                xi[i + 1, 12 + r] = acc
    return True
