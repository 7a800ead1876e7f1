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
from scipy.linalg.lapack import dgesv  # 3x less call overhead than np.linalg.solve for 12 x 12

from toro_gym._validate import check_range
from toro_gym.constants import GRAVITY, LEFT, RIGHT
from toro_gym.control.contact_qp import ContactQP, ContactQPConfig
from toro_gym.control.dynamics import CentroidalDynamics


def _vec(*v: float) -> tuple[float, ...]:
    return tuple(float(x) for x in v)


@dataclass(frozen=True)
class WBCConfig:
    """Gains of the whole-body controller (SI units; 3-tuples are world x, y, z)."""

    com_height: float = 0.88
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


def rotation_spring(R: np.ndarray, R_d: np.ndarray, k: np.ndarray, out: np.ndarray) -> np.ndarray:
    """Quaternion rotational spring tau_r(Sigma, R^T R_d) in the world frame (paper ref. [26]).

    For ``R_err = R^T R_d`` with unit quaternion ``(eta, eps)`` the torque is
    ``-2 R E^T Sigma eps`` with ``E = eta I - [eps]x``; for a small rotation of ``R`` by ``theta``
    past ``R_d`` it is ``+Sigma theta`` (a wrench ``K (x - x^d)`` like the linear springs).
    """
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = (R.T @ R_d).ravel().tolist()  # R_err = R^T R_d
    tr = r00 + r11 + r22
    eta = 0.5 * math.sqrt(max(1.0 + tr, 0.0))
    if eta > 1e-6:
        s = 0.25 / eta
        ex, ey, ez = (r21 - r12) * s, (r02 - r20) * s, (r10 - r01) * s
    else:  # a half turn: the axis from the largest diagonal element
        Re = R.T @ R_d
        i = int(np.argmax(np.diag(Re)))
        e = [0.0, 0.0, 0.0]
        e[i] = 0.5 * math.sqrt(max(1 + 2 * Re[i, i] - tr, 0.0))
        for j in ((i + 1) % 3, (i + 2) % 3):
            e[j] = (Re[j, i] + Re[i, j]) / (4 * e[i])
        ex, ey, ez = e
    k0, k1, k2 = k
    kx, ky, kz = k0 * ex, k1 * ey, k2 * ez
    # -2 R E^T (Sigma eps), E^T x = eta x + eps cross x (scalar arithmetic: np.cross costs ~15 us)
    out[:] = (-2.0 * (eta * kx + ey * kz - ez * ky), -2.0 * (eta * ky + ez * kx - ex * kz),
              -2.0 * (eta * kz + ex * ky - ey * kx))
    np.matmul(R, out.copy(), out=out)
    return out


def rpy_to_matrix(rpy: np.ndarray, out: np.ndarray) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll)."""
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
        self.K_c = self.m / b * np.asarray(config.k_xi)
        self.D_c = config.damping_scale * (self.m / b + b * self.K_c)
        self.K_w = np.asarray(config.k_waist)
        self.B_w = np.asarray(config.d_waist)
        self.K_f = np.concatenate([config.k_foot_lin, config.k_foot_rot])
        self.D_f = np.concatenate([config.d_foot_lin, config.d_foot_rot])
        self.D_stab = np.array([config.d_stab_lin] * 3 + [config.d_stab_rot] * 3)
        self.leg_cols = 6 + np.asarray(leg_idx)
        self.pose_idx = np.asarray(pose_idx)
        self.pose_cols = 6 + self.pose_idx
        self.q_pose_ref = np.asarray(q_pose_ref, dtype=float).copy()
        self.tau_limit = np.asarray(tau_limit, dtype=float)
        self.R_waist_ref = np.eye(3)
        self.w_g = np.array([0.0, 0.0, -self.m * GRAVITY, 0.0, 0.0, 0.0])
        self.out = WBCOutput(
            tau=np.zeros(self.nj),
            f_grf=np.zeros((2, 6)),
            w_c_imp=np.zeros(6),
            w_imp_feet=np.zeros((2, 6)),
            w_stabil=np.zeros((2, 6)),
        )
        self._nu_d = np.zeros(nv)
        self._nudot_d = np.zeros(nv)
        self._ff = np.zeros(nv)
        self._rhs = np.zeros((12, 2))
        self._rhs_v = self._rhs[:, 0].reshape(2, 6)
        self._rhs_a = self._rhs[:, 1].reshape(2, 6)
        self._e_twist = np.zeros((2, 6))
        self._R_foot_d = np.zeros((2, 3, 3))
        self._tmp3 = np.zeros(3)
        self._r = np.zeros((2, 3))
        self._alpha = np.zeros(2)
        self._w_total = np.zeros((2, 6))

    def compute(
        self,
        ref,
        q_joints: np.ndarray,
        f_grf_d: np.ndarray | None = None,
    ) -> WBCOutput:
        """One control tick. ``ref``: a planner ``ReferenceSample``; ``q_joints``: joint positions;
        ``f_grf_d``: optional (2, 6) desired foot wrenches of (14) (the MPC's), else zero
        regularization."""
        cfg, dyn, out = self.cfg, self.dyn, self.out
        # (7): task-space references -> nu^d, nudot^d
        nu_d, nudot_d = self._nu_d, self._nudot_d
        nu_d[0:3] = ref.com_vel
        nudot_d[0:3] = ref.com_acc
        J = dyn.J_feet
        rhs_v, rhs_a = self._rhs_v, self._rhs_a  # (2, 6) views of the two right-hand sides
        rhs_v[:, 0:3] = ref.foot_vel
        rhs_v[:, 3:6] = ref.foot_angvel
        rhs_a[:, 0:3] = ref.foot_acc
        rhs_a[:, 3:6] = ref.foot_angacc
        rhs_a -= dyn.Jdot_nu_feet
        np.subtract(dyn.nu_feet, rhs_v, out=self._e_twist)  # sole twist errors, for (24) below
        # the CoM columns of a sole Jacobian are (I; 0); omega_c^d = 0 and qdot_pose^d = 0
        rhs_v[:, 0:3] -= ref.com_vel
        rhs_a[:, 0:3] -= ref.com_acc
        _, _, sol, info = dgesv(J[:, :, self.leg_cols].reshape(12, 12), self._rhs)
        if info != 0:
            raise FloatingPointError(f"leg Jacobian singular (LAPACK dgesv info {info})")
        nu_d[self.leg_cols] = sol[:, 0]
        nudot_d[self.leg_cols] = sol[:, 1]

        # (12), (16): feed-forward
        ff = dyn.feedforward(nudot_d, nu_d, self._ff)
        w_ff_c = ff[0:6]
        tau = out.tau
        tau[:] = ff[6:]

        # (9): CoM impedance with (20) gains; waist rotational spring
        w = out.w_c_imp
        w[0:3] = self.K_c * (dyn.x_c - ref.com_pos) + self.D_c * (dyn.xd_c - ref.com_vel)
        rotation_spring(dyn.R_c, self.R_waist_ref, self.K_w, self._tmp3)
        w[3:6] = self._tmp3 + self.B_w * dyn.omega_c

        # (24): foot impedance wrenches (the swing task; used by (25) for every foot)
        w_imp = out.w_imp_feet
        np.multiply(self.D_f, self._e_twist, out=w_imp)
        w_imp[:, 0:3] += self.K_f[0:3] * (dyn.p_feet - ref.foot_pos)
        for i in (LEFT, RIGHT):
            Rd = rpy_to_matrix(ref.foot_rpy[i], self._R_foot_d[i])
            w_imp[i, 3:6] += rotation_spring(dyn.R_feet[i], Rd, self.K_f[3:6], self._tmp3)

        # (13)-(14), (25): contact wrenches
        alpha = self._alpha
        if cfg.wrench_transition:
            alpha[:] = ref.contact_weight
        else:
            alpha[:] = ref.contact
        np.subtract(dyn.p_feet, dyn.x_c, out=self._r)
        b_qp = w_ff_c - self.w_g - w
        f = self.qp.solve(self._r, dyn.R_feet, alpha, w_imp, b_qp, f_grf_d)
        out.f_grf[:] = f
        out.qp_nonoptimal = bool(self.qp.nonoptimal)

        # Section IV-C: stance-foot damping, ramped with the contact weight. The paper writes
        # w_stabil = -D nu added to w in (23); with (23)'s "-J^T w" (the robot exerts -w on the
        # foot, cf. (24)) a damper must enter as +D nu, which is what we implement: the force the
        # robot applies to a moving stance foot is -D nu.
        ws = out.w_stabil
        if cfg.stabilization:
            np.multiply(self.D_stab, dyn.nu_feet, out=ws)
            ws *= alpha[:, None]
        else:
            ws[:] = 0.0
        np.add(f, ws, out=self._w_total)

        # (15)/(23): torques
        tau -= self._w_total.reshape(12) @ J.reshape(12, -1)[:, 6:]
        q_pose = q_joints[self.pose_idx]
        qd_pose = dyn.nu[self.pose_cols]
        tau[self.pose_idx] -= cfg.k_pose * (q_pose - self.q_pose_ref) + cfg.d_pose * qd_pose
        np.clip(tau, -self.tau_limit, self.tau_limit, out=tau)
        out.clipped = int(np.count_nonzero(np.abs(tau) >= self.tau_limit))
        return out
