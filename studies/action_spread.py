"""How far a trained policy's deterministic action moves from its start, per component, against the
components that have no effect. Figures: docs/experiments.md (a prior toward the rules: ``push_reg``).

    python -m studies.action_spread --policy runs/push_reg/model.zip --seeds 70100 [--env-id ID]
        [--seconds S] [--json OUT]

Every episode runs ``--env-id`` (``toro_gym/WalkMixed-v0`` by default) with the env arguments that
define the policy's action and observation (``train.ppo.policy_env_kwargs``) and the policy's
deterministic action (``train.ppo.TrainedPolicy.act``). Per action component, over the env steps of all
episodes: the mean, standard deviation and largest magnitude of ``a - init_action`` (the training run's
start), and the component's range (``WalkEnv.action_ranges``). A component whose range is 0 changes
nothing in the episode, so what PPO learned on it is the noise of its updates alone: the spread of
those components (``inert``: the smallest and largest standard deviation) is the floor that the
others' (``acting``) must rise above before they show something learned. JSON: ``{"components": {name:
{range, mean, sd, max_abs}}, "inert": {n, sd_min, sd_max}, "acting": {...}, "episodes": [{seed, fell,
t}]}``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from eval._io import emit_json, map_episodes, seed_range

ENV_ID = "toro_gym/WalkMixed-v0"


def run_episode(task: dict[str, Any]) -> dict[str, Any]:
    """One episode of ``task["policy"]`` on ``task["env_id"]`` from ``task["seed"]`` (``task["seconds"]``:
    the episode's length, None = the id's): the deviations ``a - init_action``, one row per env step."""
    import gymnasium as gym

    import toro_gym  # noqa: F401  (registers the ids in a fresh worker)
    from train.ppo import TrainedPolicy, policy_env_kwargs

    policy = TrainedPolicy.load(Path(task["policy"]))
    kw = policy_env_kwargs(Path(task["policy"]))
    if task.get("seconds") is not None:
        kw["episode_seconds"] = task["seconds"]
    env = gym.make(task["env_id"], **kw)
    n = env.action_space.shape[0]
    start = np.array(policy.config.init_action if policy.config and policy.config.init_action else [0.0] * n)
    obs, _ = env.reset(seed=task["seed"])
    done, rows = False, []
    while not done:
        a = policy.act(obs)
        rows.append(a - start)
        obs, _, terminated, truncated, info = env.step(a)
        done = terminated or truncated
    out = {"seed": task["seed"], "fell": bool(terminated), "t": info["sim_time_s"], "dev": np.array(rows),
           "names": env.unwrapped.action_names, "ranges": env.unwrapped.action_ranges}
    env.close()
    return out


def _spread(sd: list[float]) -> dict[str, Any]:
    return {"n": len(sd), "sd_min": min(sd, default=float("nan")), "sd_max": max(sd, default=float("nan"))}


def run(policy: Path, seeds: list[int], env_id: str = ENV_ID, seconds: float | None = None,
        workers: int = 2) -> dict[str, Any]:
    """The spread of each component over all ``seeds``' episodes, and the inert / acting summaries."""
    if not Path(policy).is_file():
        raise ValueError(f"action_spread: policy = {str(policy)!r}: no such file")
    tasks = [dict(policy=str(policy), env_id=env_id, seed=s, seconds=seconds) for s in seeds]
    eps = map_episodes(run_episode, tasks, workers)
    dev = np.concatenate([e["dev"] for e in eps])
    names, ranges = eps[0]["names"], eps[0]["ranges"]
    comps = {n: {"range": r, "mean": float(dev[:, i].mean()), "sd": float(dev[:, i].std()),
                 "max_abs": float(np.abs(dev[:, i]).max())} for i, (n, r) in enumerate(zip(names, ranges))}
    return {"components": comps,
            "inert": _spread([c["sd"] for c in comps.values() if c["range"] == 0.0]),
            "acting": _spread([c["sd"] for c in comps.values() if c["range"] != 0.0]),
            "episodes": [{k: e[k] for k in ("seed", "fell", "t")} for e in eps]}


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m studies.action_spread", description=__doc__.split("\n")[0])
    p.add_argument("--policy", type=Path, required=True, help="a train.ppo model zip")
    p.add_argument("--seeds", type=seed_range, required=True, help="FIRST-LAST, inclusive")
    p.add_argument("--env-id", default=ENV_ID)
    p.add_argument("--seconds", type=float, default=None, help="episode length (default: the id's)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--json", type=Path, default=None)
    a = p.parse_args(argv)
    try:
        out = run(a.policy, a.seeds, a.env_id, a.seconds, a.workers)
    except ValueError as err:
        p.error(str(err))
    emit_json(out, a.json)


if __name__ == "__main__":
    main()
