"""The push-recovery training task, its curriculum, the upper-body action and the push benchmark.

Ground truths: the task's documented distributions (counts, times, impulse bounds); the curriculum's
rule written out case by case; state-for-state equality of an episode at a zero upper-body action
with the baseline's; the shoulders' posture references against the documented offsets; a cell of
the benchmark run twice (and against a single trial at its result) from the same seed.
"""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from toro_gym.envs.randomize import PushTaskConfig, curriculum_update, push_task_pushes
from toro_gym.envs.walk import ACTION_NAMES, OBS_SIZE, UPPER_BODY_ACTIONS
from toro_gym.sim import Push


def make(env_id: str = "toro_gym/WalkPush-v0", **kw) -> gym.Env:
    return gym.make(env_id, disable_env_checker=True, **kw)


def _episode(env: gym.Env, action: np.ndarray, seed: int, options=None):
    obs, _ = env.reset(seed=seed, options=options)
    observations, rewards, infos = [obs], [], []
    done = False
    while not done:
        obs, r, term, trunc, info = env.step(action)
        observations.append(obs)
        rewards.append(r)
        infos.append(info)
        done = term or trunc
    return observations, rewards, env.unwrapped.loop.data.qpos.copy(), infos


# ---------------------------------------------------------------------------- the task's pushes
@settings(max_examples=40)
@given(seed=st.integers(0, 2**31 - 1), level=st.floats(0.0, 1.0), seconds=st.floats(3.0, 30.0))
def test_push_task_draws_follow_the_documented_distributions(seed, level, seconds):
    task = PushTaskConfig(max_pushes=3, first_push=(1.0, 2.0), gap=(1.5, 2.5), recovery=1.0)
    pushes = push_task_pushes(task, level, np.random.default_rng(seed), seconds)
    assert len(pushes) <= 3
    times = [p.t for p in pushes]
    if pushes:
        assert 1.0 <= times[0] <= 2.0
    assert all(1.5 - 1e-12 <= b - a <= 2.5 + 1e-12 for a, b in zip(times, times[1:]))
    for p in pushes:
        assert p.t <= seconds - 1.0 and p.duration == task.duration
        impulse = math.hypot(*p.force) * p.duration
        assert 0.5 * task.impulse(level) - 1e-9 <= impulse <= task.impulse(level) + 1e-9
    again = push_task_pushes(task, level, np.random.default_rng(seed), seconds)
    assert again == pushes


def test_push_counts_are_uniform_over_one_to_max():
    task = PushTaskConfig(max_pushes=3, first_push=(1.0, 1.0), gap=(1.0, 1.0), recovery=0.0)
    rng = np.random.default_rng(0)
    counts = np.bincount([len(push_task_pushes(task, 0.5, rng, 100.0)) for _ in range(3000)], minlength=4)
    assert counts[0] == 0
    np.testing.assert_allclose(counts[1:] / 3000, 1 / 3, atol=0.03)


@pytest.mark.parametrize("level, survival, expected", [
    (0.5, 0.8, 0.55), (0.5, 1.0, 0.55), (0.5, 0.79, 0.5), (0.5, 0.5, 0.5), (0.5, 0.49, 0.45),
    (0.98, 0.9, 1.0), (0.02, 0.0, 0.0), (0.0, 0.2, 0.0), (1.0, 1.0, 1.0),
])
def test_curriculum_update_rule(level, survival, expected):
    """Up by level_step at survival >= raise_above (0.8), down below lower_below (0.5), else kept;
    clamped to [0, 1]."""
    assert curriculum_update(level, survival, PushTaskConfig()) == pytest.approx(expected)


@pytest.mark.parametrize("kwargs, field", [
    (dict(max_pushes=0), "max_pushes"), (dict(impulse_min=30.0, impulse_max=20.0), "impulse_max"),
    (dict(first_push=(3.0, 2.0)), "first_push[1]"), (dict(level=1.5), "level"),
    (dict(lower_below=0.9, raise_above=0.8), "raise_above"), (dict(window=0), "window"),
])
def test_bad_push_task_config_names_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field.replace("[", r"\[").replace("]", r"\]")):
        PushTaskConfig(**kwargs)
    with pytest.raises(ValueError, match="unknown option"):
        PushTaskConfig.resolve({"impulse": 3})


def test_walk_push_id_draws_the_task_pushes_at_the_level_and_takes_exact_pushes():
    env = make()
    u = env.unwrapped
    assert u.push_task is not None and u.challenge.push_force == 0.0 and u.reward_weights["fall"] == 20.0
    u.set_push_level(1.0)
    _, info = env.reset(seed=7)
    assert info["push_level"] == 1.0
    assert len(u.sim_config.pushes) >= 1
    for p in u.sim_config.pushes:
        assert math.hypot(*p.force) * p.duration <= u.push_task.impulse(1.0) + 1e-9
    env.reset(seed=7, options={"pushes": [(2.0, 100.0, -50.0, 0.1), Push(3.0, (0.0, 10.0), 0.2)]})
    assert u.sim_config.pushes == (Push(2.0, (100.0, -50.0), 0.1), Push(3.0, (0.0, 10.0), 0.2))
    with pytest.raises(ValueError, match="unknown option"):
        env.reset(seed=7, options={"push": []})
    with pytest.raises(ValueError, match="push_level"):
        u.set_push_level(1.5)
    with pytest.raises(ValueError, match="no push task"):
        make("toro_gym/WalkFlat-v0").unwrapped.set_push_level(0.5)


def test_a_fall_costs_w_fall_once():
    env = make("toro_gym/WalkFlat-v0", w_fall=7.0, episode_seconds=4.0)
    *_, infos = _episode(env, np.zeros(len(ACTION_NAMES), np.float32), 0,
                         options={"pushes": [(1.0, 0.0, 3000.0, 0.1)]})
    assert infos[-1]["termination_reason"] == "fell"
    assert infos[-1]["reward_fall"] == -7.0 and all(i["reward_fall"] == 0.0 for i in infos[:-1])


# ---------------------------------------------------------------------------- upper-body action
_KW = dict(episode_seconds=2.5, challenge={"push_start": 0.5, "push_interval": 1.0})


def test_upper_body_zero_is_the_baseline_state_for_state_and_one_moves_the_shoulders():
    base = make("toro_gym/WalkMixed-v0", **_KW)
    env = make("toro_gym/WalkMixed-v0", upper_body=True, upper_body_range=0.3, **_KW)
    u = env.unwrapped
    assert u.action_names == (*ACTION_NAMES, *UPPER_BODY_ACTIONS)
    assert env.observation_space.shape == (OBS_SIZE + 4,)
    zero = np.zeros(len(ACTION_NAMES), np.float32)
    ref_obs, ref_r, ref_q, _ = _episode(base, zero, 4)
    obs, r, q, _ = _episode(env, np.zeros(len(ACTION_NAMES) + 4, np.float32), 4)
    np.testing.assert_array_equal(q, ref_q)
    assert r == ref_r
    for x, y in zip(obs, ref_obs):
        np.testing.assert_array_equal(x[:OBS_SIZE], y)
    a = np.append(zero, np.float32([0.0, 0.0, 1.0, -0.5]))
    env.reset(seed=4)
    env.step(a)
    st_ = u.loop.state
    ref = dict(u.loop.last_command.posture)
    for name, value in zip(UPPER_BODY_ACTIONS.values(), (0.0, 0.0, 0.3, -0.15)):
        q0 = float(st_.posture_nominal[st_.posture_joints.index(name)])
        lo, hi = st_.joint_range[st_.joint_names.index(name)]
        assert ref[name] == pytest.approx(min(hi, max(lo, q0 + value)))
    *_, q1, _ = _episode(env, a, 4)
    assert np.abs(q1 - ref_q).max() > 1e-3


def test_upper_body_offsets_add_to_the_arm_reflex_references():
    """With the arm reflex on, the offsets move the references the reflex set, not the standing ones."""
    kw = dict(arm_reflex=True, upper_body=True, upper_body_range=0.2, **_KW)
    env = make("toro_gym/WalkMixed-v0", **kw)
    names = env.unwrapped.action_names
    a = np.zeros(len(names), np.float32)
    a[names.index("arm")] = 1.0
    env.reset(seed=4)
    for _ in range(60):  # past the first push: the reflex acts
        env.step(a)
    from toro_gym.command import Command
    from toro_gym.rules import arm_reflex

    st_ = env.unwrapped.loop.state
    reflex = dict(arm_reflex(st_, Command(), 1.0, env.unwrapped.arm_config).posture)
    b = a.copy()
    b[names.index("arm_pitch_right")] = 1.0
    env.unwrapped._apply_action(b.astype(float))
    got = dict(env.unwrapped.loop.last_command.posture)
    lo, hi = st_.joint_range[st_.joint_names.index("right_shoulder_pitch")]
    expected = min(hi, max(lo, reflex["right_shoulder_pitch"] + 0.2))
    assert got["right_shoulder_pitch"] == pytest.approx(expected)
    assert got["left_shoulder_pitch"] == pytest.approx(reflex["left_shoulder_pitch"])


# ---------------------------------------------------------------------------- the curriculum in training
def test_the_curriculum_callback_moves_the_level_on_every_env_and_persists_it(tmp_path):
    ppo = pytest.importorskip("train.ppo", reason="needs the [train] extra")
    from stable_baselines3.common.vec_env import DummyVecEnv

    task = PushTaskConfig(window=2, level=0.5, level_step=0.1)
    kw = {"episode_seconds": 1.0, "push_task": {"window": 2, "level": 0.5, "level_step": 0.1}}
    venv = DummyVecEnv([ppo.EnvFactory("toro_gym/WalkPush-v0", kw, False)] * 2)
    cb = ppo.PushCurriculumCallback(task, tmp_path / "curriculum.json")
    cb.model = SimpleNamespace(get_env=lambda: venv)
    cb._on_training_start()
    for survived, level in (((True, True), 0.6), ((True, False), 0.6), ((False, False), 0.5)):
        cb.locals = {"infos": [{"fell": not s} for s in survived], "dones": [True, True]}
        cb._on_step()
        assert cb.level == pytest.approx(level)
        assert venv.get_attr("push_level") == pytest.approx([level, level])
    assert json.loads((tmp_path / "curriculum.json").read_text())["level"] == pytest.approx(0.5)
    assert ppo.PushCurriculumCallback(task, tmp_path / "curriculum.json").level == pytest.approx(0.5)
    venv.close()


# ---------------------------------------------------------------------------- push benchmark
def test_a_push_benchmark_cell_is_reproducible_by_seed():
    from eval import push_recovery

    task = dict(kind="baseline", policy="None", env_kwargs={}, terrain="flat", phase="ss_mid",
                direction_deg=90.0, duration=0.1, iters=1, seed=3)
    first = push_recovery.largest_push(task)
    again = push_recovery.largest_push(task)
    assert first == again
    impulses = [i for i, _ in first["trials"]]
    assert impulses[0] == push_recovery.FIRST_BRACKET_NS
    survived = [i for i, ok in first["trials"] if ok]
    assert first["impulse_Ns"] == (max(survived) if survived else 0.0)
    assert push_recovery.survives(task, first["trials"][-1][0]) == first["trials"][-1][1]


@pytest.mark.parametrize("t_ss_action", [0.0, -1.0])
def test_a_cells_push_lands_at_its_phase_of_the_kinds_own_gait(t_ss_action):
    """The push time of each phase is the closed form of the gait the kind walks: t_init + t_ss + t_ds
    + f t_ss in the second single support, + t_ss + f t_ds in the double support after it, with the
    timing residual's t_nom (1 + r a) when the kind holds one (here t_ss = t_ds = a)."""
    from eval import push_recovery
    from toro_gym.scenarios import default_config
    gait = default_config("flat", 20.0).gait
    scale = 1.0 + 0.3 * t_ss_action  # the default timing_range
    t_ss, t_ds = round(gait.t_ss * scale, 3), round(gait.t_ds * scale, 3)
    t2 = gait.t_init + t_ss + t_ds
    expected = {"ss_early": t2 + 0.2 * t_ss, "ss_mid": t2 + 0.5 * t_ss, "ss_late": t2 + 0.8 * t_ss,
                "ds": t2 + t_ss + 0.5 * t_ds}
    for phase, t in expected.items():
        task = dict(kind="baseline", policy="None", env_kwargs={}, terrain="flat", phase=phase,
                    direction_deg=0.0, duration=0.1, iters=0, seed=0,
                    action_overrides={"t_ss": t_ss_action, "t_ds": t_ss_action})
        assert push_recovery.push_time(task) == pytest.approx(round(t, 3), abs=1e-9), phase


def test_action_overrides_name_the_valid_components_and_refuse_a_policy():
    from eval.compare import episode_env, episode_steps

    task = dict(kind="baseline", policy="None", env_kwargs={}, terrain="flat", seconds=0.1, video=None,
                seed=0, action_overrides={"t_sss": 1.0})
    env = episode_env(task)
    with pytest.raises(ValueError, match=r"no action component 't_sss'; valid: \['t_ss'"):
        next(episode_steps(env, task))
    with pytest.raises(ValueError, match="only for the constant kinds"):
        next(episode_steps(env, {**task, "kind": "policy", "policy": None}))
    env.close()


def test_a_trial_ends_after_the_recovery_window_with_the_plan_still_walking():
    """A trial stops ``RECOVERY_S`` after the push (``stop_at``), while the id's plan has steps left:
    the recovery may step on, as in walking (the plan does not come to a stop at the push)."""
    from eval import push_recovery
    from eval.compare import run_episode
    from toro_gym.scenarios import default_config

    task = dict(kind="baseline", policy="None", env_kwargs={}, terrain="flat", phase="ds",
                direction_deg=0.0, duration=0.1, iters=0, seed=0)
    t_end = push_recovery.push_time(task) + push_recovery.RECOVERY_S
    episode = run_episode({**task, "seconds": None, "video": None, "stop_at": t_end})
    assert t_end <= episode["sim_seconds"] < t_end + 0.02 + 1e-9
    gait = default_config("flat", 20.0).gait  # the id's 20 s
    last_lift_off = gait.t_init + (gait.n_steps - 1) * (gait.t_ss + gait.t_ds)
    assert last_lift_off > t_end + 1.0


# ---------------------------------------------------------------------------- landing time
def test_t_land_zero_is_the_baseline_and_it_retimes_the_step_in_progress_and_the_next():
    """``t_land`` = 0 is the baseline state for state; -1 in mid-swing moves the touchdown of the swing
    in the air to lift-off + 0.7 t_nom while the later steps keep t_ss, and held, it also shortens
    the next single support."""
    kw = dict(episode_seconds=6.0)
    zero = np.zeros(len(ACTION_NAMES), np.float32)
    *_, ref_q, _ = _episode(make("toro_gym/WalkFlat-v0", **kw), zero, 0)
    env = make("toro_gym/WalkFlat-v0", land_timing=True, **kw)
    u = env.unwrapped
    assert u.action_names == (*ACTION_NAMES, "t_land")
    *_, q, _ = _episode(env, np.append(zero, np.float32(0.0)), 0)
    np.testing.assert_array_equal(q, ref_q)
    env.reset(seed=0)
    intervals = u.loop.reference.single_support_intervals()
    lo1 = intervals[1][0]
    t_nom = u.base_config.gait.t_ss
    while u.loop.t < lo1 + 0.2:
        env.step(np.append(zero, np.float32(0.0)))
    a = np.append(zero, np.float32(-1.0))
    env.step(a)
    now = u.loop.reference.single_support_intervals()
    assert now[1][1] == pytest.approx(max(lo1 + 0.7 * t_nom, lo1 + 0.2), abs=1e-3)
    assert now[2][1] - now[2][0] == pytest.approx(t_nom, abs=1e-9)  # not started: keeps t_ss
    while u.loop.t < now[2][0] + 0.05:
        _, _, terminated, _, _ = env.step(a)
        assert not terminated
    later = u.loop.reference.single_support_intervals()
    assert later[2][1] - later[2][0] == pytest.approx(0.7 * t_nom, abs=1e-3)


def test_replan_t_ss_current_is_retime_current_for_the_step_in_progress_only():
    """``replan(t_ss_current=T)`` gives the step in progress the touchdown of ``replan(t_ss=T,
    retime_current=True)`` and the later phases their own ``t_ss``; its reference sample is the same
    over the step in progress."""
    from toro_gym.scenarios import default_config
    from toro_gym.sim import ClosedLoop

    a = ClosedLoop(default_config("flat", 6.0), 0).reference
    b = ClosedLoop(default_config("flat", 6.0), 0).reference
    lo, td, _ = a.single_support_intervals()[1]
    t = lo + 0.25
    t_ss = a.config.t_ss
    assert a.replan(t, t_ss, a.config.t_ds, None, t_ss_current=0.5)
    assert b.replan(t, 0.5, a.config.t_ds, None, retime_current=True)
    ia, ib = a.single_support_intervals(), b.single_support_intervals()
    assert ia[1][1] == pytest.approx(ib[1][1]) == pytest.approx(lo + 0.5)
    assert ia[2][1] - ia[2][0] == pytest.approx(t_ss) and ib[2][1] - ib[2][0] == pytest.approx(0.5)
    for s in np.linspace(t, lo + 0.5, 7):
        np.testing.assert_allclose(a.sample(s).foot_pos, b.sample(s).foot_pos, atol=1e-12)
    with pytest.raises(ValueError, match="t_ss_current"):
        a.replan(t, t_ss_current=0.0)
