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

import numpy as np

from toro_gym.constants import CONTROL_DT
from toro_gym.control.mpc import MomentumMPC, MomentumMPCConfig, u_to_wrenches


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
        self._f_cur = np.zeros((2, 6))
        self._f_prev = np.zeros((2, 6))
        self._cur = np.zeros(13)  # (c0, l0, k0, F, t0) of the current plan
        self._prev = np.zeros(13)  # ... and of the previous one, for the cross-fade
        self._ref_new = np.zeros(9)
        self._ref_old = np.zeros(9)
        self._force = np.zeros(3)
        self._cop_ref = np.zeros((n, 2))
        self._x_ref = np.zeros((n, 9))
        self.solves = 0

    def due(self, tick: int) -> bool:
        """True on the ticks where a new plan is computed."""
        return tick % self.every == 0

    def plan(self, t: float, x0: np.ndarray, reference) -> None:
        """Solve from the state ``x0 = (c, l, k)`` at time ``t`` along ``reference``
        (a :class:`~toro_gym.planning.reference.WalkingReference`)."""
        knots = reference.sample_many(t + self._knots)
        # targets at the end of each stage (knots 1..N); feet and contacts over it (knots 0..N-1)
        self._cop_ref[:] = knots["vrp"][1:, 0:2]
        self._x_ref[:, 0:3] = knots["com_pos"][1:]
        self._x_ref[:, 3:6] = self.m * knots["com_vel"][1:]
        self._x_ref[:, 6:9] = 0.0
        contact = knots["contact"][:-1]
        lone = ~contact.any(axis=1)
        if lone.any():  # no flight phases in a walk; guard against a planner edge
            contact = contact.copy()
            contact[lone] = True
        u = self.mpc.solve(x0, self._cop_ref, self._x_ref, knots["foot_pos"][:-1], contact)
        self._f_prev[:] = self._f_cur
        self._f_cur[:] = u_to_wrenches(u[0])
        self._force[:] = self._f_cur[:, 0:3].sum(axis=0)
        self._prev[:] = self._cur
        self._cur[0:9] = x0
        self._cur[9:12] = self._force
        self._cur[12] = t
        if self.solves == 0:
            self._prev[:] = self._cur
            self._f_prev[:] = self._f_cur
        self.solves += 1

    def _integrate(self, plan: np.ndarray, t: float, out: np.ndarray) -> None:
        """CoM position, velocity, acceleration (9,) of a plan (c0, l0, k0, F, t0) at time ``t``."""
        tau = t - plan[12]
        a = plan[9:12] / self.m + self.g
        v0 = plan[3:6] / self.m
        out[0:3] = plan[0:3] + v0 * tau + 0.5 * a * tau * tau
        out[3:6] = v0 + a * tau
        out[6:9] = a

    def apply(self, t: float, sample) -> None:
        """Overwrite the CoM references of ``sample`` with the plan integrated to time ``t`` (the
        first stage's wrench held: exact for the momentum dynamics) and set ``f_grf_d``, both
        cross-faded from the previous plan over the first MPC interval after a solve."""
        new, old = self._ref_new, self._ref_old
        self._integrate(self._cur, t, new)
        s = min((t - self._cur[12]) / self.cfg.dt, 1.0)
        self.f_grf_d[:] = self._f_cur
        if s < 1.0:
            self._integrate(self._prev, t, old)
            new *= s
            new += (1.0 - s) * old
            self.f_grf_d *= s
            self.f_grf_d += (1.0 - s) * self._f_prev
        sample.com_pos[:] = new[0:3]
        sample.com_vel[:] = new[3:6]
        sample.com_acc[:] = new[6:9]
