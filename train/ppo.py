"""PPO (Stable-Baselines3) on the residual walking envs: the policy learns residuals on the step timing
and the MPC weights on top of the model-based controller (a zero action is the baseline). ``--algo sac``
or ``--algo tqc`` (sb3_contrib) trains the same network from the same start off-policy instead, for a
comparison at the same sample count.

    python -m train.ppo --env-id toro_gym/WalkMixed-v0 --total-timesteps 1000000 --out runs/mixed
    python -m train.ppo --out runs/mixed --resume        # continue: model, VecNormalize, step count

``--out`` receives: ``config.json`` (the resolved :class:`TrainConfig`), ``model.zip`` +
``vecnormalize.pkl`` (at the end, on Ctrl-C / SIGTERM and on a crash), ``checkpoints/ppo_<N>_steps.zip``
+ ``checkpoints/ppo_vecnormalize_<N>_steps.pkl`` (``sac_``, ``tqc_`` with those algorithms, which also
keep ``<algo>_replay_buffer.pkl`` of the latest checkpoint), ``best/best_model.zip`` +
``best/vecnormalize.pkl`` (best evaluation so far), ``eval/evaluations.npz`` and TensorBoard logs in
``tb/``. Models and statistics are written atomically (a temporary file in the same folder, then
``os.replace``). The layout, the CLI and the logged scalars are documented in docs/training.md.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import json
import math
import os
import pickle
import re
import signal
import sys
import tempfile
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, BinaryIO, get_type_hints

import gymnasium as gym
import numpy as np
import torch
import tyro
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback, EvalCallback
from stable_baselines3.common.logger import TensorBoardOutputFormat
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv, VecMonitor, VecNormalize
from tyro.constructors import PrimitiveConstructorSpec

import toro_gym
from toro_gym._validate import check_choice, check_range
from toro_gym.envs.randomize import PushTaskConfig, curriculum_update
from toro_gym.envs.vector import EnvFactory, available_cores
from toro_gym.envs.walk import REWARD_TERMS, env_action_names

ACTIVATIONS: dict[str, type[torch.nn.Module]] = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}
ALGOS = ("ppo", "sac", "tqc")
"""``--algo``: PPO (the design's), SAC, TQC (sb3_contrib's truncated quantile critics)."""
CHECKPOINT_PREFIX = "ppo"
"""The checkpoint prefix of a PPO run: a run's checkpoints are named after its ``algo``."""
MODEL_FILE = "model.zip"
STATS_FILE = "vecnormalize.pkl"
CONFIG_FILE = "config.json"
CURRICULUM_FILE = "curriculum.json"
EXIT_INTERRUPTED = 130
"""Exit status after Ctrl-C / SIGTERM (the checkpoint is saved first), as a shell reports SIGINT."""
POLICY_ENV_KWARGS = ("policy_dt", "timing_range", "weight_decades", "step_range_x", "step_range_y",
                     "retime_swing", "arm_reflex", "arm_range", "dcm_stepping", "dcm_step_range",
                     "upper_body", "upper_body_range", "land_timing", "land_range", "com_height_offset",
                     "com_height_range", "knee_load_obs", "knee_lift", "knee_lift_range")
"""Env arguments that define what an action and an observation mean: an evaluation must reuse the
training run's values (the reward weights, terrain and challenge it may change)."""


# The command line is tyro's, from TrainConfig (its fields' docstrings are the --help text). Two fields
# keep a form other than tyro's default: env_kwargs is one JSON word (tyro's dict form is
# "--env-kwargs KEY VALUE ..."), and target_kl also takes "none" (tyro's None is "None" only).
def _json_object(args: list[str]) -> dict[str, Any]:
    value = json.loads(args[0])
    if not isinstance(value, dict):
        raise ValueError(f"{args[0]!r} is not a JSON object")
    return value


def _optional_float(args: list[str]) -> float | None:
    return None if args[0].strip().lower() == "none" else float(args[0])


_JSON_OBJECT = PrimitiveConstructorSpec(
    nargs=1, metavar="JSON", instance_from_str=_json_object, is_instance=lambda v: isinstance(v, dict),
    str_from_instance=lambda v: [json.dumps(v)])
_OPTIONAL_FLOAT = PrimitiveConstructorSpec(
    nargs=1, metavar="FLOAT|none", instance_from_str=_optional_float,
    is_instance=lambda v: v is None or (isinstance(v, (int, float)) and not isinstance(v, bool)),
    str_from_instance=lambda v: [str(v).lower()])


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run depends on; saved as ``config.json`` beside the model."""

    algo: str = "ppo"
    """'ppo' (on-policy, the design's), 'sac' or 'tqc' (off-policy, a replay buffer; the same networks,
    initial action and exploration noise; the PPO-only fields below are then unused)."""
    env_id: str = "toro_gym/WalkMixed-v0"
    """Registered Gymnasium id (any; the toro_gym ids are registered by ``import toro_gym``)."""
    env_kwargs: Annotated[dict[str, Any], _JSON_OBJECT] = field(default_factory=dict)
    """Keyword arguments of gym.make, as JSON, e.g. '{"episode_seconds": 10}'; an episode_seconds
    longer than the ids' 20 s also lengthens the TimeLimit."""
    out: Path = Path("runs/ppo")
    """Output folder: config, models, checkpoints, TensorBoard logs."""
    total_timesteps: int = 1_000_000
    """Env steps to train for, in total (a resumed run stops at the same total)."""
    n_envs: int = 0
    """Parallel training envs; 0 = one per available CPU core."""
    vec_env: str = "subproc"
    """'subproc' (SubprocVecEnv, one process per env) or 'dummy' (all in this process)."""
    seed: int = 0
    """Seed of torch, numpy and the envs (env i gets seed + i); a resumed run reseeds with
    seed + its step count."""
    resume: bool = False
    """Continue the run in --out from its latest checkpoint: model, optimizer, VecNormalize statistics
    and step count; options given on the command line override the saved config.json."""
    learning_rate: float = 3e-4
    """Adam learning rate (constant)."""
    n_steps: int = 1024
    """Env steps per env and rollout (a rollout is n_steps * n_envs transitions); off-policy: env steps
    per env between two updates (the train frequency)."""
    batch_size: int = 256
    """Minibatch size of the PPO update (off-policy: of each gradient step)."""
    n_epochs: int = 10
    """PPO: passes over each rollout."""
    gamma: float = 0.99
    """Discount factor per env step (0.02 s: a horizon of about 2 s)."""
    gae_lambda: float = 0.95
    """PPO: GAE lambda."""
    clip_range: float = 0.2
    """PPO ratio clipping."""
    ent_coef: float = 0.0
    """PPO: entropy bonus coefficient (off-policy: the entropy temperature is learned, from 0.01, to
    hold the initial policy's entropy: train.ppo.target_entropy)."""
    vf_coef: float = 0.5
    """PPO: value-loss coefficient."""
    max_grad_norm: float = 0.5
    """PPO: gradient-norm clipping."""
    target_kl: Annotated[float | None, _OPTIONAL_FLOAT] = 0.03
    """PPO: stop a rollout's update epochs early once the approximate KL exceeds 1.5 x this; 'none' =
    never."""
    buffer_size: int = 1_000_000
    """Off-policy: replay buffer capacity in transitions (the checkpoints' buffer file holds all of it:
    about 0.5 kB per transition with the walking envs' observation)."""
    gradient_steps: int = -1
    """Off-policy: gradient steps after each n_steps; -1 = one per transition collected. The first
    n_steps are collected with the initial policy (SB3's ``learning_starts`` is 0: no uniform random
    warm-up, so an off-policy run starts from init_action as a PPO run does)."""
    tau: float = 0.005
    """Off-policy: Polyak coefficient of the target critics."""
    critic_burn_in: int = 20_000
    """Off-policy: env steps during which only the critics learn (the actor and the entropy temperature
    are put back after every gradient step), so that they first learn the initial policy's values
    instead of the actor chasing an untrained critic (residual policy learning's burn-in)."""
    net_arch: tuple[int, ...] = (64, 64)
    """Hidden layer widths of the policy and of the value network (separate networks; off-policy: of the
    actor and of each critic)."""
    activation: str = "tanh"
    """Hidden activation: 'tanh' or 'relu'."""
    log_std_init: float = -1.75
    """Initial log standard deviation of the Gaussian policy (-1.75: 0.17 in action units)."""
    action_log_std: Annotated[dict[str, float], _JSON_OBJECT] = field(default_factory=dict)
    """Initial log standard deviation of the named action components, the others' being log_std_init
    (one JSON word, e.g. '{"t_ss": -1.2, "t_ds": -1.2}'): a wider exploration where a component needs it."""
    use_sde: bool = False
    """Generalized state-dependent exploration (gSDE): the exploration noise is a function of the
    policy's features, its matrix drawn every ``sde_sample_freq`` steps, instead of white noise at
    every step; its scale is then ``exp(log_std_init)`` times the features' norm."""
    sde_sample_freq: int = -1
    """With use_sde: draw a new exploration matrix every this many env steps; -1 = once per rollout."""
    zero_init_action: bool = True
    """Zero the weights of the policy's last layer so that the initial mean action is the same for
    every observation: init_action (0 by default, which is the baseline)."""
    init_action: tuple[float, ...] = ()
    """Initial mean action with zero_init_action (the last layer's bias): one value in [-1, 1] per
    action component (env.unwrapped.action_names), e.g. a residual found by a sweep; empty = all 0."""
    head_decay: float = 0.0
    """After each rollout, pull the policy's output layer toward its start: weights x (1 - head_decay),
    bias -> init_action + (1 - head_decay) (bias - init_action) (train.ppo.decay_action_head); 0 = off.
    A prior toward the initial policy: decoupled weight decay toward the start, not toward zero."""
    head_decay_skip: tuple[str, ...] = ()
    """Action components whose rows of the output layer head_decay leaves alone (free to move away from
    init_action), e.g. ``t_ss t_ds``."""
    norm_obs: bool = True
    """VecNormalize: normalize observations by running statistics."""
    norm_reward: bool = True
    """VecNormalize: scale rewards by the running std of the discounted return."""
    clip_obs: float = 10.0
    """VecNormalize: clip normalized observations to +-this."""
    eval_freq: int = 50_000
    """Evaluate (deterministic actions, the same seeds each time) every this many env steps; 0 = never."""
    eval_episodes: int = 4
    """Episodes per evaluation."""
    checkpoint_freq: int = 50_000
    """Write a checkpoint every this many env steps; 0 = only at the end, on Ctrl-C and on a crash."""
    progress_bar: bool = True
    """Show SB3's progress bar (tqdm + rich)."""
    device: str = "cpu"
    """Torch device: 'cpu', 'cuda' or 'auto' (SB3 advises the CPU for MLP policies)."""
    torch_threads: int = 1
    """Torch CPU threads of the learner process (the env workers use the other cores)."""
    verbose: int = 1
    """SB3 verbosity: 0 silent, 1 training summaries, 2 debug."""

    def __post_init__(self) -> None:
        o = "TrainConfig"
        if self.env_id not in gym.registry:
            raise ValueError(f"{o}.env_id = {self.env_id!r}: not a registered Gymnasium id "
                             f"(this package's: {', '.join(toro_gym.ENV_IDS)})")
        hints = get_type_hints(type(self))
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if hints[f.name] is int and (not isinstance(v, int) or isinstance(v, bool)):
                raise ValueError(f"{o}.{f.name} = {v!r}: must be an integer")
        if not isinstance(self.env_kwargs, dict):
            raise ValueError(f"{o}.env_kwargs = {self.env_kwargs!r}: must be a JSON object (dict)")
        check_choice(o, "algo", self.algo, ALGOS)
        check_range(o, "total_timesteps", self.total_timesteps, 1, 10**12)
        check_range(o, "n_envs", self.n_envs, 0, 1024)
        check_choice(o, "vec_env", self.vec_env, ("subproc", "dummy"))
        check_range(o, "seed", self.seed, 0, 2**31 - 1)
        check_choice(o, "resume", self.resume, (False, True))
        check_range(o, "learning_rate", self.learning_rate, 0.0, 1.0, lo_open=True)
        check_range(o, "n_steps", self.n_steps, 2, 10**7)
        check_range(o, "batch_size", self.batch_size, 2, 10**7)
        check_range(o, "n_epochs", self.n_epochs, 1, 1000)
        check_range(o, "gamma", self.gamma, 0.0, 1.0, lo_open=True)
        check_range(o, "gae_lambda", self.gae_lambda, 0.0, 1.0)
        check_range(o, "clip_range", self.clip_range, 0.0, 1.0, lo_open=True)
        check_range(o, "ent_coef", self.ent_coef, 0.0, 1.0)
        check_range(o, "vf_coef", self.vf_coef, 0.0, 10.0)
        check_range(o, "max_grad_norm", self.max_grad_norm, 0.0, 1e3, lo_open=True)
        check_range(o, "buffer_size", self.buffer_size, 1, 10**9)
        check_range(o, "gradient_steps", self.gradient_steps, -1, 10**6)
        check_range(o, "tau", self.tau, 0.0, 1.0, lo_open=True)
        check_range(o, "critic_burn_in", self.critic_burn_in, 0, 10**12)
        if self.target_kl is not None:
            check_range(o, "target_kl", self.target_kl, 0.0, 10.0, lo_open=True)
        if not self.net_arch:
            raise ValueError(f"{o}.net_arch = {self.net_arch!r}: must list at least one layer width")
        for width in self.net_arch:
            check_range(o, "net_arch", width, 1, 4096)
        check_choice(o, "activation", self.activation, tuple(ACTIVATIONS))
        check_range(o, "log_std_init", self.log_std_init, -10.0, 2.0)
        check_range(o, "sde_sample_freq", self.sde_sample_freq, -1, 10**7)
        if self.sde_sample_freq == 0:
            raise ValueError(f"{o}.sde_sample_freq = 0: must be -1 (once per rollout) or at least 1")
        for name in ("use_sde", "zero_init_action", "norm_obs", "norm_reward", "progress_bar"):
            check_choice(o, name, getattr(self, name), (False, True))
        if self.init_action:
            if not self.zero_init_action:
                raise ValueError(f"{o}.init_action = {list(self.init_action)}: needs zero_init_action")
            names = env_action_names(self.env_kwargs)
            if self.env_id in toro_gym.ENV_IDS and len(self.init_action) != len(names):
                raise ValueError(f"{o}.init_action has {len(self.init_action)} values: needs one per action "
                                 f"component, {len(names)} ({', '.join(names)})")
            for a in self.init_action:
                check_range(o, "init_action", a, -1.0, 1.0)
        check_range(o, "head_decay", self.head_decay, 0.0, 1.0)
        if self.head_decay > 0 and not self.zero_init_action:
            raise ValueError(f"{o}.head_decay = {self.head_decay}: needs zero_init_action (its start)")
        if not isinstance(self.action_log_std, dict):
            raise ValueError(f"{o}.action_log_std = {self.action_log_std!r}: must be a JSON object (dict)")
        self._check_action_names("action_log_std", tuple(self.action_log_std))
        for name, v in self.action_log_std.items():
            check_range(o, f"action_log_std[{name!r}]", v, -10.0, 2.0)
        self._check_action_names("head_decay_skip", self.head_decay_skip)
        if self.head_decay_skip and self.head_decay == 0:
            raise ValueError(f"{o}.head_decay_skip = {list(self.head_decay_skip)}: needs head_decay > 0")
        check_range(o, "clip_obs", self.clip_obs, 0.0, 1e3, lo_open=True)
        check_range(o, "eval_freq", self.eval_freq, 0, 10**12)
        check_range(o, "eval_episodes", self.eval_episodes, 1, 10**4)
        check_range(o, "checkpoint_freq", self.checkpoint_freq, 0, 10**12)
        check_choice(o, "device", self.device, ("cpu", "cuda", "auto"))
        check_range(o, "torch_threads", self.torch_threads, 1, 256)
        check_range(o, "verbose", self.verbose, 0, 2)

    def _check_action_names(self, field_name: str, names: tuple[str, ...]) -> None:
        """``names`` must be action components of the config's env (a toro_gym id, whose names are
        known from its flags)."""
        if not names:
            return
        o = f"TrainConfig.{field_name}"
        if self.env_id not in toro_gym.ENV_IDS:
            raise ValueError(f"{o} names action components: needs a toro_gym env (one of "
                             f"{', '.join(toro_gym.ENV_IDS)}), not {self.env_id!r}")
        valid = env_action_names(self.env_kwargs)
        bad = [n for n in names if n not in valid]
        if bad:
            raise ValueError(f"{o}: {bad} are not action components of this env; valid: {', '.join(valid)}")

    def action_indices(self, names: tuple[str, ...]) -> tuple[int, ...]:
        """The positions of the named action components in the env's action."""
        valid = env_action_names(self.env_kwargs)
        return tuple(valid.index(n) for n in names)

    def initial_log_std(self, n_actions: int) -> np.ndarray:
        """The initial log standard deviation per action component: log_std_init, with action_log_std's
        values at their components."""
        log_std = np.full(n_actions, self.log_std_init)
        for i, v in zip(self.action_indices(tuple(self.action_log_std)), self.action_log_std.values()):
            log_std[i] = v
        return log_std

    # ------------------------------------------------------------------ JSON
    def to_json(self) -> dict[str, Any]:
        """JSON-ready dict (paths as strings, tuples as lists)."""
        d = dataclasses.asdict(self)
        d["out"] = str(self.out)
        d["net_arch"] = list(self.net_arch)
        d["init_action"] = list(self.init_action)
        d["head_decay_skip"] = list(self.head_decay_skip)
        return d

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> TrainConfig:
        """Inverse of :meth:`to_json`; unknown keys raise ValueError naming the valid ones."""
        names = [f.name for f in dataclasses.fields(cls)]
        bad = sorted(set(d) - set(names))
        if bad:
            raise ValueError(f"TrainConfig: unknown field(s) {bad}; valid: {names}")
        d = dict(d)
        if "out" in d:
            d["out"] = Path(d["out"])
        for name in ("net_arch", "init_action", "head_decay_skip"):
            if name in d:
                d[name] = tuple(d[name])
        return cls(**d)


# ---------------------------------------------------------------------------- command line
def _run_folder(out: Path = TrainConfig.out, resume: bool = TrainConfig.resume) -> tuple[Path, bool]:
    return out, resume


def config_from_args(argv: list[str] | None = None) -> TrainConfig:
    """The run's config: the defaults, or with ``--resume`` the run's saved config.json, overridden by
    the options given. A bad value (TrainConfig's ValueError, naming the field and its range) or a bad
    option prints tyro's error and exits with status 2."""
    prog = "python -m train.ppo"
    # --resume merges the saved config.json with the options typed (the options typed win). tyro does not
    # tell which options were typed, so the saved config becomes tyro's defaults instead: a first pass
    # reads only --out and --resume (the rest is left unparsed, -h included), then tyro parses every
    # option with default=<saved config>, and an option not typed keeps its saved value. A bad saved
    # config.json raises ValueError here (from_json), outside tyro: main() prints it.
    (out, resume), _ = tyro.cli(_run_folder, args=argv, prog=prog, return_unknown_args=True, add_help=False)
    base = TrainConfig()
    if resume and (out / CONFIG_FILE).exists():
        base = TrainConfig.from_json(json.loads((out / CONFIG_FILE).read_text()))
    return tyro.cli(TrainConfig, args=argv, prog=prog, description=__doc__.split("\n\n")[0], default=base)


FROZEN_ON_RESUME = ("algo", "env_id", "env_kwargs", "net_arch", "activation", "log_std_init",
                    "action_log_std", "use_sde", "init_action", "norm_obs", "norm_reward", "clip_obs")
"""Fields a resumed run cannot change (the network and the meaning of its inputs and outputs)."""


# ---------------------------------------------------------------------------- environments
def make_vec_env(cfg: TrainConfig, n: int) -> VecEnv:
    """``n`` envs (subprocesses unless ``cfg.vec_env == 'dummy'`` or ``n == 1``) with episode statistics."""
    subproc = cfg.vec_env == "subproc" and n > 1
    fns = [EnvFactory(cfg.env_id, cfg.env_kwargs, ignore_sigint=subproc, core=i if subproc else None)
           for i in range(n)]
    venv = SubprocVecEnv(fns, start_method="forkserver") if subproc else DummyVecEnv(fns)
    return VecMonitor(venv)


def close_vec_env(venv: VecEnv, graceful: bool) -> None:
    """Close ``venv``; after an interruption, terminate SubprocVecEnv workers instead: a step cut short
    leaves replies in their pipes that ``close()`` would wait for in the wrong order (and hang)."""
    inner = venv.unwrapped
    if graceful or not isinstance(inner, SubprocVecEnv):
        with contextlib.suppress(Exception):
            venv.close()
        return
    for proc in inner.processes:
        proc.terminate()
    for proc in inner.processes:
        proc.join(timeout=10)
    inner.closed = True


# ---------------------------------------------------------------------------- atomic files
_UMASK = os.umask(0)  # the process umask: reading it means setting it, so set it back at once
os.umask(_UMASK)


def atomic_write(path: Path, write: Callable[[BinaryIO], None]) -> None:
    """Write ``path`` through a temporary file in the same folder, then ``os.replace``: a reader (or a
    crash) sees the old file or the new one, never a partial one."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600 files: give the usual permissions
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def deferred_interrupts() -> Iterator[None]:
    """Hold SIGINT and SIGTERM until the block is done (a model and its statistics are saved as a pair);
    a signal that arrived meanwhile is then handed to the handler it found."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []
    old = {s: signal.signal(s, lambda signum, frame: pending.append(signum))
           for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
        if pending:
            handler = old[pending[0]]
            if callable(handler):
                handler(pending[0], None)
            elif handler == signal.SIG_DFL:
                os.kill(os.getpid(), pending[0])


def save_policy(model: BaseAlgorithm, model_path: Path, stats_path: Path | None) -> None:
    """Save the model and its VecNormalize statistics atomically, statistics first (so that a model file
    always has its statistics)."""
    with deferred_interrupts():
        vn = model.get_vec_normalize_env()
        if stats_path is not None and vn is not None:
            atomic_write(stats_path, lambda f: pickle.dump(vn, f))
        atomic_write(model_path, model.save)


def checkpoint_paths(folder: Path, steps: int, prefix: str = CHECKPOINT_PREFIX) -> tuple[Path, Path]:
    """SB3 CheckpointCallback's names: ``<prefix>_<N>_steps.zip``, ``<prefix>_vecnormalize_<N>_steps.pkl``."""
    return folder / f"{prefix}_{steps}_steps.zip", folder / f"{prefix}_vecnormalize_{steps}_steps.pkl"


def replay_buffer_path(folder: Path, prefix: str) -> Path:
    """The replay buffer an off-policy run keeps beside its latest checkpoint."""
    return folder / f"{prefix}_replay_buffer.pkl"


def latest_checkpoint(folder: Path, prefix: str = CHECKPOINT_PREFIX) -> tuple[Path, Path, int] | None:
    """(model, statistics, steps) of the checkpoint with the largest step count whose two files exist."""
    found = []
    for path in folder.glob(f"{prefix}_*_steps.zip"):
        m = re.fullmatch(rf"{prefix}_(\d+)_steps\.zip", path.name)
        if m:
            model, stats = checkpoint_paths(folder, int(m.group(1)), prefix)
            if stats.exists():
                found.append((int(m.group(1)), model, stats))
    if not found:
        return None
    steps, model, stats = max(found)
    return model, stats, steps


def find_vecnormalize(model_path: Path) -> Path | None:
    """The VecNormalize statistics of a model file: ``<prefix>_vecnormalize_<N>_steps.pkl`` beside an SB3
    checkpoint ``<prefix>_<N>_steps.zip``; else ``vecnormalize.pkl`` in its folder (this script's
    ``model.zip`` and ``best/best_model.zip``); else rl_zoo3's ``<folder>/<stem>/vecnormalize.pkl``."""
    model_path = Path(model_path)
    m = re.fullmatch(r"(.*)_(\d+)_steps\.zip", model_path.name)
    candidates = []
    if m:
        candidates.append(checkpoint_paths(model_path.parent, int(m.group(2)), m.group(1))[1])
    candidates += [model_path.parent / STATS_FILE, model_path.parent / model_path.stem / STATS_FILE]
    return next((c for c in candidates if c.exists()), None)


def find_config(model_path: Path) -> TrainConfig | None:
    """The training config of a model file: ``config.json`` in its folder or the folder above
    (checkpoints/ and best/ are one level down); None when there is none."""
    for folder in (Path(model_path).parent, Path(model_path).parent.parent):
        path = folder / CONFIG_FILE
        if path.exists():
            return TrainConfig.from_json(json.loads(path.read_text()))
    return None


def policy_env_kwargs(model_path: Path) -> dict[str, Any]:
    """The training run's :data:`POLICY_ENV_KWARGS` for a model file (empty without a config.json:
    the env defaults)."""
    cfg = find_config(model_path)
    kw = cfg.env_kwargs if cfg is not None else {}
    return {k: kw[k] for k in POLICY_ENV_KWARGS if k in kw}


# ---------------------------------------------------------------------------- policy
def algorithm(algo: str) -> type[BaseAlgorithm]:
    """The SB3 class of ``algo`` (:data:`ALGOS`)."""
    check_choice("TrainConfig", "algo", algo, ALGOS)
    if algo == "tqc":
        from sb3_contrib import TQC

        return TQC
    return PPO if algo == "ppo" else SAC


def with_critic_burn_in(cls: type[OffPolicyAlgorithm], steps: int) -> type[OffPolicyAlgorithm]:
    """``cls`` (SAC, TQC) whose updates before ``steps`` env steps change only the critics: the actor,
    its optimizer and the entropy temperature are restored after each gradient step, so the critics'
    targets keep the initial policy's actions. The model saves and loads as ``cls``."""

    class CriticBurnIn(cls):  # type: ignore[valid-type, misc]
        def train(self, gradient_steps: int, batch_size: int = 64) -> None:
            if self.num_timesteps >= steps:
                super().train(gradient_steps, batch_size)
                return
            held = [self.actor, self.actor.optimizer]
            if self.ent_coef_optimizer is not None:
                held.append(self.ent_coef_optimizer)
            for _ in range(gradient_steps):
                saved = [copy.deepcopy(h.state_dict()) for h in held]
                log_ent = None if self.log_ent_coef is None else self.log_ent_coef.detach().clone()
                super().train(1, batch_size)
                for h, state in zip(held, saved):
                    h.load_state_dict(state)
                if log_ent is not None:
                    with torch.no_grad():
                        self.log_ent_coef.copy_(log_ent)

    CriticBurnIn.__name__ = CriticBurnIn.__qualname__ = cls.__name__
    return CriticBurnIn


def trainer(cfg: TrainConfig) -> type[BaseAlgorithm]:
    """The class that trains ``cfg``: :func:`algorithm`, with :func:`with_critic_burn_in` off-policy."""
    cls = algorithm(cfg.algo)
    return cls if cfg.algo == "ppo" else with_critic_burn_in(cls, cfg.critic_burn_in)


def policy_kwargs(cfg: TrainConfig) -> dict[str, Any]:
    """SB3 ``policy_kwargs``: separate policy and value MLPs (off-policy: actor and critics), the
    initial log standard deviation; PPO: orthogonal init (the action layer with gain 0.01, zeroed on
    top by :func:`zero_action_head` when asked)."""
    arch = list(cfg.net_arch)
    if cfg.algo != "ppo":
        return dict(net_arch=dict(pi=arch, qf=list(arch)), activation_fn=ACTIVATIONS[cfg.activation],
                    log_std_init=cfg.log_std_init)
    return dict(net_arch=dict(pi=arch, vf=list(arch)), activation_fn=ACTIVATIONS[cfg.activation],
                log_std_init=cfg.log_std_init, ortho_init=True)


INITIAL_ENT_COEF = 0.01
"""Off-policy: the entropy temperature's initial value (then learned)."""


def target_entropy(cfg: TrainConfig, n_actions: int) -> float:
    """Off-policy: the entropy the temperature holds, that of the initial policy's Gaussian,
    ``sum_i (log_std_i + ln(2 pi e) / 2)`` (:meth:`TrainConfig.initial_log_std`; before the tanh, which
    barely bends it near 0). SB3's default, ``-n_actions``, is far below it at a residual's small noise
    (-14 against -2.5 for 14 actions at 0.2), so the temperature would shrink only slowly while its bonus
    drove the noise up (docs/experiments.md, *From zero on the estimator*)."""
    return float(cfg.initial_log_std(n_actions).sum()) + n_actions * 0.5 * math.log(2.0 * math.pi * math.e)


def algo_kwargs(cfg: TrainConfig, n_actions: int | None = None) -> dict[str, Any]:
    """The hyperparameters of the config's algorithm (also applied to a resumed model); off-policy,
    ``n_actions`` (the env's action size) sets :func:`target_entropy` (None: SB3's default)."""
    if cfg.algo == "ppo":
        return ppo_kwargs(cfg)
    return dict(learning_rate=cfg.learning_rate, buffer_size=cfg.buffer_size,
                learning_starts=0, batch_size=cfg.batch_size, tau=cfg.tau, gamma=cfg.gamma,
                train_freq=(cfg.n_steps, "step"), gradient_steps=cfg.gradient_steps,
                ent_coef=f"auto_{INITIAL_ENT_COEF}",
                target_entropy="auto" if n_actions is None else target_entropy(cfg, n_actions),
                use_sde=cfg.use_sde, sde_sample_freq=cfg.sde_sample_freq)


def ppo_kwargs(cfg: TrainConfig) -> dict[str, Any]:
    """The PPO hyperparameters of the config (also applied to a resumed model)."""
    names = ("learning_rate", "n_steps", "batch_size", "n_epochs", "gamma", "gae_lambda", "clip_range",
             "ent_coef", "vf_coef", "max_grad_norm", "target_kl", "use_sde", "sde_sample_freq")
    return {n: getattr(cfg, n) for n in names}


def _action_head(model: BaseAlgorithm,
                 init_action: tuple[float, ...]) -> tuple[torch.nn.Linear, torch.Tensor]:
    """The policy's mean-action layer and the bias that makes its output ``init_action`` (default 0) with
    zero weights: PPO's ``action_net`` and ``init_action``; an off-policy actor squashes its Gaussian by
    tanh, so its ``mu`` and ``artanh(init_action)``."""
    n = model.action_space.shape[0]
    if init_action and len(init_action) != n:
        raise ValueError(f"TrainConfig.init_action has {len(init_action)} values: the env's action has {n}")
    a0 = torch.as_tensor(init_action or [0.0] * n, dtype=torch.float32)
    if isinstance(model, OffPolicyAlgorithm):
        return model.actor.mu, torch.atanh(a0.clamp(-0.999, 0.999))
    return model.policy.action_net, a0


def set_log_std(model: BaseAlgorithm, log_std: float | np.ndarray) -> None:
    """Set the policy's log standard deviation, one value or one per action component: PPO's
    ``log_std`` parameter (with gSDE, each component's column); an off-policy actor's log-std layer
    gets zero weights and the bias ``log_std`` (state-independent, as PPO's); with gSDE its parameter."""
    params = model.actor.log_std if isinstance(model, OffPolicyAlgorithm) else model.policy.log_std
    with torch.no_grad():
        value = torch.as_tensor(log_std, dtype=torch.float32)
        if isinstance(params, torch.nn.Linear):
            params.weight.zero_()
            params.bias.copy_(value.expand_as(params.bias))
        else:
            params.copy_(value.expand_as(params))


def zero_action_head(model: BaseAlgorithm, init_action: tuple[float, ...] = (),
                     log_std: float | np.ndarray | None = None) -> None:
    """Zero the weights of the policy's output layer and set its bias to ``init_action`` (default 0):
    the mean action is then ``init_action`` for every observation (0: the model-based baseline) while
    the gradient w.r.t. the layer is not zero. ``log_std`` given: :func:`set_log_std` too (an off-policy
    actor then starts with PPO's state-independent exploration noise)."""
    layer, bias = _action_head(model, init_action)
    with torch.no_grad():
        layer.weight.zero_()
        layer.bias.copy_(bias)
    if log_std is not None:
        set_log_std(model, log_std)


def decay_action_head(model: BaseAlgorithm, init_action: tuple[float, ...], decay: float,
                      skip: tuple[int, ...] = ()) -> None:
    """Move the policy's output layer the fraction ``decay`` of the way back to the state
    :func:`zero_action_head` gives it: ``W <- (1 - decay) W``, ``b <- b0 + (1 - decay) (b - b0)``, except
    the rows of the action components ``skip`` (indices), left as they are. The hidden layers are left
    alone; with the weights at zero the mean action is ``init_action`` wherever the observation is, so
    this is weight decay toward the initial policy."""
    layer, bias = _action_head(model, init_action)
    keep = torch.full_like(bias, 1.0 - decay)
    keep[list(skip)] = 1.0
    with torch.no_grad():
        layer.weight.mul_(keep[:, None])
        layer.bias.copy_(bias + keep * (layer.bias - bias))


class TrainedPolicy:
    """A saved model with its VecNormalize statistics (eval mode) and training config, for rollouts."""

    def __init__(self, model: BaseAlgorithm, obs_norm: VecNormalize | None, config: TrainConfig | None,
                 path: Path):
        self.model, self.obs_norm, self.config, self.path = model, obs_norm, config, Path(path)
        if obs_norm is not None:
            obs_norm.training = False

    @classmethod
    def load(cls, path: Path, device: str = "cpu") -> TrainedPolicy:
        """Load ``path`` (a model zip) and the statistics :func:`find_vecnormalize` finds for it;
        raises FileNotFoundError when either is missing."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"policy {path}: no such file")
        stats = find_vecnormalize(path)
        if stats is None:
            raise FileNotFoundError(
                f"policy {path}: no VecNormalize statistics beside it (looked for "
                f"<prefix>_vecnormalize_<N>_steps.pkl, {STATS_FILE}, {path.stem}/{STATS_FILE})"
            )
        with open(stats, "rb") as f:
            obs_norm = pickle.load(f)
        config = find_config(path)
        cls_algo = algorithm(config.algo if config is not None else "ppo")
        return cls(cls_algo.load(path, device=device), obs_norm, config, path)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic action (the Gaussian's mean, clipped to the action space) for one observation."""
        o = obs[None]
        if self.obs_norm is not None:
            o = self.obs_norm.normalize_obs(o)
        action, _ = self.model.predict(o, deterministic=True)
        return action[0]


# ---------------------------------------------------------------------------- callbacks
class WalkMetricsCallback(BaseCallback):
    """TensorBoard scalars from the walking env's ``info``, one value per rollout (absent when the
    rollout has no finished episode): ``walk/fall_rate`` (fraction of the episodes ended in the
    rollout with ``info["fell"]``), ``walk/episodes``, ``walk/distance_m`` (forward CoM travel at the
    episode end); per env step: ``walk/dcm_err_mm`` (|DCM - reference| in the horizontal plane),
    ``walk/residual_abs/<action>`` (mean |a_i| of the clipped action), ``walk/residual_abs_mean``,
    ``walk/t_ss``, ``walk/t_ds`` (commanded timing, s) and ``walk/reward/<term>``. Also writes a
    TensorBoard custom-scalars layout ("walking") that groups them with the evaluation's.
    Usable from rl_zoo3 (``callback: train.ppo.WalkMetricsCallback``)."""

    def _on_training_start(self) -> None:
        env = self.training_env
        # not a WalkEnv: the components are numbered
        self._names = tuple(env.get_attr("action_names", [0])[0]) if env.has_attr("action_names") else ()
        layout = {"walking": {
            "fall rate": ["Multiline", ["walk/fall_rate", "eval/fall_rate"]],
            "distance, m": ["Multiline", ["walk/distance_m", "eval/distance_m"]],
            "DCM error, mm": ["Multiline", ["walk/dcm_err_mm"]],
            "residual |a|": ["Multiline", ["walk/residual_abs"]],
            "step timing, s": ["Multiline", ["walk/t_ss", "walk/t_ds"]],
            "reward terms": ["Multiline", ["walk/reward/"]],
        }}
        for fmt in self.logger.output_formats:
            if isinstance(fmt, TensorBoardOutputFormat):
                fmt.writer.add_custom_scalars(layout)

    def _on_rollout_start(self) -> None:
        self._abs = None
        self._n = 0
        self._sums: dict[str, float] = {}
        self._counts: dict[str, int] = {}
        self._fell: list[bool] = []
        self._dist: list[float] = []

    def _add(self, key: str, value: float) -> None:
        self._sums[key] = self._sums.get(key, 0.0) + value
        self._counts[key] = self._counts.get(key, 0) + 1

    def _on_step(self) -> bool:
        a = np.abs(np.asarray(self.locals.get("clipped_actions", self.locals["actions"]), dtype=float))
        a = a.reshape(a.shape[0], -1)
        self._abs = a.sum(axis=0) if self._abs is None else self._abs + a.sum(axis=0)
        self._n += a.shape[0]
        for info, done in zip(self.locals["infos"], self.locals["dones"]):
            if "dcm" in info and "dcm_ref" in info:
                e = np.asarray(info["dcm"][:2]) - np.asarray(info["dcm_ref"][:2])
                self._add("dcm_err_mm", 1e3 * float(np.hypot(e[0], e[1])))
            for key in ("t_ss", "t_ds"):
                if key in info:
                    self._add(key, float(info[key]))
            for term in REWARD_TERMS:
                if f"reward_{term}" in info:
                    self._add(f"reward/{term}", float(info[f"reward_{term}"]))
            if done:
                self._fell.append(bool(info.get("fell", False)))
                self._dist.append(float(info.get("distance_m", math.nan)))
        return True

    def _on_rollout_end(self) -> None:
        rec = self.logger.record
        if self._n:
            mean_abs = self._abs / self._n
            names = self._names if len(self._names) == mean_abs.size else range(mean_abs.size)
            for name, v in zip(names, mean_abs):
                rec(f"walk/residual_abs/{name}", float(v))
            rec("walk/residual_abs_mean", float(mean_abs.mean()))
        for key, s in self._sums.items():
            rec(f"walk/{key}", s / self._counts[key])
        if self._fell:
            rec("walk/fall_rate", float(np.mean(self._fell)))
            rec("walk/episodes", len(self._fell))
            rec("walk/distance_m", float(np.nanmean(self._dist)) if np.isfinite(self._dist).any() else 0.0)


class PushCurriculumCallback(BaseCallback):
    """The push task's curriculum (``WalkEnv(push_task=...)``): after every ``task.window`` finished
    training episodes, the level moves by :func:`~toro_gym.envs.randomize.curriculum_update` on their
    survival rate and is set on every training env (``set_push_level``; an env's episode in progress
    keeps its pushes). Logs ``curriculum/level`` and ``curriculum/survival`` per rollout. The level is
    written to ``path`` (atomically) at each change and read back from it on resume."""

    def __init__(self, task: PushTaskConfig, path: Path):
        super().__init__()
        self.task = task
        self.path = Path(path)
        self.level = task.level
        if self.path.exists():
            self.level = float(json.loads(self.path.read_text())["level"])
        self._survived: list[bool] = []
        self._last_survival = math.nan

    def _on_training_start(self) -> None:
        self.training_env.env_method("set_push_level", self.level)

    def _on_step(self) -> bool:
        for info, done in zip(self.locals["infos"], self.locals["dones"]):
            if done:
                self._survived.append(not info.get("fell", False))
        if len(self._survived) >= self.task.window:
            self._last_survival = float(np.mean(self._survived))
            self._survived = []
            level = curriculum_update(self.level, self._last_survival, self.task)
            if level != self.level:
                self.level = level
                self.training_env.env_method("set_push_level", level)
                text = json.dumps({"level": level, "num_timesteps": self.num_timesteps}) + "\n"
                atomic_write(self.path, lambda f: f.write(text.encode()))
        return True

    def _on_rollout_end(self) -> None:
        self.logger.record("curriculum/level", self.level)
        self.logger.record("curriculum/impulse_Ns", self.task.impulse(self.level))
        if math.isfinite(self._last_survival):
            self.logger.record("curriculum/survival", self._last_survival)


class HeadDecayCallback(BaseCallback):
    """``TrainConfig.head_decay``: :func:`decay_action_head` at the end of every rollout (before its
    update)."""

    def __init__(self, init_action: tuple[float, ...], decay: float, skip: tuple[int, ...] = ()):
        super().__init__()
        self.init_action, self.decay, self.skip = init_action, decay, skip

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        decay_action_head(self.model, self.init_action, self.decay, self.skip)
        weight = _action_head(self.model, ())[0].weight.detach()
        self.logger.record("train/action_head_norm", float(weight.norm()))


class ResidualInitCallback(BaseCallback):
    """rl_zoo3 hook (``callback: train.ppo.ResidualInitCallback``): :func:`zero_action_head` at the start
    of a fresh run, so that rl_zoo3 also starts from the baseline (a continued run is left alone)."""

    def _on_training_start(self) -> None:
        if self.model.num_timesteps == 0:
            zero_action_head(self.model)

    def _on_step(self) -> bool:
        return True


class AtomicCheckpointCallback(CheckpointCallback):
    """CheckpointCallback that saves the model and its VecNormalize statistics atomically
    (``<prefix>_<N>_steps.zip`` and ``<prefix>_vecnormalize_<N>_steps.pkl``); :meth:`save` on demand."""

    def _on_step(self) -> bool:
        if self.save_freq > 0 and self.n_calls % self.save_freq == 0:
            self.save()
        return True

    def save(self) -> Path:
        steps = self.model.num_timesteps
        model_path, stats_path = checkpoint_paths(Path(self.save_path), steps, self.name_prefix)
        if isinstance(self.model, OffPolicyAlgorithm):  # before the model: a checkpoint has its buffer
            with deferred_interrupts():
                atomic_write(replay_buffer_path(Path(self.save_path), self.name_prefix),
                             self.model.save_replay_buffer)
        save_policy(self.model, model_path, stats_path)
        if self.verbose >= 1:
            print(f"checkpoint: {model_path}", flush=True)
        return model_path


class SaveBestCallback(BaseCallback):
    """``callback_on_new_best`` of the EvalCallback: ``best_model.zip`` + ``vecnormalize.pkl``, atomically."""

    def __init__(self, folder: Path):
        super().__init__()
        self.folder = Path(folder)

    def _on_step(self) -> bool:
        save_policy(self.model, self.folder / "best_model.zip", self.folder / STATS_FILE)
        return True


class WalkEvalCallback(EvalCallback):
    """EvalCallback on the same episodes every time (the eval envs are reseeded with ``eval_seed``
    before each evaluation) that also logs ``eval/fall_rate`` and ``eval/distance_m``."""

    def __init__(self, *args, eval_seed: int, **kwargs):
        super().__init__(*args, **kwargs)
        self.eval_seed = eval_seed
        self._fell: list[bool] = []
        self._dist: list[float] = []

    def _on_step(self) -> bool:
        if self.eval_freq > 0 and self.n_calls % self.eval_freq == 0:
            self.eval_env.seed(self.eval_seed)
            self._fell, self._dist = [], []
        return super()._on_step()

    def _log_success_callback(self, locals_: dict[str, Any], globals_: dict[str, Any]) -> None:
        super()._log_success_callback(locals_, globals_)
        if locals_["done"]:
            info = locals_["info"]
            self._fell.append(bool(info.get("fell", False)))
            self._dist.append(float(info.get("distance_m", 0.0)))
            # recorded before the EvalCallback dumps its results: the means over all eval episodes
            self.logger.record("eval/fall_rate", float(np.mean(self._fell)))
            self.logger.record("eval/distance_m", float(np.mean(self._dist)))


# ---------------------------------------------------------------------------- training
@dataclass(frozen=True)
class TrainResult:
    """What :func:`train` leaves behind."""

    model_path: Path
    """``<out>/model.zip`` (its statistics: ``<out>/vecnormalize.pkl``)."""
    checkpoint_path: Path
    """The checkpoint written last, named by its step count."""
    num_timesteps: int
    interrupted: bool
    """True when Ctrl-C / SIGTERM stopped the run (its state is saved)."""


class RunError(ValueError):
    """The run cannot start as asked (nothing to resume, a run already there, a frozen field changed)."""


def _raise_keyboard_interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def _write_config(cfg: TrainConfig) -> None:
    text = json.dumps(cfg.to_json(), indent=2) + "\n"
    atomic_write(cfg.out / CONFIG_FILE, lambda f: f.write(text.encode()))


def _resume_checkpoint(cfg: TrainConfig) -> tuple[Path, Path]:
    """The (model, statistics) to resume from; raises RunError when there is none or ``cfg`` changes a
    :data:`FROZEN_ON_RESUME` field of the run's config.json."""
    saved = find_config(cfg.out / "checkpoints" / MODEL_FILE)  # the run's config.json, one folder up
    if saved is not None:
        changed = [n for n in FROZEN_ON_RESUME if getattr(saved, n) != getattr(cfg, n)]
        if changed:
            raise RunError(f"--resume: {changed} differ from the run's config.json; they cannot change")
    found = latest_checkpoint(cfg.out / "checkpoints", cfg.algo)
    if found is None:
        raise RunError(f"--resume: no {cfg.algo} checkpoint (model and statistics) in "
                       f"{cfg.out / 'checkpoints'}")
    return found[0], found[1]


def _load_for_resume(cfg: TrainConfig, model_path: Path, stats_path: Path, venv: VecEnv,
                     tb: Path) -> BaseAlgorithm:
    vn = VecNormalize.load(str(stats_path), venv)
    vn.training = True
    model = trainer(cfg).load(model_path, env=vn, device=cfg.device, tensorboard_log=str(tb),
                              verbose=cfg.verbose, **algo_kwargs(cfg, venv.action_space.shape[0]))
    buffer = replay_buffer_path(model_path.parent, cfg.algo)
    if isinstance(model, OffPolicyAlgorithm) and buffer.exists():
        model.load_replay_buffer(buffer)
    model.set_random_seed(cfg.seed + model.num_timesteps)
    print(f"resuming {model_path} at {model.num_timesteps} steps", flush=True)
    return model


def train(cfg: TrainConfig) -> TrainResult:
    """Train (or resume) as ``cfg`` says; always leaves a loadable model and checkpoint behind, also
    after Ctrl-C, SIGTERM or an exception (which is re-raised after saving)."""
    ckpt_dir = cfg.out / "checkpoints"
    if cfg.resume:
        resume_from = _resume_checkpoint(cfg)
    elif any(latest_checkpoint(ckpt_dir, a) is not None for a in ALGOS):
        raise RunError(f"{cfg.out} already holds a run: pass --resume to continue it, or another --out")
    torch.set_num_threads(cfg.torch_threads)
    n = cfg.n_envs or len(available_cores())
    cfg = dataclasses.replace(cfg, n_envs=n)
    tb = cfg.out / "tb"
    venv = make_vec_env(cfg, n)
    eval_env = None
    graceful = False  # until learn() returns: the workers may hold unread replies
    try:
        if cfg.resume:
            model = _load_for_resume(cfg, *resume_from, venv, tb)
        else:
            set_random_seed(cfg.seed)
            vn = VecNormalize(venv, norm_obs=cfg.norm_obs, norm_reward=cfg.norm_reward, clip_obs=cfg.clip_obs,
                              gamma=cfg.gamma)
            model = trainer(cfg)("MlpPolicy", vn, policy_kwargs=policy_kwargs(cfg), tensorboard_log=str(tb),
                                 seed=cfg.seed, device=cfg.device, verbose=cfg.verbose,
                                 **algo_kwargs(cfg, venv.action_space.shape[0]))
            log_std = cfg.initial_log_std(venv.action_space.shape[0])
            if cfg.zero_init_action:
                zero_action_head(model, cfg.init_action, log_std)
            elif cfg.action_log_std:
                set_log_std(model, log_std)
        _write_config(cfg)
        checkpoint = AtomicCheckpointCallback(
            max(cfg.checkpoint_freq // n, 1) if cfg.checkpoint_freq else 0, str(ckpt_dir),
            name_prefix=cfg.algo, verbose=cfg.verbose,
        )
        callbacks: list[BaseCallback] = [WalkMetricsCallback(), checkpoint]
        task = venv.get_attr("push_task", [0])[0] if venv.has_attr("push_task") else None
        if task is not None:
            callbacks.append(PushCurriculumCallback(task, cfg.out / CURRICULUM_FILE))
        if cfg.head_decay > 0:
            callbacks.append(HeadDecayCallback(cfg.init_action, cfg.head_decay,
                                               cfg.action_indices(cfg.head_decay_skip)))
        if cfg.eval_freq > 0:
            n_eval = min(n, cfg.eval_episodes)
            eval_env = VecNormalize(make_vec_env(cfg, n_eval), training=False, norm_obs=cfg.norm_obs,
                                    norm_reward=False, clip_obs=cfg.clip_obs, gamma=cfg.gamma)
            callbacks.append(WalkEvalCallback(
                eval_env, n_eval_episodes=cfg.eval_episodes, eval_freq=max(cfg.eval_freq // n, 1),
                log_path=str(cfg.out / "eval"), best_model_save_path=None, deterministic=True,
                callback_on_new_best=SaveBestCallback(cfg.out / "best"), eval_seed=cfg.seed + 10_000,
                verbose=cfg.verbose,
            ))
        remaining = cfg.total_timesteps - model.num_timesteps
        interrupted = False
        graceful = remaining <= 0
        if remaining > 0:
            # also when started with SIGINT ignored (a background job): kill -INT then saves, too
            old_int = signal.signal(signal.SIGINT, signal.default_int_handler)
            old_term = signal.signal(signal.SIGTERM, _raise_keyboard_interrupt)
            print(f"training {cfg.env_id} with {n} envs from step {model.num_timesteps} to "
                  f"{cfg.total_timesteps}; output in {cfg.out}", flush=True)
            try:
                model.learn(remaining, callback=callbacks, progress_bar=cfg.progress_bar, log_interval=1,
                            reset_num_timesteps=not cfg.resume, tb_log_name=cfg.algo.upper())
                graceful = True
            except KeyboardInterrupt:
                interrupted = True
                print(f"\ninterrupted at {model.num_timesteps} steps: saving", flush=True)
            except BaseException:
                checkpoint.init_callback(model)
                checkpoint.save()
                save_policy(model, cfg.out / MODEL_FILE, cfg.out / STATS_FILE)
                raise
            finally:
                signal.signal(signal.SIGINT, old_int)
                signal.signal(signal.SIGTERM, old_term)
        checkpoint.init_callback(model)
        ckpt_path = checkpoint.save()
        save_policy(model, cfg.out / MODEL_FILE, cfg.out / STATS_FILE)
        print(f"saved {cfg.out / MODEL_FILE} ({model.num_timesteps} steps)", flush=True)
        return TrainResult(cfg.out / MODEL_FILE, ckpt_path, model.num_timesteps, interrupted)
    finally:
        for env in (eval_env, venv):
            if env is not None:
                close_vec_env(env, graceful)


def main(argv: list[str] | None = None) -> int:
    try:
        cfg = config_from_args(argv)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    try:
        result = train(cfg)
    except RunError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return EXIT_INTERRUPTED if result.interrupted else 0


if __name__ == "__main__":
    # run through the importable module, so that pickled classes refer to train.ppo, not __main__
    from train import ppo

    sys.exit(ppo.main())
