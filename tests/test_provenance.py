"""provenance.json and `reproduce --status`: which folders a study's results make, and when a folder goes stale."""

import json
import shutil
import subprocess
import sys

from pipelines import reproduce
from pipelines.planning.config import ROOT
from pipelines.planning.studies import folders, load_all
from pipelines.reporting import provenance

# Writes a provenance.json for the episode_label study at the smoke budget by the reproduce's own code path
# (planned, not run: the parent run is made up), then prints --status; run inside a copy of the checkout.
WRITE_THEN_STATUS = """
import argparse, sys
from pathlib import Path
from pipelines import reproduce, sweep
from pipelines.planning.studies import load_study
from pipelines.reporting.provenance import Provenance
from pipelines.running.reproduction import Planned, write_provenance
tmp, out = Path(sys.argv[1]), Path(sys.argv[2])
study = load_study("episode_label")
overrides = study.overrides("smoke", 2, 1, [f"paths.cache={tmp}/cache", f"tracking.uri=sqlite:///{tmp}/mlflow.db"])
one = Planned(study, 2, overrides, sweep.plan(overrides, prepare=False), {"parent_run_id": "p0", "results": []}, 1.0)
args = argparse.Namespace(budget="smoke", overrides=[], out=out)
write_provenance(args, {"episode_label": one}, Provenance.of_checkout(), 2.0, "python -m pipelines.reproduce")
sys.exit(reproduce.main(["--status", "--out", str(out)]))
"""


def _line(output: str, folder: str) -> str:
    (line,) = [line for line in output.splitlines() if line.split(": ", 1)[0].endswith(f"/{folder}")]
    return line


def test_each_folder_names_the_studies_whose_results_make_its_files():
    found = folders(load_all())
    assert found["."] == ["table1", "local_minima", "novelty_1d", "table1_chosen"]  # claims_with, compare
    assert found["chosen"] == ["table1_chosen"]
    assert sorted(found["diagnosis"]) == sorted(n for n in reproduce.STUDY_NAMES if n.startswith("diagnosis_"))
    assert set(found) == {".", "battery", "chosen", "diagnosis", "episode_label", "gentle", "noncooperative"}


def test_a_folder_goes_stale_when_the_code_of_a_kind_its_studies_planned_changes(tmp_path):
    copy = tmp_path / "checkout"
    for folder in ("pipelines", "safenav", "conf"):
        shutil.copytree(ROOT / folder, copy / folder, ignore=shutil.ignore_patterns("__pycache__"))
    out = tmp_path / "results"
    done = subprocess.run(
        [sys.executable, "-c", WRITE_THEN_STATUS, str(tmp_path), str(out)], capture_output=True, text=True, cwd=copy
    )
    assert done.returncode == 0, done.stderr[-2000:]
    written = json.loads((out / "episode_label" / "provenance.json").read_text())
    assert set(written["studies"]["episode_label"]["kinds"]) == {"session", "evaluate", "evaluate_untrained"}
    assert _line(done.stdout, "episode_label").endswith(
        f": current (commit unknown, budget smoke, job code {written['code_hash']})"
    )
    assert "results: unknown (no provenance.json), stale" in done.stdout  # the other folders have none
    # detect is no kind of the study's; evaluate is
    for name in ("pipelines/kinds/detect.py", "pipelines/kinds/evaluate.py"):
        with (copy / name).open("a") as f:
            f.write("\n# an edit of the job code\n")
    done = subprocess.run(
        [sys.executable, "-m", "pipelines.reproduce", "--status", "--out", str(out)],
        capture_output=True,
        text=True,
        cwd=copy,
    )
    assert done.returncode == 0, done.stderr[-2000:]  # staleness is no error
    line = _line(done.stdout, "episode_label")
    assert ": stale: the job code of evaluate changed (made at commit unknown, budget smoke" in line, line
    assert done.stdout.splitlines()[-1].startswith("0 current, 7 stale of 7 results folders")


def test_a_folder_without_a_readable_provenance_is_unknown_and_one_missing_a_study_stale(tmp_path):
    code = {"session": "s1", "evaluate": "e1"}
    assert provenance.folder_status(tmp_path, ".", ["a"], code).line("r") == "r: unknown (no provenance.json), stale"
    (tmp_path / "provenance.json").write_text("{not json")
    unreadable = provenance.folder_status(tmp_path, ".", ["a"], code)
    assert unreadable.state == "unknown" and "provenance.json unreadable" in unreadable.reason
    header = {"commit": "c" * 40, "dirty": True, "budget": "paper", "code_hash": "h"}
    provenance.write(tmp_path, header, {"a": {"kinds": {"session": "s1"}}}, {".": ["a"]})
    assert provenance.folder_status(tmp_path, ".", ["a"], code).current
    stale = provenance.folder_status(tmp_path, ".", ["a", "b"], {"session": "s2"})
    assert stale.line("r") == (
        "r: stale: the job code of session changed; its provenance names no study b "
        "(made at commit cccccccccc-dirty, budget paper, job code h)"
    )


def test_a_folder_of_a_command_of_its_own_is_listed_and_judged_by_the_files_it_names(tmp_path):
    files = ["safenav/env/crowd_metrics.py", "pipelines/crowd_baselines.py"]
    header = {"commit": "c" * 40, "dirty": False, "budget": "crowd", "code_hash": "h"}
    entry = {"kinds": {"crowd_baselines": provenance.files_version(files)}, "code_files": files}
    provenance.write(tmp_path, header, {"crowd_baselines": entry}, {"crowd": ["crowd_baselines"]})
    provenance.write(tmp_path, header, {"a": {"kinds": {"session": "s1"}}}, {".": ["a"]})
    assert provenance.own_folders(tmp_path, {".": ["a"]}) == {"crowd": ["crowd_baselines"]}
    found = {s.folder: s for s in provenance.status(tmp_path, {".": ["a"]}, {"session": "s1"})}
    assert list(found) == [".", "crowd"] and found["crowd"].current
    entry["kinds"]["crowd_baselines"] = "0" * 16  # made by other code than the checkout's
    provenance.write(tmp_path, header, {"crowd_baselines": entry}, {"crowd": ["crowd_baselines"]})
    stale = provenance.status(tmp_path, {".": ["a"]}, {"session": "s1"})[1]
    assert stale.changed == ("crowd_baselines",) and not stale.current


def test_status_notes_folders_made_with_other_cpu_kernels_than_this_machines(tmp_path):
    here = {"machine": provenance.machine(), "packages": provenance.packages()}
    code = provenance.current_code()
    other_cpu = {"machine": {**here["machine"], "cpu": "Another CPU"}, "packages": here["packages"]}
    for folder, made in (("same", here), ("other", other_cpu)):
        header = {"commit": "c" * 40, "dirty": False, "budget": "paper", "code_hash": "h", **made}
        provenance.write(tmp_path, header, {folder: {"kinds": {"session": code["session"]}}}, {folder: [folder]})
    lines = provenance.status_lines(tmp_path, {"same": ["same"], "other": ["other"]})
    capability = here["machine"]["torch_cpu_capability"]
    assert lines[-1].startswith(f"note: made with torch's kernels for {capability} on Another CPU, torch ")
    assert lines[-2].startswith("2 current, 0 stale of 2 results folders")
    assert not provenance.status_lines(tmp_path, {"same": ["same"]}, only={"same"})[-1].startswith("note")
    assert provenance.kernels_of({"machine": {}}) == ""  # a provenance without the capability: no note
