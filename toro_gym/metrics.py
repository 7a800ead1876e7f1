"""Per-tick recording of a closed-loop run and the rollout metrics computed from it.

The metric names are the contract of ``python -m eval.rollout --json`` (see README).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from toro_gym.constants import CONTROL_DT


@dataclass
class Recorder:
    """Preallocated per-tick log (world frame, SI units). ``n`` ticks fit; ``k`` are filled."""

    n: int
    n_tau: int

    def __post_init__(self) -> None:
        n = self.n
        self.k = 0
        self.t = np.zeros(n)
        self.com = np.zeros((n, 3))
        self.com_ref = np.zeros((n, 3))
        self.dcm = np.zeros((n, 3))
        self.dcm_ref = np.zeros((n, 3))
        self.feet = np.zeros((n, 2, 3))
        self.feet_ref = np.zeros((n, 2, 3))
        self.foot_twist = np.zeros((n, 2, 6))
        self.contact = np.zeros((n, 2), dtype=bool)
        self.contact_weight = np.zeros((n, 2))
        self.fz_measured = np.zeros((n, 2))
        self.cop = np.zeros((n, 2))
        self.vrp_ref = np.zeros((n, 3))
        self.angmom = np.zeros((n, 3))
        self.waist_cos_tilt = np.zeros(n)
        """Cosine of the waist's tilt: the angle between its z axis and the world's."""
        self.f_grf = np.zeros((n, 2, 6))
        self.foot_pitch = np.zeros((n, 2))
        """Each sole's pitch (toe down > 0, from the kinematics), rad."""
        self.foot_pitch_ref = np.zeros((n, 2))
        self.foot_cop_x = np.zeros((n, 2))
        """Each sole's measured CoP along its own x axis, from its centre (F/T), m; 0 without load."""
        self.tau = np.zeros((n, self.n_tau))
        self.power = np.zeros(n)
        """Mechanical power of the torque-controlled joints, ``sum_j |tau_j qdot_j|`` (encoders), W."""
        self.controller_us = np.zeros(n)
        self.clipped = np.zeros(n, dtype=np.int32)
        self.qp_nonoptimal = np.zeros(n, dtype=bool)
        self.dcm_true = np.zeros((n, 3))
        """The true DCM (the simulator's CoM and CoM velocity, the controller's ``b``)."""
        self.com_true = np.zeros((n, 3))
        self.est_rp_err = np.zeros(n)
        """Roll/pitch error of the base estimate: the angle between the estimated and true pelvis z
        axes, rad."""
        self.est_yaw_err = np.zeros(n)
        """Yaw error of the base estimate, rad."""
        self.est_vel_err = np.zeros(n)
        """|estimated - true| pelvis linear velocity (world), m/s."""
        self.est_pos_err_xy = np.zeros(n)
        """Horizontal |estimated - true| pelvis position, m."""
        self.base_true_xy = np.zeros((n, 2))

    def record(self, state, truth=None) -> None:
        """Append a :class:`toro_gym.command.LoopState` (``ClosedLoop.state`` after its last tick) and,
        if given, the simulator's :class:`~toro_gym.sim.GroundTruth` at that tick (metrics may use it;
        without it the estimate stands in for the truth)."""
        k = self.k
        if k >= self.n:
            raise IndexError(f"Recorder full ({self.n} ticks)")
        plan = state.plan
        self.t[k] = state.t
        self.com[k] = state.com_pos
        self.com_ref[k] = plan.com_pos
        self.dcm[k] = state.dcm
        self.dcm_ref[k] = plan.dcm
        self.feet[k] = state.feet_pos
        self.feet_ref[k] = plan.foot_pos
        self.foot_twist[k] = state.feet_twist
        self.contact[k] = plan.contact
        self.contact_weight[k] = plan.contact_weight
        self.fz_measured[k] = state.wrench[:, 2]
        self.cop[k] = measured_cop(state.wrench, state.feet_pos, plan.contact)
        self.vrp_ref[k] = plan.vrp
        self.angmom[k] = state.momentum[3:6]
        self.waist_cos_tilt[k] = state.R_waist[2, 2]
        self.f_grf[k] = state.f_grf
        R, w = state.feet_R, state.wrench
        for i in range(2):
            self.foot_pitch[k, i] = math.asin(max(-1.0, min(1.0, -R[i, 2, 0])))
            # the CoP's x on the sole: -tau_y / f_z in the sole frame
            fz = R[i, 0, 2] * w[i, 0] + R[i, 1, 2] * w[i, 1] + R[i, 2, 2] * w[i, 2]
            ty = R[i, 0, 1] * w[i, 3] + R[i, 1, 1] * w[i, 4] + R[i, 2, 1] * w[i, 5]
            self.foot_cop_x[k, i] = -ty / fz if fz > 20.0 else 0.0
        self.foot_pitch_ref[k] = plan.foot_rpy[:, 1]
        idx = state.torque_idx
        self.tau[k] = state.tau[idx]
        self.power[k] = float(np.abs(self.tau[k] * state.v[6 + idx]).sum())
        self.controller_us[k] = state.controller_us
        self.clipped[k] = state.clipped
        self.qp_nonoptimal[k] = state.qp_nonoptimal
        if truth is None:
            self.dcm_true[k] = self.dcm[k]
            self.com_true[k] = self.com[k]
            self.base_true_xy[k] = state.q[0:2]
        else:
            self.com_true[k] = truth.com
            self.dcm_true[k] = truth.com + state.b * truth.com_vel
            self._record_estimate_error(k, state, truth)
        self.k = k + 1

    def _record_estimate_error(self, k: int, state, truth) -> None:
        q, v = state.q, state.v
        x, y, z, w = q[3:7].tolist()
        R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                      [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                      [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
        Rt = truth.R_base
        self.est_rp_err[k] = math.acos(min(1.0, max(-1.0, float(R[:, 2] @ Rt[:, 2]))))
        dyaw = math.atan2(R[1, 0], R[0, 0]) - math.atan2(Rt[1, 0], Rt[0, 0])
        self.est_yaw_err[k] = (dyaw + math.pi) % (2 * math.pi) - math.pi
        self.est_vel_err[k] = float(np.linalg.norm(R @ v[0:3] - truth.qvel[0:3]))
        self.est_pos_err_xy[k] = math.hypot(q[0] - truth.qpos[0], q[1] - truth.qpos[1])
        self.base_true_xy[k] = truth.qpos[0:2]

    def view(self, name: str) -> np.ndarray:
        """The filled part of one log."""
        return getattr(self, name)[: self.k]


def cos_tilt(xmat: np.ndarray) -> float:
    """Cosine of a frame's tilt from the vertical, its z axis against the world's, from its
    row-major rotation matrix (a MuJoCo ``xmat`` / ``site_xmat`` row: the simulator's ground truth,
    for the termination check and the metrics)."""
    return float(xmat[8])


def tilt_deg(cos_tilt: float) -> float:
    """A body's tilt from the vertical, deg, from the cosine of its z axis against the world's
    (``R[2, 2]``; clamped to [-1, 1] against rounding)."""
    return math.degrees(math.acos(min(1.0, max(-1.0, cos_tilt))))


def measured_cop(wrenches: np.ndarray, p_feet: np.ndarray, contact: np.ndarray) -> np.ndarray:
    """CoP (x, y) of the total ground reaction (``wrenches`` (2, 6) at the sole centres ``p_feet``,
    world) on the horizontal plane at the mean height of the feet in contact."""
    (fx0, fy0, fz0, tx0, ty0, _), (fx1, fy1, fz1, tx1, ty1, _) = wrenches.tolist()
    (x0, y0, z0), (x1, y1, z1) = p_feet.tolist()
    # moments about the world origin (scalar arithmetic: this runs every tick of a rollout)
    mx = y0 * fz0 - z0 * fy0 + tx0 + y1 * fz1 - z1 * fy1 + tx1
    my = z0 * fx0 - x0 * fz0 + ty0 + z1 * fx1 - x1 * fz1 + ty1
    c0, c1 = bool(contact[0]), bool(contact[1])
    h = (z0 * c0 + z1 * c1) / (c0 + c1) if (c0 or c1) else 0.5 * (z0 + z1)
    fz = fz0 + fz1 if abs(fz0 + fz1) > 1.0 else 1.0
    return np.array([(h * (fx0 + fx1) - my) / fz, (mx + h * (fy0 + fy1)) / fz])


def touchdown_errors(rec: Recorder) -> np.ndarray:
    """Horizontal distance (m) between actual and planned sole centre at each touchdown."""
    c = rec.view("contact")
    errs = []
    for i in range(2):
        td = np.flatnonzero(~c[:-1, i] & c[1:, i]) + 1
        for k in td:
            errs.append(np.linalg.norm(rec.feet[k, i, :2] - rec.feet_ref[k, i, :2]))
    return np.asarray(errs)


def _rms(x: np.ndarray) -> float:
    """RMS of ``x``; 0 for none."""
    return float(np.sqrt(np.mean(x**2))) if x.size else 0.0


def _rms_norm(x: np.ndarray) -> float:
    """RMS of the row norms of ``x`` (n, 3); 0 for no rows."""
    return float(np.sqrt(np.mean(np.sum(x**2, axis=1)))) if x.size else 0.0


def foot_errors(rec: Recorder) -> np.ndarray:
    """Distance (m) between actual and planned sole centre at every tick a foot swings (its planned
    contact off), both feet; empty without a swing."""
    swing = ~rec.view("contact")
    return np.linalg.norm(rec.view("feet") - rec.view("feet_ref"), axis=2)[swing]


def rollout_metrics(rec: Recorder, fell: bool, fall_time: float | None, wall_s: float,
                    tau_limit: np.ndarray | None = None) -> dict:
    """The ``eval.rollout`` JSON metrics (units in the key names); ``tau_limit`` (the torque joints'
    limits, N m) gives ``torque_peak_frac``."""
    k = rec.k
    t = rec.view("t")
    com, com_ref = rec.view("com"), rec.view("com_ref")
    dcm, dcm_ref = rec.view("dcm"), rec.view("dcm_ref")
    dcm_err = np.abs(rec.view("dcm_true")[:, :2] - dcm_ref[:, :2]) * 1e3
    com_err = np.abs(rec.view("com_true")[:, :2] - com_ref[:, :2]) * 1e3
    dcm_err_est = np.abs(dcm[:, :2] - dcm_ref[:, :2]) * 1e3
    com_err_est = np.abs(com[:, :2] - com_ref[:, :2]) * 1e3
    steps_xy = np.diff(rec.view("base_true_xy"), axis=0)
    walked = float(np.sum(np.linalg.norm(steps_xy, axis=1))) if k > 1 else 0.0
    tau = rec.view("tau")
    tau_jump = float(np.abs(np.diff(tau, axis=0)).max()) if k > 1 else 0.0
    full_stance = rec.view("contact_weight") >= 1.0
    tw = rec.view("foot_twist")
    stance_v = tw[:, :, 0:3][full_stance]
    stance_w = tw[:, :, 3:6][full_stance]
    c = rec.view("contact")
    steps = int(np.count_nonzero(~c[:-1] & c[1:])) if k > 1 else 0
    td = touchdown_errors(rec)
    sim_s = float(t[-1]) if k else 0.0
    distance = float(rec.com_true[k - 1, 0] - rec.com_true[0, 0]) if k else 0.0
    us = rec.view("controller_us")
    fe = foot_errors(rec)
    energy = float(rec.view("power").sum() * CONTROL_DT)
    peak = float((np.abs(tau) / tau_limit).max()) if k and tau_limit is not None else 0.0
    return {
        "sim_seconds": sim_s,
        "fell": bool(fell),
        "fall_time_s": fall_time,
        "distance_m": distance,
        "mean_speed_mps": distance / sim_s if sim_s > 0 else 0.0,
        "steps_taken": steps,
        "dcm_err_mean_mm": dcm_err.mean(axis=0).tolist() if k else [0.0, 0.0],
        "dcm_err_max_mm": dcm_err.max(axis=0).tolist() if k else [0.0, 0.0],
        "com_err_mean_mm": com_err.mean(axis=0).tolist() if k else [0.0, 0.0],
        "com_err_max_mm": com_err.max(axis=0).tolist() if k else [0.0, 0.0],
        "dcm_err_est_mean_mm": dcm_err_est.mean(axis=0).tolist() if k else [0.0, 0.0],
        "com_err_est_mean_mm": com_err_est.mean(axis=0).tolist() if k else [0.0, 0.0],
        "com_err_est_max_mm": com_err_est.max(axis=0).tolist() if k else [0.0, 0.0],
        "est_rp_rms_deg": math.degrees(_rms(rec.view("est_rp_err"))),
        "est_yaw_drift_deg": math.degrees(abs(float(rec.est_yaw_err[k - 1]))) if k else 0.0,
        "est_vel_rms_mps": _rms(rec.view("est_vel_err")),
        "est_drift_pct": 100.0 * float(rec.est_pos_err_xy[k - 1]) / walked if k and walked > 0.01 else 0.0,
        "touchdown_err_max_cm": float(td.max() * 100) if td.size else 0.0,
        "foot_err_max_cm": float(fe.max() * 100) if fe.size else 0.0,
        "tau_max_jump_Nm": tau_jump,
        "torque_peak_frac": peak,
        "energy_J": energy,
        "energy_J_per_m": energy / distance if distance > 0.1 else 0.0,
        "stance_foot_angvel_rms": _rms_norm(stance_w),
        "stance_foot_vel_rms": _rms_norm(stance_v),
        "waist_tilt_max_deg": tilt_deg(float(rec.view("waist_cos_tilt").min())) if k else 0.0,
        "qp_nonoptimal": int(np.count_nonzero(rec.view("qp_nonoptimal"))),
        "torque_clipped_ticks": int(np.count_nonzero(rec.view("clipped"))),
        "controller_us_median": float(np.median(us)) if k else 0.0,
        "controller_us_p99": float(np.percentile(us, 99)) if k else 0.0,
        "rtf": sim_s / wall_s if wall_s > 0 else 0.0,
        "dt_s": CONTROL_DT,
    }
