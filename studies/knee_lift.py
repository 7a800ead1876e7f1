"""Does the CoM's height catch the foam's falls? The plan's CoM raised while a knee is near its limit.
Figures: the knee-lift table of docs/experiments.md (the knee's load, observed, and a lift on it).

    python -m studies.knee_lift --seeds 100-131 --gain 0 1 [--baseline] [--lift 0.1] [--json OUT]

Every episode runs ``toro_gym/WalkMixed-v0`` on its seed with the hand rules at gain 1 (``eval.compare``'s
``rules`` kind; ``--baseline``: without them) and the env's ``com_dz`` action set every env step from the
``knee_load`` observation (each knee's commanded torque over its limit)::

    com_dz = gain * clip((max(knee_load) - LOAD_ON) / (1 - LOAD_ON), 0, 1)

so the plan's CoM rises by up to ``gain * lift`` m (``com_height_range = lift``) while a knee carries more
than ``LOAD_ON`` of its limit, and goes back down when it does not. ``gain`` 0 is the rules (or the
baseline) exactly (the env's ``com_dz`` = 0 never replans). A hand rule for a measurement, not one of
the product's rules. The JSON is ``{gain: {"falls", "episodes", "per_episode": [{seed, fell, t, sat,
dz_mean_m, distance_m}]}}`` plus ``paired`` (each gain against the first, ``eval.compare.paired``: both
fell / only the first / only this one, McNemar's exact p); ``sat`` is the fraction of env steps with a
knee at its limit.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from eval._io import emit_json, map_episodes
from eval.compare import kind_action, kind_env_kwargs, paired

ENV_ID = "toro_gym/WalkMixed-v0"
LOAD_ON = 0.7
"""The knee load (|tau| / limit) above which the CoM starts to rise; full lift at 1."""


def lift_action(knee_load: np.ndarray, gain: float) -> float:
    """The rule's ``com_dz`` action from the ``knee_load`` observation (left, right)."""
    return gain * float(np.clip((float(np.max(knee_load)) - LOAD_ON) / (1.0 - LOAD_ON), 0.0, 1.0))


def run_episode(task: dict[str, Any]) -> dict[str, Any]:
    """One episode: ``task`` has ``seed``, ``gain``, ``lift`` (m), ``rules`` (bool) and optionally
    ``seconds`` (the episode's length; the id's 20 s without it)."""
    import gymnasium as gym

    import toro_gym  # noqa: F401  (registers the ids in a fresh worker)

    kind = "rules" if task["rules"] else "baseline"
    kw = kind_env_kwargs(kind, {})
    if task.get("seconds") is not None:
        kw["episode_seconds"] = task["seconds"]
    env = gym.make(ENV_ID, **kw, com_height_offset=True, com_height_range=task["lift"], knee_load_obs=True)
    action = kind_action(kind, env)
    i_dz = env.unwrapped.action_names.index("com_dz")
    load = [env.unwrapped.observation_names.index(f"knee_load[{i}]") for i in range(2)]
    obs, _ = env.reset(seed=task["seed"])
    done, saturated, steps, dz = False, 0, 0, []
    while not done:
        action[i_dz] = lift_action(obs[load], task["gain"])
        dz.append(float(action[i_dz]) * task["lift"])
        saturated += bool(obs[load].max() > 0.99)
        steps += 1
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
    env.close()
    return {"seed": task["seed"], "fell": bool(terminated), "t": info["sim_time_s"], "sat": saturated / steps,
            "dz_mean_m": float(np.mean(dz)), "distance_m": info["distance_m"]}


def run(seeds: list[int], gains: list[float], lift: float = 0.1, rules: bool = True,
        workers: int = 2) -> dict[str, Any]:
    """Every gain on the same seeds; the first gain is the reference of ``paired``."""
    if not 0.0 < lift <= 0.1:
        raise ValueError(f"knee_lift: lift = {lift!r}: must be in (0, 0.1] m (the env's com_height_range)")
    bad = [g for g in gains if not 0.0 <= g <= 1.0]
    if bad or not gains:
        raise ValueError(f"knee_lift: gains = {gains!r}: one or more values in [0, 1]")
    tasks = [dict(seed=s, gain=g, lift=lift, rules=rules) for g in gains for s in seeds]
    results = map_episodes(run_episode, tasks, workers)
    out: dict[str, Any] = {}
    for i, g in enumerate(gains):
        eps = results[i * len(seeds):(i + 1) * len(seeds)]
        out[str(g)] = {"falls": sum(e["fell"] for e in eps), "episodes": len(eps), "per_episode": eps}
    ref = out[str(gains[0])]["per_episode"]
    out["paired"] = {str(g): paired(ref, out[str(g)]["per_episode"]) for g in gains[1:]}
    return out


def _seed_range(text: str) -> list[int]:
    lo, _, hi = text.partition("-")
    try:
        first, last = int(lo), int(hi or lo)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--seeds {text!r}: must be FIRST-LAST (inclusive) or one seed") \
            from None
    if last < first:
        raise argparse.ArgumentTypeError(f"--seeds {text!r}: LAST must be at least FIRST")
    return list(range(first, last + 1))


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m studies.knee_lift", description=__doc__.split("\n")[0])
    p.add_argument("--seeds", type=_seed_range, required=True, help="FIRST-LAST, inclusive")
    p.add_argument("--gain", type=float, nargs="+", default=[0.0, 1.0], help="lift gains, in [0, 1]")
    p.add_argument("--lift", type=float, default=0.1, help="com_height_range: the lift at gain 1, m")
    p.add_argument("--baseline", action="store_true", help="without the hand rules (the baseline)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--json", type=Path, default=None)
    a = p.parse_args(argv)
    try:
        out = run(a.seeds, a.gain, a.lift, not a.baseline, a.workers)
    except ValueError as err:
        p.error(str(err))
    emit_json(out, a.json)


if __name__ == "__main__":
    main()
