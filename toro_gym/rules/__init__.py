"""Feedback rules found by hand, on top of the paper's controller: each is a function of the loop's
:class:`~toro_gym.command.LoopState` that returns a :class:`~toro_gym.command.Command`, so they
compose (each takes the command so far and returns it amended) and a gain of 0 returns the command
unchanged (the unmodified controller).

    cmd = Command()
    cmd = dcm_stepping(loop.state, cmd, gain=1.0, step_range=np.array([0.2, 0.06]))
    cmd = arm_reflex(loop.state, cmd, gain=0.8)
    cmd = knee_lift(loop.state, cmd, gain=1.0)
    loop.command(cmd)

Pure: they import no gym and read no simulator state.
"""

from toro_gym.rules.arm_reflex import ARM_REFLEX_JOINTS, ArmReflexConfig, arm_reflex, arm_reflex_references
from toro_gym.rules.dcm_stepping import dcm_stepping
from toro_gym.rules.knee_lift import KNEE_JOINTS, KneeLiftConfig, knee_lift, knee_load

__all__ = ["ARM_REFLEX_JOINTS", "KNEE_JOINTS", "ArmReflexConfig", "KneeLiftConfig", "arm_reflex",
           "arm_reflex_references", "dcm_stepping", "knee_lift", "knee_load"]
