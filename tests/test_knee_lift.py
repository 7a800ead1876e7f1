"""The knee lift: the rule (``toro_gym.rules.knee_lift``), the env's ``lift_gain`` action and the study
``studies.knee_lift``.

Ground truths: the knee load against MuJoCo's actuator force over its ``actfrcrange``; the rule's
offset by hand on arbitrary loads and gains (hypothesis); state-for-state equality with the baseline at
gain 0; the simulator's CoM height with the lift acting; the ``rules`` kind's episode of
``eval.compare`` to the bit.
"""

from __future__ import annotations

from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from eval.compare import RULES_ENV_KWARGS, kind_action
from studies import knee_lift as study
from toro_gym.command import MAX_COM_OFFSET, Command
from toro_gym.envs.walk import ACTION_NAMES
from toro_gym.rules import KNEE_JOINTS, KneeLiftConfig, knee_lift, knee_load
from toro_gym.scenarios import default_config
from toro_gym.sim import ClosedLoop

_LIMIT = 180.0


def _state(tau_left: float, tau_right: float) -> SimpleNamespace:
    """The parts of ``LoopState`` the rule reads, with a third joint that is not a knee."""
    return SimpleNamespace(joint_names=("left_hip", *KNEE_JOINTS), tau=np.array([500.0, tau_left, tau_right]),
                           tau_limit=np.array([600.0, _LIMIT, _LIMIT]))


def test_knee_load_is_mujocos_knee_actuator_force_over_its_range():
    loop = ClosedLoop(default_config("flat", 3.0), 0)
    m, d = loop.model, loop.data
    ids = [m.actuator(n).id for n in KNEE_JOINTS]
    limits = np.array([m.jnt_actfrcrange[m.joint(n).id][1] for n in KNEE_JOINTS])
    peak = 0.0
    for _ in range(1500):
        loop.tick()
        truth = np.abs(d.actuator_force[ids]) / limits
        np.testing.assert_allclose(knee_load(loop.state), truth, rtol=1e-9, atol=1e-12)
        peak = max(peak, float(truth.max()))
    assert 0.05 < peak < 1.0  # standing and walking load the knees, short of the limit


@given(st.floats(-200.0, 200.0), st.floats(-200.0, 200.0), st.floats(-2.0, 2.0), st.floats(-0.1, 0.1))
def test_the_offset_by_hand(tau_left, tau_right, gain, offset):
    cfg = KneeLiftConfig()
    load = max(abs(tau_left), abs(tau_right)) / _LIMIT
    ramp = min(1.0, max(0.0, (load - cfg.load_on) / (1.0 - cfg.load_on)))
    expected = min(MAX_COM_OFFSET, max(-MAX_COM_OFFSET, offset + gain * cfg.lift * ramp))
    out = knee_lift(_state(tau_left, tau_right), Command(com_offset=offset, t_ss=0.8), gain, cfg)
    assert out.com_offset == pytest.approx(expected, abs=1e-15)
    assert out.t_ss == 0.8  # nothing else changes


def test_the_lift_ramps_from_load_on_to_full_at_the_limit_and_gain_zero_is_the_command_itself():
    cfg = KneeLiftConfig(load_on=0.5, lift=0.08)
    loads = (0.4, 0.5, 0.75, 1.0)
    lifted = [knee_lift(_state(0.0, -f * _LIMIT), Command(), 1.0, cfg).com_offset for f in loads]
    assert lifted == pytest.approx([0.0, 0.0, 0.04, 0.08])
    cmd = Command(com_offset=0.02)
    assert knee_lift(_state(_LIMIT, _LIMIT), cmd, 0.0) is cmd


@pytest.mark.parametrize("field, value", [("load_on", 1.0), ("load_on", -0.1), ("lift", 0.2)])
def test_config_is_validated_by_name(field, value):
    with pytest.raises(ValueError, match=field):
        KneeLiftConfig(**{field: value})


def _episode(env: gym.Env, action: np.ndarray) -> tuple[np.ndarray, list[float], list[float]]:
    env.reset(seed=0)
    loop, heights, offsets, done = env.unwrapped.loop, [], [], False
    while not done:
        _, _, terminated, truncated, _ = env.step(action)
        heights.append(float(loop.data.subtree_com[1][2]))  # the simulator's CoM
        offsets.append(loop.commanded_com_offset)
        done = terminated or truncated
    return loop.data.qpos.copy(), heights, offsets


def test_lift_gain_zero_is_the_baseline_state_for_state_and_a_gain_lifts_the_com():
    """Gain 0 reproduces the baseline's final state exactly; with ``load_on`` lowered to 0 (so that the
    knees' load on flat ground, about 0.2 standing, lifts) gain 2 raises the plan's CoM and the
    simulator's follows it (by no more than the largest offset commanded)."""
    kw = dict(episode_seconds=4.0, disable_env_checker=True)
    zero = np.zeros(len(ACTION_NAMES), np.float32)
    ref_q, ref_z, _ = _episode(gym.make("toro_gym/WalkFlat-v0", **kw), zero)
    env = gym.make("toro_gym/WalkFlat-v0", knee_lift=True, knee_lift_range=2.0, **kw)
    assert env.unwrapped.action_names == (*ACTION_NAMES, "lift_gain")
    q, _, offsets = _episode(env, np.append(zero, np.float32(0.0)))
    np.testing.assert_array_equal(q, ref_q)
    assert not any(offsets)
    env.unwrapped.knee_lift_config = KneeLiftConfig(load_on=0.0)
    _, z, offsets = _episode(env, np.append(zero, np.float32(1.0)))
    lifted = np.mean(z[-50:]) - np.mean(ref_z[-50:])  # the simulator's CoM over the last second
    assert min(offsets[10:]) > 0.0 and 0.02 < lifted < max(offsets) + 0.005


def test_the_study_at_gain_one_is_the_rules_kind_and_without_rules_at_zero_the_baseline():
    def distance(kwargs: dict, action_of) -> float:
        env = gym.make(study.ENV_ID, **kwargs, episode_seconds=1.5)
        a = action_of(env)
        env.reset(seed=3)
        done = False
        while not done:
            _, _, term, trunc, info = env.step(a)
            done = term or trunc
        return info["distance_m"]

    rules = distance(RULES_ENV_KWARGS, lambda env: kind_action("rules", env))
    baseline = distance({}, lambda env: np.zeros(env.action_space.shape, np.float32))
    got = study.run_episode(dict(seed=3, gain=1.0, rules=True, seconds=1.5))
    assert got["distance_m"] == rules
    got = study.run_episode(dict(seed=3, gain=0.0, rules=False, seconds=1.5))
    assert got["distance_m"] == baseline and got["dz_mean_m"] == 0.0


@pytest.mark.parametrize("args, name", [(["--gain", "1.5"], "gains"), (["--seeds", "5-3"], "--seeds")])
def test_bad_input_exits_naming_the_option(args, name, capsys):
    argv = ["--seeds", "1-2", *args] if args[0] != "--seeds" else args
    with pytest.raises(SystemExit) as err:
        study.main(argv)
    assert err.value.code == 2 and name in capsys.readouterr().err
