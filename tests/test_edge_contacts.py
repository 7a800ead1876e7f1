"""Edge contacts (paper Section II-B): the pivot's kinematics, the reference, the QP's line contact, the loop.

The CoP bounds and the line contact are recomputed here from their definitions (the CoP's x between the
moving rear bound and the front edge; no moment about the edge but the impedance's while pivoting),
the kinematics against finite differences and the fixed front edge.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from toro_gym.constants import FOOT_LENGTH, GRAVITY, RIGHT, TOTAL_MASS
from toro_gym.control.contact_qp import BACKENDS, LINE_BAND, ContactQP, ContactQPConfig
from toro_gym.planning import FootPose, GaitConfig, WalkingReference, rpy_matrix
from toro_gym.planning.edge import PEAK_RATE, pivot_pitch, pivot_state, reexpand, rpy_rates
from toro_gym.planning.swing import world_rates
from toro_gym.scenarios import default_config
from toro_gym.sim import ClosedLoop

CFG = ContactQPConfig()
HALF = FOOT_LENGTH / 2
C_Y = FOOT_LENGTH / 2 - CFG.cop_margin
M_CAP = 0.5 * C_Y * CFG.f_max
FLAT = np.tile(np.eye(3), (2, 1, 1))
EXACT = [b for b in BACKENDS if b != "qpsolvers_osqp"]
TOL = 1e-6 * CFG.f_max


# ------------------------------------------------------------------------------ pivot kinematics
def test_pivot_pitch_boundary_conditions():
    """At rest at the pivot's start; at lift-off the pitch is ``toe_off_pitch``, its rate the largest
    (``PEAK_RATE`` theta / T_p) and its acceleration zero; the rate is the derivative of the angle."""
    th_lo, T_p = 0.4, 0.2
    np.testing.assert_allclose(pivot_pitch(0.0, th_lo, T_p), (0.0, 0.0, 0.0), atol=1e-15)
    th, dth, ddth = pivot_pitch(T_p, th_lo, T_p)
    assert th == pytest.approx(th_lo) and dth == pytest.approx(PEAK_RATE * th_lo / T_p)
    assert ddth == pytest.approx(0.0, abs=1e-12)
    taus = np.linspace(0.0, T_p, 401)
    samples = np.array([pivot_pitch(t, th_lo, T_p) for t in taus])
    assert np.all(np.diff(samples[:, 1]) >= 0.0)  # the rate grows up to lift-off
    h = taus[1] - taus[0]
    np.testing.assert_allclose(np.gradient(samples[:, 0], h)[1:-1], samples[1:-1, 1], atol=1e-4)
    np.testing.assert_allclose(np.gradient(samples[:, 1], h)[1:-1], samples[1:-1, 2], atol=1e-2)


@settings(max_examples=30, deadline=None, derandomize=True)
@given(yaw=st.floats(-3.0, 3.0), roll=st.floats(-0.2, 0.2), pitch0=st.floats(-0.2, 0.2),
       theta=st.floats(0.0, 0.8), dtheta=st.floats(-5.0, 5.0), ddtheta=st.floats(-50.0, 50.0))
def test_pivot_keeps_the_front_edge_fixed_and_its_rates_are_derivatives(yaw, roll, pitch0, theta, dtheta,
                                                                        ddtheta):
    pos, rpy = np.array([0.3, -0.1, 0.02]), (roll, pitch0, yaw)
    edge0 = pos + rpy_matrix(rpy) @ [HALF, 0.0, 0.0]

    def at(t):  # theta(t) a parabola through (theta, dtheta, ddtheta) at t = 0
        th = theta + dtheta * t + 0.5 * ddtheta * t * t
        return pivot_state(pos, rpy, th, dtheta + ddtheta * t, ddtheta)

    c, v, a, rpy_t, w, dw = at(0.0)
    R = rpy_matrix(rpy_t)
    np.testing.assert_allclose(c + R @ [HALF, 0.0, 0.0], edge0, atol=1e-12)  # the edge stays
    np.testing.assert_allclose(R, rpy_matrix(rpy) @ rpy_matrix((0.0, theta, 0.0)), atol=1e-12)
    h = 1e-6
    plus, minus = at(h), at(-h)
    np.testing.assert_allclose((plus[0] - minus[0]) / (2 * h), v, atol=1e-6)
    np.testing.assert_allclose((plus[1] - minus[1]) / (2 * h), a, atol=1e-4)
    dR = (rpy_matrix(plus[3]) - rpy_matrix(minus[3])) / (2 * h) @ R.T  # skew(omega)
    np.testing.assert_allclose([dR[2, 1], dR[0, 2], dR[1, 0]], w, atol=1e-6)
    np.testing.assert_allclose((plus[4] - minus[4]) / (2 * h), dw, atol=1e-4)


@settings(max_examples=30, deadline=None, derandomize=True)
@given(rpy=st.tuples(st.floats(-1, 1), st.floats(-1.2, 1.2), st.floats(-3, 3)),
       rates=st.tuples(*[st.floats(-5, 5)] * 3), second=st.tuples(*[st.floats(-50, 50)] * 3))
def test_rpy_rates_invert_world_rates(rpy, rates, second):
    w, dw = world_rates(rpy[1], rpy[2], *rates, *second)
    got_rates, got_second = rpy_rates(rpy, w, dw)
    np.testing.assert_allclose(got_rates, rates, atol=1e-9)
    np.testing.assert_allclose(got_second, second, atol=1e-8)


def test_reexpand_is_the_polynomial_on_a_piece():
    rng = np.random.default_rng(0)
    coef = rng.normal(size=(6, 4))
    a, w = 0.3, 0.25
    sig = np.linspace(0.0, 1.0, 11)
    direct = np.array([[np.polyval(coef[::-1, j], a + w * s) for j in range(4)] for s in sig])
    piece = reexpand(coef, a, w)
    np.testing.assert_allclose([[np.polyval(piece[::-1, j], s) for j in range(4)] for s in sig], direct,
                               atol=1e-12)


# ------------------------------------------------------------------------------ the reference
GAIT = GaitConfig(step_length=0.35, t_ss=1.1, t_ds=0.4, n_steps=4, edge_contacts=True)


def _reference(gait=GAIT) -> WalkingReference:
    return WalkingReference.from_gait(gait, FootPose(0.0, 0.1), FootPose(0.0, -0.1), (0.0, 0.0, 0.96))


def test_edge_reference_is_c2_and_pivots_on_the_front_edge():
    ref = _reference()
    dt = 1e-4
    t = np.arange(0.0, ref.duration, dt)
    s = ref.sample_many(t)
    pos, vel, acc = s["foot_pos"], s["foot_vel"], s["foot_acc"]
    np.testing.assert_allclose(np.diff(pos, axis=0) / dt, 0.5 * (vel[1:] + vel[:-1]), atol=1e-6)
    np.testing.assert_allclose(np.diff(vel, axis=0) / dt, 0.5 * (acc[1:] + acc[:-1]), atol=5e-5)
    assert np.abs(np.diff(acc, axis=0)).max() < 0.05  # no step in the acceleration (C^2)
    w, rpy = s["foot_angvel"], s["foot_rpy"]
    assert np.abs(np.diff(w, axis=0)).max() < 0.01 and np.abs(np.diff(rpy, axis=0)).max() < 0.001
    edge = s["edge"]
    sched = ref.schedule
    lift_offs = [(lo, k) for lo, _, k in ref.single_support_intervals()]
    assert not np.any(edge[t < lift_offs[1][0] - GAIT.t_ds])  # the first step does not pivot
    for lo, k in lift_offs[1:]:
        foot = ref.plan.steps[k].foot
        flat = ref.plan.feet_before(k)[foot]
        front = np.array(flat.pos) + rpy_matrix(flat.rpy) @ [HALF, 0.0, 0.0]
        t_pivot = lo - (1.0 - GAIT.cop_shift) * GAIT.t_ds
        t_shift = lo - GAIT.t_ds
        shift = (t >= t_shift) & (t < t_pivot)
        ramp = (t[shift] - t_shift) / (t_pivot - t_shift)
        np.testing.assert_allclose(edge[shift, foot, 0], ramp, atol=1e-9)
        pivot = (t >= t_pivot) & (t < lo)
        assert np.all(edge[pivot, foot, 0] == 1.0) and np.all(s["contact"][pivot, foot])
        for j in np.flatnonzero(pivot)[::50]:
            R = rpy_matrix(rpy[j, foot])
            np.testing.assert_allclose(pos[j, foot] + R @ [HALF, 0.0, 0.0], front, atol=1e-9)
        j = np.searchsorted(t, lo) - 1  # the last tick of the pivot: the largest pitch rate
        assert rpy[j, foot, 1] == pytest.approx(GAIT.toe_off_pitch, abs=1e-3)
        assert np.linalg.norm(w[j, foot]) == pytest.approx(PEAK_RATE * GAIT.toe_off_pitch / (lo - t_pivot),
                                                          rel=1e-3)
        assert not np.any(edge[(t >= lo) & (t < sched.ends[1 + 2 * k]), foot])  # swinging


def test_edge_contacts_off_changes_nothing():
    """The default gait's reference sample for sample with and without the new fields' defaults."""
    a = _reference(dataclasses.replace(GAIT, edge_contacts=False))
    b = WalkingReference.from_gait(GaitConfig(step_length=0.35, t_ss=1.1, t_ds=0.4, n_steps=4),
                                   FootPose(0.0, 0.1), FootPose(0.0, -0.1), (0.0, 0.0, 0.96))
    t = np.linspace(0.0, a.duration, 997)
    sa, sb = a.sample_many(t), b.sample_many(t)
    for key in sa:
        np.testing.assert_array_equal(sa[key], sb[key])
    assert not sa["edge"].any()


def test_bad_edge_parameters_name_the_field():
    with pytest.raises(ValueError, match=r"GaitConfig\.toe_off_pitch = 0\.0"):
        GaitConfig(edge_contacts=True, toe_off_pitch=0.0)
    with pytest.raises(ValueError, match=r"GaitConfig\.cop_shift = 1\.0"):
        GaitConfig(cop_shift=1.0)
    with pytest.raises(ValueError, match=r"GaitConfig\.edge_contacts = 'yes'"):
        GaitConfig(edge_contacts="yes")


# ------------------------------------------------------------------------------ the QP
def cop_rows(u, e, p, u_imp):
    """The CoP-x constraints of an edge contact at full stance, from their definition: ``x_min <= -tau_y
    / f_z <= x_max`` (x_min, x_max from the sole to the front edge as e goes 0 -> 1), the moment about
    the front edge shifted by the pivot's share of the impedance's (clipped)."""
    x_min, x_max = -C_Y + e * (HALF - LINE_BAND + C_Y), C_Y + e * (HALF - C_Y)
    m_imp = float(np.clip(p * (u_imp[4] + HALF * u_imp[2]), -M_CAP, M_CAP))
    fz, ty = u[2], u[4]
    return np.array([ty + x_min * fz - m_imp, -ty - x_max * fz + m_imp])


def _problem(rng):
    r = np.array([[0.2, 0.1, -0.9], [-0.15, -0.1, -0.88]])
    w_imp = rng.uniform([-30, -30, -50, -20, -40, -2], [30, 30, 100, 20, 40, 2], (2, 6))
    acc = np.array([0.0, 0.0, GRAVITY]) + rng.uniform(-2, 2, 3)
    b = np.concatenate([TOTAL_MASS * acc, rng.uniform(-60, 60, 3)])
    return r, w_imp, b


@settings(max_examples=60, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**32 - 1), e=st.floats(0.0, 1.0), p=st.floats(0.0, 1.0),
       alpha=st.sampled_from([1.0, 0.7, 0.3, 0.0]))
def test_line_contact_qp_is_never_infeasible_and_holds_its_cop(seed, e, p, alpha):
    r, w_imp, b = _problem(np.random.default_rng(seed))
    qp = ContactQP()
    edge = np.array([[0.0, 0.0], [e, p]])  # the right (rear) foot on its edge
    a = np.array([1.0, alpha])
    w = qp.solve(r, FLAT, a, w_imp, b, None, edge).copy()
    assert not qp.nonoptimal, qp.last_status
    rows = cop_rows(w[RIGHT], e, p, w_imp[RIGHT])
    bound = (1 - alpha) * np.maximum(cop_rows(w_imp[RIGHT], e, 0.0, w_imp[RIGHT]), 0.0)
    # the pivot moment enters the bounds with alpha
    rows_alpha = rows + (1 - alpha) * np.array([1.0, -1.0]) * float(
        np.clip(p * (w_imp[RIGHT, 4] + HALF * w_imp[RIGHT, 2]), -M_CAP, M_CAP))
    assert np.all(rows_alpha <= bound + TOL), (rows_alpha, bound)
    if alpha == 1.0 and e == 1.0:  # a line contact: the moment about the edge is the impedance's share
        m = w[RIGHT, 4] + HALF * w[RIGHT, 2]
        m_p = np.clip(p * (w_imp[RIGHT, 4] + HALF * w_imp[RIGHT, 2]), -M_CAP, M_CAP)
        assert m_p - 1e-6 <= m <= m_p + LINE_BAND * w[RIGHT, 2] + 1e-6
        if p == 0.0:  # the CoP on the front edge
            assert -w[RIGHT, 4] / w[RIGHT, 2] == pytest.approx(HALF, abs=LINE_BAND + 1e-9)


def test_cop_bounds_move_continuously_to_the_edge():
    """The solution is continuous in the CoP-edge weight (the bounds are linear in it): the largest change
    between neighbouring weights shrinks in proportion to their spacing (a jump would not), from the whole
    sole (the same as no edge at all) to the line contact, whose CoP is on the front edge."""
    r, w_imp, b = _problem(np.random.default_rng(3))
    b[4] += 150.0  # a pitch demand that keeps the rear CoP on its bound
    qp = ContactQP()

    def largest_step(n):
        path = []
        for e in np.linspace(0.0, 1.0, n + 1):
            edge = np.array([[0.0, 0.0], [e, 0.0]])
            path.append(qp.solve(r, FLAT, np.ones(2), w_imp, b, None, edge).copy())
            assert not qp.nonoptimal
        return np.abs(np.diff(np.array(path), axis=0)).max(), path

    coarse, path = largest_step(250)
    fine, _ = largest_step(2500)
    assert fine < 0.15 * coarse
    np.testing.assert_array_equal(path[0], ContactQP().solve(r, FLAT, np.ones(2), w_imp, b))
    cop = -path[-1][RIGHT, 4] / path[-1][RIGHT, 2]
    assert cop == pytest.approx(HALF, abs=LINE_BAND + 1e-9)


@pytest.mark.parametrize("backend", [b for b in EXACT if b != CFG.backend])
def test_edge_rows_agree_across_backends(backend):
    rng = np.random.default_rng(5)
    a, other = ContactQP(), ContactQP(ContactQPConfig(backend=backend))
    for e, p, alpha in ((0.5, 0.0, 1.0), (1.0, 0.6, 0.8), (1.0, 1.0, 0.0), (0.0, 0.0, 1.0), (1.0, 1.0, 1.0)):
        r, w_imp, b = _problem(rng)
        edge = np.array([[0.0, 0.0], [e, p]])
        alphas = np.array([1.0, alpha])
        np.testing.assert_allclose(other.solve(r, FLAT, alphas, w_imp, b, None, edge),
                                   a.solve(r, FLAT, alphas, w_imp, b, None, edge), atol=1e-4 * CFG.f_max)


# ------------------------------------------------------------------------------ the closed loop
def test_the_rear_foot_pivots_on_its_edge_with_continuous_torques():
    """A 35-cm step (beyond the flat-footed reach at the default CoM height) with edge contacts: the rear
    foot's front edge stays on the ground while it pivots, the sole reaches the toe-off pitch, the QP
    stays optimal and the joint torques have no step through the CoP shift, the pivot and the lift-off."""
    cfg = default_config("flat", 6.0, step_length=0.35, t_ss=1.1, t_ds=0.4, n_steps=3, edge_contacts=True)
    loop = ClosedLoop(cfg, 0)
    step = loop.state.steps[1]  # the first step that pivots
    lo, foot = step.lift_off, step.foot
    start = lo - cfg.gait.t_ds
    tau, edge_pts, pitch = [], [], []
    while loop.t < lo + 0.05:
        loop.tick()
        st = loop.state
        if loop.t >= start - 0.05:
            tau.append(st.tau[st.torque_idx].copy())
            assert not st.qp_nonoptimal
            if start + cfg.gait.cop_shift * cfg.gait.t_ds <= loop.t < lo:
                R = st.feet_R[foot]
                edge_pts.append(st.feet_pos[foot] + R @ [HALF, 0.0, 0.0])
                pitch.append(-math.asin(R[2, 0]))
    assert not loop.fell()
    jumps = np.abs(np.diff(np.array(tau), axis=0)).max()
    assert jumps < 15.0  # N m per tick, as in the flat-footed walk
    pts = np.array(edge_pts)
    assert np.ptp(pts[:, 0]) < 0.01 and np.ptp(pts[:, 2]) < 0.01  # pivoting on the edge, not sliding
    assert max(pitch) > 0.75 * cfg.gait.toe_off_pitch


def test_steps_shorter_than_the_sole_do_not_pivot():
    """A step that starts less than a sole length behind the stance foot keeps its foot flat: the default
    0.15-m gait with edge contacts is the same reference, sample for sample, as without."""
    short = dataclasses.replace(GAIT, step_length=0.15)
    a, b = _reference(short), _reference(dataclasses.replace(short, edge_contacts=False))
    t = np.linspace(0.0, a.duration, 997)
    sa, sb = a.sample_many(t), b.sample_many(t)
    for key in sa:
        np.testing.assert_array_equal(sa[key], sb[key])
    assert _reference().sample_many(t)["edge"].any()  # the 0.35-m steps do
