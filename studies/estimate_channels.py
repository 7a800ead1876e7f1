"""Which part of the base estimate decides the mixed course's falls on the foam: the rules on the
estimator with one channel of the controller's base state taken from the simulator instead.
Figure: the table *Which part of the estimate* (docs/experiments.md, *Where the mixed course's falls
are, on the estimator*).

    python -m studies.estimate_channels --channels estimate height velocity velocity_z velocity_xy \
        --json out/channels.json
    python -m studies.estimate_channels --channels estimate --arm 1 --step-gain 0 --json out/arm_only.json

Each episode is ``toro_gym/WalkMixed-v0`` with the ``rules`` kind's env arguments
(``eval.compare.RULES_ENV_KWARGS``) and the constant action ``arm`` / ``step_gain`` (1 / 1 by default),
on seeds where the rules fell on the estimator and not on the ground truth (the default ``SEEDS``). The
filter runs as always; after each tick's state read the controller's base height (``height``), linear
velocity (``velocity``, or its world vertical / horizontal part alone) is overwritten with the truth's,
so the kinematics, the MPC and the rules see it (``estimate``: nothing overwritten). A diagnostic, not
a sensor: the controller never reads the truth outside this study.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

CHANNELS = ("estimate", "height", "velocity", "velocity_z", "velocity_xy")
"""What the controller takes from the truth (``estimate``: nothing)."""
SEEDS = (103, 104, 113, 119, 120, 122, 125, 126, 127, 128)
"""The tuning seeds of 100-131 where the rules fell on the estimator and not on the ground truth."""


def _with_truth(loop, channel: str) -> None:
    """Overwrite ``channel`` of the loop's base state (pinocchio's ``q``, ``v``) with the simulator's."""
    a, dv = loop.bridge.qadr0, loop.bridge.dadr0
    qpos, qvel = loop.data.qpos, loop.data.qvel
    if channel == "height":
        loop.q[2] = qpos[a + 2]
        return
    x, y, z, w = loop.q[3:7]  # pinocchio's quaternion order; v[0:3] is in the base's own frame
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, np.array([w, x, y, z]))
    R = R.reshape(3, 3)
    v_world = R @ loop.v[0:3]
    pick = {"velocity": slice(0, 3), "velocity_z": slice(2, 3), "velocity_xy": slice(0, 2)}[channel]
    v_world[pick] = qvel[dv : dv + 3][pick]
    loop.v[0:3] = R.T @ v_world


def run_episode(task: dict[str, Any]) -> dict[str, Any]:
    """One episode of ``task`` (seed, channel, arm, step_gain); returns whether and when it fell."""
    import toro_gym  # noqa: F401  (registers the ids)
    from toro_gym import sim

    channel = task["channel"]
    read_state = sim.ClosedLoop.read_state

    def read_with_truth(loop) -> bool:
        finite = read_state(loop)
        _with_truth(loop, channel)
        return finite

    if channel != "estimate":
        sim.ClosedLoop.read_state = read_with_truth  # this episode only: restored below
    try:
        return _episode(task)
    finally:
        sim.ClosedLoop.read_state = read_state


def _episode(task: dict[str, Any]) -> dict[str, Any]:
    import gymnasium as gym

    from eval.compare import RULES_ENV_KWARGS

    env = gym.make("toro_gym/WalkMixed-v0", **RULES_ENV_KWARGS)
    names = env.unwrapped.action_names
    action = np.zeros(len(names), dtype=np.float32)
    action[names.index("arm")] = task["arm"]
    action[names.index("step_gain")] = task["step_gain"]
    env.reset(seed=task["seed"])
    terminated = truncated = False
    while not (terminated or truncated):
        _, _, terminated, truncated, _ = env.step(action)
    t = round(env.unwrapped.loop.t, 2)
    env.close()
    return {**task, "fell": bool(terminated), "t_end": t}


def main(argv: list[str] | None = None) -> int:
    from eval._io import map_episodes

    p = argparse.ArgumentParser(prog="python -m studies.estimate_channels",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--channels", nargs="+", default=list(CHANNELS), choices=CHANNELS)
    p.add_argument("--seeds", nargs="+", type=int, default=list(SEEDS))
    p.add_argument("--arm", type=float, default=1.0, help="the arm reflex's gain (action 'arm')")
    p.add_argument("--step-gain", type=float, default=1.0, help="DCM stepping's gain (action 'step_gain')")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--json", type=Path, required=True)
    args = p.parse_args(argv)
    tasks = [dict(seed=s, channel=c, arm=args.arm, step_gain=args.step_gain) for c in args.channels
             for s in args.seeds]
    episodes = map_episodes(run_episode, tasks, args.workers)
    out = {}
    for c in args.channels:
        eps = [e for e in episodes if e["channel"] == c]
        out[c] = {"falls": sum(e["fell"] for e in eps), "episodes": len(eps), "per_episode": eps}
        fell = [(e["seed"], e["t_end"]) for e in eps if e["fell"]]
        print(f"{c:12s} falls {out[c]['falls']} / {len(eps)}: {fell}")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    # through the importable module, so that the worker processes find run_episode
    from studies import estimate_channels as _module

    raise SystemExit(_module.main())
