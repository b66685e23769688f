"""What a new user meets in the first hour: where results go, Ctrl-C, the default sweep, hints for wrong commands."""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import store_args

from pipelines import reproduce, sweep
from pipelines.planning.config import ROOT
from pipelines.running import progress

BIN = Path(sys.executable).parent
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}


# -- 1: a smoke or quick run never writes the committed results/ -------------------------------------


def test_only_the_paper_budget_writes_the_committed_results():
    committed = ROOT / "results"
    paper_seeds = reproduce.load_study("table1").seeds["paper"]
    assert reproduce.default_out("paper", None, paper_seeds) == committed
    assert reproduce.default_out("paper", paper_seeds, paper_seeds) == committed
    assert reproduce.default_out("smoke", None, paper_seeds) == committed / "smoke"
    assert reproduce.default_out("quick", 3, paper_seeds) == committed / "quick"
    assert reproduce.default_out("paper", 5, paper_seeds) == committed / "paper-5-seeds"
    # ...and git ignores those folders, so that their numbers cannot be committed as the paper's by mistake
    for folder in ("results/smoke/table1.md", "results/quick/claims.md", "results/paper-5-seeds/table1.md"):
        assert subprocess.run(["git", "check-ignore", "-q", folder], cwd=ROOT).returncode == 0, folder
    assert subprocess.run(["git", "check-ignore", "-q", "results/table1.md"], cwd=ROOT).returncode == 1


def test_another_budget_is_refused_the_committed_results_folder(capsys):
    before = {p: p.stat().st_mtime_ns for p in (ROOT / "results").rglob("*") if p.is_file()}
    assert reproduce.main(["--budget", "quick", "--out", str(ROOT / "results")]) == 2
    err = capsys.readouterr().err
    assert "holds the committed paper-budget results" in err and "results/quick/" in err
    assert {p: p.stat().st_mtime_ns for p in (ROOT / "results").rglob("*") if p.is_file()} == before


def test_reproduce_experiments_are_per_study_and_budget():
    study = reproduce.load_study("table1")
    assert study.experiment_for("paper") == "paper"
    assert study.experiment_for("smoke") == "paper_smoke"
    assert "study=paper_quick" in study.overrides("quick", 3, 1, [])
    overrides = study.overrides("quick", 3, 1, [])
    command = progress.shell_command("pipelines.sweep", overrides)
    assert " 'seed=range(0,3)' " in command and shlex.split(command)[3:] == overrides  # pastes into a shell


# -- 2: Ctrl-C --------------------------------------------------------------------------------------


def _parents(tmp: Path) -> list:
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=f"sqlite:///{tmp / 'mlruns' / 'mlflow.db'}")
    experiment = client.get_experiment_by_name("sweep")
    return client.search_runs([experiment.experiment_id], filter_string="tags.kind = 'sweep'")


@pytest.mark.slow  # two sweeps in subprocesses: about a minute on two busy cores
def test_ctrl_c_ends_a_sweep_in_one_line_with_a_killed_parent_run_and_the_rerun_resumes(tmp_path):
    # Three trainings on two workers: when the first has finished, the third is surely still to run.
    args = ["model=aware", "scenario=clean", "seed=0,1,2", "n_jobs=2", *store_args(tmp_path)]
    proc = subprocess.Popen(
        [sys.executable, "-m", "pipelines.sweep", *args],
        cwd=ROOT,
        env=ENV,
        text=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 300
        while not list((tmp_path / "cache" / "session").glob("*/result.json")):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no training finished in time"
            time.sleep(0.1)
        os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in a terminal does: the whole process group
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == sweep.EXIT_INTERRUPTED
    assert len(err.strip().splitlines()) == 1, err  # one line: no traceback, no leaked-semaphore warning
    match = re.fullmatch(
        r"interrupted: (\d+) of 6 jobs finished and are cached in (.+); "
        r"resume with: (python -m pipelines\.sweep .+)",
        err.strip(),
    )
    assert match, err
    finished = int(match.group(1))
    assert 1 <= finished < 6 and match.group(2) == str(tmp_path / "cache")
    (parent,) = _parents(tmp_path)
    assert parent.info.status == "KILLED"
    assert parent.data.tags["mlflow.note.content"].startswith(f"killed: {finished} of 6 jobs finished")
    # The command it names resumes: nothing finished runs again, and the same parent run ends FINISHED.
    activated = {**ENV, "PATH": f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}"}  # `python` is the venv's
    rerun = subprocess.run(
        match.group(3), shell=True, cwd=ROOT, env=activated, text=True, capture_output=True, timeout=300
    )
    assert rerun.returncode == 0, rerun.stderr
    # (a job that ended in the instant between the count and the workers' end is cached too)
    cached = int(re.search(r"(\d+) cached, \d+ to compute", rerun.stdout).group(1))
    assert cached >= finished and f"6 jobs ({6 - cached} computed, {cached} from the cache)" in rerun.stdout
    (again,) = _parents(tmp_path)
    assert again.info.run_id == parent.info.run_id and again.info.status == "FINISHED"


# -- 4: the README's sweep --------------------------------------------------------------------------


def test_every_scenario_without_a_model_runs_both_models(tmp_path):
    both = sweep.plan(["+scenario=all", "seed=0", *store_args(tmp_path)], prepare=False)
    assert sorted(spec.job.model for spec in both.trains) == ["aware", "unaware"]
    assert len(both.evaluations) == 10 and both.settings["experiment"] == "sweep"
    one = sweep.plan(["model=aware", "+scenario=all", "seed=0", *store_args(tmp_path)], prepare=False)
    assert [spec.job.model for spec in one.trains] == ["aware"]
    single = sweep.plan(["scenario=noise", "seed=0", *store_args(tmp_path)], prepare=False)
    assert [spec.job.model for spec in single.trains] == ["aware"]  # one scenario: the model default, aware
    assert not (tmp_path / "cache").exists()


def test_the_sweep_says_what_it_runs_before_it_runs(tmp_path, capsys):
    small = ["scenario=clean", "seed=0", *store_args(tmp_path), "budget.num_cycles=1"]
    assert sweep.main(small) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("sweep: planning")
    assert out[1] == "plan sweep: budget smoke; models aware; scenarios clean; seeds 0; MLflow experiment 'sweep'"
    assert out[2] == (
        "plan sweep: 2 jobs (1 session, 1 evaluate): 0 cached, 2 to compute; time unknown "
        "(no finished job of the same kind and size in the cache yet, and no reference time)"
    )
    # The README's sweep at this size: both models; the estimate comes from the compute times the cache recorded
    # for jobs of the same kind and size (the aware ones), and says that the unaware ones are unknown.
    every = sweep.plan(["+scenario=all", "seed=0", *store_args(tmp_path), "budget.num_cycles=1"], prepare=False)
    described, counted = progress.plan_lines("sweep", every)
    assert "models aware, unaware; scenarios clean, dropped, mask_pos, mask_vel, noise; seeds 0" in described
    assert re.fullmatch(
        r"plan sweep: 12 jobs \(2 session, 10 evaluate\): 2 cached, 10 to compute; "
        r"at least about \d+ (s|min) on \d+ worker\(s\), from the median compute time of past jobs "
        r"of the same kind and size; unknown for 6 job\(s\) with no past or reference time at this size",
        counted,
    ), counted
    # Several studies (make reproduce) get a total: a job that two of them plan counts once, and it says where the
    # estimate is unknown. The noisy evaluation and its training are among the README sweep's jobs.
    noisy = sweep.plan(["scenario=noise", "seed=0", *store_args(tmp_path), "budget.num_cycles=1"], prepare=False)
    (total,) = progress.total_lines({"every": every, "noisy": noisy})
    assert re.fullmatch(
        r"plan total: 12 jobs of 2 studies \(2 planned by more than one study, counted once\): 2 cached, 10 to "
        r"compute; at least about \d+ (s|min) on \d+ worker\(s\), from the median compute time of past jobs of the "
        r"same kind and size; unknown for 6 job\(s\) with no past or reference time at this size \(every 6\)",
        total,
    ), total


def test_an_empty_cache_is_estimated_from_the_reference_times(tmp_path, monkeypatch):
    # What a fresh clone's first plan prints: the reference time of each kind and size (benchmarks/job_times.py),
    # where the cache knows none; the cache's own times where it does; "unknown" where neither knows.
    small = ["+scenario=all", "seed=0", *store_args(tmp_path), "budget.num_cycles=1"]
    plan = sweep.plan(small, prepare=False)
    sessions = {progress.signature("session", spec.key_inputs) for spec in plan.trains}
    evaluations = {progress.signature("evaluate", spec.key_inputs) for spec in plan.evaluations}
    reference = tmp_path / "job_times.json"
    rows = [{"signature": list(sig), "compute_s": 30.0} for sig in sessions] + [
        {"signature": list(sig), "compute_s": 4.0} for sig in evaluations
    ]
    reference.write_text(
        json.dumps({"signatures": rows, "machine": {"cpu_model": "Test CPU"}, "git": {"commit": "0123456789abcdef"}})
    )
    monkeypatch.setattr(progress, "REFERENCE", reference)
    monkeypatch.setattr(progress, "workers", lambda n_jobs, launcher: 2)
    # two sessions on two workers (30 s), then ten evaluations (4 s each: 20 s)
    assert progress.plan_lines("sweep", plan)[1] == (
        "plan sweep: 12 jobs (2 session, 10 evaluate): 0 cached, 12 to compute; about 50 s on 2 worker(s), "
        "from reference times of the same kind and size (job_times.json, one job of each measured on Test CPU at "
        "commit 0123456789)"
    )
    reference.write_text(json.dumps({"signatures": rows[: len(sessions)], "machine": {}, "git": {}}))
    assert progress.plan_lines("sweep", plan)[1] == (
        "plan sweep: 12 jobs (2 session, 10 evaluate): 0 cached, 12 to compute; at least about 30 s on 2 worker(s), "
        "from reference times of the same kind and size (job_times.json, one job of each measured on an unknown "
        "CPU at an unknown commit); unknown for 10 job(s) with no past or reference time at this size"
    )
    assert sweep.main(["scenario=clean", "seed=0", *store_args(tmp_path), "budget.num_cycles=1"]) == 0
    reference.write_text(json.dumps({"signatures": rows}))
    # the aware session and clean evaluation are cached, the other aware evaluations known from the cache; the
    # unaware session and its five evaluations from the reference
    mixed = progress.plan_lines("sweep", plan)[1]
    assert re.fullmatch(
        r"plan sweep: 12 jobs \(2 session, 10 evaluate\): 2 cached, 10 to compute; about \d+ s on 2 worker\(s\), "
        r"from the median compute time of past jobs of the same kind and size \(6 job\(s\) from reference "
        r"times: job_times.json, one job of each measured on an unknown CPU at an unknown commit\)",
        mixed,
    ), mixed
    for broken in (
        "{not json",
        '{"signatures": [{"signature": ["session"], "compute_s": NaN}]}',
        '{"signatures": [], "git": "x"}',
    ):
        reference.write_text(broken)
        assert progress.reference_costs(reference) is None, broken
    assert progress.reference_costs(tmp_path / "missing.json") is None


def test_help_gives_the_defaults_and_quotes_the_range(capsys):
    assert sweep.main(["--help"]) == 0
    out = capsys.readouterr().out
    assert "Defaults: budget=paper" in out and "model=aware" in out and "experiment 'sweep'" in out
    assert "both\nmodels run (model=aware,unaware)" in out or "both models run" in " ".join(out.split())
    assert "'seed=range(20)'" in out and re.search(r"[^']seed=range\(", out) is None


def test_the_readme_and_the_study_files_quote_every_range():
    texts = {"README.md": (ROOT / "README.md").read_text()}
    texts |= {str(p.relative_to(ROOT)): p.read_text() for p in (ROOT / "conf").rglob("*.yaml")}
    for name, text in texts.items():
        unquoted = [m.group(0) for m in re.finditer(r"(?<!')seed=range\([^)]*\)(?!')", text)]
        assert not unquoted, (name, unquoted)


# -- 7: outside the venv; flags instead of overrides --------------------------------------------------


def test_a_python_without_the_dependencies_gets_a_one_line_hint():
    # -S: no site-packages, as with a system Python that lacks the project's dependencies
    proc = subprocess.run(
        [sys.executable, "-S", "-m", "pipelines.sweep", "budget=smoke"],
        cwd=ROOT,
        text=True,
        capture_output=True,
        timeout=60,
    )
    assert proc.returncode != 0
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "omegaconf" in proc.stderr and "make venv" in proc.stderr and ".venv/bin/python" in proc.stderr


@pytest.mark.parametrize(
    "args, hint",
    [
        (["--budget", "quick"], "write budget=quick instead of --budget quick"),
        (["--budget=quick", "seed=0"], "write budget=quick instead of --budget=quick"),
        (["--n-jobs", "2"], "write n_jobs=2 instead of --n-jobs 2"),
    ],
)
def test_flags_given_to_the_sweep_get_the_key_value_form(tmp_path, capsys, args, hint):
    assert sweep.main([*store_args(tmp_path), *args]) == 2
    err = capsys.readouterr().err
    assert hint in err and "LexerNoViableAlt" not in err and err.count("\n") == 1
    assert not (tmp_path / "cache").exists()


# -- 8: make reproduce with a bad budget draws nothing ----------------------------------------------


def test_make_reproduce_with_a_bad_budget_is_refused_before_drawing_anything(tmp_path):
    make = shutil.which("make")
    if make is None:
        pytest.skip("make is not installed")
    # In an empty folder with the project's Makefile: whatever the recipe draws lands in tmp_path.
    venv = BIN.parent
    built = [
        a for stamp in ("installed", "ga3c-installed", "ga3c-converted") for a in ("-o", f"{venv}/.safenav-{stamp}")
    ]
    proc = subprocess.run(
        [make, "-f", str(ROOT / "Makefile"), "reproduce", "BUDGET=fast", f"VENV={venv}", *built],
        cwd=tmp_path,
        env=ENV,
        text=True,
        capture_output=True,
        timeout=120,
    )
    assert proc.returncode != 0
    assert "unknown budget 'fast'; valid: ['paper', 'quick', 'smoke']" in proc.stderr
    assert list(tmp_path.iterdir()) == []  # no docs/episode.png, no results
