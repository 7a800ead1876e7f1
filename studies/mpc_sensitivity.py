"""Sensitivity of the closed loop to the momentum-MPC weight groups (issue: each group must matter).
Figure: the MPC weight-sensitivity table (docs/results.md) and ``LOOP_MPC``'s effort weight.

    python -m studies.mpc_sensitivity --json out/mpc_sensitivity.json [--seconds 12] [--markdown OUT]

The flat walk of the paper (0.15 m steps, 0.7/0.3 s) with each weight group (``cop, com, linmom,
angmom, effort``) scaled by 0.1 and 10 from the loop's nominal weights, one group at a time, seed 0.
Per run: the CoP tracking error against the VRP reference (RMS, mm), the peak angular momentum about
the CoM (N m s), the CoM excursion from the walking reference (max, mm), and the foot wrench split in
double support (mean |f_z,L - f_z,R| / (f_z,L + f_z,R)), plus the DCM error.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from toro_gym.command import Command
from toro_gym.control.mpc import WEIGHT_GROUPS
from toro_gym.metrics import Recorder
from toro_gym.scenarios import default_config
from toro_gym.sim import ClosedLoop, run_loop

SCALES = (0.1, 10.0)


def sensitivity_metrics(metrics: dict, rec: Recorder) -> dict:
    """The table's columns from one run."""
    cop_err = np.linalg.norm(rec.view("cop") - rec.view("vrp_ref")[:, 0:2], axis=1)
    com_err = np.linalg.norm(rec.view("com")[:, 0:2] - rec.view("com_ref")[:, 0:2], axis=1)
    ds = rec.view("contact").all(axis=1)
    fz = rec.view("fz_measured")[ds]
    split = np.abs(fz[:, 0] - fz[:, 1]) / np.maximum(fz.sum(axis=1), 1.0)
    return {
        "fell": metrics["fell"],
        "cop_rms_err_mm": float(np.sqrt(np.mean(cop_err**2)) * 1e3),
        "angmom_peak": float(np.linalg.norm(rec.view("angmom"), axis=1).max()),
        "com_excursion_max_mm": float(com_err.max() * 1e3),
        "ds_wrench_split": float(split.mean()) if split.size else 0.0,
        "dcm_err_mean_mm": metrics["dcm_err_mean_mm"],
    }


def run(seconds: float, seed: int = 0) -> dict:
    cfg = default_config("flat", seconds)
    results = {}
    runs = [("nominal", None, 1.0)] + [(f"{g} x{s:g}", g, s) for g in WEIGHT_GROUPS for s in SCALES]
    for name, group, scale in runs:
        loop = ClosedLoop(cfg, seed)
        if group is not None:
            loop.command(Command(mpc_weights=tuple(scale if g == group else 1.0 for g in WEIGHT_GROUPS)))
        metrics, rec, _ = run_loop(loop, seconds)
        results[name] = sensitivity_metrics(metrics, rec)
        print(name, json.dumps(results[name]), flush=True)
    return results


def markdown(results: dict) -> str:
    lines = [
        "| weights | fell | CoP RMS err [mm] | angular momentum peak [N m s] | CoM excursion max [mm] "
        "| DS wrench split | DCM err mean x/y [mm] |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, r in results.items():
        dcm = " / ".join(f"{v:.2f}" for v in r["dcm_err_mean_mm"])
        lines.append(
            f"| {name} | {r['fell']} | {r['cop_rms_err_mm']:.1f} | {r['angmom_peak']:.2f} | "
            f"{r['com_excursion_max_mm']:.2f} | {r['ds_wrench_split']:.3f} | {dcm} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m studies.mpc_sensitivity", description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=12.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", type=Path, default=None)
    p.add_argument("--markdown", type=Path, default=None)
    args = p.parse_args(argv)
    results = run(args.seconds, args.seed)
    text = markdown(results)
    print(text)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=2) + "\n")
    if args.markdown is not None:
        args.markdown.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
