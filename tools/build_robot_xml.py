"""Generate ``assets/robot/toro.xml``: a TORO-like humanoid from published facts.

TORO (DLR; Englsberger et al. 2014, and the paper in ``shared/seeds``): 1.74 m, 76.4 kg, 25
torque-controlled joints (6 per leg, 6 per arm, torso yaw) and 2 position-controlled neck joints.
Link lengths follow human anthropometry scaled to 1.74 m; masses are distributed per segment
and sum to 76.4 kg. Every body's inertia is computed here from a solid primitive (box or
cylinder) of the segment's mass, so it is physically valid by construction (positive, triangle
inequality) and explicit in the MJCF: MuJoCo and pinocchio read the same numbers.

Each joint sits in its own body (small "joint bodies" carry the actuator housings), so
pinocchio's MJCF parser maps every MuJoCo joint to one revolute joint instead of merging a
body's joints into a composite joint.

Run ``python tools/build_robot_xml.py`` to regenerate; the standing keyframe's pelvis height is
solved with MuJoCo forward kinematics so that both soles rest at z = 0.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

OUT = Path(__file__).resolve().parents[1] / "assets" / "robot" / "toro.xml"

FOOT_L, FOOT_W, SOLE_T = 0.22, 0.12, 0.03
ANKLE_H = 0.09  # ankle roll axis above the sole, m
SOLE_DX = 0.03  # sole centre ahead of the ankle axis, m
THIGH, SHANK = 0.42, 0.42
HIP_Y, HIP_DZ = 0.10, -0.10  # hip joint offset from the pelvis origin
TORSO_DZ = 0.11  # torso yaw axis above the pelvis origin

# (torque limit N m, armature kg m^2, damping N m s/rad, range rad)
LEG = {
    "hip_yaw": (100.0, 0.05, 0.5, (-0.7, 0.7)),
    "hip_roll": (180.0, 0.08, 0.5, (-0.6, 0.6)),
    "hip_pitch": (180.0, 0.08, 0.5, (-2.0, 0.7)),
    "knee": (180.0, 0.08, 0.5, (0.0, 2.4)),
    "ankle_pitch": (130.0, 0.05, 0.5, (-1.0, 0.8)),
    "ankle_roll": (80.0, 0.03, 0.5, (-0.5, 0.5)),
}
ARM = {
    "shoulder_pitch": (80.0, 0.03, 0.3, (-3.0, 1.5)),
    "shoulder_roll": (80.0, 0.03, 0.3, (-0.3, 2.5)),
    "shoulder_yaw": (40.0, 0.02, 0.3, (-1.8, 1.8)),
    "elbow": (40.0, 0.02, 0.3, (-2.3, 0.0)),
    "wrist_yaw": (20.0, 0.01, 0.2, (-1.8, 1.8)),
    "wrist_pitch": (20.0, 0.01, 0.2, (-1.0, 1.0)),
}
TORSO_YAW = (100.0, 0.05, 0.5, (-1.0, 1.0))
NECK = {"neck_pan": (10.0, 0.01, 0.1, (-1.2, 1.2)), "neck_tilt": (10.0, 0.01, 0.1, (-0.6, 0.8))}

STAND = {"hip_pitch": -0.32, "knee": 0.64, "ankle_pitch": -0.32, "shoulder_roll": 0.15, "elbow": -0.4}


def box_inertia(m: float, sx: float, sy: float, sz: float) -> tuple[float, float, float]:
    """Principal inertia of a solid box with full side lengths sx, sy, sz."""
    return (m * (sy**2 + sz**2) / 12, m * (sx**2 + sz**2) / 12, m * (sx**2 + sy**2) / 12)


def cyl_inertia(m: float, r: float, h: float) -> tuple[float, float, float]:
    """Principal inertia of a solid cylinder along z."""
    ixx = m * (3 * r**2 + h**2) / 12
    return (ixx, ixx, m * r**2 / 2)


def fmt(v) -> str:
    return " ".join(f"{x:.6g}" for x in v)


def inertial(pos, m, diag) -> str:
    return f'<inertial pos="{fmt(pos)}" mass="{m:.6g}" diaginertia="{fmt(diag)}"/>'


def joint(name: str, axis, spec) -> str:
    lim, arm, damp, rng = spec
    return (
        f'<joint name="{name}" axis="{fmt(axis)}" range="{fmt(rng)}" armature="{arm:g}" '
        f'damping="{damp:g}" actuatorfrcrange="{-lim:g} {lim:g}"/>'
    )


# Collision bits: the terrain has contype 0, conaffinity 1, so every robot geom with contype bit 1
# touches the ground. Bit 2 lets the arms (conaffinity 2) hit the trunk, head and legs (contype 3),
# so that an arm swinging towards the body (the arm reflex) is stopped by it rather than passing
# through a thigh. Bits 4 and 8 mark the left and the right leg (thigh, shank, sole): each leg's
# geoms have their own bit in contype and the other leg's in conaffinity, so the legs collide with
# each other (a swing foot crossing in front of the stance leg, a thigh pressed against the other)
# and a leg never with itself; nothing else collides with the robot itself.
COL = 'contype="1" conaffinity="0"'
BODY_COL = 'contype="3" conaffinity="0"'
ARM_COL = 'contype="1" conaffinity="2"'
VIS = 'contype="0" conaffinity="0" group="1"'
LEG_BIT = {"left": 4, "right": 8}


def leg_col(side: str, base: int) -> str:
    """The collision bits of a ``side`` leg geom whose contype without the leg bits is ``base``."""
    other = LEG_BIT["right" if side == "left" else "left"]
    return f'contype="{base | LEG_BIT[side]}" conaffinity="{other}"'


def leg(side: str, sgn: float) -> str:
    s = side
    L = {k: joint(f"{s}_{k}", ax, LEG[k]) for k, ax in zip(LEG, [(0, 0, 1), (1, 0, 0), (0, 1, 0), (0, 1, 0), (0, 1, 0), (1, 0, 0)])}
    foot_c = (SOLE_DX, 0, -ANKLE_H + SOLE_T / 2 + 0.02)
    return f"""
      <body name="{s}_hip_yaw_link" pos="0 {sgn * HIP_Y} {HIP_DZ}">
        {L['hip_yaw']}
        {inertial((0, 0, 0.03), 1.0, cyl_inertia(1.0, 0.05, 0.08))}
        <geom type="cylinder" size="0.05 0.04" pos="0 0 0.03" {VIS} rgba="0.3 0.3 0.35 1"/>
        <body name="{s}_hip_roll_link" pos="0 0 0">
          {L['hip_roll']}
          {inertial((0, 0, 0), 1.2, box_inertia(1.2, 0.1, 0.1, 0.1))}
          <geom type="box" size="0.05 0.05 0.05" {VIS} rgba="0.3 0.3 0.35 1"/>
          <body name="{s}_thigh" pos="0 0 0">
            {L['hip_pitch']}
            {inertial((0, 0, -0.17), 6.5, cyl_inertia(6.5, 0.07, THIGH))}
            <geom name="{s}_thigh" type="capsule" fromto="0 0 -0.03 0 0 {-THIGH + 0.05}" size="0.065" {leg_col(s, 3)} rgba="0.8 0.8 0.82 1"/>
            <body name="{s}_shank" pos="0 0 {-THIGH}">
              {L['knee']}
              {inertial((0, 0, -0.16), 3.8, cyl_inertia(3.8, 0.055, SHANK))}
              <geom name="{s}_shank" type="capsule" fromto="0 0 -0.03 0 0 {-SHANK + 0.06}" size="0.05" {leg_col(s, 3)} rgba="0.8 0.8 0.82 1"/>
              <body name="{s}_ankle_pitch_link" pos="0 0 {-SHANK}">
                {L['ankle_pitch']}
                {inertial((0, 0, 0), 0.6, box_inertia(0.6, 0.06, 0.06, 0.06))}
                <geom type="box" size="0.03 0.03 0.03" {VIS} rgba="0.3 0.3 0.35 1"/>
                <body name="{s}_foot" pos="0 0 0">
                  {L['ankle_roll']}
                  {inertial(foot_c, 1.2, box_inertia(1.2, FOOT_L, FOOT_W, 0.05))}
                  <site name="{s}_ankle_ft" pos="0 0 0" size="0.01"/>
                  <site name="{s}_sole" pos="{SOLE_DX} 0 {-ANKLE_H}" size="0.01"/>
                  <geom name="{s}_sole" type="box" size="{FOOT_L / 2} {FOOT_W / 2} {SOLE_T / 2}"
                        pos="{SOLE_DX} 0 {-ANKLE_H + SOLE_T / 2}" {leg_col(s, 1)} condim="3" friction="0.1 0.005 0.0001"
                        rgba="0.2 0.2 0.25 1"/>
                  <geom type="box" size="0.06 0.045 0.03" pos="0.0 0 -0.03" {VIS} rgba="0.3 0.3 0.35 1"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>"""


def arm(side: str, sgn: float) -> str:
    s = side
    A = {k: joint(f"{s}_{k}", ax, ARM[k]) for k, ax in zip(ARM, [(0, 1, 0), (sgn, 0, 0), (0, 0, 1), (0, 1, 0), (0, 0, 1), (0, 1, 0)])}
    return f"""
        <body name="{s}_shoulder_pitch_link" pos="0 {sgn * 0.22} 0.31">
          {A['shoulder_pitch']}
          {inertial((0, 0, 0), 1.2, cyl_inertia(1.2, 0.05, 0.08))}
          <geom type="cylinder" size="0.05 0.04" quat="0.7071 0.7071 0 0" {VIS} rgba="0.3 0.3 0.35 1"/>
          <body name="{s}_shoulder_roll_link" pos="0 {sgn * 0.06} 0">
            {A['shoulder_roll']}
            {inertial((0, 0, -0.03), 1.2, box_inertia(1.2, 0.08, 0.08, 0.1))}
            <geom type="box" size="0.04 0.04 0.05" pos="0 0 -0.03" {VIS} rgba="0.3 0.3 0.35 1"/>
            <body name="{s}_upper_arm" pos="0 0 -0.08">
              {A['shoulder_yaw']}
              {inertial((0, 0, -0.1), 2.0, cyl_inertia(2.0, 0.045, 0.22))}
              <geom type="capsule" fromto="0 0 0 0 0 -0.2" size="0.045" {ARM_COL} rgba="0.8 0.8 0.82 1"/>
              <body name="{s}_forearm" pos="0 0 -0.22">
                {A['elbow']}
                {inertial((0, 0, -0.12), 1.3, cyl_inertia(1.3, 0.04, 0.24))}
                <geom type="capsule" fromto="0 0 -0.02 0 0 -0.22" size="0.04" {ARM_COL} rgba="0.8 0.8 0.82 1"/>
                <body name="{s}_wrist_yaw_link" pos="0 0 -0.26">
                  {A['wrist_yaw']}
                  {inertial((0, 0, 0), 0.5, cyl_inertia(0.5, 0.035, 0.04))}
                  <geom type="cylinder" size="0.035 0.02" {VIS} rgba="0.3 0.3 0.35 1"/>
                  <body name="{s}_hand" pos="0 0 -0.03">
                    {A['wrist_pitch']}
                    {inertial((0, 0, -0.06), 0.6, box_inertia(0.6, 0.04, 0.09, 0.12))}
                    <geom type="box" size="0.02 0.045 0.06" pos="0 0 -0.06" {ARM_COL} rgba="0.3 0.3 0.35 1"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>"""


def robot_xml(pelvis_z: float, stand_qpos: str) -> str:
    act_rows = []
    for s in ("left", "right"):
        for k in LEG:
            act_rows.append((f"{s}_{k}", LEG[k][0]))
    act_rows.append(("torso_yaw", TORSO_YAW[0]))
    for s in ("left", "right"):
        for k in ARM:
            act_rows.append((f"{s}_{k}", ARM[k][0]))
    motors = "\n    ".join(
        f'<motor name="{n}" joint="{n}" ctrlrange="{-lim:g} {lim:g}" ctrllimited="true"/>' for n, lim in act_rows
    )
    sensors = "\n    ".join(
        f'<jointpos name="{n}_pos" joint="{n}"/><jointvel name="{n}_vel" joint="{n}"/>'
        f'<jointactuatorfrc name="{n}_tau" joint="{n}"/>'
        for n, _ in act_rows + [(k, 0) for k in NECK]
    )
    return f"""<!-- Generated by tools/build_robot_xml.py: edit that script, not this file. -->
<mujoco model="toro">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast" cone="pyramidal" solver="Newton" iterations="20"
          ls_iterations="10" tolerance="1e-8"/>
  <size memory="20M"/>
  <visual>
    <global offwidth="1280" offheight="720"/>
    <headlight ambient="0.4 0.4 0.4" diffuse="0.6 0.6 0.6"/>
  </visual>
  <worldbody>
    <light name="sun" pos="0 -2 4" dir="0 0.4 -1" directional="true"/>
    <body name="pelvis" pos="0 0 {pelvis_z:.6f}">
      <freejoint name="root"/>
      {inertial((0, 0, 0), 12.0, box_inertia(12.0, 0.2, 0.3, 0.15))}
      <geom type="box" size="0.1 0.15 0.075" {BODY_COL} rgba="0.8 0.8 0.82 1"/>
      <site name="pelvis_imu" pos="0 0 0" size="0.01"/>
      {leg("left", 1.0)}
      {leg("right", -1.0)}
      <body name="torso" pos="0 0 {TORSO_DZ}">
        {joint("torso_yaw", (0, 0, 1), TORSO_YAW)}
        {inertial((0, 0, 0.18), 19.2, box_inertia(19.2, 0.22, 0.36, 0.32))}
        <geom type="box" size="0.11 0.18 0.16" pos="0 0 0.18" {BODY_COL} rgba="0.8 0.8 0.82 1"/>
        <site name="torso_imu" pos="0 0 0.2" size="0.01"/>
        {arm("left", 1.0)}
        {arm("right", -1.0)}
        <body name="neck_pan_link" pos="0 0 0.38">
          {joint("neck_pan", (0, 0, 1), NECK["neck_pan"])}
          {inertial((0, 0, 0.02), 0.5, cyl_inertia(0.5, 0.03, 0.06))}
          <geom type="cylinder" size="0.03 0.03" pos="0 0 0.02" {VIS} rgba="0.3 0.3 0.35 1"/>
          <body name="head" pos="0 0 0.05">
            {joint("neck_tilt", (0, 1, 0), NECK["neck_tilt"])}
            {inertial((0.01, 0, 0.07), 2.5, (0.01, 0.01, 0.01))}
            <geom name="head" type="sphere" size="0.1" pos="0.01 0 0.07" {BODY_COL} rgba="0.8 0.8 0.82 1"/>
            <geom type="box" size="0.03 0.08 0.025" pos="0.09 0 0.08" {VIS} rgba="0.1 0.1 0.1 1"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    {motors}
    <position name="neck_pan" joint="neck_pan" kp="50" kv="2" ctrlrange="-1.2 1.2" forcerange="-10 10"/>
    <position name="neck_tilt" joint="neck_tilt" kp="50" kv="2" ctrlrange="-0.6 0.8" forcerange="-10 10"/>
  </actuator>
  <sensor>
    {sensors}
    <force name="left_ankle_force" site="left_ankle_ft"/>
    <torque name="left_ankle_torque" site="left_ankle_ft"/>
    <force name="right_ankle_force" site="right_ankle_ft"/>
    <torque name="right_ankle_torque" site="right_ankle_ft"/>
    <gyro name="torso_gyro" site="torso_imu"/>
    <accelerometer name="torso_acc" site="torso_imu"/>
    <framequat name="torso_quat" objtype="site" objname="torso_imu"/>
  </sensor>
  <keyframe>
    <key name="stand" qpos="{stand_qpos}"/>
  </keyframe>
</mujoco>
"""


def main() -> None:
    # sphere inertia of the head: 2/5 m r^2
    xml = robot_xml(1.0, "").replace("0.01 0.01 0.01", fmt([0.4 * 2.5 * 0.1**2] * 3))
    xml_nokey = xml[: xml.index("  <keyframe>")] + "</mujoco>\n"
    model = mujoco.MjModel.from_xml_string(xml_nokey)
    data = mujoco.MjData(model)
    for name, val in STAND.items():
        for s in ("left", "right"):
            jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"{s}_{name}")
            data.qpos[model.jnt_qposadr[jid]] = val
    mujoco.mj_kinematics(model, data)
    sole_z = data.site("left_sole").xpos[2]
    data.qpos[2] -= sole_z
    qpos = fmt(np.round(data.qpos, 6))
    xml = xml.replace('<key name="stand" qpos=""/>', f'<key name="stand" qpos="{qpos}"/>')
    OUT.write_text(xml)
    print(f"wrote {OUT} (stand pelvis z = {data.qpos[2]:.4f} m)")


if __name__ == "__main__":
    main()
