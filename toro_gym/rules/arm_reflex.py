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

The torso's orientation and rate, the joint axes and the arm angles are the loop's
(:class:`toro_gym.command.LoopState`: the kinematics at the measured state), not the simulator's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from toro_gym._validate import check_range
from toro_gym.command import Command, LoopState

ARM_REFLEX_JOINTS = ("left_shoulder_pitch", "right_shoulder_pitch", "left_shoulder_roll",
                     "right_shoulder_roll")
"""The posture joints the arm reflex moves."""
ARM_MAX_OFFSET = 1.5
"""Largest move of an arm joint's posture reference off its standing pose by the reflex torque, rad (the
reference also stays in the joint's range). The shoulders' 80 N m limit binds first, at 0.8 rad."""


@dataclass(frozen=True)
class ArmReflexConfig:
    """The reflex at full gain, as ``WalkEnv(arm_reflex=True)``'s action ``arm`` = 1 uses it (the
    ``arm_torque_dz3`` rule of ``studies.fall_factors``)."""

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


def arm_reflex_references(state: LoopState, k_p: float, k_d: float, deadzone_deg: float = 0.0,
                          stiffness: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The arms' posture references (``ARM_REFLEX_JOINTS`` order, rad, within the joints' ranges)
    that give the reflex torques, and those torques (N m), from the loop's torso orientation and
    rate. ``stiffness`` (N m/rad): the arms' spring about the standing pose; None or the posture
    task's ``k_pose``: the posture task's own, the reference ``q0 + A . axis / k_pose`` (exactly the
    standing ``q0`` at zero gains); else the reference is set from the measured arm angles ``q`` so
    that ``-k_pose (q - ref) = k_pose offset - stiffness (q - q0)``."""
    names = state.joint_names
    idx = np.array([names.index(n) for n in ARM_REFLEX_JOINTS])
    q0 = np.array([state.posture_nominal[state.posture_joints.index(n)] for n in ARM_REFLEX_JOINTS])
    lo, hi = state.joint_range[idx].T
    k_pose = state.k_pose
    tau = arm_reflex_torques(state.R_torso[:, 2], state.omega_torso, state.joint_axes[idx], k_p, k_d,
                             deadzone_deg)
    offset = np.clip(tau / k_pose, -ARM_MAX_OFFSET, ARM_MAX_OFFSET)
    if stiffness is None or stiffness == k_pose:
        ref = q0 + offset
    else:
        q = state.q_joints[idx]
        ref = q + offset - stiffness / k_pose * (q - q0)
    return np.clip(ref, lo, hi), tau


def arm_reflex(state: LoopState, cmd: Command, gain: float,
               config: ArmReflexConfig = ArmReflexConfig()) -> Command:
    """``cmd`` with the arm reflex at ``gain`` g on the posture references: the torque
    ``g (k_p theta + k_d omega_xy)`` beyond the dead zone, the arms' spring going from the posture
    task's ``k_pose`` at g = 0 (``cmd`` unchanged: the standing references) to
    ``config.stiffness`` at |g| = 1 (clamped at 0 beyond). A negative gain is the opposite reflex."""
    if gain == 0.0:
        return cmd
    k_pose = state.k_pose
    stiffness = max(0.0, k_pose - abs(gain) * (k_pose - config.stiffness))
    ref, _ = arm_reflex_references(state, gain * config.k_p, gain * config.k_d, config.deadzone_deg,
                                   stiffness)
    return replace(cmd, posture=(*cmd.posture, *zip(ARM_REFLEX_JOINTS, ref.tolist())))
