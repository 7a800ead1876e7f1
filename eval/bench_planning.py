"""Planner benchmark figures (not a timed test): ``python -m eval.bench_planning`` prints them.

``planning_figures()`` gives the medians over many calls (``time.perf_counter_ns``) of building a
20-step reference (plan, DCM/CoM closed form, swing and contact timelines), one
``sample(t, out)`` into a preallocated sample, and one ``replan``. Targets: sample <= 20 us,
replan <= 500 us. ``replan_continuity()`` measures the jumps of the reference at the replanning
instant over random replans, and the transient VRP deviation the replanning waypoint causes.
"""

from __future__ import annotations

import json
import math
import time

import numpy as np

from toro_gym.planning import FootPose, GaitConfig, ReferenceSample, WalkingReference, backward_dcm

LEFT0, RIGHT0 = FootPose(0.0, 0.1), FootPose(0.0, -0.1)
COM0 = (0.0, 0.0, 0.9)


def _reference(cfg: GaitConfig) -> WalkingReference:
    return WalkingReference.from_gait(cfg, LEFT0, RIGHT0, COM0)


def planning_figures(
    n_plan: int = 100, n_sample: int = 20000, n_replan: int = 200, seed: int = 0
) -> dict[str, float]:
    """Medians in microseconds: ``plan_20_steps_us``, ``sample_us``, ``replan_us`` (timing),
    ``replan_offset_us`` (timing and a foothold offset of up to 5 cm, as a policy's action sets),
    ``replan_retime_us`` (timing with ``retime_current`` in single support: the swing in the air
    re-timed too), ``sample_retimed_swing_us`` (a sample inside a re-timed swing) and
    ``capture_foothold_us`` (``capture_foothold`` for a cut 0.25 s ahead, anchored 3 cm off the DCM: two
    trial cuts on copies)."""
    cfg = GaitConfig(n_steps=20)
    _reference(cfg)  # warm-up (imports, caches)
    plan = []
    for _ in range(n_plan):
        t0 = time.perf_counter_ns()
        _reference(cfg)
        plan.append(time.perf_counter_ns() - t0)

    ref = _reference(cfg)
    out = ReferenceSample()
    rng = np.random.default_rng(seed)
    times = rng.uniform(0.0, ref.duration, n_sample).tolist()
    sample = []
    for t in times:
        t0 = time.perf_counter_ns()
        ref.sample(t, out)
        sample.append(time.perf_counter_ns() - t0)

    replan: dict[bool, list[int]] = {False: [], True: []}
    for with_offset in (False, True):
        for r in [_reference(cfg) for _ in range(n_replan)]:
            t_now = float(rng.uniform(0.1, r.schedule.starts[-1] - 0.05))
            t_ss, t_ds = float(rng.uniform(0.5, 1.0)), float(rng.uniform(0.15, 0.5))
            offset = rng.uniform(-0.05, 0.05, 2) if with_offset else None
            t0 = time.perf_counter_ns()
            r.replan(t_now, t_ss, t_ds, offset)
            replan[with_offset].append(time.perf_counter_ns() - t0)
    retime, retimed_sample = [], []
    for r in [_reference(cfg) for _ in range(n_replan)]:
        lo, td, _ = r.single_support_intervals()[int(rng.integers(0, cfg.n_steps))]
        t_now = float(rng.uniform(lo, td - 0.2))
        t0 = time.perf_counter_ns()
        r.replan(t_now, float(rng.uniform(0.4, 0.6)), retime_current=True)
        retime.append(time.perf_counter_ns() - t0)
        t_end = r.schedule.ends[r.schedule.phase_index(t_now)]
        for t in np.linspace(t_now, t_end, 20, endpoint=False).tolist():
            t0 = time.perf_counter_ns()
            r.sample(t, out)
            retimed_sample.append(time.perf_counter_ns() - t0)
    capture = []
    for r in [_reference(cfg) for _ in range(max(1, n_replan // 4))]:
        lo, td, k = r.single_support_intervals()[int(rng.integers(0, cfg.n_steps))]
        t_now = float(rng.uniform(lo, td - 0.3))
        s = r.sample(t_now)
        anchor = (s.com_pos, s.dcm + np.array([0.0, 0.03, 0.0]))
        t0 = time.perf_counter_ns()
        r.capture_foothold(t_now, t_now + 0.25, anchor, r.footsteps[k].pose.pos[:2])
        capture.append(time.perf_counter_ns() - t0)
    return {
        "plan_20_steps_us": float(np.median(plan)) * 1e-3,
        "sample_us": float(np.median(sample)) * 1e-3,
        "replan_us": float(np.median(replan[False])) * 1e-3,
        "replan_offset_us": float(np.median(replan[True])) * 1e-3,
        "replan_retime_us": float(np.median(retime)) * 1e-3,
        "sample_retimed_swing_us": float(np.median(retimed_sample)) * 1e-3,
        "capture_foothold_us": float(np.median(capture)) * 1e-3,
    }


def replan_continuity(
    n: int = 200, seed: int = 0, d_ss: float = 0.1, d_ds: float = 0.05, d_step: float = 0.0
) -> dict[str, float]:
    """Continuity and VRP transient over ``n`` random replans of the paper's flat gait.

    Gait: 8 steps of 0.15 m, t_ss/t_ds 0.7/0.3 s. Each replan happens at a random ``t_now``
    before the final double support and sets ``t_ss = 0.7 + U(-d_ss, d_ss)``,
    ``t_ds = 0.3 + U(-d_ds, d_ds)`` and, with ``d_step > 0``, a foothold offset
    ``U(-d_step, d_step)`` forward and sideways (a swing in the air is retargeted; the nominal VRP
    below is then that of the moved footholds). ``jump_*`` is the worst
    ``|after.sample(t_now) - before.sample(t_now)|`` (max over axes and feet). For the replans
    made while walking (``t_now >= t_init``), ``vrp_dev_*_m`` are the median / 95th percentile /
    max over replans of the largest horizontal distance between the replanned VRP and the
    nominal VRP of the new timing (the transient of the replanning waypoint, which ends at
    ``t_now + 2 tau_r``), and ``dcm_mismatch_max_m`` the largest difference at ``t_now`` between
    the current DCM and the DCM of the new timing's nominal VRP (what that waypoint absorbs).
    """
    rng = np.random.default_rng(seed)
    names = (
        "com_pos",
        "com_vel",
        "com_acc",
        "dcm",
        "vrp",
        "foot_pos",
        "foot_vel",
        "foot_acc",
        "contact_weight",
    )
    worst = dict.fromkeys(names, 0.0)
    devs = []
    mismatch = 0.0
    cfg = GaitConfig(n_steps=8, step_length=0.15, t_ss=0.7, t_ds=0.3)
    for _ in range(n):
        ref = _reference(cfg)
        t_now = float(rng.uniform(0.05, ref.schedule.starts[-1] - 0.01))
        before = ref.sample(t_now).copy()
        offset = rng.uniform(-d_step, d_step, 2) if d_step > 0 else None
        t_ss, t_ds = 0.7 + float(rng.uniform(-d_ss, d_ss)), 0.3 + float(rng.uniform(-d_ds, d_ds))
        ref.replan(t_now, t_ss, t_ds, offset)
        after = ref.sample(t_now)
        for k in names:
            worst[k] = max(worst[k], float(np.abs(getattr(after, k) - getattr(before, k)).max()))
        if t_now < cfg.t_init:
            continue
        nt, nv = ref._nominal_knots()
        kt = np.concatenate([[t_now], nt[nt > t_now + 1e-6]])
        kv = np.stack([np.interp(kt, nt, nv[:, d]) for d in range(3)], axis=1)
        mismatch = max(mismatch, float(np.linalg.norm(backward_dcm(kt, kv, ref.b)[0, :2] - before.dcm[:2])))
        dev = 0.0
        for t in np.linspace(t_now, t_now + 2.0 * ref.replan_blend, 40):
            nominal = np.array([np.interp(t, nt, nv[:, d]) for d in range(2)])
            dev = max(dev, float(np.linalg.norm(ref.sample(t).vrp[:2] - nominal)))
        devs.append(dev)
    out = {f"jump_{k}": v for k, v in worst.items()}
    devs = devs or [math.nan]
    out["vrp_dev_median_m"] = float(np.median(devs))
    out["vrp_dev_p95_m"] = float(np.percentile(devs, 95))
    out["vrp_dev_max_m"] = float(np.max(devs))
    out["dcm_mismatch_max_m"] = mismatch
    return out


def main() -> int:
    figures = {
        "timing": planning_figures(),
        "replan_small (t_ss +-0.1 s, t_ds +-0.05 s)": replan_continuity(d_ss=0.1, d_ds=0.05),
        "replan_large (t_ss +-0.5 s, t_ds +-0.2 s)": replan_continuity(d_ss=0.5, d_ds=0.2),
        "replan_step (t_ss +-0.1 s, t_ds +-0.05 s, footholds +-5 cm)": replan_continuity(d_step=0.05),
    }
    print(json.dumps(figures, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
