"""Momentum (centroidal) MPC with CoP output, after the momentum-MPC notes (seed 000).

The model -- state ``x = [c, l, k]`` (9,), inputs ``u`` (12,) (the contact wrenches, seed order),
CoP output ``y`` (2,), its linearization ``(A, B, C, D)``, discretization and the nonlinear
rollout -- is :mod:`toro_gym.control.momentum_model`. Inside the MPC a foot out of contact has its
columns of ``B`` and ``D`` zeroed, which with the block-diagonal ``R`` is the same problem as
removing its six inputs, and its planned wrench is zero.

Horizon and timing: stage ``i = 0..N-1`` covers ``[t0 + i dt, t0 + (i+1) dt)``; ``u_i``,
``p_feet[i]``, ``contact[i]`` and ``u_bar[i]`` belong to it. ``x_ref[i]`` and ``cop_ref[i]`` are
the targets at its end, ``t0 + (i+1) dt``: ``x_{i+1}`` and ``y_{i+1} = C_i x_{i+1} + D_i u_i``
(the CoP the input held over stage ``i`` produces; the seed's listing pairs ``y_{k+1}`` with
``u_{k+1}`` and so leaves the last CoP sample uncontrolled). Cost::

    1/2 sum_i |y_{i+1} - cop_ref_i|^2_{Q_y} + |x_{i+1} - x_ref_i|^2_{Q_x} + |u_i - u_bar_i|^2_R

with the seed's nonlinear correction: the free response ``f(x0, u_bar)`` is simulated with the
nonlinear dynamics (exact for piecewise-constant wrenches) and only the deviations from it are
linear. Solved by a Riccati recursion (:meth:`MomentumMPC.solve`, linear in ``N``) or by the
seed's condensed least squares (:meth:`MomentumMPC.solve_condensed`, ``K_Y``, ``K_X``).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from toro_gym._jit import kernel
from toro_gym._validate import check_choice, check_range
from toro_gym.constants import GRAVITY, TOTAL_MASS
from toro_gym.control.momentum_model import (
    N_U,
    N_X,
    N_Y,
    _check_support,
    _cop,
    _linearize_masked,
    _rollout,
    _support_height,
    discretize,
    input_mask,
    reference_wrenches,
)

WEIGHT_GROUPS = ("cop", "com", "linmom", "angmom", "effort")


@dataclass(frozen=True)
class MomentumMPCConfig:
    """Momentum MPC settings. Weights are absolute, in SI: the cost of one stage is
    ``w_cop |dCoP|^2 + w_com |dc|^2 + w_linmom |dl|^2 + w_angmom |dk|^2 + w_effort (|dF|^2 +
    torque_effort_ratio |dtau|^2)`` (halved); the defaults make 1 cm of CoP or CoM error, 1 kg m/s,
    0.3 N m s, 100 N and 10 N m cost about the same (a receding-horizon test recovers a push with
    them; a CoP weight much above the state weights makes the angular momentum carry the state
    feedback and diverge, the seed's observation)."""

    horizon: int = 20
    """N, stages."""
    dt: float = 0.02
    """The MPC's own interval, s."""
    w_cop: float = 1e4
    """Q_y, 1/m^2."""
    w_com: float = 1e4
    """Q_x on c, 1/m^2."""
    w_linmom: float = 1.0
    """Q_x on l, 1/(kg m/s)^2."""
    w_angmom: float = 10.0
    """Q_x on k, 1/(N m s)^2."""
    w_effort: float = 1e-4
    """R on the forces (deviation from u_bar), 1/N^2."""
    torque_effort_ratio: float = 100.0
    """R on the torques / R on the forces, 1/m^2 (100: a 10 cm lever)."""
    discretization: str = "expm"
    """'expm' (block-matrix exponential) or 'first_order' (the seed's approximation)."""
    linearize_once: bool = False
    """False: stage i linearized at (x_ref[i], u_bar[i], p_feet[i], contact[i]) (time-varying).
    True: one model for all stages, at (x0, u_bar[0], p_feet[0], contact[0]) (the seed's
    time-invariant form, meant for fixed contacts; per-stage contact still removes swing-foot inputs,
    a foot lifted at stage 0 keeps its stage-0 position in the model)."""
    mass: float = TOTAL_MASS
    """kg."""
    gravity: float = GRAVITY
    """m/s^2 (world -z)."""

    def __post_init__(self) -> None:
        owner = "MomentumMPCConfig"
        if not isinstance(self.horizon, int) or isinstance(self.horizon, bool):
            raise ValueError(f"{owner}.horizon = {self.horizon!r}: must be an integer in [1, 5000]")
        check_range(owner, "horizon", self.horizon, 1, 5000)
        check_range(owner, "dt", self.dt, 0.0, 1.0, "s", lo_open=True)
        for name in ("w_cop", "w_com", "w_linmom", "w_angmom"):
            check_range(owner, name, getattr(self, name), 0.0, 1e12)
        check_range(owner, "w_effort", self.w_effort, 0.0, 1e12, lo_open=True)
        check_range(owner, "torque_effort_ratio", self.torque_effort_ratio, 0.0, 1e12, "1/m^2", lo_open=True)
        check_choice(owner, "discretization", self.discretization, ("expm", "first_order"))
        check_choice(owner, "linearize_once", self.linearize_once, (False, True))
        check_range(owner, "mass", self.mass, 0.0, 1e4, "kg", lo_open=True)
        check_range(owner, "gravity", self.gravity, 0.0, 100.0, "m/s^2", lo_open=True)


@dataclass
class _Problem:
    """One horizon's linear-quadratic data (deviations from the nonlinear free response)."""

    A: np.ndarray  # (N, 9, 9) discrete
    B: np.ndarray  # (N, 9, 12) discrete, swing-foot columns zero
    C: np.ndarray  # (N, 2, 9)
    D: np.ndarray  # (N, 2, 12)
    u_bar: np.ndarray  # (N, 12), swing-foot inputs zero
    mask: np.ndarray  # (N, 12) active inputs
    cop_ref: np.ndarray  # (N, 2)
    x_ref: np.ndarray  # (N, 9)
    p_feet: np.ndarray  # (N, 2, 3)
    h: np.ndarray  # (N,) support heights
    x_free: np.ndarray  # (N+1, 9) f~(x0, u_bar), by _free_response
    y_free: np.ndarray  # (N, 2) f(x0, u_bar)


class MomentumMPC:
    """Linear time-varying momentum MPC (see the module docstring for the formulation).

    ``solve`` returns the planned inputs (N, 12); after it, ``x_pred`` (N+1, 9) and ``cop_pred``
    (N, 2) hold the linear prediction and ``K`` (N, 12, 9) the Riccati feedback gains
    (``u_i = u_plan_i + K_i (x_i - x_pred_i)``); these are buffers overwritten by the next solve.
    ``solve`` = :meth:`prepare` (state-independent) + :meth:`feedback` (from ``x0``)."""

    def __init__(self, config: MomentumMPCConfig | None = None) -> None:
        self.config = config or MomentumMPCConfig()
        cfg = self.config
        n = cfg.horizon
        self._mult = dict.fromkeys(WEIGHT_GROUPS, 1.0)
        self._weight_arrays()
        # Riccati data of the last prepare (see _riccati_quadratic)
        self._J_y = np.zeros((n, N_Y, N_U + N_X))
        self._L = np.zeros((n, N_U, N_U))
        self._Kfb = np.zeros((n, N_U, N_X))
        self._G_xu = np.zeros((n, N_X, N_U))
        self._du = np.zeros((n, N_U))
        self._P = np.zeros((N_X, N_X))
        self._pr: _Problem | None = None
        self.x_pred = np.zeros((n + 1, N_X))
        self.cop_pred = np.zeros((n, N_Y))

    # ---- weights ---------------------------------------------------------------------------
    def set_weights(
        self,
        *,
        cop: float | None = None,
        com: float | None = None,
        linmom: float | None = None,
        angmom: float | None = None,
        effort: float | None = None,
    ) -> None:
        """Set weight-group *multipliers* on the config's absolute weights (1 = the config's value;
        a group left ``None`` keeps its multiplier). Cheap; takes effect at the next solve.
        Multipliers must be in [0, 1e6]; ``effort`` in (0, 1e6] so that ``R`` stays positive."""
        for name, value in (("cop", cop), ("com", com), ("linmom", linmom), ("angmom", angmom)):
            if value is not None:
                check_range("MomentumMPC.set_weights", name, value, 0.0, 1e6)
                self._mult[name] = float(value)
        if effort is not None:
            check_range("MomentumMPC.set_weights", "effort", effort, 0.0, 1e6, lo_open=True)
            self._mult["effort"] = float(effort)
        self._weight_arrays()

    def _weight_arrays(self) -> None:
        """The solve's weights from the multipliers: ``q_y``, diag(Q_x) (9,), diag(R) (12,)."""
        w = self.weights
        self._qy = w["cop"]
        self._qx_diag = np.repeat([w["com"], w["linmom"], w["angmom"]], 3)
        rho = self.config.torque_effort_ratio
        self._r_diag = w["effort"] * np.tile([1.0, 1.0, 1.0, rho, rho, rho], 2)

    @property
    def multipliers(self) -> tuple[float, ...]:
        """The weight-group multipliers, in ``WEIGHT_GROUPS`` order."""
        return tuple(self._mult.values())

    @property
    def weights(self) -> dict[str, float]:
        """Current absolute weights per group (SI, as in the config)."""
        cfg = self.config
        base = dict(
            cop=cfg.w_cop, com=cfg.w_com, linmom=cfg.w_linmom, angmom=cfg.w_angmom, effort=cfg.w_effort
        )
        return {g: base[g] * self._mult[g] for g in WEIGHT_GROUPS}

    @property
    def Q_y(self) -> np.ndarray:
        """(2, 2) CoP weight."""
        return self.weights["cop"] * np.eye(N_Y)

    @property
    def Q_x(self) -> np.ndarray:
        """(9, 9) state weight (diagonal)."""
        return np.diag(self._q_x())

    @property
    def R(self) -> np.ndarray:
        """(12, 12) effort weight (diagonal)."""
        return np.diag(self._r())

    def _q_x(self) -> np.ndarray:
        return self._qx_diag

    def _r(self) -> np.ndarray:
        return self._r_diag

    # ---- problem set-up ----------------------------------------------------------------------
    def _stage_data(
        self,
        cop_ref: np.ndarray,
        x_ref: np.ndarray,
        p_feet: np.ndarray,
        contact: np.ndarray,
        u_bar: np.ndarray | None,
        x_lin: np.ndarray | None,
    ) -> _Problem:
        """The horizon's models and references (everything but the free response from ``x0``);
        ``x_lin`` is the linearization state of ``linearize_once``."""
        return self._discretized(*self._stage_models(cop_ref, x_ref, p_feet, contact, u_bar, x_lin))

    def _stage_models(self, cop_ref, x_ref, p_feet, contact, u_bar, x_lin) -> tuple:
        """First half of :meth:`_stage_data`: checked inputs, ``u_bar``, the input mask and the
        continuous-time models (linearize_once: already discretized)."""
        cfg = self.config
        n = cfg.horizon
        cop_ref = np.ascontiguousarray(cop_ref, dtype=float)
        x_ref = np.ascontiguousarray(x_ref, dtype=float)
        p_feet = np.ascontiguousarray(p_feet, dtype=float)
        contact = np.ascontiguousarray(contact, dtype=bool)
        for name, arr, shape in (
            ("cop_ref", cop_ref, (n, N_Y)), ("x_ref", x_ref, (n, N_X)),
            ("p_feet", p_feet, (n, 2, 3)), ("contact", contact, (n, 2)),
        ):
            if arr.shape != shape:
                raise ValueError(f"MomentumMPC.solve: {name} has shape {arr.shape}, expected {shape}")
        if u_bar is None:
            u_bar = reference_wrenches(x_ref, cop_ref, p_feet, contact, cfg.dt, cfg.mass, cfg.gravity)
        else:
            u_bar = np.ascontiguousarray(u_bar, dtype=float)
            if u_bar.shape != (n, N_U):
                raise ValueError(f"MomentumMPC.solve: u_bar has shape {u_bar.shape}, expected {(n, N_U)}")
        mask = input_mask(contact)
        u_bar = np.where(mask, u_bar, 0.0)

        if cfg.linearize_once:
            if x_lin is None:
                raise ValueError("MomentumMPC.prepare: linearize_once needs x_lin (the current state)")
            A, B, C, D = _linearize_masked(
                self._check_x0(x_lin)[None], u_bar[:1], p_feet[:1], contact[:1], cfg.mass, mask_inputs=False
            )
            A_k, B_k = discretize(A[0], B[0], cfg.dt, cfg.discretization)
            A = np.broadcast_to(A_k, (n, N_X, N_X))
            B = np.where(mask[:, None, :], B_k, 0.0)
            C = np.broadcast_to(C[0], (n, N_Y, N_X))
            D = np.where(mask[:, None, :], D[0], 0.0)
            return A, B, C, D, False, u_bar, mask, cop_ref, x_ref, p_feet, contact
        A, B, C, D = _linearize_masked(x_ref, u_bar, p_feet, contact, cfg.mass)
        return A, B, C, D, True, u_bar, mask, cop_ref, x_ref, p_feet, contact

    def _discretized(self, A, B, C, D, continuous, u_bar, mask, cop_ref, x_ref, p_feet, contact) -> _Problem:
        """Second half of :meth:`_stage_data`: the discrete models and the support heights."""
        cfg = self.config
        n = cfg.horizon
        A_k, B_k = discretize(A, B, cfg.dt, cfg.discretization) if continuous else (A, B)
        h = np.empty(n)
        _check_support(_support_height(p_feet, contact, h))
        return _Problem(A_k, B_k, C, D, u_bar, mask, cop_ref, x_ref, p_feet, h,
                        np.empty((n + 1, N_X)), np.empty((n, N_Y)))

    @staticmethod
    def _check_x0(x0: np.ndarray) -> np.ndarray:
        x0 = np.ascontiguousarray(x0, dtype=float)
        if x0.shape != (N_X,):
            raise ValueError(f"MomentumMPC.solve: x0 has shape {x0.shape}, expected {(N_X,)}")
        return x0

    def _free_response(self, pr: _Problem, x0: np.ndarray) -> None:
        """The seed's nonlinear correction: ``x_free = f~(x0, u_bar)``, ``y_free`` its CoPs."""
        cfg = self.config
        _rollout(x0, pr.u_bar, pr.p_feet, cfg.dt, cfg.mass, cfg.gravity, pr.x_free)
        _cop(np.ascontiguousarray(pr.x_free[1:, 0:3]), pr.u_bar, pr.p_feet, pr.h, pr.y_free)

    def _prepare(self, x0, cop_ref, x_ref, p_feet, contact, u_bar) -> _Problem:
        x0 = self._check_x0(x0)
        pr = self._stage_data(cop_ref, x_ref, p_feet, contact, u_bar, x0)
        self._free_response(pr, x0)
        return pr

    # ---- Riccati -----------------------------------------------------------------------------
    def solve(
        self,
        x0: np.ndarray,
        cop_ref: np.ndarray,
        x_ref: np.ndarray,
        p_feet: np.ndarray,
        contact: np.ndarray,
        u_bar: np.ndarray | None = None,
    ) -> np.ndarray:
        """Plan the inputs ``u`` (N, 12) (absolute wrenches, zero for feet out of contact):
        :meth:`prepare` then :meth:`feedback`.

        ``x0`` (9,) current state; ``cop_ref`` (N, 2) m; ``x_ref`` (N, 9); ``p_feet`` (N, 2, 3) sole
        centres, world, LEFT=0/RIGHT=1; ``contact`` (N, 2) bool; ``u_bar`` (N, 12) nominal inputs
        (default: :func:`reference_wrenches`). Timing: see the module docstring."""
        self.prepare(cop_ref, x_ref, p_feet, contact, u_bar, x_lin=x0)
        return self.feedback(x0)

    def prepare(
        self,
        cop_ref: np.ndarray,
        x_ref: np.ndarray,
        p_feet: np.ndarray,
        contact: np.ndarray,
        u_bar: np.ndarray | None = None,
        x_lin: np.ndarray | None = None,
    ) -> None:
        """Preparation phase (real-time iteration, Diehl et al.): the part of the solve that does not
        depend on the measured state. The stage models are linearized along the reference, so the
        Hessians, the Riccati matrices and the feedback gains are known before ``x0`` is; only the
        free response and the affine terms of the recursion wait for it (:meth:`feedback`, ~10x
        cheaper). Arrays as in :meth:`solve`; ``x_lin`` = ``x0`` is needed with ``linearize_once``.
        :meth:`prepare_steps` is the same work in pieces."""
        for _ in self.prepare_steps(cop_ref, x_ref, p_feet, contact, u_bar, x_lin, stages_per_step=0):
            pass

    def prepare_steps(
        self,
        cop_ref: np.ndarray,
        x_ref: np.ndarray,
        p_feet: np.ndarray,
        contact: np.ndarray,
        u_bar: np.ndarray | None = None,
        x_lin: np.ndarray | None = None,
        stages_per_step: int = 5,
    ) -> Iterator[None]:
        """:meth:`prepare` as a generator that yields after the continuous stage models, after their
        discretization and after every ``stages_per_step`` stages of the backward recursion (0: no
        pauses), so that a real-time loop can spread it over several ticks
        (``2 + ceil(N / stages_per_step)`` pieces). The preparation is complete (and :meth:`feedback`
        usable) when the generator is exhausted."""
        self._pr = None
        models = self._stage_models(cop_ref, x_ref, p_feet, contact, u_bar, x_lin)
        if stages_per_step:
            yield
        pr = self._discretized(*models)
        if stages_per_step:
            yield
        n = self.config.horizon
        P = self._P
        P[:] = 0.0
        hi = n
        while hi > 0:
            lo = max(0, hi - stages_per_step) if stages_per_step else 0
            if not _riccati_quadratic(pr.A, pr.B, pr.C, pr.D, self._qy, self._qx_diag, self._r_diag,
                                      hi, lo, P, self._J_y, self._L, self._Kfb, self._G_xu):
                raise np.linalg.LinAlgError("MomentumMPC: a stage Hessian is not positive definite")
            hi = lo
            if hi > 0:
                yield
        self._pr = pr

    def feedback(self, x0: np.ndarray) -> np.ndarray:
        """Feedback phase: the inputs (N, 12) from the state ``x0`` (9,) for the last :meth:`prepare`;
        also sets ``x_pred``, ``cop_pred`` and ``K``."""
        pr = self._pr
        if pr is None:
            raise RuntimeError("MomentumMPC.feedback called before a complete prepare")
        x0 = self._check_x0(x0)
        self._free_response(pr, x0)
        _riccati_affine(pr.A, pr.B, self._J_y, self._qy, self._qx_diag, self._L, self._Kfb, self._G_xu,
                        pr.y_free - pr.cop_ref, pr.x_free[1:] - pr.x_ref, pr.x_free, pr.y_free,
                        self._du, self.x_pred, self.cop_pred)
        return np.where(pr.mask, pr.u_bar + self._du, 0.0)

    @property
    def K(self) -> np.ndarray:
        """(N, 12, 9) Riccati feedback gains of the last :meth:`prepare`."""
        return self._Kfb

    # ---- the seed's condensed least squares ----------------------------------------------------
    def solve_condensed(
        self,
        x0: np.ndarray,
        cop_ref: np.ndarray,
        x_ref: np.ndarray,
        p_feet: np.ndarray,
        contact: np.ndarray,
        u_bar: np.ndarray | None = None,
    ) -> np.ndarray:
        """Same problem as :meth:`solve`, by the seed's condensed form (O(N^3); a cross-check)::

            X = f~(x0, u_bar) + P~_u dU,   Y = f(x0, u_bar) + P_u dU
            dU* = K_Y (Y_ref - f) + K_X (X_ref - f~),  K_Y = H^-1 P_u' Q_y,  K_X = H^-1 P~_u' Q_x
            H = P_u' Q_y P_u + P~_u' Q_x P~_u + R   (Cholesky)

        (the seed's ``P_x x_k`` is the free response, here from the nonlinear dynamics)."""
        pr = self._prepare(x0, cop_ref, x_ref, p_feet, contact, u_bar)
        n = self.config.horizon
        P_u_tilde = np.zeros((n, N_X, n, N_U))
        for j in range(n):
            block = pr.B[j]
            for i in range(j, n):
                P_u_tilde[i, :, j] = block
                if i + 1 < n:
                    block = pr.A[i + 1] @ block
        P_u = np.einsum("iyx,ixjm->iyjm", pr.C, P_u_tilde)
        P_u[np.arange(n), :, np.arange(n)] += pr.D
        P_u = P_u.reshape(n * N_Y, n * N_U)
        P_u_tilde = P_u_tilde.reshape(n * N_X, n * N_U)
        Q_y = np.full(n * N_Y, self.weights["cop"])
        Q_x = np.tile(self._q_x(), n)
        R = np.tile(self._r(), n)
        H = P_u.T @ (Q_y[:, None] * P_u) + P_u_tilde.T @ (Q_x[:, None] * P_u_tilde) + np.diag(R)
        cho = scipy.linalg.cho_factor(H)
        K_Y = scipy.linalg.cho_solve(cho, P_u.T * Q_y)
        K_X = scipy.linalg.cho_solve(cho, P_u_tilde.T * Q_x)
        dU = K_Y @ (pr.cop_ref - pr.y_free).ravel() + K_X @ (pr.x_ref - pr.x_free[1:]).ravel()
        return np.where(pr.mask, pr.u_bar + dU.reshape(n, N_U), 0.0)


@kernel
def _riccati_quadratic(A, B, C, D, q_y, q_x, r, hi, lo, P, J_y, L, Kfb, G_xu):  # pragma: no cover
    """Quadratic part of the Riccati recursion of :meth:`MomentumMPC.solve`.

    Stage ``i`` has the variable ``z = [du (12), dx (9)]``, the map ``dx_{i+1} = [B A] z``, and the
    cost ``1/2 q_y |J_y z + y_res|^2 + 1/2 |[B A] z + x_res|^2_{Q_x} + 1/2 |du|^2_R`` with
    ``J_y = [C B + D, C A]`` (the residuals enter only the affine part, :func:`_riccati_affine`).
    With ``P`` the value function's Hessian on ``dx`` (``P_N = 0``):
    ``G = W + [B A]' P [B A]``, ``W = q_y J_y' J_y + [B A]' Q_x [B A] + diag(R, 0)``,
    ``G_uu = L L'`` (Cholesky), ``Kfb = -G_uu^-1 G_ux``, ``P <- G_xx + G_xu Kfb``.
    Runs stages ``hi - 1`` down to ``lo`` with ``P`` (9, 9) carried in and out (zero before stage
    N - 1). Stores ``J_y`` (N, 2, 21), ``L`` (N, 12, 12), ``Kfb`` (N, 12, 9), ``G_xu`` (N, 9, 12);
    returns False if a ``G_uu`` is not positive definite."""
    Mz = np.empty((9, 21))  # [B A]
    PM = np.empty((9, 21))
    G = np.empty((21, 21))
    for i in range(hi - 1, lo - 1, -1):
        for row in range(9):
            for c in range(12):
                Mz[row, c] = B[i, row, c]
            for c in range(9):
                Mz[row, 12 + c] = A[i, row, c]
        for row in range(2):
            for c in range(21):
                acc = D[i, row, c] if c < 12 else 0.0
                for k in range(9):
                    acc += C[i, row, k] * Mz[k, c]
                J_y[i, row, c] = acc
        for row in range(9):  # (P + Q_x) [B A]
            for c in range(21):
                acc = q_x[row] * Mz[row, c]
                for k in range(9):
                    acc += P[row, k] * Mz[k, c]
                PM[row, c] = acc
        for p in range(21):
            for q in range(p, 21):
                acc = q_y * (J_y[i, 0, p] * J_y[i, 0, q] + J_y[i, 1, p] * J_y[i, 1, q])
                for k in range(9):
                    acc += Mz[k, p] * PM[k, q]
                G[p, q] = acc
                G[q, p] = acc
        for p in range(12):
            G[p, p] += r[p]
        for row in range(12):  # Cholesky G_uu = L L'
            for c in range(row + 1):
                acc = G[row, c]
                for k in range(c):
                    acc -= L[i, row, k] * L[i, c, k]
                if row == c:
                    if acc <= 0.0:
                        return False
                    L[i, row, row] = np.sqrt(acc)
                else:
                    L[i, row, c] = acc / L[i, c, c]
            for c in range(row + 1, 12):
                L[i, row, c] = 0.0
        for c in range(9):
            y = np.empty(12)
            for k in range(12):
                y[k] = G[k, 12 + c]
            _cho_solve(L[i], y)
            for k in range(12):
                Kfb[i, k, c] = -y[k]
        for row in range(9):
            for c in range(12):
                G_xu[i, row, c] = G[12 + row, c]
        for row in range(9):
            for c in range(9):
                acc = G[12 + row, 12 + c]
                for k in range(12):
                    acc += G[12 + row, k] * Kfb[i, k, c]
                P[row, c] = acc
    return True


@kernel
def _cho_solve(L, y):  # pragma: no cover
    """``y <- (L L')^-1 y`` in place (``L`` lower triangular)."""
    m = y.shape[0]
    for r in range(m):
        acc = y[r]
        for k in range(r):
            acc -= L[r, k] * y[k]
        y[r] = acc / L[r, r]
    for r in range(m - 1, -1, -1):
        acc = y[r]
        for k in range(r + 1, m):
            acc -= L[k, r] * y[k]
        y[r] = acc / L[r, r]


@kernel
def _riccati_affine(A, B, J_y, q_y, q_x, L, Kfb, G_xu, y_res, x_res, x_free, y_free,
                    du, x_pred, cop_pred):  # pragma: no cover
    """Affine part of the recursion and the forward pass, from :func:`_riccati_quadratic`'s data.

    With ``p`` the value function's gradient on ``dx`` (``p_N = 0``):
    ``g = q_y J_y' y_res + [B A]' (Q_x x_res + p)``, ``k = -G_uu^-1 g_u``, ``p <- g_x + G_xu k``;
    forward from ``dx_0 = 0``: ``du_i = Kfb_i dx_i + k_i``, ``dx_{i+1} = B du_i + A dx_i``.
    Writes ``du`` (N, 12), ``x_pred = x_free + dx`` (N+1, 9) and ``cop_pred = y_free + J_y z``."""
    n = A.shape[0]
    p = np.zeros(9)
    kff = np.empty((n, 12))
    g = np.empty(21)
    v = np.empty(9)
    for i in range(n - 1, -1, -1):
        for k in range(9):
            v[k] = q_x[k] * x_res[i, k] + p[k]
        for c in range(21):
            acc = q_y * (J_y[i, 0, c] * y_res[i, 0] + J_y[i, 1, c] * y_res[i, 1])
            for k in range(9):
                acc += (B[i, k, c] if c < 12 else A[i, k, c - 12]) * v[k]
            g[c] = acc
        y = g[0:12].copy()
        _cho_solve(L[i], y)
        for k in range(12):
            kff[i, k] = -y[k]
        for row in range(9):
            acc = g[12 + row]
            for k in range(12):
                acc += G_xu[i, row, k] * kff[i, k]
            p[row] = acc
    dx = np.zeros(9)
    nxt = np.empty(9)
    for k in range(9):
        x_pred[0, k] = x_free[0, k]
    for i in range(n):
        for r in range(12):
            acc = kff[i, r]
            for k in range(9):
                acc += Kfb[i, r, k] * dx[k]
            du[i, r] = acc
        for row in range(2):
            acc = y_free[i, row]
            for c in range(12):
                acc += J_y[i, row, c] * du[i, c]
            for c in range(9):
                acc += J_y[i, row, 12 + c] * dx[c]
            cop_pred[i, row] = acc
        for row in range(9):
            acc = 0.0
            for c in range(12):
                acc += B[i, row, c] * du[i, c]
            for c in range(9):
                acc += A[i, row, c] * dx[c]
            nxt[row] = acc
        for row in range(9):
            dx[row] = nxt[row]
            x_pred[i + 1, row] = x_free[i + 1, row] + dx[row]
