"""The design comparison refuses bad input before any session trains or any file is written."""

from __future__ import annotations

import pytest

from pipelines import crowd_designs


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
    assert exit_info.value.code == 2 and message in capsys.readouterr().err.splitlines()[-1]


def test_other_settings_may_not_overwrite_the_committed_choice(tmp_path, capsys):
    committed = crowd_designs.COMMITTED_OUT
    before = {p.name: p.read_bytes() for p in committed.iterdir()}
    for argv in (["--seeds", "105", "--episodes", "2"], ["--episodes", "2", "--out", str(committed)]):
        with pytest.raises(SystemExit) as exit_info:
            crowd_designs.main(argv)
        err = capsys.readouterr().err.splitlines()[-1]
        assert exit_info.value.code == 2, argv
        assert "--episodes 2 differs from the committed design run" in err and "give another --out" in err, argv
    assert {p.name: p.read_bytes() for p in committed.iterdir()} == before


@pytest.mark.parametrize("where", ["afile", "afile/sub"])
def test_an_out_that_cannot_be_a_folder_is_refused_before_any_session(where, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(crowd_designs, "run_session", lambda *a: pytest.fail("a session trained despite a bad --out"))
    (tmp_path / "afile").write_text("kept\n")
    with pytest.raises(SystemExit) as exit_info:
        crowd_designs.main(["--out", str(tmp_path / where)])
    err = capsys.readouterr().err.splitlines()[-1]
    assert exit_info.value.code == 2 and "is not a folder" in err and "afile" in err
    assert (tmp_path / "afile").read_text() == "kept\n"


def test_the_nearest_slot_alone_is_corrupted():
    import numpy as np

    from pipelines.crowd_common import corrupt_nearest
    from safenav.env.novelty import NOVEL_CONDITIONS
    from safenav.env.sim import SLOT_WIDTH, obs_dim

    obs = np.random.default_rng(0).normal(size=(64, obs_dim(5))).astype(np.float32)
    out = corrupt_nearest(obs, NOVEL_CONDITIONS["noise"], np.random.default_rng(1))
    assert not np.array_equal(out[:, :SLOT_WIDTH], obs[:, :SLOT_WIDTH])
    np.testing.assert_array_equal(out[:, SLOT_WIDTH:], obs[:, SLOT_WIDTH:])
