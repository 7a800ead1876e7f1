"""Knee lift: the plan's CoM raised while a stance knee nears its torque limit.

Not in the paper. On soft ground (the gym mattress, the challenge's foam) the stance sole sinks, the
controller's CoM height task holds the CoM at the gait's height above the *nominal* ground, and the
stance knee bends further and further under it until the WBC's torque (15) reaches the motor's
limit (180 N m); from then on the CoM task is no longer realized and a push or a late step tips the
robot over (docs/experiments.md, *The knee's load*). A straighter knee carries the same weight with
less torque (the torque grows with the knee's flexion, about ``m g l sin(theta / 2)``), so the rule
raises the plan's CoM height (``Command.com_offset``, the VRP's ``Delta z``: the DCM tail is re-solved
and the CoM reference moves there C^2) by::

    dz = gain lift clip((load - load_on) / (1 - load_on), 0, 1),   load = max_knee |tau_knee| / limit

``tau_knee`` the WBC's commanded knee torque of the loop's last tick (the controller's own output) and
``limit`` the actuator's (``LoopState.tau_limit``). The offset is added to the command's and the sum
clipped to ``MAX_COM_OFFSET``; it goes back down when the load does. Gain 0 leaves the command
unchanged; a negative gain lowers the CoM instead.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from toro_gym._validate import check_range
from toro_gym.command import MAX_COM_OFFSET, Command, LoopState

KNEE_JOINTS: tuple[str, str] = ("left_knee", "right_knee")
"""The joints whose load the rule reads, (left, right)."""


@dataclass(frozen=True)
class KneeLiftConfig:
    """The lift at full gain, as ``WalkEnv(knee_lift=True)``'s action ``lift_gain`` = 1 uses it (chosen on
    the tuning seeds 100-131 of docs/experiments.md: 0.05 m saved 2 of 11 falls, 0.1 m 5)."""

    load_on: float = 0.7
    """Knee load (|tau| / limit) at which the lift starts; it is full at 1."""
    lift: float = 0.1
    """CoM height offset at full load and gain 1, m."""

    def __post_init__(self) -> None:
        o = "KneeLiftConfig"
        check_range(o, "load_on", self.load_on, 0.0, 1.0, hi_open=True)
        check_range(o, "lift", self.lift, 0.0, MAX_COM_OFFSET, "m")


def knee_load(state: LoopState) -> np.ndarray:
    """Each knee's commanded torque over its limit, (left, right), in [0, 1] (the WBC clips at 1)."""
    idx = [state.joint_names.index(n) for n in KNEE_JOINTS]
    return np.abs(state.tau[idx]) / state.tau_limit[idx]


def knee_lift(state: LoopState, cmd: Command, gain: float,
              config: KneeLiftConfig = KneeLiftConfig()) -> Command:
    """``cmd`` with its CoM height offset raised by ``gain`` (dimensionless) times the lift of the most
    loaded knee (module docstring), the sum clipped to +-``MAX_COM_OFFSET``."""
    if gain == 0.0:
        return cmd
    load = float(np.max(knee_load(state)))
    ramp = min(1.0, max(0.0, (load - config.load_on) / (1.0 - config.load_on)))
    dz = cmd.com_offset + gain * config.lift * ramp
    return replace(cmd, com_offset=min(MAX_COM_OFFSET, max(-MAX_COM_OFFSET, dz)))
