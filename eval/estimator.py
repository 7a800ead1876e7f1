"""Momentum estimation while walking: the Kalman filter vs a low-pass filter vs wrench integration.

    python -m eval.estimator --terrain flat --seconds 12 --seed 0 --json out/estimator.json [--plots DIR]
        [--joint-noise 2e-4] [--joint-vel-noise 0.2] [--ft-noise 5] [--ft-bias 10]

The baseline controller walks the terrain's default experiment with noisy joint encoders
(position and velocity) and noisy, biased ankle F/T sensors. Three estimators of ``(c, l, k)``
(CoM, linear momentum, angular momentum about the CoM, world) run on the same measurements:

- ``kf``: :class:`~toro_gym.estimation.momentum_kf.MomentumKF` (wrenches in the prediction, the
  kinematic centroidal quantities as measurements, F/T offset states);
- ``lpf``: the kinematic quantities low-pass filtered (first order, ``--lpf-hz``);
- ``integration``: the measured wrenches integrated from the true initial state.

Ground truth: MuJoCo's subtree CoM, linear velocity and angular momentum of the robot.
JSON: ``com_rms`` (m), ``linmom_rms`` (kg m/s), ``angmom_rms`` (N m s), each
``{"kf", "lpf", "integration"}``, and ``lag_ms`` ``{"kf", "lpf"}`` (the delay that best aligns the
estimated linear momentum with the truth).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import mujoco
import numpy as np

from eval._io import single_threaded_blas
from toro_gym.constants import CONTROL_DT
from toro_gym.estimation.momentum_kf import LowPassMomentum, MomentumKF, MomentumKFConfig, WrenchIntegrator
from toro_gym.scenarios import default_config
from toro_gym.sim import ClosedLoop
from toro_gym.terrain import TERRAINS

ESTIMATORS = ("kf", "lpf", "integration")


def true_momentum(loop: ClosedLoop, out: np.ndarray) -> np.ndarray:
    """(c, l, k) of the robot from MuJoCo's state (the pelvis subtree), world frame."""
    m, d = loop.model, loop.data
    mujoco.mj_forward(m, d)
    mujoco.mj_subtreeVel(m, d)
    b = loop.pelvis_id
    mass = m.body_subtreemass[b]
    out[0:3] = d.subtree_com[b]
    out[3:6] = mass * d.subtree_linvel[b]
    out[6:9] = d.subtree_angmom[b]
    return out


def best_lag_ms(estimate: np.ndarray, truth: np.ndarray, max_ms: int = 80) -> float:
    """The delay s (ms, 0..max) minimising RMS(estimate(t) - truth(t - s))."""
    errs = [np.sqrt(np.mean((estimate[s:] - truth[: len(truth) - s]) ** 2)) for s in range(max_ms + 1)]
    return float(np.argmin(errs) * CONTROL_DT * 1e3)


def run(args: argparse.Namespace) -> tuple[dict, dict]:
    cfg = dataclasses.replace(
        default_config(args.terrain, args.seconds),
        joint_noise_pos=args.joint_noise,
        joint_noise_vel=args.joint_vel_noise,
        ft_noise_force=args.ft_noise,
        ft_noise_torque=args.ft_noise / 10,
        ft_bias_force=args.ft_bias,
    )
    loop = ClosedLoop(cfg, args.seed)
    n = int(round(args.seconds / CONTROL_DT))
    truth = np.zeros((n, 9))
    est = {name: np.zeros((n, 9)) for name in ESTIMATORS}
    x = np.zeros(9)
    true_momentum(loop, x)
    st = loop.state
    kf = MomentumKF(MomentumKFConfig(mass=st.mass))
    kf.reset(x[0:3], x[3:6], x[6:9])
    lpf = LowPassMomentum(args.lpf_hz, CONTROL_DT)
    integ = WrenchIntegrator(x, mass=st.mass)
    for k in range(n):
        true_momentum(loop, truth[k])
        loop.tick()  # reads the (noisy) sensors of this state, then steps
        c, l, kk = st.com_pos, st.momentum[0:3], st.momentum[3:6]
        kf.predict(st.wrench, st.feet_pos, CONTROL_DT)
        kf.update(c, l, kk)
        est["kf"][k] = kf.x_hat[0:9]
        est["lpf"][k] = lpf.update(c, l, kk)
        est["integration"][k] = integ.predict(st.wrench, st.feet_pos, CONTROL_DT)
        if loop.fell():
            n = k + 1
            break
    truth = truth[:n]
    est = {name: e[:n] for name, e in est.items()}

    def rms(name: str, sl: slice) -> float:
        return float(np.sqrt(np.mean(np.sum((est[name][:, sl] - truth[:, sl]) ** 2, axis=1))))

    result = {
        "terrain": args.terrain,
        "seed": args.seed,
        "sim_seconds": n * CONTROL_DT,
        "fell": bool(loop.fell()),
        "com_rms": {e: rms(e, slice(0, 3)) for e in ESTIMATORS},
        "linmom_rms": {e: rms(e, slice(3, 6)) for e in ESTIMATORS},
        "angmom_rms": {e: rms(e, slice(6, 9)) for e in ESTIMATORS},
        "lag_ms": {e: best_lag_ms(est[e][:, 3:6], truth[:, 3:6]) for e in ("kf", "lpf")},
        "noise": {
            "joint_pos_rad": args.joint_noise, "joint_vel_radps": args.joint_vel_noise,
            "ft_force_N": args.ft_noise, "ft_torque_Nm": args.ft_noise / 10, "ft_bias_N": args.ft_bias,
            "lpf_hz": args.lpf_hz,
        },
    }
    return result, {"truth": truth, **est}


def plot(series: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.arange(len(series["truth"])) * CONTROL_DT
    fig, axes = plt.subplots(3, 1, figsize=(10, 7), sharex=True)
    for ax, j, label in zip(axes, (4, 3, 6), ("l_y [kg m/s]", "l_x [kg m/s]", "k_x [N m s]")):
        ax.plot(t, series["lpf"][:, j], lw=0.8, label="low-pass")
        ax.plot(t, series["integration"][:, j], lw=0.8, label="wrench integration")
        ax.plot(t, series["kf"][:, j], lw=1.0, label="KF")
        ax.plot(t, series["truth"][:, j], "k--", lw=1.0, label="truth")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(ncol=4, fontsize=8)
    axes[0].set_title("momentum estimates while walking (noisy encoders, noisy biased F/T)")
    axes[-1].set_xlabel("t [s]")
    lo, hi = series["truth"][:, [3, 4, 6]].min(), series["truth"][:, [3, 4, 6]].max()
    for ax in axes:
        ax.set_ylim(lo - 0.5 * (hi - lo), hi + 0.5 * (hi - lo))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m eval.estimator", description=__doc__.splitlines()[0])
    p.add_argument("--terrain", default="flat", choices=TERRAINS)
    p.add_argument("--seconds", type=float, default=12.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--joint-noise", type=float, default=2e-4, help="encoder position noise std, rad")
    p.add_argument("--joint-vel-noise", type=float, default=0.2, help="joint velocity noise std, rad/s")
    p.add_argument("--ft-noise", type=float, default=5.0, help="F/T force noise std, N (torque: /10 N m)")
    p.add_argument("--ft-bias", type=float, default=10.0, help="F/T vertical force offset per foot, N")
    p.add_argument("--lpf-hz", type=float, default=10.0, help="cut-off of the low-pass baseline, Hz")
    p.add_argument("--json", type=Path, required=True)
    p.add_argument("--plots", type=Path, default=None)
    args = p.parse_args(argv)
    single_threaded_blas()
    result, series = run(args)
    text = json.dumps(result, indent=2)
    print(text)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(text + "\n")
    if args.plots is not None:
        args.plots.mkdir(parents=True, exist_ok=True)
        plot(series, args.plots / "estimator.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
