"""``toro_gym/Walk-v0``: residual step timing, MPC weights and footholds on the model-based controller.

The env wraps :class:`toro_gym.sim.ClosedLoop` (the paper's DCM planner, momentum MPC and
passivity-based whole-body controller at 1 kHz, MuJoCo). One env step runs ``k = policy_dt /
CONTROL_DT`` control ticks; its action sets residuals on the timing of upcoming steps,
multipliers on the MPC weight groups and an offset of the upcoming footholds. The spec (spaces,
reward, termination, arguments) is the docstring of :class:`WalkEnv`; the README section is
``docs/env.md``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Mapping
from types import MappingProxyType

import gymnasium as gym
import mujoco
import numpy as np
from threadpoolctl import threadpool_limits

from toro_gym import WALK_EPISODE_SECONDS, WALK_POLICY_DT
from toro_gym._validate import check_choice, check_range
from toro_gym.command import MAX_COM_OFFSET, Command, offset_posture
from toro_gym.constants import CONTROL_DT, FOOT_WIDTH, GRAVITY, LEFT, RIGHT, TORQUE_JOINTS, TOTAL_MASS
from toro_gym.control.mpc import WEIGHT_GROUPS
from toro_gym.envs import rewards
from toro_gym.envs.randomize import (
    ChallengeConfig,
    PushTaskConfig,
    apply_model_mismatch,
    episode_config,
    push_task_pushes,
)
from toro_gym.metrics import Recorder, rollout_metrics
from toro_gym.planning.footsteps import check_timing
from toro_gym.rules import (
    KNEE_JOINTS,
    ArmReflexConfig,
    KneeLiftConfig,
    arm_reflex,
    dcm_stepping,
    knee_lift,
    knee_load,
)
from toro_gym.scenarios import default_config
from toro_gym.sim import BASE_ESTIMATORS, ClosedLoop, Push, SimConfig
from toro_gym.terrain import TERRAINS

ACTION_NAMES: tuple[str, ...] = ("t_ss", "t_ds", *(f"w_{g}" for g in WEIGHT_GROUPS), "step_x", "step_y")
"""Action components, in order: the two timing residuals, one log-multiplier per MPC weight group,
then the (forward, left) offset of the upcoming footholds."""
UPPER_BODY_ACTIONS: dict[str, str] = {
    "arm_pitch_left": "left_shoulder_pitch", "arm_pitch_right": "right_shoulder_pitch",
    "arm_roll_left": "left_shoulder_roll", "arm_roll_right": "right_shoulder_roll",
}
"""The ``upper_body`` action components and the posture joint whose reference each moves."""
OPTIONAL_ACTIONS: dict[str, tuple[str, ...]] = {
    "arm_reflex": ("arm",), "dcm_stepping": ("step_gain",), "upper_body": tuple(UPPER_BODY_ACTIONS),
    "land_timing": ("t_land",), "com_height_offset": ("com_dz",), "knee_lift": ("lift_gain",),
}
"""The env flags that add action components, and their names, in the order they follow ``ACTION_NAMES``."""


def action_names(arm_reflex: bool = False, dcm_stepping: bool = False, upper_body: bool = False,
                 land_timing: bool = False, com_height_offset: bool = False,
                 knee_lift: bool = False) -> tuple[str, ...]:
    """``WalkEnv``'s action components: ``ACTION_NAMES``, then ``arm`` with ``arm_reflex``, ``step_gain``
    with ``dcm_stepping``, the ``UPPER_BODY_ACTIONS`` with ``upper_body``, ``t_land`` with
    ``land_timing``, ``com_dz`` with ``com_height_offset``, ``lift_gain`` with ``knee_lift``."""
    flags = {"arm_reflex": arm_reflex, "dcm_stepping": dcm_stepping, "upper_body": upper_body,
             "land_timing": land_timing, "com_height_offset": com_height_offset, "knee_lift": knee_lift}
    extra = (name for flag, names in OPTIONAL_ACTIONS.items() if flags[flag] for name in names)
    return (*ACTION_NAMES, *extra)


def env_action_names(env_kwargs: Mapping[str, object]) -> tuple[str, ...]:
    """The action components of ``WalkEnv(**env_kwargs)``, from its flags alone (no env built)."""
    return action_names(**{flag: bool(env_kwargs.get(flag, False)) for flag in OPTIONAL_ACTIONS})


OBS_FIELDS: tuple[tuple[str, int], ...] = (
    ("gravity_torso", 3), ("angvel_torso", 3), ("com_err", 3), ("dcm_err", 3), ("com_vel", 3), ("angmom", 3),
    ("wrench_left", 6), ("wrench_right", 6), ("contact", 2), ("contact_weight", 2), ("phase", 1),
    ("single_support", 1), ("plan_progress", 1), ("timing", 2), ("weights", 5), ("step_offset", 2),
    ("prev_action", len(ACTION_NAMES)),
)
"""Observation blocks (name, size), in order; the meaning of each is in the WalkEnv docstring."""

KNEE_LOAD_FIELD: tuple[str, int] = ("knee_load", 2)
"""The observation block ``knee_load_obs=True`` appends after ``OBS_FIELDS``: the knees' commanded
torque over their limit, (left, right)."""
_KNEE_COLS = np.array([TORQUE_JOINTS.index(n) for n in KNEE_JOINTS])
"""The columns of ``KNEE_JOINTS`` (the knee lift's; ``knee_load``'s, the observation block and the
reward term) in ``TORQUE_JOINTS`` order (the env's torque buffer, ``ClosedLoop.torque_idx``)."""

OBS_SIZE = sum(n for _, n in OBS_FIELDS)
OBS_CLIP = 100.0
"""Every observation component is clipped to [-OBS_CLIP, OBS_CLIP] (and NaN replaced by 0)."""

REWARD_TERMS: tuple[str, ...] = ("alive", "progress", "dcm", "torque_jump", "energy", "knee_load", "fall")
"""Named reward terms; ``info["reward_<name>"]`` holds each, and they sum to the reward."""

_G_WRENCH_F = 1.0 / (TOTAL_MASS * GRAVITY)
_G_WRENCH_T = _G_WRENCH_F / 0.1
_MJ_INSTABILITY = tuple(
    getattr(mujoco.mjtWarning, w) for w in ("mjWARN_BADQACC", "mjWARN_BADQPOS", "mjWARN_BADQVEL")
)


CAMERA_DEFAULT = MappingProxyType({"distance": 3.2, "elevation": -20.0, "azimuth": 120.0})
"""The rgb_array camera (read-only): m from the pelvis, elevation deg (negative looks down), azimuth deg
about z."""
_CAMERA_RANGES = {"distance": (0.0, 100.0, "m"), "elevation": (-90.0, 90.0, "deg"),
                  "azimuth": (-360.0, 360.0, "deg")}


def camera_config(overrides: Mapping[str, float] | None) -> dict[str, float]:
    """``CAMERA_DEFAULT`` with ``overrides`` (``WalkEnv``'s ``default_camera_config``), each checked."""
    o = "WalkEnv.default_camera_config"
    if overrides is not None and not isinstance(overrides, Mapping):
        raise ValueError(f"{o} = {overrides!r}: must be None or a dict with keys in {list(_CAMERA_RANGES)}")
    cam = dict(CAMERA_DEFAULT)
    for name, value in (overrides or {}).items():
        if name not in _CAMERA_RANGES:
            raise ValueError(f"{o}: unknown key {name!r}; valid: {list(_CAMERA_RANGES)}")
        lo, hi, unit = _CAMERA_RANGES[name]
        check_range(o, name, value, lo, hi, unit, lo_open=name == "distance")
        cam[name] = float(value)
    return cam


class WalkEnv(gym.Env):
    """TORO-like humanoid walking with the paper's controller; the policy adds residuals.

    ## Description
    A 76.4 kg, 1.74 m humanoid walks the terrain's default experiment
    (``toro_gym.scenarios.default_config(terrain, episode_seconds)``: footsteps filling the episode,
    the paper's timing per terrain) under the model-based controller: DCM/VRP planner, momentum
    MPC, passivity-based whole-body control with a contact-wrench QP, 1 kHz, in MuJoCo. Each env
    step runs ``policy_dt / 0.001`` control ticks. The action changes the timing of the steps that
    have not started yet and where they land (the reference is replanned C^2-continuously), and
    scales the MPC's weight groups. **A zero action is the unmodified controller**: a zero-action
    episode after ``reset(seed=N)`` reproduces ``python -m eval.rollout --terrain T --policy
    baseline --seconds S --seed N`` metric for metric (``record=True`` and :meth:`rollout_metrics`).

    ## Action space
    ``Box(-1, 1, (9,), float32)`` (one more with each of ``arm_reflex``, ``dcm_stepping``, ``land_timing``,
    ``com_height_offset`` and ``knee_lift``, four more with ``upper_body``); names in ``action_names``.
    Out-of-range components are clipped (counted in ``info["action_clipped"]``); a non-finite or
    misshapen action raises ``ValueError``. ``action_ranges`` holds each component's range, the
    argument in its row below (r, D, step_range_x, ...), in the order of ``action_names``; a component
    whose range is 0 has no effect (its value still shows in ``prev_action``).

    | index | name     | effect (a = the action component)                                  | unit |
    |-------|----------|--------------------------------------------------------------------|------|
    | 0     | t_ss     | single-support time of upcoming steps t_nom (1 + r a), r = timing_range | s |
    | 1     | t_ds     | double-support time between upcoming steps, same form             | s    |
    | 2     | w_cop    | MPC CoP weight multiplier 10^(D a), D = weight_decades            | -    |
    | 3     | w_com    | MPC CoM-position weight multiplier, same form                     | -    |
    | 4     | w_linmom | MPC linear-momentum weight multiplier                             | -    |
    | 5     | w_angmom | MPC angular-momentum weight multiplier                            | -    |
    | 6     | w_effort | MPC effort (wrench deviation) weight multiplier                   | -    |
    | 7     | step_x   | forward offset of the upcoming footholds, step_range_x a          | m    |
    | 8     | step_y   | leftward offset of the upcoming footholds, step_range_y a         | m    |
    | 9     | arm      | with ``arm_reflex=True`` only: the arm reflex's gain g = arm_range a | - |
    | 9 or 10 | step_gain | with ``dcm_stepping=True`` only (after ``arm``): the DCM stepping  | -    |
    |       |          | gain K = dcm_step_range a                                          |      |
    | last 4 | arm_pitch_left, | with ``upper_body=True`` only: offsets upper_body_range a of   | rad  |
    |       | arm_pitch_right, | the shoulders' posture references (pitch, then roll)          |      |
    |       | arm_roll_left,   |                                                                |      |
    |       | arm_roll_right   |                                                                |      |
    | after | t_land   | with ``land_timing=True`` only: single-support time of the step in    | s    |
    |       |          | progress t_nom (1 + land_range a); a = 0: its touchdown is kept       |      |
    | after | com_dz   | with ``com_height_offset=True`` only: the plan's CoM height from now  | m    |
    |       |          | on, com_height_range a above the gait's                              |      |
    | last  | lift_gain | with ``knee_lift=True`` only: the knee lift's gain                   | -    |
    |       |          | g = knee_lift_range a                                                |      |

    ``arm`` (the rule ``toro_gym.rules.arm_reflex``, not in the paper): the shoulders are torqued against the
    torso's tilt, ``A = g (K_p theta + K_d omega_xy)`` beyond a dead zone (``ArmReflexConfig``), so the
    reaction turns the torso back; the arms' spring about their standing pose goes from the posture
    task's ``k_pose`` at g = 0 (the unmodified controller) to ``ArmReflexConfig.stiffness`` at |g| = 1,
    so the torque lasts (for |g| > 1 it is clamped at 0). Set every env step from the loop's torso
    orientation and rate (``LoopState``: the kinematics at the measured state); a negative gain is the
    opposite reflex.

    ``upper_body`` (``UPPER_BODY_ACTIONS``): each component moves its shoulder joint's posture
    reference by ``upper_body_range a`` rad from the reference in force (the arm reflex's where it acts,
    else the standing pose), within the joint's range (``toro_gym.command.offset_posture``): the
    posture spring (``k_pose`` 100 N m/rad) then torques the arm, and its reaction turns the body, the
    angular momentum the arm reflex uses, here set by the policy.

    ``t_land`` (``land_timing``): the landing time of the step in progress, the swing in the air re-timed
    along its path to land at lift-off + ``t_nom (1 + land_range a)`` but no sooner than 0.15 s from
    now (``Command.t_ss_current``; a swing within 0.15 s of its touchdown keeps it), and so each
    following step while ``a`` is held; the later phases keep ``t_ss``. At ``a = 0`` the step in
    progress keeps its touchdown (the unmodified controller). ``t_nom`` is the gait's single-support
    time, not the step's planned one.

    ``com_dz`` (``com_height_offset``): the plan's CoM height (the VRP's ``Delta z`` above the feet)
    ``com_height_range a`` m above the gait's, rounded to 1 mm (``Command.com_offset``): the DCM tail is
    re-solved from the current state, so the CoM reference moves there C^2 within a few tenths of a
    second. It acts on the stance knees' load: a CoM that sinks on soft ground bends them until they
    saturate (docs/experiments.md). At ``a = 0`` the reference is never replanned for it.

    ``lift_gain`` (the rule ``toro_gym.rules.knee_lift``, not in the paper): the plan's CoM height is
    raised by ``g lift clip((load - load_on) / (1 - load_on), 0, 1)`` (``KneeLiftConfig``: 0.1 m, 0.7),
    ``load`` the most loaded knee's commanded torque over its limit at the start of the env step,
    added to ``com_dz``'s offset (the sum within +-0.1 m): a knee that the sinking CoM bends towards
    its limit is straightened, and the CoM goes back down when the load does. g = 0 is the
    unmodified controller.

    ``step_gain`` (the rule ``toro_gym.rules.dcm_stepping``, not in the paper; the foot-placement
    feedback of capture-point and DCM walking controllers): the foothold offset becomes
    ``clip(step_range a_step + K (xi - xi_ref)_xy, -step_range, step_range)`` (xi the DCM estimate,
    at the start of the env step), so the feet land
    where the DCM has drifted and the VRP over them catches it. It is the ``dcm_foothold_k1_wide``
    rule of ``studies.fall_factors`` at K = 1 (with its step ranges 0.2 / 0.06 m); K = 0 (a = 0) is the
    unmodified controller; a negative K steps against the drift.

    Times are rounded to 1 ms and apply to every phase that starts after the current time (the
    current phase keeps its timing). With ``retime_swing=True`` the single-support time also applies
    to the single support in progress: its swing is re-timed from its current state to land at
    lift-off + t_ss, but no sooner than 0.15 s from now (a step cut short lands then; a swing within
    0.15 s of its touchdown keeps it), along its planned path: an early (or late) touchdown. Every
    change of the rounded t_ss re-times it again, so letting go of a cut slows the swing back. Off by
    default: every rule tried with it fell more often than without it (docs/experiments.md). The
    foothold offset (rounded to 1 mm, in each step's heading frame, from the nominal footstep) applies
    to every step that has not landed, with the VRP over it (``WalkingReference.replan``; a swing in
    the air is retargeted while its horizontal motion has 0.15 s left); a landed step keeps its
    foothold, so holding an offset shifts the rest of the path. ``replan`` is called only when the
    rounded timing or offset changes.
    Weights apply from the next MPC solve (every 20 ms; with the default ``policy_dt = 0.02`` every
    action lands on a solve).

    ## Observation space
    ``Box(-100, 100, (55,), float32)`` (one more per optional action component, in ``prev_action``; two
    more with ``knee_load_obs``), always
    finite: proprioceptive and controller-internal quantities only, no terrain knowledge. Component
    names in ``observation_names``.

    | index | name           | size | meaning, frame, scaling                                        |
    |-------|----------------|------|----------------------------------------------------------------|
    | 0     | gravity_torso  | 3    | gravity direction in the torso IMU frame, unit vector          |
    | 3     | angvel_torso   | 3    | torso gyro, rad/s                                              |
    | 6     | com_err        | 3    | CoM estimate minus the planner's CoM reference, world, 10 m^-1 |
    | 9     | dcm_err        | 3    | DCM estimate minus its reference, world, 10 m^-1               |
    | 12    | com_vel        | 3    | linear momentum / m, world, m/s                                |
    | 15    | angmom         | 3    | angular momentum about the CoM, world, 0.1 (N m s)^-1          |
    | 18    | wrench_left    | 6    | left sole F/T wrench, world: force / (m g), torque / (0.1 m g) |
    | 24    | wrench_right   | 6    | right sole F/T wrench, same                                    |
    | 30    | contact        | 2    | measured contact (F/T normal force > 0.05 m g): 0 or 1         |
    | 32    | contact_weight | 2    | planned contact weight of the wrench transitions (25), [0, 1]  |
    | 34    | phase          | 1    | elapsed fraction of the current gait phase, [0, 1]             |
    | 35    | single_support | 1    | 1 in single support, 0 in double support                       |
    | 36    | plan_progress  | 1    | time / duration of the walking plan, [0, 1]                    |
    | 37    | timing         | 2    | commanded (t_ss, t_ds) as (t / t_nom - 1) / timing_range       |
    | 39    | weights        | 5    | log10(MPC weight multipliers) / weight_decades                 |
    | 44    | step_offset    | 2    | commanded foothold offset / (step_range_x, step_range_y)       |
    | 46    | prev_action    | 9    | the previous (clipped) action (one per action component)      |
    | last  | knee_load      | 2    | with ``knee_load_obs=True`` only: abs(tau_knee) / its limit, the |
    |       |                |      | whole-body controller's last command, (left, right), [0, 1]    |

    Feet blocks are (left, right); m = 76.4 kg, g = 9.81 m/s^2. Every entry comes from the sensors
    and the estimators, none from the simulator's state: ``gravity_torso``, CoM, DCM and momentum
    from the base estimate (``base_estimator``: the invariant EKF on the IMU, the encoders and the F/T
    contacts by default) and the encoders; ``angvel_torso`` is the torso IMU's gyro through its
    sensor model (noise and bias; plus ``base_noise_angvel`` under the ideal estimator); the wrench
    is ``ClosedLoop.ft_wrench`` (ground reaction at the sole centre, rotated with the estimate);
    ``knee_load`` is the controller's own output (a stance knee at 1 is saturated: on soft ground the
    falls start there, docs/experiments.md).

    ## Rewards
    Rates per simulated second times the step's simulated time ``T``, so the return does not depend
    on ``policy_dt``; each term is in ``info["reward_<name>"]`` and they sum to the reward:

    - ``alive = w_alive T``;
    - ``progress = w_progress min(dx, v_cmd T) / v_nom``: forward CoM displacement ``dx`` (ground
      truth) capped at the commanded speed ``v_cmd`` = the nominal speed ``v_nom = step_length /
      (t_ss + t_ds)`` while the nominal plan walks, 0 before and after: faster earns nothing;
    - ``dcm = -w_dcm sum_ticks |xi_xy - xi_ref_xy| dt / 0.01 m``: 1 cm of DCM error costs ``w_dcm``/s;
    - ``torque_jump = -w_torque_jump sum_ticks max_j |tau_j(t) - tau_j(t - dt)| dt / 10 N m``;
    - ``energy = -w_energy sum_ticks sum_j |tau_j qdot_j| dt / (m g 1 m/s)``: mechanical power;
    - ``knee_load = -w_knee_load sum_ticks max(0, max_knee |tau_knee| / limit - 0.8) / 0.2 dt``: a knee
      held at its torque limit costs ``w_knee_load``/s (0 by default);
    - ``fall = -w_fall`` at the step that ends in a fall (``"fell"``), 0 otherwise (0 by default;
      ``WalkPush-v0``: 20).

    ## Episode end
    Terminated, with ``info["termination_reason"]``: ``"fell"`` (``ClosedLoop.fell``: the pelvis
    more than 0.35 m below its start height or the torso tilted more than 45 degrees);
    ``"diverged"`` (non-finite accelerations or state, or a MuJoCo BADQACC/BADQPOS/BADQVEL
    warning); ``"error"`` (an exception inside the controller or MuJoCo, its text in
    ``info["error"]``). ``step`` never raises once its action is valid; ``info["fell"]`` is true
    for all three. Truncated: by ``TimeLimit`` (the ids' ``max_episode_steps``: 1000 = 20 s at
    20 ms, 2000 for ``WalkMattress-v0``, whose 40 s reach the mattress) and by the env itself once
    ``episode_seconds`` are simulated (the last step is shortened to end there).

    ## Arguments
    ``gym.make("toro_gym/Walk-v0", terrain="flat", ...)``; an invalid value raises ``ValueError``
    naming the argument and its valid range.

    | argument        | default | valid                         | meaning                                  |
    |-----------------|---------|-------------------------------|------------------------------------------|
    | terrain         | "flat"  | flat, rough, gravel, grass, mattress, mixed | the terrain's experiment |
    | episode_seconds | 20.0    | (0, 3600] s                   | simulated time the walking plan fills    |
    | policy_dt       | 0.02    | k 0.001 s, k = 1..1000        | env step (default: the MPC interval)     |
    | timing_range    | 0.3     | [0, r_max]: t_ds (1 - r) >= t_a | relative range of the timing residuals |
    | weight_decades  | 1.0     | [0, 3]                        | decades of the weight multipliers        |
    | step_range_x    | 0.1     | [0, 0.2] m                    | range of the forward foothold offset     |
    | step_range_y    | 0.05    | [0, w - 0.14] m, w: step width | lateral offset range (soles 2 cm apart) |
    | retime_swing    | False   | bool                          | t_ss also re-times the swing in the air  |
    | challenge       | False   | bool, dict, ChallengeConfig   | True in WalkMixed-v0; see ChallengeConfig |
    | w_alive         | 1.0     | [0, 1e3]                      | reward weights, per second               |
    | w_progress      | 1.0     | [0, 1e3]                      |                                          |
    | w_dcm           | 0.2     | [0, 1e3]                      |                                          |
    | w_torque_jump   | 0.5     | [0, 1e3]                      |                                          |
    | w_energy        | 1.0     | [0, 1e3]                      |                                          |
    | w_knee_load     | 0.0     | [0, 1e3]                      |                                          |
    | record          | False   | bool                          | per-tick Recorder for rollout_metrics()  |
    | blas_threads    | 1       | None or 1..256                | OpenBLAS threads of this process         |
    | timing_info     | False   | bool                          | info["controller_us"] measured (else 0)  |
    | render_mode     | None    | None, "rgb_array", "human"    | offscreen frames / passive viewer        |
    | width, height   | 640, 480 | 16..4096 px                  | rgb_array frame size                     |
    | default_camera_config | None | dict, CAMERA_DEFAULT's keys | rgb_array camera (tracks the pelvis) |
    | arm_reflex      | False   | bool                          | adds the action component ``arm``        |
    | arm_range       | 1.0     | [0, 2]                        | the arm reflex's gain g = arm_range a    |
    | dcm_stepping    | False   | bool                          | adds the action component ``step_gain``  |
    | dcm_step_range  | 1.0     | [0, 2]                        | the DCM stepping gain K = dcm_step_range a |
    | base_estimator  | "iekf"  | "iekf", "ideal"               | the base state: the EKF or the truth |
    | upper_body      | False   | bool                          | adds the four shoulder-posture components |
    | upper_body_range | 0.5    | [0, 1.5] rad                  | their offset per unit action             |
    | push_task       | False   | bool, dict, PushTaskConfig    | push-recovery pushes with a curriculum   |
    | w_fall          | 0.0     | [0, 1e3]                      | the fall penalty (a lump)                |
    | land_timing     | False   | bool                          | adds the action component ``t_land``     |
    | land_range      | 0.3     | [0, 0.9]                      | its relative range                       |
    | com_height_offset | False | bool                          | adds the action component ``com_dz``     |
    | com_height_range | 0.05   | [0, 0.1] m                    | its offset per unit action               |
    | knee_load_obs   | False   | bool                          | adds the observation block ``knee_load`` |
    | knee_lift       | False   | bool                          | adds the action component ``lift_gain``  |
    | knee_lift_range | 1.0     | [0, 2]                        | the knee lift's gain g = knee_lift_range a |

    ``push_task`` (``toro_gym.envs.randomize.PushTaskConfig``; ``WalkPush-v0``): every episode gets one
    to ``max_pushes`` 0.1-s pushes at random times (so random gait phases) and directions, the impulse up to
    ``PushTaskConfig.impulse(push_level)``, in place of the challenge's pushes. ``push_level`` is the
    curriculum's level, set between episodes with ``set_push_level`` (``train.ppo`` does it from the
    training episodes' survival rate, ``toro_gym.envs.randomize.curriculum_update``), and reported in
    ``info["push_level"]``. ``reset(options={"pushes": [...]})`` sets an episode's pushes exactly
    (``toro_gym.sim.Push`` or ``(t, F_x, F_y, duration)``), as the push benchmark does.

    ``default_camera_config`` (as in Gymnasium's MuJoCo envs) overrides ``CAMERA_DEFAULT``: ``distance``
    in (0, 100] m, ``elevation`` in [-90, 90] deg, ``azimuth`` in [-360, 360] deg. It sets the
    ``rgb_array`` camera only (``"human"``'s viewer keeps its own).

    ``timing_info`` is off by default so that the info is a function of seed and actions alone
    (gymnasium's ``check_env`` compares infos); ``blas_threads=1`` because the controller's many
    small products only contend for BLAS threads (set through ``threadpoolctl`` when the env is made).

    ## Version history
    - v0: first version.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": round(1.0 / WALK_POLICY_DT)}

    def __init__(
        self,
        terrain: str = "flat",
        episode_seconds: float = WALK_EPISODE_SECONDS,
        policy_dt: float = WALK_POLICY_DT,
        timing_range: float = 0.3,
        weight_decades: float = 1.0,
        step_range_x: float = 0.1,
        step_range_y: float = 0.05,
        retime_swing: bool = False,
        challenge: bool | dict | ChallengeConfig | None = False,
        w_alive: float = 1.0,
        w_progress: float = 1.0,
        w_dcm: float = 0.2,
        w_torque_jump: float = 0.5,
        w_energy: float = 1.0,
        record: bool = False,
        blas_threads: int | None = 1,
        timing_info: bool = False,
        render_mode: str | None = None,
        width: int = 640,
        height: int = 480,
        default_camera_config: Mapping[str, float] | None = None,
        arm_reflex: bool = False,
        arm_range: float = 1.0,
        dcm_stepping: bool = False,
        dcm_step_range: float = 1.0,
        base_estimator: str = "iekf",
        upper_body: bool = False,
        upper_body_range: float = 0.5,
        push_task: bool | dict | PushTaskConfig | None = False,
        w_fall: float = 0.0,
        land_timing: bool = False,
        land_range: float = 0.3,
        com_height_offset: bool = False,
        com_height_range: float = 0.05,
        knee_load_obs: bool = False,
        w_knee_load: float = 0.0,
        knee_lift: bool = False,
        knee_lift_range: float = 1.0,
    ):
        o = "WalkEnv"
        check_choice(o, "terrain", terrain, TERRAINS)
        check_range(o, "episode_seconds", episode_seconds, 0.0, 3600.0, "s", lo_open=True)
        check_range(o, "policy_dt", policy_dt, CONTROL_DT, 1.0, "s")
        k = round(policy_dt / CONTROL_DT)
        if abs(k * CONTROL_DT - policy_dt) > 1e-9:
            raise ValueError(f"{o}.policy_dt = {policy_dt!r}: must be a multiple of 0.001 in [0.001, 1] s")
        check_range(o, "weight_decades", weight_decades, 0.0, 3.0)
        for name, w in (("w_alive", w_alive), ("w_progress", w_progress), ("w_dcm", w_dcm),
                        ("w_torque_jump", w_torque_jump), ("w_energy", w_energy), ("w_fall", w_fall),
                        ("w_knee_load", w_knee_load)):
            check_range(o, name, w, 0.0, 1e3)
        check_choice(o, "record", record, (False, True))
        check_choice(o, "retime_swing", retime_swing, (False, True))
        check_choice(o, "arm_reflex", arm_reflex, (False, True))
        check_range(o, "arm_range", arm_range, 0.0, 2.0)
        check_choice(o, "dcm_stepping", dcm_stepping, (False, True))
        check_range(o, "dcm_step_range", dcm_step_range, 0.0, 2.0)
        check_choice(o, "upper_body", upper_body, (False, True))
        check_range(o, "upper_body_range", upper_body_range, 0.0, 1.5, "rad")
        check_choice(o, "land_timing", land_timing, (False, True))
        check_range(o, "land_range", land_range, 0.0, 0.9)
        check_choice(o, "com_height_offset", com_height_offset, (False, True))
        check_range(o, "com_height_range", com_height_range, 0.0, MAX_COM_OFFSET, "m")
        check_choice(o, "knee_load_obs", knee_load_obs, (False, True))
        check_choice(o, "knee_lift", knee_lift, (False, True))
        check_range(o, "knee_lift_range", knee_lift_range, 0.0, 2.0)
        check_choice(o, "timing_info", timing_info, (False, True))
        check_choice(o, "base_estimator", base_estimator, BASE_ESTIMATORS)
        if blas_threads is not None:
            if not isinstance(blas_threads, (int, np.integer)) or isinstance(blas_threads, bool):
                raise ValueError(f"{o}.blas_threads = {blas_threads!r}: must be None or an int in [1, 256]")
            check_range(o, "blas_threads", int(blas_threads), 1, 256)
        check_choice(o, "render_mode", render_mode, (None, *self.metadata["render_modes"]))
        for name, px in (("width", width), ("height", height)):
            if not isinstance(px, (int, np.integer)) or isinstance(px, bool):
                raise ValueError(f"{o}.{name} = {px!r}: must be an integer in [16, 4096] px")
            check_range(o, name, int(px), 16, 4096, "px")
        self.camera_config = camera_config(default_camera_config)
        self.challenge = ChallengeConfig.resolve(challenge)
        self.push_task = PushTaskConfig.resolve(push_task)
        self.push_level = self.push_task.level if self.push_task is not None else 0.0
        if blas_threads is not None:
            threadpool_limits(int(blas_threads), user_api="blas")
        self.base_config: SimConfig = dataclasses.replace(default_config(terrain, episode_seconds),
                                                          base_estimator=base_estimator)
        gait = self.base_config.gait
        t_min = max(0.02, gait.t_a)
        r_max = min(0.9, 1.0 - t_min / gait.t_ds, 1.0 - 0.1 / gait.t_ss)
        check_range(o, "timing_range", timing_range, 0.0, round(r_max, 6), f"(t_ds (1 - r) >= {t_min} s)")
        check_timing(o, gait.t_ss * (1 - timing_range), gait.t_ds * (1 - timing_range), gait.t_a)
        check_range(o, "step_range_x", step_range_x, 0.0, 0.2, "m")
        y_max = round(gait.step_width - FOOT_WIDTH - 0.02, 6)
        check_range(o, "step_range_y", step_range_y, 0.0, max(0.0, y_max), "m (the soles keep 2 cm apart)")

        self.terrain = terrain
        self.episode_seconds = float(episode_seconds)
        self.policy_dt = k * CONTROL_DT
        self.ticks_per_step = k
        self._episode_ticks = round(self.episode_seconds / CONTROL_DT)
        self.timing_range = float(timing_range)
        self.weight_decades = float(weight_decades)
        self.step_range = np.array([step_range_x, step_range_y], dtype=float)
        self.retime_swing = retime_swing
        self.reward_weights = dict(alive=w_alive, progress=w_progress, dcm=w_dcm, torque_jump=w_torque_jump,
                                   energy=w_energy, knee_load=w_knee_load, fall=w_fall)
        self.record = record
        self.timing_info = timing_info
        self.render_mode = render_mode
        self.width, self.height = int(width), int(height)
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.policy_dt)}
        self.arm_reflex = arm_reflex
        self.arm_range = float(arm_range)
        self.arm_config = ArmReflexConfig()
        self.dcm_stepping = dcm_stepping
        self.dcm_step_range = float(dcm_step_range)
        self.upper_body = upper_body
        self.upper_body_range = float(upper_body_range)
        self.land_timing = land_timing
        self.land_range = float(land_range)
        self.com_height_offset = com_height_offset
        self.com_height_range = float(com_height_range)
        self.knee_lift = knee_lift
        self.knee_lift_range = float(knee_lift_range)
        self.knee_lift_config = KneeLiftConfig()
        self.action_names = action_names(arm_reflex, dcm_stepping, upper_body, land_timing, com_height_offset,
                                         knee_lift)
        names = self.action_names
        ranges = {"t_ss": timing_range, "t_ds": timing_range,
                  **{f"w_{g}": weight_decades for g in WEIGHT_GROUPS}, "step_x": step_range_x,
                  "step_y": step_range_y, "arm": arm_range, "step_gain": dcm_step_range,
                  **{n: upper_body_range for n in UPPER_BODY_ACTIONS}, "t_land": land_range,
                  "com_dz": com_height_range, "lift_gain": knee_lift_range}
        self.action_ranges = tuple(float(ranges[n]) for n in names)
        self._action_idx = {
            "timing": np.array([names.index("t_ss"), names.index("t_ds")]),
            "weights": np.array([names.index(f"w_{g}") for g in WEIGHT_GROUPS]),
            "step": np.array([names.index("step_x"), names.index("step_y")]),
            "upper_body": np.array([names.index(n) for n in UPPER_BODY_ACTIONS if n in names], dtype=int),
            **{name: names.index(name) for name in ("arm", "step_gain", "t_land", "com_dz", "lift_gain")
               if name in names},
        }
        self._upper_joints = tuple(UPPER_BODY_ACTIONS.values())
        self.knee_load_obs = knee_load_obs
        fields = tuple((name, len(self.action_names) if name == "prev_action" else n)
                       for name, n in (*OBS_FIELDS, *((KNEE_LOAD_FIELD,) if knee_load_obs else ())))
        self.observation_names = tuple(
            name if n == 1 else f"{name}[{i}]" for name, n in fields for i in range(n)
        )
        self.action_space = gym.spaces.Box(-1.0, 1.0, (len(self.action_names),), np.float32)
        n_obs = len(self.observation_names)
        self.observation_space = gym.spaces.Box(-OBS_CLIP, OBS_CLIP, (n_obs,), np.float32)
        self.v_nom = abs(gait.step_length) / (gait.t_ss + gait.t_ds)
        self._t_nominal = np.array([gait.t_ss, gait.t_ds])
        # per-step buffers (row 0 of tau holds the previous tick's torque)
        self._tau = np.zeros((k + 1, len(TORQUE_JOINTS)))
        self._qd = np.zeros((k, len(TORQUE_JOINTS)))
        self._dcm_buf = np.zeros((k, 3))
        self._dcm_ref = np.zeros((k, 3))
        self._us = np.zeros(k)
        self._qp_bad = np.zeros(k, dtype=bool)
        self._obs = np.zeros(len(self.observation_names))
        self._obs_slices = {}
        i = 0
        for name, n in fields:
            self._obs_slices[name] = slice(i, i + n)
            i += n
        self.loop: ClosedLoop | None = None
        self.recorder: Recorder | None = None
        self.sim_config: SimConfig | None = None
        self._renderer = None
        self._viewer = None

    # ------------------------------------------------------------------ episode
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """New episode. ``seed`` seeds ``np_random``, and (when given) is also the closed loop's seed,
        so ``reset(seed=N)`` with a zero action reproduces ``eval.rollout --seed N``.
        ``options={"pushes": [Push or (t, F_x, F_y, duration), ...]}`` sets this episode's pushes exactly
        (the push benchmark's), in place of those the challenge and the push task draw."""
        super().reset(seed=seed)
        options = dict(options or {})
        pushes = options.pop("pushes", None)
        if options:
            raise ValueError(f"WalkEnv.reset: unknown option(s) {sorted(options)}; valid: ['pushes']")
        loop_seed = int(seed) if seed is not None else int(self.np_random.integers(0, 2**31 - 1))
        cfg = episode_config(self.base_config, self.challenge, self.np_random, self.episode_seconds)
        if self.push_task is not None:
            cfg = dataclasses.replace(cfg, pushes=push_task_pushes(self.push_task, self.push_level,
                                                                   self.np_random, self.episode_seconds))
        if pushes is not None:
            exact = tuple(p if isinstance(p, Push) else Push(p[0], (p[1], p[2]), p[3]) for p in pushes)
            cfg = dataclasses.replace(cfg, pushes=exact)
        self.sim_config = cfg
        self.loop = loop = ClosedLoop(self.sim_config, loop_seed)
        loop.prepare_ahead = False  # each action sets new MPC weights: a preparation ahead would be void
        self.loop_seed = loop_seed
        apply_model_mismatch(loop.model, loop.data, loop.pelvis_id, self.challenge, self.np_random)
        self._dof_idx = loop.motor_dof
        self._robot_body = loop.pelvis_id
        self._knee_limit = loop.tau_limit[loop.torque_idx[_KNEE_COLS]]
        self._walk_window = loop.state.walk_window
        self._mult = np.ones(len(WEIGHT_GROUPS))
        self._prev_action = np.zeros(len(self.action_names))
        np.take(loop.state.tau, loop.state.torque_idx, out=self._tau[0])
        self._x0 = float(loop.data.subtree_com[self._robot_body][0])
        self._x_prev = self._x0
        self._clipped_total = 0
        self._step_jump = 0.0
        self._wall_s = 0.0
        self.recorder = Recorder(self._episode_ticks, len(TORQUE_JOINTS)) if self.record else None
        self._fall_time = None
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        obs = self._observation()
        info = self._info(reason="", error="", terms=dict.fromkeys(REWARD_TERMS, 0.0), n_ticks=0, clipped=0)
        if self.render_mode == "human":
            self.render()
        return obs, info

    def set_push_level(self, level: float) -> None:
        """The push task's curriculum level for the next episodes, in [0, 1] (``VecEnv.env_method``)."""
        if self.push_task is None:
            raise ValueError("WalkEnv.set_push_level: the env has no push task (push_task=False)")
        check_range("WalkEnv", "push_level", level, 0.0, 1.0)
        self.push_level = float(level)

    # ------------------------------------------------------------------ step
    def step(self, action):
        if self.loop is None:
            raise RuntimeError("WalkEnv.step called before reset")
        a = np.asarray(action, dtype=float)
        if a.shape != self.action_space.shape:
            raise ValueError(f"WalkEnv.step: action has shape {a.shape}, expected {self.action_space.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"WalkEnv.step: action {a.tolist()} must be finite")
        clipped = int(np.count_nonzero(np.abs(a) > 1.0))
        a = np.clip(a, -1.0, 1.0)
        self._clipped_total += clipped
        loop = self.loop
        reason, error = "", ""
        n_ticks = 0
        t_start = loop.t
        try:
            self._apply_action(a)
            wall0 = time.perf_counter()
            n_ticks, reason = self._run_ticks()
            self._wall_s += time.perf_counter() - wall0
        except Exception as err:  # a training run must never see one: end the episode instead
            reason, error = "error", f"{type(err).__name__}: {err}"
        self._prev_action[:] = a
        if not reason and not self._state_finite():
            reason = "diverged"
        terms = self._reward_terms(n_ticks, loop.t - t_start, reason)
        terminated = bool(reason)
        truncated = not terminated and loop.tick_count >= self._episode_ticks
        if terminated and self._fall_time is None:
            self._fall_time = loop.t
        obs = self._observation()
        info = self._info(reason=reason, error=error, terms=terms, n_ticks=n_ticks, clipped=clipped)
        if self.render_mode == "human":
            self.render()
        return obs, float(sum(terms.values())), terminated, truncated, info

    def _apply_action(self, a: np.ndarray) -> None:
        """The action's :class:`~toro_gym.command.Command` (timing and foothold residuals, weight
        multipliers, the CoM height), amended by the knee lift, DCM stepping and arm reflex rules at the
        action's gains."""
        loop, i = self.loop, self._action_idx
        t_ss, t_ds = self._t_nominal * (1.0 + self.timing_range * a[i["timing"]])
        self._mult[:] = 10.0 ** (self.weight_decades * a[i["weights"]])
        step = self.step_range * a[i["step"]]
        land = float(a[i["t_land"]]) if self.land_timing else 0.0
        land *= self.land_range
        t_land = self._t_nominal[0] * (1.0 + land) if land != 0.0 else None
        dz = self.com_height_range * float(a[i["com_dz"]]) if self.com_height_offset else 0.0
        cmd = Command(t_ss=float(t_ss), t_ds=float(t_ds), step_offset=(float(step[0]), float(step[1])),
                      retime_swing=self.retime_swing, mpc_weights=tuple(self._mult.tolist()),
                      t_ss_current=t_land, com_offset=dz)
        if self.knee_lift:
            gain = self.knee_lift_range * float(a[i["lift_gain"]])
            cmd = knee_lift(loop.state, cmd, gain, self.knee_lift_config)
        if self.dcm_stepping:
            gain = self.dcm_step_range * float(a[i["step_gain"]])
            cmd = dcm_stepping(loop.state, cmd, gain, self.step_range)
        if self.arm_reflex:
            cmd = arm_reflex(loop.state, cmd, self.arm_range * float(a[i["arm"]]), self.arm_config)
        if self.upper_body:
            offsets = self.upper_body_range * a[i["upper_body"]]
            cmd = offset_posture(loop.state, cmd, self._upper_joints, offsets)
        loop.command(cmd)

    def _run_ticks(self) -> tuple[int, str]:
        """Up to ``ticks_per_step`` ticks; stops at a fall or divergence. Returns (ticks run, reason)."""
        loop, rec, st = self.loop, self.recorder, self.loop.state
        tau, qd, dcm, dref = self._tau, self._qd, self._dcm_buf, self._dcm_ref
        tidx, qvel, didx = st.torque_idx, loop.data.qvel, self._dof_idx
        reason = ""
        i = 0
        left = self._episode_ticks - loop.tick_count  # the last step ends at episode_seconds
        for i in range(max(1, min(self.ticks_per_step, left))):
            loop.tick()
            if rec is not None:
                rec.record(st, loop.ground_truth())
            np.take(st.tau, tidx, out=tau[i + 1])
            if loop.tick_count == 1:  # no torque before the first tick: no jump either
                tau[i] = tau[i + 1]
            np.take(qvel, didx, out=qd[i])  # the reward's mechanical power: ground truth
            dcm[i] = st.dcm
            dref[i] = st.plan.dcm
            self._us[i] = st.controller_us
            self._qp_bad[i] = st.qp_nonoptimal
            if loop.fell():
                reason = "diverged" if loop.diverged or self._unstable() else "fell"
                break
        else:
            if self._unstable():
                reason = "diverged"
        return i + 1, reason

    def _unstable(self) -> bool:
        w = self.loop.data.warning
        return any(w[k].number > 0 for k in _MJ_INSTABILITY)

    def _state_finite(self) -> bool:
        d = self.loop.data
        return bool(np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all())

    def _reward_terms(self, n: int, seconds: float, reason: str) -> dict[str, float]:
        """Each weighted term of :mod:`toro_gym.envs.rewards` over the ``n`` ticks just run."""
        w, loop = self.reward_weights, self.loop
        x = float(loop.data.subtree_com[self._robot_body][0])  # ground truth: the reward may use it
        dx = x - self._x_prev if math.isfinite(x) else 0.0
        self._x_prev = x if math.isfinite(x) else self._x_prev
        self._step_jump = 0.0
        if n == 0 or reason in ("diverged", "error"):
            self._tau[0] = self._tau[n]
            return dict.fromkeys(REWARD_TERMS, 0.0)
        t0 = loop.t - seconds
        lo, hi = self._walk_window
        walking = max(0.0, min(loop.t, hi) - max(t0, lo))  # seconds of nominal walking in this step
        jump, self._step_jump = rewards.torque_jump(self._tau[: n + 1])
        terms = {
            "alive": w["alive"] * rewards.alive(seconds),
            "progress": w["progress"] * rewards.progress(dx, walking, self.v_nom),
            "dcm": -w["dcm"] * rewards.dcm(self._dcm_buf[:n, :2], self._dcm_ref[:n, :2]),
            "torque_jump": -w["torque_jump"] * jump,
            "energy": -w["energy"] * rewards.energy(self._tau[1 : n + 1], self._qd[:n]),
            "knee_load": -w["knee_load"] * rewards.knee_load(
                np.abs(self._tau[1 : n + 1, _KNEE_COLS]) / self._knee_limit),
            "fall": -w["fall"] * rewards.fall(reason == "fell"),
        }
        self._tau[0] = self._tau[n]
        return terms

    # ------------------------------------------------------------------ observation and info
    def _observation(self) -> np.ndarray:
        loop, o, s = self.loop, self._obs, self._obs_slices
        st = loop.state
        plan = st.plan
        o[s["gravity_torso"]] = -st.R_torso[2]  # R^T (0, 0, -1): the third row of R, negated
        o[s["angvel_torso"]] = st.gyro
        sigma = self.sim_config.base_noise_angvel
        if sigma > 0:
            o[s["angvel_torso"]] += self.np_random.normal(0.0, sigma, 3)
        o[s["com_err"]] = 10.0 * (st.com_pos - plan.com_pos)
        o[s["dcm_err"]] = 10.0 * (st.dcm - plan.dcm)
        o[s["com_vel"]] = st.momentum[0:3] / st.mass
        o[s["angmom"]] = 0.1 * st.momentum[3:6]
        for name, foot in (("wrench_left", LEFT), ("wrench_right", RIGHT)):
            sl = s[name]
            o[sl.start : sl.start + 3] = st.wrench[foot, 0:3] * _G_WRENCH_F
            o[sl.start + 3 : sl.stop] = st.wrench[foot, 3:6] * _G_WRENCH_T
        o[s["contact"]] = st.contact_measured
        o[s["contact_weight"]] = plan.contact_weight
        o[s["phase"]] = plan.phase
        o[s["single_support"]] = float(st.single_support)
        duration = st.plan_duration
        o[s["plan_progress"]] = min(1.0, loop.t / duration) if duration > 0 else 1.0
        if self.timing_range > 0:
            o[s["timing"]] = (np.array(loop.commanded_timing) / self._t_nominal - 1.0) / self.timing_range
        else:
            o[s["timing"]] = 0.0
        o[s["weights"]] = np.log10(self._mult) / self.weight_decades if self.weight_decades > 0 else 0.0
        np.divide(loop.commanded_offset, self.step_range, out=o[s["step_offset"]], where=self.step_range > 0)
        o[s["prev_action"]] = self._prev_action
        if self.knee_load_obs:
            o[s["knee_load"]] = knee_load(st)
        np.nan_to_num(o, copy=False, nan=0.0, posinf=OBS_CLIP, neginf=-OBS_CLIP)
        np.clip(o, -OBS_CLIP, OBS_CLIP, out=o)
        return o.astype(np.float32)

    def _info(self, *, reason: str, error: str, terms: dict[str, float], n_ticks: int, clipped: int) -> dict:
        loop = self.loop
        st = loop.state
        w, n = st.wrench, n_ticks
        t_ss, t_ds = loop.commanded_timing
        contact = st.contact_measured
        info = {
            "fell": reason != "",  # any early end: a diverged or failed simulation counts as a fall
            "termination_reason": reason,
            "error": error,
            "distance_m": float(loop.data.subtree_com[self._robot_body][0] - self._x0),
            "sim_time_s": loop.t,
            "com_pos": st.com_pos.copy(),
            "com_ref": st.plan.com_pos.copy(),
            "dcm": st.dcm.copy(),
            "dcm_ref": st.plan.dcm.copy(),
            "contact_left": bool(contact[LEFT]),
            "contact_right": bool(contact[RIGHT]),
            "wrench_left": w[LEFT].copy(),
            "wrench_right": w[RIGHT].copy(),
            "tau_max_jump": self._step_jump,
            "qp_nonoptimal": int(np.count_nonzero(self._qp_bad[:n])),
            "controller_us": float(self._us[:n].mean()) if n > 0 and self.timing_info else 0.0,
            "action_clipped": clipped,
            "action_clipped_total": self._clipped_total,
            "t_ss": t_ss,
            "t_ds": t_ds,
            "step_offset": loop.commanded_offset,
            "push_level": self.push_level,
        }
        for name in REWARD_TERMS:
            info[f"reward_{name}"] = terms[name]
        return info

    def rollout_metrics(self) -> dict:
        """The ``eval.rollout`` JSON metrics of the episode so far (needs ``record=True``)."""
        if self.recorder is None:
            raise ValueError("WalkEnv.rollout_metrics: create the env with record=True")
        fell = self._fall_time is not None
        loop = self.loop
        return rollout_metrics(self.recorder, fell, self._fall_time if fell else None, self._wall_s,
                               loop.tau_limit[loop.torque_idx])

    # ------------------------------------------------------------------ rendering
    def render(self):
        if self.render_mode is None:
            gym.logger.warn("WalkEnv.render: the env was made without a render_mode ('rgb_array' or 'human')")
            return None
        if self.loop is None:
            raise RuntimeError("WalkEnv.render called before reset")
        if self.render_mode == "human":
            if self._viewer is None:
                from mujoco import viewer

                self._viewer = viewer.launch_passive(self.loop.model, self.loop.data)
            self._viewer.sync()
            return None
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.loop.model, height=self.height, width=self.width)
            self._camera = cam = mujoco.MjvCamera()
            cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
            cam.trackbodyid = self.loop.pelvis_id
            for name, value in self.camera_config.items():
                setattr(cam, name, value)
        self._renderer.update_scene(self.loop.data, self._camera)
        return self._renderer.render().copy()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None
        super().close()
