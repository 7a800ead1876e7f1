"""The main job: the model-based walking controller on every terrain, then the shipped residual
policy against it, with reports.

    python -m eval.demo [--out out/demo] [--seconds 12] [--terrains flat rough ...]
                        [--policy assets/policies/push_reg/model.zip] [--episodes 2] [--no-policy]

1. For each terrain, the paper's experiment (:mod:`toro_gym.scenarios`, the baseline controller,
   seed 0): the rollout metrics (``<terrain>.json``), a rendered frame (``<terrain>.png``,
   offscreen with ``MUJOCO_GL=egl``), the tracking plot (``<terrain>_tracking.png``) and a summary
   table (``report.md``).
   The mattress runs long enough to step onto its mattress (``toro_gym.scenarios.ON_FEATURE_S``).
2. ``eval.compare`` of the shipped policy against the baseline on ``--episodes`` held-out seeds
   (from ``HELD_OUT_SEEDS``) of 10 s per terrain (``compare/report.md``, plots, a video of the policy on the
   mixed course, ``compare/compare.json``); the mattress in ``compare_mattress/``, 30 s episodes.
3. The pushes of ``DEMO_PUSHES`` (cells of the push benchmark, ``eval.push_recovery``, chosen in
   advance) on the baseline, the hand rules alone and the policy (``pushes/report.md``,
   ``pushes/pushes.json``) with a video of each kind under the first push (``pushes/<kind>.mp4``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from eval._io import single_threaded_blas
from eval.figures import plot_tracking
from toro_gym import ASSETS_DIR
from toro_gym.scenarios import ON_FEATURE_S, default_config
from toro_gym.sim import run_closed_loop
from toro_gym.terrain import TERRAINS

SHIPPED_POLICY = ASSETS_DIR / "policies" / "push_reg" / "model.zip"
"""The residual PPO policy shipped with the package (assets/policies/push_reg/: trained on the push task on
the estimator, atop the arm reflex, DCM stepping and the knee lift; the earlier ppo_push, on the estimator
atop the first two rules, and ppo_mixed_arm_dcm, ppo_mixed_arm and ppo_mixed, trained on the ground truth,
are kept beside it)."""
DEMO_PUSHES: tuple[tuple[str, str, float, float], ...] = (
    ("flat", "ss_mid", 90.0, 17.5), ("grass", "ss_early", 45.0, 22.5), ("grass", "ss_mid", 270.0, 22.5),
    ("flat", "ds", 270.0, 17.5),
)
"""(terrain, phase, direction deg, impulse N s) of the demo's 0.1-s pushes, at seed 0, chosen in advance
among the push benchmark's cells (docs/training.md#push-recovery-benchmark-evalpush_recovery) where the
kinds differ, for the shipped policy: a push to the left mid single support that the baseline falls from
and the rules and the policy survive (its videos), one to the front left early in single support on grass
that only the policy survives, one to the right mid single support on grass that only the rules survive,
and one to the right in double support that only the baseline falls from."""
HELD_OUT_SEEDS = 20000
"""First evaluation seed: disjoint from the training envs' (0-3) and the training-time evaluation's
(10000-10003)."""

COLUMNS = (
    ("fell", "fell"),
    ("distance_m", "distance [m]"),
    ("steps_taken", "steps"),
    ("dcm_err_mean_mm", "DCM err mean x/y [mm]"),
    ("com_err_mean_mm", "CoM err mean x/y [mm]"),
    ("touchdown_err_max_cm", "touchdown err max [cm]"),
    ("tau_max_jump_Nm", "max torque jump [N m]"),
    ("rtf", "real-time factor"),
)


class FrameGrabber:
    """Keeps one offscreen frame of the robot at a chosen simulated time."""

    def __init__(self, at_s: float, width: int = 640, height: int = 480):
        self.at_s, self.size = at_s, (height, width)
        self.frame = None

    def __call__(self, loop) -> None:
        if self.frame is not None or loop.t < self.at_s:
            return
        import mujoco

        renderer = mujoco.Renderer(loop.model, height=self.size[0], width=self.size[1])
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        cam.trackbodyid = loop.model.body("pelvis").id
        cam.distance, cam.elevation, cam.azimuth = 3.5, -15.0, 135.0
        renderer.update_scene(loop.data, cam)
        self.frame = renderer.render().copy()
        renderer.close()


def fmt(value) -> str:
    if isinstance(value, list):
        return " / ".join(f"{v:.1f}" for v in value)
    if isinstance(value, float):
        return f"{value:.2f}"
    return str(value)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m eval.demo", description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("out/demo"))
    p.add_argument("--seconds", type=float, default=12.0)
    p.add_argument("--terrains", nargs="+", default=list(TERRAINS), choices=TERRAINS)
    p.add_argument("--policy", type=Path, default=SHIPPED_POLICY, help="policy model.zip to compare")
    p.add_argument("--episodes", type=int, default=2, help="compare: episodes per terrain and controller")
    p.add_argument("--no-policy", action="store_true", help="skip the policy comparison and its pushes")
    p.add_argument("--no-pushes", action="store_true", help="skip the pushes")
    args = p.parse_args(argv)
    single_threaded_blas()
    args.out.mkdir(parents=True, exist_ok=True)
    import imageio.v2 as imageio

    rows = []
    for terrain in args.terrains:
        # long enough to reach the terrain's feature (the mattress is 1 m ahead: 21 s at 0.05 m/s)
        seconds = max(args.seconds, ON_FEATURE_S.get(terrain, 0.0) + 4.0)
        cfg = default_config(terrain, seconds)
        grab = FrameGrabber(at_s=ON_FEATURE_S.get(terrain, 0.6 * seconds))
        metrics, rec, _ = run_closed_loop(cfg, seconds, seed=0, frame_callback=grab)
        result = {"terrain": terrain, "seed": 0, "policy": "baseline", **metrics}
        (args.out / f"{terrain}.json").write_text(json.dumps(result, indent=2) + "\n")
        if grab.frame is not None:
            imageio.imwrite(args.out / f"{terrain}.png", grab.frame)
        plot_tracking(rec, args.out / f"{terrain}_tracking.png", title=f"{terrain}, baseline, seed 0")
        rows.append(result)
        print(f"{terrain:9s} fell={metrics['fell']} distance={metrics['distance_m']:.2f} m "
              f"dcm_err={fmt(metrics['dcm_err_mean_mm'])} mm rtf={metrics['rtf']:.2f}")
    lines = [
        f"# toro_gym demo: the baseline controller, {args.seconds:g} s per terrain (the mattress: "
        f"{max(args.seconds, ON_FEATURE_S['mattress'] + 4.0):g} s, to cross onto it), seed 0",
        "",
        "| terrain | seconds | " + " | ".join(c[1] for c in COLUMNS) + " |",
        "|---" * (len(COLUMNS) + 2) + "|",
    ]
    for r in rows:
        cells = " | ".join(fmt(r[c[0]]) for c in COLUMNS)
        lines.append(f"| {r['terrain']} | {r['sim_seconds']:.0f} | {cells} |")
    lines += ["", "Frames: `<terrain>.png`; tracking plots: `<terrain>_tracking.png`."]
    (args.out / "report.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {args.out / 'report.md'}")
    if not args.no_policy:
        from eval import compare

        groups = {  # 10 s episodes; the mattress's long enough to be on it, in a report of its own
            "compare": ([t for t in args.terrains if t not in ON_FEATURE_S], 10.0),
            **{f"compare_{t}": ([t], ON_FEATURE_S[t] + 4.0) for t in args.terrains if t in ON_FEATURE_S},
        }
        for name, (terrains, seconds) in groups.items():
            if terrains:
                cmp_dir = args.out / name
                compare.main([
                    "--policy", str(args.policy), "--episodes", str(args.episodes),
                    "--seeds-from", str(HELD_OUT_SEEDS), "--seconds", f"{seconds:g}",
                    "--terrains", *terrains,
                    "--json", str(cmp_dir / "compare.json"), "--report", str(cmp_dir),
                ])
    if not args.no_pushes:
        run_pushes(args.out / "pushes", None if args.no_policy else args.policy)
    return 0


def run_pushes(folder: Path, policy: Path | None) -> Path:
    """Each ``DEMO_PUSHES`` push on every kind (the policy's only with ``policy``); writes
    ``pushes.json``, ``report.md`` and each kind's video of the first push. Returns the report."""
    from eval._io import map_episodes
    from eval.compare import kind_env_kwargs
    from train.ppo import policy_env_kwargs

    kinds = ("baseline", "rules", "policy") if policy is not None else ("baseline", "rules")
    base = policy_env_kwargs(policy) if policy is not None else {}
    folder.mkdir(parents=True, exist_ok=True)
    tasks = [dict(kind=k, policy=str(policy), env_kwargs=kind_env_kwargs(k, base), terrain=t, phase=ph,
                  direction_deg=d, duration=0.1, iters=0, seed=0, impulse=imp,
                  video=str(folder / f"{k}.mp4") if i == 0 else None)
             for k in kinds for i, (t, ph, d, imp) in enumerate(DEMO_PUSHES)]
    survived = map_episodes(_push_trial, tasks, 2)
    rows = [{**{k: v for k, v in t.items() if k not in ("env_kwargs", "iters")}, "survived": ok}
            for t, ok in zip(tasks, survived)]
    (folder / "pushes.json").write_text(json.dumps(rows, indent=2) + "\n")
    lines = ["# 0.1-s pushes while walking: baseline, rules alone, policy (seed 0)", "",
             "| terrain | phase | direction deg | impulse N s | " + " | ".join(kinds) + " |",
             "|---" * (4 + len(kinds)) + "|"]
    for i, (t, ph, d, imp) in enumerate(DEMO_PUSHES):
        cells = ["survived" if rows[j * len(DEMO_PUSHES) + i]["survived"] else "**fell**"
                 for j in range(len(kinds))]
        lines.append(f"| {t} | {ph} | {d:g} | {imp:g} | " + " | ".join(cells) + " |")
    lines += ["", "Videos of the first push: " + ", ".join(f"[{k}]({k}.mp4)" for k in kinds), ""]
    path = folder / "report.md"
    path.write_text("\n".join(lines))
    print(f"wrote {path}")
    return path


def _push_trial(task: dict) -> bool:
    from eval import push_recovery

    video = Path(task["video"]) if task["video"] else None
    return push_recovery.survives(task, task["impulse"], video)


if __name__ == "__main__":
    # run through the importable module, so that the worker processes find _push_trial in eval.demo
    from eval import demo as _module

    raise SystemExit(_module.main())
