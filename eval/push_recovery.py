"""Push-recovery benchmark: the largest torso push each controller survives while walking, per push
direction and gait phase.

    python -m eval.push_recovery --kinds baseline rules --json out/push.json
    python -m eval.push_recovery --policy P --kinds baseline rules policy --terrains flat grass \
        --json out/push.json

A horizontal force on the torso for ``--duration`` (0.1 s) while the robot walks the terrain's
default experiment (``toro_gym/Walk<Terrain>-v0``, undisturbed otherwise): in each of ``--directions``
directions (0 deg = forward, counter-clockwise, so 90 deg pushes to the left) at each of the gait
phases ``PHASES`` of the second step (early, middle and late in its single support, the middle of
the double support after it), in the plan of the kind's own walk (``push_time``). The episode's plan
walks the id's whole episode, so the steps after the push go on; the trial ends ``RECOVERY_S`` after
the push, and "survived" = no fall (``ClosedLoop.fell``) by then. The largest survived impulse of a
cell (N s) is found by bisection: the bracket's top starts at ``FIRST_BRACKET_NS`` and doubles until
a fall (at most ``MAX_NS``), then ``--iters`` halvings. Every trial of every cell is
``reset(seed=--seed)``: a cell's value is reproducible by seed.

The kinds are ``eval.compare``'s: ``baseline`` (action 0), ``rules`` (the hand rules alone at their
default gains) and ``policy`` (the model at ``--policy``, deterministic). The JSON holds, per kind,
``walking_median_Ns`` (the median over every cell of every terrain), ``walking_min_Ns`` (the weakest
cell), per terrain the same, and the grid ``{terrain: {phase: {direction_deg: N s}}}``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from eval._io import map_episodes, single_threaded_blas

PHASES: dict[str, tuple[str, float]] = {
    "ss_early": ("ss", 0.2), "ss_mid": ("ss", 0.5), "ss_late": ("ss", 0.8), "ds": ("ds", 0.5),
}
"""Gait phases of the push: (phase kind, elapsed fraction) in the second step (its single support, the
double support after it)."""
TERRAINS = ("flat", "grass")
RECOVERY_S = 2.5
"""Simulated time after the push's start by which the robot must still stand, s."""
FIRST_BRACKET_NS = 20.0
MAX_NS = 160.0


def push_time(task: dict[str, Any]) -> float:
    """Start of the push of ``task``'s cell, s: ``PHASES[phase]`` in the plan of the kind's own walk,
    rounded to 1 ms. The kind walks undisturbed from ``reset(seed)`` until then; the elapsed fraction
    is of the second step's single support (lift-off to touchdown) or of the double support after it
    (touchdown to the next lift-off) as the plan in force at each env step has them, so a kind that
    changes the step timing is pushed at the same phase of its own gait as one that does not. The
    trials that follow run the same steps up to the push (same seed, deterministic actions)."""
    fields = ("kind", "policy", "env_kwargs", "terrain", "phase", "seed", "action_overrides")
    key = json.dumps({k: task.get(k) for k in fields}, sort_keys=True)
    if key not in _PUSH_TIMES:
        _PUSH_TIMES[key] = _measure_push_time(task)
    return _PUSH_TIMES[key]


_PUSH_TIMES: dict[str, float] = {}
"""The measured push times of this process, by cell (one walk per kind, terrain, phase and seed)."""


def _measure_push_time(task: dict[str, Any]) -> float:
    from eval.compare import episode_env, episode_steps

    kind, frac = PHASES[task["phase"]]
    walk = {**task, "seconds": None, "video": None, "options": None}  # the trials' walk, undisturbed
    env = episode_env(walk)
    t_push = None
    for _, done, _ in episode_steps(env, walk):
        loop = env.unwrapped.loop  # the episode's, made by reset
        steps = loop.state.steps
        start, end = ((steps[1].lift_off, steps[1].touchdown) if kind == "ss"
                      else (steps[1].touchdown, steps[2].lift_off))
        t = start + frac * (end - start)
        if loop.t >= start and t < loop.t + env.unwrapped.policy_dt:
            t_push = round(max(t, loop.t), 3)
            break
        if done:
            break
    env.close()
    if t_push is None:
        raise RuntimeError(f"push_recovery: the {kind} phase of the second step never came ({task['kind']}, "
                           f"{task['terrain']}, seed {task['seed']}): the walk ended first")
    return t_push


def survives(task: dict[str, Any], impulse: float, video: Path | None = None) -> bool:
    """One trial of ``task``'s cell at ``impulse`` N s: no fall by ``RECOVERY_S`` after the push
    (``eval.compare.run_episode`` with the push). ``video``: also write the episode there, seen from
    the front (a lateral push shows)."""
    from eval.compare import run_episode

    t_push = push_time(task)
    force = impulse / task["duration"]
    angle = np.radians(task["direction_deg"])
    push = (t_push, force * np.cos(angle), force * np.sin(angle), task["duration"])
    episode = run_episode({**task, "seconds": None, "stop_at": t_push + RECOVERY_S,
                           "options": {"pushes": [push]}, "video": None if video is None else str(video),
                           "camera": {"azimuth": 180.0}})
    return not episode["fell"]


def largest_push(task: dict[str, Any]) -> dict[str, Any]:
    """The cell's largest survived impulse by bisection (N s), with the trials run."""
    trials: list[tuple[float, bool]] = []

    def trial(impulse: float) -> bool:
        ok = survives(task, impulse)
        trials.append((impulse, ok))
        return ok

    lo, hi = 0.0, FIRST_BRACKET_NS
    while hi <= MAX_NS and trial(hi):
        lo, hi = hi, 2.0 * hi
    if hi > MAX_NS:
        return {**task, "impulse_Ns": lo, "trials": trials}
    for _ in range(task["iters"]):
        mid = 0.5 * (lo + hi)
        if trial(mid):
            lo = mid
        else:
            hi = mid
    return {**task, "impulse_Ns": lo, "trials": trials}


def summarize(cells: list[dict[str, Any]]) -> dict[str, Any]:
    """One kind's JSON block from its cells."""
    values = [c["impulse_Ns"] for c in cells]
    out: dict[str, Any] = {"walking_median_Ns": float(np.median(values)),
                           "walking_min_Ns": float(min(values)), "cells": len(values), "terrains": {},
                           "grid": {}}
    for t in dict.fromkeys(c["terrain"] for c in cells):
        mine = [c for c in cells if c["terrain"] == t]
        v = [c["impulse_Ns"] for c in mine]
        out["terrains"][t] = {"walking_median_Ns": float(np.median(v)), "walking_min_Ns": float(min(v))}
        grid: dict[str, dict[str, float]] = {}
        for c in mine:
            grid.setdefault(c["phase"], {})[str(c["direction_deg"])] = c["impulse_Ns"]
        out["grid"][t] = grid
    return out


def benchmark(kinds: tuple[str, ...], policy: Path | None, terrains: tuple[str, ...], directions: int,
              phases: tuple[str, ...], iters: int, duration: float, seed: int,
              workers: int) -> dict[str, Any]:
    """Every kind's cells; returns the JSON dict (without its ``config``)."""
    from eval.compare import kind_env_kwargs
    from train.ppo import policy_env_kwargs

    base = policy_env_kwargs(policy) if policy is not None else {}
    tasks = [dict(kind=k, policy=str(policy), env_kwargs=kind_env_kwargs(k, base), terrain=t, phase=ph,
                  direction_deg=round(360.0 * i / directions, 3), duration=duration, iters=iters, seed=seed)
             for k in kinds for t in terrains for ph in phases for i in range(directions)]
    cells = map_episodes(largest_push, tasks, workers)
    return {k: summarize([c for c in cells if c["kind"] == k]) for k in kinds}


def main(argv: list[str] | None = None) -> int:
    from eval.compare import KINDS

    p = argparse.ArgumentParser(prog="python -m eval.push_recovery", description=__doc__.split("\n\n")[0])
    p.add_argument("--kinds", nargs="+", default=["baseline"], choices=KINDS)
    p.add_argument("--policy", type=Path, default=None, help="model zip (for the kind 'policy')")
    p.add_argument("--terrains", nargs="+", default=list(TERRAINS),
                   choices=("flat", "rough", "gravel", "grass"))
    p.add_argument("--directions", type=int, default=8, help="push directions, evenly spaced (default 8)")
    p.add_argument("--phases", nargs="+", default=list(PHASES), choices=list(PHASES))
    p.add_argument("--iters", type=int, default=3, help="bisection halvings after the bracket (default 3)")
    p.add_argument("--duration", type=float, default=0.1, help="push duration, s")
    p.add_argument("--seed", type=int, default=0, help="every trial's reset seed (default 0)")
    p.add_argument("--workers", type=int, default=2, help="parallel cell processes (default 2)")
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args(argv)
    if "policy" in args.kinds and (args.policy is None or not args.policy.is_file()):
        raise SystemExit(f"--kinds policy needs --policy PATH (a model zip): {args.policy}")
    if not 1 <= args.directions <= 64:
        raise SystemExit(f"--directions {args.directions}: must be in [1, 64]")
    if not 0 <= args.iters <= 10:
        raise SystemExit(f"--iters {args.iters}: must be in [0, 10]")
    if not 0 < args.duration <= 1:
        raise SystemExit(f"--duration {args.duration}: must be in (0, 1] s")
    single_threaded_blas()
    kinds = tuple(k for k in KINDS if k in args.kinds)
    result = benchmark(kinds, args.policy, tuple(dict.fromkeys(args.terrains)), args.directions,
                       tuple(dict.fromkeys(args.phases)), args.iters, args.duration, args.seed, args.workers)
    result["config"] = {"kinds": list(kinds), "policy": str(args.policy) if args.policy else None,
                        "terrains": args.terrains, "directions": args.directions, "phases": args.phases,
                        "iters": args.iters, "duration_s": args.duration, "seed": args.seed,
                        "recovery_s": RECOVERY_S, "first_bracket_Ns": FIRST_BRACKET_NS, "max_Ns": MAX_NS}
    for k in kinds:
        r = result[k]
        print(f"{k:9s} walking median {r['walking_median_Ns']:.1f} N s, "
              f"weakest cell {r['walking_min_Ns']:.1f} N s "
              f"({r['cells']} cells)", flush=True)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    from eval import push_recovery as _module

    sys.exit(_module.main())
