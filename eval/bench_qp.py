"""Solve time and accuracy of every contact-QP backend (`toro_gym.control.contact_qp`).

Two representative 1 kHz problems, each repeated ``reps`` times with the demanded CoM wrench
perturbed a little per repetition (like consecutive ticks, so warm starts act as in the loop):

* ``double_support``: both feet in full stance, CoM between them, a DCM-tracking demand and the
  MPC's desired wrenches ``f_d``;
* ``single_support``: left stance, right foot swinging (pinned to its impedance wrench), CoM
  above the stance foot.

The backends take turns in blocks of 100 repetitions. Per case and backend: median / p99 of the whole
``ContactQP.solve`` call and median of its backend part (µs, ``time.perf_counter_ns``), and the max
deviation (N or N m, any component) from the most exact solution, taken as native quadprog's
(Goldfarb-Idnani dual active set: it ends with a direct solve on the final active set, no
tolerance-based stopping).

    python -m eval.bench_qp [--reps 3000] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from scipy.spatial.transform import Rotation

from toro_gym.constants import GRAVITY, TOTAL_MASS
from toro_gym.control.contact_qp import BACKENDS, ContactQP, ContactQPConfig

REFERENCE = "quadprog"
BLOCK = 100


def _cases() -> dict[str, tuple[np.ndarray, ...]]:
    """``(r_foot_com_world, R_foot_world, alpha, w_imp, b, f_d)`` of each representative problem."""
    mg = TOTAL_MASS * GRAVITY
    R = Rotation.from_euler("xyz", [[0.02, -0.03, 0.05], [-0.01, 0.02, -0.04]]).as_matrix()
    double = (
        np.array([[0.04, 0.10, -0.88], [-0.06, -0.10, -0.87]]),
        R,
        np.ones(2),
        np.zeros((2, 6)),
        np.array([25.0, -40.0, mg + 30.0, 12.0, -8.0, 1.5]),
        np.array([[5.0, -10.0, 0.55 * mg, 1.0, -0.5, 0.0], [5.0, -10.0, 0.45 * mg, -1.0, 0.5, 0.0]]),
    )
    single = (
        np.array([[0.02, 0.01, -0.88], [0.25, -0.2, -0.80]]),
        R,
        np.array([1.0, 0.0]),
        np.array([[0.0] * 6, [6.0, -4.0, 12.0, 0.8, -1.2, 0.3]]),
        np.array([15.0, -60.0, mg - 20.0, 20.0, 6.0, -2.0]),
        None,
    )
    return {"double_support": double, "single_support": single}


def qp_figures(reps: int = 3000, seed: int = 0) -> dict[str, float]:
    """``{case}.{backend}.{median_us, p99_us, backend_median_us, max_dev_N, nonoptimal}`` for all backends."""
    rng = np.random.default_rng(seed)
    figures: dict[str, float] = {}
    for case, (r, R, alpha, w_imp, b, f_d) in _cases().items():
        demands = b + rng.uniform(-1.0, 1.0, (reps, 6)) * np.array([5.0, 5.0, 5.0, 1.0, 1.0, 0.2])
        reference = ContactQP(ContactQPConfig(backend=REFERENCE))
        exact = np.array([reference.solve(r, R, alpha, w_imp, bk, f_d).copy() for bk in demands])
        qps = {backend: ContactQP(ContactQPConfig(backend=backend)) for backend in BACKENDS}
        total = {backend: np.empty(reps) for backend in BACKENDS}
        inner = {backend: np.empty(reps) for backend in BACKENDS}
        deviation = dict.fromkeys(BACKENDS, 0.0)
        nonoptimal = dict.fromkeys(BACKENDS, 0)
        # backends take turns in blocks: a load spike from other processes hits them alike, while
        # within a block the caches stay warm as in the control loop
        for start in range(0, reps, BLOCK):
            for backend, qp in qps.items():
                for k in range(start, min(start + BLOCK, reps)):
                    t0 = time.perf_counter_ns()
                    w = qp.solve(r, R, alpha, w_imp, demands[k], f_d)
                    total[backend][k] = (time.perf_counter_ns() - t0) * 1e-3
                    inner[backend][k] = qp.backend_time_us
                    deviation[backend] = max(deviation[backend], float(np.abs(w - exact[k]).max()))
                    nonoptimal[backend] += qp.nonoptimal
        for backend in BACKENDS:
            key = f"{case}.{backend}"
            figures[f"{key}.median_us"] = float(np.median(total[backend]))
            figures[f"{key}.p99_us"] = float(np.percentile(total[backend], 99))
            figures[f"{key}.backend_median_us"] = float(np.median(inner[backend]))
            figures[f"{key}.max_dev_N"] = deviation[backend]
            figures[f"{key}.nonoptimal"] = float(nonoptimal[backend])
    return figures


def table(figures: dict[str, float]) -> str:
    """Markdown table of `qp_figures`."""
    lines = [
        "| case | backend | median µs | p99 µs | backend median µs | max dev N | nonoptimal |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for case in _cases():
        for backend in BACKENDS:
            key = f"{case}.{backend}"
            lines.append(
                f"| {case} | {backend} | {figures[key + '.median_us']:.1f} | {figures[key + '.p99_us']:.1f} "
                f"| {figures[key + '.backend_median_us']:.1f} | {figures[key + '.max_dev_N']:.2g} "
                f"| {figures[key + '.nonoptimal']:.0f} |"
            )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=3000)
    parser.add_argument("--json", help="write the figures to this JSON file")
    args = parser.parse_args()
    figures = qp_figures(args.reps)
    print(table(figures))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(figures, f, indent=2)


if __name__ == "__main__":
    main()
