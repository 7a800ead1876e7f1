"""The closed loop in MuJoCo: standing, pushes, a few walking steps, sensors, transitions (25)."""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest

from toro_gym.constants import (
    ANKLE_HEIGHT,
    CONTROL_DT,
    FOOT_LENGTH,
    GRAVITY,
    HIP_BELOW_COM,
    LEFT,
    LEG_LENGTH,
    RIGHT,
    SOLE_AHEAD,
    TOTAL_MASS,
)
from toro_gym.planning.footsteps import FootPose, GaitConfig
from toro_gym.planning.reference import WalkingReference
from toro_gym.planning.swing import rpy_matrix
from toro_gym.robot import load_mujoco_model
from toro_gym.scenarios import GAITS, default_config
from toro_gym.sensors import SensorConfig
from toro_gym.sim import ClosedLoop, Push, SimConfig, run_closed_loop, step_reach

MG = TOTAL_MASS * GRAVITY


def contact_wrench_at_soles(loop: ClosedLoop) -> np.ndarray:
    """Ground truth: MuJoCo's contact forces on each foot, as a wrench at its sole centre (world)."""
    m, d = loop.model, loop.data
    out = np.zeros((2, 6))
    f6 = np.zeros(6)
    for i in range(d.ncon):
        c = d.contact[i]
        bodies = (m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2])
        for foot in (0, 1):
            body = loop.foot_body_ids[foot]
            if body not in bodies:
                continue
            mujoco.mj_contactForce(m, d, i, f6)
            frame = c.frame.reshape(3, 3)
            f_world = frame.T @ f6[0:3]  # force on geom2 in the contact frame -> world
            if bodies[0] == body:
                f_world = -f_world
            r = c.pos - d.site_xpos[loop.sole_site_ids[foot]]
            out[foot, 0:3] += f_world
            out[foot, 3:6] += np.cross(r, f_world)
    return out


@pytest.fixture(scope="module")
def standing():
    metrics, rec, loop = run_closed_loop(SimConfig(), 2.0, seed=0)
    return metrics, rec, loop


def test_standing_balances_and_carries_the_weight(standing):
    metrics, rec, loop = standing
    assert not metrics["fell"]
    assert metrics["com_err_max_mm"][0] < 5 and metrics["com_err_max_mm"][1] < 5
    # the commanded wrenches carry m g (the CoM task (11) at rest)
    fz = rec.view("f_grf")[-500:, :, 2].sum(axis=1)
    np.testing.assert_allclose(fz.mean(), MG, rtol=0.01)
    assert metrics["qp_nonoptimal"] == 0


def test_ankle_ft_matches_contact_forces(standing):
    """The F/T conversion (ankle sensor -> ground reaction at the sole) against MuJoCo's contacts."""
    _, _, loop = standing
    truth = contact_wrench_at_soles(loop)
    np.testing.assert_allclose(loop.ft_wrench[:, 0:3], truth[:, 0:3], atol=0.02 * MG)
    np.testing.assert_allclose(loop.ft_wrench[:, 3:6], truth[:, 3:6], atol=2.0)
    np.testing.assert_allclose(loop.ft_wrench[:, 2].sum(), MG, rtol=0.02)


def test_survives_a_sagittal_push():
    cfg = dataclasses.replace(SimConfig(), pushes=(Push(0.5, (150.0, 0.0), 0.1),))
    metrics, rec, _ = run_closed_loop(cfg, 3.0, seed=0)
    assert not metrics["fell"]
    assert np.abs(rec.view("com")[-1, :2] - rec.view("com_ref")[-1, :2]).max() < 0.02


def test_walks_a_few_steps_and_honours_transition_bounds():
    """Three paper steps on flat ground; during every transition window the normal force lies in the
    blended interval of (25) between the impedance force and [f_min, f_max]."""
    cfg = default_config("flat", 5.2, n_steps=3)
    loop = ClosedLoop(cfg, seed=0)
    qp = cfg.wbc.qp
    checked = 0
    for _ in range(5200):
        loop.tick()
        out = loop.wbc.out
        for i in (0, 1):
            a = loop.wbc._alpha[i]
            if 0.0 < a < 1.0:
                R = loop.dyn.R_feet[i]
                fz = (R.T @ out.f_grf[i, 0:3])[2]
                fz_imp = (R.T @ out.w_imp_feet[i, 0:3])[2]
                lo = a * qp.f_min + (1 - a) * fz_imp
                hi = a * qp.f_max + (1 - a) * fz_imp
                assert lo - 1e-6 * qp.f_max <= fz <= hi + 1e-6 * qp.f_max
                checked += 1
        assert not loop.fell()
    assert checked > 300  # 3 steps x 2 windows x 100 ticks
    pos = loop.dyn.p_feet
    assert pos[:, 0].min() > 0.3  # both feet moved forward 3 x 0.15 m (first foot 2 steps, last 1)


def test_same_seed_same_rollout():
    cfg = dataclasses.replace(SimConfig(), joint_noise_vel=0.01)  # and the sensor models' noise
    a = run_closed_loop(cfg, 0.3, seed=3)[1].view("com").copy()
    b = run_closed_loop(cfg, 0.3, seed=3)[1].view("com").copy()
    c = run_closed_loop(cfg, 0.3, seed=4)[1].view("com").copy()
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 0


def _pose_straight_leg(m, d, horizontal, sole_pitch=0.0):
    """The straight left leg pitched so its ankle is ``horizontal`` behind the hip (< 0: ahead), the sole
    pitched by ``sole_pitch``; returns the hip (MuJoCo's kinematics)."""
    phi = math.asin(horizontal / LEG_LENGTH)
    d.qpos[:] = 0.0
    d.qpos[3] = 1.0
    d.qpos[m.jnt_qposadr[m.joint("left_hip_pitch").id]] = phi
    d.qpos[m.jnt_qposadr[m.joint("left_ankle_pitch").id]] = sole_pitch - phi
    mujoco.mj_kinematics(m, d)
    return d.xanchor[m.joint("left_hip_pitch").id].copy()


@pytest.mark.parametrize("com_height", [0.9, 0.93, 0.96])
def test_step_reach_is_where_a_straight_leg_meets_the_ground(com_height):
    """At the longest flat-footed step the straight rear leg at lift-off, its foot flat, puts its sole on
    the ground ``kappa_lo S`` behind the hip (MuJoCo's kinematics; ``kappa_lo`` read off the reference's
    CoM); with edge contacts at a small toe-off pitch the rear leg's front edge reaches the ground there,
    and at the default pitch the front leg's sole at touchdown (``kappa_td S`` ahead); the next
    millimetre is an error naming the field, and every scenario's gait is within reach."""
    m = load_mujoco_model()
    d = mujoco.MjData(m)
    ground = np.array([0.0, 0.0, com_height - HIP_BELOW_COM])  # the hip at its height above the ground
    edge = np.array([FOOT_LENGTH / 2, 0.0, 0.0])
    for gait, leg in ((GaitConfig(com_height=com_height, t_ss=1.1, t_ds=0.4), "rear"),
                      (GaitConfig(com_height=com_height, edge_contacts=True, toe_off_pitch=0.1), "rear edge"),
                      (GaitConfig(com_height=com_height, edge_contacts=True), "front")):
        reach = step_reach(gait)
        ref = WalkingReference.from_gait(dataclasses.replace(gait, step_length=reach, n_steps=5),
                                         FootPose(0.0, 0.1), FootPose(0.0, -0.1), (0.0, 0.0, com_height))
        lo, td, k = ref.single_support_intervals()[2]
        step = ref.plan.steps[k]
        if leg == "front":
            ahead = step.pose.x - ref.sample(td).com_pos[0]
            hip = _pose_straight_leg(m, d, -(ahead - SOLE_AHEAD))
            point, expect = d.site("left_sole").xpos - hip + ground, ahead
        else:
            behind = ref.sample(lo).com_pos[0] - ref.plan.feet_before(k)[step.foot].x
            pitch = gait.toe_off_pitch if gait.edge_contacts else 0.0
            R0 = rpy_matrix((0.0, pitch, 0.0))
            ankle = np.array([-(FOOT_LENGTH / 2 + SOLE_AHEAD), 0.0, ANKLE_HEIGHT])  # from the front edge
            hip = _pose_straight_leg(m, d, behind - FOOT_LENGTH / 2 - (R0 @ ankle)[0], pitch)
            sole = d.site("left_sole")
            point = sole.xpos + sole.xmat.reshape(3, 3) @ edge - hip + ground  # the front edge
            expect = -(behind - FOOT_LENGTH / 2)
        assert point[2] == pytest.approx(0.0, abs=1e-9), leg
        assert point[0] == pytest.approx(expect, abs=1e-9), leg
        SimConfig(gait=dataclasses.replace(gait, step_length=round(reach - 0.001, 3)))
        with pytest.raises(ValueError, match=r"GaitConfig\.step_length = .*the legs' reach"):
            SimConfig(gait=dataclasses.replace(gait, step_length=round(reach + 0.001, 3)))
    with pytest.raises(ValueError, match=r"GaitConfig\.com_height"):
        SimConfig(gait=GaitConfig(com_height=1.2))
    for g in GAITS.values():
        SimConfig(gait=GaitConfig(**g))


def test_push_parsing_errors_name_the_field():
    assert Push.parse("1.0,150,0,0.1") == Push(1.0, (150.0, 0.0), 0.1)
    with pytest.raises(ValueError, match="t,Fx,Fy,duration"):
        Push.parse("1.0,150")
    with pytest.raises(ValueError, match="Push.duration"):
        Push(1.0, (1.0, 0.0), -0.1)


def test_measured_cop_is_the_zero_moment_point():
    """The CoP from two foot wrenches: the moment about it has no horizontal part."""
    from toro_gym.metrics import measured_cop

    rng = np.random.default_rng(0)
    for _ in range(20):
        w = rng.normal(size=(2, 6))
        w[:, 2] = rng.uniform(100, 500, 2)
        p = rng.normal(scale=0.2, size=(2, 3))
        p[:, 2] = 0.03
        cop = measured_cop(w, p, np.array([True, True]))
        point = np.array([cop[0], cop[1], 0.03])
        moment = sum(np.cross(p[i] - point, w[i, 0:3]) + w[i, 3:6] for i in range(2))
        np.testing.assert_allclose(moment[0:2], 0.0, atol=1e-9)


def test_kf_momentum_estimator_in_the_loop_tracks_the_kinematics():
    """With noisy, biased F/T the KF (config switch) feeds the MPC an estimate close to the truth."""
    cfg = dataclasses.replace(
        default_config("flat", 1.5, n_steps=1),
        momentum_estimator="kf",
        ft_noise_force=5.0,
        ft_bias_force=10.0,
    )
    metrics, rec, loop = run_closed_loop(cfg, 1.5, seed=0)
    assert not metrics["fell"]
    np.testing.assert_allclose(loop.kf.x_hat[0:3], loop.dyn.x_c, atol=2e-3)
    np.testing.assert_allclose(loop.kf.x_hat[3:6], loop.dyn.h_g[0:3], atol=2.0)


def test_read_state_matches_the_simulator_state():
    """The compiled sensor path (encoders, ideal base estimator) against the bridge's conversion
    of MuJoCo's qpos/qvel; a non-finite state is reported."""
    cfg = dataclasses.replace(default_config("flat", 2.0), base_estimator="ideal",
                              sensors=SensorConfig.perfect(),
                              ft_noise_force=0.0, ft_noise_torque=0.0)
    loop = ClosedLoop(cfg, seed=0)
    for _ in range(600):
        loop.tick()
    mujoco.mj_forward(loop.model, loop.data)  # sensors at the current state (mj_step's lag one step)
    q, v = np.zeros_like(loop.q), np.zeros_like(loop.v)
    loop.bridge.mj_to_pin(loop.data.qpos, loop.data.qvel, q, v)
    assert loop.read_state()
    np.testing.assert_allclose(loop.q, q, atol=1e-12)
    np.testing.assert_allclose(loop.v, v, atol=1e-12)
    loop.data.qvel[3] = np.nan
    assert not loop.read_state()


def test_mpc_preparation_ahead_changes_nothing():
    """Spreading each MPC solve's preparation over the ticks before it (the default) gives the same
    closed loop, to rounding, as solving it all on the solve tick (what the env does); walking, no
    solve tick but the first redoes the preparation (the lift-off relocations wait for the tick
    after a solve)."""
    cfg = default_config("flat", 4.0)
    loops = [ClosedLoop(cfg, seed=0), ClosedLoop(cfg, seed=0)]
    loops[1].prepare_ahead = False
    on_solve_tick = []
    prepare = loops[0].mpc.prepare

    def recording_prepare(t, *args, **kw):
        on_solve_tick.append(t)
        return prepare(t, *args, **kw)

    loops[0].mpc.prepare = recording_prepare
    for _ in range(3000):
        for loop in loops:
            loop.tick()
    a, b = loops
    assert a.mpc.solves == b.mpc.solves > 140
    assert a.reference.revision >= 2 and on_solve_tick == [0.0]
    np.testing.assert_allclose(a.data.qpos, b.data.qpos, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.wbc.out.tau, b.wbc.out.tau, rtol=0, atol=1e-6)


def _swing_impulse(early_touchdown: bool, seconds: float = 14.0) -> tuple[float, int, bool]:
    """The paper's mattress walk with the mattress 0.6 m ahead: the normal-force impulse the feet take
    while the plan has them in swing (N s), the number of early landings, and whether it fell."""
    base = default_config("mattress", seconds)
    cfg = dataclasses.replace(
        base, terrain=dataclasses.replace(base.terrain, mattress_start=0.6), early_touchdown=early_touchdown
    )
    loop = ClosedLoop(cfg, seed=0)
    impulse, landings, landed = 0.0, 0, [False, False]
    while loop.t < seconds and not loop.fell():
        loop.tick()
        swinging = ~loop.sample.contact
        impulse += float(np.clip(loop.ft_wrench[swinging, 2], 0.0, None).sum()) * CONTROL_DT
        for i in (LEFT, RIGHT):
            now = loop.reference.landed_early(i, loop.t)
            landings += now and not landed[i]
            landed[i] = now
    return impulse, landings, loop.fell()


def test_early_touchdown_stops_pushing_the_swing_foot_into_the_mattress():
    """The plan has no idea of the mattress's 8 cm: its swing feet meet the foam before their planned
    touchdown. Stopped at the measured contact, they take a fraction of the normal-force impulse that
    the swing impedance otherwise pushes them into the foam with."""
    on, landings, fell_on = _swing_impulse(True)
    off, none, fell_off = _swing_impulse(False)
    assert landings >= 2 and none == 0
    assert not fell_on and not fell_off
    assert on < 0.4 * off


def test_swing_error_energy_and_torque_peak_metrics_from_their_definitions():
    """``foot_err_max_cm``: the largest distance between a swinging sole and its reference (stance ticks
    left out); ``energy_J``: the integral of ``sum |tau qdot|``; ``torque_peak_frac``: the largest
    ``|tau| / limit``; recomputed here from the recorded arrays of a short walk."""
    cfg = default_config("flat", 4.0, n_steps=2)
    metrics, rec, loop = run_closed_loop(cfg, 4.0, seed=0)
    assert metrics["distance_m"] > 0.1
    swing = ~rec.view("contact")
    assert swing.any() and (~swing).any()
    err = [np.linalg.norm(rec.feet[k, i] - rec.feet_ref[k, i]) for k, i in zip(*np.nonzero(swing))]
    assert metrics["foot_err_max_cm"] == pytest.approx(100 * max(err), rel=1e-12)
    lim = loop.tau_limit[loop.torque_idx]
    assert metrics["torque_peak_frac"] == pytest.approx(np.max(np.abs(rec.view("tau")) / lim), rel=1e-12)
    assert 0.0 < metrics["torque_peak_frac"] <= 1.0
    assert metrics["energy_J"] == pytest.approx(rec.view("power").sum() * CONTROL_DT, rel=1e-12)
    # the last tick's power from the loop's own encoders and torques
    idx = loop.state.torque_idx
    assert rec.power[rec.k - 1] == pytest.approx(np.abs(loop.state.tau[idx] * loop.state.v[6 + idx]).sum())
    assert metrics["energy_J_per_m"] == pytest.approx(metrics["energy_J"] / metrics["distance_m"])
