"""studies.fall_factors: the variants are valid changes, the overrides and the sign test are right, the
JSON has the documented keys."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.stats import binomtest

from studies import fall_factors
from studies.fall_factors import (
    ENV_ID,
    MIN_SOLE_GAP,
    VARIANTS,
    capture_target,
    dcm_foothold_action,
    dcm_timing_action,
    inward_error,
    latch_timing,
    push_class,
    push_outcomes,
    push_records,
    sign_test_p,
    tilt_reflex_action,
    with_overrides,
)
from toro_gym.constants import FOOT_WIDTH, LEFT, RIGHT
from toro_gym.envs.randomize import ChallengeConfig
from toro_gym.envs.walk import ACTION_NAMES, WalkEnv
from toro_gym.scenarios import default_config
from toro_gym.sim import Push

VARIANT_KEYS = {
    "doc", "fall_rate", "fall_rate_ci95", "falls", "episodes", "falls_by_patch", "falls_by_push", "paired",
    "falls_by_impulse",
    "survivor_tilt_max_deg_median", "per_episode",
}


def test_with_overrides_sets_nested_fields_and_names_the_valid_ones():
    cfg = default_config("mixed", 20.0)
    new = with_overrides(cfg, {"terrain.grass_timeconst": 0.02, "wbc.qp.cop_margin": 0.03,
                               "touchdown_force": 60.0})
    assert new.terrain.grass_timeconst == 0.02 and new.wbc.qp.cop_margin == 0.03
    assert new.touchdown_force == 60.0
    assert new.terrain.grass_friction == cfg.terrain.grass_friction and cfg.terrain.grass_timeconst == 0.1
    with pytest.raises(ValueError, match=r"SimConfig.wbc.qp: unknown field 'margin'.*cop_margin"):
        with_overrides(cfg, {"wbc.qp.margin": 0.03})
    with pytest.raises(ValueError, match="not a config object"):
        with_overrides(cfg, {"touchdown_force.x": 1.0})
    with pytest.raises(ValueError, match="cop_margin"):  # the config's own range check
        with_overrides(cfg, {"wbc.qp.cop_margin": 0.5})


def test_every_variant_is_a_valid_change():
    cfg = default_config("mixed", 20.0)
    for name, v in VARIANTS.items():
        with_overrides(cfg, v.config)
        ChallengeConfig.resolve(dict(v.challenge))
        assert set(v.action) <= set(ACTION_NAMES), name
        assert all(-1.0 <= a <= 1.0 for a in v.action.values()), name
        WalkEnv(terrain="mixed", **v.env)  # the env validates its keyword arguments
        assert v.dcm_foothold_gain > 0 or not v.dcm_foothold_predict, name
        assert v.dcm_timing_scale >= 0.0 and v.dcm_timing_deadzone >= 0.0, name
        assert v.tilt_reflex_deg >= 0.0 and v.cut_sole_tilt_deg >= 0.0 and v.cut_swing_error >= 0.0, name
        assert not v.cut_capture or v.cut_swing_error > 0 or v.cut_sole_tilt_deg > 0, name  # has a trigger
        assert min(v.arm_reflex) >= 0.0 and v.arm_reflex_deadzone_deg >= 0.0, name
        assert v.arm_stiffness is None or v.arm_stiffness >= 0.0, name
    assert VARIANTS["baseline"] == fall_factors.Variant(VARIANTS["baseline"].doc)
    a = fall_factors.constant_action(VARIANTS["w_cop_x10"], ACTION_NAMES)
    assert a[ACTION_NAMES.index("w_cop")] == 1.0 and abs(a).sum() == 1.0


def test_the_envs_arm_action_at_full_gain_is_the_arm_torque_dz3_rule():
    from toro_gym.rules import ArmReflexConfig

    c, v = ArmReflexConfig(), VARIANTS["arm_torque_dz3"]
    assert (c.k_p, c.k_d) == v.arm_reflex and c.deadzone_deg == v.arm_reflex_deadzone_deg
    assert c.stiffness == v.arm_stiffness


def test_the_envs_step_gain_at_1_is_the_dcm_foothold_k1_wide_rule():
    """``dcm_stepping`` with ``step_gain`` = 1 against the rule (:func:`dcm_foothold_action` of the
    previous step's DCM error, K = 1, the variant's step ranges) on the foothold action of an env
    without it: the same commanded offsets and the same episode, state for state."""
    import gymnasium as gym

    v = VARIANTS["dcm_foothold_k1_wide"]
    kw = dict(episode_seconds=3.0, challenge={"push_start": 0.5, "push_interval": 1.0}, **v.env)
    env = gym.make(ENV_ID, dcm_stepping=True, **kw)
    rule = gym.make(ENV_ID, **kw)
    a_env = np.zeros(len(ACTION_NAMES) + 1)
    a_env[-1] = 1.0
    a_rule = np.zeros(len(ACTION_NAMES))
    _, info = env.reset(seed=5)
    _, info_rule = rule.reset(seed=5)
    offsets = []
    for _ in range(150):
        err = info_rule["dcm"] - info_rule["dcm_ref"]
        a_rule[7:9] = dcm_foothold_action(err, v.dcm_foothold_gain, rule.unwrapped.step_range)
        *_, term, trunc, info = env.step(a_env)
        *_, info_rule = rule.step(a_rule)
        np.testing.assert_array_equal(info["step_offset"], info_rule["step_offset"])
        offsets.append(info["step_offset"])
        if term or trunc:
            break
    np.testing.assert_array_equal(env.unwrapped.loop.data.qpos, rule.unwrapped.loop.data.qpos)
    assert np.abs(offsets).max() > 0.005  # the pushes moved the footholds


def test_predicted_foothold_is_the_dcm_error_at_touchdown_under_eq1():
    """With the VRP on its reference, (3) leaves d/dt e = e / b for the DCM error e = xi - xi_ref: the
    predicted rule moves the foothold by K e(t + tau), integrated here numerically."""
    b, tau, gain, err = 0.3, 0.45, 0.8, np.array([0.012, -0.007, 0.3])
    e_td = solve_ivp(lambda t, e: e / b, (0.0, tau), err[:2], rtol=1e-10, atol=1e-12).y[:, -1]
    step_range = np.array([0.2, 0.06])
    np.testing.assert_allclose(dcm_foothold_action(err, gain, step_range, tau, b) * step_range, gain * e_td,
                               rtol=1e-7)
    np.testing.assert_allclose(dcm_foothold_action(err, gain, step_range), gain * err[:2] / step_range)
    np.testing.assert_array_equal(dcm_foothold_action(10 * err, gain, step_range, tau, b), [1.0, -1.0])


@given(st.floats(-0.1, 0.1), st.floats(-0.1, 0.1), st.floats(0.0, 1.0))
def test_timing_rule_is_rotation_invariant_and_saturates_at_its_scale(ex, ey, angle):
    """The rule asks for the same shortening whatever the error's direction: -|e| / scale, down to -1."""
    scale = 0.03
    c, s = np.cos(2 * np.pi * angle), np.sin(2 * np.pi * angle)
    a = dcm_timing_action(np.array([ex, ey, 0.5]), scale)
    assert a == pytest.approx(dcm_timing_action(np.array([c * ex - s * ey, s * ex + c * ey, -0.5]), scale))
    assert a == pytest.approx(max(-1.0, -np.hypot(ex, ey) / scale))
    assert -1.0 <= a <= 0.0
    # with a dead zone: nothing inside it, then the same slope
    dz = 0.02
    assert dcm_timing_action(np.array([ex, ey, 0.0]), scale, dz) == pytest.approx(
        -min(1.0, max(0.0, np.hypot(ex, ey) - dz) / scale))


def test_timing_latch_only_shortens_within_a_single_support_and_holds_through_double_support():
    assert latch_timing(-0.2, -0.7, fresh=False) == -0.7  # a bigger cut is taken
    assert latch_timing(-0.7, 0.0, fresh=False) == -0.7  # not slowed back within the swing
    assert latch_timing(-0.7, None, fresh=False) == -0.7  # double support: held for the next step
    assert latch_timing(-0.7, 0.0, fresh=True) == 0.0  # the next single support starts afresh


def test_inward_error_points_towards_the_swing_foot():
    err = np.array([0.03, 0.02, 0.0])
    assert inward_error(err, (False, True)) == 0.02  # left foot swinging, error to the left (+y)
    assert inward_error(err, (True, False)) == -0.02  # right foot swinging: the same error is outward
    assert inward_error(err, (True, True)) == 0.0 and inward_error(-err, (True, True)) == 0.0
    assert inward_error(np.array([0.0, -0.02, 0.0]), (True, False)) == 0.02  # mirror image


@given(st.floats(0.0, 40.0), st.floats(0.0, 1.0))
def test_tilt_reflex_steps_towards_the_lean_beyond_its_threshold(tilt_deg, heading):
    """The torso z axis leaning by ``tilt`` towards ``heading``: zero below 10 deg; beyond, t_ss = -1 and
    the foothold offset is com_height sin(tilt) along the lean (clipped to the ranges)."""
    th, ps = np.radians(tilt_deg), 2 * np.pi * heading
    z = np.array([np.sin(th) * np.cos(ps), np.sin(th) * np.sin(ps), np.cos(th)])
    step_range = np.array([0.2, 0.06])
    t_ss, foothold = tilt_reflex_action(z, 10.0, 0.9, step_range)
    if tilt_deg < 9.999:
        assert t_ss == 0.0 and np.all(foothold == 0.0)
    elif tilt_deg > 10.001:
        assert t_ss == -1.0
        np.testing.assert_allclose(foothold * step_range,
                                   np.clip(0.9 * np.sin(th) * np.array([np.cos(ps), np.sin(ps)]),
                                           -step_range, step_range), atol=1e-12)


@given(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-0.3, 0.3))
def test_capture_target_keeps_the_soles_apart_and_is_mirror_symmetric(x, y, stance_y):
    """A capture foothold on the swing foot's own side, far enough from the stance foot, is kept; one
    closer (or across) moves sideways to FOOT_WIDTH + MIN_SOLE_GAP from it; x is never changed; the
    right foot is the mirror image of the left."""
    gap = FOOT_WIDTH + MIN_SOLE_GAP
    left = capture_target(np.array([x, y]), stance_y, LEFT)
    assert left[0] == x
    assert left[1] == (y if y - stance_y >= gap else pytest.approx(stance_y + gap))
    right = capture_target(np.array([x, -y]), -stance_y, RIGHT)
    np.testing.assert_allclose(right, [x, -left[1]], atol=1e-12)
    # the soles' facing edges (half a width from each centre) are at least the gap apart, on the left
    assert (left[1] - FOOT_WIDTH / 2) - (stance_y + FOOT_WIDTH / 2) >= MIN_SOLE_GAP - 1e-12


_SUPPORTS = st.sampled_from([(True, False), (False, True), (True, True)])


@given(st.floats(-200, 200), st.floats(-200, 200), _SUPPORTS)
def test_push_class_is_mirror_symmetric(fx, fy, contact):
    """Mirroring the push (y -> -y) and the feet keeps its class; forward/backward flip with x."""
    mirrored = push_class((fx, -fy), contact[::-1])
    assert push_class((fx, fy), contact) == mirrored
    c = push_class((fx, fy), contact)
    assert c.split("/")[0] == ("double" if all(contact) else "single")
    if abs(fx) > abs(fy):
        assert c.endswith("forward" if fx > 0 else "backward")


def test_push_class_names_outward_towards_the_stance_foot():
    assert push_class((0.0, 50.0), (True, False)) == "single/outward"  # left stance, pushed left
    assert push_class((0.0, 50.0), (False, True)) == "single/inward"
    assert push_class((10.0, -50.0), (True, True)) == "double/lateral"
    assert push_class((-60.0, 5.0), (True, True)) == "double/backward"


def test_a_fall_counts_for_the_last_push_before_it():
    pushes = (Push(2.0, (30.0, 40.0), 0.2), Push(5.0, (0.0, -60.0), 0.2), Push(9.0, (10.0, 0.0), 0.2))
    classes = ["double/lateral", "single/outward"]  # the third push never started
    recs = push_records(pushes, classes, True, 6.5)
    assert [r["fell"] for r in recs] == [False, True] and recs[0]["impulse_Ns"] == pytest.approx(10.0)
    assert not any(r["fell"] for r in push_records(pushes, classes, False, 20.0))
    episodes = [{"pushes": recs}, {"pushes": push_records(pushes, ["single/outward"] * 3, False, 20.0)}]
    assert push_outcomes(episodes) == {"double/lateral": {"pushes": 1, "falls": 0},
                                       "single/outward": {"pushes": 4, "falls": 1}}


def test_pushes_are_binned_by_impulse_and_counted():
    from studies.fall_factors import impulse_bin

    assert [impulse_bin(x) for x in (8.0, 10.0, 11.99, 12.0, 14.0, 16.0)] == \
        ["<10", "10-12", "10-12", "12-14", ">=14", ">=14"]
    eps = [{"pushes": [{"class": "single/inward", "impulse_Ns": 15.0, "fell": True},
                       {"class": "single/inward", "impulse_Ns": 9.0, "fell": False}]},
           {"pushes": [{"class": "double/lateral", "impulse_Ns": 14.5, "fell": False}]}]
    assert push_outcomes(eps) == {"double/lateral": {"pushes": 1, "falls": 0},
                                  "single/inward": {"pushes": 2, "falls": 1}}
    by_impulse = push_outcomes(eps, lambda p: impulse_bin(p["impulse_Ns"]), fall_factors._IMPULSE_ORDER.index)
    assert by_impulse == {"<10": {"pushes": 1, "falls": 0}, ">=14": {"pushes": 2, "falls": 1}}
    assert fall_factors._IMPULSE_ORDER == ["<10", "10-12", "12-14", ">=14"]  # the JSON's order


@pytest.mark.parametrize("b, c", [(0, 5), (3, 3), (1, 9), (7, 2), (0, 1)])
def test_sign_test_is_the_exact_binomial_test(b, c):
    assert sign_test_p(b, c) == pytest.approx(binomtest(b, b + c, 0.5).pvalue, rel=1e-12)
    assert sign_test_p(0, 0) == 1.0


def test_run_writes_the_documented_keys(tmp_path, capsys):
    out, md = tmp_path / "ff.json", tmp_path / "ff.md"
    argv = ["--variants", "t_ss_minus30", "capture_k1_wide", "--episodes", "1", "--seconds", "1.2",
            "--workers", "1", "--json", str(out), "--markdown", str(md)]
    assert fall_factors.main(argv) == 0
    data = json.loads(out.read_text())
    assert list(data) == ["baseline", "t_ss_minus30", "capture_k1_wide"]
    for r in data.values():
        assert VARIANT_KEYS <= set(r) and r["episodes"] == 1
        assert set(r["paired"]) == {"only_baseline_fell", "only_variant_fell", "both_fell", "p_value"}
        assert r["per_episode"][0]["seed"] == 100 and r["per_episode"][0]["patch"] == "pad"
        assert isinstance(r["per_episode"][0]["pushes"], list) and isinstance(r["falls_by_push"], dict)
        assert 0.0 <= r["per_episode"][0]["tilt_max_deg"] < 45.0  # 1.2 s of walking, no fall
        assert r["survivor_tilt_max_deg_median"] == r["per_episode"][0]["tilt_max_deg"]
    assert "| t_ss_minus30 |" in md.read_text()


def test_unknown_variant_exits_with_the_valid_names(capsys):
    assert fall_factors.main(["--variants", "nope", "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert "nope" in err and "no_pushes" in err
