"""The closed loop's typed boundary: :class:`Command` is everything the outside sets on it, and
:class:`LoopState` everything it reads from it.

The env, the rules (:mod:`toro_gym.rules`), the metrics and the evaluation scripts talk to
:class:`toro_gym.sim.ClosedLoop` through these two types only:

    cmd = Command(t_ss=0.75, step_offset=(0.02, 0.0), mpc_weights=(1, 10, 1, 1, 1))
    loop.command(cmd)      # the only writer into the planner, the MPC weights and the posture task
    loop.tick()
    s = loop.state         # what the controller measured, estimated and commanded at that tick
    s.dcm - s.plan.dcm     # the DCM error, with the controller's b

A default ``Command()`` is the unmodified controller: the gait's own timing, no foothold offset,
the MPC's own weights, the standing posture.

``LoopState`` holds no ground truth: the base state, CoM, DCM, momentum and the torso's orientation
are the controller's estimates from its sensors (through ``SimConfig.base_estimator``); the sole
wrenches are the ankle F/T sensors'. What the simulator knows and the robot does not (the true pose,
the terrain) stays on the simulator's side, for the metrics, the reward and the termination check.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from toro_gym._validate import check_range
from toro_gym.constants import CONTACT_FZ, TORQUE_JOINTS
from toro_gym.control.mpc import WEIGHT_GROUPS
from toro_gym.planning.footsteps import SS

MAX_PHASE_TIME = 10.0
"""Largest single- or double-support time a command may set, s."""
MAX_STEP_OFFSET = 0.5
"""Largest foothold offset a command may set per axis, m."""
MAX_COM_OFFSET = 0.1
"""Largest CoM height offset a command may set either way, m."""


@dataclass(frozen=True)
class Landing:
    """Put the swing foot in the air down early (``WalkingReference.cut_swing``): it lands at ``t_land``
    (s, simulated time) on ``foothold`` ((x, y), m, world; the step's planned height and orientation),
    each coordinate along one quintic from its current value, rate and second rate, so the foot stays
    C^2; the single support ends then and every later phase moves with it. ``anchor`` = (CoM, DCM)
    (m, world; the measured state): the horizontal reference restarts from it (a capture step, see
    :meth:`LoopState.capture_foothold`); None: from the plan's own state. The planner refuses (and
    nothing changes) unless a swing is in the air, not cut already, and ``t_land`` is after now and
    before its planned touchdown. Not in the paper."""

    t_land: float
    foothold: tuple[float, float]
    anchor: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None

    def __post_init__(self) -> None:
        o = "Landing"
        check_range(o, "t_land", self.t_land, 0.0, 1e4, "s", lo_open=True)
        if len(self.foothold) != 2 or not all(math.isfinite(x) for x in self.foothold):
            raise ValueError(f"{o}.foothold = {self.foothold!r}: must be (x, y), 2 finite numbers, m")
        if self.anchor is not None and (len(self.anchor) != 2 or any(
                len(a) != 3 or not all(math.isfinite(x) for x in a) for a in self.anchor)):
            raise ValueError(f"{o}.anchor = {self.anchor!r}: must be (CoM, DCM), two finite 3-vectors, m")


class StepPlan(NamedTuple):
    """One step of the walking plan in force: ``foot`` (``LEFT`` / ``RIGHT``) swings from ``lift_off`` to
    ``touchdown`` (s) onto ``foothold`` while the other foot stands on ``stance`` ((x, y, z), m, world)."""

    index: int
    """The step's index in the plan."""
    foot: int
    lift_off: float
    touchdown: float
    foothold: tuple[float, float, float]
    stance: tuple[float, float, float]


@dataclass(frozen=True)
class Command:
    """What the outside sets on the closed loop, applied by ``ClosedLoop.command`` (all at once).

    Timing, footholds and the CoM height offset are rounded (1 ms, 1 mm, 1 mm) and replan the walking
    reference only when the rounded values change (``WalkingReference.replan``: every phase that starts
    after now; the footholds of the steps that have not landed; the DCM tail from now). The MPC weights
    apply from its next solve; the posture references at the next tick.
    """

    t_ss: float | None = None
    """Single-support time of the phases that start after now, s; None: the gait's."""
    t_ds: float | None = None
    """Double-support time of the phases that start after now, s; None: the gait's."""
    step_offset: tuple[float, float] = (0.0, 0.0)
    """(forward, left) offset of the footholds of the steps that have not landed, in each step's
    heading frame, from the nominal plan, m."""
    com_offset: float = 0.0
    """Offset of the plan's CoM height (the VRP's ``Delta z`` above the feet) from the gait's, m, in
    force from now on: the DCM tail is re-solved from the current state, so the CoM reference moves to
    the new height C^2 (``WalkingReference.replan(com_offset=...)``); |value| <= ``MAX_COM_OFFSET``."""
    retime_swing: bool = False
    """``t_ss`` also re-times the swing in the air (``WalkingReference.replan(retime_current=True)``)."""
    t_ss_current: float | None = None
    """Single-support time of the step in progress, s: its touchdown moves to lift-off + this (no
    sooner than 0.15 s from now), the swing in the air re-timed along its path
    (``WalkingReference.replan(t_ss_current=...)``); applied again to each new step while it is set.
    None: the step in progress keeps its touchdown (unless ``retime_swing``)."""
    mpc_weights: tuple[float, ...] = (1.0,) * len(WEIGHT_GROUPS)
    """Multipliers of the MPC weight groups, in ``WEIGHT_GROUPS`` order (1 = the config's weight)."""
    posture: tuple[tuple[str, float], ...] = ()
    """(joint name, reference, rad) pairs of the posture task; every posture joint not named keeps its
    standing reference."""
    landing: Landing | None = None
    """Put the swing foot in the air down early (:class:`Landing`), once: the planner acts when the
    value changes to one that is not None."""

    def __post_init__(self) -> None:
        o = "Command"
        for name in ("t_ss", "t_ds", "t_ss_current"):
            value = getattr(self, name)
            if value is not None:
                check_range(o, name, value, 0.0, MAX_PHASE_TIME, "s", lo_open=True)
        if len(self.step_offset) != 2:
            raise ValueError(f"{o}.step_offset = {self.step_offset!r}: must be (forward, left), 2 numbers")
        for i, value in enumerate(self.step_offset):
            check_range(o, f"step_offset[{i}]", value, -MAX_STEP_OFFSET, MAX_STEP_OFFSET, "m")
        check_range(o, "com_offset", self.com_offset, -MAX_COM_OFFSET, MAX_COM_OFFSET, "m")
        if len(self.mpc_weights) != len(WEIGHT_GROUPS):
            raise ValueError(f"{o}.mpc_weights = {self.mpc_weights!r}: must have one multiplier per weight "
                             f"group {WEIGHT_GROUPS}")
        for group, value in zip(WEIGHT_GROUPS, self.mpc_weights):
            check_range(o, f"mpc_weights[{group!r}]", value, 0.0, 1e6, lo_open=group == "effort")
        if self.landing is not None and not isinstance(self.landing, Landing):
            raise ValueError(f"{o}.landing = {self.landing!r}: must be a Landing or None")
        for pair in self.posture:
            if len(pair) != 2 or not isinstance(pair[0], str):
                raise ValueError(f"{o}.posture: {pair!r} must be a (joint name, reference) pair")
            check_range(o, f"posture[{pair[0]!r}]", pair[1], -math.pi, math.pi, "rad")


def _readonly(a: np.ndarray) -> np.ndarray:
    """A read-only view of ``a`` (it follows ``a``'s updates)."""
    v = a.view()
    v.flags.writeable = False
    return v


def _live(owner: str, attr: str, doc: str) -> property:
    """A read-only property forwarding ``self.<owner>.<attr>`` (a value the stages overwrite each tick)."""
    return property(lambda self: getattr(getattr(self, owner), attr), doc=doc)


def _derived(group: str, name: str, doc: str) -> property:
    """A read-only view of the derived array ``name`` of ``group`` (``"sums"``: cheap arithmetic on the
    stages' outputs; ``"kinematics"``: read from pinocchio), computed at most once per tick."""
    return property(lambda self: self._refresh(group)[name], doc=doc)


class LoopState:
    """What the closed loop measured, estimated and commanded at its last tick.

    Built by ``ClosedLoop.reset``; the arrays are read-only views of the stages' own buffers, valid
    until the next tick (copy one to keep it); the derived quantities are computed at most once per
    tick, when first read. Frames: world unless named; feet indexed ``LEFT = 0``, ``RIGHT = 1``.

    Static (the robot and the episode):
        ``joint_names`` (the joint vector's order), ``joint_range`` (nj, 2) rad, ``tau_limit`` (nj,) the
        actuators' torque limits, N m (inf for a joint without a motor), ``torque_idx`` (the
        ``TORQUE_JOINTS``' indices into the joint vector), ``b`` (the DCM time constant
        ``sqrt(Delta z / g)`` of the controller, s), ``mass`` (the controller's model, kg),
        ``k_pose`` (the posture task's stiffness, N m/rad), ``posture_joints``, ``posture_nominal``
        (their standing references, rad), ``plan_duration`` s, ``walk_window`` (the nominal plan's
        first lift-off and the start of its final double support, s).

    Per tick:
        ``t``, ``tick``; ``q``, ``v`` (the measured state: base estimate and encoders, pinocchio's
        layout); ``com_pos``, ``com_vel``, ``momentum`` (6: linear, angular about the CoM)
        and ``dcm = com_pos + b com_vel`` (eq. (1)); ``wrench`` (2, 6) the sole wrenches from the
        ankle F/T, ``contact_measured`` (F/T normal force above ``CONTACT_FZ``); ``q_joints``;
        ``feet_pos``, ``feet_R``, ``feet_twist`` (the soles, from the kinematics); ``R_waist``;
        ``R_torso``, ``omega_torso`` (the torso's orientation and angular velocity), ``gyro``, ``accel``
        (the torso IMU's latest sample through its sensor model, IMU frame), ``base_contact`` (the base
        estimator's F/T contact estimate; False under the ideal estimator); ``joint_axes`` (nj, 3);
        ``plan`` (the planner's
        ``ReferenceSample``: its CoM, DCM, VRP, feet, ``contact`` and ``contact_weight``, ``phase``),
        ``single_support``, ``steps`` (the plan's :class:`StepPlan` records, rebuilt when it changes);
        ``com_ref`` (3, 3) the CoM position, velocity and acceleration the WBC
        tracked (the MPC's, else the plan's), ``f_grf_d`` (2, 6) the MPC's wrenches (zeros without
        it); the WBC's ``tau`` (joint order), ``f_grf``, ``qp_nonoptimal``, ``clipped``;
        ``controller_us``, ``qp_us``.

    Queries of the plan in force: :meth:`vrp_path`, :meth:`nominal_vrp_knots`,
    :meth:`capture_foothold`.
    """

    def __init__(self, loop) -> None:
        dyn, wbc, sample = loop.dyn, loop.wbc, loop.sample
        self._loop = loop
        self._dyn = dyn
        self._wbc_out = wbc.out
        self._qp = wbc.qp
        self._reference = loop.reference
        m = loop.model
        self.joint_names: tuple[str, ...] = tuple(loop.joint_names)
        self.joint_range = _readonly(np.array([m.jnt_range[m.joint(n).id] for n in self.joint_names]))
        self.tau_limit = _readonly(loop.tau_limit)
        self.torque_idx = _readonly(np.array([self.joint_names.index(n) for n in TORQUE_JOINTS]))
        self.b = float(wbc.b)
        self.mass = float(dyn.mass)
        self.k_pose = float(wbc.cfg.k_pose)
        self.posture_joints: tuple[str, ...] = tuple(self.joint_names[i] for i in loop.pose_idx)
        self.posture_nominal = _readonly(loop.pose_nominal)
        self.plan_duration = float(loop.reference.duration)
        sched = loop.reference.schedule
        self.walk_window = (sched.starts[1], sched.starts[-1]) if sched.n_phases > 1 else (0.0, 0.0)
        self.com_pos = _readonly(dyn.x_c)
        self.com_vel = _readonly(dyn.xd_c)
        self.momentum = _readonly(dyn.h_g)
        self.wrench = _readonly(loop.ft_wrench)
        self.q = _readonly(loop.q)
        self.v = _readonly(loop.v)
        self.q_joints = _readonly(loop.q[7:])
        self.feet_pos = _readonly(dyn.p_feet)
        self.feet_R = _readonly(dyn.R_feet)
        self.feet_twist = _readonly(dyn.nu_feet)
        self.R_waist = _readonly(dyn.R_c)
        self.gyro = _readonly(loop.imu[0:3])
        self.accel = _readonly(loop.imu[3:6])
        kf = loop.base_kf
        self.base_contact = _readonly(kf.contact if kf is not None else np.zeros(2, dtype=bool))
        self.plan = sample
        mpc = loop.mpc
        self.com_ref = _readonly(mpc.com_ref if mpc is not None else loop.plan_com_ref)
        self.f_grf_d = _readonly(mpc.f_grf_d if mpc is not None else np.zeros((2, 6)))
        self.tau = _readonly(wbc.out.tau)
        self.f_grf = _readonly(wbc.out.f_grf)
        self._dcm = np.zeros(3)
        self._contact = np.zeros(2, dtype=bool)
        self._R_torso = np.eye(3)
        self._omega_torso = np.zeros(3)
        self._axes = np.zeros((len(self.joint_names), 3))
        self._views = {
            "sums": {"dcm": _readonly(self._dcm), "contact": _readonly(self._contact)},
            "kinematics": {"R_torso": _readonly(self._R_torso), "omega_torso": _readonly(self._omega_torso),
                           "axes": _readonly(self._axes)},
        }
        self._tick_of = dict.fromkeys(self._views, -1)  # the tick each group was last computed for
        self._steps: tuple[StepPlan, ...] = ()
        self._steps_revision = -1
        self._torso_joint = loop.pin_model.getJointId("torso_yaw")
        self._axis_cols = 6 + np.arange(len(self.joint_names))

    t = _live("_loop", "t", "Simulated time, s (after the last tick's step).")
    tick = _live("_loop", "tick_count", "Ticks run since reset.")
    qp_nonoptimal = _live("_wbc_out", "qp_nonoptimal", "The last tick's contact QP was not solved optimally.")
    qp_us = _live("_qp", "solve_time_us", "Wall time of the last tick's contact-QP solve, µs.")
    clipped = _live("_wbc_out", "clipped", "Joints whose torque hit its limit at the last tick.")
    controller_us = _live("_loop", "last_controller_us",
                          "Wall time of the last tick's controller (everything but ``mj_step``), µs.")

    @property
    def single_support(self) -> bool:
        """The plan is in single support."""
        return bool(self._reference.schedule.kinds[self.plan.phase_index] == SS)

    @property
    def steps(self) -> tuple[StepPlan, ...]:
        """Every single support of the plan in force, in time order (:class:`StepPlan`)."""
        ref = self._reference
        if self._steps_revision != ref.revision:
            plan = ref.plan
            self._steps = tuple(
                StepPlan(k, int(step.foot), float(lift_off), float(touchdown),
                         tuple(float(x) for x in step.pose.pos),
                         tuple(float(x) for x in plan.feet_before(k)[1 - step.foot].pos))
                for lift_off, touchdown, k in ref.single_support_intervals()
                for step in (plan.steps[k],))
            self._steps_revision = ref.revision
        return self._steps

    def vrp_path(self, times: np.ndarray) -> np.ndarray:
        """The plan's VRP at ``times`` (s), (n, 3), m (the plan in force now, replans included)."""
        return self._reference.sample_many(times)["vrp"]

    def nominal_vrp_knots(self) -> tuple[np.ndarray, np.ndarray]:
        """``(times, values (K, 3))`` of the VRP that the plan's footholds and timing give without the
        replans' transients (``WalkingReference.nominal_vrp_knots``)."""
        return self._reference.nominal_vrp_knots

    def capture_foothold(self, t_land: float, anchor: tuple[np.ndarray, np.ndarray],
                         target_xy: np.ndarray) -> np.ndarray:
        """Where a :class:`Landing` at ``t_land`` with ``anchor`` (measured CoM, DCM) should put the swing
        foot so that the new plan needs no new VRP transient (``WalkingReference.capture_foothold``),
        world (x, y), m; ``target_xy`` if the swing cannot be cut."""
        return self._reference.capture_foothold(self.t, t_land, anchor, target_xy)

    def _refresh(self, group: str) -> dict[str, np.ndarray]:
        """The read-only views of ``group``, computed first if this tick has not yet."""
        tick = self._loop.tick_count
        if self._tick_of[group] != tick:
            dyn = self._dyn
            if group == "sums":
                np.multiply(dyn.xd_c, self.b, out=self._dcm)
                self._dcm += dyn.x_c
                np.greater(self.wrench[:, 2], CONTACT_FZ, out=self._contact)
            else:
                data = dyn.data
                self._R_torso[:] = data.oMi[self._torso_joint].rotation
                np.dot(self._R_torso, data.v[self._torso_joint].angular, out=self._omega_torso)
                self._axes[:] = data.J[3:6, self._axis_cols].T
            self._tick_of[group] = tick
        return self._views[group]

    dcm = _derived("sums", "dcm", "``xi = x_c + b xdot_c`` (paper eq. (1)), m.")
    contact_measured = _derived("sums", "contact",
                                "(2,) bool: the sole's F/T normal force is above ``CONTACT_FZ``.")
    R_torso = _derived("kinematics", "R_torso",
                       "(3, 3) the torso's orientation (the kinematics at the measured state).")
    omega_torso = _derived("kinematics", "omega_torso", "(3,) the torso's angular velocity, rad/s.")
    joint_axes = _derived("kinematics", "axes",
                          "(nj, 3) every joint's axis (the kinematics at the measured state).")


def offset_posture(state: LoopState, cmd: Command, joints: tuple[str, ...], offsets: np.ndarray) -> Command:
    """``cmd`` with each of ``joints``' posture reference moved by its ``offsets`` entry (rad) from the
    reference ``cmd`` already sets for it (else the standing one), kept within the joint's range. All
    offsets zero: ``cmd`` itself."""
    if not np.any(offsets):
        return cmd
    ref = dict(cmd.posture)
    moved = []
    for name, off in zip(joints, offsets):
        base = ref.get(name, float(state.posture_nominal[state.posture_joints.index(name)]))
        lo, hi = state.joint_range[state.joint_names.index(name)]
        moved.append((name, float(min(hi, max(lo, base + float(off))))))
    kept = tuple(pair for pair in cmd.posture if pair[0] not in joints)
    return replace(cmd, posture=(*kept, *moved))
