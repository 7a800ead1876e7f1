"""The learning curve of a ``train.ppo`` run, from its TensorBoard log.

    python -m eval.learning_curve --run runs/mixed --png assets/policies/ppo_mixed/learning_curve.png

Three panels over env steps: the training episodes' return (``rollout/ep_rew_mean``) and the
evaluation callback's mean return; the fall rate of the training episodes per rollout
(``walk/fall_rate``, with a moving average) and of the evaluation episodes; the mean absolute residual
per action group (``walk/residual_abs/*``); with a push task, the curriculum's largest push beside the
fall rate (``curriculum/impulse_Ns``). A resumed run's event files are read together.

    python -m eval.learning_curve --run runs/zero_ppo runs/zero_sac --png docs/img/algorithms.png

With several runs: one figure comparing them over env steps (each labelled by its folder and
algorithm): the training episodes' fall rate in bins of ``--bin`` env steps (the falls over the
episodes that ended in the bin) and the mean absolute residual; the binned rates are printed as a
table (and written with ``--json``).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np


def read_scalars(run: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``{tag: (steps, values)}`` over every event file under ``run/tb`` (sorted by step)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    files = sorted((run / "tb").rglob("events.out.tfevents.*"))
    if not files:
        raise SystemExit(f"--run {run}: no TensorBoard event files under {run / 'tb'}")
    series: dict[str, list[tuple[int, float]]] = {}
    for f in files:
        acc = EventAccumulator(str(f), size_guidance={"scalars": 0})
        acc.Reload()
        for tag in acc.Tags()["scalars"]:
            series.setdefault(tag, []).extend((e.step, e.value) for e in acc.Scalars(tag))
    out = {}
    for tag, pts in series.items():
        pts.sort()
        out[tag] = (np.array([p[0] for p in pts]), np.array([p[1] for p in pts]))
    return out


def _moving_average(y: np.ndarray, n: int) -> np.ndarray:
    n = max(1, min(n, len(y)))
    return np.convolve(y, np.ones(n) / n, mode="valid")


def binned_fall_rate(scalars: dict[str, tuple[np.ndarray, np.ndarray]], bin_steps: int
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(bin ends, fall rate, episodes)``: the falls over the training episodes that ended in each bin
    of ``bin_steps`` env steps (``walk/fall_rate`` weighted by ``walk/episodes``; NaN in a bin without
    an episode)."""
    steps, rate = scalars["walk/fall_rate"]
    e_steps, episodes = scalars["walk/episodes"]
    count = dict(zip(e_steps.tolist(), episodes.tolist()))
    n = np.array([count.get(s, 0.0) for s in steps.tolist()])
    ends = np.arange(bin_steps, int(steps.max()) + bin_steps, bin_steps)
    idx = np.minimum((steps - 1) // bin_steps, len(ends) - 1).astype(int)
    eps = np.bincount(idx, weights=n, minlength=len(ends))
    falls = np.bincount(idx, weights=n * rate, minlength=len(ends))
    with np.errstate(invalid="ignore", divide="ignore"):
        return ends, falls / eps, eps


def _label(run: Path) -> str:
    cfg = run / "config.json"
    algo = json.loads(cfg.read_text()).get("algo", "ppo") if cfg.exists() else "?"
    return f"{run.name} ({algo})"


def _subplots(rows: int, height: float):
    """A figure of ``rows`` panels over one env-steps axis (the Agg backend: no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt.subplots(rows, 1, figsize=(8, height), sharex=True)


def _save(fig, png: Path, title: str) -> Path:
    import matplotlib.pyplot as plt

    fig.suptitle(title)
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return png


def plot_runs(runs: list[Path], png: Path, bin_steps: int, title: str) -> dict[str, dict[str, list[float]]]:
    """The comparison figure of several runs; returns each run's binned fall rate."""
    fig, axes = _subplots(2, 7)
    table = {}
    for run in runs:
        scalars = read_scalars(run)
        ends, rate, eps = binned_fall_rate(scalars, bin_steps)
        label = _label(run)
        axes[0].plot(ends - bin_steps / 2, rate, "o-", label=label)
        axes[1].plot(*scalars["walk/residual_abs_mean"], "-", label=label)
        table[label] = {"bin_end_steps": ends.tolist(), "fall_rate": rate.tolist(), "episodes": eps.tolist()}
    axes[0].set_ylabel(f"fall rate of the training episodes\n(per {bin_steps // 1000} k env steps)")
    axes[0].set_ylim(-0.05, 1.05)
    axes[0].legend(loc="upper left", fontsize=8)
    axes[1].set_ylabel("mean |action|")
    axes[1].set_xlabel("env steps")
    _save(fig, png, title)
    return table


def plot(scalars: dict[str, tuple[np.ndarray, np.ndarray]], png: Path, title: str) -> Path:
    fig, axes = _subplots(3, 9)
    ax = axes[0]
    for tag, label, style in (("rollout/ep_rew_mean", "training episodes (last 100)", "-"),
                              ("eval/mean_reward", "evaluation episodes", "o-")):
        if tag in scalars:
            ax.plot(*scalars[tag], style, label=label)
    ax.set_ylabel("episode return")
    ax.legend(loc="lower right")
    ax = axes[1]
    if "walk/fall_rate" in scalars:
        x, y = scalars["walk/fall_rate"]
        ax.plot(x, y, ".", color="0.7", label="training, per rollout")
        k = 20
        if len(y) >= k:
            ax.plot(x[k - 1:], _moving_average(y, k), "-", label=f"training, mean of {k} rollouts")
    if "eval/fall_rate" in scalars:
        ax.plot(*scalars["eval/fall_rate"], "o-", label="evaluation episodes")
    ax.set_ylabel("fall rate")
    ax.set_ylim(-0.05, 1.05)
    ax.legend(loc="upper left")
    if "curriculum/impulse_Ns" in scalars:  # the push task's curriculum
        twin = ax.twinx()
        twin.plot(*scalars["curriculum/impulse_Ns"], "-", color="tab:red", label="curriculum: largest push")
        twin.set_ylabel("largest push of the curriculum, N s", color="tab:red")
        twin.legend(loc="upper right")
    ax = axes[2]
    for tag in sorted(t for t in scalars if t.startswith("walk/residual_abs/")):
        ax.plot(*scalars[tag], label=tag.rsplit("/", 1)[1])
    ax.set_ylabel("mean |action|")
    ax.set_xlabel("env steps")
    ax.legend(loc="upper left", ncol=4, fontsize=8)
    return _save(fig, png, title)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m eval.learning_curve", description=__doc__.splitlines()[0])
    p.add_argument("--run", type=Path, nargs="+", required=True,
                   help="the train.ppo --out folder; several: the comparison figure")
    p.add_argument("--png", type=Path, required=True, help="write the figure here")
    p.add_argument("--title", default=None, help="figure title (default: the run folder)")
    p.add_argument("--bin", type=int, default=20_000,
                   help="env steps per bin of the comparison (default 20000)")
    p.add_argument("--json", type=Path, default=None, help="the comparison's binned fall rates")
    args = p.parse_args(argv)
    if args.bin < 1:
        raise SystemExit(f"--bin {args.bin}: must be >= 1")
    if len(args.run) == 1:
        print(plot(read_scalars(args.run[0]), args.png, args.title or str(args.run[0])))
        return 0
    table = plot_runs(args.run, args.png, args.bin, args.title or "training runs compared")
    for label, row in table.items():
        rates = " ".join("  –  " if not math.isfinite(r) else f"{r:5.2f}" for r in row["fall_rate"])
        print(f"{label:40s} {rates}")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(table, indent=2) + "\n")
    print(args.png)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
