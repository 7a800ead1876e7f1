"""Names and physical constants shared by every stage (MuJoCo Playground style).

Frames: world z up, x forward. Feet are indexed ``LEFT = 0``, ``RIGHT = 1`` everywhere
(arrays shaped ``(2, ...)``).
"""

from __future__ import annotations

GRAVITY = 9.81
"""Magnitude of gravitational acceleration, m/s^2 (world -z)."""

COM_HEIGHT = 0.96
"""Delta z, m: the CoM height above the soles (the standing keyframe's: 0.959 m), which is both the VRP's
height above the feet in the DCM/VRP plan (``GaitConfig.com_height``, b = sqrt(Delta z / g)) and the
whole-body controller's gain coupling (``WBCConfig.com_height``)."""

CONTROL_DT = 0.001
"""Control tick, s (the whole-body controller runs at 1 kHz, as in the paper)."""

TOTAL_MASS = 76.4
"""TORO's mass, kg (paper Section V-A)."""

HEIGHT = 1.74
"""TORO's standing height, m."""

CONTACT_FZ = 0.05 * TOTAL_MASS * GRAVITY
"""A sole is in contact when its F/T sensor's normal force exceeds this (5 % of the weight), N."""

FEET = ("left", "right")
LEFT, RIGHT = 0, 1

FOOT_LENGTH = 0.22
"""Sole length along the foot x axis, m."""
FOOT_WIDTH = 0.12
"""Sole width along the foot y axis, m."""

LEG_LENGTH = 0.84
"""Hip pitch axis to ankle pitch axis with the knee straight (thigh + shank), m."""
ANKLE_HEIGHT = 0.09
"""The ankle axes above the sole, m."""
SOLE_AHEAD = 0.03
"""The sole's centre ahead of the ankle axes, m."""
HIP_WIDTH = 0.1
"""The hip joints' lateral offset from the pelvis's centre, m."""
HIP_BELOW_COM = 0.072
"""The hip pitch axes below the CoM in the standing keyframe, m."""

FOOT_SITES = ("left_sole", "right_sole")
"""Sites at the centre of each sole's bottom face; contact wrenches are expressed here."""
ANKLE_FT_SITES = ("left_ankle_ft", "right_ankle_ft")
"""Sites of the 6-axis ankle force/torque sensors."""
TORSO_IMU_SITE = "torso_imu"

LEG_JOINTS = ("hip_yaw", "hip_roll", "hip_pitch", "knee", "ankle_pitch", "ankle_roll")
ARM_JOINTS = ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow", "wrist_yaw", "wrist_pitch")

TORQUE_JOINTS = (
    *(f"left_{j}" for j in LEG_JOINTS),
    *(f"right_{j}" for j in LEG_JOINTS),
    "torso_yaw",
    *(f"left_{j}" for j in ARM_JOINTS),
    *(f"right_{j}" for j in ARM_JOINTS),
)
"""The 25 torque-controlled joints, in actuator order."""

NECK_JOINTS = ("neck_pan", "neck_tilt")
"""The 2 position-controlled neck joints."""

ROOT_BODY = "pelvis"
"""The floating-base body (the paper's waist)."""
