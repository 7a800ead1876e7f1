"""train/ppo.py: the CLI, the saved run (model, VecNormalize, config, TensorBoard), resume, Ctrl-C, rl_zoo3.

Ground truths: the step counter and VecNormalize's observation count (one per env per step, plus the
reset observations) across a resumed run; the files a reader finds after SIGINT; the policy's output
for a zeroed last layer (exactly the zero residual). Training runs are tiny (1-s episodes at a 5 ms
env step) and go through ``python -m train.ppo`` in a subprocess, as a user runs them.
"""

from __future__ import annotations

import ast
import inspect
import json
import math
import os
import pickle
import re
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml

from toro_gym.envs.vector import make_kwargs
from toro_gym.envs.walk import WalkEnv

ppo = pytest.importorskip("train.ppo", reason="needs the [train] extra (torch, stable-baselines3)")

ROOT = Path(__file__).resolve().parents[1]
TINY_ENV = {"episode_seconds": 1.0, "policy_dt": 0.005}
TINY = ["--env-id", "toro_gym/WalkFlat-v0", "--env-kwargs", json.dumps(TINY_ENV), "--n-envs", "2",
        "--n-steps", "512", "--batch-size", "256", "--n-epochs", "2", "--no-progress-bar"]


def run_train(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "train.ppo", *args]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout)
    assert res.returncode in (0, 130), res.stdout[-3000:] + res.stderr[-3000:]
    return res


def obs_count(stats: Path) -> float:
    with open(stats, "rb") as f:
        return float(pickle.load(f).obs_rms.count)


def tb_scalars(folder: Path) -> dict[str, list[tuple[int, float]]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    out: dict[str, list[tuple[int, float]]] = {}
    tensors: set[str] = set()
    for f in sorted(folder.glob("events.out.tfevents.*")):
        ea = EventAccumulator(str(f))
        ea.Reload()
        for tag in ea.Tags()["scalars"]:
            out.setdefault(tag, []).extend((e.step, e.value) for e in ea.Scalars(tag))
        tensors |= set(ea.Tags()["tensors"])
    out["_tensors"] = sorted(tensors)
    return out


# ---------------------------------------------------------------------------- config and CLI
EXAMPLE = (  # docs/training.md's run of the shipped policy
    "--env-id toro_gym/WalkMixed-v0 --out runs/mixed_arm_dcm --total-timesteps 300000 --n-envs 4 "
    "--n-steps 512 --seed 0 --gamma 0.995 --log-std-init -1.6 --eval-freq 100000 --eval-episodes 4 "
    "--checkpoint-freq 50000 --no-progress-bar --env-kwargs '{\"arm_reflex\": true, \"arm_range\": 1.25, "
    "\"dcm_stepping\": true, \"dcm_step_range\": 1.25, \"timing_range\": 0.1, \"weight_decades\": 0.5, "
    "\"step_range_x\": 0.2, \"step_range_y\": 0.06}' --init-action 0 0 0 0 0 0 0 0 0 0.8 0.8"
)


def field_docs(cls: type) -> dict[str, str]:
    """The docstring below each field of a dataclass (from its source), whitespace collapsed."""
    body = ast.parse(inspect.getsource(cls)).body[0].body
    return {node.target.id: " ".join(nxt.value.value.split()) for node, nxt in zip(body, body[1:])
            if isinstance(node, ast.AnnAssign) and isinstance(nxt, ast.Expr)
            and isinstance(nxt.value, ast.Constant) and isinstance(nxt.value.value, str)}


def cli_exit(argv: list[str], capsys, monkeypatch) -> tuple[int, str]:
    """(exit status, stdout + stderr with tyro's box drawing removed and whitespace collapsed) of a
    command line that ends the parse (--help, an error)."""
    monkeypatch.setenv("COLUMNS", "400")  # tyro wraps its boxes to the terminal's width
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        ppo.config_from_args(argv)
    text = "".join(capsys.readouterr())
    return exc.value.code, " ".join(re.sub("[\u2500-\u257f]", " ", text).split())


def test_every_field_has_a_docstring_shown_as_help(capsys, monkeypatch):
    docs = field_docs(ppo.TrainConfig)
    names = [f.name for f in ppo.dataclasses.fields(ppo.TrainConfig)]
    assert set(docs) == set(names)
    code, help_text = cli_exit(["--help"], capsys, monkeypatch)
    assert code == 0 and help_text.startswith("usage: python -m train.ppo")
    for name in names:
        assert "--" + name.replace("_", "-") in help_text
        assert docs[name] in help_text, name
    for flag in ("--no-progress-bar", "--use-sde, --no-use-sde", "--env-kwargs JSON",
                 "--target-kl FLOAT|none", "(default: toro_gym/WalkMixed-v0)", "(default: 64 64)",
                 "(default: '{}')"):
        assert flag in help_text, flag


def test_the_cli_parses_every_kind_of_field_and_round_trips():
    cfg = ppo.config_from_args([
        "--net-arch", "32", "16", "--target-kl", "none", "--no-progress-bar", "--env-kwargs",
        '{"episode_seconds": 5, "challenge": {"push_force": 10.0}}', "--total-timesteps", "4096",
        "--activation", "relu", "--use-sde", "--sde-sample-freq", "4", "--out", "runs/x", "--vec-env=dummy",
        "--init-action", *"0.5 1 0 0 -0.25 0 0 0 -1".split(),
    ])
    assert cfg.net_arch == (32, 16) and cfg.target_kl is None and cfg.progress_bar is False
    assert cfg.init_action == (0.5, 1, 0, 0, -0.25, 0, 0, 0, -1)
    assert cfg.env_kwargs == {"episode_seconds": 5, "challenge": {"push_force": 10.0}}
    assert cfg.total_timesteps == 4096 and cfg.activation == "relu" and cfg.out == Path("runs/x")
    assert cfg.use_sde is True and cfg.sde_sample_freq == 4 and cfg.vec_env == "dummy"
    assert cfg.learning_rate == ppo.TrainConfig().learning_rate  # not given: the default
    assert ppo.TrainConfig.from_json(json.loads(json.dumps(cfg.to_json()))) == cfg
    assert ppo.config_from_args([]) == ppo.TrainConfig()
    assert ppo.config_from_args(["--target-kl", "None"]).target_kl is None
    assert ppo.config_from_args(["--target-kl", "0.05"]).target_kl == 0.05
    assert ppo.config_from_args(["--no-zero-init-action", "--no-norm-obs"]).norm_obs is False
    assert ppo.config_from_args(["--progress-bar", "--no-progress-bar"]).progress_bar is False  # last wins


def test_the_documented_command_line_parses():
    cfg = ppo.config_from_args(shlex.split(EXAMPLE))
    assert cfg == ppo.TrainConfig(
        env_id="toro_gym/WalkMixed-v0", out=Path("runs/mixed_arm_dcm"), total_timesteps=300_000, n_envs=4,
        n_steps=512, seed=0, gamma=0.995, log_std_init=-1.6, eval_freq=100_000, eval_episodes=4,
        checkpoint_freq=50_000, progress_bar=False,
        env_kwargs={"arm_reflex": True, "arm_range": 1.25, "dcm_stepping": True, "dcm_step_range": 1.25,
                    "timing_range": 0.1, "weight_decades": 0.5, "step_range_x": 0.2, "step_range_y": 0.06},
        init_action=(0.0,) * 9 + (0.8, 0.8),
    )


@pytest.mark.parametrize("argv, field", [
    (["--gamma", "1.5"], r"gamma = 1\.5: must be in \(0, 1\]"), (["--env-id", "NoSuchEnv-v9"], "env_id"),
    (["--activation", "gelu"], "activation"), (["--net-arch", "0"], "net_arch"),
    (["--vec-env", "ray"], "vec_env"), (["--log-std-init", "5"], "log_std_init"),
    (["--init-action", "1", "1"], "init_action"), (["--sde-sample-freq", "-2"], "sde_sample_freq"),
    (["--sde-sample-freq", "0"], "sde_sample_freq"),
    (["--algo", "a2c"], "algo"),
    (["--init-action", *"1.5 0 0 0 0 0 0 0 0".split()], "init_action"),
    (["--init-action", *"1 1 0 0 0 0 0 0 0".split(), "--no-zero-init-action"], "init_action"),
    (["--head-decay", "1.5"], "head_decay"), (["--head-decay", "0.1", "--no-zero-init-action"], "head_decay"),
    (["--env-kwargs", '{"arm_reflex": true, "dcm_stepping": true}',
      "--init-action", *"0 0 0 0 0 0 0 0 0 1".split()], "init_action has 10 values: .* 11"),
    (["--action-log-std", '{"arm": -1}'], r"action_log_std: \['arm'\] are not .*valid: t_ss, t_ds"),
    (["--action-log-std", '{"t_ss": 3}'], r"action_log_std\['t_ss'\] = 3"),
    (["--head-decay", "0.1", "--head-decay-skip", "t_land"], r"head_decay_skip: \['t_land'\] are not"),
    (["--head-decay-skip", "t_ss"], "head_decay_skip = .*needs head_decay > 0"),
])
def test_invalid_options_name_the_field(argv, field, capsys, monkeypatch):
    """TrainConfig raises the ValueError; at the command line it is an error message, status 2."""
    code, text = cli_exit(argv, capsys, monkeypatch)
    assert code == 2 and re.search(rf"TrainConfig\.{field}", text), text
    assert "Traceback" not in text


def test_a_bad_value_raises_the_fields_value_error_and_the_cli_prints_it():
    with pytest.raises(ValueError, match=r"TrainConfig\.gamma = 1\.5: must be in \(0, 1\]"):
        ppo.TrainConfig(gamma=1.5)
    res = subprocess.run([sys.executable, "-m", "train.ppo", "--n-steps", "1"], cwd=ROOT, capture_output=True,
                         text=True, timeout=120, env={**os.environ, "COLUMNS": "400"})
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert "TrainConfig.n_steps = 1: must be in [2, 1e+07]" in res.stderr


@pytest.mark.parametrize("argv, message", [
    (["--env-kwargs", "[1]"], "--env-kwargs: '[1]' is not a JSON object"),
    (["--env-kwargs", "{episode_seconds: 5}"], "--env-kwargs: Expecting property name"),
    (["--n-steps", "2.5"], "--n-steps"), (["--target-kl", "never"], "--target-kl"),
    (["--no-such-option", "1"], "Unrecognized options: --no-such-option"),
])
def test_unparsable_options_are_refused(argv, message, capsys, monkeypatch):
    code, text = cli_exit(argv, capsys, monkeypatch)
    assert code == 2 and message in text, text


def test_init_action_takes_one_value_per_component_of_the_env_flags():
    cfg = ppo.config_from_args(["--env-kwargs", '{"dcm_stepping": true}', "--init-action",
                                *"0 0 0 0 0 0 0 0 0 0.8".split()])
    assert cfg.init_action[-1] == 0.8  # step_gain: 10 components without arm


def test_resume_reads_the_saved_config_and_the_options_typed_override_it(tmp_path, capsys, monkeypatch):
    saved = ppo.TrainConfig(env_id="toro_gym/WalkFlat-v0", env_kwargs={"dcm_stepping": True}, out=tmp_path,
                            n_steps=512, net_arch=(8,), target_kl=None, progress_bar=False,
                            init_action=(0.0,) * 9 + (0.5,), total_timesteps=2048)
    (tmp_path / ppo.CONFIG_FILE).write_text(json.dumps(saved.to_json()))
    # an option not typed keeps its saved value, also where the saved value is not the default
    cfg = ppo.config_from_args(["--out", str(tmp_path), "--resume", "--total-timesteps", "4096",
                                "--progress-bar", "--target-kl", "0.02"])
    assert cfg == ppo.dataclasses.replace(saved, resume=True, total_timesteps=4096, progress_bar=True,
                                          target_kl=0.02)
    # a typed frozen field reaches the config (train() then refuses it: tested with a real run below)
    assert ppo.config_from_args([f"--out={tmp_path}", "--resume", "--net-arch", "16"]).net_arch == (16,)
    # --help with --resume shows the saved values as the defaults
    code, help_text = cli_exit(["--resume", "--out", str(tmp_path), "--help"], capsys, monkeypatch)
    assert code == 0 and "(default: 512)" in help_text
    assert '(default: \'{"dcm_stepping": true}\')' in help_text
    # without --resume (or with --no-resume last) the saved config is not read
    assert ppo.config_from_args(["--out", str(tmp_path)]) == ppo.TrainConfig(out=tmp_path)
    assert ppo.config_from_args(["--out", str(tmp_path), "--resume", "--no-resume"]) == ppo.TrainConfig(
        out=tmp_path)
    # --resume without a config.json: the defaults (train() then finds no checkpoint)
    empty = tmp_path / "empty"
    assert ppo.config_from_args(["--out", str(empty), "--resume"]) == ppo.TrainConfig(out=empty, resume=True)


def test_integer_fields_reject_floats_from_json():
    with pytest.raises(ValueError, match=r"TrainConfig\.n_steps = 1000\.0: must be an integer"):
        ppo.TrainConfig.from_json({"n_steps": 1000.0})


def test_rl_zoo3_hyperparameters_are_the_script_defaults():
    """ppo.yml (rl_zoo3's format) and TrainConfig's defaults describe the same run, for every id."""
    import toro_gym

    hp = yaml.safe_load((ROOT / "train/hyperparams/ppo.yml").read_text())
    assert set(hp) == set(toro_gym.ENV_IDS)
    d = ppo.TrainConfig()
    for env_id, h in hp.items():
        assert {k: h[k] for k in ppo.ppo_kwargs(d)} == ppo.ppo_kwargs(d), env_id
        assert h["normalize"] == dict(norm_obs=d.norm_obs, norm_reward=d.norm_reward, clip_obs=d.clip_obs)
        assert eval(h["policy_kwargs"], {"nn": ppo.torch.nn}) == ppo.policy_kwargs(d)
        assert h["policy"] == "MlpPolicy" and h["n_timesteps"] == d.total_timesteps
        assert "train.ppo.ResidualInitCallback" in h["callback"]


def test_episode_seconds_lengthen_the_time_limit():
    kw = make_kwargs({"episode_seconds": 30.0})
    env = gym.make("toro_gym/WalkFlat-v0", **kw)
    assert env.spec.max_episode_steps * env.unwrapped.policy_dt == pytest.approx(30.0)
    for seconds in (0.0123, 0.015):  # not and exactly a multiple of policy_dt
        kw = make_kwargs({"episode_seconds": seconds, "policy_dt": 0.005})
        env = gym.make("toro_gym/WalkFlat-v0", **kw)
        env.reset(seed=0)
        steps, done = 0, False
        while not done:
            _, _, terminated, truncated, info = env.step(np.zeros(env.action_space.shape, np.float32))
            steps, done = steps + 1, terminated or truncated
        assert steps == env.spec.max_episode_steps == 3
        assert info["sim_time_s"] >= seconds - 0.0005  # the episode ran its full length: no early cut
    assert make_kwargs({"terrain": "grass"}) == {"terrain": "grass"}


# ---------------------------------------------------------------------------- policy and files
def ppo_on_one_env(cfg: ppo.TrainConfig):
    """A PPO model of ``cfg`` (seed 0) on one in-process env of ``cfg`` under VecNormalize, and the env."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    venv = VecNormalize(DummyVecEnv([ppo.EnvFactory(cfg.env_id, cfg.env_kwargs, False)]))
    model = ppo.PPO("MlpPolicy", venv, policy_kwargs=ppo.policy_kwargs(cfg), seed=0, **ppo.ppo_kwargs(cfg))
    return model, venv


def test_zeroed_action_head_gives_exactly_the_zero_residual():
    cfg = ppo.TrainConfig(env_id="toro_gym/WalkFlat-v0", env_kwargs=TINY_ENV)
    model, venv = ppo_on_one_env(cfg)
    obs = np.random.default_rng(0).normal(0.0, 3.0, (64, venv.observation_space.shape[0])).astype(np.float32)
    mean_before, _ = model.predict(obs, deterministic=True)
    assert np.abs(mean_before).max() > 0  # orthogonal init with gain 0.01: small, not zero
    ppo.zero_action_head(model)
    mean, _ = model.predict(obs, deterministic=True)
    assert np.array_equal(mean, np.zeros_like(mean))
    std = model.policy.log_std.exp().detach().numpy()
    assert np.allclose(std, math.exp(cfg.log_std_init))
    start = (0.5, 1.0, 0.0, 0.0, -0.25, 0.0, 0.0, -0.5, 0.25)
    ppo.zero_action_head(model, start)
    mean, _ = model.predict(obs, deterministic=True)
    assert np.allclose(mean, np.tile(start, (len(obs), 1)), atol=1e-7)
    venv.close()


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_head_decay_moves_the_mean_action_back_toward_the_start(algo):
    """The output layer is affine in its weights and bias: decaying both by the same fraction toward
    (0, b0) moves PPO's mean action exactly that fraction of the way back to init_action, for every
    observation; decay 1 is the start itself (SAC's too, through its tanh)."""
    import torch
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    cfg = ppo.TrainConfig(algo=algo, env_id="toro_gym/WalkFlat-v0", env_kwargs=TINY_ENV, buffer_size=1000)
    venv = VecNormalize(DummyVecEnv([ppo.EnvFactory(cfg.env_id, cfg.env_kwargs, False)]))
    model = ppo.algorithm(algo)("MlpPolicy", venv, policy_kwargs=ppo.policy_kwargs(cfg), seed=0,
                                **ppo.algo_kwargs(cfg))
    obs = np.random.default_rng(1).normal(0.0, 3.0, (64, venv.observation_space.shape[0])).astype(np.float32)
    start = (0.5, 0.9, 0.0, 0.0, -0.25, 0.0, 0.0, -0.5, 0.25)
    ppo.zero_action_head(model, start, cfg.log_std_init)
    layer = model.actor.mu if algo == "sac" else model.policy.action_net
    with torch.no_grad():  # a trained head: moved off its start
        layer.weight.normal_(0.0, 0.05, generator=torch.Generator().manual_seed(2))
        layer.bias.add_(0.1)
    drifted, _ = model.predict(obs, deterministic=True)
    assert np.abs(drifted - np.array(start)).max() > 0.05
    if algo == "ppo":
        ppo.decay_action_head(model, start, 0.25)
        mean, _ = model.predict(obs, deterministic=True)
        inside = np.abs(drifted) < 1.0  # predict clips to the action space
        assert np.allclose(mean[inside], (start + 0.75 * (drifted - np.array(start)))[inside], atol=1e-6)
    ppo.decay_action_head(model, start, 1.0)
    mean, _ = model.predict(obs, deterministic=True)
    assert np.allclose(mean, np.tile(start, (len(obs), 1)), atol=1e-6)
    venv.close()


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_action_log_std_sets_each_components_exploration_and_head_decay_skip_leaves_its_rows(algo):
    """The sampled actions about the initial mean have the standard deviation of each component's
    initial log std (SAC's through its tanh, which barely bends it below 0.4); the skipped components of
    a decayed head keep their mean action exactly, the others move the decay's fraction back."""
    import torch
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    cfg = ppo.TrainConfig(algo=algo, env_id="toro_gym/WalkFlat-v0", env_kwargs=TINY_ENV, buffer_size=1000,
                          action_log_std={"t_ds": -1.2, "step_y": -3.0}, head_decay=0.25,
                          head_decay_skip=("t_ds", "w_com"))
    venv = VecNormalize(DummyVecEnv([ppo.EnvFactory(cfg.env_id, cfg.env_kwargs, False)]))
    model = ppo.algorithm(algo)("MlpPolicy", venv, policy_kwargs=ppo.policy_kwargs(cfg), seed=0,
                                **ppo.algo_kwargs(cfg, venv.action_space.shape[0]))
    log_std = cfg.initial_log_std(venv.action_space.shape[0])
    assert list(log_std) == [-1.75, -1.2] + [-1.75] * 6 + [-3.0]  # t_ss t_ds w_* step_x step_y
    ppo.zero_action_head(model, (), log_std)
    obs = np.random.default_rng(0).normal(0.0, 3.0, (64, venv.observation_space.shape[0])).astype(np.float32)
    noisy = np.array([model.predict(obs[:1])[0][0] for _ in range(3000)])
    assert np.allclose(noisy.std(axis=0), np.exp(log_std), rtol=0.1)
    if algo == "sac":  # the temperature holds the initial Gaussian's entropy, component by component
        gaussian = log_std + 0.5 * math.log(2 * math.pi * math.e)
        assert ppo.target_entropy(cfg, 9) == pytest.approx(gaussian.sum())
    layer = model.actor.mu if algo == "sac" else model.policy.action_net
    with torch.no_grad():
        layer.weight.normal_(0.0, 0.05, generator=torch.Generator().manual_seed(2))
        layer.bias.add_(0.1)
    drifted, _ = model.predict(obs, deterministic=True)
    skip = cfg.action_indices(cfg.head_decay_skip)
    assert skip == (1, 3)
    ppo.decay_action_head(model, (), cfg.head_decay, skip)
    mean, _ = model.predict(obs, deterministic=True)
    assert np.allclose(mean[:, skip], drifted[:, skip], atol=1e-6)
    moved = [i for i in range(9) if i not in skip]
    if algo == "ppo":  # affine head: exactly 0.75 of the drift is left
        assert np.allclose(mean[:, moved], 0.75 * drifted[:, moved], atol=1e-6)
    assert (np.abs(mean[:, moved]) < np.abs(drifted[:, moved]) + 1e-7).all()
    venv.close()


@pytest.mark.parametrize("algo", ["sac", "tqc"])
def test_an_off_policy_actor_starts_at_the_init_action_with_ppos_noise(algo):
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    cfg = ppo.TrainConfig(algo=algo, env_id="toro_gym/WalkFlat-v0", env_kwargs=TINY_ENV, buffer_size=1000)
    venv = VecNormalize(DummyVecEnv([ppo.EnvFactory(cfg.env_id, cfg.env_kwargs, False)]))
    model = ppo.algorithm(algo)("MlpPolicy", venv, policy_kwargs=ppo.policy_kwargs(cfg), seed=0,
                                **ppo.algo_kwargs(cfg))
    assert model.learning_starts == 0 and model.buffer_size == 1000  # no uniform random warm-up
    # the temperature holds the initial Gaussian's entropy: 0.5 ln(2 pi e sigma^2) per component
    assert ppo.algo_kwargs(cfg, 14)["target_entropy"] == pytest.approx(14 * (-1.75 + 1.4189385), abs=1e-6)
    obs = np.random.default_rng(0).normal(0.0, 3.0, (256, venv.observation_space.shape[0])).astype(np.float32)
    start = (0.5, 0.9, 0.0, 0.0, -0.25, 0.0, 0.0, -0.5, 0.25)
    ppo.zero_action_head(model, start, cfg.log_std_init)
    mean, _ = model.predict(obs, deterministic=True)  # tanh(artanh(a0)) for every observation
    assert np.allclose(mean, np.tile(start, (len(obs), 1)), atol=1e-6)
    ppo.zero_action_head(model, (), cfg.log_std_init)
    noisy = np.array([model.predict(obs[:1])[0][0] for _ in range(2000)])
    # the squashed Gaussian about 0 with sd exp(log_std_init) = 0.17: tanh barely bends it there
    assert np.allclose(noisy.std(axis=0), math.exp(cfg.log_std_init), rtol=0.1)
    assert np.abs(noisy.mean(axis=0)).max() < 0.02
    venv.close()


@pytest.mark.parametrize("algo", ["sac", "tqc"])
def test_the_critic_burn_in_trains_the_critics_alone(algo):
    import torch
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    cfg = ppo.TrainConfig(algo=algo, env_id="toro_gym/WalkFlat-v0", env_kwargs=TINY_ENV, buffer_size=1000,
                          n_steps=32, batch_size=32, critic_burn_in=256)
    venv = VecNormalize(DummyVecEnv([ppo.EnvFactory(cfg.env_id, cfg.env_kwargs, False)]))
    model = ppo.trainer(cfg)("MlpPolicy", venv, policy_kwargs=ppo.policy_kwargs(cfg), seed=0, verbose=0,
                             **ppo.algo_kwargs(cfg))
    assert type(model).__name__ == ppo.algorithm(algo).__name__
    ppo.zero_action_head(model, (), cfg.log_std_init)

    def params(module: torch.nn.Module) -> torch.Tensor:
        return torch.cat([p.detach().flatten().clone() for p in module.parameters()])

    actor0, critic0, ent0 = params(model.actor), params(model.critic), float(model.log_ent_coef)
    model.learn(224)  # 7 updates (after 32, 64, ..., 224 steps), all inside the burn-in
    assert torch.equal(params(model.actor), actor0) and float(model.log_ent_coef) == ent0
    assert not torch.equal(params(model.critic), critic0)
    model.learn(64, reset_num_timesteps=False)  # past it: the actor learns too
    assert not torch.equal(params(model.actor), actor0)
    venv.close()


def test_an_off_policy_run_saves_its_replay_buffer_and_resumes_with_it(tmp_path):
    out = tmp_path / "sac"
    run_train(*TINY, "--algo", "sac", "--n-steps", "64", "--batch-size", "64", "--total-timesteps", "512",
              "--buffer-size", "4096", "--checkpoint-freq", "256", "--eval-freq", "0", "--out", str(out),
              "--verbose", "0")
    ckpt = out / "checkpoints"
    assert ppo.latest_checkpoint(ckpt, "sac")[2] == 512 and ppo.latest_checkpoint(ckpt) is None
    assert ppo.replay_buffer_path(ckpt, "sac").exists()
    policy = ppo.TrainedPolicy.load(out / "model.zip")  # the loader takes the algorithm from config.json
    assert type(policy.model).__name__ == "SAC" and policy.model.num_timesteps == 512
    with pytest.raises(ppo.RunError, match="--resume"):  # a run of any algorithm is not overwritten
        ppo.train(ppo.config_from_args([*TINY, "--out", str(out)]))
    with pytest.raises(ppo.RunError, match="algo"):
        ppo.train(ppo.config_from_args(["--out", str(out), "--resume", "--algo", "ppo"]))
    run_train("--out", str(out), "--resume", "--total-timesteps", "768", "--vec-env", "dummy",
              "--verbose", "0")
    resumed = ppo.TrainedPolicy.load(out / "model.zip")
    assert resumed.model.num_timesteps == 768
    resumed.model.load_replay_buffer(ppo.replay_buffer_path(ckpt, "sac"))
    assert resumed.model.replay_buffer.size() == 768 // 2  # 2 envs: the buffer went on from the 512 saved
    tb = tb_scalars(out / "tb" / "SAC_1")
    assert "walk/residual_abs_mean" in tb and "train/ent_coef" in tb


def test_gsde_explores_about_the_zeroed_head_with_noise_held_between_draws():
    cfg = ppo.TrainConfig(env_id="toro_gym/WalkFlat-v0", env_kwargs=TINY_ENV, use_sde=True, sde_sample_freq=4)
    model, venv = ppo_on_one_env(cfg)
    assert model.use_sde and model.sde_sample_freq == 4
    ppo.zero_action_head(model)
    obs = np.random.default_rng(0).normal(0.0, 1.0, (1, venv.observation_space.shape[0])).astype(np.float32)
    mean, _ = model.predict(obs, deterministic=True)
    assert np.array_equal(mean, np.zeros_like(mean))
    model.policy.reset_noise()
    held = [model.predict(obs)[0] for _ in range(3)]  # one exploration matrix: the same noise for one obs
    assert np.abs(held[0]).max() > 0 and all(np.array_equal(a, held[0]) for a in held)
    model.policy.reset_noise()
    assert not np.array_equal(model.predict(obs)[0], held[0])  # a new draw
    venv.close()


def test_gsde_noise_of_a_component_scales_with_its_own_log_std():
    # gSDE's noise is latent . eps, eps ~ N(0, exp(log_std)^2) per column: each component's sd is the
    # latent's norm times its column's exp(log_std), so one column 1 higher is e times the others' sd
    cfg = ppo.TrainConfig(env_id="toro_gym/WalkFlat-v0", env_kwargs=TINY_ENV, use_sde=True)
    model, venv = ppo_on_one_env(cfg)
    n = venv.action_space.shape[0]
    log_std = np.full(n, -4.0)
    log_std[0] = -3.0
    ppo.zero_action_head(model, (), log_std)
    obs = np.random.default_rng(1).normal(0.0, 1.0, (1, venv.observation_space.shape[0])).astype(np.float32)
    draws = []
    for _ in range(400):
        model.policy.reset_noise()
        draws.append(model.predict(obs)[0][0])
    sd = np.std(draws, axis=0)
    assert np.abs(np.asarray(draws)).max() < 1.0  # none clipped at the action bounds
    np.testing.assert_allclose(sd[0] / sd[1:], math.e, rtol=0.2)
    np.testing.assert_allclose(sd[1:] / sd[1:].mean(), 1.0, rtol=0.2)
    venv.close()


def test_atomic_write_keeps_the_old_file_when_writing_fails(tmp_path):
    path = tmp_path / "model.zip"
    ppo.atomic_write(path, lambda f: f.write(b"old"))

    def failing(f):
        f.write(b"partial")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        ppo.atomic_write(path, failing)
    assert path.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.zip"]  # no temporary file left
    umask = os.umask(0)
    os.umask(umask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask  # as open() would have made it, not mkstemp's 0600


def test_interrupts_are_held_during_a_save_and_delivered_after():
    # a process started in the background (CI, nohup) inherits SIGINT ignored: install Python's
    # default handler for the test so that the mechanism is tested however pytest was started
    outer = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        reached_end = False
        with pytest.raises(KeyboardInterrupt):
            with ppo.deferred_interrupts():
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.05)  # a handler would run here if the signal were not held
                reached_end = True
        assert reached_end
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, outer)


def test_statistics_are_found_beside_every_kind_of_model_file(tmp_path):
    for rel, stats in (("run/model.zip", "run/vecnormalize.pkl"),
                       ("run/best/best_model.zip", "run/best/vecnormalize.pkl"),
                       ("run/ckpt/ppo_2048_steps.zip", "run/ckpt/ppo_vecnormalize_2048_steps.pkl"),
                       ("zoo/Env-v0_1/Env-v0.zip", "zoo/Env-v0_1/Env-v0/vecnormalize.pkl")):
        model, stats = tmp_path / rel, tmp_path / stats
        model.parent.mkdir(parents=True, exist_ok=True)
        stats.parent.mkdir(parents=True, exist_ok=True)
        assert ppo.find_vecnormalize(model) is None
        stats.write_bytes(b"")
        assert ppo.find_vecnormalize(model) == stats


def test_an_evaluation_reuses_the_env_kwargs_that_define_the_action(tmp_path):
    """What an action means (its ranges, whether t_ss re-times the swing in the air, the arm reflex)
    travels with the model; the reward weights and the challenge, which an evaluation may change, do not."""
    kw = {"timing_range": 0.5, "step_range_x": 0.2, "step_range_y": 0.06, "retime_swing": True,
          "arm_reflex": True, "arm_range": 1.25, "w_dcm": 1.0, "challenge": {"push_force": 10.0}}
    cfg = ppo.TrainConfig(env_kwargs=kw, out=tmp_path)
    (tmp_path / ppo.CONFIG_FILE).write_text(json.dumps(cfg.to_json()))
    assert ppo.policy_env_kwargs(tmp_path / "model.zip") == {
        "timing_range": 0.5, "step_range_x": 0.2, "step_range_y": 0.06, "retime_swing": True,
        "arm_reflex": True, "arm_range": 1.25}
    WalkEnv(terrain="mixed", **ppo.policy_env_kwargs(tmp_path / "model.zip"))  # all valid WalkEnv kwargs


# ---------------------------------------------------------------------------- training runs
def test_a_2048_step_run_saves_loads_and_resumes(tmp_path):
    out = tmp_path / "run"
    run_train(*TINY, "--total-timesteps", "2048", "--eval-freq", "1024", "--eval-episodes", "1",
              "--checkpoint-freq", "1024", "--head-decay", "0.5", "--out", str(out), "--verbose", "0",
              "--action-log-std", '{"t_ds": -1.0}', "--head-decay-skip", "t_ds")
    for name in ("model.zip", "vecnormalize.pkl", "config.json", "best/best_model.zip",
                 "best/vecnormalize.pkl", "eval/evaluations.npz"):
        assert (out / name).is_file(), name
    found = ppo.latest_checkpoint(out / "checkpoints")
    assert found is not None and found[2] == 2048
    zips = {p.name for p in (out / "checkpoints").glob("*.zip")}
    assert zips == {"ppo_1024_steps.zip", "ppo_2048_steps.zip"}
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["n_envs"] == 2 and cfg["env_kwargs"] == TINY_ENV and cfg["total_timesteps"] == 2048
    assert cfg["action_log_std"] == {"t_ds": -1.0} and cfg["head_decay_skip"] == ["t_ds"]

    policy = ppo.TrainedPolicy.load(out / "model.zip")
    assert policy.model.num_timesteps == 2048
    assert policy.model.policy.mlp_extractor.policy_net[0].out_features == 64
    log_std = policy.model.policy.log_std.detach().numpy()  # two updates at lr 3e-4 from its start
    assert np.allclose(log_std, [-1.75, -1.0] + [-1.75] * 7, atol=0.05)
    assert ppo.policy_env_kwargs(out / "model.zip") == {"policy_dt": 0.005}
    # 2 reset observations, then 2 per step: VecNormalize saw every observation of the run
    count = obs_count(out / "vecnormalize.pkl")
    assert count == pytest.approx(2 + 2048, abs=1e-3)
    # the policy normalizes as SB3's own VecNormalize wrapper (eval mode) does with the saved statistics
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    venv = VecNormalize.load(str(out / "vecnormalize.pkl"),
                             DummyVecEnv([ppo.EnvFactory("toro_gym/WalkFlat-v0", TINY_ENV, False)]))
    venv.training = False
    venv.seed(0)
    obs_norm = venv.reset()
    want, _ = policy.model.predict(obs_norm, deterministic=True)
    action = policy.act(venv.get_original_obs()[0])
    assert np.abs(want).max() > 1e-4  # trained: not the zero residual any more
    assert np.array_equal(action, want[0]) and np.all(np.abs(action) <= 1.0)
    assert obs_count(out / "vecnormalize.pkl") == count  # acting does not update the statistics
    venv.close()

    tb = tb_scalars(out / "tb" / "PPO_1")
    for tag in ("walk/fall_rate", "walk/distance_m", "walk/dcm_err_mm", "walk/residual_abs_mean",
                "walk/residual_abs/t_ss", "walk/residual_abs/w_effort", "walk/reward/dcm", "walk/t_ss",
                "eval/fall_rate", "eval/mean_reward", "rollout/ep_rew_mean", "train/action_head_norm"):
        assert tag in tb, tag
    assert [s for s, _ in tb["walk/fall_rate"]] == [1024, 2048]
    assert all(0.0 <= v <= 1.0 for _, v in tb["walk/fall_rate"])
    assert "custom_scalars__config__" in tb["_tensors"]

    # without --resume the run is not overwritten; a resumed run keeps its network
    with pytest.raises(ppo.RunError, match="--resume"):
        ppo.train(ppo.config_from_args([*TINY, "--out", str(out)]))
    with pytest.raises(ppo.RunError, match="net_arch"):
        ppo.train(ppo.config_from_args(["--out", str(out), "--resume", "--net-arch", "8"]))
    with pytest.raises(ppo.RunError, match="use_sde"):  # gSDE has another std parameter: a new network
        ppo.train(ppo.config_from_args(["--out", str(out), "--resume", "--use-sde"]))
    with pytest.raises(ppo.RunError, match="action_log_std"):
        ppo.train(ppo.config_from_args(["--out", str(out), "--resume", "--action-log-std", "{}"]))

    # resume: the saved config, a new total; in-process envs this time (the layout of the envs may change)
    run_train("--out", str(out), "--resume", "--total-timesteps", "3072", "--vec-env", "dummy",
              "--eval-freq", "0", "--verbose", "0")
    resumed = ppo.TrainedPolicy.load(out / "model.zip")
    assert resumed.model.num_timesteps == 3072
    assert ppo.latest_checkpoint(out / "checkpoints")[2] == 3072
    assert obs_count(out / "vecnormalize.pkl") == pytest.approx(count + 2 + 1024, abs=1e-3)
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["total_timesteps"] == 3072 and cfg["vec_env"] == "dummy" and cfg["n_steps"] == 512
    tb = tb_scalars(out / "tb" / "PPO_1")  # the same TensorBoard run goes on
    assert [s for s, _ in tb["walk/fall_rate"]] == [1024, 2048, 3072]

    # the learning curve reads the same log
    from eval import learning_curve

    curve = learning_curve.read_scalars(out)
    assert curve["walk/fall_rate"][0].tolist() == [1024, 2048, 3072]
    assert curve["walk/fall_rate"][1].tolist() == pytest.approx([v for _, v in tb["walk/fall_rate"]])
    png = learning_curve.plot(curve, tmp_path / "curve.png", "tiny run")
    assert png.stat().st_size > 10_000
    # several runs: the comparison figure and its binned rates (the same run twice: the same rates)
    code = learning_curve.main(["--run", str(out), str(out), "--png", str(tmp_path / "runs.png"),
                                "--bin", "1024", "--json", str(tmp_path / "runs.json")])
    rows = list(json.loads((tmp_path / "runs.json").read_text()).values())
    assert code == 0 and (tmp_path / "runs.png").stat().st_size > 10_000 and len(rows) == 1
    assert rows[0]["bin_end_steps"] == [1024, 2048, 3072]
    assert rows[0]["fall_rate"] == pytest.approx([v for _, v in tb["walk/fall_rate"]])


def test_the_binned_fall_rate_weights_each_rollout_by_its_episodes():
    from eval.learning_curve import binned_fall_rate

    steps = np.array([1000, 2000, 3000, 4000, 5000])
    scalars = {"walk/fall_rate": (steps[:4], np.array([0.5, 1.0, 0.0, 0.25])),
               "walk/episodes": (steps[:4], np.array([2.0, 1.0, 3.0, 4.0])),
               "walk/residual_abs_mean": (steps, np.zeros(5))}
    ends, rate, episodes = binned_fall_rate(scalars, 2000)
    assert ends.tolist() == [2000, 4000]
    assert rate.tolist() == pytest.approx([(0.5 * 2 + 1.0) / 3, (0.0 + 0.25 * 4) / 7])
    assert episodes.tolist() == [3.0, 7.0]


def test_sigint_during_training_leaves_a_loadable_checkpoint(tmp_path):
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "train.ppo", *TINY, "--total-timesteps", "1000000", "--eval-freq", "0",
           "--checkpoint-freq", "512", "--n-steps", "256", "--out", str(out), "--verbose", "0"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 240
        while ppo.latest_checkpoint(out / "checkpoints") is None:  # training has started
            assert proc.poll() is None, proc.stdout.read()
            assert time.monotonic() < deadline, "no checkpoint within 240 s"
            time.sleep(0.2)
        proc.send_signal(signal.SIGINT)
        log, _ = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == ppo.EXIT_INTERRUPTED, log[-3000:]
    assert "interrupted at" in log
    model_path, stats_path, steps = ppo.latest_checkpoint(out / "checkpoints")
    assert steps >= 512
    policy = ppo.TrainedPolicy.load(model_path)
    assert policy.model.num_timesteps == steps
    assert ppo.TrainedPolicy.load(out / "model.zip").model.num_timesteps == steps
    assert obs_count(stats_path) >= 2 + steps
    env = gym.make("toro_gym/WalkFlat-v0", **TINY_ENV)
    obs, _ = env.reset(seed=1)
    assert np.all(np.isfinite(policy.act(obs)))
    assert not [p for p in out.rglob("*.tmp")]  # no half-written file


def test_rl_zoo3_trains_with_the_hyperparameter_file(tmp_path):
    pytest.importorskip(
        "rl_zoo3.train",
        reason="rl_zoo3 not installed (pip install --no-deps rl_zoo3==2.9.2 sb3_contrib==2.9.2 "
               "sb3-team-hf-integration==3.2 && pip install 'huggingface_hub>=2,<3' wasabi 'optuna>=3'; "
               "a plain 'pip install rl_zoo3' pulls moviepy and an older pillow)",
    )
    cmd = [sys.executable, "-m", "rl_zoo3.train", "--algo", "ppo", "--env", "toro_gym/WalkFlat-v0",
           "--gym-packages", "toro_gym", "-conf", "train/hyperparams/ppo.yml", "-n", "256",
           "-f", str(tmp_path),
           "--env-kwargs", "episode_seconds:1.0", "policy_dt:0.005", "--eval-freq", "-1", "--seed", "0",
           "-params", "n_steps:128", "batch_size:64", "n_epochs:1", "learning_rate:1e-12"]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert "walk/" in res.stdout  # WalkMetricsCallback logged
    (model_path,) = (tmp_path / "ppo").glob("*/toro_gym-WalkFlat-v0.zip")
    policy = ppo.TrainedPolicy.load(model_path)  # eval.compare's loader finds rl_zoo3's statistics
    assert policy.model.num_timesteps >= 256
    head = policy.model.policy.action_net
    # ResidualInitCallback zeroed the last layer; a learning rate of 1e-12 leaves it at 0 (else ~1e-2)
    assert float(head.weight.detach().abs().max()) < 1e-9 and float(head.bias.detach().abs().max()) < 1e-9
