"""Passivity-based whole-body torque controller (paper Sections III-IV, eqs. (5)-(25)).

One tick, given the dynamics in CoM coordinates (:class:`~toro_gym.control.dynamics.CentroidalDynamics`)
and a walking reference sample:

1. Task velocities (22): ``xdot = (nu_c, nu_left, nu_right, qdot_pose) = J nu``. The references
   ``nu^d = J^-1 xdot^d`` (7) use the Jacobian at the *actual* state; since the CoM rows are the
   identity and the posture rows a selection, only the 12 x 12 leg block is solved. The reference
   acceleration is ``nudot^d = J^-1 (xddot^d - Jdot nu)``.
2. Feed-forward (12), (16): ``(w_ff_c, tau_ff) = M nudot^d + C nu^d``.
3. CoM impedance wrench (9): ``K_c (x_c - x_c^d) + D_c (xdot_c - xdot_c^d)`` with the DCM gain
   coupling (20) ``D_c = m/b I + b K_c`` (times ``damping_scale``; the paper used 0.5 on TORO
   because of joint friction), so the closed loop is the DCM controller (21) with
   ``K_xi = b/m K_c``; the waist orientation has a quaternion rotational spring and damper.
4. Contact-wrench QP (13)-(14) over both feet (:mod:`toro_gym.control.contact_qp`); a foot's
   constraints blend from its swing impedance wrench (24) to the contact constraints over the
   transition windows (25), so a swing foot is pinned to its impedance wrench.
5. Torques (15)/(23): ``tau = tau_ff - S_pose^T tau_pose - J_feet,q^T (w_feet + w_stabil)`` with
   stance-foot stabilization ``w_stabil`` (Section IV-C), clipped to the actuator limits.

Sign conventions: ``f_grf`` are the ground reaction wrenches acting *on* the robot at the sole
centres (world frame), ``w_g = (m g, 0)`` with ``g = (0, 0, -9.81)``; impedance wrenches are
``K (x - x^d) + D (xdot - xdot^d)`` and act on the robot as ``-J^T w``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from toro_gym._jit import kernel
from toro_gym._validate import check_range
from toro_gym.constants import COM_HEIGHT, GRAVITY
from toro_gym.control.contact_qp import ContactQP, ContactQPConfig
from toro_gym.control.dynamics import CentroidalDynamics, feedforward, packed_views


def _vec(*v: float) -> tuple[float, ...]:
    return tuple(float(x) for x in v)


@dataclass(frozen=True)
class WBCConfig:
    """Gains of the whole-body controller (SI units; 3-tuples are world x, y, z)."""

    com_height: float = COM_HEIGHT
    """Delta z in b = sqrt(Delta z / g), m: the CoM height above the soles used by the gain coupling (20)."""
    k_xi: tuple[float, float, float] = _vec(3.0, 3.0, 3.0)
    """DCM error gain K_xi = b/m K_c of (21), 1/s; sets K_c = m/b K_xi."""
    damping_scale: float = 1.0
    """Factor on D_c of (20); the paper used 0.5 on TORO because of joint friction."""
    k_waist: tuple[float, float, float] = _vec(600.0, 600.0, 300.0)
    """Waist rotational stiffness Sigma_c, N m/rad."""
    d_waist: tuple[float, float, float] = _vec(60.0, 60.0, 30.0)
    """Waist rotational damping B_c, N m s/rad."""
    k_foot_lin: tuple[float, float, float] = _vec(3000.0, 3000.0, 3000.0)
    """Swing-foot translational stiffness (24), N/m."""
    d_foot_lin: tuple[float, float, float] = _vec(150.0, 150.0, 150.0)
    """Swing-foot translational damping, N s/m."""
    k_foot_rot: tuple[float, float, float] = _vec(200.0, 200.0, 200.0)
    """Swing-foot rotational stiffness, N m/rad."""
    d_foot_rot: tuple[float, float, float] = _vec(10.0, 10.0, 10.0)
    """Swing-foot rotational damping, N m s/rad."""
    k_pose: float = 100.0
    """Posture (upper body) joint stiffness, N m/rad."""
    d_pose: float = 8.0
    """Posture joint damping, N m s/rad."""
    stabilization: bool = True
    """Stance-foot stabilization (Section IV-C): damping wrench on feet in contact."""
    d_stab_lin: float = 300.0
    """Stance-foot translational damping, N s/m."""
    d_stab_rot: float = 15.0
    """Stance-foot rotational damping, N m s/rad."""
    wrench_transition: bool = True
    """Continuous wrench transitions (25); off makes contact switches instantaneous."""
    qp: ContactQPConfig = field(default_factory=ContactQPConfig)

    def __post_init__(self) -> None:
        o = "WBCConfig"
        check_range(o, "com_height", self.com_height, 0.3, 1.5, "m")
        check_range(o, "damping_scale", self.damping_scale, 0.0, 2.0)
        for name in ("k_xi", "k_waist", "d_waist", "k_foot_lin", "d_foot_lin", "k_foot_rot", "d_foot_rot"):
            vals = getattr(self, name)
            if len(vals) != 3:
                raise ValueError(f"{o}.{name} = {vals!r}: must have 3 entries (x, y, z)")
            for i, x in enumerate(vals):
                check_range(o, f"{name}[{i}]", x, 0.0, 1e6)
        check_range(o, "k_pose", self.k_pose, 0.0, 1e4, "N m/rad")
        check_range(o, "d_pose", self.d_pose, 0.0, 1e3, "N m s/rad")
        check_range(o, "d_stab_lin", self.d_stab_lin, 0.0, 1e4, "N s/m")
        check_range(o, "d_stab_rot", self.d_stab_rot, 0.0, 1e3, "N m s/rad")

    @property
    def b(self) -> float:
        """DCM time constant b = sqrt(Delta z / g), s."""
        return math.sqrt(self.com_height / GRAVITY)


@kernel
def rotation_spring(R, R_d, k, out):  # pragma: no cover
    """Quaternion rotational spring tau_r(Sigma, R^T R_d) in the world frame (paper ref. [26]).

    For ``R_err = R^T R_d`` with unit quaternion ``(eta, eps)`` the torque is
    ``-2 R E^T Sigma eps`` with ``E = eta I - [eps]x``; for a small rotation of ``R`` by ``theta``
    past ``R_d`` it is ``+Sigma theta`` (a wrench ``K (x - x^d)`` like the linear springs).
    ``k`` (3,) is the diagonal of Sigma; writes and returns ``out`` (3,).
    """
    Re = np.empty((3, 3))  # R_err = R^T R_d
    for i in range(3):
        for j in range(3):
            Re[i, j] = R[0, i] * R_d[0, j] + R[1, i] * R_d[1, j] + R[2, i] * R_d[2, j]
    tr = Re[0, 0] + Re[1, 1] + Re[2, 2]
    eta = 0.5 * math.sqrt(max(1.0 + tr, 0.0))
    e = np.empty(3)
    if eta > 1e-6:
        s = 0.25 / eta
        e[0], e[1], e[2] = (Re[2, 1] - Re[1, 2]) * s, (Re[0, 2] - Re[2, 0]) * s, (Re[1, 0] - Re[0, 1]) * s
    else:  # a half turn: the axis from the largest diagonal element
        i = 0
        for j in (1, 2):
            if Re[j, j] > Re[i, i]:
                i = j
        e[i] = 0.5 * math.sqrt(max(1.0 + 2.0 * Re[i, i] - tr, 0.0))
        for j in ((i + 1) % 3, (i + 2) % 3):
            e[j] = (Re[j, i] + Re[i, j]) / (4.0 * e[i])
    kx, ky, kz = k[0] * e[0], k[1] * e[1], k[2] * e[2]
    # -2 R E^T (Sigma eps), E^T x = eta x + eps cross x
    w0 = -2.0 * (eta * kx + e[1] * kz - e[2] * ky)
    w1 = -2.0 * (eta * ky + e[2] * kx - e[0] * kz)
    w2 = -2.0 * (eta * kz + e[0] * ky - e[1] * kx)
    for i in range(3):
        out[i] = R[i, 0] * w0 + R[i, 1] * w1 + R[i, 2] * w2
    return out


@kernel
def rpy_to_matrix(rpy, out):  # pragma: no cover
    """R = Rz(yaw) Ry(pitch) Rx(roll); writes and returns ``out`` (3, 3)."""
    cr, sr = math.cos(rpy[0]), math.sin(rpy[0])
    cp, sp = math.cos(rpy[1]), math.sin(rpy[1])
    cy, sy = math.cos(rpy[2]), math.sin(rpy[2])
    out[0, 0], out[0, 1], out[0, 2] = cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr
    out[1, 0], out[1, 1], out[1, 2] = sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr
    out[2, 0], out[2, 1], out[2, 2] = -sp, cp * sr, cp * cr
    return out


@dataclass
class WBCOutput:
    """What one tick produced (preallocated, overwritten every tick)."""

    tau: np.ndarray
    """Joint torques for all actuated joints (pinocchio joint order), clipped, N m."""
    f_grf: np.ndarray
    """(2, 6) commanded foot wrenches on the robot at the sole centres, world (QP solution)."""
    w_c_imp: np.ndarray
    """(6,) CoM impedance wrench (9)."""
    w_imp_feet: np.ndarray
    """(2, 6) foot impedance wrenches (24)."""
    w_stabil: np.ndarray
    """(2, 6) stance-foot stabilization wrenches."""
    clipped: int = 0
    """Number of joints whose torque hit its limit this tick."""
    qp_nonoptimal: bool = False


class WholeBodyController:
    """The paper's controller for the TORO-like robot; ``compute`` is the 1 kHz hot path."""

    def __init__(
        self,
        config: WBCConfig,
        dyn: CentroidalDynamics,
        leg_idx: np.ndarray,
        pose_idx: np.ndarray,
        q_pose_ref: np.ndarray,
        tau_limit: np.ndarray,
    ):
        """``leg_idx`` (12) / ``pose_idx``: joint indices (into the joint vector) of the legs (left
        then right) and of the posture task; ``q_pose_ref``: posture reference for ``pose_idx``;
        ``tau_limit``: |tau| limits for every joint (inf for joints not torque-controlled)."""
        self.cfg = config
        self.dyn = dyn
        self.qp = ContactQP(config.qp)
        nv = dyn.nv
        self.nj = nv - 6
        self.m = dyn.mass
        b = config.b
        self.b = b
        # the constant vectors, as views of one array for the kernels (like CentroidalDynamics.packed)
        self._params = np.zeros((6, 6))
        p = self._params
        self.K_c, self.K_w, self.D_c, self.B_w = p[0, 0:3], p[0, 3:6], p[1, 0:3], p[1, 3:6]
        self.K_f, self.D_f, self.D_stab, self.w_g = p[2], p[3], p[4], p[5]
        self.K_c[:] = self.m / b * np.asarray(config.k_xi)
        self.D_c[:] = config.damping_scale * (self.m / b + b * self.K_c)
        self.K_w[:] = config.k_waist
        self.B_w[:] = config.d_waist
        self.K_f[:] = np.concatenate([config.k_foot_lin, config.k_foot_rot])
        self.D_f[:] = np.concatenate([config.d_foot_lin, config.d_foot_rot])
        self.D_stab[:] = [config.d_stab_lin] * 3 + [config.d_stab_rot] * 3
        self.D_stab *= float(config.stabilization)  # zero: no stance-foot damping
        self.w_g[2] = -self.m * GRAVITY
        self.leg_cols = 6 + np.asarray(leg_idx)
        self.pose_idx = np.asarray(pose_idx)
        self.q_pose_ref = np.asarray(q_pose_ref, dtype=float).copy()
        self.tau_limit = np.asarray(tau_limit, dtype=float)
        self.R_waist_ref = np.eye(3)
        self.out = WBCOutput(
            tau=np.zeros(self.nj),
            f_grf=np.zeros((2, 6)),
            w_c_imp=np.zeros(6),
            w_imp_feet=np.zeros((2, 6)),
            w_stabil=np.zeros((2, 6)),
        )
        self._task = np.zeros((3, nv))
        self._nu_d, self._nudot_d, self._ff = self._task
        self._r = np.zeros((2, 3))
        self._alpha = np.zeros(2)
        self._b_qp = np.zeros(6)

    def compute(
        self,
        ref,
        q_joints: np.ndarray,
        f_grf_d: np.ndarray | None = None,
        com_ref: np.ndarray | None = None,
    ) -> WBCOutput:
        """One control tick. ``ref``: a planner ``ReferenceSample``; ``q_joints``: joint positions;
        ``f_grf_d``: optional (2, 6) desired foot wrenches of (14) (the MPC's), else zero
        regularization; ``com_ref``: optional (3, 3) CoM position, velocity and acceleration
        references of (9) and (12) (the MPC's), else the planner's."""
        cfg, dyn, out = self.cfg, self.dyn, self.out
        alpha = self._alpha
        _tasks(
            ref.contact_weight if cfg.wrench_transition else ref.contact,
            ref.com_pva if com_ref is None else com_ref, ref.feet, dyn.packed, dyn.M_pin, dyn.C_pin,
            self.leg_cols, self._params, self.R_waist_ref, alpha, self._task, out.w_c_imp, out.w_imp_feet,
            self._r, self._b_qp,
        )
        # (13)-(14), (25): contact wrenches
        qp = self.qp
        f = qp.solve(self._r, dyn.R_feet, alpha, out.w_imp_feet, self._b_qp, f_grf_d, ref.edge)
        out.qp_nonoptimal = qp.nonoptimal
        out.clipped = _torques(
            self._ff, f, alpha, ref.feet, dyn.packed, self._params, q_joints, self.pose_idx, self.q_pose_ref,
            cfg.k_pose, cfg.d_pose, self.tau_limit, out.tau, out.f_grf, out.w_stabil,
        )
        return out


@kernel
def _tasks(weight, com_d, feet_d, dyn, M, C, leg_cols, params, R_waist_ref, alpha, task, w_c_imp, w_imp, r,
           b_qp):  # pragma: no cover
    """Steps 1-3 and the QP data of :class:`WholeBodyController` (the module docstring's list):
    ``alpha`` = the feet's contact ``weight`` (floats, or the contact flags as 0 / 1); ``com_d``
    (3, 3): rows CoM position, velocity and acceleration references; ``feet_d`` (6, 2, 3): the
    sample's foot references (``ReferenceSample.feet``); ``dyn``: ``CentroidalDynamics.packed``;
    ``params``: the controller's gains and ``w_g``; ``task`` (3, nv): rows ``nu^d``, ``nudot^d`` and
    the feed-forward."""
    nv = task.shape[1]
    x_c, xd_c, omega_c, _, R_c, p_feet, R_feet, nu_feet, Jdot_nu_feet, _, Delta, Tdot, J_feet = packed_views(
        dyn, nv)
    com_pos_d, com_vel_d, com_acc_d = com_d[0], com_d[1], com_d[2]
    foot_pos_d, foot_vel_d, foot_acc_d, foot_rpy_d, foot_angvel_d, foot_angacc_d = (
        feet_d[0], feet_d[1], feet_d[2], feet_d[3], feet_d[4], feet_d[5])
    K_c, K_w, D_c, B_w = params[0, 0:3], params[0, 3:6], params[1, 0:3], params[1, 3:6]
    K_f, D_f, w_g = params[2], params[3], params[5]
    nu_d, nudot_d, ff = task[0], task[1], task[2]
    for f in range(2):
        alpha[f] = weight[f]
    # (7): nu^d = J^-1 xdot^d, nudot^d = J^-1 (xddot^d - Jdot nu) with the Jacobian at the actual
    # state. The CoM columns of a sole Jacobian are (I; 0); omega_c^d = 0 and qdot_pose^d = 0, so
    # only the 12 x 12 leg block is solved.
    A = np.empty((12, 12))
    rhs = np.empty((12, 2))
    for f in range(2):
        for k in range(6):
            row = 6 * f + k
            for j in range(12):
                A[row, j] = J_feet[f, k, leg_cols[j]]
            if k < 3:
                rhs[row, 0] = foot_vel_d[f, k] - com_vel_d[k]
                rhs[row, 1] = foot_acc_d[f, k] - Jdot_nu_feet[f, k] - com_acc_d[k]
            else:
                rhs[row, 0] = foot_angvel_d[f, k - 3]
                rhs[row, 1] = foot_angacc_d[f, k - 3] - Jdot_nu_feet[f, k]
    sol = np.linalg.solve(A, rhs)
    for c in range(nv):
        nu_d[c] = 0.0
        nudot_d[c] = 0.0
    for k in range(3):
        nu_d[k] = com_vel_d[k]
        nudot_d[k] = com_acc_d[k]
    for j in range(12):
        nu_d[leg_cols[j]] = sol[j, 0]
        nudot_d[leg_cols[j]] = sol[j, 1]
    # (12), (16): feed-forward
    feedforward(Delta, Tdot, M, C, nudot_d, nu_d, ff)
    # (9): CoM impedance with the (20) gains; waist rotational spring
    tmp = np.empty(3)
    rotation_spring(R_c, R_waist_ref, K_w, tmp)
    for k in range(3):
        w_c_imp[k] = K_c[k] * (x_c[k] - com_pos_d[k]) + D_c[k] * (xd_c[k] - com_vel_d[k])
        w_c_imp[3 + k] = tmp[k] + B_w[k] * omega_c[k]
    # (24): foot impedance wrenches (the swing task; used by (25) for every foot)
    R_d = np.empty((3, 3))
    for f in range(2):
        for k in range(3):
            w_imp[f, k] = (D_f[k] * (nu_feet[f, k] - foot_vel_d[f, k])
                           + K_f[k] * (p_feet[f, k] - foot_pos_d[f, k]))
        rpy_to_matrix(foot_rpy_d[f], R_d)
        rotation_spring(R_feet[f], R_d, K_f[3:6], tmp)
        for k in range(3):
            w_imp[f, 3 + k] = D_f[3 + k] * (nu_feet[f, 3 + k] - foot_angvel_d[f, k]) + tmp[k]
            r[f, k] = p_feet[f, k] - x_c[k]
    # the CoM wrench the QP must realize: b = w_ff,c - w_g - w_c_imp
    for k in range(6):
        b_qp[k] = ff[k] - w_g[k] - w_c_imp[k]


@kernel
def _torques(ff, f_qp, alpha, feet_d, dyn, params, q_joints, pose_idx, q_pose_ref, k_pose, d_pose, tau_limit,
             tau, f_grf, w_stabil):  # pragma: no cover
    """Section IV-C and (15)/(23): stance-foot damping and the clipped joint torques for the QP's foot
    wrenches ``f_qp`` (copied to ``f_grf``); returns the number of clipped joints. ``dyn``, ``params``
    as in :func:`_tasks`.

    The paper writes w_stabil = -D nu added to w in (23); with (23)'s "-J^T w" (the robot exerts -w
    on the foot, cf. (24)) a damper must enter as +D nu, which is what we implement: the force the
    robot applies to a moving stance foot is -D nu. ``D_stab`` is zero without stabilization; the
    damping is ramped with the contact weight. It damps the foot's velocity relative to its reference
    ``feet_d`` (the sample's foot rows), which is zero in stance and the pivot's on an edge contact."""
    nj = tau.shape[0]
    _, _, _, _, _, _, _, nu_feet, _, nu, _, _, J_feet = packed_views(dyn, nj + 6)
    D_stab = params[4]
    for f in range(2):
        for k in range(6):
            f_grf[f, k] = f_qp[f, k]
            ref = feet_d[1, f, k] if k < 3 else feet_d[4, f, k - 3]
            w_stabil[f, k] = D_stab[k] * (nu_feet[f, k] - ref) * alpha[f]
    for j in range(nj):
        s = ff[6 + j]
        for f in range(2):
            for k in range(6):
                s -= (f_grf[f, k] + w_stabil[f, k]) * J_feet[f, k, 6 + j]
        tau[j] = s
    for i in range(pose_idx.shape[0]):
        j = pose_idx[i]
        tau[j] -= k_pose * (q_joints[j] - q_pose_ref[i]) + d_pose * nu[6 + j]
    clipped = 0
    for j in range(nj):
        lim = tau_limit[j]
        if tau[j] >= lim:
            tau[j] = lim
            clipped += 1
        elif tau[j] <= -lim:
            tau[j] = -lim
            clipped += 1
    return clipped
