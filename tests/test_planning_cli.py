"""The reference CLI (``python -m eval.reference``) and the planner benchmark functions."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from eval import bench_planning
from eval import reference as cli

ROOT = Path(__file__).resolve().parents[1]
BASE = ["--step-length", "0.15", "--step-width", "0.2", "--steps", "4", "--t-ss", "0.7", "--t-ds", "0.3"]


def test_cli_writes_the_sampled_reference(tmp_path):
    out = tmp_path / "ref.csv"
    png = tmp_path / "ref.png"
    assert (
        cli.main([*BASE, "--com-height", "0.9", "--dt", "0.002", "--csv", str(out), "--plot", str(png)]) == 0
    )
    header = out.read_text().splitlines()[0].split(",")
    expected = ["t"] + [
        f"{q}_{a}" for q in ("com", "com_vel", "com_acc", "dcm", "vrp", "left", "right") for a in "xyz"
    ]
    assert header == expected + ["left_contact", "right_contact"]
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    duration = 1.0 + 4 * 0.7 + 3 * 0.3 + 1.0
    assert data.shape == (int(round(duration / 0.002)) + 1, len(header))
    np.testing.assert_allclose(np.diff(data[:, 0]), 0.002, atol=1e-9)
    col = {c: i for i, c in enumerate(header)}
    np.testing.assert_allclose(data[0, [col["com_x"], col["com_y"], col["com_z"]]], [0, 0, 0.9], atol=1e-12)
    np.testing.assert_allclose(data[-1, col["com_x"]], 3 * 0.15, atol=1e-9)  # 3 steps forward + closing step
    assert set(np.unique(data[:, col["left_contact"]])) == {0.0, 1.0}
    # the DCM identity survives the CSV round trip
    b = np.sqrt(0.9 / 9.81)
    np.testing.assert_allclose(
        data[:, col["dcm_y"]], data[:, col["com_y"]] + b * data[:, col["com_vel_y"]], atol=1e-8
    )
    assert png.stat().st_size > 10_000
    meta = json.loads(Path(str(out) + ".config.json").read_text())
    assert meta["gait"]["n_steps"] == 4 and meta["dt"] == 0.002


def test_cli_replan_option(tmp_path):
    out = tmp_path / "r.csv"
    cli.main([*BASE, "--com-height", "0.9", "--csv", str(out), "--replan", "2.3,0.9,0.4"])
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    assert data[-1, 0] == pytest.approx(1.0 + 0.7 * 2 + 0.9 * 2 + 0.3 + 0.4 * 2 + 1.0)
    acc = data[:, 7:10]
    assert np.abs(np.diff(acc, axis=0)).max() < 0.02  # no acceleration step at the replan
    # with a foothold offset: the footholds not yet landed at 2.3 s move, the CoM stays C^2
    moved = tmp_path / "m.csv"
    cli.main([*BASE, "--com-height", "0.9", "--csv", str(moved), "--replan", "2.3,0.7,0.3,0.05,-0.02"])
    plain = tmp_path / "p.csv"
    cli.main([*BASE, "--com-height", "0.9", "--csv", str(plain)])
    m, p = (np.loadtxt(f, delimiter=",", skiprows=1) for f in (moved, plain))
    feet = slice(16, 22)  # left_{x,y,z}, right_{x,y,z}
    np.testing.assert_allclose(m[-1, feet] - p[-1, feet], [0.05, -0.02, 0, 0.05, -0.02, 0], atol=1e-9)
    np.testing.assert_array_equal(m[m[:, 0] < 2.3, feet], p[p[:, 0] < 2.3, feet])
    assert np.abs(np.diff(m[:, 7:10], axis=0)).max() < 0.02


@pytest.mark.parametrize(
    "args,flag",
    [
        (["--com-height", "0.9", "--t-ss", "-1"], "--t-ss"),
        (["--com-height", "5"], "--com-height"),
        (["--com-height", "0.9", "--steps", "-2"], "--steps"),
        (["--com-height", "0.9", "--t-ds", "0.05"], "--t-a"),
        (["--com-height", "0.9", "--first-swing", "up"], "--first-swing"),
        (["--com-height", "0.9", "--dt", "0"], "--dt"),
        (["--com-height", "nan"], "--com-height"),
        (["--com-height", "0.9", "--replan", "1,2"], "--replan"),
        (["--com-height", "0.9", "--replan", "1,0.7,0.3,0.1"], "--replan"),
        (["--com-height", "0.9", "--replan", "1.5,0.01,0.3"], "--replan"),
    ],
)
def test_cli_bad_arguments_name_the_field(tmp_path, capsys, args, flag):
    argv = list(BASE)
    for i in range(0, len(args), 2):  # later values override BASE
        if args[i] in argv:
            argv[argv.index(args[i]) + 1] = args[i + 1]
        else:
            argv += args[i : i + 2]
    with pytest.raises(SystemExit) as exc:
        cli.main([*argv, "--csv", str(tmp_path / "x.csv")])
    assert exc.value.code == 2
    assert flag in capsys.readouterr().err


def test_cli_runs_as_a_module(tmp_path):
    out = tmp_path / "m.csv"
    cmd = [
        sys.executable,
        "-m",
        "eval.reference",
        *BASE,
        "--com-height",
        "0.9",
        "--dt",
        "0.01",
        "--csv",
        str(out),
    ]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert out.exists() and "wrote" in res.stdout


def test_benchmark_functions_return_their_keys():
    fig = bench_planning.planning_figures(n_plan=2, n_sample=20, n_replan=2)
    assert set(fig) == {"plan_20_steps_us", "sample_us", "replan_us", "replan_offset_us", "replan_retime_us",
                        "sample_retimed_swing_us", "capture_foothold_us"}
    assert all(v > 0 for v in fig.values())
    cont = bench_planning.replan_continuity(n=6)
    assert cont["jump_com_acc"] < 1e-9 and cont["jump_com_vel"] < 1e-9 and cont["jump_foot_pos"] < 1e-9
    cont = bench_planning.replan_continuity(n=6, d_step=0.05)
    assert max(cont[f"jump_{k}"] for k in ("com_acc", "dcm", "foot_pos", "foot_vel", "foot_acc")) < 1e-9
