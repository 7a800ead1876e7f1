"""The CoM height offset: ``WalkingReference.replan(com_offset=...)``, ``Command.com_offset`` and the
env's ``com_dz`` action (``com_height_offset=True``).

Ground truths: the DCM identities of eq. (1) along the re-solved reference (xi = c + b c_dot,
xi_dot = (xi - v) / b); its continuity at the replan by finite differences; the final stance's CoM
height against the gait's plus the offset; the simulator's CoM (MuJoCo's subtree centre of mass) in
closed loop; state-for-state equality with the baseline at a zero action.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from toro_gym.command import MAX_COM_OFFSET, Command
from toro_gym.envs.walk import ACTION_NAMES
from toro_gym.scenarios import default_config
from toro_gym.sim import ClosedLoop


def _reference(seconds: float = 8.0):
    return ClosedLoop(default_config("flat", seconds), 0).reference


@pytest.mark.parametrize("dz", [0.04, -0.06])
def test_replan_com_offset_keeps_the_reference_c2_and_carries_the_com_to_the_new_height(dz):
    ref = _reference()
    t0 = ref.single_support_intervals()[2][0] + 0.1  # mid single support
    h = 1e-4
    before = [ref.sample(t).com_pva.copy() for t in (t0 - h, t0)]
    assert ref.replan(t0, com_offset=dz)
    assert ref.com_offset == dz and ref.vrp_height == pytest.approx(ref.config.com_height + dz)
    assert not ref.replan(t0 + 0.01, com_offset=dz)  # the same value again: nothing to do
    after = [ref.sample(t).com_pva.copy() for t in (t0, t0 + h)]
    np.testing.assert_allclose(after[0], before[1], atol=1e-9)  # position, velocity, acceleration at t0
    # C^2: the one-sided differences agree across t0
    vel_left = (before[1][0] - before[0][0]) / h
    vel_right = (after[1][0] - after[0][0]) / h
    acc_left = (before[1][1] - before[0][1]) / h
    acc_right = (after[1][1] - after[0][1]) / h
    np.testing.assert_allclose(vel_left, vel_right, atol=1e-3)
    np.testing.assert_allclose(acc_left, acc_right, atol=5e-2)
    # eq. (1) along the new reference, and the final stance at the new height
    for t in np.linspace(t0, ref.duration, 23):
        s = ref.sample(t)
        np.testing.assert_allclose(s.dcm, s.com_pos + ref.b * s.com_vel, atol=1e-9)
        np.testing.assert_allclose(s.dcm_vel, (s.dcm - s.vrp) / ref.b, atol=1e-6)
    end = ref.sample(ref.duration)
    feet_z = 0.5 * (end.foot_pos[0, 2] + end.foot_pos[1, 2])
    assert end.com_pos[2] == pytest.approx(feet_z + ref.config.com_height + dz, abs=1e-3)
    times, knots = ref.nominal_vrp_knots
    later = times > t0 + 1.0
    assert np.allclose(knots[later, 2], ref.config.com_height + dz, atol=1e-9)  # flat ground: feet at z = 0


def test_com_offset_is_validated_by_name():
    with pytest.raises(ValueError, match=r"Command\.com_offset"):
        Command(com_offset=MAX_COM_OFFSET + 0.01)
    with pytest.raises(ValueError, match=r"replan\.com_offset"):
        _reference().replan(1.0, com_offset=1.0)
    with pytest.raises(ValueError, match=r"WalkEnv\.com_height_range"):
        gym.make("toro_gym/WalkFlat-v0", com_height_offset=True, com_height_range=0.5)


def _episode(env: gym.Env, action: np.ndarray) -> tuple[np.ndarray, list[float]]:
    env.reset(seed=0)
    loop, heights, done = env.unwrapped.loop, [], False
    while not done:
        _, _, terminated, truncated, _ = env.step(action)
        heights.append(float(loop.data.subtree_com[1][2]))  # the simulator's CoM
        done = terminated or truncated
    return loop.data.qpos.copy(), heights


def test_com_dz_zero_is_the_baseline_state_for_state_and_one_lifts_the_robot():
    kw = dict(episode_seconds=6.0, disable_env_checker=True)
    zero = np.zeros(len(ACTION_NAMES), np.float32)
    ref_q, ref_z = _episode(gym.make("toro_gym/WalkFlat-v0", **kw), zero)
    env = gym.make("toro_gym/WalkFlat-v0", com_height_offset=True, **kw)
    assert env.unwrapped.action_names == (*ACTION_NAMES, "com_dz")
    q, _ = _episode(env, np.append(zero, np.float32(0.0)))
    np.testing.assert_array_equal(q, ref_q)
    _, z = _episode(env, np.append(zero, np.float32(1.0)))  # + com_height_range = 5 cm from the start
    lift = np.mean(z[-100:]) - np.mean(ref_z[-100:])  # the last 2 s
    assert lift == pytest.approx(0.05, abs=0.01)
