"""Speed table: the fastest gaits the stack walks without falling, per terrain.

    python -m eval.speed_table --terrains flat grass gravel mattress --json out/speed.json \
        --markdown out/speed.md

A gait family is a timing (``TIMINGS`` and the terrain's own: single / double support), a CoM height
(``COM_HEIGHTS``, the plan's and the controller's) and the feet (flat-footed, or with the paper's edge
contacts). In each family the step length climbs a ladder (``LADDER``: fractions of the legs' reach,
:func:`toro_gym.sim.step_reach`, to the centimetre; with edge contacts only the rungs at least a sole
long, the steps that pivot) up to the first fall, then bisects ``BISECT`` times
between the longest walk and the shortest fall (to the centimetre). Each run is
``eval.rollout`` of the terrain's experiment (its step height and swing shape) with that gait, the
default base estimator, ``--seed`` (terrain and sensor noise), for ``STEPS`` steps (on the mattress at
least as many as cross its far edge); every row carries that command. A fall is run again with the
ideal estimator (``ideal_fell``): the estimator limits the gait where only the first falls.

Per row: the gait, ``speed_mps`` (step length / step time: the gait's speed), ``walk_speed_mps`` (the
true CoM's advance from the first lift-off to the last touchdown over that time), ``fell`` and
``fall_time_s``, the DCM error (true and in the estimator's frame), touchdown and swing errors,
``torque_peak_frac`` (the largest |tau| / limit), ``torque_clipped_ticks``, ``qp_nonoptimal``,
``energy_J_per_m`` and ``cost_of_transport`` (energy / (m g distance)). The JSON has ``rows`` and, per
terrain, ``fastest`` (the fastest row that walked).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path

import numpy as np

from eval._io import emit_json, map_episodes, single_threaded_blas
from toro_gym.constants import FOOT_LENGTH, GRAVITY, TOTAL_MASS
from toro_gym.planning.footsteps import GaitConfig
from toro_gym.scenarios import GAITS, default_config, plan_seconds
from toro_gym.sim import run_closed_loop, step_reach
from toro_gym.terrain import TERRAINS

TIMINGS = ((1.1, 0.4), (0.7, 0.3), (0.5, 0.15), (0.4, 0.1), (0.35, 0.1))
"""(t_ss, t_ds) of the families, s: the paper's edge-contact timing, its flat timing, three faster (and
each terrain's own, ``toro_gym.scenarios.GAITS``)."""
COM_HEIGHTS = (0.96, 0.90, 0.85)
"""CoM heights of the families, m (0.96: the standing robot's)."""
LADDER = (0.3, 0.5, 0.7, 0.85, 1.0)
"""Step lengths of a family, as fractions of its reach."""
BISECT = 2
"""Bisections between a family's longest walk and its first fall."""
STEPS = 20
MATTRESS_END = 3.3
"""On the mattress a run has at least the steps that bring the feet this far, m (its far edge: 3 m)."""


def family_commands(terrain: str, t_ss: float, t_ds: float, com_height: float, edge: bool,
                    seed: int) -> list[dict]:
    """The ladder's runs of one family: each a dict of the gait and its ``eval.rollout`` command."""
    gait = GaitConfig(t_ss=t_ss, t_ds=t_ds, com_height=com_height, edge_contacts=edge)
    reach = step_reach(gait)
    lengths = [math.floor(frac * reach * 100) / 100 for frac in LADDER]
    if edge:  # a step shorter than the sole does not pivot: that rung is the flat-footed family's
        lengths = [x for x in lengths if x >= FOOT_LENGTH] or [round(FOOT_LENGTH, 2)]
    return [gait_run(terrain, x, t_ss, t_ds, com_height, edge, seed) for x in lengths]


def gait_run(terrain: str, length: float, t_ss: float, t_ds: float, com_height: float, edge: bool,
             seed: int) -> dict:
    """One run: the gait and its ``eval.rollout`` command."""
    steps = STEPS if terrain != "mattress" else max(STEPS, math.ceil(MATTRESS_END / length) + 1)
    seconds = round(plan_seconds(GaitConfig(n_steps=steps, t_ss=t_ss, t_ds=t_ds)), 3)
    cmd = (f"python -m eval.rollout --terrain {terrain} --step-length {length:g} --t-ss {t_ss:g} "
           f"--t-ds {t_ds:g} --com-height {com_height:g}{' --edge-contacts' if edge else ''} "
           f"--steps {steps} --seconds {seconds:g} --seed {seed}")
    return dict(terrain=terrain, step_length=length, t_ss=t_ss, t_ds=t_ds, com_height=com_height,
                edge_contacts=edge, steps=steps, seconds=seconds, seed=seed, command=cmd)


def run_config(run: dict, base_estimator: str = "iekf"):
    """The :class:`~toro_gym.sim.SimConfig` of ``run`` (a :func:`family_commands` entry): its command's."""
    cfg = default_config(run["terrain"], run["seconds"], step_length=run["step_length"], t_ss=run["t_ss"],
                         t_ds=run["t_ds"], com_height=run["com_height"], edge_contacts=run["edge_contacts"],
                         n_steps=run["steps"])
    return dataclasses.replace(cfg, base_estimator=base_estimator)


def run_gait(run: dict, base_estimator: str = "iekf") -> dict:
    """One row: the rollout of ``run`` (a :func:`family_commands` entry) and its figures."""
    cfg = run_config(run, base_estimator)
    m, rec, _ = run_closed_loop(cfg, run["seconds"], run["seed"])
    t, x = rec.view("t"), rec.view("com_true")[:, 0]
    t0, t1 = cfg.gait.t_init, plan_seconds(cfg.gait) - cfg.gait.t_final  # first lift-off, last touchdown
    walk = None
    if not m["fell"]:
        i0, i1 = np.searchsorted(t, [t0, t1])
        i1 = min(i1, len(t) - 1)
        walk = float((x[i1] - x[i0]) / (t[i1] - t[i0]))
    keep = ("fell", "fall_time_s", "distance_m", "dcm_err_mean_mm", "dcm_err_est_mean_mm",
            "touchdown_err_max_cm", "foot_err_max_cm", "tau_max_jump_Nm", "torque_peak_frac",
            "torque_clipped_ticks", "qp_nonoptimal", "energy_J_per_m")
    row = {**run, "speed_mps": run["step_length"] / (run["t_ss"] + run["t_ds"]), "walk_speed_mps": walk,
           **{k: m[k] for k in keep}}
    row["cost_of_transport"] = m["energy_J_per_m"] / (TOTAL_MASS * GRAVITY)
    return row


def run_family(runs: list[dict]) -> list[dict]:
    """The ladder of one family up to its first fall, then ``BISECT`` bisections between its longest
    walk and its shortest fall; every fall is run again with the ideal estimator."""
    single_threaded_blas()
    rows: list[dict] = []

    def add(run: dict) -> dict:
        row = run_gait(run)
        if row["fell"]:
            row["ideal_fell"] = run_gait(run, "ideal")["fell"]
        rows.append(row)
        return row

    walked, fell = 0.0, None
    for run in runs:
        if add(run)["fell"]:
            fell = run["step_length"]
            break
        walked = run["step_length"]
    for _ in range(BISECT if fell is not None and walked > 0.0 else 0):
        length = math.floor((walked + fell) / 2 * 100) / 100
        if not walked < length < fell:
            break
        r = runs[0]
        if add(gait_run(r["terrain"], length, r["t_ss"], r["t_ds"], r["com_height"], r["edge_contacts"],
                        r["seed"]))["fell"]:
            fell = length
        else:
            walked = length
    return sorted(rows, key=lambda r: r["step_length"])


def markdown(rows: list[dict]) -> str:
    """Per terrain, per family: its fastest walk and its first fall, fastest first."""
    lines = []
    for terrain in dict.fromkeys(r["terrain"] for r in rows):
        lines += [f"### {terrain}", "",
                  "| feet | CoM m | step m | t_ss/t_ds s | speed m/s | 20 steps | DCM err (est.) mm | "
                  "touchdown / swing err cm | peak torque | energy J/m (CoT) | command |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        shown = []
        fams = {}
        for r in rows:
            if r["terrain"] == terrain:
                fams.setdefault((r["t_ss"], r["t_ds"], r["com_height"], r["edge_contacts"]), []).append(r)
        for fam in fams.values():
            walked = [r for r in fam if not r["fell"]]
            shown += walked[-1:] + [r for r in fam if r["fell"]]
        for r in sorted(shown, key=lambda r: (-r["speed_mps"], r["fell"])):
            if r["fell"]:
                ideal = "" if r.get("ideal_fell") else " (ideal: walks)"
                out = f"fell at {r['fall_time_s']:.1f} s{ideal}"
            else:
                out = "walks"
            dcm = r["dcm_err_est_mean_mm"]
            lines.append(
                f"| {'edge' if r['edge_contacts'] else 'flat'} | {r['com_height']:g} | "
                f"{r['step_length']:.2f} | {r['t_ss']:g}/{r['t_ds']:g} | {r['speed_mps']:.2f} | {out} | "
                f"{dcm[0]:.1f} / {dcm[1]:.1f} | "
                f"{r['touchdown_err_max_cm']:.1f} / {r['foot_err_max_cm']:.1f} | "
                f"{r['torque_peak_frac']:.2f} | {r['energy_J_per_m']:.0f} ({r['cost_of_transport']:.2f}) | "
                f"`{r['command']}` |")
        lines.append("")
    return "\n".join(lines)


def timings(terrain: str) -> tuple[tuple[float, float], ...]:
    """``TIMINGS`` and the terrain's own experiment's timing, slowest first."""
    own = (GAITS[terrain]["t_ss"], GAITS[terrain]["t_ds"])
    return tuple(sorted(set(TIMINGS) | {own}, key=lambda t: -(t[0] + t[1])))


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m eval.speed_table", description=__doc__.splitlines()[0])
    p.add_argument("--terrains", nargs="+", default=["flat"], choices=TERRAINS)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=2, help="processes (one gait family each)")
    p.add_argument("--json", type=Path, default=None)
    p.add_argument("--markdown", type=Path, default=None, help="write the table here")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    single_threaded_blas()
    families = [family_commands(terrain, t_ss, t_ds, z, edge, args.seed)
                for terrain in args.terrains for t_ss, t_ds in timings(terrain) for z in COM_HEIGHTS
                for edge in (False, True)]
    rows = [r for fam in map_episodes(run_family, families, args.workers) for r in fam]
    fastest = {}
    for r in rows:
        best = fastest.get(r["terrain"])
        if not r["fell"] and (best is None or r["speed_mps"] > best["speed_mps"]):
            fastest[r["terrain"]] = r
    emit_json({"rows": rows, "fastest": fastest}, args.json)
    if args.markdown is not None:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(markdown(rows) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
