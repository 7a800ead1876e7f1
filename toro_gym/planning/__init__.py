"""Walking reference generation (paper Section II): footsteps, DCM/VRP CoM reference, swing feet.

Pure numpy: nothing here imports gym or MuJoCo.

    cfg = GaitConfig(step_length=0.15, n_steps=6, t_ss=0.7, t_ds=0.3)
    ref = WalkingReference.from_gait(cfg, FootPose(0, 0.1), FootPose(0, -0.1), com_init=[0, 0, 0.9])
    out = ReferenceSample()
    ref.sample(t, out)            # every control tick
    ref.replan(t, t_ss=0.9)       # new timing for the phases that start after t
"""

from toro_gym.planning.dcm import DcmTrajectory, anchored_solution, backward_dcm, forward_com, hat_gain
from toro_gym.planning.footsteps import (
    DS,
    SS,
    ContactSchedule,
    FootPose,
    Footstep,
    FootstepPlan,
    GaitConfig,
    Phase,
    TransitionWindow,
)
from toro_gym.planning.reference import ReferenceSample, WalkingReference
from toro_gym.planning.swing import SwingTrajectory, quintic_coefficients, rpy_matrix, rpy_to_world_rates

__all__ = [
    "DS",
    "SS",
    "ContactSchedule",
    "DcmTrajectory",
    "FootPose",
    "Footstep",
    "FootstepPlan",
    "GaitConfig",
    "Phase",
    "ReferenceSample",
    "SwingTrajectory",
    "TransitionWindow",
    "WalkingReference",
    "anchored_solution",
    "backward_dcm",
    "forward_com",
    "hat_gain",
    "quintic_coefficients",
    "rpy_matrix",
    "rpy_to_world_rates",
]
