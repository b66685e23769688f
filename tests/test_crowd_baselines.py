"""The crowd-baselines command: its refusals before any work, and its files on one case."""

from __future__ import annotations

import csv
import json

import pytest

from pipelines import crowd_baselines


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--cases", "0"], "0 cases: give a number from 1 to 500"),
        (["--cases", "501"], "501 cases: give a number from 1 to 500"),
        (["--cases", "many"], "'many' is not an integer"),
        (["--scenarios", "circle"], "unknown scenario ['circle']; valid choices: circle_crossing, "),
        (["--scenarios", ","], "no scenario given"),
        (["--policies", "orca,sarl"], "unknown robot policy ['sarl']; valid choices: ga3c, goal_seeker, orca"),
        (["--policies", "orca,orca"], "named twice"),
        (["--cases", "1", "--cases", "2"], "--cases"),
    ],
)
def test_bad_arguments_are_refused_naming_the_value(argv, message, capsys, monkeypatch):
    monkeypatch.setattr(crowd_baselines, "run", lambda *a: pytest.fail("work started despite a bad argument"))
    with pytest.raises(SystemExit) as exit_info:
        crowd_baselines.main(argv)
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err


def test_an_out_that_is_a_file_is_refused(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(crowd_baselines, "run", lambda *a: pytest.fail("work started despite a bad argument"))
    target = tmp_path / "file"
    target.write_text("")
    with pytest.raises(SystemExit):
        crowd_baselines.main(["--out", str(target), "--no-mlflow"])
    assert "file" in capsys.readouterr().err


def test_fewer_cases_may_not_overwrite_the_committed_baselines(capsys, monkeypatch):
    monkeypatch.setattr(crowd_baselines, "run", lambda *a: pytest.fail("work started despite a bad argument"))
    committed = {p.name: p.read_bytes() for p in crowd_baselines.COMMITTED_OUT.iterdir()}
    out = str(crowd_baselines.COMMITTED_OUT)
    for argv in (["--cases", "1", "--out", out], ["--policies", "orca", "--out", out]):
        with pytest.raises(SystemExit) as exit_info:
            crowd_baselines.main([*argv, "--no-mlflow"])
        err = capsys.readouterr().err.splitlines()[-1]
        assert exit_info.value.code == 2 and f"other {argv[0]} goes to another folder: give --out" in err, argv
    assert {p.name: p.read_bytes() for p in crowd_baselines.COMMITTED_OUT.iterdir()} == committed


def test_one_case_from_the_command_line(tmp_path, monkeypatch):
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'mlflow.db'}")
    out = tmp_path / "crowd"
    argv = ["--cases", "1", "--out", str(out), "--scenarios", "circle_crossing", "--policies", "goal_seeker,orca"]
    crowd_baselines.main(argv)
    rows = list(csv.DictReader((out / "baselines.csv").open()))
    assert [r["policy"] for r in rows] == ["goal_seeker", "orca"]
    assert {r["episodes"] for r in rows} == {"1.0"}
    text = (out / "baselines.md").read_text()
    assert "## circle_crossing" in text and "| orca |" in text and "job code `" in text
    provenance = json.loads((out / "provenance.json").read_text())
    assert provenance["studies"]["crowd_baselines"]["kinds"] == {"crowd_baselines": crowd_baselines.code_hash()}
    assert provenance["code_hash"] == rows[0]["code_hash"]
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=f"sqlite:///{tmp_path / 'mlflow.db'}")
    runs = client.search_runs([client.get_experiment_by_name("crowd_baselines").experiment_id])
    assert sorted(r.info.run_name for r in runs) == ["circle_crossing/goal_seeker", "circle_crossing/orca"]
    assert all(r.info.status == "FINISHED" and "crowd/success_rate" in r.data.metrics for r in runs)


def test_a_smaller_run_goes_to_the_smoke_folder_by_default(tmp_path, monkeypatch):
    monkeypatch.setattr(crowd_baselines, "SMOKE_OUT", tmp_path / "smoke" / "crowd")
    crowd_baselines.main(["--cases", "1", "--scenarios", "circle_crossing", "--policies", "goal_seeker", "--no-mlflow"])
    assert (tmp_path / "smoke" / "crowd" / "baselines.md").is_file()
