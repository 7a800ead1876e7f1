"""eval/compare.py: baseline vs a saved policy on the same seeds.

Ground truths: the Wilson interval's defining score-test equation and textbook values; the env run
by hand with the policy's (constant) action; a policy whose output is exactly zero must reproduce
the baseline episode for episode; the mechanical energy summed tick by tick from the joint torques
and velocities. Policies are built untrained (a zeroed or constant last layer) and episodes are short.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from toro_gym.envs.walk import ACTION_NAMES

ppo = pytest.importorskip("train.ppo", reason="needs the [train] extra (torch, stable-baselines3)")
from eval import compare  # noqa: E402

POLICY_DT = 0.01  # the policies' training env step: eval.compare must take it from config.json
PER_KIND_KEYS = ("fall_rate", "fall_rate_ci95", "distance_m_mean", "dcm_err_mean_mm", "com_err_mean_mm",
                 "tau_max_jump_Nm_mean", "energy_J_mean", "episodes")


def make_policy(folder, bias=None):
    """An untrained policy saved as train.ppo saves one: zero last layer (+ ``bias``), VecNormalize
    statistics from a few steps (not the identity), config.json with ``policy_dt = POLICY_DT``."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    env_kwargs = {"policy_dt": POLICY_DT, "episode_seconds": 1.0}
    cfg = ppo.TrainConfig(env_id="toro_gym/WalkFlat-v0", env_kwargs=env_kwargs, out=folder)
    venv = VecNormalize(DummyVecEnv([ppo.EnvFactory(cfg.env_id, cfg.env_kwargs, False)]))
    venv.reset()
    for _ in range(5):
        venv.step(np.zeros((1, len(ACTION_NAMES)), np.float32))
    model = ppo.PPO("MlpPolicy", venv, policy_kwargs=ppo.policy_kwargs(cfg), seed=0, **ppo.ppo_kwargs(cfg))
    ppo.zero_action_head(model)
    if bias is not None:
        with ppo.torch.no_grad():
            model.policy.action_net.bias[:] = ppo.torch.as_tensor(bias)
    folder.mkdir(parents=True, exist_ok=True)
    ppo.save_policy(model, folder / "model.zip", folder / "vecnormalize.pkl")
    (folder / "config.json").write_text(json.dumps(cfg.to_json()))
    venv.close()
    return folder / "model.zip"


@pytest.fixture(scope="module")
def zero_policy(tmp_path_factory):
    return make_policy(tmp_path_factory.mktemp("zero"))


BIAS = np.array([0.5, -0.5, 1.0, 0.3, -0.2, 0.8, 2.0, 0.5, -0.5], dtype=np.float32)  # w_effort: clipped to 1


@pytest.fixture(scope="module")
def bias_policy(tmp_path_factory):
    return make_policy(tmp_path_factory.mktemp("bias"), BIAS)


# ---------------------------------------------------------------------------- Wilson interval
def test_distance_matched_counts_only_falls_on_the_stretch_both_walked():
    def ep(seed, fell, d):
        return {"seed": seed, "fell": fell, "distance_m": d}

    base = [ep(0, True, 1.8), ep(1, True, 1.8), ep(2, True, 0.5), ep(3, False, 2.1), ep(4, True, 1.2)]
    pol = [ep(0, False, 1.6),  # the baseline fell beyond where the slower policy's time ran out
           ep(1, True, 1.75),  # both fell at the same place (within a step)
           ep(2, False, 1.7),  # the baseline fell early, the policy walked past that point
           ep(3, True, 1.0),   # the policy fell where the baseline walked on
           ep(4, True, 0.4)]   # both fell: the policy first; the baseline walked past 0.4 + 0.15
    dm = compare.distance_matched(base, pol, tolerance_m=0.15)
    assert (dm["baseline"]["falls"], dm["policy"]["falls"]) == (2, 3)  # seeds 1, 2 / seeds 1, 3, 4
    assert dm["baseline"]["fall_rate"] == 0.4
    assert dm["policy"]["fall_rate_ci95"] == compare.wilson_interval(3, 5)
    assert (dm["both_fell"], dm["baseline_only_fell"], dm["policy_only_fell"]) == (2, 2, 1)
    with pytest.raises(ValueError, match="same seeds"):
        compare.distance_matched(base, pol[::-1])


def test_wilson_interval_textbook_values():
    assert compare.wilson_interval(0, 10) == pytest.approx([0.0, 0.2775], abs=1e-4)
    assert compare.wilson_interval(5, 10) == pytest.approx([0.2366, 0.7634], abs=1e-4)
    assert compare.wilson_interval(10, 10) == pytest.approx([0.7225, 1.0], abs=1e-4)
    assert compare.wilson_interval(0, 0) == [0.0, 1.0]


@given(st.integers(1, 500).flatmap(lambda n: st.tuples(st.integers(0, n), st.just(n))))
def test_wilson_bounds_solve_the_score_test_equation(kn):
    """The bounds are the p where the score statistic |k - n p| / sqrt(n p (1 - p)) equals z."""
    k, n = kn
    z = compare.Z95
    lo, hi = compare.wilson_interval(k, n)
    assert 0.0 <= lo <= k / n <= hi <= 1.0
    for p in (lo, hi):
        assert (k - n * p) ** 2 == pytest.approx(z * z * n * p * (1.0 - p), rel=1e-9, abs=1e-9 * n)


# ---------------------------------------------------------------------------- episodes
def task(policy, kind, seed=0, seconds=0.4, terrain="flat", env_kwargs=None):
    kw = {"policy_dt": POLICY_DT} if env_kwargs is None else env_kwargs
    return dict(terrain=terrain, seed=seed, kind=kind, policy=str(policy), env_kwargs=kw, seconds=seconds,
                video=None)


def test_policy_episode_is_the_env_run_with_the_policys_action(bias_policy):
    """With a zero weight matrix the deterministic action is clip(bias) for every observation: the
    episode must be the env's own rollout under that constant action, and differ from the baseline."""
    got = compare.run_episode(task(bias_policy, "policy", seed=3))
    env = gym.make("toro_gym/WalkFlat-v0", record=True, episode_seconds=0.4, policy_dt=POLICY_DT)
    env.reset(seed=3)
    action = np.clip(BIAS, -1.0, 1.0)
    steps, done = 0, False
    while not done:
        _, _, terminated, truncated, info = env.step(action)
        assert info["action_clipped"] == 0
        steps += 1
        done = terminated or truncated
    want = env.unwrapped.rollout_metrics()
    assert got["steps"] == steps == round(0.4 / POLICY_DT)  # the training run's policy_dt was used
    for key in ("distance_m", "dcm_err_mean_mm", "com_err_mean_mm", "tau_max_jump_Nm", "fell"):
        assert got[key] == want[key], key
    assert info["t_ss"] == pytest.approx(env.unwrapped.base_config.gait.t_ss * (1 + 0.3 * 0.5), abs=1e-3)
    base = compare.run_episode(task(bias_policy, "baseline", seed=3))
    assert base["dcm_err_mean_mm"] != got["dcm_err_mean_mm"]


def test_energy_is_the_sum_of_joint_power_magnitudes():
    """energy_J from the env's energy reward = sum over ticks of sum_j |tau_j qdot_j| dt, computed here
    from the controller's torques and MuJoCo's joint velocities after every tick (1-ms env steps)."""
    got = compare.run_episode(task(None, "baseline", seconds=0.15, env_kwargs={"policy_dt": 0.001}))
    env = gym.make("toro_gym/WalkFlat-v0", episode_seconds=0.15, policy_dt=0.001)
    env.reset(seed=0)
    loop = env.unwrapped.loop
    dof = loop.bridge.joints.mj_dof[loop.torque_idx]
    energy, done = 0.0, False
    while not done:
        _, _, terminated, truncated, _ = env.step(np.zeros(len(ACTION_NAMES), np.float32))
        tau = loop.wbc.out.tau[loop.torque_idx]
        energy += float(np.abs(tau * loop.data.qvel[dof]).sum()) * 0.001
        done = terminated or truncated
    assert energy > 0.1  # the robot moves: not a trivial 0 == 0
    assert got["energy_J"] == pytest.approx(energy, rel=1e-9)


def test_a_zero_output_policy_reproduces_the_baseline_with_any_worker_count(zero_policy):
    two = compare.compare(zero_policy, episodes=2, seeds_from=5, terrains=("flat",), seconds=0.3, workers=2)
    one = compare.compare(zero_policy, episodes=2, seeds_from=5, terrains=("flat",), seconds=0.3, workers=1)
    assert two == one  # deterministic for a seed list, whatever the process layout
    base, pol = two["flat"]["baseline"], two["flat"]["policy"]
    assert base["seeds"] == pol["seeds"] == [5, 6]
    for b, p in zip(base["per_episode"], pol["per_episode"]):
        assert {k: v for k, v in b.items() if k != "return"} == {k: v for k, v in p.items() if k != "return"}


# ---------------------------------------------------------------------------- CLI
def test_cli_writes_the_documented_keys_and_the_report(zero_policy, tmp_path):
    out, rep = tmp_path / "cmp.json", tmp_path / "report"
    rc = compare.main(["--policy", str(zero_policy), "--episodes", "1", "--terrains", "flat",
                       "--seconds", "0.3", "--json", str(out), "--report", str(rep)])
    assert rc == 0
    result = json.loads(out.read_text())
    assert list(result) == ["flat"] and list(result["flat"]) == ["baseline", "policy", "paired"]
    assert list(result["flat"]["paired"]) == ["baseline_vs_policy"]
    assert result["flat"]["paired"]["baseline_vs_policy"]["mcnemar_p"] == 1.0
    for kind in ("baseline", "policy"):
        r = result["flat"][kind]
        for key in PER_KIND_KEYS:
            assert key in r, key
        assert r["episodes"] == 1 and len(r["dcm_err_mean_mm"]) == 2 and len(r["com_err_mean_mm"]) == 2
        assert r["distance_matched"]["fall_rate"] == r["fall_rate"]  # the same episodes: the same falls
        lo, hi = r["fall_rate_ci95"]
        assert 0.0 <= lo <= r["fall_rate"] <= hi <= 1.0
        assert all(math.isfinite(r[k]) for k in ("distance_m_mean", "tau_max_jump_Nm_mean", "energy_J_mean"))
    meta = json.loads((tmp_path / "cmp.json.config.json").read_text())
    assert meta["seeds"] == [0] and meta["env_kwargs"] == {"policy_dt": POLICY_DT}
    for name in ("report.md", "fall_rate.png", "distance.png"):
        assert (rep / name).stat().st_size > 0, name
    (video,) = [p for p in rep.iterdir() if p.stem == "mixed_policy"]
    import imageio.v2 as imageio

    frames = imageio.mimread(video)
    assert len(frames) >= 5 and frames[0].shape[:2] == (compare.VIDEO_SIZE[1], compare.VIDEO_SIZE[0])
    text = (rep / "report.md").read_text()
    assert "| flat | baseline |" in text and video.name in text


def test_cli_refuses_a_policy_without_statistics(zero_policy, tmp_path):
    lone = tmp_path / "lone.zip"
    lone.write_bytes(zero_policy.read_bytes())
    with pytest.raises(SystemExit, match="VecNormalize"):
        compare.main(["--policy", str(lone), "--episodes", "1", "--json", str(tmp_path / "x.json")])


def test_ablation_overrides_switch_residual_groups_off(bias_policy, tmp_path):
    """--env-kwargs replaces the training run's residual ranges: with every range 0 the biased policy
    acts exactly like the baseline; --kinds runs one controller only."""
    off = compare.compare(bias_policy, episodes=1, seeds_from=3, terrains=("flat",), seconds=0.3, workers=1,
                          env_overrides={"timing_range": 0.0, "weight_decades": 0.0, "step_range_x": 0.0,
                                         "step_range_y": 0.0})
    base, pol = off["flat"]["baseline"]["per_episode"][0], off["flat"]["policy"]["per_episode"][0]
    assert {k: v for k, v in base.items() if k != "return"} == {k: v for k, v in pol.items() if k != "return"}
    on = compare.compare(bias_policy, episodes=1, seeds_from=3, terrains=("flat",), seconds=0.3, workers=1)
    assert on["flat"]["policy"]["per_episode"][0]["dcm_err_mean_mm"] != pol["dcm_err_mean_mm"]
    out = tmp_path / "abl.json"
    assert compare.main(["--policy", str(bias_policy), "--episodes", "1", "--terrains", "flat",
                         "--seconds", "0.3", "--workers", "1", "--kinds", "policy",
                         "--env-kwargs", '{"timing_range": 0}', "--json", str(out)]) == 0
    assert list(json.loads(out.read_text())["flat"]) == ["policy", "paired"]
    meta = json.loads((tmp_path / "abl.json.config.json").read_text())
    assert meta["env_kwargs"]["timing_range"] == 0 and meta["env_overrides"] == {"timing_range": 0}
    with pytest.raises(SystemExit, match="needs --policy"):
        compare.main(["--episodes", "1", "--kinds", "policy", "--json", str(out)])


# ---------------------------------------------------------------------------- paired statistics, rules
def _eps(fell: list[bool]) -> list[dict]:
    return [{"seed": i, "fell": f} for i, f in enumerate(fell)]


def test_paired_counts_and_mcnemar_against_a_hand_computed_case():
    """12 seeds: both fell on 2, only A on 8, only B on 1, neither on 1. McNemar's exact p is twice the
    binomial tail P(X <= 1 | n = 9, 1/2) = 2 (1 + 9) / 512; the paired difference (1 - 8) / 12 with
    the Wald standard error sqrt((b + c) / n - d^2) / sqrt(n)."""
    a = _eps([True] * 2 + [True] * 8 + [False] + [False])
    b = _eps([True] * 2 + [False] * 8 + [True] + [False])
    r = compare.paired(a, b)
    assert (r["both_fell"], r["only_a_fell"], r["only_b_fell"], r["neither_fell"]) == (2, 8, 1, 1)
    assert r["mcnemar_p"] == pytest.approx(2 * 10 / 512, rel=1e-12)
    d = -7 / 12
    se = math.sqrt(9 / 12 - d * d) / math.sqrt(12)
    assert r["fall_rate_diff"] == pytest.approx(d)
    np.testing.assert_allclose(r["fall_rate_diff_ci95"], [d - compare.Z95 * se, d + compare.Z95 * se])
    from scipy.stats import binomtest

    for bb, cc in ((0, 0), (0, 5), (3, 3), (2, 17), (40, 25)):
        expected = 1.0 if bb + cc == 0 else binomtest(min(bb, cc), bb + cc, 0.5).pvalue
        assert compare.mcnemar_p(bb, cc) == pytest.approx(expected, rel=1e-9)
    with pytest.raises(ValueError, match="same seeds"):
        compare.paired(a, b[1:])


def test_rules_kind_is_the_env_with_both_rules_at_gain_one():
    """The ``rules`` kind runs ``RULES_ENV_KWARGS`` with 1 on ``arm`` and ``step_gain``: the same
    episode as that env run by hand; the JSON pairs it with the baseline."""
    kw = dict(episode_seconds=2.5)
    out = compare.compare(None, episodes=1, seeds_from=4, terrains=("mixed",), seconds=2.5, workers=1,
                          kinds=("baseline", "rules"))
    env = gym.make("toro_gym/WalkMixed-v0", record=True, **compare.RULES_ENV_KWARGS, **kw)
    names = env.unwrapped.action_names
    a = np.zeros(len(names), np.float32)
    a[names.index("arm")] = a[names.index("step_gain")] = 1.0
    env.reset(seed=4)
    done = False
    while not done:
        *_, term, trunc, _ = env.step(a)
        done = term or trunc
    m = env.unwrapped.rollout_metrics()
    got = out["mixed"]["rules"]["per_episode"][0]
    assert got["dcm_err_mean_mm"] == m["dcm_err_mean_mm"] and got["distance_m"] == m["distance_m"]
    assert got["dcm_err_mean_mm"] != out["mixed"]["baseline"]["per_episode"][0]["dcm_err_mean_mm"]
    assert list(out["mixed"]["paired"]) == ["baseline_vs_rules"]


def test_env_overrides_reach_every_kind():
    """``--env-kwargs`` (here the ground truth for the base) replaces the env arguments of the rules
    kind too, not only the policy run's: its episode is then the ideal-estimator one."""
    kw = dict(seconds=0.3, workers=1, terrains=("flat",), episodes=1, seeds_from=2, kinds=("rules",))
    est = compare.compare(None, **kw)["flat"]["rules"]["per_episode"][0]
    ideal = compare.compare(None, env_overrides={"base_estimator": "ideal"}, **kw)
    ideal = ideal["flat"]["rules"]["per_episode"][0]
    assert est["dcm_err_mean_mm"] != ideal["dcm_err_mean_mm"]
    assert compare.kind_env_kwargs("rules", {"timing_range": 0.1}, {"base_estimator": "ideal"}) == {
        **compare.RULES_ENV_KWARGS, "base_estimator": "ideal"}


def test_merge_of_a_split_evaluation_is_the_single_run(tmp_path):
    """Runs of other seeds and other kinds merge into the comparison one run over the union gives (and,
    taking some kinds, into that of those kinds alone); a seed missing for one kind, or two runs
    disagreeing on a seed, is an error naming it; the CLI checks that the runs share their setting."""
    kw = dict(terrains=("flat",), seconds=0.3, workers=1)
    whole = compare.compare(None, episodes=2, seeds_from=5, kinds=("baseline", "rules"), **kw)
    a = compare.compare(None, episodes=1, seeds_from=5, kinds=("baseline", "rules"), **kw)
    b = compare.compare(None, episodes=1, seeds_from=6, kinds=("baseline",), **kw)
    c = compare.compare(None, episodes=1, seeds_from=6, kinds=("rules",), **kw)
    assert compare.merge([c, a, b]) == whole
    rules_only = compare.compare(None, episodes=2, seeds_from=5, kinds=("rules",), **kw)
    assert compare.merge([a, b, c], kinds=("rules",)) == rules_only
    with pytest.raises(ValueError, match=r"flat / rules lacks seeds \[6\]"):
        compare.merge([a, b])
    bad = json.loads(json.dumps(b))
    bad["flat"]["baseline"]["per_episode"][0]["fell"] = True
    with pytest.raises(ValueError, match="seed 6: two runs disagree"):
        compare.merge([b, bad, c, a])
    paths = []
    for name, args in (("a", ["--seeds-from", "5", "--kinds", "baseline", "rules"]),
                       ("b", ["--seeds-from", "6", "--kinds", "baseline", "rules"])):
        paths.append(tmp_path / f"{name}.json")
        assert compare.main(["--episodes", "1", "--terrains", "flat", "--seconds", "0.3", "--workers", "1",
                             "--json", str(paths[-1]), *args]) == 0
    out = tmp_path / "merged.json"
    assert compare.main(["--merge", *map(str, paths), "--json", str(out)]) == 0
    assert json.loads(out.read_text()) == json.loads(json.dumps(whole))
    assert json.loads(Path(f"{out}.config.json").read_text())["seeds"] == {"flat": [5, 6]}
    assert compare.main(["--merge", *map(str, paths), "--kinds", "rules", "--json", str(out)]) == 0
    assert json.loads(out.read_text()) == json.loads(json.dumps(rules_only))
    assert json.loads(Path(f"{out}.config.json").read_text())["kinds"] == ["rules"]
    other = tmp_path / "c.json"
    assert compare.main(["--episodes", "1", "--terrains", "flat", "--seconds", "0.2", "--workers", "1",
                         "--seeds-from", "7", "--kinds", "baseline", "--json", str(other)]) == 0
    with pytest.raises(SystemExit, match="differ in 'seconds'"):
        compare.main(["--merge", str(paths[0]), str(other), "--json", str(out)])


def test_set_holds_components_of_the_constant_kinds(zero_policy, tmp_path):
    """``--set``: a component held at the kind's own value changes nothing, state for state; another
    value changes the episode; the config records it and a merge with a run without it is refused;
    an unknown name lists the valid ones, the kind ``policy`` refuses it, a value outside [-1, 1] is an
    argparse error."""
    kw = dict(episodes=1, seeds_from=2, terrains=("flat",), seconds=0.4, workers=1, kinds=("rules",))
    plain = compare.compare(None, **kw)["flat"]["rules"]["per_episode"]
    assert compare.compare(None, action_overrides={"arm": 1.0}, **kw)["flat"]["rules"]["per_episode"] == plain
    held = compare.compare(None, action_overrides={"w_com": 1.0}, **kw)["flat"]["rules"]["per_episode"]
    assert held[0]["dcm_err_mean_mm"] != plain[0]["dcm_err_mean_mm"]
    args = ["--episodes", "1", "--terrains", "flat", "--seconds", "0.4", "--workers", "1",
            "--seeds-from", "2"]
    a, b, out = tmp_path / "a.json", tmp_path / "b.json", tmp_path / "m.json"
    assert compare.main([*args, "--kinds", "rules", "--set", "w_com=1", "--json", str(a)]) == 0
    assert json.loads(Path(f"{a}.config.json").read_text())["action_overrides"] == {"w_com": 1.0}
    assert json.loads(a.read_text())["flat"]["rules"]["per_episode"] == held
    assert compare.main([*args, "--kinds", "rules", "--json", str(b)]) == 0
    with pytest.raises(SystemExit, match="differ in 'action_overrides'"):
        compare.main(["--merge", str(a), str(b), "--json", str(out)])
    with pytest.raises(SystemExit, match=r"no action component 'w_cmo'; valid: \['t_ss'"):
        compare.main([*args, "--kinds", "rules", "--set", "w_cmo=1", "--json", str(out)])
    with pytest.raises(SystemExit, match="only for the constant kinds"):
        compare.main([*args, "--kinds", "rules", "policy", "--policy", str(zero_policy), "--set", "arm=1",
                      "--json", str(out)])
    with pytest.raises(SystemExit) as err:
        compare.main([*args, "--kinds", "rules", "--set", "arm=2", "--json", str(out)])
    assert err.value.code == 2


def test_merge_takes_a_copied_model_as_the_same_and_refuses_another(zero_policy, bias_policy, tmp_path):
    """Runs of the kind ``policy`` merge when their models are the same bytes (a copy at another path,
    as the shipped one in assets/policies is); another model is refused, unless only the other kinds
    are taken."""
    import shutil

    copy = tmp_path / "copy" / "model.zip"
    shutil.copytree(zero_policy.parent, copy.parent)
    args = ["--episodes", "1", "--terrains", "flat", "--seconds", "0.3", "--workers", "1",
            "--kinds", "rules", "policy"]
    runs = {}
    for name, policy, first in (("zero", zero_policy, "5"), ("copy", copy, "6"), ("bias", bias_policy, "6")):
        runs[name] = tmp_path / f"{name}.json"
        assert compare.main([*args, "--policy", str(policy), "--seeds-from", first,
                             "--json", str(runs[name])]) == 0
    out = tmp_path / "m.json"
    assert compare.main(["--merge", str(runs["zero"]), str(runs["copy"]), "--json", str(out)]) == 0
    assert json.loads(out.read_text())["flat"]["policy"]["seeds"] == [5, 6]
    with pytest.raises(SystemExit, match="differ in 'policy'"):
        compare.main(["--merge", str(runs["zero"]), str(runs["bias"]), "--json", str(out)])
    assert compare.main(["--merge", str(runs["zero"]), str(runs["bias"]), "--kinds", "rules",
                         "--json", str(out)]) == 0
    assert list(json.loads(out.read_text())["flat"]) == ["rules", "paired"]
