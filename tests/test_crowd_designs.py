"""The design comparison refuses bad input before any session trains or any file is written."""

from __future__ import annotations

import pytest

from pipelines import crowd_designs
from pipelines.planning.config import ROOT


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--seeds", "5"], "tuning seeds are 100 and up (0-99 are held out), got [5]"),
        (["--seeds", "100,100"], "each seed once, got [100, 100]"),
        (["--designs", "pairwise,lstm"], "unknown designs ['lstm']; valid: pairwise, flat, deepset"),
        (["--crowd", "1"], "a crowd has at least 2 pedestrians, got '1'"),
        (["--cycles", "0"], "must be an integer >= 1, got '0'"),
    ],
)
def test_bad_arguments_are_refused_naming_the_value(argv, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        crowd_designs.main([*argv, "--out", str(tmp_path / "out")])
    assert exit_info.value.code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_other_settings_may_not_overwrite_the_committed_choice(tmp_path, capsys):
    committed = ROOT / crowd_designs.COMMITTED_OUT
    before = {p.name: p.read_bytes() for p in committed.iterdir()}
    with pytest.raises(SystemExit) as exit_info:
        crowd_designs.main(["--seeds", "105", "--episodes", "2"])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and "--episodes 2 differs from the committed design run" in err
    assert "give --out" in err
    afile = tmp_path / "afile"
    afile.write_text("kept\n")
    with pytest.raises(SystemExit) as exit_info:
        crowd_designs.main(["--out", str(afile)])
    assert exit_info.value.code == 2 and "is a file, not a folder" in capsys.readouterr().err
    assert afile.read_text() == "kept\n"
    assert {p.name: p.read_bytes() for p in committed.iterdir()} == before
