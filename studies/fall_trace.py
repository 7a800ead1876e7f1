"""How the challenge course's falls develop: a trace of zero-action episodes, env step by env step.
Figure: `docs/img/fall_trace_124.png` (docs/experiments.md, how a fall develops).

    python -m studies.fall_trace --seeds 124 125 [--from 8.9] [--seconds S] [--workers 2] [--json OUT]
        [--png OUT]

Each seed is one ``toro_gym/WalkMixed-v0`` episode with the zero action (the baseline). Every env step
(0.02 s) records the planned contact, the horizontal DCM error ``xi - xi_ref`` (the env's estimate, cm),
the torso's tilt from the vertical, each sole's tilt (deg), its normal force (N, the F/T sensor) and its
CoP on the sole (cm, in the sole's frame: x forward, y left, from its centre; None below 5 % of the
weight), which shows the edge carrying the load (the sole is 11 cm from its centre to the toe and 6 cm to
its sides). The summary of an
episode that fell: ``tilt_onset_s``, the last time the torso tilt rose through ``ONSET_DEG`` before the
fall; at that time the DCM error (``dcm_err_at_onset_cm``), the tilt of the sole carrying more weight
(``stance_tilt_at_onset_deg``) and the time since the last push began (``since_push_at_onset_s``); and
``dcm_err_at_30deg_cm`` when the torso first passed 30 deg after the onset. Every episode also gets
``stance_tilt_max_deg`` and ``stance_tilt_over_5deg_frac`` (the loaded sole's largest tilt and the
share of env steps with it beyond 5 deg, before the onset or over the whole episode that walked).
``summary`` lists the medians over the falls and, under ``walked``, over the rest.
``--json`` keeps the trace from ``--from`` on (s; printed: everything but the traces); ``--png`` plots
the first seed's.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from eval._io import emit_json, map_episodes
from toro_gym.constants import GRAVITY, TOTAL_MASS
from toro_gym.metrics import cos_tilt, tilt_deg

ENV_ID = "toro_gym/WalkMixed-v0"
ONSET_DEG = 10.0
"""Torso tilt, deg, whose last upward crossing before a fall is the fall's onset."""
LOADED_FZ = 0.05 * TOTAL_MASS * GRAVITY
"""Normal force, N, below which a sole's CoP is not reported."""


def sole_cop_cm(wrench: np.ndarray, R: np.ndarray) -> list[float]:
    """CoP on the sole, cm, in the sole frame (``R``: its world orientation) from the ground reaction
    ``wrench`` = (F, tau) at the sole centre, world: a force through r on the sole plane has
    tau_x = r_y F_z and tau_y = -r_x F_z there."""
    f, tau = R.T @ wrench[:3], R.T @ wrench[3:]
    return [round(-100.0 * tau[1] / f[2], 2), round(100.0 * tau[0] / f[2], 2)]


def trace_episode(task: dict[str, Any]) -> dict[str, Any]:
    """One episode: ``task`` = {"seed", "t_from", "seconds" (None: the id's 20 s)}; see the module
    docstring."""
    import gymnasium as gym

    import toro_gym  # noqa: F401  (registers the ids in a fresh worker)
    from toro_gym.envs.vector import make_kwargs

    kw = {} if task.get("seconds") is None else {"episode_seconds": task["seconds"]}
    env = gym.make(ENV_ID, **make_kwargs(kw))
    u = env.unwrapped
    _, info = env.reset(seed=task["seed"])
    loop = u.loop
    d = loop.data
    keys = ("t", "contact", "dcm_err_cm", "torso_tilt_deg", "sole_tilt_deg", "fz_N", "cop_cm")
    tr: dict[str, list] = {k: [] for k in keys}
    action = np.zeros(env.action_space.shape)
    done = terminated = False
    while not done:
        _, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
        w = loop.state.wrench
        tr["t"].append(round(loop.t, 4))
        tr["contact"].append([bool(c) for c in loop.state.plan.contact])
        tr["dcm_err_cm"].append((100.0 * (info["dcm"] - info["dcm_ref"])[:2]).round(2).tolist())
        tr["torso_tilt_deg"].append(round(tilt_deg(cos_tilt(d.xmat[loop.torso_id])), 2))
        tr["sole_tilt_deg"].append([round(tilt_deg(cos_tilt(d.site_xmat[s])), 2) for s in loop.sole_site_ids])
        tr["fz_N"].append(w[:, 2].round(1).tolist())
        tr["cop_cm"].append([sole_cop_cm(w[f], d.site_xmat[s].reshape(3, 3)) if w[f, 2] > LOADED_FZ else None
                             for f, s in enumerate(loop.sole_site_ids)])
    x = float(d.subtree_com[loop.pelvis_id][0])
    patch = loop.terrain_info.patch_at(x)
    pushes = [{"t": round(p.t, 3), "force_N": [round(f, 1) for f in p.force]} for p in loop.cfg.pushes
              if p.t <= loop.t]
    env.close()
    out: dict[str, Any] = {"seed": task["seed"], "fell": bool(terminated),
                           "termination_reason": info["termination_reason"], "t_end": round(loop.t, 3),
                           "patch": patch, "pushes": pushes}
    out.update(onset_summary(tr, pushes) if terminated else {})
    out.update(stance_tilt_summary(tr, out.get("tilt_onset_s")))
    i0 = int(np.searchsorted(tr["t"], task["t_from"]))
    out["trace"] = {k: v[i0:] for k, v in tr.items()}
    return out


def onset_summary(tr: dict[str, list], pushes: list[dict]) -> dict[str, Any]:
    """The fall's onset figures (module docstring) from a whole trace."""
    tilt = np.asarray(tr["torso_tilt_deg"])
    above = tilt >= ONSET_DEG
    if not above[-1]:
        return {"tilt_onset_s": None}
    below = np.flatnonzero(~above)
    i = int(below[-1]) + 1 if len(below) else 0
    t = tr["t"][i]
    fz = tr["fz_N"][i]
    stance = int(np.argmax(fz))
    last = [p["t"] for p in pushes if p["t"] <= t]
    past = np.flatnonzero(tilt[i:] >= 30.0)
    j = i + int(past[0]) if len(past) else len(tilt) - 1  # the first sample past 30 deg after the onset
    return {"tilt_onset_s": t,
            "dcm_err_at_onset_cm": round(math.hypot(*tr["dcm_err_cm"][i]), 2),
            "stance_tilt_at_onset_deg": tr["sole_tilt_deg"][i][stance],
            "since_push_at_onset_s": round(t - last[-1], 3) if last else None,
            "dcm_err_at_30deg_cm": round(math.hypot(*tr["dcm_err_cm"][j]), 2)}


def stance_tilt_summary(tr: dict[str, list], onset: float | None) -> dict[str, float]:
    """``stance_tilt_max_deg``, the largest tilt of the sole carrying more weight, and
    ``stance_tilt_over_5deg_frac``, the fraction of env steps with it beyond 5 deg, before ``onset`` (s;
    None: the whole episode)."""
    n = len(tr["t"]) if onset is None else int(np.searchsorted(tr["t"], onset))
    if n == 0:
        return {"stance_tilt_max_deg": 0.0, "stance_tilt_over_5deg_frac": 0.0}
    fz, tilt = np.asarray(tr["fz_N"][:n]), np.asarray(tr["sole_tilt_deg"][:n])
    stance = tilt[np.arange(n), fz.argmax(axis=1)]
    return {"stance_tilt_max_deg": round(float(stance.max()), 2),
            "stance_tilt_over_5deg_frac": round(float(np.mean(stance > 5.0)), 3)}


def _medians(episodes: list[dict[str, Any]], keys: tuple[str, ...]) -> dict[str, float | None]:
    out = {}
    for k in keys:
        vals = [e[k] for e in episodes if e.get(k) is not None]
        out[f"{k}_median"] = round(float(np.median(vals)), 2) if vals else None
    return out


def summarize(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """Medians of the onset figures over the episodes that fell with an onset, and of the stance-sole
    tilt figures over those (before the onset) and over the episodes that walked (``walked``)."""
    falls = [e for e in episodes if e["fell"] and e.get("tilt_onset_s") is not None]
    walked = [e for e in episodes if not e["fell"]]
    tilt_keys = ("stance_tilt_max_deg", "stance_tilt_over_5deg_frac")
    med = _medians(falls, ("dcm_err_at_onset_cm", "stance_tilt_at_onset_deg", "since_push_at_onset_s",
                           "dcm_err_at_30deg_cm") + tilt_keys)
    return {"episodes": len(episodes), "falls": sum(e["fell"] for e in episodes),
            "falls_with_onset": len(falls), **med, "walked": {"episodes": len(walked),
                                                              **_medians(walked, tilt_keys)}}


def plot(ep: dict[str, Any], path: Path) -> None:
    """Torso and sole tilts, the DCM error and the normal forces against time, pushes shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tr = ep["trace"]
    t = np.asarray(tr["t"])
    if len(t) == 0:
        raise ValueError(f"fall_trace: seed {ep['seed']} ended at {ep['t_end']} s, before --from: "
                         "nothing to plot")
    fig, ax = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    ax[0].plot(t, tr["torso_tilt_deg"], "k", label="torso")
    sole = np.asarray(tr["sole_tilt_deg"])
    ax[0].plot(t, sole[:, 0], "b", label="left sole")
    ax[0].plot(t, sole[:, 1], "r", label="right sole")
    ax[0].set_ylabel("tilt [deg]")
    err = np.asarray(tr["dcm_err_cm"])
    ax[1].plot(t, err[:, 0], "g", label="x")
    ax[1].plot(t, err[:, 1], "m", label="y")
    ax[1].set_ylabel("DCM error [cm]")
    fz = np.asarray(tr["fz_N"])
    ax[2].plot(t, fz[:, 0], "b", label="left")
    ax[2].plot(t, fz[:, 1], "r", label="right")
    ax[2].set_ylabel("normal force [N]")
    ax[2].set_xlabel("time [s]")
    for a in ax:
        for p in ep["pushes"]:
            a.axvspan(p["t"], p["t"] + 0.2, color="orange", alpha=0.3)
        if ep.get("tilt_onset_s") is not None:
            a.axvline(ep["tilt_onset_s"], color="k", ls=":")
        a.set_xlim(t[0], t[-1])
        a.legend(loc="upper left", fontsize=8)
        a.grid(alpha=0.3)
    fig.suptitle(f"{ENV_ID} seed {ep['seed']}, zero action: {'fell' if ep['fell'] else 'walked'} at "
                 f"{ep['t_end']:.2f} s on {ep['patch']} (pushes shaded, onset dotted)", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m studies.fall_trace", description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, nargs="+", required=True, help="episode seeds (reset(seed=...))")
    p.add_argument("--from", dest="t_from", type=float, default=0.0, help="keep the trace from this time, s")
    p.add_argument("--seconds", type=float, default=None, help="simulated time per episode (default: 20 s)")
    p.add_argument("--workers", type=int, default=2, help="episode processes (spawned)")
    p.add_argument("--json", type=Path, default=None, help="write the JSON here too")
    p.add_argument("--png", type=Path, default=None, help="plot the first seed's trace here")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.t_from < 0 or args.workers < 1 or min(args.seeds) < 0 or (args.seconds is not None
                                                                      and not args.seconds > 0):
        print("error: fall_trace: --from must be >= 0 s, --seconds > 0 s, --workers >= 1 and the seeds >= 0",
              file=sys.stderr)
        return 2
    tasks = [{"seed": s, "t_from": args.t_from, "seconds": args.seconds} for s in args.seeds]
    episodes = map_episodes(trace_episode, tasks, args.workers)
    if args.png is not None:
        try:
            plot(episodes[0], args.png)
        except ValueError as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
    result = {"summary": summarize(episodes), "episodes": episodes}
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result) + "\n")
    emit_json({"summary": result["summary"],  # printed without the traces
               "episodes": [{k: v for k, v in e.items() if k != "trace"} for e in episodes]}, None)
    return 0


if __name__ == "__main__":
    sys.exit(main())
