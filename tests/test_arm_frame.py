"""studies.arm_frame: a bad time window is refused before anything runs."""

from __future__ import annotations

import pytest

from studies import arm_frame


@pytest.mark.parametrize("window", [["--from", "5", "--to", "4"], ["--from", "-1"], ["--to", "25"]])
def test_bad_window_exits_naming_the_options(window, tmp_path, capsys):
    with pytest.raises(SystemExit) as err:
        arm_frame.main([*window, "--png", str(tmp_path / "f.png")])
    assert err.value.code == 2 and "--from" in capsys.readouterr().err
    assert not (tmp_path / "f.png").exists()
