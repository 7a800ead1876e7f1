"""The evaluation CLIs: documented JSON keys, clear errors for bad arguments."""

from __future__ import annotations

import json

import numpy as np
import pytest

from eval import rollout
from toro_gym.scenarios import GAITS, default_config

ROLLOUT_KEYS = {
    "terrain", "seed", "sim_seconds", "fell", "fall_time_s", "distance_m", "mean_speed_mps", "steps_taken",
    "dcm_err_mean_mm", "dcm_err_max_mm", "com_err_mean_mm", "com_err_max_mm", "touchdown_err_max_cm",
    "tau_max_jump_Nm", "stance_foot_angvel_rms", "stance_foot_vel_rms", "waist_tilt_max_deg", "qp_nonoptimal",
    "torque_clipped_ticks", "controller_us_median", "controller_us_p99", "rtf", "foot_err_max_cm",
    "torque_peak_frac", "energy_J", "energy_J_per_m", "base_estimator", "est_rp_rms_deg", "est_yaw_drift_deg",
    "est_vel_rms_mps", "est_drift_pct",
}


def test_rollout_writes_the_documented_keys(tmp_path):
    out = tmp_path / "r.json"
    assert rollout.main(["--terrain", "flat", "--stand", "--seconds", "0.3", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert ROLLOUT_KEYS <= set(data)
    assert data["terrain"] == "flat" and not data["fell"]
    assert len(data["dcm_err_mean_mm"]) == 2


def test_rollout_config_follows_the_terrain_experiment_and_overrides():
    args = rollout.build_parser().parse_args(["--terrain", "mattress", "--seconds", "30", "--t-ss", "1.0"])
    cfg = rollout.config_from_args(args)
    assert cfg.gait.t_ss == 1.0
    assert cfg.gait.step_length == GAITS["mattress"]["step_length"]
    assert cfg.gait.step_height == GAITS["mattress"]["step_height"]
    assert cfg.early_touchdown
    args = rollout.build_parser().parse_args(
        ["--no-mpc", "--no-stabilization", "--no-early-touchdown", "--push", "1,150,0,0.1"]
    )
    cfg = rollout.config_from_args(args)
    assert cfg.mpc is None and not cfg.wbc.stabilization and cfg.pushes[0].force == (150.0, 0.0)
    assert not cfg.early_touchdown


def test_rollout_bad_values_exit_with_the_field_named(capsys):
    with pytest.raises(SystemExit, match=r"GaitConfig.t_ss"):
        rollout.main(["--t-ss", "-1", "--seconds", "1"])
    with pytest.raises(SystemExit, match=r"t,Fx,Fy,duration"):
        rollout.main(["--push", "1,2", "--seconds", "1"])
    with pytest.raises(SystemExit):
        rollout.main(["--terrain", "moon"])
    assert "invalid choice" in capsys.readouterr().err


def test_default_config_validates_terrain_and_seconds():
    with pytest.raises(ValueError, match="default_config.terrain"):
        default_config("moon", 10.0)
    with pytest.raises(ValueError, match="default_config.seconds"):
        default_config("flat", -1.0)


def test_retime_cost_cuts_the_swing_and_reports_its_cost(capsys, tmp_path):
    from studies import retime_cost

    plain = retime_cost.retime_case("flat", 0.3, 0.0)
    cut = retime_cost.retime_case("flat", 0.3, -1.0)
    assert set(cut) == {"at", "t_ss_action", "cut_s", "touchdown_s", "foot_acc_max", "tilt_max_deg",
                        "dcm_err_max_cm", "vrp_dev_max_cm",
                        "fell"}
    td0, td = plain["touchdown_s"]
    assert td == td0
    lo = td0 - 0.7  # flat: 0.7 s single support; -1 asks for half of it, 0.35 s, no sooner than 0.15 s on
    assert cut["touchdown_s"][1] == pytest.approx(max(lo + 0.35, lo + 0.3 * 0.7 + 0.02 + 0.15), abs=0.021)
    assert cut["foot_acc_max"] > 4 * plain["foot_acc_max"]  # the rest of the path, run fast
    short = retime_cost.retime_case("flat", 0.3, 0.0, cut_s=0.25)  # the short way down instead
    assert short["touchdown_s"][1] == pytest.approx(lo + 0.3 * 0.7 + 0.25, abs=0.021)
    assert short["foot_acc_max"] < cut["foot_acc_max"]
    png = tmp_path / "f.png"
    retime_cost.retime_case("flat", 0.6, -1.0, frame=png)  # the change and the largest tilt, side by side
    import imageio.v3 as iio

    assert iio.imread(png).shape == (400, 800, 3)
    assert retime_cost.main(["--terrains", "ice"]) == 2
    assert "valid" in capsys.readouterr().err


def test_fall_trace_onset_is_the_last_rise_through_10_deg():
    from studies.fall_trace import onset_summary

    n = 6
    tr = {"t": [0.1 * i for i in range(n)], "torso_tilt_deg": [2.0, 12.0, 8.0, 11.0, 25.0, 46.0],
          "dcm_err_cm": [[0.0, 0.0], [1.0, 0.0], [0.0, 0.0], [3.0, 4.0], [6.0, 8.0], [0.0, 9.0]],
          "fz_N": [[700.0, 10.0]] * n, "sole_tilt_deg": [[float(i), 0.0] for i in range(n)]}
    out = onset_summary(tr, [{"t": 0.05}, {"t": 0.25}])
    assert out["tilt_onset_s"] == pytest.approx(0.3)
    assert out["dcm_err_at_onset_cm"] == 5.0 and out["stance_tilt_at_onset_deg"] == 3.0
    assert out["since_push_at_onset_s"] == pytest.approx(0.05)
    assert out["dcm_err_at_30deg_cm"] == 9.0  # the first sample past 30 deg
    # an earlier lean past 30 deg that recovered is not the fall's; the stance is the loaded foot
    tr["torso_tilt_deg"][1] = 35.0
    tr["fz_N"] = [[10.0, 700.0]] * n
    tr["sole_tilt_deg"] = [[0.0, float(i)] for i in range(n)]
    out = onset_summary(tr, [])
    assert out["dcm_err_at_30deg_cm"] == 9.0 and out["stance_tilt_at_onset_deg"] == 3.0
    assert out["since_push_at_onset_s"] is None
    tr["torso_tilt_deg"][-1] = 5.0
    assert onset_summary(tr, []) == {"tilt_onset_s": None}  # upright at the end: no onset


def test_fall_trace_stance_tilt_is_the_loaded_soles_before_the_onset():
    from studies.fall_trace import stance_tilt_summary, summarize

    tr = {"t": [0.0, 0.1, 0.2, 0.3], "fz_N": [[700.0, 0.0], [0.0, 700.0], [700.0, 0.0], [700.0, 0.0]],
          "sole_tilt_deg": [[2.0, 30.0], [40.0, 8.0], [6.0, 0.0], [50.0, 0.0]]}
    assert stance_tilt_summary(tr, 0.3) == {"stance_tilt_max_deg": 8.0, "stance_tilt_over_5deg_frac": 0.667}
    assert stance_tilt_summary(tr, None)["stance_tilt_max_deg"] == 50.0
    eps = [{"fell": False, "stance_tilt_max_deg": 20.0, "stance_tilt_over_5deg_frac": 0.1},
           {"fell": False, "stance_tilt_max_deg": 10.0, "stance_tilt_over_5deg_frac": 0.3},
           {"fell": True, "tilt_onset_s": 1.0, "stance_tilt_max_deg": 4.0, "stance_tilt_over_5deg_frac": 0.0}]
    out = summarize(eps)
    assert out["walked"] == {"episodes": 2, "stance_tilt_max_deg_median": 15.0,
                             "stance_tilt_over_5deg_frac_median": 0.2}
    assert out["stance_tilt_max_deg_median"] == 4.0 and out["falls"] == 1


def test_fall_trace_cop_is_where_the_force_meets_the_tilted_sole():
    """A force through a known point of a tilted sole: its wrench at the sole centre (world) gives the
    point back, in the sole frame."""
    from scipy.spatial.transform import Rotation

    from studies.fall_trace import sole_cop_cm

    R = Rotation.from_euler("xyz", [20.0, -10.0, 35.0], degrees=True).as_matrix()
    r_sole = np.array([0.07, -0.04, 0.0])
    F = np.array([30.0, -20.0, 700.0])
    r = R @ r_sole
    wrench = np.concatenate([F, np.cross(r, F)])
    np.testing.assert_allclose(sole_cop_cm(wrench, R), 100.0 * r_sole[:2], atol=0.01)


def test_fall_trace_records_every_env_step(capsys, tmp_path):
    from studies import fall_trace

    ep = fall_trace.trace_episode({"seed": 0, "t_from": 0.5, "seconds": 1.0})
    tr = ep["trace"]
    assert tr["t"][0] >= 0.5 and tr["t"][-1] == pytest.approx(1.0)
    assert {len(v) for v in tr.values()} == {len(tr["t"])}
    assert all(len(c) == 2 for c in tr["cop_cm"]) and not ep["fell"]
    assert fall_trace.main(["--seeds", "0", "--seconds", "-1"]) == 2
    assert "--seconds > 0 s" in capsys.readouterr().err
    png = tmp_path / "trace.png"
    assert fall_trace.main(["--seeds", "0", "--seconds", "0.2", "--from", "1", "--png", str(png)]) == 2
    assert "before --from" in capsys.readouterr().err and not png.exists()


def test_scenario_sets_terrain_gait_and_seconds_and_flags_override_it():
    from toro_gym.scenarios import plan_seconds

    args = rollout.build_parser().parse_args(["--scenario", "edge_flat"])
    cfg = rollout.config_from_args(args)
    assert args.terrain == "flat" and cfg.gait.edge_contacts and cfg.gait.step_length == 0.55
    assert cfg.gait.com_height == cfg.wbc.com_height == 0.88 and cfg.gait.n_steps == 20
    assert args.seconds == pytest.approx(plan_seconds(cfg.gait)) == pytest.approx(1.0 + 20 * 1.5 - 0.4 + 1.0)
    argv = ["--scenario", "edge_grass", "--step-length", "0.2", "--seconds", "5"]
    args = rollout.build_parser().parse_args(argv)
    cfg = rollout.config_from_args(args)
    assert args.terrain == "grass" and cfg.gait.step_length == 0.2 and cfg.gait.edge_contacts
    assert args.seconds == 5.0
    with pytest.raises(SystemExit):
        rollout.main(["--scenario", "moonwalk"])


def test_speed_table_rows_run_the_command_they_print():
    """Each ladder run's command, parsed by eval.rollout, is the configuration the row ran; the ladder
    climbs to the legs' reach; a mattress run has the steps to cross the mattress."""
    from eval import speed_table
    from toro_gym.constants import FOOT_LENGTH
    from toro_gym.planning.footsteps import GaitConfig
    from toro_gym.sim import step_reach

    for terrain, edge in (("flat", True), ("mattress", False)):
        runs = speed_table.family_commands(terrain, 0.5, 0.15, 0.9, edge, 3)
        reach = step_reach(GaitConfig(t_ss=0.5, t_ds=0.15, com_height=0.9, edge_contacts=edge))
        assert [r["step_length"] for r in runs] == sorted(r["step_length"] for r in runs)
        assert reach - 0.01 < runs[-1]["step_length"] <= reach
        if edge:  # only the steps that pivot
            assert min(r["step_length"] for r in runs) >= FOOT_LENGTH
        for run in runs:
            argv = run["command"].split()[3:]
            args = rollout.build_parser().parse_args(argv)
            assert rollout.config_from_args(args) == speed_table.run_config(run)
            assert args.seconds == run["seconds"] and args.seed == 3
            if terrain == "mattress":
                assert (run["steps"] - 1) * run["step_length"] >= speed_table.MATTRESS_END


def test_speed_table_family_climbs_to_the_first_fall_then_bisects(monkeypatch):
    """With a stand-in rollout that falls above 0.37 m (and on the ideal estimator above 0.40 m), a
    family's rows are its ladder up to the first fall and two bisections between the longest walk and
    the shortest fall, each fall run again on the ideal estimator."""
    from eval import speed_table

    calls = []

    def fake(run, base_estimator="iekf"):
        calls.append((run["step_length"], base_estimator))
        limit = 0.37 if base_estimator == "iekf" else 0.40
        return {**run, "fell": run["step_length"] > limit}

    monkeypatch.setattr(speed_table, "run_gait", fake)
    runs = speed_table.family_commands("flat", 0.7, 0.3, 0.96, True, 0)  # reach 0.417: 0.29, 0.35, 0.41
    rows = speed_table.run_family(runs)
    lengths = [r["step_length"] for r in rows]
    ladder = [r["step_length"] for r in runs]
    first_fall = next(x for x in ladder if x > 0.37)
    assert lengths == sorted(lengths) and set(ladder[: ladder.index(first_fall) + 1]) <= set(lengths)
    walked = max(x for x in lengths if x <= 0.37)
    fell = min(x for x in lengths if x > 0.37)
    assert fell - walked <= 0.03 and len(lengths) == ladder.index(first_fall) + 1 + speed_table.BISECT
    for r in rows:
        assert ("ideal_fell" in r) == r["fell"]
        if r["fell"]:
            assert r["ideal_fell"] == (r["step_length"] > 0.40)


def test_every_named_experiment_is_a_valid_configuration():
    """Each of scenarios.EXPERIMENTS builds (the reach check included) on its terrain, with its gait."""
    from toro_gym.scenarios import EXPERIMENTS

    for name, (terrain, gait) in EXPERIMENTS.items():
        args = rollout.build_parser().parse_args(["--scenario", name])
        cfg = rollout.config_from_args(args)
        assert args.terrain == terrain and cfg.terrain.name == terrain
        for field, value in gait.items():
            assert getattr(cfg.gait, field) == value, (name, field)
