"""studies.knee_lift: the rule's action by hand, its zero gain is the rules' episode, bad input is refused."""

from __future__ import annotations

import numpy as np
import pytest

from studies import knee_lift


@pytest.mark.parametrize("load, gain, expected", [
    ((0.2, 0.69), 1.0, 0.0), ((0.85, 0.1), 1.0, 0.5), ((0.4, 1.0), 0.5, 0.5), ((1.0, 1.0), 1.0, 1.0),
])
def test_lift_action_by_hand(load, gain, expected):
    assert knee_lift.lift_action(np.array(load), gain) == pytest.approx(expected, abs=1e-12)


def test_zero_gain_is_the_rules_episode_and_a_gain_lifts(monkeypatch):
    """Gain 0 on a short episode is the rules kind's episode of eval.compare (the distance walked, to the
    bit); with the load threshold lowered to 0.1 (so that walking on flat ground lifts) gain 1 differs."""
    import gymnasium as gym

    from eval.compare import RULES_ENV_KWARGS

    env = gym.make(knee_lift.ENV_ID, **RULES_ENV_KWARGS, episode_seconds=1.5)
    names = env.unwrapped.action_names
    a = np.zeros(len(names), np.float32)
    a[[names.index("arm"), names.index("step_gain")]] = 1.0
    env.reset(seed=3)
    done = False
    while not done:
        _, _, term, trunc, info = env.step(a)
        done = term or trunc
    episode = knee_lift.run_episode(dict(seed=3, gain=0.0, lift=0.1, rules=True, seconds=1.5))
    assert episode["distance_m"] == info["distance_m"] and episode["dz_mean_m"] == 0.0
    monkeypatch.setattr(knee_lift, "LOAD_ON", 0.1)
    lifted = knee_lift.run_episode(dict(seed=3, gain=1.0, lift=0.1, rules=True, seconds=1.5))
    assert lifted["distance_m"] != info["distance_m"] and lifted["dz_mean_m"] > 0.0


@pytest.mark.parametrize("args, name", [(["--lift", "0.2"], "lift"), (["--gain", "1.5"], "gains"),
                                        (["--seeds", "5-3"], "--seeds")])
def test_bad_input_exits_naming_the_option(args, name, capsys):
    argv = ["--seeds", "1-2", *args] if args[0] != "--seeds" else args
    with pytest.raises(SystemExit) as err:
        knee_lift.main(argv)
    assert err.value.code == 2 and name in capsys.readouterr().err
