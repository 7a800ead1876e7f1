"""Solve time of the momentum MPC and tick time of the momentum Kalman filter.

The MPC problem is a walking-like horizon (double then single support, moving references, a state
off the reference), the MPC's own interval ``dt = 0.02 s``. Figures (median of ``reps`` calls,
µs, ``time.perf_counter_ns``):

* ``mpc_solve_us_n{N}``: :meth:`MomentumMPC.solve` (Riccati, time-varying expm linearization) for
  N = 10, 20, 40; ``mpc_solve_first_order_us_n20`` and ``mpc_solve_once_us_n20`` for the seed's
  first-order discretization and the once-linearized model;
* ``mpc_condensed_solve_us_n{N}``: the seed's condensed least squares (Cholesky), N = 10, 20;
* ``mpc_us_per_tick``: the default (N = 20) solve amortized over its replanning interval
  ``dt / CONTROL_DT`` = 20 ticks of the 1 kHz loop (budget 100 µs);
* ``kf_predict_us``, ``kf_update_us``, ``kf_tick_us`` (both): :class:`MomentumKF`.

Run as a script it sets ``OPENBLAS_NUM_THREADS=1`` (unless set) before numpy loads; imported after
numpy, the figures are those of whatever BLAS threading the process has.

    python -m eval.bench_mpc [--reps 200] [--json OUT]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from eval._io import emit_json, single_threaded_blas
from toro_gym.constants import CONTROL_DT, RIGHT, TOTAL_MASS
from toro_gym.control.mpc import MomentumMPC, MomentumMPCConfig
from toro_gym.estimation.momentum_kf import MomentumKF


def _median_us(fn: Callable[[], object], reps: int) -> float:
    fn()  # warm-up
    times = np.empty(reps)
    for i in range(reps):
        t0 = time.perf_counter_ns()
        fn()
        times[i] = time.perf_counter_ns() - t0
    return float(np.median(times) / 1e3)


def walking_problem(n: int, dt: float, seed: int = 0) -> tuple[np.ndarray, ...]:
    """``(x0, cop_ref, x_ref, p_feet, contact)``: double support, then the right foot lifts."""
    rng = np.random.default_rng(seed)
    t = dt * (np.arange(n) + 1)
    contact = np.ones((n, 2), bool)
    contact[n // 2 :, RIGHT] = False
    p_feet = np.tile([[0.0, 0.1, 0.0], [0.1, -0.1, 0.0]], (n, 1, 1))
    cop_ref = np.stack([0.03 * np.sin(3 * t), 0.09 * np.minimum(1, 2 * t / t[-1])], axis=1)
    x_ref = np.zeros((n, 9))
    x_ref[:, 0:3] = np.stack([0.02 * t, 0.02 * np.sin(4 * t), np.full(n, 0.87)], axis=1)
    x_ref[:, 3:5] = TOTAL_MASS * np.stack([np.full(n, 0.02), 0.08 * np.cos(4 * t)], axis=1)
    x0 = x_ref[0] + np.concatenate([rng.normal(0, 0.01, 3), rng.normal(0, 1, 3), rng.normal(0, 0.5, 3)])
    return x0, cop_ref, x_ref, p_feet, contact


def mpc_figures(reps: int = 200) -> dict[str, float]:
    """The MPC and KF timings listed in the module docstring."""
    figures: dict[str, float] = {}

    def solve_us(method: str, reps: int, **kw) -> float:
        cfg = MomentumMPCConfig(**kw)
        ctrl = MomentumMPC(cfg)
        args = walking_problem(cfg.horizon, cfg.dt)
        return _median_us(lambda: getattr(ctrl, method)(*args), reps)

    for n in (10, 20, 40):
        figures[f"mpc_solve_us_n{n}"] = solve_us("solve", reps, horizon=n)
    figures["mpc_solve_first_order_us_n20"] = solve_us(
        "solve", reps, horizon=20, discretization="first_order"
    )
    figures["mpc_solve_once_us_n20"] = solve_us("solve", reps, horizon=20, linearize_once=True)
    for n in (10, 20):
        figures[f"mpc_condensed_solve_us_n{n}"] = solve_us("solve_condensed", max(10, reps // 10), horizon=n)
    default = MomentumMPCConfig()
    ticks_per_solve = round(default.dt / CONTROL_DT)
    figures["mpc_us_per_tick"] = figures[f"mpc_solve_us_n{default.horizon}"] / ticks_per_solve

    kf = MomentumKF()
    kf.reset(np.array([0.0, 0.0, 0.87]), np.zeros(3), np.zeros(3))
    wrenches = np.array([[5.0, -3.0, 370.0, 1.0, 2.0, 0.1], [-2.0, 4.0, 380.0, -1.5, 1.0, 0.0]])
    p_feet = np.array([[0.0, 0.1, 0.0], [0.0, -0.1, 0.0]])
    c, l, k = np.array([0.001, 0.0, 0.87]), np.array([0.1, -0.2, 0.0]), np.array([0.05, 0.0, 0.01])
    kf_reps = 20 * reps
    figures["kf_predict_us"] = _median_us(lambda: kf.predict(wrenches, p_feet, CONTROL_DT), kf_reps)
    figures["kf_update_us"] = _median_us(lambda: kf.update(c, l, k), kf_reps)

    def tick() -> None:
        kf.predict(wrenches, p_feet, CONTROL_DT)
        kf.update(c, l, k)

    figures["kf_tick_us"] = _median_us(tick, kf_reps)
    return figures


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m eval.bench_mpc", description=__doc__.splitlines()[0])
    p.add_argument("--reps", type=int, default=200, help="solves per figure (KF: 20x)")
    p.add_argument("--json", type=Path, default=None, help="write the figures here")
    args = p.parse_args(argv)
    single_threaded_blas()  # the condensed solve runs 30-100x slower with 2 threads on 2 busy cores
    emit_json(mpc_figures(args.reps), args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
