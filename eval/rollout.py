"""One closed-loop rollout of the walking controller, with metrics, plots and a video.

    python -m eval.rollout --terrain flat --policy baseline --seconds 20 --seed 0 --json out/flat.json

Prints the metrics and writes them as JSON (keys documented in the README); ``--plots DIR`` writes
the paper-style figures, ``--video PATH`` an MP4 (or GIF) rendered offscreen (``MUJOCO_GL=egl``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

from eval._io import single_threaded_blas
from toro_gym.scenarios import EXPERIMENTS, default_config, experiment, plan_seconds
from toro_gym.sim import BASE_ESTIMATORS, Push, SimConfig, run_closed_loop
from toro_gym.terrain import TERRAINS


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m eval.rollout", description=__doc__.splitlines()[0])
    p.add_argument("--terrain", default=None, choices=TERRAINS, help="default: flat, or the scenario's")
    p.add_argument("--scenario", default=None, choices=tuple(EXPERIMENTS),
                   help="a named experiment (toro_gym.scenarios.EXPERIMENTS): its terrain and gait, which "
                        "the other flags override")
    p.add_argument("--policy", default="baseline", help="'baseline' (the model-based controller)")
    p.add_argument("--seconds", type=float, default=None,
                   help="simulated time, s (default 20, or the scenario's whole plan)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--step-length", type=float, default=None, help="m (default: the terrain's, see README)")
    p.add_argument("--step-width", type=float, default=None, help="lateral distance between the feet, m")
    p.add_argument("--steps", type=int, default=None, help="number of steps (default: fill --seconds)")
    p.add_argument("--t-ss", type=float, default=None, help="single-support time, s")
    p.add_argument("--t-ds", type=float, default=None, help="double-support time, s")
    p.add_argument("--step-height", type=float, default=None, help="swing apex height, m")
    p.add_argument("--com-height", type=float, default=None,
                   help="CoM height above the soles of the plan and the controller, m (default 0.96)")
    p.add_argument("--edge-contacts", action="store_true",
                   help="the rear foot rolls onto its front edge and pivots before lift-off (paper II-B)")
    p.add_argument("--toe-off-pitch", type=float, default=None,
                   help="with --edge-contacts: the rear sole's pitch at lift-off, rad (default 0.4)")
    p.add_argument("--stand", action="store_true", help="balance in place without stepping")
    p.add_argument("--push", action="append", default=[], metavar="t,Fx,Fy,duration",
                   help="a force on the torso (N, world) from t for duration (s); repeatable")
    p.add_argument("--no-stabilization", action="store_true", help="disable stance-foot damping")
    p.add_argument("--no-wrench-transition", action="store_true", help="instantaneous contact switches")
    p.add_argument("--no-mpc", action="store_true", help="the paper's controller without the momentum MPC")
    p.add_argument("--no-early-touchdown", action="store_true",
                   help="swing feet keep descending to the planned height after a measured contact")
    p.add_argument("--base-estimator", default="iekf", choices=BASE_ESTIMATORS,
                   help="the floating-base state: 'iekf' (the invariant EKF on the IMU, encoders and F/T "
                        "contacts) or 'ideal' (the simulator's ground truth)")
    p.add_argument("--paper", action="store_true",
                   help="the paper's controller alone (SimConfig.paper(): no MPC, no F/T in the loop but the "
                        "estimator's contact detection, no stance relocation, the single swing quintic)")
    p.add_argument("--json", type=Path, default=None, help="write the metrics here")
    p.add_argument("--plots", type=Path, default=None, help="write paper-style PNG figures here")
    p.add_argument("--video", type=Path, default=None, help="write a video (.mp4 or .gif) here")
    p.add_argument("--camera-azimuth", type=float, default=120.0,
                   help="the video's tracking camera, deg about the vertical (90: from the side)")
    return p


def config_from_args(args: argparse.Namespace) -> SimConfig:
    """The :class:`SimConfig` the CLI arguments describe: the terrain's default experiment, or the named
    one (:mod:`toro_gym.scenarios`), with the given overrides (raises ValueError on bad values); sets
    ``args.terrain`` and ``args.seconds`` where they were left to their defaults."""
    terrain, overrides = experiment(args.scenario) if args.scenario is not None else ("flat", {})
    args.terrain = args.terrain or terrain
    overrides.update({
        name: value
        for name, value in (
            ("step_length", args.step_length), ("step_width", args.step_width), ("n_steps", args.steps),
            ("t_ss", args.t_ss), ("t_ds", args.t_ds), ("step_height", args.step_height),
            ("com_height", args.com_height), ("edge_contacts", args.edge_contacts or None),
            ("toe_off_pitch", args.toe_off_pitch),
        )
        if value is not None
    })
    if args.seconds is None:
        args.seconds = 20.0
        if args.scenario is not None:
            args.seconds = plan_seconds(default_config(args.terrain, 20.0, **overrides).gait)
    cfg = default_config(args.terrain, args.seconds, **overrides)
    wbc = dataclasses.replace(
        cfg.wbc, stabilization=not args.no_stabilization, wrench_transition=not args.no_wrench_transition
    )
    cfg = dataclasses.replace(
        cfg,
        gait=None if args.stand else cfg.gait,
        wbc=wbc,
        mpc=None if args.no_mpc else cfg.mpc,
        early_touchdown=not args.no_early_touchdown,
        base_estimator=args.base_estimator,
        pushes=tuple(Push.parse(s) for s in args.push),
    )
    return cfg.paper() if args.paper else cfg


class VideoWriter:
    """Offscreen frames of the robot (tracking camera) collected during the rollout."""

    def __init__(self, width: int = 640, height: int = 480, azimuth: float = 120.0):
        self.size = (height, width)
        self.azimuth = azimuth
        self.renderer = None
        self.frames = []

    def __call__(self, loop) -> None:
        if self.renderer is None:  # the model exists only once the loop does
            import mujoco

            self.renderer = mujoco.Renderer(loop.model, height=self.size[0], width=self.size[1])
            self.cam = mujoco.MjvCamera()
            self.cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
            self.cam.trackbodyid = loop.model.body("pelvis").id
            self.cam.distance, self.cam.elevation, self.cam.azimuth = 3.2, -15.0, self.azimuth
        self.renderer.update_scene(loop.data, self.cam)
        self.frames.append(self.renderer.render().copy())

    def save(self, path: Path, fps: int = 30) -> None:
        import imageio.v2 as imageio

        path.parent.mkdir(parents=True, exist_ok=True)
        if path.suffix == ".gif":
            imageio.mimsave(path, self.frames, duration=1.0 / fps)
        else:
            imageio.mimsave(path, self.frames, fps=fps)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    single_threaded_blas()
    if args.policy != "baseline":
        raise SystemExit(f"--policy {args.policy!r}: only 'baseline' is available in this version")
    try:
        cfg = config_from_args(args)
    except ValueError as err:
        raise SystemExit(f"error: {err}") from None
    video = VideoWriter(azimuth=args.camera_azimuth) if args.video is not None else None
    metrics, rec, _ = run_closed_loop(cfg, args.seconds, args.seed, frame_callback=video)
    result = {"terrain": args.terrain, "seed": args.seed, "policy": args.policy,
              "base_estimator": cfg.base_estimator, "paper": args.paper, **metrics}
    text = json.dumps(result, indent=2)
    print(text)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(text + "\n")
    if args.plots is not None:
        from eval.figures import plot_edge_contact, plot_normal_force, plot_stance_velocity, plot_tracking

        args.plots.mkdir(parents=True, exist_ok=True)
        plot_tracking(rec, args.plots / "tracking.png", title=f"{args.terrain}, seed {args.seed}")
        plot_normal_force(rec, args.plots / "normal_force.png")
        plot_stance_velocity(rec, args.plots / "stance_velocity.png")
        if cfg.gait is not None and cfg.gait.edge_contacts:
            plot_edge_contact(rec, args.plots / "edge_contact.png")
    if video is not None:
        video.save(args.video)
    return 0


if __name__ == "__main__":
    sys.exit(main())
