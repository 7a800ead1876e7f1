"""The reward terms of ``WalkEnv``, one function each (MuJoCo Playground style).

Each is a rate per simulated second integrated over the env step (``CONTROL_DT`` per tick), so the
return does not depend on ``policy_dt`` (the fall penalty is one lump at the fall), and is returned
unweighted: ``WalkEnv`` multiplies it by
its ``w_<name>`` (a cost enters with a minus sign). The formulas are the env's spec (the ``Rewards``
section of the ``WalkEnv`` docstring).
"""

from __future__ import annotations

import numpy as np

from toro_gym.constants import CONTROL_DT, GRAVITY, TOTAL_MASS

DCM_SCALE = 0.01
"""m: 1 cm of DCM error costs ``w_dcm`` per second."""
JUMP_SCALE = 10.0
"""N m: a 10 N m torque step every tick costs ``w_torque_jump`` per second."""
POWER_SCALE = TOTAL_MASS * GRAVITY * 1.0
"""W: m g times 1 m/s."""
KNEE_LOAD_FREE = 0.8
"""A knee's torque over its limit below which ``knee_load`` costs nothing."""


def alive(seconds: float) -> float:
    """The simulated seconds of the step."""
    return seconds


def progress(dx: float, walking_s: float, v_nom: float) -> float:
    """Forward CoM displacement ``dx`` (m), capped at the nominal speed times the step's seconds of
    nominal walking ``walking_s``, in units of ``v_nom`` (m/s): faster earns nothing."""
    return min(dx, v_nom * walking_s) / v_nom if v_nom > 0 else 0.0


def dcm(dcm_xy: np.ndarray, dcm_ref_xy: np.ndarray) -> float:
    """``sum_ticks |xi_xy - xi_ref_xy| dt / DCM_SCALE`` over the (n, 2) per-tick DCM and reference."""
    e = dcm_xy - dcm_ref_xy
    return float(np.sqrt((e * e).sum(axis=1)).sum()) * CONTROL_DT / DCM_SCALE


def torque_jump(tau: np.ndarray) -> tuple[float, float]:
    """``sum_ticks max_j |tau_j(t) - tau_j(t - dt)| dt / JUMP_SCALE`` over (n + 1, nj) torques (row 0:
    the previous step's last tick), and the largest jump, N m."""
    jumps = np.abs(np.diff(tau, axis=0)).max(axis=1)
    return float(jumps.sum()) * CONTROL_DT / JUMP_SCALE, float(jumps.max())


def energy(tau: np.ndarray, qdot: np.ndarray) -> float:
    """``sum_ticks sum_j |tau_j qdot_j| dt / POWER_SCALE`` (mechanical power) over (n, nj) arrays."""
    return float(np.abs(tau * qdot).sum()) * CONTROL_DT / POWER_SCALE


def knee_load(load: np.ndarray) -> float:
    """``sum_ticks max(0, max_knee load - KNEE_LOAD_FREE) / (1 - KNEE_LOAD_FREE) dt`` over the (n, 2)
    knees' |tau| / limit per tick: a knee held at its limit costs 1 per second (on soft ground the falls
    start with a stance knee saturated, docs/experiments.md)."""
    excess = np.maximum(load.max(axis=1) - KNEE_LOAD_FREE, 0.0)
    return float(excess.sum()) * CONTROL_DT / (1.0 - KNEE_LOAD_FREE)


def fall(fell: bool) -> float:
    """1 at the step the episode ends in a fall, else 0: a lump, not a rate."""
    return 1.0 if fell else 0.0
