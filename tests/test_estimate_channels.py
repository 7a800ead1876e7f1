"""studies.estimate_channels: a channel from the truth is exactly the truth's, the rest the estimate's."""

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import toro_gym  # noqa: F401  (registers the ids gym.make uses)
from studies.estimate_channels import _with_truth


@pytest.mark.parametrize("channel", ["height", "velocity", "velocity_z", "velocity_xy"])
def test_the_channel_is_the_truths_and_nothing_else_changes(channel):
    env = gym.make("toro_gym/WalkFlat-v0")
    env.reset(seed=0)
    env.step(np.zeros(env.action_space.shape, np.float32))
    loop = env.unwrapped.loop
    q, v = loop.q.copy(), loop.v.copy()
    _with_truth(loop, channel)
    a, dv = loop.bridge.qadr0, loop.bridge.dadr0
    x, y, z, w = loop.q[3:7]
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, np.array([w, x, y, z]))
    R = R.reshape(3, 3)
    truth_v, est_v, got = loop.data.qvel[dv:dv + 3], R @ v[0:3], R @ loop.v[0:3]
    keep = {"height": [], "velocity": [0, 1, 2], "velocity_z": [2], "velocity_xy": [0, 1]}[channel]
    for i in range(3):
        np.testing.assert_allclose(got[i], truth_v[i] if i in keep else est_v[i], atol=1e-12)
    assert not np.allclose(est_v, truth_v, atol=1e-6)  # the estimate is not the truth to begin with
    np.testing.assert_array_equal(loop.q[3:], q[3:])
    np.testing.assert_array_equal(loop.v[3:], v[3:])
    assert loop.q[2] == (loop.data.qpos[a + 2] if channel == "height" else q[2])
    np.testing.assert_array_equal(loop.q[0:2], q[0:2])


def test_an_episode_leaves_the_loop_as_it_found_it(monkeypatch):
    """Episodes run one after another in a worker: each channel's patch is undone after its episode."""
    from studies import estimate_channels
    from toro_gym import sim

    original = sim.ClosedLoop.read_state
    monkeypatch.setattr(estimate_channels, "_episode", lambda task: {"seen": sim.ClosedLoop.read_state})
    got = estimate_channels.run_episode({"channel": "height"})
    assert got["seen"] is not original and sim.ClosedLoop.read_state is original
    assert estimate_channels.run_episode({"channel": "estimate"})["seen"] is original
