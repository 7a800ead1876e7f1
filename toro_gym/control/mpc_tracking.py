"""The momentum MPC inside the 1 kHz loop: it turns the walking reference into centroidal references
for the whole-body controller.

Every ``MomentumMPCConfig.dt`` the MPC (:mod:`toro_gym.control.mpc`) is solved from the current
momentum state ``x = (c, l, k)`` over the next ``N`` stages of the walking reference:

- CoP reference: the VRP's horizontal position. With zero angular momentum rate the CoP of a
  DCM/VRP walk is the VRP's ground projection (the VRP is the CMP lifted by Delta z), so the
  seed's CoP-tracking MPC and the paper's DCM planner share one reference.
- state reference: ``c = x_c^d``, ``l = m xdot_c^d``, ``k = 0``; feet and contacts per stage from
  the plan.

Between solves the first stage's wrench is held and the momentum is integrated exactly
(piecewise-constant wrench). A new plan starts from the measured state, so it differs slightly from
the old one at the solve instant; to keep the commanded torques free of steps (the paper's point),
the references cross-fade linearly from the previous plan to the new one over one MPC interval. The
whole-body controller receives, as the issue allows
("f_grf^d in the QP (14), and/or ... the momentum references of the CoM task"), both:

1. the CoM task references of (9) and (12) — ``x_c^d``, ``xdot_c^d`` from the integrated plan and
   ``xddot_c^d = sum F / m + g`` — so the MPC's CoP/CoM/momentum trade-off shapes the CoM motion;
2. ``f_grf^d`` of (14), the planned foot wrenches: the QP's regularization target, which decides
   the split of the CoM wrench between the feet and the CoP under each foot.

Why not f_grf^d alone: with ``Q_c >> Q_f`` (the paper's choice) the QP only uses ``f_grf^d`` in the
null space of the CoM wrench, so the MPC weights would change the foot wrench split and nothing
else; the env's action scales those weights, so they must reach the CoM motion.

The planned angular-momentum rate is *not* passed on: in the paper's controller the waist
orientation task (9) holds the body's rotation, and adding ``k_dot`` to the CoM wrench of the QP
without a matching body acceleration in (12) / (16) is not realized (measured: the commanded ankle
torques move, the body's angular momentum and the measured CoP do not). So in closed loop the CoP
moves through the CoM, and the angular-momentum weight acts through the plan's CoM trajectory.
"""

from __future__ import annotations

import math

import numpy as np

from toro_gym._jit import kernel
from toro_gym.constants import CONTROL_DT
from toro_gym.control.momentum_model import reference_wrenches, u_to_wrenches
from toro_gym.control.mpc import MomentumMPC, MomentumMPCConfig
from toro_gym.planning.reference import ReferenceSample

STAGES_PER_PIECE = 4
"""Riccati stages per piece of the preparation spread over ticks (:meth:`MPCTracking.prepare_tick`):
with N = 20, one piece of reference knots (and the wrenches realizing them, the MPC's ``u_bar``), one
of stage models, one of their discretization, then 5 of 4 stages each, on the 8 ticks before a solve
(each piece 20-60 us in the loop; measured with ``eval.bench``'s per-phase p99)."""
_DONE = object()


class MPCTracking:
    """Runs a :class:`MomentumMPC` every ``config.dt`` along a walking reference."""

    def __init__(self, config: MomentumMPCConfig):
        self.mpc = MomentumMPC(config)
        self.cfg = config
        self.m = config.mass
        self.g = np.array([0.0, 0.0, -config.gravity])
        self.every = max(1, round(config.dt / CONTROL_DT))
        n = config.horizon
        self._knots = np.arange(n + 1) * config.dt
        self.f_grf_d = np.zeros((2, 6))
        """(2, 6) planned foot wrenches at the last :meth:`apply`, world (LEFT, RIGHT)."""
        self.com_ref = np.zeros((3, 3))
        """(3, 3) the CoM position, velocity and acceleration references at the last :meth:`apply`
        (rows), world: what the WBC's CoM task tracks instead of the planner's."""
        self._f_cur = np.zeros((2, 6))
        self._f_prev = np.zeros((2, 6))
        self._cur = np.zeros(13)  # (c0, l0, k0, F, t0) of the current plan
        self._prev = np.zeros(13)  # ... and of the previous one, for the cross-fade
        self._cop_ref = np.zeros((n, 2))
        self._x_ref = np.zeros((n, 9))
        self.solves = 0
        # the reference at the knots of the last solve (see _sample_knots)
        self._k_com = np.zeros((n + 1, 3))
        self._k_vel = np.zeros((n + 1, 3))
        self._k_vrp = np.zeros((n + 1, 3))
        self._k_feet = np.zeros((n + 1, 2, 3))
        self._k_contact = np.zeros((n + 1, 2), dtype=bool)
        self._k_sample = ReferenceSample()
        self._k_owner = None
        self._k_revision = -1
        self._k_t = 0.0
        self._prepared: tuple | None = None  # (reference, revision, t, multipliers) of the last prepare
        self._gen = None  # the preparation in progress (prepare_tick)
        self._gen_token: tuple | None = None  # ... what it was started for
        self._gen_left = 0  # ... and its pieces still to run
        self._pieces = 3 + math.ceil(n / STAGES_PER_PIECE)
        self._ahead = not config.linearize_once and self._pieces < self.every

    def due(self, tick: int) -> bool:
        """True on the ticks where a new plan is computed."""
        return tick % self.every == 0

    def _stage_references(self, t: float, reference) -> np.ndarray:
        """The MPC's references for a solve at ``t``: targets at the end of each stage (knots
        1..N), feet and contacts over it (knots 0..N-1); returns the stage contacts."""
        self._sample_knots(t, reference)
        contact = np.empty((self.cfg.horizon, 2), dtype=bool)
        _stage_arrays(self._k_com, self._k_vel, self._k_vrp, self._k_contact, self.m, self._cop_ref,
                      self._x_ref, contact)
        return contact

    def _preparation(self, t: float, reference, x_lin: np.ndarray | None, stages_per_step: int):
        """Generator: the preparation phase of the solve at ``t`` (:meth:`MomentumMPC.prepare_steps`),
        one piece per ``next``; valid for that solve while the reference (its ``revision``) and
        the MPC weights stay as they were when it started."""
        token = self._token(t, reference)
        self._prepared = None
        contact = self._stage_references(t, reference)
        cfg, p_feet = self.cfg, self._k_feet[:-1]
        # the MPC's default u_bar, here rather than with the stage models (the heaviest piece)
        u_bar = reference_wrenches(self._x_ref, self._cop_ref, p_feet, contact, cfg.dt, cfg.mass, cfg.gravity)
        if stages_per_step:
            yield
        steps = self.mpc.prepare_steps(self._cop_ref, self._x_ref, p_feet, contact, u_bar=u_bar,
                                       x_lin=x_lin, stages_per_step=stages_per_step)
        for _ in steps:
            yield
        self._prepared = token

    def prepare(self, t: float, reference, x_lin: np.ndarray | None = None) -> None:
        """The whole preparation phase of the solve at ``t`` now. ``x_lin``: the state, for
        ``linearize_once`` (whose models depend on it)."""
        for _ in self._preparation(t, reference, x_lin, 0):
            pass

    def prepare_tick(self, tick: int, reference) -> None:
        """Advance the preparation of the next solve (call once per tick, after the controller).
        Its pieces (3 + N / ``STAGES_PER_PIECE``) run one per tick on the ticks just before the solve
        tick, so no tick carries the whole solve. A preparation voided on the way (a replan, a
        stance-foot relocation at lift-off, new weights) starts again at once and catches up, with
        as many pieces per tick as it takes to finish before the solve tick; one voided on the solve
        tick itself is redone by :meth:`plan`."""
        if not self._ahead:
            return
        phase = tick % self.every
        start = self.every - self._pieces
        if phase < start:
            return
        t = (tick - phase + self.every) * CONTROL_DT
        if phase == start or not self._matches(self._gen_token, t, reference):
            self._gen = self._preparation(t, reference, None, STAGES_PER_PIECE)
            self._gen_token, self._gen_left = self._token(t, reference), self._pieces
        for _ in range(-(-self._gen_left // (self.every - phase))):
            self._gen_left -= 1
            if next(self._gen, _DONE) is _DONE:
                self._gen_left = 0

    def _token(self, t: float, reference) -> tuple:
        """What a preparation depends on besides the solve time: the reference (and its revision)
        and the MPC weights."""
        return (reference, reference.revision, t, self.mpc.multipliers)

    def _matches(self, token: tuple | None, t: float, reference) -> bool:
        return (token is not None and token[0] is reference and token[1] == reference.revision
                and abs(token[2] - t) < 1e-9 and token[3] == self.mpc.multipliers)

    def _prepared_for(self, t: float, reference) -> bool:
        return self._matches(self._prepared, t, reference)

    def plan(self, t: float, x0: np.ndarray, reference) -> None:
        """Solve from the state ``x0 = (c, l, k)`` at time ``t`` along ``reference``
        (a :class:`~toro_gym.planning.reference.WalkingReference`), reusing the preparation of
        :meth:`prepare` when it is still valid."""
        if self.cfg.linearize_once:
            self.prepare(t, reference, x_lin=x0)
        elif not self._prepared_for(t, reference):
            self.prepare(t, reference)
        u = self.mpc.feedback(x0)
        _new_plan(np.asarray(x0, dtype=float), t, u_to_wrenches(u[0]), self.solves == 0, self._cur,
                  self._prev, self._f_cur, self._f_prev)
        self.solves += 1

    def _sample_knots(self, t: float, reference) -> None:
        """The reference at the knots ``t + i dt``, i = 0..N. One solve later the knots are the same
        times shifted by one, so unless the reference changed since (its ``revision``), only the new
        last knot is sampled (1 sample instead of N + 1)."""
        n = self.cfg.horizon
        shifted = (
            reference is self._k_owner
            and reference.revision == self._k_revision
            and abs(t - self._k_t - self.cfg.dt) < 1e-9
        )
        first = n if shifted else 0
        knots = self._k_com, self._k_vel, self._k_vrp, self._k_feet, self._k_contact
        if shifted:
            _shift_knots(*knots)
        s = self._k_sample
        for i in range(first, n + 1):
            reference.sample(t + self._knots[i], s)
            _set_knot(i, s.com_pos, s.com_vel, s.vrp, s.foot_pos, s.contact, *knots)
        self._k_owner, self._k_revision, self._k_t = reference, reference.revision, t

    def apply(self, t: float) -> None:
        """Set ``com_ref`` to the plan integrated to time ``t`` (the first stage's wrench held: exact
        for the momentum dynamics) and ``f_grf_d``, both cross-faded from the previous plan over the
        first MPC interval after a solve."""
        _apply(self._cur, self._prev, self._f_cur, self._f_prev, t, self.cfg.dt, self.m, self.g,
               self.f_grf_d, self.com_ref)


@kernel
def _new_plan(x0, t, f_new, first, cur, prev, f_cur, f_prev):  # pragma: no cover
    """:meth:`MPCTracking.plan`'s bookkeeping: the current plan (c0, l0, k0, F, t0) and its first
    stage's foot wrenches become the previous ones (the first plan is both), ``F`` the wrenches'
    total force."""
    for i in range(2):
        for k in range(6):
            f_prev[i, k] = f_cur[i, k]
            f_cur[i, k] = f_new[i, k]
    for k in range(13):
        prev[k] = cur[k]
    for k in range(9):
        cur[k] = x0[k]
    for k in range(3):
        cur[9 + k] = f_cur[0, k] + f_cur[1, k]
    cur[12] = t
    if first:
        for k in range(13):
            prev[k] = cur[k]
        for i in range(2):
            for k in range(6):
                f_prev[i, k] = f_cur[i, k]


@kernel
def _integrate(plan, t, m, g, out):  # pragma: no cover
    """CoM position, velocity, acceleration (9,) of a plan (c0, l0, k0, F, t0) at time ``t``."""
    tau = t - plan[12]
    for k in range(3):
        a = plan[9 + k] / m + g[k]
        v0 = plan[3 + k] / m
        out[k] = plan[k] + v0 * tau + 0.5 * a * tau * tau
        out[3 + k] = v0 + a * tau
        out[6 + k] = a


@kernel
def _apply(cur, prev, f_cur, f_prev, t, dt, m, g, f_grf_d, com_ref):  # pragma: no cover
    """:meth:`MPCTracking.apply`: ``s = (t - t_solve) / dt`` fades from the previous plan (0) to the
    current one (1); ``com_ref`` (3, 3) rows position, velocity, acceleration."""
    new = np.empty(9)
    old = np.empty(9)
    _integrate(cur, t, m, g, new)
    s = min((t - cur[12]) / dt, 1.0)
    if s < 1.0:
        _integrate(prev, t, m, g, old)
        for k in range(9):
            new[k] = s * new[k] + (1.0 - s) * old[k]
        for i in range(2):
            for k in range(6):
                f_grf_d[i, k] = s * f_cur[i, k] + (1.0 - s) * f_prev[i, k]
    else:
        for i in range(2):
            for k in range(6):
                f_grf_d[i, k] = f_cur[i, k]
    for r in range(3):
        for k in range(3):
            com_ref[r, k] = new[3 * r + k]


@kernel
def _shift_knots(k_com, k_vel, k_vrp, k_feet, k_contact):  # pragma: no cover
    """Knots 1..N of the last solve's reference become knots 0..N-1 (:meth:`MPCTracking._sample_knots`)."""
    for i in range(k_com.shape[0] - 1):
        for a in range(3):
            k_com[i, a] = k_com[i + 1, a]
            k_vel[i, a] = k_vel[i + 1, a]
            k_vrp[i, a] = k_vrp[i + 1, a]
            for f in range(2):
                k_feet[i, f, a] = k_feet[i + 1, f, a]
        for f in range(2):
            k_contact[i, f] = k_contact[i + 1, f]


@kernel
def _set_knot(i, com, vel, vrp, feet, contact, k_com, k_vel, k_vrp, k_feet, k_contact):  # pragma: no cover
    """Knot ``i`` from a reference sample."""
    for a in range(3):
        k_com[i, a] = com[a]
        k_vel[i, a] = vel[a]
        k_vrp[i, a] = vrp[a]
        for f in range(2):
            k_feet[i, f, a] = feet[f, a]
    for f in range(2):
        k_contact[i, f] = contact[f]


@kernel
def _stage_arrays(k_com, k_vel, k_vrp, k_contact, m, cop_ref, x_ref, contact):  # pragma: no cover
    """:meth:`MPCTracking._stage_references` from the knots: CoP references (the VRP's xy), CoM and
    linear momentum targets at knots 1..N, the contacts of knots 0..N-1; a stage with no foot in
    contact gets both (no flight phases in a walk; a guard against a planner edge)."""
    for i in range(cop_ref.shape[0]):
        cop_ref[i, 0] = k_vrp[i + 1, 0]
        cop_ref[i, 1] = k_vrp[i + 1, 1]
        for a in range(3):
            x_ref[i, a] = k_com[i + 1, a]
            x_ref[i, 3 + a] = m * k_vel[i + 1, a]
        flight = not (k_contact[i, 0] or k_contact[i, 1])
        for f in range(2):
            contact[i, f] = k_contact[i, f] or flight
