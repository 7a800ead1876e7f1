"""One MJCF, two models: MuJoCo for simulation, pinocchio for the controller, and the state bridge.

Both libraries load ``toro_gym.ROBOT_XML``. pinocchio reads the MJCF free joint as a free flyer
and every other joint as one revolute joint (each joint has its own body in the MJCF), so the
joint order agrees; the bridge still matches joints by name and checks it.

Coordinates (DESIGN.md):

- MuJoCo ``qpos = (p_base_world, quat_wxyz, q)``; ``qvel = (v_base_world, omega_base_local, qdot)``.
- pinocchio ``q = (p_base_world, quat_xyzw, q)``; ``v = (v_base_local, omega_base_local, qdot)``.

So only the base's linear velocity differs in frame: ``v_mj[:3] = R_base_world @ v_pin[:3]``. The
matrix ``T_pin_to_mj(R)`` (block diagonal ``R, I, I``) maps pinocchio velocities to MuJoCo's; a
mass matrix transforms as ``M_mj = T^-T M_pin T^-1``.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import pinocchio as pin

from toro_gym import ROBOT_XML
from toro_gym.constants import NECK_JOINTS, TORQUE_JOINTS


def load_mujoco_spec() -> mujoco.MjSpec:
    """The robot's MJCF as an editable ``MjSpec`` (no terrain)."""
    return mujoco.MjSpec.from_file(str(ROBOT_XML))


def load_mujoco_model(terrain=None, seed: int = 0) -> mujoco.MjModel:
    """Compile the robot with a terrain (``toro_gym.terrain.TerrainConfig``; ``None`` = flat plane)."""
    from toro_gym.terrain import TerrainConfig, add_terrain

    spec = load_mujoco_spec()
    add_terrain(spec, terrain if terrain is not None else TerrainConfig.default("flat"), seed)
    return spec.compile()


def load_pinocchio_model() -> pin.Model:
    """pinocchio model of the robot from the same MJCF (free-flyer root, armature included)."""
    return pin.buildModelFromMJCF(str(ROBOT_XML))


@dataclass(frozen=True)
class JointMap:
    """Index maps between MuJoCo and pinocchio for the 27 actuated joints (matched by name)."""

    mj_qpos: np.ndarray
    """MuJoCo qpos address of each joint, in pinocchio order."""
    mj_dof: np.ndarray
    """MuJoCo dof address of each joint, in pinocchio order."""
    names: tuple[str, ...]
    """Joint names in pinocchio order."""
    torque_idx: np.ndarray
    """Position of each ``TORQUE_JOINTS`` entry in the joint vector (pinocchio order)."""
    neck_idx: np.ndarray
    """Position of each ``NECK_JOINTS`` entry in the joint vector."""


def build_joint_map(mj_model: mujoco.MjModel, pin_model: pin.Model) -> JointMap:
    """Match joints by name; raise ``ValueError`` listing robot joints the MuJoCo model lacks (the
    MuJoCo model may have more: the terrain's)."""
    pin_names = [pin_model.names[j] for j in range(2, pin_model.njoints)]  # skip universe, root
    mj_names = {mj_model.joint(j).name for j in range(mj_model.njnt)}  # + terrain joints (mattress)
    missing = sorted(set(pin_names) - mj_names)
    if missing:
        raise ValueError(f"robot joints missing from the MuJoCo model: {missing}")
    for j in range(2, pin_model.njoints):
        if pin_model.joints[j].nv != 1:
            raise ValueError(f"joint {pin_model.names[j]!r} has {pin_model.joints[j].nv} dofs; expected 1")
    qadr = np.array([mj_model.joint(n).qposadr[0] for n in pin_names])
    dadr = np.array([mj_model.joint(n).dofadr[0] for n in pin_names])
    torque_idx = np.array([pin_names.index(n) for n in TORQUE_JOINTS])
    neck_idx = np.array([pin_names.index(n) for n in NECK_JOINTS])
    return JointMap(qadr, dadr, tuple(pin_names), torque_idx, neck_idx)


class StateBridge:
    """Convert robot states between MuJoCo (qpos, qvel) and pinocchio (q, v), in place.

    Conversions write into caller-provided arrays so that the 1 kHz loop does not allocate.
    """

    def __init__(self, mj_model: mujoco.MjModel, pin_model: pin.Model):
        if mj_model.jnt_type[0] != mujoco.mjtJoint.mjJNT_FREE:
            raise ValueError("the MuJoCo model's first joint must be the robot's free joint")
        self.joints = build_joint_map(mj_model, pin_model)
        self.nq_mj, self.nv_mj = mj_model.nq, mj_model.nv
        self.nq, self.nv = pin_model.nq, pin_model.nv
        self._R = np.empty((3, 3))
        # robot dofs may be preceded/followed by terrain dofs (mattress tiles) in MuJoCo
        self.qadr0 = int(mj_model.jnt_qposadr[0])
        """qpos address of the robot's free joint."""
        self.dadr0 = int(mj_model.jnt_dofadr[0])
        """qvel address of the robot's free joint."""

    def mj_to_pin(self, qpos: np.ndarray, qvel: np.ndarray, q_out: np.ndarray, v_out: np.ndarray) -> None:
        """MuJoCo (qpos, qvel) -> pinocchio (q, v)."""
        self.base_to_pin(qpos, qvel, q_out, v_out)
        q_out[7:] = qpos[self.joints.mj_qpos]
        v_out[6:] = qvel[self.joints.mj_dof]

    def base_to_pin(self, qpos: np.ndarray, qvel: np.ndarray, q_out: np.ndarray, v_out: np.ndarray) -> None:
        """The floating-base part of :meth:`mj_to_pin` only (joints come from the encoders)."""
        a, d = self.qadr0, self.dadr0
        q_out[0:3] = qpos[a : a + 3]
        q_out[3:6] = qpos[a + 4 : a + 7]  # (w, x, y, z) -> (x, y, z, w)
        q_out[6] = qpos[a + 3]
        mujoco.mju_quat2Mat(self._R.reshape(9), qpos[a + 3 : a + 7])
        np.matmul(qvel[d : d + 3], self._R, out=v_out[0:3])  # R^T v_world
        v_out[3:6] = qvel[d + 3 : d + 6]

    def pin_to_mj(self, q: np.ndarray, v: np.ndarray, qpos_out: np.ndarray, qvel_out: np.ndarray) -> None:
        """pinocchio (q, v) -> MuJoCo (qpos, qvel); other MuJoCo dofs are left untouched."""
        a, d = self.qadr0, self.dadr0
        qpos_out[a : a + 3] = q[0:3]
        qpos_out[a + 3] = q[6]
        qpos_out[a + 4 : a + 7] = q[3:6]
        qpos_out[self.joints.mj_qpos] = q[7:]
        mujoco.mju_quat2Mat(self._R.reshape(9), qpos_out[a + 3 : a + 7])
        qvel_out[d : d + 3] = self._R @ v[0:3]
        qvel_out[d + 3 : d + 6] = v[3:6]
        qvel_out[self.joints.mj_dof] = v[6:]

    @staticmethod
    def T_pin_to_mj(R_base_world: np.ndarray, nv: int) -> np.ndarray:
        """Velocity map ``v_mj = T v_pin`` over the robot's dofs (block diagonal R, I, I)."""
        T = np.eye(nv)
        T[0:3, 0:3] = R_base_world
        return T
