"""studies.action_spread: a policy at its start has no spread; a moved one has; range-0 components are
the inert ones.

Ground truths: a zeroed output layer gives ``init_action`` for every observation (the spread is 0), and
``timing_range = 0`` makes ``t_ss`` and ``t_ds`` the two inert components (the env's ``action_ranges``).
"""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from studies import action_spread  # imports train.ppo (torch) only inside its episodes

ppo = pytest.importorskip("train.ppo", reason="needs the [train] extra (torch, stable-baselines3)")

ENV = {"episode_seconds": 1.0, "policy_dt": 0.005, "timing_range": 0.0}
START = (0.5, 0.0, 0.0, 0.25, 0.0, 0.0, 0.0, -0.5, 0.0)


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    """A 256-step run whose learning rate (1e-12) leaves the zeroed output layer where it started."""
    out = tmp_path_factory.mktemp("spread") / "run"
    ppo.train(ppo.TrainConfig(env_id="toro_gym/WalkFlat-v0", env_kwargs=ENV, out=out, total_timesteps=256,
                              n_envs=1, vec_env="dummy", n_steps=256, batch_size=64, n_epochs=1,
                              learning_rate=1e-12, init_action=START, eval_freq=0, checkpoint_freq=0,
                              progress_bar=False, verbose=0))
    return out


def test_a_policy_at_its_start_has_no_spread_and_the_range_zero_components_are_inert(run_folder):
    out = action_spread.run(run_folder / "model.zip", [0], "toro_gym/WalkFlat-v0", seconds=0.5, workers=1)
    comps = out["components"]
    assert list(comps)[:2] == ["t_ss", "t_ds"] and comps["t_ss"]["range"] == comps["t_ds"]["range"] == 0.0
    assert out["inert"]["n"] == 2 and out["acting"]["n"] == len(START) - 2
    for c in comps.values():
        assert c["sd"] < 1e-6 and c["max_abs"] < 1e-6
    assert out["episodes"] == [{"seed": 0, "fell": False, "t": pytest.approx(0.5)}]


def test_a_moved_output_layer_spreads_every_component(run_folder, tmp_path):
    import torch

    moved = tmp_path / "moved"
    shutil.copytree(run_folder, moved)
    model = ppo.PPO.load(moved / "model.zip")
    with torch.no_grad():
        model.policy.action_net.weight.normal_(0.0, 0.1, generator=torch.Generator().manual_seed(0))
    model.save(moved / "model.zip")
    out = action_spread.run(moved / "model.zip", [0], "toro_gym/WalkFlat-v0", seconds=0.5, workers=1)
    sd = np.array([c["sd"] for c in out["components"].values()])
    assert sd.min() > 1e-3
    assert out["inert"]["sd_max"] == pytest.approx(max(sd[:2])) and out["acting"]["sd_min"] == pytest.approx(
        min(sd[2:]))


def test_bad_input_names_the_option(tmp_path, capsys):
    with pytest.raises(SystemExit):
        action_spread.main(["--policy", str(tmp_path / "none.zip"), "--seeds", "1"])
    assert "no such file" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        action_spread.main(["--policy", str(tmp_path / "none.zip"), "--seeds", "5-1"])
    assert "LAST must be at least FIRST" in capsys.readouterr().err
