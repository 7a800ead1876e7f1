"""The arm reflex seen from the front: the baseline and the reflex (``arm`` = 1) on one mixed-course seed.
Figure: `docs/img/arm_reflex_124.png` (docs/experiments.md, the arm reflex).

    MUJOCO_GL=egl python -m studies.arm_frame --seed 124 --from 9.5 --to 10.6 \
        --png docs/img/arm_reflex_124.png

Both run ``toro_gym/WalkMixed-v0`` with ``arm_reflex=True`` and a constant action, zero except ``arm``
(0: the baseline, 1: the reflex at full gain). Between ``--from`` and ``--to`` (s) every 0.1 s, the
baseline's frame at its largest torso tilt and the reflex's at the arms' largest excursion from their
standing pose are kept and written side by side (PNG); the figures are printed.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from studies.retime_cost import FRONT_VIEW
from toro_gym.metrics import cos_tilt, tilt_deg
from toro_gym.rules import ARM_REFLEX_JOINTS


def arm_frame(seed: int, t_from: float, t_to: float, gain: float) -> tuple[np.ndarray, dict[str, float]]:
    """One episode with the constant ``arm`` action ``gain``, up to ``t_to``; returns the kept frame and
    its figures: ``t`` (s), ``tilt_deg`` (torso) and ``arm_deg`` (the arm joints' largest excursion)."""
    import gymnasium as gym

    import toro_gym  # noqa: F401  (registers the ids)

    env = gym.make("toro_gym/WalkMixed-v0", arm_reflex=True, render_mode="rgb_array", width=400,
                   height=400, default_camera_config=FRONT_VIEW)
    env.reset(seed=seed)
    u = env.unwrapped
    loop = u.loop
    st = loop.state
    idx = np.array([st.joint_names.index(n) for n in ARM_REFLEX_JOINTS])
    q0 = np.array([st.posture_nominal[st.posture_joints.index(n)] for n in ARM_REFLEX_JOINTS])
    a = np.zeros(len(u.action_names), np.float32)
    a[u.action_names.index("arm")] = gain
    best: dict[str, float] = {}
    frame = None
    done = False
    while not done and loop.t <= t_to:
        _, _, terminated, truncated, _ = env.step(a)
        done = terminated or truncated  # a fall ends the episode: no frame after it
        if loop.t >= t_from and round(loop.t * 10.0, 6) % 1.0 == 0.0:
            tilt = tilt_deg(cos_tilt(loop.data.xmat[loop.torso_id]))
            arm = math.degrees(float(np.abs(st.q_joints[idx] - q0).max()))
            key = tilt if gain == 0.0 else arm
            if frame is None or key > best["key"]:
                best = {"key": key, "t": round(loop.t, 2), "tilt_deg": round(tilt, 1),
                        "arm_deg": round(arm, 1)}
                frame = env.render()
    env.close()
    if frame is None:
        raise SystemExit(f"arm_frame: no frame between {t_from} and {t_to} s (the episode ended first)")
    best.pop("key")
    return frame, best


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m studies.arm_frame", description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=124, help="the reset seed of both episodes")
    p.add_argument("--from", dest="t_from", type=float, default=9.5, help="first time considered, s")
    p.add_argument("--to", dest="t_to", type=float, default=10.6, help="last time considered, s")
    p.add_argument("--png", type=Path, required=True, help="write the two frames here, side by side")
    args = p.parse_args(argv)
    if not 0.0 <= args.t_from < args.t_to <= 20.0:
        p.error(f"--from {args.t_from} / --to {args.t_to}: need 0 <= from < to <= 20 s")
    import imageio.v3 as iio

    shots = []
    for gain, name in ((0.0, "baseline"), (1.0, "arm reflex")):
        frame, figures = arm_frame(args.seed, args.t_from, args.t_to, gain)
        print(name, figures)
        shots.append(frame)
    args.png.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(args.png, np.concatenate(shots, axis=1))
    print(args.png)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
