"""Env workers for vector envs (gymnasium ``AsyncVectorEnv``, SB3 ``SubprocVecEnv``): a picklable
constructor that can pin its worker process to one core.

A vector env steps its workers in lock-step: each step waits for the slowest worker. With one worker
per core, the scheduler moving a worker between cores (or two workers briefly sharing one while the
other core runs the learner) stalls every other worker too; pinning worker ``i`` to core ``i`` keeps
each on its own core (``python -m eval.bench_env`` on 2 cores: scaling 1.86 and 1.84 pinned, 1.64
with ``--no-pin``; see docs/env.md).
"""

from __future__ import annotations

import math
import multiprocessing
import os
import signal
from typing import Any

import gymnasium as gym

import toro_gym


def available_cores() -> list[int]:
    """The cores this process may run on (all of ``os.cpu_count()`` where affinity is not supported)."""
    try:
        return sorted(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return list(range(os.cpu_count() or 1))


def pin_to_core(index: int) -> int | None:
    """Pin this process to its ``index``-th available core (modulo their number); returns the core,
    or None where the platform cannot pin (then nothing changes)."""
    if not hasattr(os, "sched_setaffinity"):
        return None
    cores = available_cores()
    core = cores[index % len(cores)]
    os.sched_setaffinity(0, {core})
    return core


def make_kwargs(env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """``gym.make`` keyword arguments: ``env_kwargs`` plus, when they set ``episode_seconds``, a
    ``max_episode_steps`` that lets the episode run its full length."""
    kw = dict(env_kwargs)
    if "episode_seconds" in kw and "max_episode_steps" not in kw:
        dt = kw.get("policy_dt", toro_gym.WALK_POLICY_DT)
        kw["max_episode_steps"] = math.ceil(kw["episode_seconds"] / dt - 1e-9)
    return kw


class EnvFactory:
    """Picklable env constructor for vector-env workers.

    Args:
        env_id: registered id.
        env_kwargs: ``gym.make`` keyword arguments (through :func:`make_kwargs`).
        ignore_sigint: the worker ignores SIGINT (Ctrl-C reaches the whole process group, and only
            the learner should react, by saving a checkpoint).
        core: pin the worker process to this available core (:func:`pin_to_core`); None leaves it
            to the scheduler. A call in the main process never pins (gymnasium's ``AsyncVectorEnv``
            builds its first env there to read the spaces: pinning it would pin the main process,
            and with it every worker forked after it, to one core).
    """

    def __init__(self, env_id: str, env_kwargs: dict[str, Any], ignore_sigint: bool, core: int | None = None):
        self.env_id, self.kwargs, self.ignore_sigint = env_id, make_kwargs(env_kwargs), ignore_sigint
        self.core = core

    def __call__(self) -> gym.Env:
        if self.ignore_sigint:
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        if self.core is not None and multiprocessing.parent_process() is not None:
            pin_to_core(self.core)
        return gym.make(self.env_id, **self.kwargs)
