"""Contact-wrench QP of the whole-body controller (paper eqs. (11)-(14), transitions (24)-(25)).

Formulation
-----------
The two foot wrenches ``w_i = (f_i, tau_i)`` (world frame, acting ON the robot at the sole centre
``p_i``, i = LEFT, RIGHT) map to the wrench about the CoM through the grasp map
(``J_grf,c^T`` of (11) in CoM coordinates)::

    G = [G_0 G_1],   G_i = [[I3, 0], [skew(r_i), I3]],   r_i = p_i - x_c   (world),

and the QP (13)-(14) with the CoM equality (11) as a soft constraint is::

    min_f  1/2 (G f - b)^T Q_c (G f - b) + 1/2 (u - u_d)^T Q_f (u - u_d),
    b = w_ff,c - w_g - w_c_imp   (given by the caller; (0, 0, m g, 0, 0, 0) at rest).

**Variables in the foot frames.** The QP is solved for the *local* wrenches
``u_i = blockdiag(R_i^T, R_i^T) w_i`` (``R_i`` = ``R_foot_world``), so ``f = T u`` with
``T = blockdiag(R_0, R_0, R_1, R_1)`` and ``A = G T``. Then every contact constraint is a simple
bound on ``u`` or a row of a *constant* matrix ``blockdiag(C, C)`` (20 x 12): only ``H``, the
linear term and the bounds change per tick. ``Q_f`` weights the local components
(``f_x, f_y, f_z, tau_x, tau_y, tau_z`` of each foot), and ``u_d`` is the desired wrench ``f_d``
rotated into the foot frames: a regularization that does not depend on the heading of the feet.
``Q_c >> Q_f``: the CoM task wins whenever the contact constraints allow it, and the QP is never
infeasible.

Contact constraints (foot frame, per foot; ``mu_p = mu / sqrt(2)`` makes the pyramid *inner* to
the Coulomb cone of coefficient ``mu``, ``c_x = W/2 - margin``, ``c_y = L/2 - margin``)::

    f_min <= f_z <= f_max                           unilateral, bounded normal force
    |f_x| <= mu_p f_z,  |f_y| <= mu_p f_z           linearized friction pyramid
    |tau_x| <= c_x f_z,  |tau_y| <= c_y f_z         CoP inside the (shrunk) sole rectangle
    |tau_z| <= mu_z f_z                             bounded yaw torque

written as the default box ``lo <= u_i <= hi`` with ``lo = (-mu_p, -mu_p, f_min/f_max, -c_x,
-c_y, -mu_z) f_max``, ``hi = (mu_p, mu_p, 1, c_x, c_y, mu_z) f_max`` (the components other than
``f_z`` are implied by the rows at full stance; they matter during transitions) and the homogeneous
rows ``C u_i <= 0`` (10 rows).

Continuous wrench transitions (25), generalized to all 6 components
--------------------------------------------------------------------
Each foot has a weight ``alpha_i`` in [0, 1] (0: swing, or the first instant after touchdown /
the last before lift-off; 1: full stance) and the impedance wrench ``w_imp_i`` the swing-foot
task (24) commands at that instant (world; ``u_imp_i`` in the foot frame). The constraints are::

    alpha lo + (1 - alpha) u_imp  <=  u_i  <=  alpha hi + (1 - alpha) u_imp
    C u_i  <=  (1 - alpha) max(C u_imp, 0)

* ``alpha = 1``: the default constraints. ``alpha = 0``: the box collapses to ``u_i = u_imp``,
  i.e. the foot wrench is pinned to its impedance wrench (this is also how a swing foot is
  handled: the QP then solves for the other foot only). The rows hold there since
  ``C u_imp <= max(C u_imp, 0)``.
* Always feasible: for any ``w_0`` that satisfies the defaults (e.g. ``f_z = f_min``, the rest 0)
  the point ``alpha w_0 + (1 - alpha) u_imp`` satisfies the box (``lo <= w_0 <= hi``, blended with
  the same weights) and the rows (``alpha C w_0 + (1 - alpha) C u_imp <= 0 + (1 - alpha)
  max(C u_imp, 0)``). This point is the fallback of `ContactQP.solve`.
* Continuous in ``alpha`` (and in ``u_imp``, ``b``, ``r_i``, ``R_i``): all bounds are continuous
  (piecewise linear) functions of ``alpha`` and ``u_imp``, the feasible set is never empty and the
  cost is strongly convex (``Q_f > 0``); the minimizer of a strongly convex QP is Lipschitz in the
  right-hand side of its linear constraints and in its linear term (Mangasarian & Shiau 1987), so
  the foot wrenches, hence the torques (23), change continuously through touchdown and lift-off.

Edge contacts (paper Section II-B, :mod:`toro_gym.planning.edge`)
------------------------------------------------------------------
Each foot has a CoP-edge weight ``e`` in [0, 1] and a pivot weight ``p`` in [0, 1]. The CoP's x bounds
in the foot frame move from the shrunk sole to the front edge ``h = L/2``::

    x_min = -c_y + e (h - d + c_y),    x_max = c_y + e (h - c_y),    x_min <= -tau_y / f_z <= x_max,

i.e. the two ``tau_y`` rows become ``tau_y + x_min f_z <= 0`` and ``-tau_y - x_max f_z <= 0`` (the only
rows that change with time: their ``f_z`` coefficients). At ``e = 1`` the contact is a line on the
front edge: the ground cannot resist a moment about it, ``m = tau_y + h f_z = 0`` (to within the
band ``d = LINE_BAND``: two opposite rows with equal bounds make quadprog report inconsistent
constraints). While the foot
pivots on the edge (``p > 0``) that moment is the swing impedance's instead, ``m = p m_imp`` with
``m_imp = (tau_y + h f_z)(u_imp)`` clipped to ``+-m_cap = +-c_y f_max / 2`` (both rows get ``+- alpha p
m_imp`` on their upper bounds), so the foot's pitch is held to its reference by (24) while the other
five components stay the contact's (``m_grf`` between 6 and 12). The bounds are continuous in ``e``,
``p``; the point ``w_0 = (0, 0, f_min, 0, p m_imp - h f_min, 0)`` keeps the QP feasible (``|tau_y| <=
c_y f_max`` since ``|p m_imp| <= c_y f_max / 2``), so the argument above carries over.

The QP always has 12 variables and 12 bounds + 20 rows, whatever the contact state.
"""

from __future__ import annotations

import itertools
import math
import time
import warnings
from dataclasses import dataclass

import numpy as np

from toro_gym._jit import kernel
from toro_gym._validate import check_choice, check_range
from toro_gym.constants import FOOT_LENGTH, FOOT_WIDTH

BACKENDS = ("daqp", "quadprog", "qpsolvers_daqp", "qpsolvers_quadprog", "qpsolvers_osqp")
"""Implemented QP backends: ``daqp`` / ``quadprog`` call the packages' own APIs (``daqp.Model`` keeps
its workspace and warm-starts from the previous active set); ``qpsolvers_*`` go through
``qpsolvers.solve_problem``. ``qpsolvers_osqp`` is inexact at its default tolerances."""

N_VAR = 12
"""QP variables: the two local foot wrenches ``(u_left, u_right)``, 6 each."""
N_ROW = 20
"""General constraint rows: 10 homogeneous rows (friction, CoP, yaw torque) per foot."""
LINE_BAND = 1e-4
"""m: how far behind the front edge a line contact's CoP may be (``0 <= m <= LINE_BAND f_z``)."""

_OWNER = "ContactQPConfig"
_NO_BOUND = 1e30


@dataclass(frozen=True)
class ContactQPConfig:
    """Weights, contact limits and backend of the contact-wrench QP (SI units).

    ``mu`` is the Coulomb coefficient; the pyramid uses ``mu / sqrt(2)`` so it lies inside the cone.
    ``mu_z`` (m) bounds the yaw torque, ``|tau_z| <= mu_z f_z``: uniform pressure on the
    0.22 m x 0.12 m sole could resist ``mu * 0.067 m * f_z`` (0.047 m at mu = 0.7), but that
    limit shrinks as tangential force and CoP offset grow (limit surface), which the decoupled
    rows ignore, so the default takes about half of it. ``cop_margin`` (m) shrinks the sole
    rectangle on every side. ``q_c`` weights the CoM wrench residual ``(f_c, tau_c)`` [N, N m],
    ``q_f`` the local foot wrench components ``(f_x, f_y, f_z, tau_x, tau_y, tau_z)``
    of both feet; ``min(q_c) / max(q_f)`` must be at least 100 (``Q_c >> Q_f``). ``max_iter``
    caps the active-set / ADMM iterations of daqp and OSQP (quadprog has no cap).
    """

    mu: float = 0.7
    mu_z: float = 0.02
    f_min: float = 50.0
    f_max: float = 900.0
    cop_margin: float = 0.01
    q_c: tuple[float, ...] = (1e3,) * 6
    q_f: tuple[float, ...] = (1e-3,) * 6
    backend: str = "daqp"
    max_iter: int = 1000

    def __post_init__(self) -> None:
        check_range(_OWNER, "mu", self.mu, 0.0, 2.0, lo_open=True)
        check_range(_OWNER, "mu_z", self.mu_z, 0.0, 0.1, unit="m", lo_open=True)
        check_range(_OWNER, "f_min", self.f_min, 0.0, 5000.0, unit="N")
        check_range(_OWNER, "f_max", self.f_max, max(self.f_min, 0.0), 1e4, unit="N", lo_open=True)
        check_range(_OWNER, "cop_margin", self.cop_margin, 0.0, min(FOOT_LENGTH, FOOT_WIDTH) / 2,
                    unit="m", hi_open=True)
        for name in ("q_c", "q_f"):
            weights = getattr(self, name)
            if not isinstance(weights, tuple) or len(weights) != 6:
                raise ValueError(f"{_OWNER}.{name} = {weights!r}: must be a tuple of 6 weights")
            for k, q in enumerate(weights):
                check_range(_OWNER, f"{name}[{k}]", q, 0.0, 1e12, lo_open=True)
        check_range(_OWNER, "q_c/q_f", min(self.q_c) / max(self.q_f), 1e2)
        check_choice(_OWNER, "backend", self.backend, BACKENDS)
        if not isinstance(self.max_iter, int) or isinstance(self.max_iter, bool):
            raise ValueError(f"{_OWNER}.max_iter = {self.max_iter!r}: must be an int in [1, 1e+06]")
        check_range(_OWNER, "max_iter", self.max_iter, 1, 1e6)

    def limits(self) -> tuple[float, float, float]:
        """``(mu_p, c_x, c_y)``: pyramid slope ``mu / sqrt(2)`` and CoP half-extents [m] of the sole."""
        return self.mu / math.sqrt(2.0), FOOT_WIDTH / 2 - self.cop_margin, FOOT_LENGTH / 2 - self.cop_margin

    def default_box(self) -> tuple[np.ndarray, np.ndarray]:
        """Default bounds ``(lo, hi)`` on a local foot wrench at full stance, each (6,) [N, N m]."""
        mu_p, c_x, c_y = self.limits()
        hi = self.f_max * np.array([mu_p, mu_p, 1.0, c_x, c_y, self.mu_z])
        lo = -hi
        lo[2] = self.f_min
        return lo, hi

    def rows(self) -> np.ndarray:
        """The homogeneous rows ``C`` (10, 6), ``C u <= 0`` on a local foot wrench at full stance.

        Row pairs: ``+-f_x``, ``+-f_y`` (slope ``mu_p``), ``+-tau_x`` (``c_x``), ``+-tau_y``
        (``c_y``), ``+-tau_z`` (``mu_z``), each minus its slope times ``f_z``.
        """
        mu_p, c_x, c_y = self.limits()
        C = np.zeros((10, 6))
        for k, (component, slope) in enumerate(((0, mu_p), (1, mu_p), (3, c_x), (4, c_y), (5, self.mu_z))):
            C[2 * k, component], C[2 * k + 1, component] = 1.0, -1.0
            C[2 * k : 2 * k + 2, 2] = -slope
        return C


class ContactQP:
    """The contact-wrench QP with preallocated buffers; one instance per controller.

    After `solve`: ``last_status`` ("optimal" or the backend's failure), ``nonoptimal`` (True when
    the backend did not report an optimum; the returned wrenches are then the always-feasible
    fallback ``alpha w_0 + (1 - alpha) u_imp`` of the module docstring (foot frames), with
    ``w_0 = (0, 0, f_z0, 0, 0, 0)``, ``f_z0 = b_z / max(alpha_0 + alpha_1, 1)`` clipped to
    [f_min, f_max]: pinned feet keep ``w_imp``, stance feet carry the vertical demand only),
    ``solve_time_us`` (wall time of the whole call, µs), ``backend_time_us`` (the part spent in
    the backend; the rest builds H, f and the bounds).
    """

    def __init__(self, config: ContactQPConfig | None = None) -> None:
        self.config = ContactQPConfig() if config is None else config
        cfg = self.config
        C_foot = cfg.rows()
        self._C = np.zeros((N_ROW, N_VAR))
        self._C[:10, :6] = self._C[10:, 6:] = C_foot
        c_y = cfg.limits()[2]
        half = FOOT_LENGTH / 2
        self._edge_par = np.array([c_y, half, 0.5 * c_y * cfg.f_max, LINE_BAND])  # c_y, h, m_cap, d
        self._edge_share_cap = (c_y * cfg.f_max - self._edge_par[2]) / half
        self._zero_edge = np.zeros((2, 2))
        self._edge_on = False  # edge weights were non-zero at the last solve: C differs from its default
        self._sqrt_qc = np.sqrt(cfg.q_c)
        self._q_f = np.tile(cfg.q_f, 2)
        self._box_lo, self._box_hi = cfg.default_box()
        self._zero_fd = np.zeros((2, 6))
        # The cost is 1/2 |A_bar u - b_bar|^2 with A_bar = [sqrt(Q_c) G T; sqrt(Q_f)] (18, 12) and
        # b_bar = [sqrt(Q_c) b; sqrt(Q_f) u_d], so H = A_bar^T A_bar and f = -A_bar^T b_bar (_qp_data).
        self._H = np.zeros((N_VAR, N_VAR))
        self._f = np.zeros(N_VAR)
        self._beta_u_imp = np.zeros((2, 6))  # (1 - alpha) u_imp, foot frames
        # daqp layout: 12 simple bounds first, then the 20 rows (no lower bound)
        self._bounds = np.full((2, N_VAR + N_ROW), -_NO_BOUND)
        self._blower, self._bupper = self._bounds
        self._u_fallback = np.zeros((2, 2, 3))  # [foot, force/torque, xyz]
        self._out = np.zeros((2, 6))
        self._out3 = self._out.reshape(2, 2, 3)

        self.last_status = "not solved"
        self.nonoptimal = False
        self.solve_time_us = 0.0
        self.backend_time_us = 0.0
        self._backend_solve = getattr(self, f"_setup_{cfg.backend}")()

    # ------------------------------------------------- backends: solve(alpha) -> (u or None, status)
    def _setup_daqp(self):
        import daqp

        model = daqp.Model()
        self._build(np.zeros((2, 3)), np.tile(np.eye(3), (2, 1, 1)), np.ones(2), np.zeros((2, 6)),
                    np.zeros(6), None, None)
        model.setup(self._H, self._f, self._C, self._bupper, self._blower,
                    np.zeros(N_VAR + N_ROW, dtype=np.intc))
        settings = model.settings
        settings["iter_limit"] = self.config.max_iter
        model.settings = settings

        def solve(alpha, rows_changed):
            # a pinned foot (lo == hi) needs no special case: daqp takes it as an equality
            model.update(H=self._H, f=self._f, A=self._C if rows_changed else None, bupper=self._bupper,
                         blower=self._blower)
            x, _, exitflag, _ = model.solve()
            return x, "optimal" if exitflag == 1 else f"daqp exitflag {exitflag}"

        return solve

    def _pinned_layouts(self) -> dict[tuple[bool, bool], tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Per ``(alpha_left == 0, alpha_right == 0)``: (pinned variables, free variables, free rows).

        quadprog reports "constraints are inconsistent" for a box with ``lo == hi``, so the backends
        built on it get a pinned foot as 6 equalities and drop its box and rows (implied there).
        """
        def indices(blocks):
            return np.concatenate(blocks) if blocks else np.zeros(0, dtype=int)

        layouts = {}
        for pinned in itertools.product((False, True), repeat=2):
            layouts[pinned] = (
                indices([np.arange(6 * i, 6 * i + 6) for i in range(2) if pinned[i]]),
                indices([np.arange(6 * i, 6 * i + 6) for i in range(2) if not pinned[i]]),
                indices([np.arange(10 * i, 10 * i + 10) for i in range(2) if not pinned[i]]),
            )
        return layouts

    def _setup_quadprog(self):
        import quadprog

        # min 1/2 x^T H x - a^T x  s.t.  C_qp^T x >= b_qp, the first meq as equalities; b_qp is
        # gathered from [lo, -hi, -row_ub]: pinned x = lo, free x >= lo, -x >= -hi, -C x >= -row_ub
        source = np.zeros(2 * N_VAR + N_ROW)
        a = np.zeros(N_VAR)
        eye = np.eye(N_VAR)
        layouts = {}
        for pinned, (eq, free, rows) in self._pinned_layouts().items():
            C_qp = np.hstack([eye[:, eq], eye[:, free], -eye[:, free], -self._C[rows].T])
            gather = np.concatenate([eq, free, N_VAR + free, 2 * N_VAR + rows])
            layouts[pinned] = (C_qp, gather, np.zeros(gather.size), eq.size, rows)

        def solve(alpha, rows_changed):
            C_qp, gather, b_qp, meq, rows = layouts[alpha[0] == 0.0, alpha[1] == 0.0]
            if rows_changed:
                C_qp[:, C_qp.shape[1] - rows.size:] = -self._C[rows].T
            np.negative(self._f, out=a)
            np.copyto(source[:N_VAR], self._blower[:N_VAR])
            np.negative(self._bupper, out=source[N_VAR:])
            np.take(source, gather, out=b_qp)
            try:
                return quadprog.solve_qp(self._H, a, C_qp, b_qp, meq)[0], "optimal"
            except ValueError as err:
                return None, f"quadprog: {err}"

        return solve

    def _setup_qpsolvers(self, solver: str, **options):
        import qpsolvers

        layouts = self._pinned_layouts()
        eye = np.eye(N_VAR)

        def solve(alpha, rows_changed):
            eq, _, rows = layouts[alpha[0] == 0.0, alpha[1] == 0.0]
            lb, ub = self._blower[:N_VAR].copy(), self._bupper[:N_VAR].copy()
            lb[eq], ub[eq] = -_NO_BOUND, _NO_BOUND
            problem = qpsolvers.Problem(self._H, self._f, self._C[rows], self._bupper[N_VAR + rows],
                                        eye[eq] if eq.size else None, self._blower[eq] if eq.size else None,
                                        lb, ub)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # OSQP: qpsolvers converts P and G to CSC itself
                solution = qpsolvers.solve_problem(problem, solver=solver, **options)
            return solution.x, "optimal" if solution.found else f"qpsolvers {solver}: not found"

        return solve

    def _setup_qpsolvers_daqp(self):
        return self._setup_qpsolvers("daqp", iter_limit=self.config.max_iter)

    def _setup_qpsolvers_quadprog(self):
        return self._setup_qpsolvers("quadprog")

    def _setup_qpsolvers_osqp(self):
        return self._setup_qpsolvers("osqp", max_iter=self.config.max_iter)

    # ------------------------------------------------------------------------------ problem data
    def _build(self, r_foot_com_world, R_foot_world, alpha, w_imp, b, f_d, edge) -> None:
        """Fill H, f, the bounds and the edge rows of C in place."""
        _qp_data(r_foot_com_world, R_foot_world, alpha, w_imp, b, self._zero_fd if f_d is None else f_d,
               self._zero_edge if edge is None else edge, self._edge_par,
               self._sqrt_qc, self._q_f, self._C, self._box_lo, self._box_hi,
               self._H, self._f, self._bounds, self._beta_u_imp)

    def _fallback(self, alpha: np.ndarray, b: np.ndarray, edge: np.ndarray | None) -> np.ndarray:
        """The feasible point ``alpha w_0 + (1 - alpha) u_imp`` (2, 2, 3), foot frames; on an edge
        contact ``w_0`` puts the CoP at the sole's centre or the nearest CoP bound, with the pivot's
        moment, and carries at most ``(c_y f_max - m_cap) / h`` (so it stays in the box)."""
        share = float(np.clip(b[2] / max(float(alpha.sum()), 1.0), self.config.f_min, self.config.f_max))
        u = self._u_fallback
        np.copyto(u, self._beta_u_imp.reshape(2, 2, 3))
        for i in range(2):
            f_z = share
            if edge is not None and edge[i, 0] > 0.0:
                half = self._edge_par[1]
                f_z = min(share, self._edge_share_cap)
                x_c = max(0.0, self._C[10 * i + 6, 6 * i + 2])  # the CoP's rear bound x_min, or the centre
                beta = 1.0 - alpha[i]
                m = (u[i, 1, 1] + half * u[i, 0, 2]) / beta if beta > 0.0 else 0.0  # m_imp
                m = min(max(edge[i, 1] * m, -self._edge_par[2]), self._edge_par[2])
                u[i, 1, 1] += alpha[i] * (m - x_c * f_z)
            u[i, 0, 2] += f_z * alpha[i]
        return u

    def solve(
        self,
        r_foot_com_world: np.ndarray,
        R_foot_world: np.ndarray,
        alpha: np.ndarray,
        w_imp: np.ndarray,
        b: np.ndarray,
        f_d: np.ndarray | None = None,
        edge: np.ndarray | None = None,
    ) -> np.ndarray:
        """Foot wrenches (2, 6) ``(f, tau)`` in the world frame, acting on the robot at the soles.

        ``r_foot_com_world`` (2, 3): ``p_sole_i - x_c`` [m]; ``R_foot_world`` (2, 3, 3): sole
        orientations; ``alpha`` (2,): stance weights, each in [0, 1] (not checked: hot path);
        ``w_imp`` (2, 6): the feet's impedance wrenches (24), ``K (x - x^d) + D (xdot - xdot^d)``, in
        the same convention as the result (on the robot at the sole) [N, N m, world]; ``b`` (6,): the
        demanded CoM wrench ``w_ff,c - w_g - w_c_imp`` [N, N m, world, about the CoM]; ``f_d``
        (2, 6): desired foot wrenches [world], zeros if None; ``edge`` (2, 2): each foot's CoP-edge and
        pivot weights (module docstring; ``ReferenceSample.edge``), zeros if None. The returned array is
        owned by this object and overwritten by the next call: copy it to keep it.
        """
        t0 = time.perf_counter_ns()
        self._build(r_foot_com_world, R_foot_world, alpha, w_imp, b, f_d, edge)
        edge_on = edge is not None and bool(edge[0, 0] > 0.0 or edge[1, 0] > 0.0)
        rows_changed, self._edge_on = edge_on or self._edge_on, edge_on
        t1 = time.perf_counter_ns()
        x, self.last_status = self._backend_solve(alpha, rows_changed)
        self.backend_time_us = (time.perf_counter_ns() - t1) * 1e-3
        self.nonoptimal = self.last_status != "optimal"
        u = self._fallback(alpha, b, edge) if self.nonoptimal else x.reshape(2, 2, 3)
        # world wrench of each 3-vector: R u == (u^T R^T)^T
        np.matmul(u, R_foot_world.transpose(0, 2, 1), out=self._out3)
        self.solve_time_us = (time.perf_counter_ns() - t0) * 1e-3
        return self._out


@kernel
def _qp_data(r, R, alpha, w_imp, b, f_d, edge, edge_par, sqrt_qc, q_f, C, box_lo, box_hi,
           H, f, bounds, beta_u_imp):  # pragma: no cover
    """The QP data of the module docstring: ``A = sqrt(Q_c) G T`` (6 x 12), whose block of foot ``i``
    is ``[[R_i, 0], [skew(r_i) R_i, R_i]]``; ``H = A' A + Q_f``; ``f = -(A' sqrt(Q_c) b + Q_f u_d)``
    with ``u_d`` the desired wrenches in the foot frames; the edge rows of ``C`` (20, 12) from ``edge``
    (``edge_par`` = c_y, h, m_cap, d); the (25) box ``alpha lo + beta u_imp <= u <= alpha hi + beta u_imp``
    and rows ``C u <= max(C beta u_imp, 0)`` plus the pivot's ``+- alpha p m_imp`` (``bounds`` = [lower;
    upper] over 12 variables then 20 rows; row lower bounds stay -inf)."""
    A = np.zeros((6, 12))
    for i in range(2):
        c0 = 6 * i
        r0, r1, r2 = r[i, 0], r[i, 1], r[i, 2]
        for k in range(3):
            R0k, R1k, R2k = R[i, 0, k], R[i, 1, k], R[i, 2, k]
            # force columns: [R; skew(r) R], torque columns: [0; R]
            A[0, c0 + k] = R0k
            A[1, c0 + k] = R1k
            A[2, c0 + k] = R2k
            A[3, c0 + k] = r1 * R2k - r2 * R1k
            A[4, c0 + k] = r2 * R0k - r0 * R2k
            A[5, c0 + k] = r0 * R1k - r1 * R0k
            A[3, c0 + 3 + k] = R0k
            A[4, c0 + 3 + k] = R1k
            A[5, c0 + 3 + k] = R2k
    for row in range(6):
        for c in range(12):
            A[row, c] *= sqrt_qc[row]
    for p in range(12):
        for q in range(p, 12):
            acc = 0.0
            for row in range(6):
                acc += A[row, p] * A[row, q]
            H[p, q] = acc
            H[q, p] = acc
        H[p, p] += q_f[p]
    for p in range(12):
        acc = 0.0
        for row in range(6):
            acc += A[row, p] * sqrt_qc[row] * b[row]
        i, j = p // 6, p % 6
        base = 3 * (j // 3)
        k = j % 3  # u_d[i, j] = (R_i' f_d[i, base:base + 3])[k]
        u_d = R[i, 0, k] * f_d[i, base] + R[i, 1, k] * f_d[i, base + 1] + R[i, 2, k] * f_d[i, base + 2]
        f[p] = -(acc + q_f[p] * u_d)
    c_y, half, m_cap, band = edge_par[0], edge_par[1], edge_par[2], edge_par[3]
    u_imp = np.empty(6)
    for i in range(2):
        beta = 1.0 - alpha[i]
        e = edge[i, 0]
        C[10 * i + 6, 6 * i + 2] = -c_y + e * (half - band + c_y)  # x_min
        C[10 * i + 7, 6 * i + 2] = -(c_y + e * (half - c_y))  # -x_max
        for j in range(6):
            base = 3 * (j // 3)
            k = j % 3
            u_imp[j] = (R[i, 0, k] * w_imp[i, base] + R[i, 1, k] * w_imp[i, base + 1]
                        + R[i, 2, k] * w_imp[i, base + 2])
            beta_u_imp[i, j] = beta * u_imp[j]
            bounds[0, 6 * i + j] = alpha[i] * box_lo[j] + beta * u_imp[j]
            bounds[1, 6 * i + j] = alpha[i] * box_hi[j] + beta * u_imp[j]
        for row in range(10):
            acc = 0.0
            for j in range(6):
                acc += beta_u_imp[i, j] * C[10 * i + row, 6 * i + j]
            bounds[1, 12 + 10 * i + row] = max(acc, 0.0)
        p = edge[i, 1]
        if p > 0.0:  # the pivot: the moment about the front edge is the impedance's
            m = p * (u_imp[4] + half * u_imp[2])
            m = m_cap if m > m_cap else (-m_cap if m < -m_cap else m)
            bounds[1, 12 + 10 * i + 6] += alpha[i] * m
            bounds[1, 12 + 10 * i + 7] -= alpha[i] * m
