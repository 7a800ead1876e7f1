"""What landing the swing in the air early costs on undisturbed ground: re-timed or cut short.
Figure: `docs/img/retime_roll.png` and the re-timing cost table (docs/experiments.md).

    python -m studies.retime_cost [--terrains flat grass] [--step 3] [--json OUT] [--frame PNG]

One episode per case, no challenge, the zero action throughout, and at a point ``at`` (fraction) of step
``step``'s swing one of two changes. Re-timed (``WalkEnv(retime_swing=True)``): the ``t_ss`` action ``a``
until that swing lands, then zero again; the swing keeps its path and lands at lift-off + t_ss (no sooner
than 0.15 s from then), so a large cut runs the rest of the path fast: the swing reference's
accelerations grow with the square of the clock's rate. Cut (``WalkingReference.cut_swing``): the foot
put down the short way within ``cut_s`` at its current x and planned y.
The JSON is ``{terrain: [case, ...]}``, each case with ``at``, ``t_ss_action``, ``cut_s`` (None for a
re-timed case), ``touchdown_s``
(planned, then actual), ``foot_acc_max`` (the swing foot's reference acceleration, largest component
until touchdown, m/s^2) and, from lift-off to 1.5 s after the planned touchdown, ``tilt_max_deg`` (torso)
and ``dcm_err_max_cm`` (horizontal), ``vrp_dev_max_cm`` (the reference VRP's largest horizontal distance
from the nominal VRP of the final footholds and timing, from the change on: the replan's transient,
which the stance foot has to realize), and ``fell``. ``--frame`` writes the first terrain's full cut at
30 % (``t_ss`` action -1) seen from the front: at the change and at the largest torso tilt.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from eval._io import emit_json
from toro_gym.command import Landing
from toro_gym.metrics import cos_tilt, tilt_deg
from toro_gym.terrain import TERRAINS

CASES: tuple[tuple[float, float, float | None], ...] = (
    (0.3, 0.0, None), (0.3, -0.33, None), (0.3, -0.66, None), (0.3, -1.0, None), (0.5, -1.0, None),
    (0.6, -1.0, None), (0.3, 0.0, 0.25), (0.5, 0.0, 0.25), (0.3, 0.0, 0.15),
)
"""(fraction of the swing, t_ss action, cut_s) of each case; the first is the unchanged swing."""
FRONT_VIEW = {"azimuth": 180.0, "distance": 2.6, "elevation": -5.0}
"""The ``--frame`` camera: from the front, nearly level."""
TIMING_RANGE = 0.5
"""The env's timing_range: t_ss action -1 asks for half the nominal single support."""


def retime_case(terrain: str, at: float, action: float, step: int = 3, seed: int = 0,
                cut_s: float | None = None, frame: Path | None = None) -> dict[str, Any]:
    """One episode (see the module docstring); ``frame``: write the front view at the change and at
    the largest tilt there, side by side (PNG)."""
    import gymnasium as gym

    import toro_gym  # noqa: F401  (registers the ids)

    env = gym.make("toro_gym/Walk-v0", terrain=terrain, episode_seconds=9.0, retime_swing=True,
                   timing_range=TIMING_RANGE, render_mode="rgb_array" if frame else None, width=400,
                   height=400, default_camera_config=FRONT_VIEW)
    u = env.unwrapped
    env.reset(seed=seed)
    loop = u.loop
    swings = loop.state.steps
    if not 0 <= step < len(swings):
        raise ValueError(f"retime_cost: step = {step}: must be in [0, {len(swings) - 1}] on {terrain}")
    lo, td0, foot = swings[step].lift_off, swings[step].touchdown, swings[step].foot
    t_on = lo + at * (td0 - lo)
    a = np.zeros(len(u.action_names))
    i_tss = u.action_names.index("t_ss")
    tilt = err = acc = 0.0
    td = td0
    shots: list[np.ndarray] = []
    done = terminated = False
    while not done:
        td = loop.state.steps[step].touchdown
        if cut_s is not None and t_on <= loop.t < td and loop.t + cut_s < td:
            xy = (float(loop.state.plan.foot_pos[foot, 0]), loop.state.steps[step].foothold[1])
            loop.command(replace(loop.last_command, landing=Landing(loop.t + cut_s, xy)))
            td = loop.state.steps[step].touchdown
        a[i_tss] = action if t_on <= loop.t < td else 0.0
        _, _, terminated, truncated, info = env.step(a)
        done = terminated or truncated
        if frame is not None and not shots and loop.t >= t_on:
            first = env.render()
            shots = [first, first]
        if lo < loop.t < td0 + 1.5:
            tilt_now = tilt_deg(cos_tilt(loop.data.xmat[loop.torso_id]))
            if frame is not None and shots and tilt_now > tilt:
                shots[1] = env.render()
            tilt = max(tilt, tilt_now)
            err = max(err, float(np.hypot(*(info["dcm"] - info["dcm_ref"])[:2])))
            if loop.t < td:
                acc = max(acc, float(np.abs(loop.state.plan.foot_acc[foot]).max()))
    times = np.arange(t_on, min(td0 + 1.5, loop.t), 0.001)
    vrp = loop.state.vrp_path(times)[:, :2]
    nt, nv = loop.state.nominal_vrp_knots()
    nominal = np.stack([np.interp(times, nt, nv[:, d]) for d in range(2)], axis=1)
    vrp_dev = float(np.sqrt(((vrp - nominal) ** 2).sum(axis=1)).max()) if len(times) else 0.0
    env.close()
    if frame is not None:
        import imageio.v3 as iio

        frame.parent.mkdir(parents=True, exist_ok=True)
        iio.imwrite(frame, np.concatenate(shots, axis=1))
    return {"at": at, "t_ss_action": action, "cut_s": cut_s, "touchdown_s": [td0, td], "foot_acc_max": acc,
            "vrp_dev_max_cm": 100.0 * vrp_dev,
            "tilt_max_deg": tilt, "dcm_err_max_cm": 100.0 * err, "fell": bool(terminated)}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m studies.retime_cost", description=__doc__.splitlines()[0])
    p.add_argument("--terrains", nargs="+", default=["flat", "grass"], metavar="NAME",
                   help=f"terrains; valid: {', '.join(TERRAINS)}")
    p.add_argument("--step", type=int, default=3, help="which step's swing is cut (0-based)")
    p.add_argument("--json", type=Path, default=None, help="write the JSON here too")
    p.add_argument("--frame", type=Path, default=None,
                   help="PNG of the first terrain's full cut at 30 %%: at the change and at the largest tilt")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    bad = sorted(set(args.terrains) - set(TERRAINS))
    if bad:
        print(f"error: retime_cost: unknown terrain(s) {bad}; valid: {list(TERRAINS)}", file=sys.stderr)
        return 2
    try:
        result = {t: [retime_case(t, at, a, args.step, cut_s=c) for at, a, c in CASES] for t in args.terrains}
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if args.frame is not None:
        retime_case(args.terrains[0], 0.3, -1.0, args.step, frame=args.frame)
    emit_json(result, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
