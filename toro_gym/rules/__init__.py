"""Feedback rules found by hand, on top of the paper's controller: each is a function of the loop's
:class:`~toro_gym.command.LoopState` that returns a :class:`~toro_gym.command.Command`, so they
compose (each takes the command so far and returns it amended) and a gain of 0 returns the command
unchanged (the unmodified controller).

    cmd = Command()
    cmd = dcm_stepping(loop.state, cmd, gain=1.0, step_range=np.array([0.2, 0.06]))
    cmd = arm_reflex(loop.state, cmd, gain=0.8)
    loop.command(cmd)

Pure: they import no gym and read no simulator state.
"""

from toro_gym.rules.arm_reflex import ARM_REFLEX_JOINTS, ArmReflexConfig, arm_reflex, arm_reflex_references
from toro_gym.rules.dcm_stepping import dcm_stepping

__all__ = ["ARM_REFLEX_JOINTS", "ArmReflexConfig", "arm_reflex", "arm_reflex_references", "dcm_stepping"]
