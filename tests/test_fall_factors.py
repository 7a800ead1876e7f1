"""eval.fall_factors: the variants are valid changes, the overrides and the sign test are right, the
JSON has the documented keys."""

from __future__ import annotations

import json

import pytest
from scipy.stats import binomtest

from eval import fall_factors
from eval.fall_factors import VARIANTS, sign_test_p, with_overrides
from toro_gym.envs.walk import ACTION_NAMES, ChallengeConfig
from toro_gym.scenarios import default_config

VARIANT_KEYS = {
    "doc", "fall_rate", "fall_rate_ci95", "falls", "episodes", "falls_by_patch", "paired", "per_episode",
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
    assert VARIANTS["baseline"] == fall_factors.Variant(VARIANTS["baseline"].doc)
    a = fall_factors.constant_action(VARIANTS["w_cop_x10"], ACTION_NAMES)
    assert a[ACTION_NAMES.index("w_cop")] == 1.0 and abs(a).sum() == 1.0


@pytest.mark.parametrize("b, c", [(0, 5), (3, 3), (1, 9), (7, 2), (0, 1)])
def test_sign_test_is_the_exact_binomial_test(b, c):
    assert sign_test_p(b, c) == pytest.approx(binomtest(b, b + c, 0.5).pvalue, rel=1e-12)
    assert sign_test_p(0, 0) == 1.0


def test_run_writes_the_documented_keys(tmp_path, capsys):
    out, md = tmp_path / "ff.json", tmp_path / "ff.md"
    argv = ["--variants", "t_ss_minus30", "dcm_foothold_k1", "--episodes", "1", "--seconds", "1.2",
            "--workers", "1", "--json", str(out), "--markdown", str(md)]
    assert fall_factors.main(argv) == 0
    data = json.loads(out.read_text())
    assert list(data) == ["baseline", "t_ss_minus30", "dcm_foothold_k1"]
    for r in data.values():
        assert VARIANT_KEYS <= set(r) and r["episodes"] == 1
        assert set(r["paired"]) == {"only_baseline_fell", "only_variant_fell", "both_fell", "p_value"}
        assert r["per_episode"][0]["seed"] == 100 and r["per_episode"][0]["patch"] == "pad"
    assert "| t_ss_minus30 |" in md.read_text()


def test_unknown_variant_exits_with_the_valid_names(capsys):
    assert fall_factors.main(["--variants", "nope", "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert "nope" in err and "no_pushes" in err
