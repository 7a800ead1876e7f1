"""The robot model against ground truth: published TORO facts, and MuJoCo vs pinocchio dynamics."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from toro_gym import ROBOT_XML
from toro_gym.constants import (
    ANKLE_HEIGHT,
    FOOT_SITES,
    HEIGHT,
    HIP_BELOW_COM,
    HIP_WIDTH,
    LEG_LENGTH,
    NECK_JOINTS,
    SOLE_AHEAD,
    TORQUE_JOINTS,
    TOTAL_MASS,
)
from toro_gym.robot import StateBridge, load_pinocchio_model


@pytest.fixture(scope="module")
def models():
    mj = mujoco.MjModel.from_xml_path(str(ROBOT_XML))
    pm = load_pinocchio_model()
    return mj, pm, StateBridge(mj, pm)


def random_state(mj: mujoco.MjModel, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A random configuration inside the joint limits and a random velocity (MuJoCo layout)."""
    qpos = np.zeros(mj.nq)
    qpos[0:3] = rng.uniform(-1, 1, 3)
    quat = rng.normal(size=4)
    qpos[3:7] = quat / np.linalg.norm(quat)
    lo, hi = mj.jnt_range[1:, 0], mj.jnt_range[1:, 1]
    qpos[7:] = rng.uniform(lo, hi)
    qvel = rng.normal(scale=1.0, size=mj.nv)
    return qpos, qvel


def test_total_mass_and_height(models):
    mj, pm, _ = models
    assert mj.body_subtreemass[0] == pytest.approx(TOTAL_MASS, rel=0.005)
    assert pin.computeTotalMass(pm) == pytest.approx(TOTAL_MASS, rel=0.005)
    d = mujoco.MjData(mj)
    mujoco.mj_forward(mj, d)
    # top of the head sphere minus the sole, standing straight (qpos0)
    head = mj.geom("head").id
    top = d.geom_xpos[head][2] + mj.geom_size[head][0]
    assert top - d.site(FOOT_SITES[0]).xpos[2] == pytest.approx(HEIGHT, abs=0.02)


def test_actuators(models):
    mj, _, _ = models
    acts = [mj.actuator(i) for i in range(mj.nu)]
    motors = [a for a in acts if a.biasprm[1] == 0]  # no position feedback: a pure torque motor
    motor_names = [a.name for a in motors]
    assert motor_names == list(TORQUE_JOINTS)
    positional = [mj.actuator(i).name for i in range(mj.nu) if mj.actuator(i).biasprm[1] != 0]
    assert positional == list(NECK_JOINTS)
    for a in motors:  # ctrlrange equals the joint's torque limit
        jid = a.trnid[0]
        np.testing.assert_allclose(a.ctrlrange, mj.jnt_actfrcrange[jid])
        assert a.ctrlrange[1] > 0


def test_inertias_physically_valid(models):
    mj, _, _ = models
    for b in range(1, mj.nbody):
        I = mj.body_inertia[b]
        assert mj.body_mass[b] > 0
        assert np.all(I > 0)
        a, b_, c = I
        assert a + b_ >= c and a + c >= b_ and b_ + c >= a  # triangle inequality


def test_keyframe_stands_on_soles(models):
    mj, _, _ = models
    d = mujoco.MjData(mj)
    mujoco.mj_resetDataKeyframe(mj, d, mj.key("stand").id)
    mujoco.mj_forward(mj, d)
    for s in FOOT_SITES:
        assert abs(d.site(s).xpos[2]) < 1e-5
        np.testing.assert_allclose(d.site(s).xmat.reshape(3, 3), np.eye(3), atol=1e-6)


def _self_contacts(mj: mujoco.MjModel, pose: dict[str, float]) -> list[tuple[str, str]]:
    d = mujoco.MjData(mj)
    mujoco.mj_resetDataKeyframe(mj, d, mj.key("stand").id)
    for name, q in pose.items():
        d.qpos[mj.jnt_qposadr[mj.joint(name).id]] = q
    mujoco.mj_forward(mj, d)
    return [tuple(sorted((mj.body(mj.geom_bodyid[c.geom1]).name, mj.body(mj.geom_bodyid[c.geom2]).name)))
            for c in d.contact[:d.ncon]]


def _collide(mj: mujoco.MjModel, g1: int, g2: int) -> bool:
    """MuJoCo's contype / conaffinity test for a pair of geoms."""
    ct, ca = mj.geom_contype, mj.geom_conaffinity
    return bool(ct[g1] & ca[g2] or ct[g2] & ca[g1])


def test_the_arms_hit_the_body_and_the_legs_each_other_and_nothing_else_does(models):
    mj, _, _ = models
    assert _self_contacts(mj, {}) == []  # the standing pose is clear
    lo = mj.jnt_range[mj.joint("right_shoulder_roll").id][0]
    inward = _self_contacts(mj, {"right_shoulder_roll": lo})  # the roll range lets the arm into the trunk
    arm, trunk = {"right_upper_arm", "right_forearm", "right_hand"}, {"pelvis", "torso"}
    assert inward and all(len(set(pair) & arm) == 1 and len(set(pair) & trunk) == 1 for pair in inward)
    # the thighs crossed: the left leg's geoms against the right leg's, nothing else
    legs = {s: {f"{s}_{b}" for b in ("thigh", "shank", "foot")} for s in ("left", "right")}
    crossed = _self_contacts(mj, {"left_hip_roll": -0.6, "right_hip_roll": 0.6})
    assert crossed and all(len(set(pair) & legs["left"]) == 1 and len(set(pair) & legs["right"]) == 1
                           for pair in crossed)
    # a swing foot crossing in front of the stance foot: the soles meet
    soles = _self_contacts(mj, {"left_hip_roll": -0.35, "left_knee": 0.3, "left_hip_pitch": -0.15})
    assert ("left_foot", "right_foot") in soles
    # by construction: every left-right pair of leg geoms can collide, no pair within one leg can
    geoms = {s: [g for g in range(mj.ngeom) if mj.body(mj.geom_bodyid[g]).name in legs[s]
                 and mj.geom_contype[g]] for s in legs}
    assert len(geoms["left"]) == len(geoms["right"]) == 3
    assert all(_collide(mj, a, b) for a in geoms["left"] for b in geoms["right"])
    assert not any(_collide(mj, a, b) for s in legs for a in geoms[s] for b in geoms[s])


def test_mujoco_and_pinocchio_agree(models):
    """CoM, mass matrix, bias forces and sole Jacobians at 25 random states, to 1e-8 relative."""
    mj, pm, bridge = models
    d = mujoco.MjData(mj)
    pd = pm.createData()
    rng = np.random.default_rng(0)
    q, v = np.zeros(pm.nq), np.zeros(pm.nv)
    M_mj = np.zeros((mj.nv, mj.nv))
    jacp, jacr = np.zeros((3, mj.nv)), np.zeros((3, mj.nv))
    frame_ids = [pm.getFrameId(s) for s in FOOT_SITES]
    for _ in range(25):
        qpos, qvel = random_state(mj, rng)
        d.qpos[:], d.qvel[:] = qpos, qvel
        mujoco.mj_forward(mj, d)
        bridge.mj_to_pin(qpos, qvel, q, v)
        R = d.xmat[1].reshape(3, 3)
        T = StateBridge.T_pin_to_mj(R, pm.nv)
        Tinv = np.linalg.inv(T)

        c_pin = pin.centerOfMass(pm, pd, q)
        np.testing.assert_allclose(c_pin, d.subtree_com[1], rtol=1e-8, atol=1e-10)

        M_pin = pin.crba(pm, pd, q)
        M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T
        mujoco.mj_fullM(mj, d, M_mj)
        np.testing.assert_allclose(Tinv.T @ M_pin @ Tinv, M_mj, rtol=1e-8, atol=1e-8 * np.abs(M_mj).max())

        # bias: h_mj = T^-T h_pin - M_mj (Tdot v_pin); Tdot v_pin = (R (omega x v_lin), 0, 0)
        h_pin = pin.nonLinearEffects(pm, pd, q, v)
        tdot_v = np.zeros(pm.nv)
        tdot_v[0:3] = R @ np.cross(v[3:6], v[0:3])
        h_expected = Tinv.T @ h_pin - M_mj @ tdot_v
        np.testing.assert_allclose(h_expected, d.qfrc_bias, rtol=1e-8, atol=1e-8 * np.abs(d.qfrc_bias).max())

        pin.computeJointJacobians(pm, pd, q)
        pin.updateFramePlacements(pm, pd)
        for site, fid in zip(FOOT_SITES, frame_ids):
            mujoco.mj_jacSite(mj, d, jacp, jacr, mj.site(site).id)
            J_pin = pin.getFrameJacobian(pm, pd, fid, pin.LOCAL_WORLD_ALIGNED)
            J_mj = np.vstack([jacp, jacr])
            np.testing.assert_allclose(J_pin @ Tinv, J_mj, rtol=1e-8, atol=1e-8 * np.abs(J_mj).max())
            # the site velocity agrees too (the bridge's velocity-frame conversion)
            np.testing.assert_allclose(J_pin @ v, J_mj @ qvel, rtol=1e-8, atol=1e-9)


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_bridge_round_trip(models, seed):
    mj, pm, bridge = models
    rng = np.random.default_rng(seed)
    qpos, qvel = random_state(mj, rng)
    q, v = np.zeros(pm.nq), np.zeros(pm.nv)
    bridge.mj_to_pin(qpos, qvel, q, v)
    np.testing.assert_allclose(np.linalg.norm(q[3:7]), 1.0, rtol=1e-12)
    qpos2, qvel2 = np.zeros(mj.nq), np.zeros(mj.nv)
    bridge.pin_to_mj(q, v, qpos2, qvel2)
    np.testing.assert_allclose(qpos2, qpos, atol=1e-12)
    np.testing.assert_allclose(qvel2, qvel, atol=1e-12)


def test_leg_geometry_constants_are_the_models(models):
    """``LEG_LENGTH``, ``ANKLE_HEIGHT``, ``SOLE_AHEAD``, ``HIP_WIDTH`` (the legs straight) and
    ``HIP_BELOW_COM`` (the standing keyframe) against MuJoCo's kinematics."""
    mj, _, _ = models
    d = mujoco.MjData(mj)
    d.qpos[2], d.qpos[3] = 1.0, 1.0
    mujoco.mj_forward(mj, d)
    for s in ("left", "right"):
        hip, ankle = (d.xanchor[mj.joint(f"{s}_{j}").id] for j in ("hip_pitch", "ankle_pitch"))
        sole = d.site(f"{s}_sole").xpos
        assert np.linalg.norm(hip - ankle) == pytest.approx(LEG_LENGTH, abs=1e-9)
        assert ankle[2] - sole[2] == pytest.approx(ANKLE_HEIGHT, abs=1e-9)
        assert sole[0] - ankle[0] == pytest.approx(SOLE_AHEAD, abs=1e-9)
        assert abs(hip[1] - d.xpos[mj.body("pelvis").id][1]) == pytest.approx(HIP_WIDTH, abs=1e-9)
    mujoco.mj_resetDataKeyframe(mj, d, mj.key("stand").id)
    mujoco.mj_forward(mj, d)
    below = d.subtree_com[mj.body("pelvis").id][2] - d.xanchor[mj.joint("left_hip_pitch").id][2]
    assert below == pytest.approx(HIP_BELOW_COM, abs=5e-4)
