"""The Gymnasium env ``toro_gym/Walk-v0`` and its per-terrain ids.

Ground truths: ``toro_gym.sim.run_closed_loop`` (what ``eval.rollout --policy baseline`` runs) for a
zero-action episode; the per-tick ``Recorder`` for the reward terms; statics (a standing robot's
feet carry m g) for the observation; the action formulas for the planner's timing and the MPC's
weights. Episodes are short and steps few ticks where the test allows.
"""

from __future__ import annotations

import importlib
import math
import os
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import toro_gym
from toro_gym.constants import CONTROL_DT, GRAVITY, TORQUE_JOINTS, TOTAL_MASS
from toro_gym.control.mpc import WEIGHT_GROUPS
from toro_gym.envs import rewards
from toro_gym.envs.walk import (
    ACTION_NAMES,
    CAMERA_DEFAULT,
    OBS_SIZE,
    OPTIONAL_ACTIONS,
    REWARD_TERMS,
    ChallengeConfig,
    WalkEnv,
    action_names,
)
from toro_gym.scenarios import default_config
from toro_gym.sim import SimConfig, run_closed_loop
from toro_gym.terrain import TERRAINS

ROOT = Path(__file__).resolve().parents[1]
IDS = tuple(toro_gym.ENV_IDS)
TIMING_KEYS = ("controller_us_median", "controller_us_p99", "rtf")  # wall-clock figures


def make(env_id: str = "toro_gym/WalkFlat-v0", **kw) -> gym.Env:
    kw.setdefault("episode_seconds", 2.0)
    return gym.make(env_id, **kw)


def obs_block(env: gym.Env, obs: np.ndarray, name: str) -> np.ndarray:
    names = env.unwrapped.observation_names
    idx = [i for i, n in enumerate(names) if n == name or n.startswith(name + "[")]
    return obs[idx]


# ---------------------------------------------------------------------------- registration
def test_every_id_is_registered_lazily_with_a_time_limit():
    assert set(toro_gym.WALK_TERRAINS) == set(TERRAINS)
    assert len(IDS) == 8
    for env_id in IDS:
        spec = gym.spec(env_id)
        assert spec.entry_point == "toro_gym.envs.walk:WalkEnv"
        seconds = spec.kwargs.get("episode_seconds", toro_gym.WALK_EPISODE_SECONDS)
        assert spec.max_episode_steps == round(seconds / toro_gym.WALK_POLICY_DT)
    assert gym.spec("toro_gym/WalkMattress-v0").kwargs == {"terrain": "mattress", "episode_seconds": 40.0}
    assert gym.spec("toro_gym/WalkFlat-v0").max_episode_steps == 1000
    assert gym.spec("toro_gym/WalkMixed-v0").kwargs == {"terrain": "mixed", "challenge": True}
    push = gym.spec("toro_gym/WalkPush-v0")
    assert push.max_episode_steps == 600 and push.kwargs["push_task"]["max_pushes"] == 3
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # re-registering would warn "Overriding environment"
        importlib.reload(toro_gym)
    env = gym.make("toro_gym/Walk-v0", terrain="grass", episode_seconds=1.0)
    assert env.unwrapped.terrain == "grass" and env.spec.max_episode_steps == 1000
    assert env.unwrapped.challenge == ChallengeConfig()
    mixed = gym.make("toro_gym/WalkMixed-v0", episode_seconds=1.0)
    assert mixed.unwrapped.challenge == ChallengeConfig.default()


@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_and_sb3_env_checkers(env_id):
    from gymnasium.utils.env_checker import check_env

    env = make(env_id, policy_dt=0.005)
    check_env(env.unwrapped, skip_render_check=True)
    sb3 = pytest.importorskip("stable_baselines3.common.env_checker")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # SB3 reports problems as warnings
        sb3.check_env(env.unwrapped, warn=True)
    env.close()


# ---------------------------------------------------------------------------- zero action = baseline
@pytest.mark.parametrize(
    "terrain,seed,policy_dt", [("flat", 3, 0.02), ("mattress", 1, 0.02), ("grass", 2, 0.007)]
)
def test_zero_action_episode_reproduces_the_baseline_rollout(terrain, seed, policy_dt):
    seconds = 2.5
    env = gym.make(
        "toro_gym/Walk-v0", terrain=terrain, episode_seconds=seconds, policy_dt=policy_dt, record=True
    )
    env.reset(seed=seed)
    steps = 0
    while True:
        _, _, terminated, truncated, info = env.step(np.zeros(len(ACTION_NAMES), np.float32))
        steps += 1
        if terminated or truncated:
            break
    assert truncated and not terminated and steps == math.ceil(round(seconds / policy_dt, 6))
    metrics, rec, loop = run_closed_loop(default_config(terrain, seconds), seconds, seed)
    env_metrics = env.unwrapped.rollout_metrics()
    for key, value in metrics.items():
        if key not in TIMING_KEYS:
            assert env_metrics[key] == value, key
    env_rec = env.unwrapped.recorder
    for name in ("com", "dcm", "feet", "tau", "f_grf"):
        np.testing.assert_array_equal(env_rec.view(name), rec.view(name), err_msg=name)
    np.testing.assert_array_equal(env.unwrapped.loop.data.qpos, loop.data.qpos)
    assert info["distance_m"] == pytest.approx(metrics["distance_m"], abs=1e-5)  # from reset, not tick 1
    assert info["sim_time_s"] == pytest.approx(seconds)


def _episode(env: gym.Env, action: np.ndarray, seed: int) -> tuple[list, list, np.ndarray]:
    """Observations, rewards and the final MuJoCo qpos of one episode with a constant action."""
    obs, _ = env.reset(seed=seed)
    observations, rewards = [obs], []
    done = False
    while not done:
        obs, r, term, trunc, _ = env.step(action)
        observations.append(obs)
        rewards.append(r)
        done = term or trunc
    return observations, rewards, env.unwrapped.loop.data.qpos.copy()


_OPTIONAL_KW = dict(episode_seconds=2.5, challenge={"push_start": 0.5, "push_interval": 1.0})
"""Short mixed-course episodes with a push by 1.5 s."""


@pytest.mark.parametrize("flag, name, gain_range, moved", [
    ("arm_reflex", "arm", "arm_range", 1e-3), ("dcm_stepping", "step_gain", "dcm_step_range", 1e-4)])
def test_optional_action_adds_one_component_and_its_zero_is_the_baseline(flag, name, gain_range, moved):
    """``arm_reflex`` / ``dcm_stepping`` add the action component ``arm`` / ``step_gain`` (and
    prev_action one more entry); at a = 0, or with a zero gain range, the episode (pushes and all, the
    course) is the baseline's, state for state; at a = 1 the state differs."""
    base = make("toro_gym/WalkMixed-v0", **_OPTIONAL_KW)
    env = make("toro_gym/WalkMixed-v0", **{flag: True}, **_OPTIONAL_KW)
    u = env.unwrapped
    assert u.action_names == (*ACTION_NAMES, name) and env.action_space.shape == (len(ACTION_NAMES) + 1,)
    assert env.observation_space.shape == (OBS_SIZE + 1,) and u.observation_names[-1] == "prev_action[9]"
    zero = np.zeros(len(ACTION_NAMES), np.float32)
    ref_obs, ref_r, ref_q = _episode(base, zero, 4)
    no_range = make("toro_gym/WalkMixed-v0", **{flag: True, gain_range: 0.0}, **_OPTIONAL_KW)
    for e, a in ((env, 0.0), (no_range, 1.0)):
        obs, r, q = _episode(e, np.append(zero, np.float32(a)), 4)
        np.testing.assert_array_equal(q, ref_q)
        assert r == ref_r and len(obs) == len(ref_obs)
        for x, y in zip(obs, ref_obs):
            np.testing.assert_array_equal(x[:OBS_SIZE], y)
    *_, q = _episode(env, np.append(zero, np.float32(1.0)), 4)
    assert np.abs(q - ref_q).max() > moved


def test_a_component_whose_range_is_zero_has_no_effect():
    """Every optional component on, every range 0: ``action_ranges`` names them 0, and an episode under a
    random constant action is the baseline's, state for state and reward for reward."""
    flags = {flag: True for flag in OPTIONAL_ACTIONS}
    ranges = dict(timing_range=0.0, weight_decades=0.0, step_range_x=0.0, step_range_y=0.0, arm_range=0.0,
                  dcm_step_range=0.0, upper_body_range=0.0, land_range=0.0, com_height_range=0.0,
                  knee_lift_range=0.0)
    env = make("toro_gym/WalkMixed-v0", **flags, **ranges, **_OPTIONAL_KW)
    n = len(env.unwrapped.action_names)
    assert env.unwrapped.action_ranges == (0.0,) * n
    wide = make("toro_gym/WalkMixed-v0", **flags, **_OPTIONAL_KW).unwrapped
    assert dict(zip(wide.action_names, wide.action_ranges))["step_y"] == wide.step_range[1]
    assert dict(zip(wide.action_names, wide.action_ranges))["lift_gain"] == wide.knee_lift_range
    _, ref_r, ref_q = _episode(make("toro_gym/WalkMixed-v0", **_OPTIONAL_KW),
                               np.zeros(len(ACTION_NAMES), np.float32), 4)
    action = np.random.default_rng(0).uniform(-1.0, 1.0, n).astype(np.float32)
    _, r, q = _episode(env, action, 4)
    np.testing.assert_array_equal(q, ref_q)
    assert r == ref_r


def test_knee_load_observation_is_mujocos_knee_torque_over_its_limit_and_changes_nothing_else():
    """``knee_load_obs`` appends ``knee_load`` (left, right): the knee actuators' force in MuJoCo over
    their force range, in [0, 1]; the episode (state, rewards, the other observations) is unchanged."""
    base = make("toro_gym/WalkMixed-v0", **_OPTIONAL_KW)
    env = make("toro_gym/WalkMixed-v0", knee_load_obs=True, **_OPTIONAL_KW)
    u = env.unwrapped
    assert env.observation_space.shape == (OBS_SIZE + 2,)
    assert u.observation_names[-2:] == ("knee_load[0]", "knee_load[1]")
    zero = np.zeros(len(ACTION_NAMES), np.float32)
    ref_obs, ref_r, ref_q = _episode(base, zero, 4)
    env.reset(seed=4)
    m, d = u.loop.model, u.loop.data
    knees = [(m.actuator(n).id, m.joint(n).id) for n in ("left_knee", "right_knee")]
    obs, rewards, done, loads = [], [], False, []
    while not done:
        o, r, term, trunc, _ = env.step(zero)
        obs.append(o)
        rewards.append(r)
        loads.append([abs(d.actuator_force[a]) / m.jnt_actfrcrange[j][1] for a, j in knees])
        done = term or trunc
    np.testing.assert_array_equal(d.qpos, ref_q)
    assert rewards == ref_r
    for x, y in zip(obs, ref_obs[1:], strict=True):
        np.testing.assert_array_equal(x[:OBS_SIZE], y)
    load = np.array([o[-2:] for o in obs])
    np.testing.assert_allclose(load, np.array(loads), rtol=1e-5, atol=1e-6)
    assert load.max() <= 1.0 + 1e-6 and load.max() > 0.2


def test_both_optional_actions_act_by_name():
    """With both flags, ``arm`` is component 9 and ``step_gain`` 10 (``action_names``); each alone at 1
    gives the episode of the env with its flag only, state for state."""
    both = make("toro_gym/WalkMixed-v0", arm_reflex=True, dcm_stepping=True, **_OPTIONAL_KW)
    assert both.unwrapped.action_names == action_names(True, True) == (*ACTION_NAMES, "arm", "step_gain")
    assert both.observation_space.shape == (OBS_SIZE + 2,)
    zero = np.zeros(len(ACTION_NAMES), np.float32)
    for flag, one_hot in (("arm_reflex", (1.0, 0.0)), ("dcm_stepping", (0.0, 1.0))):
        _, r, q = _episode(both, np.append(zero, np.float32(one_hot)), 4)
        _, r_one, q_one = _episode(make("toro_gym/WalkMixed-v0", **{flag: True}, **_OPTIONAL_KW),
                                   np.append(zero, np.float32(1.0)), 4)
        np.testing.assert_array_equal(q, q_one)
        assert r == r_one


def test_dcm_stepping_moves_the_footholds_by_the_gain_times_the_dcm_error():
    """The commanded foothold offset is ``round(clip(step_range a_step + K (xi - xi_ref)_xy, +-step_range),
    1 mm)`` with ``K = dcm_step_range a``, the DCM error the previous step's ``info`` reports; ``step_offset``
    in the observation is it over the step ranges. Ranges of 5 mm, so that the clip is reached."""
    env = make("toro_gym/WalkMixed-v0", episode_seconds=4.0, dcm_stepping=True, dcm_step_range=1.5,
               step_range_x=0.005, step_range_y=0.005, challenge={"push_start": 0.5, "push_interval": 1.0})
    u = env.unwrapped
    a = np.zeros(len(u.action_names), np.float32)
    a[u.action_names.index("step_gain")] = 0.8
    a[u.action_names.index("step_x")] = 0.3
    k = 1.5 * float(a[-1])
    _, info = env.reset(seed=3)
    moved = clipped = 0
    for _ in range(150):
        err = (info["dcm"] - info["dcm_ref"])[:2]
        obs, _, term, trunc, info = env.step(a)
        want = np.clip(u.step_range * a[7:9] + k * err, -u.step_range, u.step_range)
        np.testing.assert_allclose(info["step_offset"], np.round(want, 3), atol=1e-12)
        np.testing.assert_allclose(obs[44:46], info["step_offset"] / u.step_range, rtol=1e-6)
        moved += np.abs(info["step_offset"] - np.round(u.step_range * a[7:9], 3)).max() > 0.0015
        clipped += np.isclose(np.abs(info["step_offset"]), u.step_range).any()
        if term or trunc:
            break
    assert moved > 10 and clipped > 0  # the pushes move the DCM off its reference by more than 1 mm


# ---------------------------------------------------------------------------- determinism
def rollout(env: gym.Env, seed: int, n: int) -> list:
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    out = [obs]
    for _ in range(n):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        out += [obs, r, info["dcm"], info["termination_reason"]]
        if term or trunc:
            break
    return out


def test_same_seed_same_trajectory_with_the_challenge_on():
    kw = dict(policy_dt=0.01, challenge={"push_start": 0.1, "push_interval": 0.5})
    a, b = make("toro_gym/WalkMixed-v0", **kw), make("toro_gym/WalkMixed-v0", **kw)
    ra, rb = rollout(a, 7, 30), rollout(b, 7, 30)
    assert len(ra) == len(rb)
    for x, y in zip(ra, rb):
        np.testing.assert_array_equal(x, y)
    cfg_a = a.unwrapped.sim_config
    assert cfg_a == b.unwrapped.sim_config and cfg_a.pushes and cfg_a.joint_noise_pos > 0
    assert cfg_a.sensors.imu.gyro_noise_density > SimConfig().sensors.imu.gyro_noise_density  # scaled up
    np.testing.assert_array_equal(a.unwrapped.loop.model.body_mass, b.unwrapped.loop.model.body_mass)
    rollout(b, 8, 1)
    assert b.unwrapped.sim_config.pushes != cfg_a.pushes  # another seed, other draws


# ---------------------------------------------------------------------------- random actions
def test_5000_random_action_steps_across_all_ids():
    total = 0
    rng = np.random.default_rng(0)
    for k, env_id in enumerate(IDS):
        env = make(env_id, episode_seconds=0.8, policy_dt=0.001)
        n = 5000 // len(IDS) + (1 if k < 5000 % len(IDS) else 0)
        obs, _ = env.reset(seed=k)
        for _ in range(n):
            action = rng.uniform(-1.3, 1.3, len(ACTION_NAMES)).astype(np.float32)
            obs, reward, terminated, truncated, info = env.step(action)
            total += 1
            assert obs.dtype == np.float32 and env.observation_space.contains(obs)
            assert math.isfinite(reward)
            assert reward == pytest.approx(math.fsum(info[f"reward_{t}"] for t in REWARD_TERMS), abs=1e-12)
            assert info["action_clipped"] == int(np.count_nonzero(np.abs(action) > 1.0))
            assert info["error"] == "", info["error"]
            if terminated or truncated:
                obs, _ = env.reset()
        env.close()
    assert total == 5000


# ---------------------------------------------------------------------------- actions, observation, reward
def test_action_sets_the_planner_timing_the_mpc_weights_and_the_footholds():
    env = make(episode_seconds=4.0)
    env.reset(seed=0)
    u = env.unwrapped
    nominal = u.loop.reference.t_ss, u.loop.reference.t_ds
    a = np.array([0.5, -0.5, 1.0, -1.0, 0.25, 0.0, -0.5, 0.5, -1.0], np.float32)
    obs, _, _, _, info = env.step(a)
    ref = u.loop.reference
    # every step is upcoming: each foothold moves by (0.1 * 0.5, -0.05) m (straight walking: world x, y)
    for step, nom in zip(ref.footsteps, ref.nominal_plan.steps):
        # in the plan's heading: the estimated feet's yaw, a few µrad from the world's
        np.testing.assert_allclose(step.pose.pos - nom.pose.pos, [0.05, -0.05, 0.0], atol=1e-6)
    np.testing.assert_allclose(info["step_offset"], [0.05, -0.05])
    np.testing.assert_allclose(obs_block(env, obs, "step_offset"), [0.5, -1.0], atol=1e-6)
    # at t = 0.02 s every step is still upcoming
    assert ref.t_ss == pytest.approx([0.7 * 1.15] * len(nominal[0]), abs=0.5e-3)
    assert ref.t_ds == pytest.approx([0.3 * 0.85] * len(nominal[1]), abs=0.5e-3)
    cfg = u.loop.cfg.mpc
    base = dict(cop=cfg.w_cop, com=cfg.w_com, linmom=cfg.w_linmom, angmom=cfg.w_angmom, effort=cfg.w_effort)
    weights = u.loop.mpc.mpc.weights
    for g, x in zip(WEIGHT_GROUPS, a[2:7]):
        assert weights[g] == pytest.approx(base[g] * 10.0 ** float(x), rel=1e-6)
    np.testing.assert_allclose(obs_block(env, obs, "weights"), a[2:7], atol=1e-6)
    np.testing.assert_allclose(obs_block(env, obs, "timing"), a[:2], atol=1e-3 / (0.3 * 0.3))
    np.testing.assert_array_equal(obs_block(env, obs, "prev_action"), a)
    env.step(np.zeros(len(ACTION_NAMES), np.float32))  # back to the nominal timing, weights 1
    assert u.loop.mpc.mpc.weights == pytest.approx(base)
    assert info_timing(u) == pytest.approx((0.7, 0.3))
    for step, nom in zip(ref.footsteps, ref.nominal_plan.steps):
        assert step.pose == nom.pose


@pytest.mark.parametrize("retime", [False, True])
def test_retime_swing_cuts_the_swing_in_the_air_short(retime):
    """With ``retime_swing`` a shorter t_ss mid-swing brings the touchdown of the swing in the air
    forward (lift-off + t_ss); without it only the steps that have not started change."""
    env = make(episode_seconds=4.0, retime_swing=retime)
    env.reset(seed=0)
    u = env.unwrapped
    zero = np.zeros(len(ACTION_NAMES), np.float32)
    lo, td, k = u.loop.reference.single_support_intervals()[1]
    while u.loop.t < lo + 0.2:
        env.step(zero)
    a = zero.copy()
    a[0] = -1.0  # t_ss = 0.7 s * 0.7 = 0.49 s
    _, _, terminated, _, _ = env.step(a)
    assert not terminated
    _, td_new, _ = u.loop.reference.single_support_intervals()[1]
    assert td_new == pytest.approx(lo + 0.49 if retime else td, abs=1e-9)
    landed = False
    while u.loop.t < td_new + 0.1:  # the foot lands on time (it may bounce once on the estimator)
        _, _, terminated, _, info = env.step(a)
        assert not terminated
        landed |= info["contact_left"] and info["contact_right"]
    assert landed


def info_timing(u: WalkEnv) -> tuple[float, float]:
    return u.loop.commanded_timing


def test_standing_observation_obeys_statics():
    env = make()
    obs, info = env.reset(seed=0)
    assert obs.shape == (OBS_SIZE,)
    for _ in range(15):  # 0.3 s: settled in the initial double support (1 s)
        obs, _, _, _, info = env.step(np.zeros(len(ACTION_NAMES), np.float32))
    np.testing.assert_allclose(obs_block(env, obs, "gravity_torso"), [0, 0, -1], atol=0.02)
    fz = obs_block(env, obs, "wrench_left")[2] + obs_block(env, obs, "wrench_right")[2]
    assert fz == pytest.approx(1.0, abs=0.05)  # the soles carry m g
    np.testing.assert_array_equal(obs_block(env, obs, "contact"), [1, 1])
    assert info["contact_left"] and info["contact_right"] and not info["fell"]
    assert info["wrench_left"][2] + info["wrench_right"][2] == pytest.approx(TOTAL_MASS * GRAVITY, rel=0.05)


def test_reward_terms_against_the_per_tick_log():
    env = make(episode_seconds=3.0, record=True, policy_dt=0.05)
    env.reset(seed=0)
    u = env.unwrapped
    rng = np.random.default_rng(1)
    w = u.reward_weights
    for _ in range(40):
        k0 = u.recorder.k
        x0 = float(u.loop.data.subtree_com[u.loop.pelvis_id][0])
        _, reward, term, trunc, info = env.step(rng.uniform(-0.5, 0.5, len(ACTION_NAMES)).astype(np.float32))
        rec, k1 = u.recorder, u.recorder.k
        seconds = (k1 - k0) * CONTROL_DT
        assert info["reward_alive"] == pytest.approx(w["alive"] * seconds, rel=1e-12)
        e = rec.dcm[k0:k1, :2] - rec.dcm_ref[k0:k1, :2]
        dcm = np.linalg.norm(e, axis=1).sum() * CONTROL_DT / 0.01
        assert info["reward_dcm"] == pytest.approx(-w["dcm"] * dcm, rel=1e-9)
        lo = max(k0 - 1, 0)
        jumps = np.abs(np.diff(rec.tau[lo:k1], axis=0)).max(axis=1)
        assert info["tau_max_jump"] == pytest.approx(jumps.max(), rel=1e-12)
        jump = jumps.sum() * CONTROL_DT / 10.0
        assert info["reward_torque_jump"] == pytest.approx(-w["torque_jump"] * jump)
        dx = float(u.loop.data.subtree_com[u.loop.pelvis_id][0]) - x0
        lo_t, hi_t = u._walk_window
        walking = max(0.0, min(k1, hi_t / CONTROL_DT) - max(k0, lo_t / CONTROL_DT)) * CONTROL_DT
        assert info["reward_progress"] == pytest.approx(w["progress"] * min(dx, u.v_nom * walking) / u.v_nom)
        assert info["reward_energy"] < 0.0
        assert reward == pytest.approx(sum(info[f"reward_{t}"] for t in REWARD_TERMS), abs=1e-12)
        if term or trunc:
            break


def test_knee_load_term_by_hand_and_against_the_per_tick_log(monkeypatch):
    """``rewards.knee_load`` on a hand case, then the env's term against the recorded knee torques
    (the free load lowered to 0.3 so that flat walking pays; weight 2)."""
    load = np.array([[0.5, 0.9], [1.0, 0.2], [0.7, 0.79]])
    assert rewards.knee_load(load) == pytest.approx((0.1 + 0.2) / 0.2 * CONTROL_DT, rel=1e-12)
    monkeypatch.setattr(rewards, "KNEE_LOAD_FREE", 0.3)
    env = make(episode_seconds=2.0, record=True, w_knee_load=2.0)
    env.reset(seed=0)
    u = env.unwrapped
    names = ("left_knee", "right_knee")
    knees = [TORQUE_JOINTS.index(n) for n in names]
    limit = np.array([u.loop.model.jnt_actfrcrange[u.loop.model.joint(n).id][1] for n in names])
    paid = 0.0
    for _ in range(60):
        k0 = u.recorder.k
        _, reward, term, trunc, info = env.step(np.zeros(len(ACTION_NAMES), np.float32))
        excess = np.maximum(np.abs(u.recorder.tau[k0 : u.recorder.k][:, knees] / limit).max(axis=1) - 0.3, 0)
        expected = -2.0 * excess.sum() / 0.7 * CONTROL_DT
        assert info["reward_knee_load"] == pytest.approx(expected, rel=1e-9, abs=1e-15)
        assert reward == pytest.approx(sum(info[f"reward_{t}"] for t in REWARD_TERMS), abs=1e-12)
        paid += info["reward_knee_load"]
    assert paid < 0.0


# ---------------------------------------------------------------------------- episode end
def test_a_hard_push_terminates_with_a_fall():
    push = dict(push_force=1500.0, push_duration=0.3, push_interval=0.2, push_start=0.5,
                terrain_scale=0.0, mass_scale=0.0, friction_scale=0.0, sensor_noise=0.0)
    env = make(challenge=push, episode_seconds=4.0)
    env.reset(seed=0)
    for _ in range(200):
        _, _, terminated, truncated, info = env.step(np.zeros(len(ACTION_NAMES), np.float32))
        if terminated or truncated:
            break
    assert terminated and not truncated
    assert info["termination_reason"] == "fell" and info["fell"]
    assert info["sim_time_s"] < 4.0


def test_simulation_errors_and_divergence_end_the_episode_without_raising():
    env = make()
    env.reset(seed=0)
    u = env.unwrapped

    def broken_tick():
        raise FloatingPointError("synthetic failure")

    u.loop.tick = broken_tick
    _, reward, terminated, _, info = env.step(np.zeros(len(ACTION_NAMES), np.float32))
    assert terminated and info["termination_reason"] == "error" and "synthetic failure" in info["error"]
    assert math.isfinite(reward)
    env.reset(seed=0)
    u.loop.data.qvel[:] = np.nan
    obs, reward, terminated, _, info = env.step(np.zeros(len(ACTION_NAMES), np.float32))
    assert terminated and info["termination_reason"] == "diverged"
    assert np.isfinite(obs).all() and math.isfinite(reward)


def test_truncation_by_time_limit_and_by_episode_seconds():
    env = gym.make("toro_gym/WalkFlat-v0", episode_seconds=2.0, max_episode_steps=3)
    env.reset(seed=0)
    flags = [env.step(np.zeros(len(ACTION_NAMES), np.float32))[3] for _ in range(3)]
    assert flags == [False, False, True]
    env = make(episode_seconds=0.1)
    env.reset(seed=0)
    flags = [env.step(np.zeros(len(ACTION_NAMES), np.float32))[3] for _ in range(5)]
    assert flags == [False] * 4 + [True]


# ---------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("bad", [[np.nan] + [0.0] * 6, [0.0] * 6 + [np.inf], [0.0] * 6])
def test_non_finite_or_misshapen_action_raises(bad):
    env = make()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(np.array(bad, np.float32))


@pytest.mark.parametrize(
    "kwargs,field",
    [
        (dict(terrain="ice"), "terrain"),
        (dict(episode_seconds=0.0), "episode_seconds"),
        (dict(policy_dt=0.0105), "policy_dt"),
        (dict(policy_dt=2.0), "policy_dt"),
        (dict(timing_range=0.95), "timing_range"),
        (dict(weight_decades=-1.0), "weight_decades"),
        (dict(step_range_x=0.3), "step_range_x"),
        (dict(step_range_y=0.07), "step_range_y"),
        (dict(w_dcm=-1.0), "w_dcm"),
        (dict(challenge={"push_force": -5.0}), "push_force"),
        (dict(challenge={"gust": 1.0}), "gust"),
        (dict(challenge="yes"), "challenge"),
        (dict(render_mode="video"), "render_mode"),
        (dict(width=8), "width"),
        (dict(blas_threads=0), "blas_threads"),
        (dict(retime_swing="yes"), "retime_swing"),
        (dict(default_camera_config={"zoom": 2.0}), "zoom.*distance"),
        (dict(arm_reflex="yes"), "arm_reflex"),
        (dict(arm_reflex=True, arm_range=3.0), "arm_range"),
        (dict(dcm_stepping="on"), "dcm_stepping"),
        (dict(dcm_stepping=True, dcm_step_range=-0.5), "dcm_step_range"),
        (dict(default_camera_config={"distance": 0.0}), "distance"),
        (dict(default_camera_config=[("distance", 2.0)]), "default_camera_config"),
        (dict(default_camera_config={"elevation": float("nan")}), "elevation"),
    ],
)
def test_invalid_kwargs_raise_naming_the_argument_and_its_range(kwargs, field):
    with pytest.raises(ValueError, match=field) as err:
        WalkEnv(**kwargs)
    assert "must be" in str(err.value) or "valid" in str(err.value)


# ---------------------------------------------------------------------------- rendering
def test_rgb_array_frames():
    env = make(render_mode="rgb_array", width=96, height=64)
    env.reset(seed=0)
    try:
        frame = env.render()
    except Exception as err:  # no offscreen GL on this machine
        pytest.skip(f"offscreen rendering unavailable: {err}")
    assert frame.shape == (64, 96, 3) and frame.dtype == np.uint8 and frame.std() > 1.0
    env.step(np.zeros(len(ACTION_NAMES), np.float32))
    assert env.render().shape == (64, 96, 3)
    assert env.metadata["render_fps"] == 50
    env.close()
    front = make(render_mode="rgb_array", width=96, height=64,
                 default_camera_config={"azimuth": 180.0, "elevation": -5.0})
    front.reset(seed=0)
    assert front.unwrapped.camera_config == {**CAMERA_DEFAULT, "azimuth": 180.0, "elevation": -5.0}
    assert np.abs(front.render().astype(int) - frame).mean() > 1.0  # another view of the same state
    front.close()


def test_record_video_wrapper(tmp_path):
    pytest.importorskip("moviepy")  # RecordVideo's own dependency (not a project dependency)
    from gymnasium.wrappers import RecordVideo

    env = make(render_mode="rgb_array", width=64, height=48, episode_seconds=0.2)
    env = RecordVideo(env, video_folder=str(tmp_path), episode_trigger=lambda e: True, disable_logger=True)
    env.reset(seed=0)
    try:
        while not any(env.step(np.zeros(len(ACTION_NAMES), np.float32))[2:4]):
            pass
    except Exception as err:
        pytest.skip(f"offscreen rendering unavailable: {err}")
    env.close()
    assert [p.suffix for p in tmp_path.iterdir()] == [".mp4"]


# ---------------------------------------------------------------------------- vector envs
def test_gymnasium_async_vector_env_with_spawn():
    envs = gym.make_vec(
        "toro_gym/WalkFlat-v0", num_envs=2, vectorization_mode="async",
        vector_kwargs={"context": "spawn"}, episode_seconds=1.0, policy_dt=0.01,
    )
    try:
        obs, _ = envs.reset(seed=[0, 1])
        assert obs.shape == (2, OBS_SIZE)
        obs, reward, *_ = envs.step(np.zeros((2, len(ACTION_NAMES)), np.float32))
        assert np.isfinite(obs).all() and np.isfinite(reward).all()
    finally:
        envs.close()


def test_sb3_subproc_vec_env_spawn_and_forkserver_and_async_forkserver(tmp_path):
    pytest.importorskip("stable_baselines3")
    script = textwrap.dedent(
        """
        import numpy as np, gymnasium as gym
        import toro_gym  # registers the ids in every worker too (spawn and forkserver re-import main)
        from toro_gym.envs.walk import ACTION_NAMES, OBS_SIZE
        from stable_baselines3.common.env_util import make_vec_env
        from stable_baselines3.common.vec_env import SubprocVecEnv

        if __name__ == "__main__":
            kw = dict(episode_seconds=1.0, policy_dt=0.01)
            for method in ("spawn", "forkserver"):
                venv = make_vec_env("toro_gym/WalkFlat-v0", n_envs=2, env_kwargs=kw,
                                    vec_env_cls=SubprocVecEnv, vec_env_kwargs=dict(start_method=method))
                obs = venv.reset()
                obs, reward, done, info = venv.step(np.zeros((2, len(ACTION_NAMES)), np.float32))
                assert obs.shape == (2, OBS_SIZE) and np.isfinite(reward).all(), method
                venv.close()
            envs = gym.vector.AsyncVectorEnv(
                [lambda: gym.make("toro_gym/WalkGrass-v0", **kw)] * 2, context="forkserver")
            obs, _ = envs.reset(seed=0)
            envs.step(np.zeros((2, len(ACTION_NAMES)), np.float32))
            envs.close()
            print("vec ok")
        """
    )
    path = tmp_path / "train_like.py"  # a script file, as a training run is: workers re-import it
    path.write_text(script)
    res = subprocess.run([sys.executable, str(path)], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert res.returncode == 0 and "vec ok" in res.stdout, res.stderr[-3000:]


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="no CPU affinity on this platform")
def test_env_factory_pins_each_worker_to_its_core_and_never_the_main_process():
    from toro_gym.envs.vector import EnvFactory, available_cores

    cores = available_cores()
    before = os.sched_getaffinity(0)
    envs = gym.vector.AsyncVectorEnv(
        [EnvFactory("toro_gym/WalkFlat-v0", {"episode_seconds": 1.0}, ignore_sigint=False, core=i)
         for i in range(3)],
        context="forkserver",
    )
    try:
        # the first env, built in this process to read the spaces, left this process's affinity alone
        assert os.sched_getaffinity(0) == before
        pinned = [os.sched_getaffinity(p.pid) for p in envs.processes]
        assert pinned == [{cores[i % len(cores)]} for i in range(3)]
        obs, _ = envs.reset(seed=0)
        envs.step(np.zeros((3, len(ACTION_NAMES)), np.float32))
        assert np.isfinite(obs).all()
    finally:
        envs.close()
