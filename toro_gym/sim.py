"""The closed loop at 1 kHz without gym: sensors -> state -> planner -> WBC -> torques -> ``mj_step``.

Used by the env, the evaluation scripts and the benchmarks. One :class:`ClosedLoop` owns the
MuJoCo model and data, the pinocchio model, the walking reference and the controller; every
array of the hot path is allocated once in ``__init__``.

Sensing. The controller reads the robot's sensors through their models (:mod:`toro_gym.sensors`):
the joint encoders (``jointpos`` / ``jointvel``, quantized and noisy), the torso IMU's gyro and
accelerometer (noise and drifting biases) and the ankle F/T sensors (noise, a calibration offset).
All are MuJoCo's readings from the last ``mj_step``'s forward pass: the state one tick (1 ms) before
the step, a sensor latency of one sample. The floating base (pose and twist) comes from the **base
estimator** ``SimConfig.base_estimator``: ``"iekf"`` (the default), the contact-aided invariant EKF
of :mod:`toro_gym.estimation.base` on the IMU, the encoders' leg kinematics and the F/T contact
detection; or ``"ideal"``, the simulator's ground truth (for comparison; noise can be injected on it).
The F/T wrenches are turned into the sole frame and the world with the estimated orientation
(``"ideal"``: the true one) into ``ClosedLoop.ft_wrench``.
"""
from __future__ import annotations

import dataclasses
import functools
import math
import time
from dataclasses import dataclass, field

import mujoco
import numpy as np

from toro_gym._jit import kernel, matmul, matvec
from toro_gym._validate import check_choice, check_range
from toro_gym.command import Command, LoopState
from toro_gym.constants import (
    ANKLE_FT_SITES,
    ANKLE_HEIGHT,
    CONTROL_DT,
    FOOT_LENGTH,
    FOOT_SITES,
    GRAVITY,
    HIP_BELOW_COM,
    HIP_WIDTH,
    LEFT,
    LEG_JOINTS,
    LEG_LENGTH,
    NECK_JOINTS,
    RIGHT,
    SOLE_AHEAD,
    TORQUE_JOINTS,
)
from toro_gym.control.dynamics import CentroidalDynamics
from toro_gym.control.mpc import WEIGHT_GROUPS, MomentumMPCConfig
from toro_gym.control.mpc_tracking import MPCTracking
from toro_gym.control.wbc import WBCConfig, WholeBodyController
from toro_gym.estimation.base import BaseEstimatorConfig, InvariantEKF, _filter_step, exp_so3
from toro_gym.estimation.kinematics import LegKinematics, _chains
from toro_gym.estimation.momentum_kf import MomentumKF, MomentumKFConfig
from toro_gym.metrics import Recorder, cos_tilt, rollout_metrics
from toro_gym.planning.footsteps import FootPose, GaitConfig
from toro_gym.planning.reference import WalkingReference
from toro_gym.planning.swing import matrix_rpy
from toro_gym.robot import StateBridge, load_mujoco_spec, load_pinocchio_model
from toro_gym.sensors import SensorConfig, SensorModel
from toro_gym.sensors import _apply as _apply_sensor_models
from toro_gym.terrain import TerrainConfig, add_terrain

LOOP_MPC = MomentumMPCConfig(w_com=1e6, w_linmom=1e2, w_effort=1e-3)
"""The MPC weights of the closed loop. The MPC's own defaults trade 1 cm of CoM error against 1 cm
of CoP error, which in the loop (the WBC tracks the MPC's plan, re-solved from the measured state)
leaves a slow CoM drift: flat walk, 6 x 0.15 m at 0.7/0.3 s, mean DCM error 6.7 / 14.8 mm (x / y).
Weighting the CoM (1 mm ~ 1) and linear momentum (0.1 kg m/s ~ 1) higher gives 0.3 / 0.2 mm
(measured with ``eval.rollout --terrain flat --steps 6 --seconds 10``). The effort weight is 10x
the MPC's default so that scaling it by 0.1 still changes the loop (``studies.mpc_sensitivity``: at
1e-4 the effort term was already negligible and x0.1 changed nothing)."""


@dataclass(frozen=True)
class Push:
    """A horizontal force on the torso: ``force`` (N, world x and y) from ``t`` (s) for ``duration`` (s)."""

    t: float
    force: tuple[float, float]
    duration: float

    def __post_init__(self) -> None:
        check_range("Push", "t", self.t, 0.0, 1e4, "s")
        check_range("Push", "duration", self.duration, 0.0, 10.0, "s", lo_open=True)
        for i, f in enumerate(self.force):
            check_range("Push", f"force[{i}]", f, -5000.0, 5000.0, "N")

    @classmethod
    def parse(cls, text: str) -> Push:
        """Parse ``"t,Fx,Fy,duration"`` (the rollout CLI's ``--push``)."""
        parts = text.split(",")
        if len(parts) != 4:
            raise ValueError(f"--push {text!r}: expected t,Fx,Fy,duration (4 comma-separated numbers)")
        t, fx, fy, dur = (float(p) for p in parts)
        return cls(t, (fx, fy), dur)


BASE_ESTIMATORS = ("iekf", "ideal")
"""The values of ``SimConfig.base_estimator``."""


@dataclass(frozen=True)
class SimConfig:
    """Everything that defines one closed-loop run (besides the seed)."""

    terrain: TerrainConfig = field(default_factory=lambda: TerrainConfig.default("flat"))
    gait: GaitConfig | None = None
    """Walking parameters; ``None`` balances in place without stepping."""
    wbc: WBCConfig = field(default_factory=WBCConfig)
    mpc: MomentumMPCConfig | None = field(default_factory=lambda: LOOP_MPC)
    """The momentum MPC in the loop (:mod:`toro_gym.control.mpc_tracking`); ``None`` runs the paper's
    controller alone (``eval.rollout --no-mpc``)."""
    pushes: tuple[Push, ...] = ()
    base_estimator: str = "iekf"
    """Where the floating-base state comes from: ``"iekf"``, the invariant EKF on the IMU, the leg
    kinematics and the F/T contacts (:mod:`toro_gym.estimation.base`); ``"ideal"``, the simulator's
    ground truth."""
    estimator: BaseEstimatorConfig = field(default_factory=BaseEstimatorConfig)
    """The invariant EKF's noise model and contact detection."""
    sensors: SensorConfig = field(default_factory=SensorConfig)
    """The IMU and encoder models (data-sheet noise, biases and quantization by default)."""
    base_noise_pos: float = 0.0
    """Std of white noise on the ideal base estimate's position, m (``"ideal"`` only)."""
    base_noise_vel: float = 0.0
    """Std of white noise on the ideal base estimate's linear velocity, m/s (``"ideal"`` only)."""
    base_noise_angvel: float = 0.0
    """Std of white noise on the ideal base estimate's angular velocity, rad/s (``"ideal"`` only)."""
    joint_noise_pos: float = 0.0
    """Std of white noise on the joint encoders beyond their model (``sensors``), rad."""
    joint_noise_vel: float = 0.0
    """Std of white noise on the joint velocities beyond their model, rad/s."""
    ft_noise_force: float = 0.5
    """Std of white noise on each ankle F/T force component, N (the default: a few counts of a 6-axis
    sensor of the ATI Mini85 class, resolution about 1/4 N)."""
    ft_noise_torque: float = 0.02
    """Std of white noise on each ankle F/T torque component, N m (resolution about 1/100 N m)."""
    ft_bias_force: float = 0.0
    """Constant offset of each ankle F/T's vertical force (a calibration error), N."""
    swing_from_measured: bool = True
    """At the start of each lift-off transition (one tick later on an MPC solve tick), move the stance
    foot's reference to its measured pose, so the swing starts where the foot really is (sunk into
    foam, slipped) instead of pulling it back to the planned foothold
    (``WalkingReference.relocate_stance_foot``)."""
    early_touchdown: bool = True
    """A descending swing foot whose F/T sensor measures contact before the planned touchdown stops
    there (``WalkingReference.land_early``). The robot knows nothing of the terrain: without this, a
    foot that meets ground higher than planned (the mattress's top, 8 cm up) is pushed on into it by
    the swing impedance, about 230 N for the last 0.25 s of the swing onto the mattress (measured),
    a vertical force at the swing foot's lateral offset that the stance foot on foam cannot balance:
    the CoM lags its reference laterally by up to 17.5 mm and the waist tilts up to 18.6 degrees
    (``eval.rollout --terrain mattress --seconds 72 --no-early-touchdown``)."""
    touchdown_force: float = 50.0
    """Early-touchdown threshold: the measured normal force above its value at the swing's apex, N."""
    momentum_estimator: str = "kf"
    """Where the MPC's momentum state comes from: ``"kf"`` (the momentum Kalman filter fusing the
    kinematic quantities with the ankle F/T wrenches) or ``"kinematic"`` (pinocchio's centroidal map at
    the estimated state alone). On the base estimator, 20 s walks (seed 0), DCM error as the controller
    sees it, x / y: gravel falls at 14.8 s with ``"kinematic"`` and walks with ``"kf"`` (4.7 / 2.8 mm);
    rough 6.5 / 3.2 -> 2.0 / 1.5 mm; the mattress (45 s) 12.1 / 5.4 -> 5.6 / 2.8 mm, the waist tilting
    at most 14.4 -> 4.6 degrees; flat 0.9 / 1.1 -> 0.8 / 1.0 mm. (The MPC's feedback on the kinematic
    momentum amplifies the base-velocity estimate's errors where the feet roll on bumps and foam.)"""

    def paper(self) -> SimConfig:
        """This experiment with the paper's controller alone: no momentum MPC (the WBC tracks the DCM
        plan's CoM), no F/T sensing in the loop but the base estimator's contact detection (no early
        touchdown), no stance relocation from measurement, and the
        paper's single swing quintic (the horizontal motion over the whole swing)."""
        gait = self.gait
        if gait is not None:
            gait = dataclasses.replace(gait, swing_horizontal_start=0.0, swing_horizontal_end=1.0)
        return dataclasses.replace(self, gait=gait, mpc=None, swing_from_measured=False,
                                   early_touchdown=False, momentum_estimator="kinematic")

    def __post_init__(self) -> None:
        o = "SimConfig"
        check_choice(o, "base_estimator", self.base_estimator, BASE_ESTIMATORS)
        for name in ("base_noise_pos", "base_noise_vel", "base_noise_angvel"):
            check_range(o, name, getattr(self, name), 0.0, 1.0 if self.base_estimator == "ideal" else 0.0)
        for name in ("joint_noise_pos", "joint_noise_vel"):
            check_range(o, name, getattr(self, name), 0.0, 1.0)
        check_range(o, "ft_noise_force", self.ft_noise_force, 0.0, 100.0, "N")
        check_range(o, "ft_noise_torque", self.ft_noise_torque, 0.0, 10.0, "N m")
        check_range(o, "ft_bias_force", self.ft_bias_force, -200.0, 200.0, "N")
        check_choice(o, "momentum_estimator", self.momentum_estimator, ("kinematic", "kf"))
        check_range(o, "touchdown_force", self.touchdown_force, 1.0, 1000.0, "N")
        if self.gait is not None:
            check_reach(self.gait)


def plan_offsets(gait: GaitConfig) -> tuple[float, float]:
    """``(kappa_td, kappa_lo)``: in the gait's steady walk, how far the new foot lands ahead of the CoM
    reference at touchdown, and how far the CoM reference is ahead of the rear foot at its lift-off, per
    metre of step length (the DCM plan is linear in the footholds; read off the third step of a
    five-step plan of the gait's timing and CoM height)."""
    return _plan_offsets(gait.t_ss, gait.t_ds, gait.com_height, gait.t_init, gait.t_final, gait.t_a)


@functools.lru_cache(maxsize=64)
def _plan_offsets(t_ss, t_ds, com_height, t_init, t_final, t_a) -> tuple[float, float]:
    unit = GaitConfig(step_length=0.1, n_steps=5, t_ss=t_ss, t_ds=t_ds, com_height=com_height, t_init=t_init,
                      t_final=t_final, t_a=t_a)
    ref = WalkingReference.from_gait(unit, FootPose(0.0, 0.1), FootPose(0.0, -0.1), (0.0, 0.0, com_height))
    lo, td, k = ref.single_support_intervals()[2]
    step = ref.plan.steps[k]
    rear = ref.plan.feet_before(k)[step.foot]
    return (float(step.pose.x - ref.sample(td).com_pos[0]) / unit.step_length,
            float(ref.sample(lo).com_pos[0] - rear.x) / unit.step_length)


def step_reach(gait: GaitConfig) -> float:
    """The longest step the legs reach, m: the straight front leg must reach its ankle at touchdown and
    the straight rear leg at lift-off, the hips ``HIP_BELOW_COM`` below the CoM reference of the plan
    and ``HIP_WIDTH`` to the side, the ankle ``SOLE_AHEAD`` behind the sole's centre and ``ANKLE_HEIGHT``
    above it, the CoM ``kappa_td S`` behind the new foot at touchdown and ``kappa_lo S`` ahead of the
    rear foot at lift-off (:func:`plan_offsets`). With ``dy = w / 2 - HIP_WIDTH``, ``H = com_height -
    HIP_BELOW_COM``::

        front, foot flat:   (kappa_td S - SOLE_AHEAD)^2 + dy^2 + (H - ANKLE_HEIGHT)^2 <= LEG_LENGTH^2
        rear, foot flat:    (kappa_lo S + SOLE_AHEAD)^2 + dy^2 + (H - ANKLE_HEIGHT)^2 <= LEG_LENGTH^2

    With ``gait.edge_contacts`` the rear sole lifts off pitched by ``toe_off_pitch`` on its front edge,
    which moves the ankle to ``(a_x, a_z)`` from the front edge's centre, the offset ``(-(FOOT_LENGTH / 2 +
    SOLE_AHEAD), ANKLE_HEIGHT)`` turned by the pitch: ``(kappa_lo S - FOOT_LENGTH / 2 - a_x)^2 + dy^2 +
    (H - a_z)^2 <= LEG_LENGTH^2``. ``ValueError`` naming ``GaitConfig.com_height`` if the legs cannot
    reach the ground at all."""
    H = gait.com_height - HIP_BELOW_COM
    dy = gait.step_width / 2 - HIP_WIDTH
    room_flat = LEG_LENGTH**2 - dy**2 - (H - ANKLE_HEIGHT) ** 2
    if room_flat <= SOLE_AHEAD**2:
        raise ValueError(f"GaitConfig.com_height = {gait.com_height!r}: the legs cannot reach the ground "
                         f"flat-footed at step_width {gait.step_width!r} (straight and under the hips they "
                         f"reach {LEG_LENGTH + HIP_BELOW_COM + ANKLE_HEIGHT:.3f} m below the CoM)")
    kappa_td, kappa_lo = plan_offsets(gait)
    front = (math.sqrt(room_flat) + SOLE_AHEAD) / kappa_td
    if not gait.edge_contacts:
        return min(front, (math.sqrt(room_flat) - SOLE_AHEAD) / kappa_lo)
    back, theta = FOOT_LENGTH / 2 + SOLE_AHEAD, gait.toe_off_pitch
    a_x = -back * math.cos(theta) + ANKLE_HEIGHT * math.sin(theta)
    a_z = back * math.sin(theta) + ANKLE_HEIGHT * math.cos(theta)
    room = LEG_LENGTH**2 - dy**2 - (H - a_z) ** 2
    return min(front, (math.sqrt(max(room, 0.0)) + FOOT_LENGTH / 2 + a_x) / kappa_lo)


def check_reach(gait: GaitConfig) -> None:
    """``ValueError`` naming ``GaitConfig.step_length`` if a step is longer than :func:`step_reach`."""
    reach = math.floor(step_reach(gait) * 1e3) / 1e3
    feet = (f"with edge contacts (toe_off_pitch {gait.toe_off_pitch:g} rad)" if gait.edge_contacts
            else "with the feet flat")
    check_range("GaitConfig", "step_length", gait.step_length, -reach, reach,
                f"m (the legs' reach {feet} at com_height {gait.com_height:g} m and step_width "
                f"{gait.step_width:g} m)")


class ClosedLoop:
    """The robot, its terrain and its controller, stepped one 1 kHz tick at a time."""

    def __init__(self, config: SimConfig, seed: int = 0):
        self.cfg = config
        spec = load_mujoco_spec()
        self.terrain_info = add_terrain(spec, config.terrain, seed)
        self.model = spec.compile()
        if abs(self.model.opt.timestep - CONTROL_DT) > 1e-12:
            raise ValueError(f"MJCF timestep {self.model.opt.timestep} must equal the tick {CONTROL_DT} s")
        self.data = mujoco.MjData(self.model)
        self.pin_model = load_pinocchio_model()
        self.bridge = StateBridge(self.model, self.pin_model)
        self.dyn = CentroidalDynamics(self.pin_model)
        names = self.bridge.joints.names
        self.joint_names = names
        m = self.model
        self.leg_idx = np.array([names.index(f"{s}_{j}") for s in ("left", "right") for j in LEG_JOINTS])
        self.pose_idx = np.array([i for i in range(len(names)) if i not in set(self.leg_idx)])
        self.torque_idx = self.bridge.joints.torque_idx
        self.motor_dof = self.bridge.joints.mj_dof[self.torque_idx]
        """MuJoCo dof addresses of ``TORQUE_JOINTS`` (the simulator's side: metrics and reward)."""
        self.tau_limit = np.full(len(names), np.inf)
        for n in TORQUE_JOINTS:
            self.tau_limit[names.index(n)] = m.jnt_actfrcrange[m.joint(n).id][1]
        self.motor_ids = np.array([m.actuator(n).id for n in TORQUE_JOINTS])
        self.neck_ids = np.array([m.actuator(n).id for n in NECK_JOINTS])
        self.sens_pos = np.array([m.sensor_adr[m.sensor(f"{n}_pos").id] for n in names])
        self.sens_vel = np.array([m.sensor_adr[m.sensor(f"{n}_vel").id] for n in names])
        self.gyro_adr = m.sensor_adr[m.sensor("torso_gyro").id]
        self.accel_adr = m.sensor_adr[m.sensor("torso_acc").id]
        self._imu_adr = np.array([self.gyro_adr, self.accel_adr])
        self.sens_ft_idx = np.array([
            m.sensor_adr[m.sensor(f"{s}_ankle_{q}").id] + np.arange(3)
            for s in ("left", "right") for q in ("force", "torque")
        ]).reshape(-1)  # (left f, left tau, right f, right tau), 3 each
        self.ft_site_ids = np.array([m.site(s).id for s in ANKLE_FT_SITES])
        self.sole_site_ids = np.array([m.site(s).id for s in FOOT_SITES])
        self.torso_id = m.body("torso").id
        self.pelvis_id = m.body("pelvis").id
        self.foot_body_ids = np.array([m.site_bodyid[i] for i in self.sole_site_ids])
        self.foot_weight = np.array([m.body_subtreemass[b] for b in self.foot_body_ids]) * GRAVITY
        self.q = np.zeros(self.pin_model.nq)
        self.v = np.zeros(self.pin_model.nv)
        self.ft_wrench = np.zeros((2, 6))
        self._noisy = any(getattr(config, name) > 0 for name in NOISE_FIELDS)
        self.imu = np.zeros(6)
        """The torso IMU's last sample through its model: gyro (rad/s), accelerometer (m/s^2), IMU frame."""
        self.kin = LegKinematics(m, names)
        self._ft_local = np.zeros((2, 6))  # the F/T readings (site frame) through their noise model
        self._fz_local = np.zeros(2)
        ft_site, sole_site = (np.array([m.site(s).id for s in ss]) for ss in (ANKLE_FT_SITES, FOOT_SITES))
        if not np.allclose(m.site_quat[ft_site], m.site_quat[sole_site]):
            raise ValueError("the ankle F/T and sole sites must have the same orientation")
        self._r_sole_ft = m.site_pos[ft_site] - m.site_pos[sole_site]  # (2, 3), foot frame
        self.base_kf: InvariantEKF | None = None
        """The invariant EKF (``base_estimator = "iekf"``)."""
        self.truth = GroundTruth()
        """The simulator's state when the last tick's torques were computed (metrics and tests only)."""
        self.wbc: WholeBodyController | None = None
        self.reference: WalkingReference | None = None
        self.last_controller_us = 0.0
        """Wall time of the last tick's controller (everything but ``mj_step``), µs."""
        self.last_step_us = 0.0
        """Wall time of the last tick's ``mj_step``, µs."""
        self.prepare_ahead = True
        """Spread the state-independent part of each MPC solve over the ticks before it
        (``MPCTracking.prepare_tick``; the results are identical either way). The env turns it off:
        its actions change the MPC weights at every solve, which would void the preparation."""
        self.reset(seed)

    # ------------------------------------------------------------------ episode
    def reset(self, seed: int = 0) -> None:
        """Standing keyframe, a fresh reference from the current CoM and feet, a fresh controller."""
        m, d = self.model, self.data
        mujoco.mj_resetDataKeyframe(m, d, m.key("stand").id)
        mujoco.mj_forward(m, d)
        self.rng = np.random.default_rng(seed)
        self.sensor_model = SensorModel(
            self.cfg.sensors, np.random.default_rng([seed, 1]), len(self.joint_names),
            (self.cfg.ft_noise_force, self.cfg.ft_noise_torque), (self.cfg.joint_noise_pos,
                                                                  self.cfg.joint_noise_vel))
        self.tick_count = 0
        if self.cfg.base_estimator == "iekf":
            self._reset_base_estimator()
        self.read_state()
        self.dyn.update(self.q, self.v)
        self.pose_nominal = self.q[7:][self.pose_idx]
        """The posture task's standing references (``pose_idx`` order), rad."""
        self.wbc = WholeBodyController(
            self.cfg.wbc, self.dyn, self.leg_idx, self.pose_idx, self.pose_nominal, self.tau_limit
        )
        self.wbc.R_waist_ref[:] = np.eye(3)
        self.neck_ref = self.q[7:][self.bridge.joints.neck_idx].copy()
        gait = self.cfg.gait if self.cfg.gait is not None else GaitConfig(n_steps=0)
        left, right = (
            FootPose.from_arrays(self.dyn.p_feet[i], yaw=yaw_of(self.dyn.R_feet[i])) for i in (LEFT, RIGHT)
        )
        self.reference = WalkingReference.from_gait(gait, left, right, self.dyn.x_c)
        self.sample = self.reference.sample(0.0)
        self._edges = self.cfg.base_estimator == "iekf" and self.reference.has_pivots
        self.plan_com_ref = self.sample.com_pva
        self.mpc = MPCTracking(self.cfg.mpc) if self.cfg.mpc is not None else None
        self.x_momentum = np.zeros(9)
        self.kf = None
        if self.cfg.momentum_estimator == "kf":
            self.kf = MomentumKF(MomentumKFConfig(mass=self.dyn.mass))
            self.kf.reset(self.dyn.x_c, self.dyn.h_g[0:3], self.dyn.h_g[3:6])
        self._prev_weight = self.sample.contact_weight.copy()
        self._ft_apex = np.zeros(2)  # each swing foot's F/T normal force while it rises (in the air)
        self._n_cmd = np.rint(np.array([gait.t_ss, gait.t_ds]) / CONTROL_DT).astype(int)
        self._t_nominal = (gait.t_ss, gait.t_ds)
        self._offset_cmd = np.zeros(2)
        self._com_cmd = 0.0
        self._current_cmd: tuple[int, int] | None = None
        self._posture_col = {self.joint_names[j]: i for i, j in enumerate(self.pose_idx)}
        self.pelvis_z0 = float(d.xpos[self.pelvis_id][2])
        self._snapshot_truth()
        self.diverged = False
        self.state = LoopState(self)
        """What the loop measured, estimated and commanded at its last tick (read-only views)."""
        self.last_command = Command()
        """The last :meth:`command` applied (the unmodified controller until then)."""

    # ------------------------------------------------------------------ the boundary
    def command(self, cmd: Command) -> None:
        """Apply ``cmd``: the only way the outside changes the planner, the MPC weights and the
        posture references. Timing, footholds and the CoM height offset are rounded to 1 ms, 1 mm and
        1 mm, and the reference is replanned only when the rounded values change; a ``landing`` cuts the
        swing in the air when it changes to one that is not None; an unknown posture joint raises
        ``ValueError`` listing the valid ones."""
        t_ss = self._t_nominal[0] if cmd.t_ss is None else cmd.t_ss
        t_ds = self._t_nominal[1] if cmd.t_ds is None else cmd.t_ds
        n_cmd = np.rint(np.array([t_ss, t_ds]) / CONTROL_DT).astype(int)
        offset = np.round(np.asarray(cmd.step_offset, dtype=float), 3)
        com = round(float(cmd.com_offset), 3)
        # the step in progress: (its phase, the rounded time), so that a held value reaches each new step
        current = None if cmd.t_ss_current is None else (self.sample.phase_index,
                                                         max(1, round(cmd.t_ss_current / CONTROL_DT)))
        changed = current is not None and current != self._current_cmd
        same = np.array_equal(n_cmd, self._n_cmd) and np.array_equal(offset, self._offset_cmd)
        if changed or not same or com != self._com_cmd:
            self.reference.replan(self.t, n_cmd[0] * CONTROL_DT, n_cmd[1] * CONTROL_DT, offset,
                                  retime_current=cmd.retime_swing,
                                  t_ss_current=None if current is None else current[1] * CONTROL_DT,
                                  com_offset=com)
            self._n_cmd = n_cmd
            self._offset_cmd = offset
            self._com_cmd = com
            self._current_cmd = current
        landing = cmd.landing
        if landing is not None and landing != self.last_command.landing:
            self.reference.cut_swing(self.t, landing.t_land, landing.foothold, landing.anchor)
        if self.mpc is not None:
            self.mpc.mpc.set_weights(**dict(zip(WEIGHT_GROUPS, cmd.mpc_weights)))
        ref = self.wbc.q_pose_ref
        ref[:] = self.pose_nominal
        for name, value in cmd.posture:
            if name not in self._posture_col:
                raise ValueError(f"Command.posture: unknown joint {name!r}; valid: {list(self._posture_col)}")
            ref[self._posture_col[name]] = value
        self.last_command = cmd

    def use_reference(self, wrap) -> None:
        """Replace the walking reference by ``wrap(reference)``: an object with its sampling interface
        (``sample``, ``revision``, ``schedule``...), e.g. an experiment's CoP circle about the standing
        pose (``eval.cop_circle``). Call it right after construction or :meth:`reset`."""
        self.reference = wrap(self.reference)
        self.state = LoopState(self)

    @property
    def commanded_timing(self) -> tuple[float, float]:
        """The (t_ss, t_ds) in force for the phases that start after now, rounded to 1 ms, s."""
        return float(self._n_cmd[0] * CONTROL_DT), float(self._n_cmd[1] * CONTROL_DT)

    @property
    def commanded_offset(self) -> np.ndarray:
        """The foothold offset in force, rounded to 1 mm, m (a copy)."""
        return self._offset_cmd.copy()

    @property
    def commanded_com_offset(self) -> float:
        """The CoM height offset in force (``Command.com_offset``), rounded to 1 mm, m."""
        return self._com_cmd

    @property
    def t(self) -> float:
        """Simulated time since reset, s."""
        return self.tick_count * CONTROL_DT

    # ------------------------------------------------------------------ sensing
    def read_state(self) -> bool:
        """Sensors and the base estimator -> pinocchio (q, v); ankle F/T -> ``ft_wrench``.
        Returns whether the state read is finite."""
        if self.base_kf is not None:
            return self._read_estimated()
        d, cfg, b = self.data, self.cfg, self.bridge
        finite = _read_sensors(
            d.qpos, d.qvel, d.sensordata, d.site_xmat, d.site_xpos, b.qadr0, b.dadr0, self.sens_pos,
            self.sens_vel, self.sens_ft_idx, self.ft_site_ids, self.sole_site_ids, self.foot_weight,
            cfg.ft_bias_force, self.q, self.v, self.ft_wrench,
        )
        self._read_imu(self.ft_wrench)
        if self._noisy:
            self._add_noise()
        return finite

    def _read_imu(self, ft: np.ndarray) -> None:
        """The IMU sample, and every sensor through its model (``ft``: the F/T wrenches read)."""
        sd, g, a = self.data.sensordata, self.gyro_adr, self.accel_adr
        self.imu[0:3] = sd[g : g + 3]
        self.imu[3:6] = sd[a : a + 3]
        self.sensor_model.read(self.imu, self.q[7:], self.v[6:], ft)

    def _read_raw(self) -> bool:
        """The encoders and the F/T readings (sensor frame) through their models, the IMU sample."""
        finite = _read_joints_ft(self.data.sensordata, self.sens_pos, self.sens_vel, self.sens_ft_idx, self.q,
                                 self.v, self._ft_local)
        self._read_imu(self._ft_local)
        # the site frame's z points up the leg: -f_z is the load
        self._ft_local[:, 2] -= self.cfg.ft_bias_force
        return finite

    def _reset_base_estimator(self) -> None:
        """A fresh invariant EKF at the start pose (the MJCF's ``stand`` keyframe, which defines the
        world frame: the robot starts there, upright, at rest, but not yet loaded -- it settles onto its
        feet in the first ticks, so the accelerometer cannot level it yet; the filter's prior allows
        ``BaseEstimatorConfig.init_rp``)."""
        self._read_raw()
        kin = self.kin
        kin.update(self.q[7:], self.v[6:])
        key = self.model.key("stand").qpos[self.bridge.qadr0 : self.bridge.qadr0 + 7]
        R_pel = np.zeros(9)
        mujoco.mju_quat2Mat(R_pel, key[3:7])
        R_pel = R_pel.reshape(3, 3)
        self.base_kf = InvariantEKF(self.cfg.estimator)
        self._edge_point = np.zeros((2, 2))  # per sole: the measured point (x in the sole), now and before
        self._edges = False  # set once the reference exists (reset)
        _normal_loads(self._ft_local, self.foot_weight, self._fz_local)
        self.base_kf.reset(R_pel @ kin.R_pi, key[0:3] + R_pel @ kin.p_pi, kin.f_imu, kin.JJt,
                           self._fz_local > self.cfg.estimator.contact_on)
        kf, sm = self.base_kf, self.sensor_model
        self._estimate_args = (  # every buffer of the fused kernel (all persist until the next reset)
            self.data.sensordata, self._imu_adr, self.sens_pos, self.sens_vel, self.sens_ft_idx,
            self.q, self.v,
            self._ft_local, self.imu, sm.bias, sm._sigma, sm._quantum, self.cfg.ft_bias_force,
            kin.start, kin.link_pos, kin.link_R, kin.link_axis, kin.link_jnt, kin.end_pos, kin.end_R,
            kin._o, kin._a,
            kin._p_end, kin._R_end, kin.f_imu, kin.JJt, kin.omega_rel, kin.pdot_pi, self.foot_weight,
            self._fz_local,
            kf.R, kf._vec, kf.bias, kf.P, kf.omega, kf._accel_prev, kf.contact, kf._par, kf._q, kf._n,
            kf._work,
            self._r_sole_ft, self.ft_wrench, self._edge_point)

    def _read_estimated(self) -> bool:
        """:meth:`read_state` with the invariant EKF: :meth:`_read_raw`, ``LegKinematics.update``,
        ``InvariantEKF.step`` and the base's pose and twist, fused into one compiled call. A sole that
        pivots on its front edge (the plan's pivot weight) is measured at that edge, which stays put, until
        its contact ends."""
        if self._edges:
            point, edge, contact = self._edge_point, self.sample.edge, self.base_kf.contact
            for f in (LEFT, RIGHT):
                if edge[f, 1] > 0.0:
                    point[f, 0] = 0.5 * FOOT_LENGTH
                elif not contact[f]:
                    point[f, 0] = 0.0
        return _estimate_tick(*self._estimate_args, self.sensor_model.normals())

    def _add_noise(self) -> None:
        """White noise on the ideal base estimate (SimConfig)."""
        cfg, rng = self.cfg, self.rng
        if cfg.base_noise_pos > 0:
            self.q[0:3] += rng.normal(0.0, cfg.base_noise_pos, 3)
        if cfg.base_noise_vel > 0:
            self.v[0:3] += rng.normal(0.0, cfg.base_noise_vel, 3)
        if cfg.base_noise_angvel > 0:
            self.v[3:6] += rng.normal(0.0, cfg.base_noise_angvel, 3)

    def measure_momentum(self) -> None:
        """``x_momentum = (c, l, k)``: CoM, linear momentum, angular momentum about the CoM (world),
        from the kinematics (pinocchio's centroidal map at the measured state) or the KF."""
        if self.kf is not None:
            self.x_momentum[:] = self.kf.x_hat[0:9]
        else:
            self.x_momentum[0:3] = self.dyn.x_c
            self.x_momentum[3:9] = self.dyn.h_g

    # ------------------------------------------------------------------ the loop
    def tick(self) -> None:
        """One 1 kHz control tick followed by one ``mj_step``."""
        d = self.data
        t0 = time.perf_counter_ns()
        if not self.read_state():  # a diverged simulation: nothing to control
            self.diverged = True
            return
        self.dyn.update(self.q, self.v)
        if self.kf is not None:
            self.kf.predict(self.ft_wrench, self.dyn.p_feet, CONTROL_DT)
            self.kf.update(self.dyn.x_c, self.dyn.h_g[0:3], self.dyn.h_g[3:6])
        cfg, reference, sample = self.cfg, self.reference, self.sample
        t = self.tick_count * CONTROL_DT  # self.t
        reference.sample(t, sample)
        if cfg.swing_from_measured and self._relocate_lifting_feet():
            reference.sample(t, sample)
        if cfg.early_touchdown and self._land_early_feet():
            reference.sample(t, sample)
        mpc = self.mpc
        if mpc is None:
            out = self.wbc.compute(sample, self.q[7:])
        else:
            if mpc.due(self.tick_count):
                self.measure_momentum()
                mpc.plan(t, self.x_momentum, reference)
            mpc.apply(t)
            out = self.wbc.compute(sample, self.q[7:], mpc.f_grf_d, mpc.com_ref)
            if self.prepare_ahead:
                mpc.prepare_tick(self.tick_count, reference)
        _write_ctrl(d.ctrl, self.motor_ids, out.tau, self.torque_idx, self.neck_ids, self.neck_ref)
        self.last_controller_us = (time.perf_counter_ns() - t0) * 1e-3
        self._apply_pushes()
        self._snapshot_truth()
        t1 = time.perf_counter_ns()
        mujoco.mj_step(self.model, d)
        self.last_step_us = (time.perf_counter_ns() - t1) * 1e-3
        self.tick_count += 1
        if _bad_step(d.qacc, d.warning.number, _BADQACC):
            self.diverged = True

    def _snapshot_truth(self) -> None:
        a, dv = self.bridge.qadr0, self.bridge.dadr0
        self.truth.qpos[:] = self.data.qpos[a : a + 7]
        self.truth.qvel[:] = self.data.qvel[dv : dv + 6]

    def ground_truth(self) -> GroundTruth:
        """:attr:`truth` completed with the robot's CoM and its velocity (MuJoCo's forward pass of the
        last step ran at the state the torques were computed for). For metrics, never the controller."""
        m, d, g = self.model, self.data, self.truth
        mujoco.mj_subtreeVel(m, d)
        g.com[:] = d.subtree_com[self.pelvis_id]
        g.com_vel[:] = d.subtree_linvel[self.pelvis_id]
        mujoco.mju_quat2Mat(g.R_base.reshape(9), g.qpos[3:7])
        return g

    def _relocate_lifting_feet(self) -> bool:
        """Relocate a stance foot whose lift-off transition has started (its contact weight left 1, or, with
        edge contacts, its CoP started for the front edge: the foot is still flat).
        Not on an MPC solve tick: the reference change would void the solve's preparation, done on
        the ticks before, and the solve tick would redo all of it (the paper's gait times are
        multiples of the MPC interval, so every lift-off transition starts on a solve tick); the
        relocation then waits one tick, the foot still bearing 99 % of its stance wrench."""
        s, prev = self.sample, self._prev_weight
        w = s.contact_weight
        if self.reference.has_pivots:
            edge = s.edge
            w = (min(w[0], 1.0 - edge[0, 0]), min(w[1], 1.0 - edge[1, 0]))
        if not (prev[0] >= 1.0 > w[0] or prev[1] >= 1.0 > w[1]):  # none starts (all ticks but ~1 a step)
            prev[:] = w
            return False
        solve_tick = self.mpc is not None and self.mpc.due(self.tick_count)
        moved = False
        for i in (LEFT, RIGHT):
            if self._prev_weight[i] >= 1.0 and w[i] < 1.0 and self.sample.contact[i]:
                if solve_tick:
                    continue  # the weight stays "1" for the next tick's test
                pose = FootPose.from_arrays(self.dyn.p_feet[i], rpy=matrix_rpy(self.dyn.R_feet[i]))
                moved |= self.reference.relocate_stance_foot(self.t, i, pose)
            self._prev_weight[i] = w[i]
        return moved

    def _land_early_feet(self) -> bool:
        """Stop a descending swing foot that measures contact above its planned height."""
        s = self.sample
        contact = s.contact.tolist()
        if contact[LEFT] and contact[RIGHT]:
            return False
        fz = self.ft_wrench[:, 2]
        landed = False
        for i in (LEFT, RIGHT):
            if contact[i]:
                continue
            if s.foot_vel[i, 2] >= 0.0:  # rising: the reading in the air (bias, noise) is the zero
                self._ft_apex[i] = fz[i]
            elif (fz[i] - self._ft_apex[i] > self.cfg.touchdown_force
                  and self.dyn.p_feet[i, 2] > s.foot_pos[i, 2]):
                landed |= self.reference.land_early(self.t, i, float(self.dyn.p_feet[i, 2]))
        return landed

    def _apply_pushes(self) -> None:
        f = self.data.xfrc_applied[self.torso_id]
        f[:] = 0.0
        if not self.cfg.pushes:
            return
        t = self.t
        for p in self.cfg.pushes:
            if p.t <= t < p.t + p.duration:
                f[0] += p.force[0]
                f[1] += p.force[1]

    def fell(self) -> bool:
        """Fallen: the pelvis dropped more than 0.35 m below its start height, or the torso tilted
        more than 45 degrees, or the simulation diverged."""
        d = self.data
        if self.diverged:
            return True
        if d.xpos[self.pelvis_id][2] < self.pelvis_z0 - 0.35:
            return True
        return cos_tilt(d.xmat[self.torso_id]) < math.cos(math.radians(45.0))


class GroundTruth:
    """The simulator's robot state at one tick (world frame): the pelvis's ``qpos`` (7, MuJoCo's
    layout) and ``qvel`` (6), its rotation ``R_base``, and the CoM ``com``, ``com_vel``."""

    def __init__(self) -> None:
        self.qpos = np.zeros(7)
        self.qvel = np.zeros(6)
        self.R_base = np.eye(3)
        self.com = np.zeros(3)
        self.com_vel = np.zeros(3)


def yaw_of(R: np.ndarray) -> float:
    """Heading (rotation about world z) of a rotation matrix, rad."""
    return math.atan2(R[1, 0], R[0, 0])


def run_closed_loop(
    config: SimConfig, seconds: float, seed: int = 0, frame_callback=None, frame_every: int = 33
) -> tuple[dict, Recorder, ClosedLoop]:
    """Run ``seconds`` of closed loop (stopping early on a fall) and return the rollout metrics,
    the per-tick log and the loop. ``frame_callback(loop)`` is called every ``frame_every`` ticks
    (video frames)."""
    return run_loop(ClosedLoop(config, seed), seconds, frame_callback, frame_every)


def run_loop(
    loop: ClosedLoop, seconds: float, frame_callback=None, frame_every: int = 33
) -> tuple[dict, Recorder, ClosedLoop]:
    """:func:`run_closed_loop` on an existing loop (e.g. with MPC weights changed after reset)."""
    check_range("run_closed_loop", "seconds", seconds, 0.0, 3600.0, "s", lo_open=True)
    n = int(round(seconds / CONTROL_DT))
    rec = Recorder(n, len(TORQUE_JOINTS))
    fall_time = None
    wall0 = time.perf_counter()
    for k in range(n):
        loop.tick()
        rec.record(loop.state, loop.ground_truth())
        if frame_callback is not None and k % frame_every == 0:
            frame_callback(loop)
        if loop.fell():
            fall_time = loop.t
            break
    wall = time.perf_counter() - wall0
    metrics = rollout_metrics(rec, fall_time is not None, fall_time, wall, loop.tau_limit[loop.torque_idx])
    return metrics, rec, loop


_BADQACC = int(mujoco.mjtWarning.mjWARN_BADQACC)

NOISE_FIELDS = ("base_noise_pos", "base_noise_vel", "base_noise_angvel")
"""The white-noise settings of :class:`SimConfig` on the ideal base estimate."""


@kernel
def _read_sensors(qpos, qvel, sensordata, site_xmat, site_xpos, qadr0, dadr0, sens_pos, sens_vel, sens_ft_idx,
                  ft_site_ids, sole_site_ids, foot_weight, bias, q, v, ft_wrench):  # pragma: no cover
    """:meth:`ClosedLoop.read_state` without the noise: the ideal base estimator (MuJoCo's free joint,
    ``(w, x, y, z)`` quaternion and world linear velocity, to pinocchio's ``(x, y, z, w)`` and local
    velocity), the encoders, and the ankle F/T (force the shank side exerts on the foot, site frame)
    turned into the ground reaction wrench on the foot at the sole centre, world frame, neglecting the
    foot's inertia but not its weight: ``f_ground = -f_ankle - m_foot g``, ``tau_ground = -(t_ankle +
    r x f_ankle)``, ``r = p_ankle - p_sole``; ``bias`` is added to the normal forces (the F/T calibration
    error). Returns whether ``q`` and
    ``v`` are finite."""
    a, dv = qadr0, dadr0
    w, x, y, z = qpos[a + 3], qpos[a + 4], qpos[a + 5], qpos[a + 6]
    for k in range(3):
        q[k] = qpos[a + k]
        q[3 + k] = qpos[a + 4 + k]
    q[6] = w
    # R(quat), unit quaternion; v_local = R^T v_world
    R = np.empty((3, 3))
    R[0, 0], R[0, 1], R[0, 2] = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)
    R[1, 0], R[1, 1], R[1, 2] = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)
    R[2, 0], R[2, 1], R[2, 2] = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
    for k in range(3):
        v[k] = R[0, k] * qvel[dv] + R[1, k] * qvel[dv + 1] + R[2, k] * qvel[dv + 2]
        v[3 + k] = qvel[dv + 3 + k]
    for j in range(sens_pos.shape[0]):
        q[7 + j] = sensordata[sens_pos[j]]
        v[6 + j] = sensordata[sens_vel[j]]
    for f in range(2):
        Rs = site_xmat[ft_site_ids[f]]  # row-major 3 x 3
        fw = np.empty(3)
        tw = np.empty(3)
        for i in range(3):
            sf = 0.0
            st = 0.0
            for k in range(3):
                sf += Rs[3 * i + k] * sensordata[sens_ft_idx[6 * f + k]]
                st += Rs[3 * i + k] * sensordata[sens_ft_idx[6 * f + 3 + k]]
            fw[i] = sf
            tw[i] = st
        pa = site_xpos[ft_site_ids[f]]
        ps = site_xpos[sole_site_ids[f]]
        r0, r1, r2 = pa[0] - ps[0], pa[1] - ps[1], pa[2] - ps[2]
        ft_wrench[f, 0] = -fw[0]
        ft_wrench[f, 1] = -fw[1]
        ft_wrench[f, 2] = -fw[2] + foot_weight[f] + bias
        ft_wrench[f, 3] = -(tw[0] + r1 * fw[2] - r2 * fw[1])
        ft_wrench[f, 4] = -(tw[1] + r2 * fw[0] - r0 * fw[2])
        ft_wrench[f, 5] = -(tw[2] + r0 * fw[1] - r1 * fw[0])
    acc = 0.0  # NaN or inf anywhere makes the sum non-finite
    for k in range(q.shape[0]):
        acc += q[k]
    for k in range(v.shape[0]):
        acc += v[k]
    return np.isfinite(acc)


@kernel
def _read_joints_ft(sensordata, sens_pos, sens_vel, sens_ft_idx, q, v, ft_local):  # pragma: no cover
    """The encoders into ``q[7:]``, ``v[6:]``; the ankle F/T readings (force, torque the shank side
    exerts on the foot, site frame) into ``ft_local`` (2, 6). Returns whether they are finite."""
    acc = 0.0
    for j in range(sens_pos.shape[0]):
        q[7 + j] = sensordata[sens_pos[j]]
        v[6 + j] = sensordata[sens_vel[j]]
        acc += q[7 + j] + v[6 + j]
    for f in range(2):
        for k in range(6):
            ft_local[f, k] = sensordata[sens_ft_idx[6 * f + k]]
            acc += ft_local[f, k]
    return np.isfinite(acc)


@kernel
def _estimate_tick(sensordata, imu_adr, sens_pos, sens_vel, sens_ft_idx, q, v, ft_local, imu, s_bias, s_sigma,
                   quantum, ft_bias, start, link_pos, link_R, link_axis, link_jnt, end_pos, end_R, o,
                   a, p_end, R_end,
                   f_imu, JJt, omega_rel, pdot_pi, foot_weight, fz, R, vec, bias, P, omega, accel_prev,
                   contact, par,
                   qn, nn, work, r_sole_ft, ft_wrench, edge_point, s_z):  # pragma: no cover
    """:meth:`ClosedLoop._read_estimated`. Returns whether the readings and the estimate are finite.
    ``edge_point`` (2, 2): each sole's measured point, ``x`` along the sole from its centre (the front
    edge while it pivots), now and at the last tick; a sole in contact whose point moves has its contact
    point ``d_i`` moved with it (the sole frame from the kinematics and the filter's orientation)."""
    finite = _read_joints_ft(sensordata, sens_pos, sens_vel, sens_ft_idx, q, v, ft_local)
    for k in range(3):
        imu[k] = sensordata[imu_adr[0] + k]
        imu[3 + k] = sensordata[imu_adr[1] + k]
    _apply_sensor_models(imu, q[7:], v[6:], ft_local, s_bias, s_sigma, s_z, quantum)
    for f in range(2):
        ft_local[f, 2] -= ft_bias
    _chains(q[7:], v[6:], start, link_pos, link_R, link_axis, link_jnt, end_pos, end_R, o, a, p_end,
            R_end, f_imu,
            JJt, omega_rel, pdot_pi)
    Rpi = R_end[0]
    for f in range(2):
        x, x_prev = edge_point[f, 0], edge_point[f, 1]
        if x != 0.0 or x_prev != 0.0:
            Rs = R_end[1 + f]
            ax = np.empty(3)  # the sole's x axis in the IMU frame
            for i in range(3):
                ax[i] = Rpi[0, i] * Rs[0, 0] + Rpi[1, i] * Rs[1, 0] + Rpi[2, i] * Rs[2, 0]
                f_imu[f, i] += x * ax[i]
            if x != x_prev and contact[f]:
                d = matvec(R, ax)
                for i in range(3):
                    vec[2 + f, i] += (x - x_prev) * d[i]
            edge_point[f, 1] = x
    _normal_loads(ft_local, foot_weight, fz)
    rock = np.empty(2)  # each sole's angular speed: the pelvis's (gyro, kinematics) plus its leg's joints
    for f in range(2):
        w = np.empty(3)
        for i in range(3):
            w[i] = Rpi[i, 0] * omega[0] + Rpi[i, 1] * omega[1] + Rpi[i, 2] * omega[2] - omega_rel[i]
        for k in range(start[f + 1], start[f + 2]):
            j = link_jnt[k]
            if j >= 0:
                for i in range(3):
                    w[i] += a[k, i] * v[6 + j]
        rock[f] = np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    _filter_step(R, vec, bias, P, omega, accel_prev, contact, par, qn, nn, work, imu[0:3], imu[3:6],
                 f_imu, JJt, fz,
                 rock)
    _estimated_base(R, vec[0], vec[1], omega, imu[3:6], bias, par[0], R_end[0], p_end[0], omega_rel, pdot_pi,
                    R_end[1:3], r_sole_ft, ft_local, foot_weight, q, v, ft_wrench)
    return finite and np.isfinite(P[0, 0])


@kernel
def _normal_loads(ft_local, foot_weight, fz):  # pragma: no cover
    """Each sole's normal load from its F/T reading, the foot taken as level (the contact detector's
    input; the reading is minus the ground's push up the leg, the foot's weight hangs below it), N."""
    for f in range(2):
        fz[f] = -ft_local[f, 2] + foot_weight[f]


@kernel
def _estimated_base(R_k, v_k, p_k, omega, accel, bias, dt, R_pi, p_pi, omega_rel, pdot_pi, R_ps, r_sole_ft,
                    ft_local, foot_weight, q, v, ft_wrench):  # pragma: no cover
    """The pelvis (pinocchio's free flyer) from the IMU's estimate and the kinematics, and the F/T
    readings as ground wrenches at the soles in the world frame (with the estimated orientation).

    The filter's estimate is of the state the sensors sampled, one tick before the torques act; the
    IMU's part is carried one tick ahead with the latest sample (as the filter's next prediction),
    the kinematics stay at the encoders' sample (as with the ideal estimator); ``omega`` is the filter's
    angular velocity (the low-passed, bias-corrected gyro)::

        R_imu = R_k Exp(omega dt)   v_imu = v_k + (R_k (accel - b_a) + g) dt   p_imu = p_k + v_imu dt
        R = R_imu R_pi^T     p = p_imu - R p_pi     omega_pelvis = R_pi omega - omega_rel (pelvis frame)
        v_world = v_imu - (R omega_pelvis) x (R p_pi) - R pdot_pi

    and, as :func:`_read_sensors` does with the true frames, ``f_ground = -R_s f - m_foot g``,
    ``tau_ground = -(R_s tau + r x R_s f)``, ``r = R_s (p_ft - p_sole)``."""
    w_imu = omega
    a_world = matvec(R_k, accel - bias[3:6])
    a_world[2] -= GRAVITY
    v_imu = v_k + a_world * dt
    p_imu = p_k + v_imu * dt
    E = exp_so3(w_imu * dt)[0]
    R_imu = matmul(R_k, E)
    R = matmul(R_imu, np.ascontiguousarray(R_pi.T))
    rp = matvec(R, p_pi)
    w_local = matvec(R_pi, w_imu) - omega_rel
    w_world = matvec(R, w_local)
    v_world = v_imu - np.cross(w_world, rp) - matvec(R, pdot_pi)
    v_local = matvec(np.ascontiguousarray(R.T), v_world)
    for k in range(3):
        q[k] = p_imu[k] - rp[k]
        v[k] = v_local[k]
        v[3 + k] = w_local[k]
    # rotation -> quaternion (x, y, z, w), Shepperd's method
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        qw, qx, qy, qz = 0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        qw, qx, qy, qz = (R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        qw, qx, qy, qz = (R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        qw, qx, qy, qz = (R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s
    q[3], q[4], q[5], q[6] = qx, qy, qz, qw
    for f in range(2):
        Rs = matmul(R, R_ps[f])
        fw = matvec(Rs, ft_local[f, 0:3])
        tw = matvec(Rs, ft_local[f, 3:6])
        r = matvec(Rs, r_sole_ft[f])
        ft_wrench[f, 0] = -fw[0]
        ft_wrench[f, 1] = -fw[1]
        ft_wrench[f, 2] = -fw[2] + foot_weight[f]
        ft_wrench[f, 3] = -(tw[0] + r[1] * fw[2] - r[2] * fw[1])
        ft_wrench[f, 4] = -(tw[1] + r[2] * fw[0] - r[0] * fw[2])
        ft_wrench[f, 5] = -(tw[2] + r[0] * fw[1] - r[1] * fw[0])


@kernel
def _write_ctrl(ctrl, motor_ids, tau, torque_idx, neck_ids, neck_ref):  # pragma: no cover
    """The tick's actuator commands: the WBC's torques on the torque motors, the neck's position
    references on its servos."""
    for i in range(motor_ids.shape[0]):
        ctrl[motor_ids[i]] = tau[torque_idx[i]]
    for i in range(neck_ids.shape[0]):
        ctrl[neck_ids[i]] = neck_ref[i]


@kernel
def _bad_step(qacc, warnings, badqacc):  # pragma: no cover
    """Whether ``mj_step`` diverged: a non-finite acceleration or a bad-qacc warning."""
    for x in qacc:
        if not np.isfinite(x):
            return True
    return warnings[badqacc] > 0
