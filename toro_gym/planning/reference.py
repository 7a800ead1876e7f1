"""The composed walking reference: footsteps -> VRP waypoints -> DCM / CoM, swing feet, contacts.

**VRP waypoints** (paper Section II-A). A foot pose maps to the VRP point ``(x, y, z + dz)``, ``dz =
GaitConfig.com_height``, the same ``Delta z`` as in ``b = sqrt(Delta z / g)`` (the DCM's vertical
dynamics then hold the CoM ``dz`` above the feet). The nominal VRP knots are::

    t = 0                       x0 (the initial CoM: the reference starts at rest there)
    lift-off of step k          stance foot of step k      \\  stationary over the stance
    touchdown of step k         stance foot of step k      /  foot during SS_k
    (DS_k: linear from the stance foot of step k to that of step k + 1)
    t_fs + t_final / 2          v_f  (midpoint of the final feet; t_fs = start of DS_final)
    t_end                       v_f

plus two extra waypoints whose values are solved for (``dcm.anchored_solution``):

* the standing-to-walking waypoint at ``t_init / 2`` (inserted after the first waypoint, the
  paper's extra VRP waypoint), chosen so that ``xi(0) = x0``. With ``v(0) = x0`` this starts the
  CoM exactly at rest: ``xdot(0) = (xi - x)/b = 0`` and ``xddot(0) = (x - v)/b^2 = 0``;
* a rest waypoint at ``t_fs + 3 t_final / 4`` chosen so that ``x(t_end) = v_f``. With the terminal
  DCM ``xi(t_end) = v_f`` (the paper's terminal constraint) the CoM is then exactly at rest at
  the end, so clamping ``t > t_end`` to the final standing state is continuous.

In single support the VRP is stationary over the stance foot and in the double support between
steps it is linear; the initial and final double supports carry the two extra waypoints (two
linear pieces each, three for the final one). The CoM z reference follows the VRP z (the 3D DCM
of the paper): ``dz`` above the feet on flat ground (from the initial CoM height, which the default
``dz``, the standing robot's, matches to a millimetre).

**Replanning** (``WalkingReference.replan``): the single- and double-support times of every phase
that starts after ``t_now`` change; the current phase keeps its timing, so the swing foot (and
the contact schedule up to the next phase) cannot jump. The footholds of the steps that have not
landed move by an offset (forward, left) from the nominal plan, with the VRP waypoints over them;
a swing in the air is retargeted by a min-jerk correction of its horizontal path (the paper's
planner keeps the footsteps fixed; an offset is how a push is caught by stepping). The part of
the reference before
``t_now`` is kept. From ``t_now`` on, the nominal VRP of the new timing is re-anchored exactly
like the standing-to-walking transition, at the current state instead of at rest:

* first knot at ``t_now`` with the current VRP ``v(t_now)``  -> CoM acceleration continuous
  (if an earlier replan's waypoint is still active, that offset from the nominal VRP fades out
  linearly over ``[t_now, t_now + tau_r]``),
* CoM integrated forward from the current ``x(t_now)``        -> CoM position continuous,
* an extra waypoint at ``t_now + tau_r`` (the VRP returns to the nominal one at
  ``t_now + 2 tau_r``) solved so that ``xi(t_now)`` equals the current DCM
  -> CoM velocity continuous (``xdot = (xi - x)/b``) and DCM continuous,
* the rest waypoint solved again so the CoM still ends at rest.

With ``retime_current`` the single support in progress takes the new ``t_ss`` too: its swing keeps
its path on a new clock (``_retime``). :meth:`WalkingReference.cut_swing` instead puts the swing in
the air down on a new foothold the short way (one quintic from its current state). Both re-anchor the
DCM in the same way.

So the CoM is C^2 through a replan (position, velocity and acceleration continuous; the jerk
steps, as it does at every VRP knot). ``tau_r = 1.25 b`` maximises the DCM shift per unit VRP
deviation (``dcm.hat_gain``: ~0.41), so a DCM mismatch ``d`` between old and new timing costs a
transient VRP deviation of about ``2.5 d`` from the nominal VRP; during single support that
moves the VRP off the stance-foot centre for up to ``2 tau_r``.
"""

from __future__ import annotations

import copy
import math
from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from toro_gym._jit import kernel
from toro_gym._validate import check_range
from toro_gym.constants import FOOT_LENGTH, GRAVITY, LEFT, RIGHT
from toro_gym.planning.dcm import SLICES, DcmTrajectory, anchored_solution, merge_knots
from toro_gym.planning.edge import PEAK_RATE, pivot_pitch, pivot_state, reexpand, rpy_rates
from toro_gym.planning.footsteps import (
    SS,
    ContactSchedule,
    FootPose,
    Footstep,
    FootstepPlan,
    GaitConfig,
    check_timing,
)
from toro_gym.planning.swing import SwingTrajectory, quintic_coefficients, world_rates

FINAL_SHIFT = 0.5
"""Fraction of t_final over which the VRP moves from the last stance foot to the final midpoint."""
REST_WAYPOINT = 0.75
"""Position of the rest waypoint in the final double support, as a fraction of t_final."""
REPLAN_BLEND = 1.25
"""Default replanning blend tau_r, in units of b."""
RETARGET_MIN = 0.15
"""A swing in the air takes a new foothold only if its horizontal motion has this long left, s."""
_MIN_JERK = np.array([0.0, 0.0, 0.0, 10.0, -15.0, 6.0])
"""r(s) = 10 s^3 - 15 s^4 + 6 s^5: 0 -> 1 on [0, 1] at rest (velocity, acceleration) at both ends."""



class _Stance(NamedTuple):
    """A foot's stationary timeline entry: its pose block (rows position, rate, acceleration, rpy and
    its rates; only 0 and 3 non-zero) from ``t_touchdown`` to ``t_liftoff``, s. With edge contacts
    (:mod:`~toro_gym.planning.edge`) its CoP moves to the front edge from ``t_shift`` and it pivots
    from ``t_pivot`` to its lift-off pitch ``pitch``; both inf without."""

    block: np.ndarray
    t_touchdown: float
    t_liftoff: float
    t_shift: float = math.inf
    t_pivot: float = math.inf
    pitch: float = 0.0


class _SwingPiece(NamedTuple):
    """A quintic piece of a swing: coefficients ``coef`` (6, 6) of (x, y, z, roll, pitch, yaw) in
    ``s = (t - t0) / T``; ``planar``: roll and pitch constant; ``step``: whose horizontal corrections
    (:attr:`WalkingReference._retargets`) apply, None for none."""

    coef: np.ndarray
    t0: float
    T: float
    planar: bool
    step: int | None


class _WarpedSwing(NamedTuple):
    """A re-timed swing's timeline entry: its pieces and their start times in the swing's own clock
    (:attr:`WalkingReference._clocks` of ``step``)."""

    starts: list[float]
    pieces: list[_SwingPiece]
    step: int


class _Retarget(NamedTuple):
    """A swing's horizontal corrections: start times t_j and (T_j, coefficients (6, 2) in
    s = (t - t_j) / T_j); each segment is the total correction from t_j on."""

    starts: list[float]
    segments: list[tuple[float, np.ndarray]]


class _Clock(NamedTuple):
    """A re-timed swing's clock u(t): start times t_j, (T_j, coefficients (6,) of u in s = (t - t_j) /
    T_j), and the swing's duration ``T`` in its own clock."""

    starts: list[float]
    segments: list[tuple[float, np.ndarray]]
    T: float


class _Cut(NamedTuple):
    """A cut-short swing: its own quintic from ``t_cut`` for ``T`` (``coef`` (6, 6) of (x, y, z, roll,
    pitch, yaw) in s = (t - t_cut) / T), ``planar``, and the swing's duration before the cut."""

    t_cut: float
    T: float
    coef: np.ndarray
    planar: bool
    T_before: float


@dataclass
class _Floor:
    """An early landing's floor: the foot's reference height is at least ``z`` from ``t_from`` until
    ``t_until`` (its next lift-off, or ``t_cut`` where a relocation replaced it)."""

    z: float
    t_from: float
    t_cut: float = math.inf
    t_until: float = math.inf

_MONOTONE_S = np.linspace(0.0, 1.0, 65)
"""Where a swing's new clock is checked to run forward (:meth:`WalkingReference._retime`)."""


def _pivoting_steps(plan: FootstepPlan, edge_contacts: bool) -> list[bool]:
    """With edge contacts, the steps whose foot lifts off by rolling onto its front edge: those that start
    at least a sole length (``FOOT_LENGTH``) behind the stance foot, along the lifting foot's heading. A
    shorter step has the rear sole's front edge ahead of the front sole's heel (the feet overlap
    lengthwise): moving the rear CoP to its edge would put it ahead of the front foot's, and the QP's
    split between the feet becomes ill-conditioned (measured at 0.15 m: torque steps of 90-120 N m
    between ticks, 5-17 without). Decided on the plan as given (replans do not change it)."""
    feet = list(plan.initial)
    pivots = []
    for s in plan.steps:
        start, stance = feet[s.foot], feet[1 - s.foot]
        ahead = (stance.x - start.x) * math.cos(start.yaw) + (stance.y - start.y) * math.sin(start.yaw)
        pivots.append(edge_contacts and ahead >= FOOT_LENGTH - 1e-9)  # a step of exactly a sole length does
        feet[s.foot] = s.pose
    return pivots


def swing_between(cfg: GaitConfig, start: FootPose, target: FootPose) -> SwingTrajectory:
    """The gait's swing from ``start`` to ``target`` (normalised time: the schedule sets its timing)."""
    return SwingTrajectory(start, target, cfg.step_height, cfg.swing_apex,
                           horizontal_end=cfg.swing_horizontal_end,
                           horizontal_start=cfg.swing_horizontal_start)


class ReferenceSample:
    """One sample of the walking reference (world frame; feet indexed LEFT = 0, RIGHT = 1).

    The arrays are views into two flat buffers, filled in place by ``WalkingReference.sample``;
    copy them (``copy()``) to keep a sample.
    """

    __slots__ = (
        "_com",
        "_feet",
        "com_pva",
        "com_pos",
        "com_vel",
        "com_acc",
        "feet",
        "dcm",
        "dcm_vel",
        "vrp",
        "foot_pos",
        "foot_vel",
        "foot_acc",
        "foot_rpy",
        "foot_angvel",
        "foot_angacc",
        "contact",
        "contact_weight",
        "edge",
        "_edged",
        "step_index",
        "phase",
        "phase_index",
        "t",
    )

    def __init__(self) -> None:
        self._com = np.zeros(18)
        for name, sl in SLICES.items():
            setattr(self, name, self._com[sl])
        self.com_pva = self._com[0:9].reshape(3, 3)
        """(3, 3) rows ``com_pos``, ``com_vel``, ``com_acc`` (the same memory)."""
        self._feet = np.zeros((6, 2, 3))
        self.feet = self._feet
        """(6, 2, 3) rows ``foot_pos`` ... ``foot_angacc`` (the same memory)."""
        self.foot_pos = self._feet[0]
        """(2, 3) sole centres."""
        self.foot_vel = self._feet[1]
        self.foot_acc = self._feet[2]
        self.foot_rpy = self._feet[3]
        """(2, 3) roll, pitch, yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
        self.foot_angvel = self._feet[4]
        """(2, 3) world-frame angular velocity (not rpy rates)."""
        self.foot_angacc = self._feet[5]
        """(2, 3) world-frame angular acceleration."""
        self.contact = np.zeros(2, dtype=bool)
        """Foot in contact (stance, transition windows included)."""
        self.contact_weight = np.zeros(2)
        """0 at touchdown -> 1 after t_a, 1 in stance, 1 -> 0 over the t_a before lift-off, 0 in swing."""
        self.edge = np.zeros((2, 2))
        """Edge contacts (:mod:`~toro_gym.planning.edge`), per foot: ``[:, 0]`` ``cop_edge``, the CoP's
        rear bound from the sole's back (0) to its front edge (1: a line contact); ``[:, 1]`` the pivot
        weight, 0 -> 1 as the moment about the front edge passes to the swing impedance. Zero without
        edge contacts."""
        self._edged = False  # filled by a reference with pivots: zeroed before a sample of one without
        self.step_index = 0
        """0 before the first lift-off; k from the lift-off of step k (1-based) to that of step k + 1."""
        self.phase = 0.0
        """Progress in [0, 1] of the current single/double-support phase."""
        self.phase_index = 0
        """Index into ``WalkingReference.schedule.phases``."""
        self.t = 0.0

    def copy(self) -> ReferenceSample:
        s = ReferenceSample()
        s._com[:] = self._com
        s._feet[:] = self._feet
        s.contact[:] = self.contact
        s.contact_weight[:] = self.contact_weight
        s.edge[:] = self.edge
        s._edged = self._edged
        s.step_index, s.phase, s.phase_index, s.t = self.step_index, self.phase, self.phase_index, self.t
        return s


class WalkingReference:
    """Closed-form walking reference for a footstep plan; ``sample(t)`` at every control tick.

    ``plan`` gives the footsteps; ``cfg`` the timing, heights, ``com_height`` and ``t_a`` (its
    plan-shape fields are only used by ``FootstepPlan.from_gait`` / ``from_gait`` here).
    ``com_init`` is the CoM position at t = 0: the reference starts at rest exactly there.
    """

    def __init__(
        self,
        plan: FootstepPlan,
        cfg: GaitConfig,
        com_init: Sequence[float],
        *,
        replan_blend: float | None = None,
    ):
        self.config = cfg
        self.plan = plan
        self.b = math.sqrt(cfg.com_height / GRAVITY)
        x0 = np.asarray(com_init, dtype=float).reshape(3)
        if not np.all(np.isfinite(x0)):
            raise ValueError(f"WalkingReference.com_init = {com_init!r}: must be a finite 3-vector")
        self.com_init = x0
        self.replan_blend = REPLAN_BLEND * self.b if replan_blend is None else float(replan_blend)
        if not self.replan_blend > 0.0:
            raise ValueError(f"WalkingReference.replan_blend = {replan_blend!r}: must be > 0 s")
        steps = plan.steps
        n = len(steps)
        self._n = n
        self.nominal_plan = plan
        """The footsteps as given; ``plan`` holds them with the step offsets of :meth:`replan`."""
        self.step_offset = np.zeros(2)
        """The (forward, left) offset of the upcoming steps from ``nominal_plan``, m (:meth:`replan`)."""
        self.com_offset = 0.0
        """The offset of ``vrp_height`` from ``GaitConfig.com_height`` in force, m (:meth:`replan`)."""
        self._set_stance_vrp()
        self._pivots = _pivoting_steps(plan, bool(cfg.edge_contacts))
        """Step k lifts off by pivoting on its front edge (:func:`_pivoting_steps`)."""
        self.has_pivots = any(self._pivots)
        """Some step lifts off by pivoting on its front edge (edge contacts act on this plan)."""
        self._swings: list[SwingTrajectory] = [None] * n  # type: ignore[list-item]
        self._lift_poses: list[FootPose] = [None] * n  # type: ignore[list-item]
        """Step k's flat stance pose before it lifts off (its swing starts there, or from its pivot)."""
        for k, s in enumerate(steps):
            self._set_swing(k, plan.feet_before(k)[s.foot], s.pose)
        # constant (pos, 0, 0, rpy, 0, 0) blocks of each foot's successive stances
        self._stat_blocks: tuple[list[np.ndarray], list[np.ndarray]] = ([], [])
        for foot in (LEFT, RIGHT):
            poses = [plan.initial[foot]] + [s.pose for s in steps if s.foot == foot]
            for p in poses:
                block = np.zeros((6, 3))
                block[0] = p.pos
                block[3] = p.rpy
                self._stat_blocks[foot].append(block)
        self._ss = [float(cfg.t_ss)] * n
        self._ds = [float(cfg.t_ds)] * max(n - 1, 0)
        self._floors: list[_Floor | None] = [None, None]
        """Per foot: its early landing's floor (:meth:`land_early`), or None."""
        self._retargets: dict[int, _Retarget] = {}
        """Step k -> its swing's horizontal corrections (:meth:`_retarget`). Times are the swing's own
        clock (:attr:`_clocks`)."""
        self._clocks: dict[int, _Clock] = {}
        """Step k -> its re-timed swing's clock u(t) (:meth:`_retime`); u = t before the first t_j; the
        swing's pieces and corrections are functions of u."""
        self._cuts: dict[int, _Cut] = {}
        """Step k -> its cut-short swing (:meth:`cut_swing`)."""
        self._set_schedule()
        self._dcm, _ = self._solve_tail(0.0, x0, x0, x0, 0.5 * cfg.t_init)
        self.anchor_waypoint = np.zeros(3)
        """The last re-anchoring's waypoint (:meth:`replan`, :meth:`cut_swing`): the VRP's deviation from
        the nominal one at ``t_now + tau_r`` (less near the plan's end, where ``tau_r`` is shortened),
        m, world; 0 before any and after a replan at ``t_now <= 0``."""
        self.revision = 0
        """Incremented whenever the reference changes (:meth:`replan`, :meth:`cut_swing`,
        :meth:`relocate_stance_foot`, :meth:`land_early`): samples taken at an older revision are stale."""
        # sampling scratch
        self._clock_out = np.zeros(3)
        self._basis = np.zeros((3, 6))
        self._tmp = np.zeros((3, 6))
        self._fix = np.zeros((3, 2))

    @classmethod
    def from_gait(
        cls, cfg: GaitConfig, left: FootPose, right: FootPose, com_init: Sequence[float], **kw
    ) -> WalkingReference:
        """Reference for the parametric plan ``FootstepPlan.from_gait(cfg, left, right)``."""
        return cls(FootstepPlan.from_gait(cfg, left, right), cfg, com_init, **kw)

    # ------------------------------------------------------------------ structure
    @property
    def footsteps(self) -> tuple[Footstep, ...]:
        return self.plan.steps

    @property
    def duration(self) -> float:
        """End of the final double support; the reference is at rest from then on."""
        return self.schedule.duration

    @property
    def phase_times(self) -> np.ndarray:
        """Phase boundaries (n_phases + 1,), see ``schedule.phases`` for kinds and feet."""
        return self.schedule.phase_times

    @property
    def t_ss(self) -> tuple[float, ...]:
        """Single-support time of each step (after replanning)."""
        return tuple(self._ss)

    @property
    def t_ds(self) -> tuple[float, ...]:
        """Double-support time after each step but the last (after replanning)."""
        return tuple(self._ds)

    @property
    def vrp_knots(self) -> tuple[np.ndarray, np.ndarray]:
        """``(times (K+1,), values (K+1, 3))`` of the piecewise-linear VRP, replans included."""
        return self._dcm.knot_t, self._dcm.knot_v

    @property
    def nominal_vrp_knots(self) -> tuple[np.ndarray, np.ndarray]:
        """``(times, values (K, 3))`` of the VRP the current footholds and timing give without the
        replans' transients (over the stance foot in single support, linear in double support)."""
        return self._nominal_knots()

    @property
    def vrp_height(self) -> float:
        """VRP height above the feet: ``Delta z`` of ``b = sqrt(Delta z / g)`` (``GaitConfig.com_height``),
        plus the ``com_offset`` of :meth:`replan`."""
        return float(self.config.com_height) + self.com_offset

    def _set_stance_vrp(self) -> None:
        """VRP point of each single support (over its stance foot) and of the final stance."""
        plan, x0 = self.plan, self.com_init

        def vrp_point(p: FootPose) -> np.ndarray:
            return np.array([p.x, p.y, p.z + self.vrp_height])

        feet = list(plan.initial)  # one pass over the steps (plan.feet_before(k) for every k)
        self._stance_vrp = []
        for s in plan.steps:
            self._stance_vrp.append(vrp_point(feet[1 - s.foot]))
            feet[s.foot] = s.pose
        self.vrp_final = x0.copy() if self._n == 0 else 0.5 * (vrp_point(feet[LEFT]) + vrp_point(feet[RIGHT]))

    def _set_swing(self, k: int, start: FootPose, target: FootPose) -> None:
        """Step k's swing from its flat stance ``start`` (or, pivoting, from its lift-off pose on the
        front edge) to ``target``."""
        self._lift_poses[k] = start
        if self._pivots[k]:
            pos, _, _, rpy, _, _ = pivot_state(start.pos, start.rpy, self.config.toe_off_pitch, 0.0, 0.0)
            start = FootPose.from_arrays(pos, rpy)
        self._swings[k] = swing_between(self.config, start, target)

    def _pivot_rates(self, k: int, T_p: float, T: float) -> np.ndarray:
        """Coefficients (6, 6) of the correction that starts swing ``k`` (duration ``T``) with its pivot's
        rates at lift-off (pivot time ``T_p``) and comes to rest at the swing's apex, in the normalised
        time of the up part ``[0, swing_apex T]``."""
        T = self.config.swing_apex * T
        lift = self._lift_poses[k]
        theta = self.config.toe_off_pitch
        _, v, a, rpy, w, dw = pivot_state(lift.pos, lift.rpy, theta, PEAK_RATE * theta / T_p, 0.0)
        rates, second = rpy_rates(rpy, w, dw)
        v0 = np.concatenate([v, rates]) * T
        a0 = np.concatenate([a, second]) * T**2
        return quintic_coefficients(0.0, v0, a0, 0.0, 0.0, 0.0, 1.0)

    def _set_schedule(self) -> None:
        cfg = self.config
        self.schedule = sched = ContactSchedule(
            self.plan.steps, cfg.t_init, self._ss, self._ds, cfg.t_final, cfg.t_a
        )
        self._phase_starts = sched.starts
        self._feet_tl = tuple(self._foot_timeline(f) for f in (LEFT, RIGHT))
        for foot in (LEFT, RIGHT):
            self._set_floor_end(foot)

    def _set_floor_end(self, foot: int) -> None:
        """An early landing's floor lasts until the foot's next lift-off (in the current schedule) or
        until its stance is relocated, whichever comes first."""
        fl = self._floors[foot]
        if fl is not None:
            lift = next((lo for lo, _, _ in self.schedule.swings[foot] if lo > fl.t_from), math.inf)
            fl.t_until = min(fl.t_cut, lift)

    def _foot_timeline(self, foot: int) -> tuple[list[float], list[_Stance | _SwingPiece | _WarpedSwing]]:
        """Pieces of one foot: stationary (contact) and swing (up, down), with start times."""
        blocks = self._stat_blocks[foot]
        starts: list[float] = [-math.inf]
        entries: list[_Stance | _SwingPiece | _WarpedSwing] = []
        t_td = -math.inf
        for n, (lo, td, k) in enumerate(self.schedule.swings[foot]):
            sw = self._swings[k]
            clock, cut = self._clocks.get(k), self._cuts.get(k)
            if clock is not None:
                T = clock.T
            else:  # a cut swing's pieces keep the duration they had before the cut
                T = td - lo if cut is None else cut.T_before
            fix = None
            if self._pivots[k]:
                t_ds = self._ds[k - 1]
                T_p = (1.0 - self.config.cop_shift) * t_ds
                entries.append(_Stance(blocks[n], t_td, lo, lo - t_ds, lo - T_p, self.config.toe_off_pitch))
                fix = self._pivot_rates(k, T_p, T)
            else:
                entries.append(_Stance(blocks[n], t_td, lo))
            t_p = lo
            p_starts: list[float] = []
            pieces: list[_SwingPiece] = []
            a, apex = 0.0, self.config.swing_apex
            for piece, w in zip(sw.pieces, sw.fractions):
                p_starts.append(t_p)
                if fix is not None and a < apex:  # the pieces are split at the apex
                    piece = piece + reexpand(fix, a / apex, w / apex)
                pieces.append(_SwingPiece(piece, t_p, w * T, sw.planar_rotation and fix is None, k))
                t_p += w * T
                a += w
            if clock is None:
                keep = [i for i, t_p in enumerate(p_starts) if cut is None or t_p < cut.t_cut]
                starts += [p_starts[i] for i in keep]
                entries += [pieces[i] for i in keep]
            else:  # one entry: the pieces are found by the swing's clock, not by t
                starts.append(lo)
                entries.append(_WarpedSwing(p_starts, pieces, k))
            if cut is not None:  # its own quintic from t_cut on, no retarget corrections (k = None)
                starts.append(cut.t_cut)
                entries.append(_SwingPiece(cut.coef, cut.t_cut, cut.T, cut.planar, None))
            starts.append(td)
            t_td = td
        entries.append(_Stance(blocks[-1], t_td, math.inf))
        return starts, entries

    def _nominal_knots(self) -> tuple[np.ndarray, np.ndarray]:
        sched = self.schedule
        x0, vf = self.com_init, self.vrp_final
        if self._n == 0:
            return np.array([0.0, sched.duration]), np.array([x0, x0])
        times = [0.0]
        vals = [x0]
        for k in range(self._n):
            i = 1 + 2 * k  # SS_k
            times += [sched.starts[i], sched.ends[i]]
            vals += [self._stance_vrp[k], self._stance_vrp[k]]
        t_fs = sched.starts[-1]
        times += [t_fs + FINAL_SHIFT * self.config.t_final, sched.duration]
        vals += [vf, vf]
        return np.array(times), np.array(vals)

    def _solve_tail(
        self, t_a: float, v_a: np.ndarray, xi_a: np.ndarray, x_a: np.ndarray, tau: float
    ) -> tuple[DcmTrajectory, np.ndarray]:
        """The DCM/CoM from the anchor ``t_a`` on, for the current schedule (see module docstring), and
        the anchor waypoint's amplitude (m)."""
        nt, nv = self._nominal_knots()
        if self._n == 0:
            V, xi, x, _ = anchored_solution(nt, nv, [], self.b, x_a)
            return DcmTrajectory.from_knots(nt, V, xi, x, self.b), np.zeros(3)
        t_rest = self.schedule.starts[-1] + REST_WAYPOINT * self.config.t_final
        tau = min(tau, (t_rest - t_a) / 3.0)
        knots = merge_knots(
            np.concatenate([[t_a], nt[nt > t_a + 1e-6], [t_a + tau, t_a + 2.0 * tau, t_rest]])
        )
        V = np.empty((len(knots), 3))
        for d in range(3):
            V[:, d] = np.interp(knots, nt, nv[:, d])
        # the current VRP's offset from the nominal one (a previous replan's waypoint still
        # active) fades out linearly over [t_a, t_a + tau], at every knot it covers
        fade = np.maximum(0.0, 1.0 - (knots - t_a) / tau)
        V += fade[:, None] * (np.asarray(v_a, dtype=float) - V[0])[None, :]
        V[0] = v_a
        # the anchor waypoint: a hat 0 -> 1 -> 0 over [t_a, t_a + tau, t_a + 2 tau], sampled at
        # every knot it covers; the rest waypoint: a unit change of its knot alone
        hat = np.maximum(0.0, 1.0 - np.abs(knots - (t_a + tau)) / tau)
        rest = np.zeros(len(knots))
        rest[int(np.argmin(np.abs(knots - t_rest)))] = 1.0
        V, xi, x, h = anchored_solution(knots, V, [hat, rest], self.b, x_a, xi_a, rest_at_end=True)
        return DcmTrajectory.from_knots(knots, V, xi, x, self.b), h[0]

    # ------------------------------------------------------------------ replanning
    def replan(
        self,
        t_now: float,
        t_ss: float | None = None,
        t_ds: float | None = None,
        step_offset: Sequence[float] | None = None,
        retime_current: bool = False,
        t_ss_current: float | None = None,
        com_offset: float | None = None,
    ) -> bool:
        """Set the single-/double-support time of every phase that starts after ``t_now``, and the
        offset of every step that has not landed.

        ``retime_current`` applies ``t_ss`` to the single support in progress too: its touchdown
        moves to lift-off + ``t_ss``, but not closer than ``RETARGET_MIN`` to ``t_now``, and its swing
        is re-timed from its current state (:meth:`_retime`: the same path, C^2 at ``t_now``). A
        swing that lands within ``RETARGET_MIN`` keeps its touchdown, and so does one that could only
        slow down that much by stopping (the new clock must run forward). ``t_ss_current`` (s) does
        the same with its own single-support time for the step in progress (and wins over
        ``retime_current``), leaving the later phases to ``t_ss``.

        ``step_offset`` = (forward, left), m, in each step's heading frame (its yaw), from the
        nominal footstep (``nominal_plan``): the footholds, the stances on them, their swings and
        the VRP over them move; a swing in the air is retargeted if its horizontal motion has
        ``RETARGET_MIN`` left (else it keeps its foothold, as a landed step does). ``com_offset`` (m)
        sets ``vrp_height`` to ``GaitConfig.com_height + com_offset`` for every VRP knot: the DCM tail
        re-solved from ``t_now`` carries the CoM to the new height (the vertical analogue of an offset,
        through the same re-anchoring; ``b`` stays the gait's). ``None`` keeps that time or offset.
        The reference stays C^2 at ``t_now`` (module docstring). Returns
        whether anything changed (a replan during the final double support, or with unchanged
        values, is a no-op). Invalid values raise ``ValueError`` naming the field.
        """
        cfg = self.config
        new_ss_val = float(t_ss) if t_ss is not None else None
        new_ds_val = float(t_ds) if t_ds is not None else None
        check_timing(
            "WalkingReference.replan",
            cfg.t_ss if new_ss_val is None else new_ss_val,
            cfg.t_ds if new_ds_val is None else new_ds_val,
            cfg.t_a,
        )
        if not math.isfinite(t_now):
            raise ValueError(f"WalkingReference.replan.t_now = {t_now!r}: must be finite")
        if t_ss_current is not None:
            check_range("WalkingReference.replan", "t_ss_current", t_ss_current, 0.0, 10.0, "s", lo_open=True)
        dz = self.com_offset if com_offset is None else float(com_offset)
        check_range("WalkingReference.replan", "com_offset", dz, -0.5 * cfg.com_height, 0.5 * cfg.com_height,
                    "m")
        try:
            offset = self.step_offset if step_offset is None else np.asarray(step_offset, dtype=float)
        except (TypeError, ValueError):
            offset = np.full(1, np.nan)
        if offset.shape != (2,) or not np.all(np.isfinite(offset)):
            raise ValueError(
                f"WalkingReference.replan.step_offset = {step_offset!r}: "
                "must be a finite (forward, left) pair, m"
            )
        sched = self.schedule
        if self._n == 0 or t_now >= sched.starts[-1]:
            return False
        ss, ds = list(self._ss), list(self._ds)
        for k in range(self._n):
            if new_ss_val is not None and sched.starts[1 + 2 * k] > t_now:
                ss[k] = new_ss_val
            if new_ds_val is not None and k < self._n - 1 and sched.starts[2 + 2 * k] > t_now:
                ds[k] = new_ds_val
        current = float(t_ss_current) if t_ss_current is not None else new_ss_val if retime_current else None
        if current is not None:
            for k in range(self._n):
                lo, td = sched.starts[1 + 2 * k], sched.ends[1 + 2 * k]
                if lo <= t_now < td and td - t_now >= RETARGET_MIN and k not in self._cuts:
                    td_new = max(lo + current, t_now + RETARGET_MIN)
                    if abs(td_new - td) > 1e-9 and self._retime(k, t_now, lo, td, td_new):
                        ss[k] = td_new - lo
        moved = not np.array_equal(offset, self.step_offset)
        lifted = dz != self.com_offset
        if ss == self._ss and ds == self._ds and not moved and not lifted:
            return False
        if lifted:
            self.com_offset = dz
            if not moved:
                self._set_stance_vrp()
        if moved:
            self._offset_steps(t_now, offset)
        self._ss, self._ds = ss, ds
        self._set_schedule()
        if t_now <= 0.0:
            x0 = self.com_init
            self._dcm, _ = self._solve_tail(0.0, x0, x0, x0, 0.5 * cfg.t_init)
            self.anchor_waypoint = np.zeros(3)
        else:  # the old DCM trajectory is still in place: anchor the tail at its state
            self._reanchor(t_now)
        self.revision += 1
        return True

    def _reanchor(self, t_now: float, anchor: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """Replace the DCM/CoM from ``t_now`` on by the current schedule's, anchored at the old
        trajectory's state there (module docstring: C^2 at ``t_now``), or, horizontally, at ``anchor`` =
        (CoM, DCM) from the old VRP (the CoP reference stays continuous; the CoM reference jumps to the
        given state; heights as before)."""
        state = self._dcm.sample(t_now)
        x, xi, v = state[SLICES["com_pos"]], state[SLICES["dcm"]], state[SLICES["vrp"]]
        if anchor is not None:
            x, xi = x.copy(), xi.copy()
            x[:2], xi[:2] = anchor[0][:2], anchor[1][:2]
        tail, self.anchor_waypoint = self._solve_tail(t_now, v, xi, x, self.replan_blend)
        self._dcm = self._dcm.spliced(t_now, tail)

    def _offset_steps(self, t_now: float, offset: np.ndarray) -> None:
        """Move every step that has not landed to its nominal pose plus ``offset`` (rotated by the
        step's yaw), with the stances on it, the swings to and from it and the VRP. A swing in the
        air is retargeted (:meth:`_retarget`) if its horizontal motion has ``RETARGET_MIN`` left."""
        sched = self.schedule
        nominal = self.nominal_plan.steps
        steps = list(self.plan.steps)
        count = [0, 0]  # steps of each foot so far = the index of its stance after this step
        last = [-1, -1]  # each foot's previous step
        moved: set[int] = set()
        for k, step in enumerate(steps):
            f = step.foot
            count[f] += 1
            j, last[f] = last[f], k
            lo, td = sched.starts[1 + 2 * k], sched.ends[1 + 2 * k]
            if td <= t_now:
                continue
            p = nominal[k].pose
            c, s_ = math.cos(p.yaw), math.sin(p.yaw)
            pose = FootPose(p.x + c * offset[0] - s_ * offset[1], p.y + s_ * offset[0] + c * offset[1],
                            p.z, p.roll, p.pitch, p.yaw)
            if lo <= t_now:  # in the air
                if k in self._cuts or not self._retarget(k, t_now, lo, td, pose.pos[:2] - step.pose.pos[:2]):
                    continue
            else:
                # the swing starts from the previous foothold if that moved too, else where it
                # started (the landed foothold, or the measured pose of relocate_stance_foot)
                start = steps[j].pose if j in moved else self._lift_poses[k]
                self._set_swing(k, start, pose)
            steps[k] = Footstep(f, pose)
            moved.add(k)
            block = self._stat_blocks[f][count[f]]
            block[0] = pose.pos
            block[3] = pose.rpy
        self.plan = FootstepPlan(self.plan.initial, tuple(steps))
        self.step_offset = offset.copy()
        self._set_stance_vrp()

    def _retarget(self, k: int, t_now: float, lo: float, td: float, delta: np.ndarray) -> bool:
        """Move the landing of swing ``k`` (in the air, lift-off ``lo``, touchdown ``td``) by ``delta``
        (x, y): a min-jerk correction from ``max(t_now, horizontal start)`` to the horizontal end is
        added to the swing, so the foot stays C^2 and still comes down vertically, at rest. Returns
        False (and changes nothing) if that leaves less than ``RETARGET_MIN``."""
        cfg = self.config
        u_now, rate, T = t_now, 1.0, td - lo
        if k in self._clocks:  # a re-timed swing: the correction lives in its own clock
            u_now, rate, _ = self._clock(k, t_now)
            T = self._clocks[k].T
        t_end = lo + cfg.swing_horizontal_end * T
        t_j = max(u_now, lo + cfg.swing_horizontal_start * T)
        T_j = t_end - t_j
        if T_j < RETARGET_MIN * rate:
            return False
        coef = np.outer(_MIN_JERK, delta)
        starts, segments = self._retargets.setdefault(k, _Retarget([], []))
        if starts:  # the correction so far, rewritten in the new segment's s: s_i = alpha + beta s
            T_i, c_i = segments[-1]
            alpha, beta = (t_j - starts[-1]) / T_i, T_j / T_i
            power = np.array([1.0])
            for n in range(6):
                coef[: n + 1] += np.outer(power, c_i[n])
                power = np.convolve(power, [alpha, beta])
        starts.append(t_j)
        segments.append((T_j, coef))
        return True

    def _retime(self, k: int, t_now: float, lo: float, td: float, td_new: float) -> bool:
        """Land swing ``k`` (in the air, lift-off ``lo``, touchdown ``td``) at ``td_new`` instead: from
        ``t_now`` the swing's clock ``u`` (the time its pieces are functions of) follows a quintic in t
        from its current value, rate and acceleration to the swing's end at ``td_new``, reached at the
        mean rate with zero acceleration. So the foot keeps its path and stays C^2 (``p(u(t))``), and
        still lands at rest, as the pieces end at rest in ``u``. Returns False (and changes nothing)
        if the clock would not run forward all the way (a large slow-down)."""
        clock = self._clocks.get(k)
        if clock is None:
            u0, u1, u2, T = t_now, 1.0, 0.0, td - lo
        else:
            (u0, u1, u2), T = self._clock(k, t_now), clock.T
        T_j = td_new - t_now
        u_end = lo + T
        coef = quintic_coefficients(u0, u1 * T_j, u2 * T_j**2, u_end, u_end - u0, 0.0, 1.0)
        rate = np.polyval(np.arange(5, 0, -1) * coef[:0:-1], _MONOTONE_S)
        if not np.all(rate > 0.0):
            return False
        starts, segments, _ = self._clocks.setdefault(k, _Clock([], [], T))
        starts.append(t_now)
        segments.append((T_j, coef))
        return True

    def _clock(self, k: int, t: float) -> tuple[float, float, float]:
        """The clock of re-timed swing ``k`` at ``t``: ``(u, du/dt, d^2u/dt^2)``."""
        starts, segments, _ = self._clocks[k]
        if t < starts[0]:
            return t, 1.0, 0.0
        i = bisect_right(starts, t) - 1
        T_j, coef = segments[i]
        s = (t - starts[i]) / T_j
        np.dot(self._quintic_basis(1.0 if s > 1.0 else s, T_j), coef, out=self._clock_out)
        u, du, ddu = self._clock_out.tolist()
        return u, du, ddu

    def cut_swing(self, t_now: float, t_land: float, target_xy: Sequence[float],
                  anchor: tuple[Sequence[float], Sequence[float]] | None = None) -> bool:
        """Put the swing foot in the air down early: it lands at ``t_land`` on ``target_xy`` (m, world;
        the step's planned height and orientation). From ``t_now`` each of its six coordinates follows
        one quintic from its current value, rate and second rate to the new foothold at rest, so the
        foot stays C^2 and takes the short way down instead of the rest of its planned path. The
        step's foothold moves there, with the stance and the VRP on it and the foot's next swing
        (which starts from it); the single support ends at ``t_land`` and every later phase moves
        with it; the DCM/CoM are re-anchored at ``t_now`` as by :meth:`replan`, or, with ``anchor`` =
        (CoM, DCM) (m, world; the measured state), at that state: the horizontal reference then starts from
        where the robot is instead of where it should have been (a capture step). Later foothold offsets
        and re-timings leave this step alone. Returns False (and changes nothing) unless a swing is in
        the air at ``t_now``, not cut already, and ``t_now < t_land`` is before its planned touchdown.
        Not in the paper; an early-touchdown reflex (docs/planning.md)."""
        for name, v in (("t_now", t_now), ("t_land", t_land)):
            if not math.isfinite(v):
                raise ValueError(f"WalkingReference.cut_swing.{name} = {v!r}: must be finite")
        try:
            xy = np.asarray(target_xy, dtype=float).reshape(2)
        except ValueError:
            xy = np.full(2, np.nan)
        if not np.all(np.isfinite(xy)):
            raise ValueError(
                f"WalkingReference.cut_swing.target_xy = {target_xy!r}: must be a finite (x, y), m")
        state = None
        if anchor is not None:
            try:
                state = tuple(np.asarray(a, dtype=float).reshape(3) for a in anchor)
            except (TypeError, ValueError):
                state = (np.full(3, np.nan),)
            if len(state) != 2 or not all(np.all(np.isfinite(a)) for a in state):
                raise ValueError(f"WalkingReference.cut_swing.anchor = {anchor!r}: must be a (CoM, DCM) pair "
                                 "of finite 3-vectors, m")
        sched = self.schedule
        k = next((k for k in range(self._n) if sched.starts[1 + 2 * k] <= t_now < sched.ends[1 + 2 * k]),
                 None)
        if k is None or k in self._cuts or not t_now < t_land < sched.ends[1 + 2 * k]:
            return False
        lo = sched.starts[1 + 2 * k]
        step = self.plan.steps[k]
        f = step.foot
        fstarts, entries = self._feet_tl[f]
        q, planar = self._swing_coords(entries[bisect_right(fstarts, t_now) - 1], t_now)
        T = t_land - t_now
        p = step.pose
        pose = FootPose(float(xy[0]), float(xy[1]), p.z, p.roll, p.pitch, p.yaw)
        coef = quintic_coefficients(q[0], q[1] * T, q[2] * T**2, pose.as_vector(), 0.0, 0.0, 1.0)
        self._cuts[k] = _Cut(float(t_now), T, coef, planar and bool(np.all(q[1:, 3:5] == 0.0)),
                             sched.ends[1 + 2 * k] - lo)
        steps = list(self.plan.steps)
        steps[k] = Footstep(f, pose)
        n = sum(1 for s_ in steps[: k + 1] if s_.foot == f)  # this stance's index among the foot's
        block = self._stat_blocks[f][n]
        block[0] = pose.pos
        block[3] = pose.rpy
        k_next = next((j for j in range(k + 1, self._n) if steps[j].foot == f), None)
        if k_next is not None:
            self._set_swing(k_next, pose, steps[k_next].pose)
        self.plan = FootstepPlan(self.plan.initial, tuple(steps))
        self._set_stance_vrp()
        self._ss[k] = t_land - lo
        self._set_schedule()
        self._reanchor(t_now, state)
        self.revision += 1
        return True

    def capture_foothold(self, t_now: float, t_land: float, anchor: tuple[Sequence[float], Sequence[float]],
                         target_xy: Sequence[float]) -> np.ndarray:
        """Where :meth:`cut_swing` with this ``anchor`` (measured CoM, DCM) should put the swing foot down
        at ``t_land`` so that the new plan needs no anchor waypoint: its own DCM at ``t_now`` is the
        measured one, and the VRP gets no new transient (it is the nominal one, on the feet, up to the
        final double support's rest waypoint, unless an earlier replan's waypoint is still fading out).
        The waypoint is affine in the foothold and each axis is independent, so two trial cuts (on
        copies, from ``target_xy`` and 0.1 m beside it) give it. Returns the world xy, m; ``target_xy``
        itself if the swing cannot be cut, and its coordinate on an axis where the foothold does not
        move the waypoint. Not in the paper: the capture point of the DCM plan with the early
        touchdown."""
        xy = np.asarray(target_xy, dtype=float).reshape(2)
        h = []
        for trial in (xy, xy + 0.1):
            ref = copy.deepcopy(self)
            if not ref.cut_swing(t_now, t_land, trial, anchor):
                return xy.copy()
            h.append(ref.anchor_waypoint[:2])
        slope = (h[1] - h[0]) / 0.1
        return xy - h[0] / np.where(np.abs(slope) > 1e-9, slope, np.inf)

    def relocate_stance_foot(self, t_now: float, foot: int, pose: FootPose) -> bool:
        """Move the current stance of ``foot`` to its measured ``pose``: the rest of the stance and
        the next swing (which then starts from ``pose``) use it; the swing's target, the VRP and the
        CoM reference are unchanged. Meant for the start of the lift-off transition, when the foot's
        wrench is still fully the QP's (contact weight 1), so the reference step has no effect on the
        torques: the swing then starts from where the foot really is (after sinking into foam or
        slipping) instead of pulling it back to the planned foothold. Returns False (and changes
        nothing) if ``foot`` has no swing left or is swinging at ``t_now``."""
        swings = self.schedule.swings[foot]
        n = sum(1 for _, td, _ in swings if td <= t_now)
        if n >= len(swings):
            return False
        lo, _, k = swings[n]
        if lo <= t_now:
            return False
        if self._floors[foot] is not None and self._floors[foot].t_from <= t_now:
            self._floors[foot].t_cut = t_now  # the measured pose replaces the early landing's floor
            self._set_floor_end(foot)
        block = self._stat_blocks[foot][n]
        block[0] = pose.pos
        block[3] = pose.rpy
        self._set_swing(k, pose, self.plan.steps[k].pose)
        self._feet_tl = tuple(self._foot_timeline(f) for f in (LEFT, RIGHT))
        self.revision += 1
        return True

    def land_early(self, t_now: float, foot: int, z: float) -> bool:
        """End the descent of swing foot ``foot`` at height ``z``: it met the ground (measured contact)
        before its planned touchdown, higher than planned. From ``t_now`` until its next lift-off
        (or :meth:`relocate_stance_foot`) the foot's reference height is at least ``z``, with zero
        vertical velocity and acceleration where that floor applies, so the swing impedance stops
        pushing the foot into the ground; the horizontal reference, the timing, the VRP and the CoM
        reference are unchanged. Returns False (and changes nothing) unless ``foot`` is swinging at
        ``t_now`` and has not landed early in this swing already."""
        if not math.isfinite(z):
            raise ValueError(f"WalkingReference.land_early.z = {z!r}: must be finite")
        swinging = any(lo <= t_now < td for lo, td, _ in self.schedule.swings[foot])
        if not swinging or self.landed_early(foot, t_now):
            return False
        self._floors[foot] = _Floor(float(z), float(t_now))
        self._set_floor_end(foot)
        self.revision += 1
        return True

    def landed_early(self, foot: int, t: float) -> bool:
        """Whether an early landing's floor applies to ``foot`` at ``t``."""
        fl = self._floors[foot]
        return fl is not None and fl.t_from <= t < fl.t_until

    # ------------------------------------------------------------------ sampling
    def sample(self, t: float, out: ReferenceSample | None = None) -> ReferenceSample:
        """Fill ``out`` (or a new sample) with the reference at time ``t`` (clamped to
        ``[0, duration]``: the initial and final standing states)."""
        if out is None:
            out = ReferenceSample()
        t = float(t)
        out.t = t
        tc = 0.0 if t < 0.0 else (t if t < self.schedule.duration else self.schedule.duration)
        self._dcm.sample_into(tc, out._com)
        # phase
        starts = self._phase_starts
        i = bisect_right(starts, tc) - 1
        if i < 0:
            i = 0
        sched = self.schedule
        out.phase_index = i
        out.step_index = sched.step_index[i]
        ph = (tc - starts[i]) / sched.durations[i]
        out.phase = 1.0 if ph > 1.0 else ph
        # feet
        feet = out._feet
        t_a = sched.t_a_eff
        edged = self.has_pivots
        if edged or out._edged:
            out.edge.fill(0.0)
            out._edged = edged
        for foot in (LEFT, RIGHT):
            fstarts, entries = self._feet_tl[foot]
            e = entries[bisect_right(fstarts, tc) - 1]
            if isinstance(e, _Stance):
                _stance_into(e.block, tc, e.t_touchdown, e.t_liftoff, t_a, feet, out.contact,
                             out.contact_weight, foot)
                if edged and tc >= e.t_shift:
                    self._edge_into(e, tc, t_a, out, foot)
            else:
                tmp, planar = self._swing_coords(e, tc)
                self._coords_into(tmp, planar, out, foot)
            fl = self._floors[foot]
            if fl is not None and fl.t_from <= tc < fl.t_until and feet[0, foot, 2] < fl.z:
                feet[0, foot, 2] = fl.z
                feet[1, foot, 2] = 0.0
                feet[2, foot, 2] = 0.0
        return out

    @staticmethod
    def _edge_into(e: _Stance, t: float, t_a: float, out: ReferenceSample, foot: int) -> None:
        """The CoP shift and the pivot of stance ``e`` at ``t >= e.t_shift`` (module ``planning.edge``)."""
        edge = out.edge[foot]
        if t < e.t_pivot:
            edge[0] = (t - e.t_shift) / (e.t_pivot - e.t_shift)
            return
        T_p = e.t_liftoff - e.t_pivot
        ramp = min(t_a, 0.5 * T_p)
        edge[0] = 1.0
        edge[1] = 1.0 if ramp <= 0.0 else min(1.0, (t - e.t_pivot) / ramp)
        th, dth, ddth = pivot_pitch(t - e.t_pivot, e.pitch, T_p)
        feet = out._feet
        for i, row in enumerate(pivot_state(e.block[0], e.block[3], th, dth, ddth)):
            feet[i, foot] = row

    def _quintic_basis(self, s: float, T: float) -> np.ndarray:
        """Rows d^i/dt^i (i = 0, 1, 2) of (1, s, ..., s^5), s = (t - t0) / T (a scratch buffer)."""
        return _quintic_basis(s, T, self._basis)

    def _swing_coords(self, e: _SwingPiece | _WarpedSwing, t: float) -> tuple[np.ndarray, bool]:
        """``(q (3, 6), planar)`` of swing timeline entry ``e`` at ``t``: rows position, rate and second
        rate of (x, y, z, roll, pitch, yaw) (a scratch buffer), and whether roll and pitch are constant.
        A re-timed swing's pieces are evaluated at its clock ``u(t)``, with the chain rule."""
        if isinstance(e, _SwingPiece):
            return self._piece_coords(e, t), e.planar
        u, du, ddu = self._clock(e.step, t)
        piece = e.pieces[max(0, bisect_right(e.starts, u) - 1)]
        return self._piece_coords(piece, u, du, ddu), piece.planar

    def _piece_coords(self, e: _SwingPiece, t: float, du: float = 1.0, ddu: float = 0.0) -> np.ndarray:
        """Swing piece ``e`` at ``t`` in the swing's clock; ``du``, ``ddu``: that clock's rate and
        acceleration (chain rule; 1 and 0 for a swing that was not re-timed)."""
        A, t0, T, _, k = e
        s = (t - t0) / T
        B = self._quintic_basis(1.0 if s > 1.0 else s, T)
        tmp = self._tmp
        np.dot(B, A, out=tmp)
        fixes = self._retargets.get(k)
        if fixes is not None and t >= fixes.starts[0]:
            i = bisect_right(fixes.starts, t) - 1
            T_j, coef = fixes.segments[i]
            s = (t - fixes.starts[i]) / T_j
            np.dot(self._quintic_basis(1.0 if s > 1.0 else s, T_j), coef, out=self._fix)
            tmp[:, 0:2] += self._fix
        if du != 1.0 or ddu != 0.0:
            tmp[2] *= du * du
            tmp[2] += ddu * tmp[1]
            tmp[1] *= du
        return tmp

    @staticmethod
    def _coords_into(tmp: np.ndarray, planar: bool, out: ReferenceSample, foot: int) -> None:
        """Write swing coordinates ``tmp`` (3, 6) into the sample (world angular rates; not in contact)."""
        r = tmp.tolist()
        if planar:
            w, dw = (0.0, 0.0, r[1][5]), (0.0, 0.0, r[2][5])
        else:
            w, dw = world_rates(r[0][4], r[0][5], r[1][3], r[1][4], r[1][5], r[2][3], r[2][4], r[2][5])
        _swing_into(tmp, w, dw, out._feet, out.contact, out.contact_weight, foot)

    def sample_many(self, times: Sequence[float]) -> dict[str, np.ndarray]:
        """Arrays of every sample field over ``times`` (for tests, plots and CSV export)."""
        times = np.asarray(times, dtype=float)
        n = len(times)
        s = ReferenceSample()
        com = np.empty((n, 18))
        feet = np.empty((n, 6, 2, 3))
        contact = np.empty((n, 2), dtype=bool)
        weight = np.empty((n, 2))
        edge = np.empty((n, 2, 2))
        step = np.empty(n, dtype=int)
        phase = np.empty(n)
        pidx = np.empty(n, dtype=int)
        for k, t in enumerate(times.tolist()):
            self.sample(t, s)
            com[k] = s._com
            feet[k] = s._feet
            contact[k] = s.contact
            weight[k] = s.contact_weight
            edge[k] = s.edge
            step[k], phase[k], pidx[k] = s.step_index, s.phase, s.phase_index
        out = {"t": times}
        for name, sl in SLICES.items():
            out[name] = com[:, sl]
        for j, name in enumerate(
            ("foot_pos", "foot_vel", "foot_acc", "foot_rpy", "foot_angvel", "foot_angacc")
        ):
            out[name] = feet[:, j]
        out.update(contact=contact, contact_weight=weight, edge=edge, step_index=step, phase=phase,
                   phase_index=pidx)
        return out

    def stance_foot(self, k: int) -> int:
        """The stance foot during the single support of step k (0-based)."""
        return 1 - self.plan.steps[k].foot

    def single_support_intervals(self) -> list[tuple[float, float, int]]:
        """``(t_lift_off, t_touchdown, step k)`` of every single support."""
        s = self.schedule
        return [(s.starts[i], s.ends[i], s.step_index[i] - 1) for i in range(s.n_phases) if s.kinds[i] == SS]


@kernel
def _quintic_basis(s, T, B):  # pragma: no cover
    """:meth:`WalkingReference._quintic_basis` into ``B`` (3, 6); returns ``B``."""
    s2 = s * s
    s3 = s2 * s
    s4 = s3 * s
    iT = 1.0 / T
    iT2 = iT * iT
    B[0, 0], B[0, 1], B[0, 2], B[0, 3], B[0, 4], B[0, 5] = 1.0, s, s2, s3, s4, s4 * s
    B[1, 0], B[1, 1], B[1, 2], B[1, 3], B[1, 4], B[1, 5] = (
        0.0, iT, 2.0 * s * iT, 3.0 * s2 * iT, 4.0 * s3 * iT, 5.0 * s4 * iT)
    B[2, 0], B[2, 1], B[2, 2], B[2, 3], B[2, 4], B[2, 5] = (
        0.0, 0.0, 2.0 * iT2, 6.0 * s * iT2, 12.0 * s2 * iT2, 20.0 * s3 * iT2)
    return B


@kernel
def _stance_into(block, t, t_td, t_lo, t_a, feet, contact, weight, foot):  # pragma: no cover
    """A stance foot's sample: its constant block (pos, 0, 0, rpy, 0, 0) into ``feet[:, foot]``, in
    contact, with the weight ramping up over ``t_a`` after the touchdown ``t_td`` and down over the
    ``t_a`` before the lift-off ``t_lo``."""
    for i in range(6):
        for k in range(3):
            feet[i, foot, k] = block[i, k]
    contact[foot] = True
    if t_a > 0.0:
        w = (t - t_td) / t_a
        w2 = (t_lo - t) / t_a
        if w2 < w:
            w = w2
        weight[foot] = 1.0 if w > 1.0 else (0.0 if w < 0.0 else w)
    else:
        weight[foot] = 1.0


@kernel
def _swing_into(q, w, dw, feet, contact, weight, foot):  # pragma: no cover
    """A swing foot's sample: position and its rates, rpy (from ``q`` (3, 6), rows value, rate,
    second rate of (x, y, z, roll, pitch, yaw)) and the world angular velocity ``w`` and
    acceleration ``dw`` into ``feet[:, foot]``; not in contact."""
    contact[foot] = False
    weight[foot] = 0.0
    for k in range(3):
        for i in range(3):
            feet[i, foot, k] = q[i, k]
        feet[3, foot, k] = q[0, 3 + k]
        feet[4, foot, k] = w[k]
        feet[5, foot, k] = dw[k]
