"""DCM stepping: the footholds follow the DCM's drift, so the VRP over them catches it.

Not in the paper; the foot-placement feedback of capture-point and DCM walking controllers. The
foothold offset of the steps that have not landed becomes::

    clip(offset + K (xi - xi_ref)_xy, -step_range, step_range)

with ``xi = x_c + b xdot_c`` the loop's DCM estimate (eq. (1)) and ``xi_ref`` the planner's. K = 0
leaves the command unchanged; a negative K steps against the drift. The error is taken in the world
frame, which is every step's heading frame for plans that walk along +x (``default_config`` has no
turn); a turning plan would need the error in each step's heading frame.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from toro_gym.command import Command, LoopState


def dcm_stepping(state: LoopState, cmd: Command, gain: float, step_range: np.ndarray) -> Command:
    """``cmd`` with its foothold offset moved by ``gain`` (K, dimensionless) times the horizontal DCM
    error, clipped to ``step_range`` (forward, left), m."""
    if gain == 0.0:
        return cmd
    xi_err = state.dcm[:2] - state.plan.dcm[:2]
    step = np.clip(np.asarray(cmd.step_offset, dtype=float) + gain * xi_err, -step_range, step_range)
    return replace(cmd, step_offset=(float(step[0]), float(step[1])))
