"""Sample a walking reference to CSV (and optionally plot it like the paper's Fig. 5).

    python -m eval.reference --step-length 0.15 --step-width 0.2 --steps 6 --t-ss 0.7 --t-ds 0.3 \\
        --com-height 0.9 --csv out/reference.csv --plot docs/img/reference.png

The robot starts standing with its feet at (0, +-W/2, 0) and its CoM at (0, 0, H). Columns:
``t, com_{x,y,z}, com_vel_{x,y,z}, com_acc_{x,y,z}, dcm_{x,y,z}, vrp_{x,y,z}, left_{x,y,z},
right_{x,y,z}, left_contact, right_contact`` (SI units, world frame). The resolved configuration
is written beside the CSV as ``<csv>.config.json``. ``--replan T,T_SS,T_DS[,DX,DY]``
(repeatable) replans at time T while sampling: the timing, and with DX, DY the (forward, left)
offset of the footholds not yet landed, m (``WalkingReference.replan(step_offset=)``).
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np

from eval._io import single_threaded_blas
from toro_gym.constants import CONTROL_DT
from toro_gym.planning import FootPose, GaitConfig, ReferenceSample, WalkingReference

COLUMNS = (
    ["t"]
    + [f"{q}_{a}" for q in ("com", "com_vel", "com_acc", "dcm", "vrp", "left", "right") for a in "xyz"]
    + ["left_contact", "right_contact"]
)

_FLAGS = {
    "step_length": "--step-length",
    "step_width": "--step-width",
    "n_steps": "--steps",
    "t_ss": "--t-ss",
    "t_ds": "--t-ds",
    "com_height": "--com-height",
    "step_height": "--step-height",
    "t_init": "--t-init",
    "t_final": "--t-final",
    "t_a": "--t-a",
    "first_swing": "--first-swing",
    "yaw_per_step": "--yaw-per-step",
    "swing_apex": "--swing-apex",
}


def finite_float(text: str) -> float:
    v = float(text)
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return v


def _replan(text: str) -> tuple[float, ...]:
    """``T,T_SS,T_DS`` or ``T,T_SS,T_DS,DX,DY`` -> a tuple of 3 or 5 floats."""
    parts = text.split(",")
    expected = f"expected T,T_SS,T_DS or T,T_SS,T_DS,DX,DY (three or five numbers), got {text!r}"
    if len(parts) not in (3, 5):
        raise argparse.ArgumentTypeError(expected)
    try:
        return tuple(float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(expected) from None


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m eval.reference", description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--step-length",
        type=finite_float,
        required=True,
        help="m between consecutive footsteps (< 0: backward)",
    )
    p.add_argument("--step-width", type=finite_float, required=True, help="m between the foot centres")
    p.add_argument(
        "--steps", type=int, required=True, help="number of footsteps, closing step included (0: stand)"
    )
    p.add_argument("--t-ss", type=finite_float, required=True, help="single-support time, s")
    p.add_argument("--t-ds", type=finite_float, required=True, help="double-support time, s")
    p.add_argument(
        "--com-height", type=finite_float, required=True, help="dz: CoM/VRP height above the feet, m"
    )
    p.add_argument(
        "--step-height",
        type=finite_float,
        default=GaitConfig.step_height,
        help="swing apex height, m (default 0.05)",
    )
    p.add_argument("--dt", type=finite_float, default=CONTROL_DT, help="sampling period, s (default 0.001)")
    p.add_argument("--csv", type=Path, required=True, help="output CSV path")
    p.add_argument("--plot", type=Path, default=None, help="optional PNG of x and y over time")
    p.add_argument("--t-init", type=finite_float, default=GaitConfig.t_init, help="initial double support, s")
    p.add_argument("--t-final", type=finite_float, default=GaitConfig.t_final, help="final double support, s")
    p.add_argument("--t-a", type=finite_float, default=GaitConfig.t_a, help="wrench transition time T_a, s")
    p.add_argument("--first-swing", default=GaitConfig.first_swing, help="'left' or 'right'")
    p.add_argument(
        "--yaw-per-step",
        type=finite_float,
        default=GaitConfig.yaw_per_step,
        help="heading change per step, rad",
    )
    p.add_argument(
        "--swing-apex",
        type=finite_float,
        default=GaitConfig.swing_apex,
        help="apex time as a fraction of t_ss",
    )
    p.add_argument(
        "--replan", type=_replan, action="append", default=[], metavar="T,T_SS,T_DS[,DX,DY]",
        help="replan at time T: the timing, and the foothold offset (forward, left) in m"
    )
    return p


def _field_error(parser: argparse.ArgumentParser, err: ValueError) -> None:
    msg = str(err)
    m = re.match(r"\w+(?:\.\w+)*\.(\w+) = ", msg)
    flag = _FLAGS.get(m.group(1)) if m else None
    parser.error(f"{flag}: {msg}" if flag else msg)


def run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> dict[str, np.ndarray]:
    try:
        cfg = GaitConfig(
            step_length=args.step_length,
            step_width=args.step_width,
            n_steps=args.steps,
            t_ss=args.t_ss,
            t_ds=args.t_ds,
            com_height=args.com_height,
            step_height=args.step_height,
            t_init=args.t_init,
            t_final=args.t_final,
            t_a=args.t_a,
            first_swing=args.first_swing,
            yaw_per_step=args.yaw_per_step,
            swing_apex=args.swing_apex,
        )
    except ValueError as err:
        _field_error(parser, err)
    if not 0.0 < args.dt <= 0.1:
        parser.error(f"--dt: dt = {args.dt!r}: must be in (0, 0.1] s")
    w = cfg.step_width
    ref = WalkingReference.from_gait(
        cfg, FootPose(0.0, 0.5 * w), FootPose(0.0, -0.5 * w), [0.0, 0.0, cfg.com_height]
    )
    replans = sorted(args.replan)
    ticks: list[float] = []
    rows = []

    s = ReferenceSample()
    k = 0
    n_ticks = None
    while True:
        t = k * args.dt
        while replans and replans[0][0] <= t:
            tr, ss, ds, *offset = replans.pop(0)
            try:
                ref.replan(tr, ss, ds, offset or None)
            except ValueError as err:
                parser.error(f"--replan: {err}")
        if n_ticks is None and not replans:
            n_ticks = int(math.floor(ref.duration / args.dt + 1e-9)) + 1
        if n_ticks is not None and k >= n_ticks:
            break
        ref.sample(t, s)
        ticks.append(t)
        rows.append(
            np.concatenate(
                [
                    [t],
                    s.com_pos,
                    s.com_vel,
                    s.com_acc,
                    s.dcm,
                    s.vrp,
                    s.foot_pos[0],
                    s.foot_pos[1],
                    s.contact.astype(float),
                ]
            )
        )
        k += 1
    data = np.array(rows)
    args.csv.parent.mkdir(parents=True, exist_ok=True)
    fmt = ["%.6f"] + ["%.9g"] * (len(COLUMNS) - 3) + ["%d", "%d"]
    np.savetxt(args.csv, data, delimiter=",", header=",".join(COLUMNS), comments="", fmt=fmt)
    meta = {"gait": asdict(cfg), "dt": args.dt, "replan": args.replan, "duration": ref.duration, "b": ref.b}
    Path(str(args.csv) + ".config.json").write_text(json.dumps(meta, indent=2) + "\n")
    if args.plot is not None:
        plot(data, ref, args.plot, cfg, args.replan)
    return {c: data[:, i] for i, c in enumerate(COLUMNS)}


def plot(
    data: np.ndarray,
    ref: WalkingReference,
    path: Path,
    cfg: GaitConfig,
    replans: list[tuple[float, ...]] | None = None,
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    col = {c: i for i, c in enumerate(COLUMNS)}
    t = data[:, 0]
    fig, axes = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True)
    for ax, a in zip(axes, "xy"):
        for lo, td, _ in ref.single_support_intervals():
            ax.axvspan(lo, td, color="0.93", lw=0)
        ax.plot(t, data[:, col[f"left_{a}"]], color="tab:blue", lw=1.2, label="left foot")
        ax.plot(t, data[:, col[f"right_{a}"]], color="tab:orange", lw=1.2, label="right foot")
        ax.plot(t, data[:, col[f"vrp_{a}"]], color="tab:green", lw=1.0, ls="--", label="VRP")
        ax.plot(t, data[:, col[f"dcm_{a}"]], color="tab:red", lw=1.4, label="DCM")
        ax.plot(t, data[:, col[f"com_{a}"]], color="k", lw=1.4, label="CoM")
        for i, (tr, *_) in enumerate(replans or []):
            ax.axvline(tr, color="tab:purple", lw=0.8, ls=":", label="replan" if i == 0 else None)
        ax.set_ylabel(f"{a} [m]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper left", ncol=6, fontsize=8)
    axes[1].set_xlabel("t [s]  (shaded: single support)")
    axes[0].set_title(
        f"Walking reference: {cfg.n_steps} steps of {cfg.step_length:g} m, width {cfg.step_width:g} m, "
        f"t_ss/t_ds {cfg.t_ss:g}/{cfg.t_ds:g} s, dz {cfg.com_height:g} m"
        + "".join(
            f"\nreplanned at {t:g} s to t_ss/t_ds {ss:g}/{ds:g} s"
            + (f", footholds offset by ({off[0]:g}, {off[1]:g}) m" if off else "")
            for t, ss, ds, *off in replans or []
        )
    )
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    single_threaded_blas()
    data = run(args, parser)
    print(
        f"wrote {len(data['t'])} samples ({data['t'][-1]:.3f} s) to {args.csv}"
        + (f" and {args.plot}" if args.plot else "")
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
