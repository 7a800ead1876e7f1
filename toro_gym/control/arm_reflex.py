"""Arm reflex: the arms torqued against the torso's tilt, so that their reaction turns it back.

Not in the paper. The paper's controller turns the torso only through the contact wrenches (the CoM
task's torque, realized by the contact QP) and holds the arms with its posture task. When a push
leaves the feet short of that torque (the CoP at the sole's edge, or a sole sinking in soft ground),
the arms are the only other source of it: torquing them one way turns the rest of the body the other
way, until they reach their range. Each arm's shoulder (pitch and roll) gets the torque::

    A = K_p theta + K_d omega_xy         (N m, world; each joint's share A . axis_joint)

``theta`` the torso's tilt as a rotation vector, ``omega`` its angular velocity (rad/s, world), so the
torso gets ``-2 A``. The torque enters through the posture task's references (the WBC's torques (15)
keep their form): the reference is set so that the posture spring gives ``A . axis`` minus a spring
of ``stiffness`` about the standing pose. With the posture task's own stiffness ``k_pose`` that is a
reference offset ``A . axis / k_pose``, which the arm reaches within 0.1-0.2 s (the shoulder's
0.7 kg m^2 on 100 N m/rad), after which the torque is gone; a softer ``stiffness`` lets it last (the
reference is then set from the measured arm angles, once per env step).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from toro_gym._validate import check_range

ARM_REFLEX_JOINTS = ("left_shoulder_pitch", "right_shoulder_pitch", "left_shoulder_roll",
                     "right_shoulder_roll")
"""The posture joints the arm reflex moves."""
ARM_MAX_OFFSET = 1.5
"""Largest move of an arm joint's posture reference off its standing pose by the reflex torque, rad (the
reference also stays in the joint's range). The shoulders' 80 N m limit binds first, at 0.8 rad."""


@dataclass(frozen=True)
class ArmReflexConfig:
    """The reflex at full gain, as ``WalkEnv(arm_reflex=True)``'s action ``arm`` = 1 uses it (the
    ``arm_torque_dz3`` rule of ``eval.fall_factors``)."""

    k_p: float = 400.0
    """Torque per radian of torso tilt, each arm, N m/rad."""
    k_d: float = 100.0
    """Torque per rad/s of the torso's horizontal angular velocity, each arm, N m s/rad."""
    deadzone_deg: float = 3.0
    """Torso tilt below which the reflex does nothing, deg (full at twice it)."""
    stiffness: float = 10.0
    """The arms' spring about their standing pose, N m/rad (the posture task's k_pose is 100)."""

    def __post_init__(self) -> None:
        o = "ArmReflexConfig"
        check_range(o, "k_p", self.k_p, 0.0, 1e4, "N m/rad")
        check_range(o, "k_d", self.k_d, 0.0, 1e4, "N m s/rad")
        check_range(o, "deadzone_deg", self.deadzone_deg, 0.0, 45.0, "deg")
        check_range(o, "stiffness", self.stiffness, 0.0, 1e4, "N m/rad")


def arm_reflex_torques(torso_z: np.ndarray, omega: np.ndarray, axes: np.ndarray, k_p: float, k_d: float,
                       deadzone_deg: float) -> np.ndarray:
    """Each arm joint's share ``A . axis`` (N m) of ``A = k_p theta + k_d omega_xy`` (N m, world; ``k_p``
    N m/rad, ``k_d`` N m s/rad): ``theta`` is the torso's tilt as a rotation vector, from its z axis
    ``torso_z`` (world), ``omega`` its angular velocity (rad/s, world; z ignored), ``axes`` the joints'
    axes (world, one row each). Below ``deadzone_deg`` of tilt the torques are zero, rising linearly to
    full at twice it."""
    z = np.asarray(torso_z, dtype=float)
    horizontal = math.hypot(z[0], z[1])
    tilt = math.atan2(horizontal, z[2])
    theta = np.array([-z[1], z[0], 0.0]) * (tilt / horizontal if horizontal > 1e-12 else 0.0)
    a = k_p * theta + k_d * np.array([omega[0], omega[1], 0.0])
    if deadzone_deg > 0.0:
        dz = math.radians(deadzone_deg)
        a *= min(1.0, max(0.0, (tilt - dz) / dz))
    return np.asarray(axes, dtype=float) @ a


class ArmReflex:
    """The arm reflex on one ``ClosedLoop``'s posture references (the module docstring)."""

    def __init__(self, loop: Any) -> None:
        m = loop.model
        self.joint_ids = np.array([m.joint(n).id for n in ARM_REFLEX_JOINTS])
        joints = [loop.joint_names.index(n) for n in ARM_REFLEX_JOINTS]
        self.q_idx = 7 + np.array(joints)  # in loop.q (in loop.v: 6 + joints)
        self.ref_idx = np.array([list(loop.pose_idx).index(j) for j in joints])
        self.q0 = loop.wbc.q_pose_ref[self.ref_idx].copy()
        self.lo, self.hi = m.jnt_range[self.joint_ids].T

    def update(self, loop: Any, k_p: float, k_d: float, deadzone_deg: float = 0.0,
               stiffness: float | None = None) -> np.ndarray:
        """Set the arms' posture references for the next env step from the true torso state; returns
        the reflex torques, N m. ``stiffness`` (N m/rad): the arms' spring about the standing pose;
        None or the WBC's ``k_pose``: the posture task's own, the reference ``q0 + A . axis / k_pose``
        (exactly ``q0`` at zero gains)."""
        d, k_pose = loop.data, loop.cfg.wbc.k_pose
        tau = arm_reflex_torques(d.xmat[loop.torso_id][2::3], d.cvel[loop.torso_id][:3],
                                 d.xaxis[self.joint_ids], k_p, k_d, deadzone_deg)
        offset = np.clip(tau / k_pose, -ARM_MAX_OFFSET, ARM_MAX_OFFSET)
        if stiffness is None or stiffness == k_pose:
            ref = self.q0 + offset
        else:  # -k_pose (q - ref) = k_pose offset - stiffness (q - q0)
            q = loop.q[self.q_idx]
            ref = q + offset - stiffness / k_pose * (q - self.q0)
        loop.wbc.q_pose_ref[self.ref_idx] = np.clip(ref, self.lo, self.hi)
        return tau
