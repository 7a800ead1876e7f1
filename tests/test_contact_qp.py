"""Contact-wrench QP (paper (11)-(14), (25)): constraints, statics, a second solver, transitions.

The contact constraints and the CoM wrench are recomputed here from their definitions in the paper
(sole rectangle, Coulomb cone, (25)), independently of the module's matrices.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from toro_gym.constants import FOOT_LENGTH, FOOT_WIDTH, GRAVITY, TOTAL_MASS
from toro_gym.control.contact_qp import BACKENDS, ContactQP, ContactQPConfig

MG = TOTAL_MASS * GRAVITY
CFG = ContactQPConfig()
TOL = 1e-6 * CFG.f_max  # "1e-6 relative": relative to the force scale of the problem
FLAT = np.tile(np.eye(3), (2, 1, 1))
EXACT = [b for b in BACKENDS if b != "qpsolvers_osqp"]


def com_wrench(w_world: np.ndarray, r_foot_com_world: np.ndarray) -> np.ndarray:
    """Wrench about the CoM of the foot wrenches: (sum f, sum r x f + tau)."""
    force = w_world[:, :3].sum(axis=0)
    moment = (np.cross(r_foot_com_world, w_world[:, :3]) + w_world[:, 3:]).sum(axis=0)
    return np.concatenate([force, moment])


def local(w_world: np.ndarray, R_foot_world: np.ndarray) -> np.ndarray:
    """Foot-frame wrenches (2, 6) of world-frame wrenches."""
    return np.concatenate(
        [np.einsum("iba,ib->ia", R_foot_world, w_world[:, 3 * k : 3 * k + 3]) for k in range(2)], axis=1
    )


def skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def signed_rows(u: np.ndarray, cfg: ContactQPConfig) -> np.ndarray:
    """g(u) of the homogeneous contact constraints g(u) <= 0 on one local wrench (paper Section III-A)."""
    fx, fy, fz, tx, ty, tz = u
    mu_p = cfg.mu / math.sqrt(2.0)  # pyramid inscribed in the Coulomb cone
    half_w, half_l = FOOT_WIDTH / 2 - cfg.cop_margin, FOOT_LENGTH / 2 - cfg.cop_margin
    return np.array([
        fx - mu_p * fz, -fx - mu_p * fz,
        fy - mu_p * fz, -fy - mu_p * fz,
        tx - half_w * fz, -tx - half_w * fz,  # CoP y = tau_x / f_z inside the sole
        ty - half_l * fz, -ty - half_l * fz,  # CoP x = -tau_y / f_z
        tz - cfg.mu_z * fz, -tz - cfg.mu_z * fz,
    ])


def stance_box(cfg: ContactQPConfig) -> tuple[np.ndarray, np.ndarray]:
    """Default per-component bounds of (25): f_z in [f_min, f_max], the rest at their f_max limit."""
    mu_p = cfg.mu / math.sqrt(2.0)
    half_w, half_l = FOOT_WIDTH / 2 - cfg.cop_margin, FOOT_LENGTH / 2 - cfg.cop_margin
    hi = cfg.f_max * np.array([mu_p, mu_p, 1.0, half_w, half_l, cfg.mu_z])
    lo = -hi
    lo[2] = cfg.f_min
    return lo, hi


def assert_constraints(w, R, alpha, w_imp, cfg=CFG, tol=TOL):
    """Every constraint of (25) holds (the contact constraints themselves at alpha = 1)."""
    u, u_imp = local(w, R), local(w_imp, R)
    lo, hi = stance_box(cfg)
    for i in range(2):
        a = alpha[i]
        assert np.all(u[i] >= a * lo + (1 - a) * u_imp[i] - tol), (i, u[i])
        assert np.all(u[i] <= a * hi + (1 - a) * u_imp[i] + tol), (i, u[i])
        bound = (1 - a) * np.maximum(signed_rows(u_imp[i], cfg), 0.0)
        assert np.all(signed_rows(u[i], cfg) <= bound + tol), (i, signed_rows(u[i], cfg), bound)


def reference_solve(r, R, alpha, w_imp, b, f_d, cfg=CFG) -> np.ndarray:
    """The QP (13)-(14) with (25), built independently: world-frame variables, quadprog."""
    import quadprog

    G = np.hstack([np.block([[np.eye(3), np.zeros((3, 3))], [skew(r[i]), np.eye(3)]]) for i in range(2)])
    T = np.zeros((12, 12))  # world wrench = T local wrench
    for i in range(2):
        T[6 * i : 6 * i + 3, 6 * i : 6 * i + 3] = T[6 * i + 3 : 6 * i + 6, 6 * i + 3 : 6 * i + 6] = R[i]
    Qc, Qf = np.diag(cfg.q_c), np.diag(np.tile(cfg.q_f, 2))
    u_d = np.zeros(12) if f_d is None else T.T @ f_d.ravel()
    H = G.T @ Qc @ G + T @ Qf @ T.T  # (T^T f - u_d)^T Qf (T^T f - u_d)
    a = G.T @ Qc @ b + T @ Qf @ u_d
    C_local = np.array([signed_rows(e, cfg) for e in np.eye(6)]).T  # signed_rows is linear
    u_imp = local(w_imp, R)
    lo, hi = stance_box(cfg)
    eq, eq_rhs, ineq, ineq_rhs = [], [], [], []
    for i in range(2):
        Ti = T[:, 6 * i : 6 * i + 6]  # local wrench of foot i = Ti^T f
        if alpha[i] == 0.0:
            eq.append(Ti), eq_rhs.append(u_imp[i])
            continue
        ineq += [Ti, -Ti, -Ti @ C_local.T]
        ineq_rhs += [alpha[i] * lo + (1 - alpha[i]) * u_imp[i], -(alpha[i] * hi + (1 - alpha[i]) * u_imp[i]),
                     -(1 - alpha[i]) * np.maximum(C_local @ u_imp[i], 0.0)]
    C = np.hstack(eq + ineq)
    rhs = np.concatenate(eq_rhs + ineq_rhs)
    return quadprog.solve_qp(H, a, C, rhs, sum(e.shape[1] for e in eq))[0].reshape(2, 6)


def random_problem(rng: np.random.Generator, alpha=None, with_f_d=None):
    """A well-posed walking-like problem: feet below the CoM, tilted/yawed soles, gravity-ish demand."""
    r = np.array([[rng.uniform(-0.15, 0.15), s * rng.uniform(0.06, 0.15), -rng.uniform(0.8, 0.95)]
                  for s in (1.0, -1.0)])
    R = Rotation.from_euler("xyz", rng.uniform([-0.2, -0.2, -0.5], [0.2, 0.2, 0.5], (2, 3))).as_matrix()
    if alpha is None:
        alpha = rng.choice([0.0, 1.0, 0.5], 2)
        alpha = np.where(alpha == 0.5, rng.uniform(0, 1, 2), alpha)
    w_imp = rng.uniform([-30, -30, 0, -5, -5, -2], [30, 30, 100, 5, 5, 2], (2, 6))
    acc = np.array([0.0, 0.0, GRAVITY]) + rng.uniform(-3, 3, 3)
    b = np.concatenate([TOTAL_MASS * acc, rng.uniform(-50, 50, 3)])
    if with_f_d is None:
        with_f_d = rng.random() < 0.5
    f_d = rng.uniform([-20, -20, 200, -5, -5, -1], [20, 20, 500, 5, 5, 1], (2, 6)) if with_f_d else None
    return r, R, np.asarray(alpha, dtype=float), w_imp, b, f_d


@pytest.fixture(scope="module")
def qp() -> ContactQP:
    return ContactQP()


def test_rest_double_support_carries_weight(qp):
    # CoM above the midpoint of two flat feet: each foot takes m g / 2, no tangential force or torque
    r = np.array([[0.0, 0.1, -0.9], [0.0, -0.1, -0.9]])
    b = np.array([0.0, 0.0, MG, 0.0, 0.0, 0.0])
    w = qp.solve(r, FLAT, np.ones(2), np.zeros((2, 6)), b).copy()
    assert not qp.nonoptimal and qp.last_status == "optimal"
    np.testing.assert_allclose(com_wrench(w, r), b, atol=1e-6 * MG)
    np.testing.assert_allclose(w[:, 2], MG / 2, rtol=1e-6)
    np.testing.assert_allclose(np.delete(w, 2, axis=1), 0.0, atol=1e-6 * MG)
    assert_constraints(w, FLAT, np.ones(2), np.zeros((2, 6)))


def test_rest_uneven_feet_balances_moment(qp):
    # CoM nearer the left foot, feet at different heights and yawed: force and moment balance exactly
    r = np.array([[0.05, 0.06, -0.85], [-0.1, -0.14, -0.92]])
    R = Rotation.from_euler("z", [[0.3], [-0.2]]).as_matrix()
    b = np.array([0.0, 0.0, MG, 0.0, 0.0, 0.0])
    w = qp.solve(r, R, np.ones(2), np.zeros((2, 6)), b).copy()
    np.testing.assert_allclose(com_wrench(w, r), b, atol=1e-5 * MG)
    assert w[0, 2] > w[1, 2]  # the nearer foot carries more
    assert_constraints(w, R, np.ones(2), np.zeros((2, 6)))


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_constraints_hold_at_solution(qp, seed):
    rng = np.random.default_rng(seed)
    r, R, alpha, w_imp, b, f_d = random_problem(rng)
    w = qp.solve(r, R, alpha, w_imp, b, f_d)
    assert not qp.nonoptimal
    assert_constraints(w, R, alpha, w_imp)
    # inner pyramid: the Coulomb cone holds too for full-stance feet
    u = local(w, R)
    for i in np.flatnonzero(alpha == 1.0):
        assert math.hypot(u[i, 0], u[i, 1]) <= CFG.mu * u[i, 2] + TOL


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), outside=st.booleans())
def test_matches_independent_formulation(qp, seed, outside):
    # impedance wrenches inside the contact constraints (then max(C u_imp, 0) = 0 matters) or far outside
    r, R, alpha, w_imp, b, f_d = random_problem(np.random.default_rng(seed))
    if outside:
        w_imp = w_imp * np.array([5.0, 5.0, -1.0, 10.0, 10.0, 20.0])
    w = qp.solve(r, R, alpha, w_imp, b, f_d)
    np.testing.assert_allclose(w, reference_solve(r, R, alpha, w_imp, b, f_d), atol=1e-3)


@pytest.mark.parametrize("other", [b for b in EXACT if b != CFG.backend])
def test_matches_second_solver(qp, other):
    second = ContactQP(ContactQPConfig(backend=other))
    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(150 if other == "quadprog" else 40):
        problem = random_problem(rng)
        w = qp.solve(*problem).copy()
        worst = max(worst, np.abs(second.solve(*problem) - w).max())
        assert not second.nonoptimal
    assert worst < 1e-3


def test_desired_wrench_recovered_when_consistent(qp):
    # f_d feasible and b = G f_d: both residuals vanish at f = f_d, the unique optimum
    r, R, _, w_imp, _, _ = random_problem(np.random.default_rng(3), alpha=[1.0, 1.0])
    u_d = np.array([[5.0, -8.0, 300.0, 2.0, -3.0, 0.5], [-10.0, 4.0, 420.0, -1.0, 4.0, -0.8]])
    R_block = [np.kron(np.eye(2), R[i]) for i in range(2)]
    f_d = np.stack([R_block[i] @ u_d[i] for i in range(2)])
    w = qp.solve(r, R, np.ones(2), w_imp, com_wrench(f_d, r), f_d)
    np.testing.assert_allclose(w, f_d, atol=1e-6 * MG)


def test_alpha_zero_pins_swing_foot(qp):
    rng = np.random.default_rng(11)
    r, R, _, w_imp, _, _ = random_problem(rng)
    r[0] = [0.01, 0.02, -0.9]  # CoM nearly above the left (stance) foot
    b = np.array([10.0, -5.0, MG, 3.0, -2.0, 1.0])
    w = qp.solve(r, R, np.array([1.0, 0.0]), w_imp, b).copy()
    np.testing.assert_allclose(w[1], w_imp[1], atol=1e-9)
    # the stance foot alone reaches b: w_left = G_left^-1 (b - G_right w_imp), a feasible wrench here
    G_left = np.block([[np.eye(3), np.zeros((3, 3))], [skew(r[0]), np.eye(3)]])
    w_left = np.linalg.solve(G_left, b - com_wrench(np.stack([np.zeros(6), w_imp[1]]), r))
    assert_constraints(np.stack([w_left, w_imp[1]]), R, np.array([1.0, 0.0]), w_imp, tol=1e-9)
    np.testing.assert_allclose(w[0], w_left, atol=1e-5 * MG)
    # both feet pinned: nothing left to optimize
    w = qp.solve(r, R, np.zeros(2), w_imp, b)
    np.testing.assert_allclose(w, w_imp, atol=1e-9)


@pytest.mark.parametrize("backend", EXACT)
def test_pinning_with_every_exact_backend(backend):
    qp = ContactQP(ContactQPConfig(backend=backend))
    r, R, _, w_imp, b, _ = random_problem(np.random.default_rng(5))
    for alpha in ([1.0, 0.0], [0.0, 1.0], [0.0, 0.0]):
        w = qp.solve(r, R, np.array(alpha), w_imp, b)
        assert not qp.nonoptimal, qp.last_status
        pinned = np.array(alpha) == 0.0
        np.testing.assert_allclose(w[pinned], w_imp[pinned], atol=1e-7)


def test_transition_bounds_at_intermediate_alpha(qp):
    r = np.array([[0.0, 0.1, -0.9], [0.0, -0.1, -0.9]])
    w_imp = np.array([[0.0, 0.0, 0.0, 0.0, 0.0, 0.0], [4.0, -3.0, 20.0, 0.5, -0.5, 0.1]])
    alpha = np.array([1.0, 0.3])
    # a heavy demand centred between the feet: the transition foot runs into its blended upper bound
    b = np.array([0.0, 0.0, 2 * CFG.f_max, 0.0, 0.0, 0.0])
    w = qp.solve(r, FLAT, alpha, w_imp, b).copy()
    assert_constraints(w, FLAT, alpha, w_imp)
    np.testing.assert_allclose(w[1, 2], 0.3 * CFG.f_max + 0.7 * 20.0, atol=TOL)  # (25), upper
    np.testing.assert_allclose(w[0, 2], CFG.f_max, atol=TOL)
    # almost no demand: both feet sit on their (blended) lower bounds
    b = np.array([0.0, 0.0, 10.0, 0.0, 0.0, 0.0])
    w = qp.solve(r, FLAT, alpha, w_imp, b).copy()
    assert_constraints(w, FLAT, alpha, w_imp)
    np.testing.assert_allclose(w[1, 2], 0.3 * CFG.f_min + 0.7 * 20.0, atol=TOL)  # (25), lower
    np.testing.assert_allclose(w[0, 2], CFG.f_min, atol=TOL)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), alpha=st.floats(0.0, 1.0))
def test_intermediate_alpha_constraints_random(qp, seed, alpha):
    r, R, _, w_imp, b, f_d = random_problem(np.random.default_rng(seed))
    # an impedance wrench well outside the contact constraints (pulling, tangential, large torques)
    w_imp = w_imp * np.array([5.0, 5.0, -1.0, 10.0, 10.0, 20.0])
    a = np.array([1.0, alpha])
    w = qp.solve(r, R, a, w_imp, b, f_d)
    assert not qp.nonoptimal
    assert_constraints(w, R, a, w_imp)


def test_solution_continuous_in_alpha(qp):
    r, R, _, w_imp, b, _ = random_problem(np.random.default_rng(2))
    w_imp = w_imp * np.array([5.0, 5.0, -1.0, 10.0, 10.0, 20.0])
    d_alpha = 1e-3
    path = []
    for a in np.linspace(0.0, 1.0, round(1 / d_alpha) + 1):
        path.append(qp.solve(r, R, np.array([1.0, a]), w_imp, b).copy())
    steps = np.abs(np.diff(np.array(path), axis=0)).max(axis=(1, 2))
    # the bounds move by d_alpha * |lo - u_imp| <= d_alpha (f_max + |w_imp|) per step; a jump (a
    # switch in the constraint set) would show as a step of the order of the wrenches themselves
    assert steps.max() < 4 * d_alpha * (CFG.f_max + np.abs(w_imp).max())
    np.testing.assert_allclose(path[0][1], w_imp[1], atol=1e-9)
    stance = qp.solve(r, R, np.ones(2), w_imp, b)
    np.testing.assert_allclose(path[-1], stance, atol=1e-9)


def test_infeasible_demand_still_returns_best_effort(qp):
    r = np.array([[0.0, 0.1, -0.9], [0.0, -0.1, -0.9]])
    mu_p = CFG.mu / math.sqrt(2.0)
    # tangential demand far outside the friction pyramid (2000 N against m g)
    b = np.array([2000.0, 0.0, MG, 0.0, 0.0, 0.0])
    w = qp.solve(r, FLAT, np.ones(2), np.zeros((2, 6)), b).copy()
    assert not qp.nonoptimal
    assert_constraints(w, FLAT, np.ones(2), np.zeros((2, 6)))
    np.testing.assert_allclose(w[:, 0], mu_p * w[:, 2], atol=TOL)  # both feet on the pyramid edge
    assert w[:, 0].sum() < 2000.0
    np.testing.assert_allclose(w, ContactQP(ContactQPConfig(backend="quadprog")).solve(
        r, FLAT, np.ones(2), np.zeros((2, 6)), b), atol=1e-3)
    # a moment no sole can produce, and an absurd vertical demand
    for b in (np.array([0.0, 0.0, MG, 800.0, -600.0, 300.0]), np.array([0.0, 0.0, 1e5, 0.0, 0.0, 0.0])):
        w = qp.solve(r, FLAT, np.ones(2), np.zeros((2, 6)), b)
        assert not qp.nonoptimal and np.all(np.isfinite(w))
        assert_constraints(w, FLAT, np.ones(2), np.zeros((2, 6)))


def test_yaw_of_the_whole_problem_rotates_the_solution(qp):
    # default weights are isotropic per block, so the QP commutes with a world yaw
    r, R, alpha, w_imp, b, f_d = random_problem(np.random.default_rng(9), with_f_d=True)
    w = qp.solve(r, R, alpha, w_imp, b, f_d).copy()
    Rz = Rotation.from_euler("z", 0.8).as_matrix()

    def turn(x):  # rotate every 3-vector of the last axis
        return (x.reshape(-1, 3) @ Rz.T).reshape(x.shape)

    w_turned = qp.solve(turn(r), Rz @ R, alpha, turn(w_imp), turn(b), turn(f_d))
    np.testing.assert_allclose(w_turned, turn(w), atol=1e-6 * MG)


def test_nonoptimal_returns_feasible_fallback():
    qp = ContactQP(ContactQPConfig(max_iter=1))
    r = np.array([[0.0, 0.1, -0.9], [0.0, -0.1, -0.9]])
    w_imp = np.array([[0.0] * 6, [4.0, -3.0, 20.0, 0.5, -0.5, 0.1]])
    alpha = np.array([1.0, 0.4])
    b = np.array([2000.0, 300.0, MG, 100.0, 50.0, 30.0])
    w = qp.solve(r, FLAT, alpha, w_imp, b)
    assert qp.nonoptimal and "exitflag" in qp.last_status
    assert_constraints(w, FLAT, alpha, w_imp)
    # fallback: no tangential force or torque beyond the blended-in impedance wrench
    np.testing.assert_allclose(w[0], [0, 0, min(MG / 1.4, CFG.f_max), 0, 0, 0], atol=1e-9)


def test_output_buffer_is_reused(qp):
    problem = random_problem(np.random.default_rng(4))
    first = qp.solve(*problem)
    assert qp.solve(*problem) is first and qp.solve_time_us > 0.0


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("mu", 0.0), ("mu", 3.0), ("mu_z", 0.0), ("mu_z", 0.5), ("f_min", -1.0), ("f_max", 40.0),
        ("cop_margin", 0.06), ("cop_margin", -0.01), ("q_c", (1.0,) * 5), ("q_c", (1e3,) * 5 + (0.0,)),
        ("q_f", (1e-3,) * 5 + (-1.0,)), ("q_c/q_f", None), ("backend", "cvxopt"), ("max_iter", 0),
        ("max_iter", 2.5),
    ],
)
def test_bad_config_names_field(field, value):
    kwargs = {"q_c": (1.0,) * 6, "q_f": (1.0,) * 6} if field == "q_c/q_f" else {field: value}
    with pytest.raises(ValueError, match=field.replace("/", ".")):
        ContactQPConfig(**kwargs)
