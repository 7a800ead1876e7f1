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
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from toro_gym import WALK_EPISODE_SECONDS, WALK_POLICY_DT
from toro_gym._validate import check_choice, check_range
from toro_gym.constants import CONTROL_DT, FOOT_WIDTH, GRAVITY, LEFT, RIGHT, TORQUE_JOINTS, TOTAL_MASS
from toro_gym.control.arm_reflex import ArmReflex, ArmReflexConfig
from toro_gym.control.mpc import WEIGHT_GROUPS
from toro_gym.metrics import Recorder, rollout_metrics
from toro_gym.planning.footsteps import SS, check_timing
from toro_gym.scenarios import default_config
from toro_gym.sim import ClosedLoop, Push, SimConfig
from toro_gym.terrain import TERRAINS

ACTION_NAMES: tuple[str, ...] = ("t_ss", "t_ds", *(f"w_{g}" for g in WEIGHT_GROUPS), "step_x", "step_y")
"""Action components, in order: the two timing residuals, one log-multiplier per MPC weight group,
then the (forward, left) offset of the upcoming footholds."""
OPTIONAL_ACTIONS: dict[str, str] = {"arm_reflex": "arm", "dcm_stepping": "step_gain"}
"""The env flags that add an action component, and its name, in the order they follow ``ACTION_NAMES``."""


def action_names(arm_reflex: bool = False, dcm_stepping: bool = False) -> tuple[str, ...]:
    """``WalkEnv``'s action components: ``ACTION_NAMES``, then ``arm`` with ``arm_reflex``, then
    ``step_gain`` with ``dcm_stepping``."""
    flags = {"arm_reflex": arm_reflex, "dcm_stepping": dcm_stepping}
    return (*ACTION_NAMES, *(name for flag, name in OPTIONAL_ACTIONS.items() if flags[flag]))


OBS_FIELDS: tuple[tuple[str, int], ...] = (
    ("gravity_torso", 3), ("angvel_torso", 3), ("com_err", 3), ("dcm_err", 3), ("com_vel", 3), ("angmom", 3),
    ("wrench_left", 6), ("wrench_right", 6), ("contact", 2), ("contact_weight", 2), ("phase", 1),
    ("single_support", 1), ("plan_progress", 1), ("timing", 2), ("weights", 5), ("step_offset", 2),
    ("prev_action", len(ACTION_NAMES)),
)
"""Observation blocks (name, size), in order; the meaning of each is in the WalkEnv docstring."""

OBS_SIZE = sum(n for _, n in OBS_FIELDS)
OBS_CLIP = 100.0
"""Every observation component is clipped to [-OBS_CLIP, OBS_CLIP] (and NaN replaced by 0)."""

REWARD_TERMS: tuple[str, ...] = ("alive", "progress", "dcm", "torque_jump", "energy")
"""Named reward terms; ``info["reward_<name>"]`` holds each, and they sum to the reward."""

NOISE_PROFILE: dict[str, float] = dict(
    base_noise_pos=0.002, base_noise_vel=0.02, base_noise_angvel=0.02,
    joint_noise_pos=0.0005, joint_noise_vel=0.02, ft_noise_force=5.0, ft_noise_torque=0.5,
)
"""Sensor-noise standard deviations (SimConfig fields, SI) at ``ChallengeConfig.sensor_noise = 1``."""

TERRAIN_RANDOMIZED: tuple[str, ...] = (
    "rough_amplitude", "gravel_amplitude", "grass_amplitude", "mattress_stiffness", "mattress_damping"
)
"""``TerrainConfig`` fields scaled by ``ChallengeConfig.terrain_scale`` (each by its own factor)."""

_G_WRENCH_F = 1.0 / (TOTAL_MASS * GRAVITY)
_G_WRENCH_T = _G_WRENCH_F / 0.1
_CONTACT_FZ = 0.05 * TOTAL_MASS * GRAVITY
_DCM_SCALE = 0.01  # m: 1 cm of DCM error costs w_dcm per second
_JUMP_SCALE = 10.0  # N m: a 10 N m torque step every tick costs w_torque_jump per second
_POWER_SCALE = TOTAL_MASS * GRAVITY * 1.0  # W: m g times 1 m/s
_MJ_INSTABILITY = tuple(
    getattr(mujoco.mjtWarning, w) for w in ("mjWARN_BADQACC", "mjWARN_BADQPOS", "mjWARN_BADQVEL")
)


_OPENBLAS_SET_THREADS = (
    "scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads", "openblas_set_num_threads"
)


def limit_blas_threads(n: int) -> int:
    """Set the thread count of every OpenBLAS loaded in this process (numpy's and scipy's), as
    threadpoolctl does; returns how many libraries were set (0 where none is found, e.g. not Linux).

    The controller's linear algebra is many small products (6 x 35 Jacobians, the MPC's 21 x 21
    blocks): BLAS threads only contend, the more so with one env worker per core (measured with the
    MPC's former ``scipy.linalg.expm``: 1 thread ran the closed loop 7x faster than 2 on 2 busy
    cores; see docs/env.md)."""
    import ctypes

    try:
        with open("/proc/self/maps") as f:
            paths = sorted({p for p in (ln.split()[-1] for ln in f) if "openblas" in p.rsplit("/", 1)[-1]})
    except OSError:
        return 0
    count = 0
    for path in paths:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for sym in _OPENBLAS_SET_THREADS:
            if hasattr(lib, sym):
                getattr(lib, sym)(ctypes.c_int(n))
                count += 1
                break
    return count


@dataclass(frozen=True)
class ChallengeConfig:
    """Randomization drawn at every reset from the env's ``np_random`` (all off at zero).

    Pushes: horizontal forces on the torso of magnitude ``U[0.5, 1] * push_force`` in a uniformly
    random direction, lasting ``push_duration``; the first at ``push_start + U[0, 1] push_interval``,
    then every ``U[0.5, 1.5] * push_interval``. Terrain: each ``TERRAIN_RANDOMIZED`` field of the
    terrain's ``TerrainConfig`` is multiplied by ``U[1 - terrain_scale, 1 + terrain_scale]``. Model
    mismatch (the MuJoCo model only: the controller's pinocchio model keeps the nominal values):
    every robot link's mass and inertia by ``U[1 - mass_scale, 1 + mass_scale]`` (independently),
    every geom's sliding friction by one factor ``U[1 - friction_scale, 1 + friction_scale]``.
    Sensor noise: the ``SimConfig`` noise fields set to ``sensor_noise * NOISE_PROFILE``.
    """

    push_force: float = 0.0
    """Largest push magnitude, N; 0 = no pushes."""
    push_duration: float = 0.2
    """s."""
    push_interval: float = 3.0
    """Mean time between pushes, s."""
    push_start: float = 1.0
    """No push before this time, s."""
    terrain_scale: float = 0.0
    """Relative range of the terrain-parameter randomization."""
    mass_scale: float = 0.0
    """Relative range of the link-mass error."""
    friction_scale: float = 0.0
    """Relative range of the friction error."""
    sensor_noise: float = 0.0
    """Multiple of ``NOISE_PROFILE``."""

    def __post_init__(self) -> None:
        o = "ChallengeConfig"
        check_range(o, "push_force", self.push_force, 0.0, 2000.0, "N")
        check_range(o, "push_duration", self.push_duration, 0.0, 2.0, "s", lo_open=True)
        check_range(o, "push_interval", self.push_interval, 0.1, 100.0, "s")
        check_range(o, "push_start", self.push_start, 0.0, 100.0, "s")
        check_range(o, "terrain_scale", self.terrain_scale, 0.0, 0.9)
        check_range(o, "mass_scale", self.mass_scale, 0.0, 0.5)
        check_range(o, "friction_scale", self.friction_scale, 0.0, 0.9)
        check_range(o, "sensor_noise", self.sensor_noise, 0.0, 10.0)

    @classmethod
    def default(cls) -> ChallengeConfig:
        """The calibrated challenge of ``WalkMixed-v0`` (zero-action fall rate in docs/env.md)."""
        return cls(
            push_force=80.0, push_duration=0.2, push_interval=4.0, push_start=1.0,
            terrain_scale=0.1, mass_scale=0.05, friction_scale=0.1, sensor_noise=0.2,
        )

    @classmethod
    def resolve(cls, value: bool | dict | ChallengeConfig | None) -> ChallengeConfig:
        """``True`` = :meth:`default`, ``False``/``None`` = all off, a dict overrides fields of
        :meth:`default` (unknown keys raise ``ValueError`` naming the valid ones)."""
        if isinstance(value, cls):
            return value
        if value is None or value is False:
            return cls()
        if value is True:
            return cls.default()
        if isinstance(value, dict):
            names = [f.name for f in dataclasses.fields(cls)]
            bad = sorted(set(value) - set(names))
            if bad:
                raise ValueError(f"WalkEnv.challenge: unknown option(s) {bad}; valid: {names}")
            return dataclasses.replace(cls.default(), **value)
        raise ValueError(
            f"WalkEnv.challenge = {value!r}: must be a bool, a dict of ChallengeConfig fields or one"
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
    ``Box(-1, 1, (9,), float32)`` (one more with each of ``arm_reflex`` and ``dcm_stepping``); names
    in ``action_names``. Out-of-range components are clipped
    (counted in ``info["action_clipped"]``); a non-finite or misshapen action raises ``ValueError``.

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

    ``arm`` (``toro_gym.control.arm_reflex``, not in the paper): the shoulders are torqued against the
    torso's tilt, ``A = g (K_p theta + K_d omega_xy)`` beyond a dead zone (``ArmReflexConfig``), so the
    reaction turns the torso back; the arms' spring about their standing pose goes from the posture
    task's ``k_pose`` at g = 0 (the unmodified controller) to ``ArmReflexConfig.stiffness`` at |g| = 1,
    so the torque lasts (for |g| > 1 it is clamped at 0). Set every env step from the true torso state;
    a negative gain is the opposite reflex.

    ``step_gain`` (DCM stepping, not in the paper; the foot-placement feedback of capture-point and
    DCM walking controllers): the foothold offset becomes ``clip(step_range a_step + K (xi - xi_ref)_xy,
    -step_range, step_range)`` (xi the DCM estimate, at the start of the env step), so the feet land
    where the DCM has drifted and the VRP over them catches it. It is the ``dcm_foothold_k1_wide``
    rule of ``eval.fall_factors`` at K = 1 (with its step ranges 0.2 / 0.06 m); K = 0 (a = 0) is the
    unmodified controller; a negative K steps against the drift.

    Times are rounded to 1 ms and apply to every phase that starts after the current time (the
    current phase keeps its timing). With ``retime_swing=True`` the single-support time also applies
    to the single support in progress: its swing is re-timed from its current state to land at
    lift-off + t_ss, but no sooner than 0.15 s from now (a step cut short lands then; a swing within
    0.15 s of its touchdown keeps it), along its planned path: an early (or late) touchdown. Every
    change of the rounded t_ss re-times it again, so letting go of a cut slows the swing back. Off by
    default: every rule tried with it fell more often than without it (README, Training). The
    foothold offset (rounded to 1 mm, in each step's heading frame, from the nominal footstep) applies
    to every step that has not landed, with the VRP over it (``WalkingReference.replan``; a swing in
    the air is retargeted while its horizontal motion has 0.15 s left); a landed step keeps its
    foothold, so holding an offset shifts the rest of the path. ``replan`` is called only when the
    rounded timing or offset changes.
    Weights apply from the next MPC solve (every 20 ms; with the default ``policy_dt = 0.02`` every
    action lands on a solve).

    ## Observation space
    ``Box(-100, 100, (55,), float32)`` (one more per optional action: ``arm``, ``step_gain``), always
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

    Feet blocks are (left, right); m = 76.4 kg, g = 9.81 m/s^2. CoM, DCM and momentum are the
    controller's estimates (sensor noise included); the wrench is ``ClosedLoop.ft_wrench`` (ground
    reaction at the sole centre); the gyro gets the base angular-velocity noise.

    ## Rewards
    Rates per simulated second times the step's simulated time ``T``, so the return does not depend
    on ``policy_dt``; each term is in ``info["reward_<name>"]`` and they sum to the reward:

    - ``alive = w_alive T``;
    - ``progress = w_progress min(dx, v_cmd T) / v_nom``: forward CoM displacement ``dx`` (ground
      truth) capped at the commanded speed ``v_cmd`` = the nominal speed ``v_nom = step_length /
      (t_ss + t_ds)`` while the nominal plan walks, 0 before and after: faster earns nothing;
    - ``dcm = -w_dcm sum_ticks |xi_xy - xi_ref_xy| dt / 0.01 m``: 1 cm of DCM error costs ``w_dcm``/s;
    - ``torque_jump = -w_torque_jump sum_ticks max_j |tau_j(t) - tau_j(t - dt)| dt / 10 N m``;
    - ``energy = -w_energy sum_ticks sum_j |tau_j qdot_j| dt / (m g 1 m/s)``: mechanical power.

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

    ``default_camera_config`` (as in Gymnasium's MuJoCo envs) overrides ``CAMERA_DEFAULT``: ``distance``
    in (0, 100] m, ``elevation`` in [-90, 90] deg, ``azimuth`` in [-360, 360] deg. It sets the
    ``rgb_array`` camera only (``"human"``'s viewer keeps its own).

    ``timing_info`` is off by default so that the info is a function of seed and actions alone
    (gymnasium's ``check_env`` compares infos); ``blas_threads=1`` because the controller's many
    small products only contend for BLAS threads (see :func:`limit_blas_threads`).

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
                        ("w_torque_jump", w_torque_jump), ("w_energy", w_energy)):
            check_range(o, name, w, 0.0, 1e3)
        check_choice(o, "record", record, (False, True))
        check_choice(o, "retime_swing", retime_swing, (False, True))
        check_choice(o, "arm_reflex", arm_reflex, (False, True))
        check_range(o, "arm_range", arm_range, 0.0, 2.0)
        check_choice(o, "dcm_stepping", dcm_stepping, (False, True))
        check_range(o, "dcm_step_range", dcm_step_range, 0.0, 2.0)
        check_choice(o, "timing_info", timing_info, (False, True))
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
        if blas_threads is not None:
            limit_blas_threads(int(blas_threads))
        self.base_config: SimConfig = default_config(terrain, episode_seconds)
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
                                   energy=w_energy)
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
        self.action_names = action_names(arm_reflex, dcm_stepping)
        self._i_arm = self.action_names.index("arm") if arm_reflex else None
        self._i_step_gain = self.action_names.index("step_gain") if dcm_stepping else None
        fields = tuple((name, len(self.action_names) if name == "prev_action" else n)
                       for name, n in OBS_FIELDS)
        self.observation_names = tuple(
            name if n == 1 else f"{name}[{i}]" for name, n in fields for i in range(n)
        )
        self.action_space = gym.spaces.Box(-1.0, 1.0, (len(self.action_names),), np.float32)
        n_obs = len(self.observation_names)
        self.observation_space = gym.spaces.Box(-OBS_CLIP, OBS_CLIP, (n_obs,), np.float32)
        self.v_nom = abs(gait.step_length) / (gait.t_ss + gait.t_ds)
        self._t_nominal = np.array([gait.t_ss, gait.t_ds])
        self._n_nominal = np.rint(self._t_nominal / CONTROL_DT).astype(int)
        # per-step buffers (row 0 of tau holds the previous tick's torque)
        self._tau = np.zeros((k + 1, len(TORQUE_JOINTS)))
        self._qd = np.zeros((k, len(TORQUE_JOINTS)))
        self._xc = np.zeros((k, 3))
        self._xdc = np.zeros((k, 3))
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
        self.arms: ArmReflex | None = None
        """The episode's arm reflex (its joints, standing pose and ranges) with ``arm_reflex``, else None."""

    # ------------------------------------------------------------------ episode
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """New episode. ``seed`` seeds ``np_random``, and (when given) is also the closed loop's seed,
        so ``reset(seed=N)`` with a zero action reproduces ``eval.rollout --seed N``."""
        super().reset(seed=seed)
        loop_seed = int(seed) if seed is not None else int(self.np_random.integers(0, 2**31 - 1))
        self.sim_config = self._episode_config()
        self.loop = loop = ClosedLoop(self.sim_config, loop_seed)
        loop.prepare_ahead = False  # each action sets new MPC weights: a preparation ahead would be void
        self.loop_seed = loop_seed
        self._apply_model_mismatch()
        m = loop.model
        self._gyro_adr = m.sensor_adr[m.sensor("torso_gyro").id]
        self._imu_site = m.site("torso_imu").id
        self._dof_idx = loop.bridge.joints.mj_dof[loop.torque_idx]
        self._robot_body = loop.pelvis_id
        sched = loop.reference.schedule
        self._walk_window = (sched.starts[1], sched.starts[-1]) if sched.n_phases > 1 else (0.0, 0.0)
        self._n_cmd = self._n_nominal.copy()
        self._mult = np.ones(len(WEIGHT_GROUPS))
        self._offset_cmd = np.zeros(2)
        self._prev_action = np.zeros(len(self.action_names))
        self.arms = ArmReflex(loop) if self.arm_reflex else None
        np.take(loop.wbc.out.tau, loop.torque_idx, out=self._tau[0])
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

    def _episode_config(self) -> SimConfig:
        """The terrain's default experiment with this episode's challenge draws."""
        cfg, ch, rng = self.base_config, self.challenge, self.np_random
        changes: dict[str, Any] = {}
        if ch.push_force > 0:
            pushes = []
            t = ch.push_start + rng.uniform(0.0, 1.0) * ch.push_interval
            while t < self.episode_seconds:
                mag = ch.push_force * rng.uniform(0.5, 1.0)
                ang = rng.uniform(0.0, 2.0 * math.pi)
                pushes.append(Push(float(t), (mag * math.cos(ang), mag * math.sin(ang)), ch.push_duration))
                t += ch.push_interval * rng.uniform(0.5, 1.5)
            changes["pushes"] = tuple(pushes)
        if ch.terrain_scale > 0:
            tc = cfg.terrain
            s = ch.terrain_scale
            scaled = {n: getattr(tc, n) * rng.uniform(1.0 - s, 1.0 + s) for n in TERRAIN_RANDOMIZED}
            changes["terrain"] = dataclasses.replace(tc, **scaled)
        if ch.sensor_noise > 0:
            changes.update({n: ch.sensor_noise * s for n, s in NOISE_PROFILE.items()})
        return dataclasses.replace(cfg, **changes) if changes else cfg

    def _apply_model_mismatch(self) -> None:
        """Scale the MuJoCo model's link masses and friction (the controller keeps its nominal model)."""
        ch, rng, loop = self.challenge, self.np_random, self.loop
        m = loop.model
        if ch.mass_scale > 0:
            robot = np.flatnonzero(m.body_rootid == loop.pelvis_id)
            s = rng.uniform(1.0 - ch.mass_scale, 1.0 + ch.mass_scale, robot.size)
            m.body_mass[robot] *= s
            m.body_inertia[robot] *= s[:, None]
        if ch.friction_scale > 0:
            m.geom_friction[:, 0] *= rng.uniform(1.0 - ch.friction_scale, 1.0 + ch.friction_scale)
        if ch.mass_scale > 0 or ch.friction_scale > 0:
            mujoco.mj_forward(m, loop.data)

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
        """Timing and foothold residuals (replan only when the rounded commands change), weight
        multipliers, the DCM stepping and arm reflex gains."""
        loop = self.loop
        n_cmd = np.rint(self._t_nominal * (1.0 + self.timing_range * a[0:2]) / CONTROL_DT).astype(int)
        step = self.step_range * a[7:9]
        if self._i_step_gain is not None:
            # the env's plans walk along +x (default_config has no turn): the world frame is every
            # step's heading frame, in which the offset is given
            k = self.dcm_step_range * float(a[self._i_step_gain])
            xi_err = self._dcm()[:2] - loop.sample.dcm[:2]
            step = np.clip(step + k * xi_err, -self.step_range, self.step_range)
        offset = np.round(step, 3)
        if not (np.array_equal(n_cmd, self._n_cmd) and np.array_equal(offset, self._offset_cmd)):
            loop.reference.replan(loop.t, n_cmd[0] * CONTROL_DT, n_cmd[1] * CONTROL_DT, offset,
                                  retime_current=self.retime_swing)
            self._n_cmd = n_cmd
            self._offset_cmd = offset
        self._mult[:] = 10.0 ** (self.weight_decades * a[2:7])
        if loop.mpc is not None:
            loop.mpc.mpc.set_weights(**dict(zip(WEIGHT_GROUPS, self._mult.tolist())))
        if self.arms is not None:
            g, c = self.arm_range * float(a[self._i_arm]), self.arm_config
            k_pose = loop.cfg.wbc.k_pose
            stiffness = max(0.0, k_pose - abs(g) * (k_pose - c.stiffness))  # k_pose at g = 0: the baseline
            self.arms.update(loop, g * c.k_p, g * c.k_d, c.deadzone_deg, stiffness)

    def _run_ticks(self) -> tuple[int, str]:
        """Up to ``ticks_per_step`` ticks; stops at a fall or divergence. Returns (ticks run, reason)."""
        loop, rec, d = self.loop, self.recorder, self.loop.data
        dyn, sample, out = loop.dyn, loop.sample, loop.wbc.out
        tau, qd, xc, xdc, dref = self._tau, self._qd, self._xc, self._xdc, self._dcm_ref
        tidx, didx = loop.torque_idx, self._dof_idx
        reason = ""
        i = 0
        left = self._episode_ticks - loop.tick_count  # the last step ends at episode_seconds
        for i in range(max(1, min(self.ticks_per_step, left))):
            loop.tick()
            if rec is not None:
                rec.record(loop)
            np.take(out.tau, tidx, out=tau[i + 1])
            if loop.tick_count == 1:  # no torque before the first tick: no jump either
                tau[i] = tau[i + 1]
            np.take(d.qvel, didx, out=qd[i])
            xc[i] = dyn.x_c
            xdc[i] = dyn.xd_c
            dref[i] = sample.dcm
            self._us[i] = loop.last_controller_us
            self._qp_bad[i] = out.qp_nonoptimal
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
        w, loop = self.reward_weights, self.loop
        x = float(loop.data.subtree_com[self._robot_body][0])
        dx = x - self._x_prev if math.isfinite(x) else 0.0
        self._x_prev = x if math.isfinite(x) else self._x_prev
        self._step_jump = 0.0
        if n == 0 or reason in ("diverged", "error"):
            self._tau[0] = self._tau[n]
            return {"alive": 0.0, "progress": 0.0, "dcm": 0.0, "torque_jump": 0.0, "energy": 0.0}
        t0 = loop.t - seconds
        lo, hi = self._walk_window
        walking = max(0.0, min(loop.t, hi) - max(t0, lo))  # seconds of nominal walking in this step
        progress = min(dx, self.v_nom * walking) / self.v_nom if self.v_nom > 0 else 0.0
        b = loop.wbc.b
        e = self._xc[:n, :2] + b * self._xdc[:n, :2] - self._dcm_ref[:n, :2]
        dcm = float(np.sqrt((e * e).sum(axis=1)).sum()) * CONTROL_DT / _DCM_SCALE
        jumps = np.abs(np.diff(self._tau[: n + 1], axis=0)).max(axis=1)
        self._step_jump = float(jumps.max())
        jump = float(jumps.sum()) * CONTROL_DT / _JUMP_SCALE
        energy = float(np.abs(self._tau[1 : n + 1] * self._qd[:n]).sum()) * CONTROL_DT / _POWER_SCALE
        self._tau[0] = self._tau[n]
        return {
            "alive": w["alive"] * seconds,
            "progress": w["progress"] * progress,
            "dcm": -w["dcm"] * dcm,
            "torque_jump": -w["torque_jump"] * jump,
            "energy": -w["energy"] * energy,
        }

    # ------------------------------------------------------------------ observation and info
    def _dcm(self) -> np.ndarray:
        """The controller's DCM estimate ``xi = x_c + b xdot_c`` (paper eq. (1)), world, m."""
        dyn = self.loop.dyn
        return dyn.x_c + self.loop.wbc.b * dyn.xd_c

    def _observation(self) -> np.ndarray:
        loop, o, s = self.loop, self._obs, self._obs_slices
        d, dyn, ref = loop.data, loop.dyn, loop.sample
        R = d.site_xmat[self._imu_site]
        o[s["gravity_torso"]] = -R[6:9]  # R^T (0, 0, -1): the third row of R, negated
        o[s["angvel_torso"]] = d.sensordata[self._gyro_adr : self._gyro_adr + 3]
        sigma = self.sim_config.base_noise_angvel
        if sigma > 0:
            o[s["angvel_torso"]] += self.np_random.normal(0.0, sigma, 3)
        o[s["com_err"]] = 10.0 * (dyn.x_c - loop.com_ref)
        o[s["dcm_err"]] = 10.0 * (self._dcm() - ref.dcm)
        o[s["com_vel"]] = dyn.h_g[0:3] / dyn.mass
        o[s["angmom"]] = 0.1 * dyn.h_g[3:6]
        for name, foot in (("wrench_left", LEFT), ("wrench_right", RIGHT)):
            sl = s[name]
            o[sl.start : sl.start + 3] = loop.ft_wrench[foot, 0:3] * _G_WRENCH_F
            o[sl.start + 3 : sl.stop] = loop.ft_wrench[foot, 3:6] * _G_WRENCH_T
        o[s["contact"]] = loop.ft_wrench[:, 2] > _CONTACT_FZ
        o[s["contact_weight"]] = ref.contact_weight
        o[s["phase"]] = ref.phase
        o[s["single_support"]] = float(loop.reference.schedule.kinds[ref.phase_index] == SS)
        duration = loop.reference.duration
        o[s["plan_progress"]] = min(1.0, loop.t / duration) if duration > 0 else 1.0
        if self.timing_range > 0:
            o[s["timing"]] = (self._n_cmd * CONTROL_DT / self._t_nominal - 1.0) / self.timing_range
        else:
            o[s["timing"]] = 0.0
        o[s["weights"]] = np.log10(self._mult) / self.weight_decades if self.weight_decades > 0 else 0.0
        np.divide(self._offset_cmd, self.step_range, out=o[s["step_offset"]], where=self.step_range > 0)
        o[s["prev_action"]] = self._prev_action
        np.nan_to_num(o, copy=False, nan=0.0, posinf=OBS_CLIP, neginf=-OBS_CLIP)
        np.clip(o, -OBS_CLIP, OBS_CLIP, out=o)
        return o.astype(np.float32)

    def _info(self, *, reason: str, error: str, terms: dict[str, float], n_ticks: int, clipped: int) -> dict:
        loop = self.loop
        dyn, ref, w = loop.dyn, loop.sample, loop.ft_wrench
        n = n_ticks
        info = {
            "fell": reason != "",  # any early end: a diverged or failed simulation counts as a fall
            "termination_reason": reason,
            "error": error,
            "distance_m": float(loop.data.subtree_com[self._robot_body][0] - self._x0),
            "sim_time_s": loop.t,
            "com_pos": dyn.x_c.copy(),
            "com_ref": loop.com_ref.copy(),
            "dcm": self._dcm(),
            "dcm_ref": ref.dcm.copy(),
            "contact_left": bool(w[LEFT, 2] > _CONTACT_FZ),
            "contact_right": bool(w[RIGHT, 2] > _CONTACT_FZ),
            "wrench_left": w[LEFT].copy(),
            "wrench_right": w[RIGHT].copy(),
            "tau_max_jump": self._step_jump,
            "qp_nonoptimal": int(np.count_nonzero(self._qp_bad[:n])),
            "controller_us": float(self._us[:n].mean()) if n > 0 and self.timing_info else 0.0,
            "action_clipped": clipped,
            "action_clipped_total": self._clipped_total,
            "t_ss": float(self._n_cmd[0] * CONTROL_DT),
            "t_ds": float(self._n_cmd[1] * CONTROL_DT),
            "step_offset": self._offset_cmd.copy(),
        }
        for name in REWARD_TERMS:
            info[f"reward_{name}"] = terms[name]
        return info

    def rollout_metrics(self) -> dict:
        """The ``eval.rollout`` JSON metrics of the episode so far (needs ``record=True``)."""
        if self.recorder is None:
            raise ValueError("WalkEnv.rollout_metrics: create the env with record=True")
        fell = self._fall_time is not None
        return rollout_metrics(self.recorder, fell, self._fall_time if fell else None, self._wall_s)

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
