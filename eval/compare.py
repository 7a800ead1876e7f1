"""The baseline (zero residual), the hand rules alone and a trained residual policy on the same seeds.

    python -m eval.compare --policy runs/ppo/model.zip --episodes 20 --json out/compare.json --report out/cmp
    python -m eval.compare --kinds baseline rules policy --policy P --terrains mixed --episodes 300 \
        --seeds-from 50000 --json out/mixed.json
    python -m eval.compare --merge out/mixed_a.json out/mixed_b.json --json out/mixed.json
    python -m eval.compare --kinds rules --set t_ss=-0.5 t_ds=-0.5 --terrains mixed --episodes 60 \
        --seeds-from 70270 --json out/rules_fast.json

Each terrain runs its registered id (``toro_gym/Walk<Terrain>-v0``) with that id's default challenge
settings: flat is undisturbed, mixed is the challenge course. Episode ``i`` of a terrain is
``reset(seed=seeds_from + i)`` for every kind: ``baseline`` (action 0: the paper's controller),
``rules`` (the hand rules of ``toro_gym.rules`` alone at their default gains, no learned part: the
arm reflex at gain 1, DCM stepping at K = 1 with foothold ranges 0.2 / 0.06 m and the knee lift at gain
1, ``RULES_ENV_KWARGS``, every other component 0) and ``policy`` (deterministic actions
of the model at ``--policy``, observations normalized by the VecNormalize statistics beside it, in
eval mode). The env arguments that define actions and observations (``train.ppo.POLICY_ENV_KWARGS``:
policy_dt, the residual ranges, the arm reflex and DCM stepping flags) are the training run's, read from
its config.json. Episodes run in ``--workers``
processes; the result depends only on the seeds, not on the worker count. ``--set NAME=VALUE ...``
holds action components of the constant kinds (baseline, rules) at a value in [-1, 1] (their
``action_overrides``): a probe of one residual's leverage, recorded in the config as
``action_overrides``.

The JSON is ``{terrain: {"baseline": {...}, "rules": {...}, "policy": {...}, "paired": {...}}}`` (the
kinds run) with ``fall_rate``, ``fall_rate_ci95``
(Wilson), ``distance_m_mean``, ``dcm_err_mean_mm`` [x, y], ``com_err_mean_mm`` [x, y],
``tau_max_jump_Nm_mean``, ``energy_J_mean``, ``episodes`` and, per episode, ``per_episode``; with both
controllers run, each controller's ``distance_matched`` holds its falls on the stretch of the
course both walked (:func:`distance_matched`); ``paired`` holds, for each pair of kinds run
(``"baseline_vs_policy"``...), the seed-by-seed counts and McNemar's exact test (:func:`paired`); the
resolved arguments go beside it
(``<json>.config.json``). Every episode depends on its seed and kind alone, so an evaluation split into
runs (other seeds, other kinds, other sittings) merges into the single run's JSON (``--merge``,
:func:`merge`). ``--report DIR`` writes ``report.md``, ``fall_rate.png``, ``distance.png`` and
a video of one policy episode on the mixed course.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from eval._io import map_episodes, single_threaded_blas
from toro_gym import WALK_POLICY_DT, WALK_TERRAINS, env_id
from toro_gym.constants import GRAVITY, TOTAL_MASS

KINDS = ("baseline", "rules", "policy")
CONSTANT_KINDS = ("baseline", "rules")
"""The kinds whose action is a constant (``kind_action``), on which ``--set`` may hold components."""
RULES_ENV_KWARGS = {"arm_reflex": True, "arm_range": 1.0, "dcm_stepping": True, "dcm_step_range": 1.0,
                    "step_range_x": 0.2, "step_range_y": 0.06, "knee_lift": True, "knee_lift_range": 1.0}
"""The ``rules`` kind's env arguments; its action is 1 on ``RULE_ACTIONS`` (every gain 1), 0 elsewhere."""
RULE_ACTIONS = ("arm", "step_gain", "lift_gain")
"""The hand rules' gain components: the arm reflex, DCM stepping, the knee lift."""
VIDEO_TERRAIN = "mixed"
VIDEO_FPS = 25
VIDEO_SIZE = (480, 360)
"""Video frame width, height, px."""
Z95 = 1.959963984540054
"""Two-sided 95 % standard-normal quantile."""
MATCH_TOLERANCE_M = 0.15
"""How far beyond the other controller's end a fall still counts as on the common stretch (one
step of the mixed course), m; see :func:`distance_matched`."""


def wilson_interval(k: int, n: int, z: float = Z95) -> list[float]:
    """Wilson score interval [lo, hi] of a binomial proportion ``k / n`` ([0, 1] for ``n = 0``)."""
    if n == 0:
        return [0.0, 1.0]
    p = k / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1.0 - p) / n + z * z / (4 * n * n)) / denom
    # exact at the ends (k = 0: lo = 0; k = n: hi = 1), where rounding would land a hair inside
    return [0.0 if k == 0 else max(0.0, centre - half), 1.0 if k == n else min(1.0, centre + half)]


# ---------------------------------------------------------------------------- episodes (worker side)
_POLICY = None  # the worker's TrainedPolicy, loaded on its first policy episode


def _policy(path: str):
    global _POLICY
    if _POLICY is None or str(_POLICY.path) != path:
        import torch

        from train.ppo import TrainedPolicy

        torch.set_num_threads(1)
        _POLICY = TrainedPolicy.load(Path(path))
    return _POLICY


def mcnemar_p(b: int, c: int) -> float:
    """Two-sided exact McNemar p-value of ``b`` and ``c`` discordant pairs: the binomial test of
    ``min(b, c)`` successes in ``b + c`` trials at 1/2 (1 without discordant pairs)."""
    n = b + c
    if n == 0:
        return 1.0
    k = min(b, c)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2.0**n
    return min(1.0, 2.0 * tail)


def paired(a: list[dict[str, Any]], b: list[dict[str, Any]]) -> dict[str, Any]:
    """Seed-by-seed falls of two kinds on the same seeds: ``both_fell``, ``only_a_fell``, ``only_b_fell``,
    ``neither_fell``, the fall-rate difference ``b - a`` with its 95 % Wald interval for paired
    proportions, and McNemar's exact ``mcnemar_p``."""
    if [e["seed"] for e in a] != [e["seed"] for e in b]:
        raise ValueError("paired: the two kinds' episodes must have the same seeds")
    fa = [bool(e["fell"]) for e in a]
    fb = [bool(e["fell"]) for e in b]
    n = len(fa)
    both = sum(x and y for x, y in zip(fa, fb))
    only_a = sum(fa) - both
    only_b = sum(fb) - both
    diff = (only_b - only_a) / n if n else 0.0
    se = math.sqrt(max(0.0, (only_a + only_b) / n - diff * diff) / n) if n else 0.0
    return {"episodes": n, "both_fell": both, "only_a_fell": only_a, "only_b_fell": only_b,
            "neither_fell": n - both - only_a - only_b, "fall_rate_diff": diff,
            "fall_rate_diff_ci95": [diff - Z95 * se, diff + Z95 * se], "mcnemar_p": mcnemar_p(only_a, only_b)}


def kind_action(kind: str, env) -> np.ndarray | None:
    """The constant action of ``kind`` (``baseline``: 0; ``rules``: 1 on each of ``RULE_ACTIONS`` the env
    has), None for ``policy``."""
    if kind == "policy":
        return None
    a = np.zeros(env.action_space.shape, dtype=env.action_space.dtype)
    if kind == "rules":
        names = env.unwrapped.action_names
        a[[names.index(n) for n in RULE_ACTIONS if n in names]] = 1.0
    return a


def parse_set(text: str) -> tuple[str, float]:
    """argparse type of ``NAME=VALUE`` with VALUE in [-1, 1] (``--set``: an action component held)."""
    name, sep, value = text.partition("=")
    try:
        v = float(value)
    except ValueError:
        v = float("nan")
    if not sep or not name or not -1.0 <= v <= 1.0:
        raise argparse.ArgumentTypeError(f"{text!r}: expected NAME=VALUE with VALUE in [-1, 1]")
    return name, v


def check_overrides(kind: str, names: tuple[str, ...], overrides: dict[str, float]) -> None:
    """``ValueError`` unless ``overrides`` may apply to ``kind`` whose env's action components are
    ``names``: a constant kind, and every name one of them (the error lists the valid ones)."""
    if not overrides:
        return
    if kind not in CONSTANT_KINDS:
        raise ValueError(f"action_overrides: only for the constant kinds ({', '.join(CONSTANT_KINDS)}), "
                         f"not {kind!r}")
    for name in overrides:
        if name not in names:
            raise ValueError(f"action_overrides: no action component {name!r}; valid: {list(names)}")


def kind_env_kwargs(kind: str, policy_kwargs: dict[str, Any],
                    overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """The env arguments of ``kind``: the policy run's for ``policy`` and ``baseline`` (the baseline's
    zero action is the paper's controller whatever the ranges), ``RULES_ENV_KWARGS`` for ``rules``;
    ``overrides`` (``--env-kwargs``, e.g. ``{"base_estimator": "ideal"}``) replace them on every kind."""
    return {**(RULES_ENV_KWARGS if kind == "rules" else policy_kwargs), **(overrides or {})}


def episode_env(task: dict[str, Any]):
    """The env of ``task`` (terrain, env_kwargs, seconds, video, camera; see :func:`run_episode`), built as
    every episode of this module builds it."""
    import gymnasium as gym

    import toro_gym  # noqa: F401  (registers the ids in a fresh worker)
    from toro_gym.envs.vector import make_kwargs

    kw = dict(task["env_kwargs"])
    if task["seconds"] is not None:
        kw["episode_seconds"] = task["seconds"]
    if task["video"]:
        kw.update(render_mode="rgb_array", width=VIDEO_SIZE[0], height=VIDEO_SIZE[1],
                  default_camera_config=task.get("camera"))
    # w_energy = 1: the energy reward term is then exactly -(sum |tau qdot| dt) / (m g 1 m/s)
    return gym.make(env_id(task["terrain"]), record=True, w_energy=1.0, **make_kwargs(kw))


def episode_steps(env, task: dict[str, Any]) -> Iterator[tuple[float, bool, dict[str, Any]]]:
    """Reset ``env`` with ``task``'s seed and options and act as its kind does until the episode ends:
    yields ``(reward, done, info)`` after every env step. ``task["action_overrides"]`` (optional,
    ``{name: value}``) replaces components of a constant kind's action (baseline, rules)."""
    constant = kind_action(task["kind"], env)
    overrides = task.get("action_overrides") or {}
    names = env.unwrapped.action_names
    check_overrides(task["kind"], names, overrides)
    for name, value in overrides.items():
        constant[names.index(name)] = value
    policy = _policy(task["policy"]) if task["kind"] == "policy" else None
    obs, info = env.reset(seed=task["seed"], options=task.get("options"))
    done = False
    while not done:
        action = constant if policy is None else policy.act(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        done = terminated or truncated
        yield float(reward), done, info


def run_episode(task: dict[str, Any]) -> dict[str, Any]:
    """One episode: ``task`` has terrain, seed, kind (``KINDS``), policy (path), env_kwargs, seconds
    (None = the env's default) and video (a path or None); optionally ``options`` (``reset``'s, e.g.
    exact pushes), ``camera`` (the video's ``default_camera_config``) and ``stop_at`` (s: the episode
    ends with the env step that reaches this simulated time, the plan still walking). Returns its
    metrics."""
    env = episode_env(task)
    stop_at = task.get("stop_at")
    video = task["video"]
    frame_every = max(1, round(1.0 / (VIDEO_FPS * env.unwrapped.policy_dt)))
    frames = []
    ret, energy_J, steps = 0.0, 0.0, 0
    for reward, done, info in episode_steps(env, task):
        ret += reward
        energy_J -= info["reward_energy"] * TOTAL_MASS * GRAVITY
        steps += 1
        if video and (steps % frame_every == 0 or done):
            frames.append(env.render())
        if stop_at is not None and env.unwrapped.loop.t >= stop_at:
            break
    m = env.unwrapped.rollout_metrics()
    env.close()
    if video:
        save_video(Path(video), frames, VIDEO_FPS)
    return {
        "seed": task["seed"], "fell": m["fell"], "termination_reason": info["termination_reason"],
        "sim_seconds": m["sim_seconds"], "steps": steps, "return": ret, "distance_m": m["distance_m"],
        "dcm_err_mean_mm": m["dcm_err_mean_mm"], "com_err_mean_mm": m["com_err_mean_mm"],
        "tau_max_jump_Nm": m["tau_max_jump_Nm"], "energy_J": energy_J,
    }


def save_video(path: Path, frames: list[np.ndarray], fps: int) -> None:
    """MP4 (imageio-ffmpeg, a dependency) at ``path`` with the suffix ``.mp4``."""
    import imageio.v2 as imageio

    path.parent.mkdir(parents=True, exist_ok=True)
    # 480 x 360 is a multiple of 8 but not of 16: keep the size instead of letting ffmpeg pad it
    imageio.mimsave(path.with_suffix(".mp4"), frames, fps=fps, macro_block_size=8)


# ---------------------------------------------------------------------------- comparison
def summarize(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """The per-kind JSON block from its episodes' metrics."""
    n = len(episodes)
    falls = sum(bool(e["fell"]) for e in episodes)
    dist = np.array([e["distance_m"] for e in episodes])
    return {
        "fall_rate": falls / n,
        "fall_rate_ci95": wilson_interval(falls, n),
        "distance_m_mean": float(dist.mean()),
        "distance_m_std": float(dist.std()),
        "dcm_err_mean_mm": np.mean([e["dcm_err_mean_mm"] for e in episodes], axis=0).tolist(),
        "com_err_mean_mm": np.mean([e["com_err_mean_mm"] for e in episodes], axis=0).tolist(),
        "tau_max_jump_Nm_mean": float(np.mean([e["tau_max_jump_Nm"] for e in episodes])),
        "energy_J_mean": float(np.mean([e["energy_J"] for e in episodes])),
        "energy_J_per_m": float(sum(e["energy_J"] for e in episodes) / dist.sum()) if dist.sum() > 0
        else None,
        "episodes": n,
        "falls": falls,
        "seeds": [e["seed"] for e in episodes],
        "per_episode": episodes,
    }


def distance_matched(baseline: list[dict[str, Any]], policy: list[dict[str, Any]],
                     tolerance_m: float = MATCH_TOLERANCE_M) -> dict[str, Any]:
    """Falls on the stretch of the course both controllers walked, seed by seed.

    A slower gait covers less of the course in an episode's fixed time, and on the mixed course
    meets fewer of its patches: its fall rate drops although it crosses nothing better. Here
    controller k fell *within the common stretch* of a seed when it fell at a distance no more than
    ``tolerance_m`` (a step) beyond where the other's episode ended (by a fall or the time limit).
    Returns the per-kind rate with its Wilson interval and the paired counts."""
    if [e["seed"] for e in baseline] != [e["seed"] for e in policy]:
        raise ValueError("distance_matched: the baseline and policy episodes must have the same seeds")
    fell = {"baseline": [], "policy": []}
    for b, p in zip(baseline, policy):
        fell["baseline"].append(bool(b["fell"]) and b["distance_m"] <= p["distance_m"] + tolerance_m)
        fell["policy"].append(bool(p["fell"]) and p["distance_m"] <= b["distance_m"] + tolerance_m)
    n = len(baseline)
    out: dict[str, Any] = {"tolerance_m": tolerance_m, "episodes": n}
    for k, f in fell.items():
        falls = sum(f)
        out[k] = {"fall_rate": falls / n if n else 0.0, "fall_rate_ci95": wilson_interval(falls, n),
                  "falls": falls}
    b_fell = [bool(e["fell"]) for e in baseline]
    p_fell = [bool(e["fell"]) for e in policy]
    both = sum(b and p for b, p in zip(b_fell, p_fell))
    out["both_fell"] = both
    out["baseline_only_fell"] = sum(b_fell) - both
    out["policy_only_fell"] = sum(p_fell) - both
    return out


def compare(policy: Path | None, episodes: int, seeds_from: int = 0,
            terrains: tuple[str, ...] = WALK_TERRAINS, seconds: float | None = None, workers: int = 2,
            video: Path | None = None,
            env_overrides: dict[str, Any] | None = None, kinds: tuple[str, ...] = ("baseline", "policy"),
            action_overrides: dict[str, float] | None = None) -> dict[str, Any]:
    """Run ``kinds`` on ``episodes`` seeds per terrain; returns the JSON dict. ``policy``: the model
    (None when ``policy`` is not among the kinds). ``video``: where to write the video of the policy's
    first mixed-course episode (None = none). ``env_overrides``: env arguments replacing the training
    run's (an ablation: ``timing_range=0`` switches the policy's timing residuals off).
    ``action_overrides``: ``{name: value}`` held on the constant kinds' actions (``--set``; the kind
    ``policy`` refuses them)."""
    from toro_gym.envs.walk import env_action_names
    from train.ppo import policy_env_kwargs

    if "policy" in kinds and policy is None:
        raise ValueError("compare: the kind 'policy' needs a policy path")
    policy_kwargs = policy_env_kwargs(policy) if policy is not None else {}
    env_kwargs = kind_env_kwargs("policy", policy_kwargs, env_overrides)
    seeds = list(range(seeds_from, seeds_from + episodes))
    for k in kinds:  # before any episode
        check_overrides(k, env_action_names(kind_env_kwargs(k, policy_kwargs, env_overrides)),
                        action_overrides or {})
    tasks = [dict(terrain=t, seed=s, kind=k, policy=str(policy), seconds=seconds, video=None,
                  env_kwargs=kind_env_kwargs(k, policy_kwargs, env_overrides),
                  action_overrides=action_overrides)
             for t in terrains for k in kinds for s in seeds]
    if video is not None:
        first = next((x for x in tasks if x["terrain"] == VIDEO_TERRAIN and x["kind"] == "policy"), None)
        if first is not None:
            first["video"] = str(video)
        else:  # an extra episode, not counted
            extra = dict(terrain=VIDEO_TERRAIN, kind="policy", seed=seeds_from, video=str(video),
                         env_kwargs=env_kwargs)
            tasks.append({**tasks[0], **extra})
    results: list[dict | None] = [None] * len(tasks)
    order = sorted(range(len(tasks)), key=lambda i: tasks[i]["video"] is None)  # the slow one first
    for i, res in zip(order, map_episodes(run_episode, [tasks[i] for i in order], workers)):
        results[i] = res
    done = list(zip(tasks, results))
    return tabulate({t: {k: [r for x, r in done if x["terrain"] == t and x["kind"] == k] for k in kinds}
                     for t in terrains})


def tabulate(episodes: dict[str, dict[str, list[dict[str, Any]]]]) -> dict[str, Any]:
    """The JSON dict from each terrain's episodes per kind (the same seeds, in the same order, for
    every kind of a terrain): each kind's :func:`summarize`, ``paired`` for each pair of kinds and,
    with the baseline and the policy, their ``distance_matched``."""
    out: dict[str, Any] = {}
    for t, by_kind in episodes.items():
        out[t] = {k: summarize(by_kind[k]) for k in KINDS if k in by_kind}
        ran = [k for k in KINDS if k in out[t]]
        out[t]["paired"] = {f"{a}_vs_{b}": paired(out[t][a]["per_episode"], out[t][b]["per_episode"])
                            for i, a in enumerate(ran) for b in ran[i + 1:]}
        if "baseline" in out[t] and "policy" in out[t]:
            dm = distance_matched(out[t]["baseline"]["per_episode"], out[t]["policy"]["per_episode"])
            for k in ("baseline", "policy"):
                out[t][k]["distance_matched"] = {
                    **dm[k], "tolerance_m": dm["tolerance_m"], "both_fell": dm["both_fell"],
                    "only_this_fell": dm[f"{k}_only_fell"],
                }
    return out


def merge(results: list[dict[str, Any]], kinds: tuple[str, ...] = KINDS) -> dict[str, Any]:
    """One comparison from several of the same setting (:func:`compare`'s JSON dicts): runs of other
    seeds or other kinds, e.g. one evaluation split over sittings; only the ``kinds`` named are taken.
    Every episode depends on its seed and kind alone, so the merge is the comparison a single run over
    the union would give. A seed in two runs of one kind must have the same result in both; every kind
    of a terrain must end with the same seeds (a ``ValueError`` names the terrain, the kind and the seeds
    missing)."""
    pooled: dict[str, dict[str, dict[int, dict[str, Any]]]] = {}
    for r in results:
        for t, block in r.items():
            for k in kinds:
                for e in block.get(k, {}).get("per_episode", []):
                    got = pooled.setdefault(t, {}).setdefault(k, {}).setdefault(e["seed"], e)
                    if got != e:
                        raise ValueError(f"merge: {t} / {k} seed {e['seed']}: two runs disagree")
    for t, by_kind in pooled.items():
        seeds = set().union(*(set(v) for v in by_kind.values()))
        for k, eps in by_kind.items():
            if set(eps) != seeds:
                raise ValueError(f"merge: {t} / {k} lacks seeds {sorted(seeds - set(eps))}: every kind of a "
                                 "terrain needs the same seeds")
    return tabulate({t: {k: [eps[s] for s in sorted(eps)] for k, eps in by_kind.items()}
                     for t, by_kind in pooled.items()})


# ---------------------------------------------------------------------------- report
def _fmt_pair(v: list[float]) -> str:
    return f"{v[0]:.1f} / {v[1]:.1f}"


def _same_episodes(episodes: list[dict[str, Any]]) -> bool:
    """True when the episodes differ in nothing but their seed."""
    strip = [{k: v for k, v in e.items() if k != "seed"} for e in episodes]
    return all(e == strip[0] for e in strip)


def write_report(result: dict[str, Any], folder: Path, meta: dict[str, Any], video: Path | None) -> Path:
    """``report.md`` (a table per metric and terrain), ``fall_rate.png``, ``distance.png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    terrains = list(result)
    kinds = [k for k in KINDS if k in result[terrains[0]]]
    x = np.arange(len(terrains))
    colors = {"baseline": "tab:gray", "rules": "tab:orange", "policy": "tab:blue"}
    width = 0.8 / len(kinds)
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for j, k in enumerate(kinds):
        rate = np.array([result[t][k]["fall_rate"] for t in terrains])
        ci = np.array([result[t][k]["fall_rate_ci95"] for t in terrains])
        ax.bar(x + (j - (len(kinds) - 1) / 2) * width, rate, width, color=colors[k], label=k,
               yerr=np.vstack([rate - ci[:, 0], ci[:, 1] - rate]), capsize=3)
    ax.set_xticks(x, terrains)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("fall rate")
    ax.set_title(f"fall rate, 95 % Wilson interval ({meta['episodes']} episodes per bar)")
    ax.legend()
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(folder / "fall_rate.png", dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(8, 3.5))
    for j, k in enumerate(kinds):
        off = (j - (len(kinds) - 1) / 2) * width
        mean = [result[t][k]["distance_m_mean"] for t in terrains]
        ax.bar(x + off, mean, width, color=colors[k], alpha=0.8, label=k)
        for i, t in enumerate(terrains):
            d = [e["distance_m"] for e in result[t][k]["per_episode"]]
            ax.plot(np.full(len(d), x[i] + off), d, "k.", ms=4)
    ax.set_xticks(x, terrains)
    ax.set_ylabel("forward CoM distance [m]")
    ax.set_title("distance walked (bars: mean, dots: episodes)")
    ax.legend()
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(folder / "distance.png", dpi=110)
    plt.close(fig)

    lines = [
        f"# {' vs '.join(kinds)}", "",
        f"Policy `{meta['policy']}`; seeds {meta['seeds'][0]}..{meta['seeds'][-1]} per terrain "
        f"({meta['episodes']} episodes); episode length "
        f"{meta['seconds'] if meta['seconds'] is not None else 'the env default'} s; env arguments "
        f"{json.dumps(meta['env_kwargs'])}.", "",
        "| terrain | controller | fall rate [95 % CI] | distance m | DCM err x / y mm | CoM err x / y mm "
        "| max torque jump N m | energy J |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for t in terrains:
        for k in kinds:
            r = result[t][k]
            lo, hi = r["fall_rate_ci95"]
            lines.append(
                f"| {t} | {k} | {r['fall_rate']:.2f} [{lo:.2f}, {hi:.2f}] | {r['distance_m_mean']:.2f} "
                f"| {_fmt_pair(r['dcm_err_mean_mm'])} | {_fmt_pair(r['com_err_mean_mm'])} "
                f"| {r['tau_max_jump_Nm_mean']:.1f} | {r['energy_J_mean']:.0f} |"
            )
    lines += ["", "Paired on the seeds (McNemar's exact test on the episodes where only one fell):", "",
              "| terrain | pair | both fell | only the first | only the second | fall-rate change [95 % CI] "
              "| McNemar p |", "|---|---|---|---|---|---|---|"]
    for t in terrains:
        for pair, r in result[t]["paired"].items():
            lo, hi = r["fall_rate_diff_ci95"]
            lines.append(f"| {t} | {pair.replace('_vs_', ' vs ')} | {r['both_fell']} | {r['only_a_fell']} "
                         f"| {r['only_b_fell']} | {r['fall_rate_diff']:+.3f} [{lo:+.3f}, {hi:+.3f}] "
                         f"| {r['mcnemar_p']:.3g} |")
    pair_kinds = ("baseline", "policy")
    matched = [t for t in terrains if all("distance_matched" in result[t].get(k, {}) for k in pair_kinds)]
    if matched:
        lines += ["", "Falls on the stretch both controllers walked (seed by seed; a fall counts when it "
                  f"came no more than {MATCH_TOLERANCE_M} m beyond where the other's episode ended): a "
                  "slower gait meets less of the course in an episode's time.", "",
                  "| terrain | baseline [95 % CI] | policy [95 % CI] | both fell | baseline only "
                  "| policy only |",
                  "|---|---|---|---|---|---|"]
        for t in matched:
            dm = {k: result[t][k]["distance_matched"] for k in pair_kinds}
            cells = [f"{dm[k]['fall_rate']:.2f} [{dm[k]['fall_rate_ci95'][0]:.2f}, "
                     f"{dm[k]['fall_rate_ci95'][1]:.2f}]" for k in pair_kinds]
            lines.append(f"| {t} | {cells[0]} | {cells[1]} | {dm['baseline']['both_fell']} "
                         f"| {dm['baseline']['only_this_fell']} | {dm['policy']['only_this_fell']} |")
    repeated = [t for t in terrains if meta["episodes"] > 1 and all(
        _same_episodes(result[t][k]["per_episode"]) for k in kinds)]
    if repeated:
        lines += ["", f"On {', '.join(repeated)} every seed gave the same episode (no randomization on that "
                  "id): its fall rate is one outcome repeated, not a sample of independent episodes."]
    lines += ["", "![fall rate](fall_rate.png)", "", "![distance](distance.png)", ""]
    if video is not None:
        lines += [f"Video of the policy's episode (seed {meta['seeds'][0]}) on the {VIDEO_TERRAIN} course: "
                  f"[{video.name}]({video.name})", ""]
    path = folder / "report.md"
    path.write_text("\n".join(lines))
    return path


# ---------------------------------------------------------------------------- CLI
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m eval.compare", description=__doc__.split("\n\n")[0])
    p.add_argument("--policy", type=Path, default=None,
                   help="model zip of train.ppo (or rl_zoo3); its VecNormalize statistics beside it (needed "
                   "for the kind 'policy')")
    p.add_argument("--episodes", type=int, default=None,
                   help="episodes (seeds) per terrain and controller (required unless --merge)")
    p.add_argument("--seeds-from", type=int, default=0, help="first seed (default 0)")
    p.add_argument("--terrains", nargs="+", default=list(WALK_TERRAINS), choices=WALK_TERRAINS,
                   help="terrains to run (default: all)")
    p.add_argument("--seconds", type=float, default=None,
                   help="simulated seconds per episode (default: the env's, 20 s)")
    p.add_argument("--workers", type=int, default=2, help="parallel episode processes (default 2)")
    p.add_argument("--json", type=Path, required=True, help="write the comparison here")
    p.add_argument("--report", type=Path, default=None, help="write report.md, plots and the video here")
    p.add_argument("--no-video", action="store_true", help="with --report: skip the video")
    p.add_argument("--env-kwargs", type=json.loads, default={}, metavar="JSON",
                   help="env arguments replacing the training run's, for an ablation: "
                   "'{\"timing_range\": 0}' = weights-only residuals, "
                   "'{\"weight_decades\": 0}' = timing-only")
    p.add_argument("--kinds", nargs="+", default=None, choices=KINDS,
                   help="controllers to run (default: baseline policy); 'rules' = the hand rules alone; "
                   "with --merge: the kinds to take from the files (default: all)")
    p.add_argument("--set", type=parse_set, nargs="+", default=[], metavar="NAME=VALUE",
                   help="hold these action components (VALUE in [-1, 1]) on the constant kinds' actions "
                   "(baseline, rules), e.g. t_ss=-0.5 t_ds=-0.5; not with the kind 'policy'")
    p.add_argument("--merge", nargs="+", type=Path, default=None, metavar="JSON",
                   help="run nothing: merge these comparisons of one setting (other seeds, other kinds, "
                   "e.g. an evaluation split over sittings) into --json")
    return p


def _model_identity(path: str) -> str:
    """What makes two runs' ``policy`` the same model: the file's SHA-256 where it exists (a copy, e.g. the
    shipped one in ``assets/policies``, is the same model), else the path."""
    f = Path(path)
    return hashlib.sha256(f.read_bytes()).hexdigest() if f.is_file() else path


def merge_files(paths: list[Path], out: Path, kinds: tuple[str, ...] = KINDS) -> dict[str, Any]:
    """``--merge``: :func:`merge` of ``kinds`` from the JSONs at ``paths`` (each with its
    ``.config.json``, whose ``seconds``, ``env_overrides``, ``action_overrides`` and, with ``policy``
    among ``kinds``, the model of the runs of that kind (:func:`_model_identity`) must agree), written
    to ``out`` with its own config (its ``policy``: the first of their paths in sort order). Returns the
    merged dict."""
    metas = []
    for p in paths:
        cfg = Path(f"{p}.config.json")
        if not p.is_file() or not cfg.is_file():
            raise SystemExit(f"--merge {p}: needs the file and its {cfg.name} beside it")
        metas.append(json.loads(cfg.read_text()))
    for key in ("seconds", "env_overrides", "action_overrides"):
        if len({json.dumps(m.get(key), sort_keys=True) for m in metas}) > 1:
            raise SystemExit(f"--merge: the runs differ in {key!r}: {[m.get(key) for m in metas]}")
    policies = {m["policy"] for m in metas if "policy" in m.get("kinds", []) and "policy" in kinds}
    if len({_model_identity(p) for p in policies}) > 1:
        raise SystemExit(f"--merge: the runs of the kind 'policy' differ in 'policy': {sorted(policies)}")
    try:
        result = merge([json.loads(p.read_text()) for p in paths], kinds)
    except ValueError as e:
        raise SystemExit(f"--merge: {e}") from None
    meta = {
        "merged_from": [str(p) for p in paths], "policy": min(policies, default="None"),
        "kinds": [k for k in kinds if any(k in m.get("kinds", []) for m in metas)],
        "seeds": {t: r[next(k for k in KINDS if k in r)]["seeds"] for t, r in result.items()},
        "seconds": metas[0].get("seconds"), "env_overrides": metas[0].get("env_overrides"),
        "action_overrides": metas[0].get("action_overrides"), "configs": metas,
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    Path(f"{out}.config.json").write_text(json.dumps(meta, indent=2) + "\n")
    return result


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.merge is not None:
        taken = tuple(k for k in KINDS if k in (args.kinds or KINDS))
        _print_summary(merge_files(args.merge, args.json, taken))
        return 0
    single_threaded_blas()
    if args.episodes is None:
        raise SystemExit("--episodes is required (unless --merge)")
    if args.episodes < 1:
        raise SystemExit(f"--episodes {args.episodes}: must be >= 1")
    if args.workers < 1:
        raise SystemExit(f"--workers {args.workers}: must be >= 1")
    if args.seconds is not None and not 0 < args.seconds <= 3600:
        raise SystemExit(f"--seconds {args.seconds}: must be in (0, 3600]")
    from train.ppo import find_vecnormalize, policy_env_kwargs

    kinds = tuple(k for k in KINDS if k in (args.kinds or ("baseline", "policy")))
    if "policy" in kinds:
        if args.policy is None:
            raise SystemExit("--kinds policy needs --policy PATH")
        if not args.policy.is_file():
            raise SystemExit(f"--policy {args.policy}: no such file")
        if find_vecnormalize(args.policy) is None:
            raise SystemExit(f"--policy {args.policy}: no VecNormalize statistics beside it "
                             "(docs/training.md)")
    terrains = tuple(dict.fromkeys(args.terrains))
    if not isinstance(args.env_kwargs, dict):
        raise SystemExit(f"--env-kwargs {args.env_kwargs!r}: must be a JSON object")
    with_video = args.report is not None and not args.no_video and "policy" in kinds
    video = args.report / f"{VIDEO_TERRAIN}_policy" if with_video else None
    try:
        result = compare(args.policy, args.episodes, args.seeds_from, terrains, args.seconds, args.workers,
                         video, args.env_kwargs, kinds, dict(args.set) or None)
    except ValueError as e:
        raise SystemExit(f"--set: {e}") from None
    meta = {
        "policy": str(args.policy), "episodes": args.episodes, "seeds_from": args.seeds_from,
        "seeds": list(range(args.seeds_from, args.seeds_from + args.episodes)), "terrains": list(terrains),
        "seconds": args.seconds, "workers": args.workers, "env_ids": {t: env_id(t) for t in terrains},
        "env_kwargs": {**(policy_env_kwargs(args.policy) if args.policy else {}), **args.env_kwargs},
        "env_overrides": args.env_kwargs, "action_overrides": dict(args.set) or None,
        "rules_env_kwargs": RULES_ENV_KWARGS if "rules" in kinds else None,
        "kinds": list(kinds), "policy_dt_default": WALK_POLICY_DT,
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=2) + "\n")
    Path(f"{args.json}.config.json").write_text(json.dumps(meta, indent=2) + "\n")
    _print_summary(result)
    if args.report is not None:
        found = [v for v in (video.with_suffix(".mp4"),) if v.exists()] if video else []
        print(f"report: {write_report(result, args.report, meta, found[0] if found else None)}")
    return 0


def _print_summary(result: dict[str, Any]) -> None:
    for t, r in result.items():
        cols = [f"{k}: fall rate {r[k]['fall_rate']:.2f}, distance {r[k]['distance_m_mean']:.2f} m"
                for k in KINDS if k in r]
        cols += [f"{pair}: McNemar p {v['mcnemar_p']:.3g}" for pair, v in r["paired"].items()]
        if all("distance_matched" in r.get(k, {}) for k in ("baseline", "policy")):
            cols.append(f"on the common stretch: {r['baseline']['distance_matched']['fall_rate']:.2f} / "
                        f"{r['policy']['distance_matched']['fall_rate']:.2f}")
        print(f"{t:9s} " + "   ".join(cols))


if __name__ == "__main__":
    # run through the importable module, so that the worker processes find run_episode in eval.compare
    from eval import compare as _module

    sys.exit(_module.main())
