"""Does the CoM's height catch the foam's falls? The knee lift's gain, atop the other hand rules.
Figures: the knee-lift table of docs/experiments.md (the knee's load, observed, and a lift on it).

    python -m studies.knee_lift --seeds 100-131 --gain 0 1 [--baseline] [--json OUT]

Every episode runs ``toro_gym/WalkMixed-v0`` on its seed as ``eval.compare``'s ``rules`` kind (the arm
reflex and DCM stepping at gain 1; ``--baseline``: at gain 0, the paper's controller) with the knee lift
(``toro_gym.rules.knee_lift``: the plan's CoM raised by up to ``gain`` x 0.1 m while a knee carries more
than 70 % of its torque limit) at each ``gain``; gain 0 is the rules (or the baseline) exactly, gain 1
the ``rules`` kind. The JSON is ``{gain: {"falls", "episodes", "per_episode": [{seed, fell, t, sat,
dz_mean_m, distance_m}]}}`` plus ``paired`` (each gain against the first, ``eval.compare.paired``: both
fell / only the first / only this one, McNemar's exact p); ``sat`` is the fraction of env steps with a
knee at its limit, ``dz_mean_m`` the mean CoM height offset of the plan.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from eval._io import emit_json, map_episodes, seed_range
from eval.compare import RULE_ACTIONS, kind_action, kind_env_kwargs, paired

ENV_ID = "toro_gym/WalkMixed-v0"
LIFT = "lift_gain"
OTHER_RULES = tuple(n for n in RULE_ACTIONS if n != LIFT)
"""The rules' gains that ``--baseline`` sets to 0 (all but the knee lift's)."""


def run_episode(task: dict[str, Any]) -> dict[str, Any]:
    """One episode: ``task`` has ``seed``, ``gain`` (the knee lift's), ``rules`` (bool: the other rules at
    gain 1, else 0) and optionally ``seconds`` (the episode's length; the id's 20 s without it)."""
    import gymnasium as gym

    import toro_gym  # noqa: F401  (registers the ids in a fresh worker)

    kw = kind_env_kwargs("rules", {})
    if task.get("seconds") is not None:
        kw["episode_seconds"] = task["seconds"]
    env = gym.make(ENV_ID, **kw, knee_load_obs=True)
    names = env.unwrapped.action_names
    action = kind_action("rules", env)
    action[names.index(LIFT)] = task["gain"]
    if not task["rules"]:
        action[[names.index(n) for n in OTHER_RULES]] = 0.0
    load = [env.unwrapped.observation_names.index(f"knee_load[{i}]") for i in range(2)]
    obs, _ = env.reset(seed=task["seed"])
    done, saturated, steps, dz = False, 0, 0, []
    while not done:
        saturated += bool(obs[load].max() > 0.99)
        steps += 1
        obs, _, terminated, truncated, info = env.step(action)
        dz.append(env.unwrapped.loop.commanded_com_offset)
        done = terminated or truncated
    env.close()
    return {"seed": task["seed"], "fell": bool(terminated), "t": info["sim_time_s"], "sat": saturated / steps,
            "dz_mean_m": float(np.mean(dz)), "distance_m": info["distance_m"]}


def run(seeds: list[int], gains: list[float], rules: bool = True, workers: int = 2) -> dict[str, Any]:
    """Every gain on the same seeds; the first gain is the reference of ``paired``."""
    bad = [g for g in gains if not 0.0 <= g <= 1.0]
    if bad or not gains:
        raise ValueError(f"knee_lift: gains = {gains!r}: one or more values in [0, 1]")
    tasks = [dict(seed=s, gain=g, rules=rules) for g in gains for s in seeds]
    results = map_episodes(run_episode, tasks, workers)
    out: dict[str, Any] = {}
    for i, g in enumerate(gains):
        eps = results[i * len(seeds):(i + 1) * len(seeds)]
        out[str(g)] = {"falls": sum(e["fell"] for e in eps), "episodes": len(eps), "per_episode": eps}
    ref = out[str(gains[0])]["per_episode"]
    out["paired"] = {str(g): paired(ref, out[str(g)]["per_episode"]) for g in gains[1:]}
    return out


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m studies.knee_lift", description=__doc__.split("\n")[0])
    p.add_argument("--seeds", type=seed_range, required=True, help="FIRST-LAST, inclusive")
    p.add_argument("--gain", type=float, nargs="+", default=[0.0, 1.0], help="lift gains, in [0, 1]")
    p.add_argument("--baseline", action="store_true", help="without the other hand rules (the baseline)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--json", type=Path, default=None)
    a = p.parse_args(argv)
    try:
        out = run(a.seeds, a.gain, not a.baseline, a.workers)
    except ValueError as err:
        p.error(str(err))
    emit_json(out, a.json)


if __name__ == "__main__":
    main()
