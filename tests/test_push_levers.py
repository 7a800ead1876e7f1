"""studies.push_levers: a component set to the value the kind already holds changes no cell; bad input
names the field and its valid values.

Ground truth: the rules' constant action holds 1 on ``step_gain``, so overriding it with 1 is the same
episode, trial for trial.
"""

from __future__ import annotations

import re

import pytest

from studies import push_levers


def test_setting_a_component_to_the_kinds_own_value_changes_no_cell(monkeypatch):
    monkeypatch.setattr(push_levers, "CELLS", (("flat", "ss_mid", 90.0),))
    out = push_levers.run({"step_gain": 1.0}, "rules", workers=1, iters=1)
    (cell,) = out["cells"]
    assert cell["set_Ns"] == cell["kind_Ns"]
    assert (out["up"], out["down"], out["same"]) == (0, 0, 1)


@pytest.mark.parametrize("argv, message", [
    (["--set", "t_ss=2"], "VALUE in \\[-1, 1\\]"),
    (["--set", "t_ss"], "expected NAME=VALUE"),
    (["--set", "t_ss=-1", "--kind", "policy"], "valid: \\['baseline', 'rules'\\]"),
])
def test_bad_input_names_the_field_and_its_range(argv, message, capsys):
    with pytest.raises(SystemExit):
        push_levers.main(argv)
    assert re.search(message, capsys.readouterr().err)


def test_an_unknown_component_lists_the_valid_names(monkeypatch, capsys):
    monkeypatch.setattr(push_levers, "CELLS", (("flat", "ss_mid", 90.0),))
    with pytest.raises(SystemExit):
        push_levers.main(["--set", "t_sss=-1", "--workers", "1"])
    assert "no action component 't_sss'; valid: ['t_ss'" in capsys.readouterr().err
