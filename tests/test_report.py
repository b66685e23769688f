"""The study pages (pipelines.reporting.report): what a page holds, read from a folder's own files, self-contained;
the run names; the MLflow side (a parent run carrying its study, the experiment's description and saved views).

The pages in a real browser: tests/test_browser.py.
"""

import json
import re
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from pipelines import report as report_command
from pipelines.kinds import run_name, tags
from pipelines.planning.config import ROOT
from pipelines.reporting import report
from pipelines.reporting.claims import table1, write_table1
from pipelines.running import tracking
from pipelines.running.tracking import Tracker, run_name_of

SCENARIOS = ("clean", "noise", "dropped", "mask_vel", "mask_pos")
CLAIMS = """Claims of the paper at budget `smoke` (seeds per study: table1 3).

| claim | paper | ours (mean ± 95 % CI) | seeds | passes when | verdict |
|---|---|---|---|---|---|
| Added noise raises uncertainty over training | 0.82 vs 0.363 | 0.04 vs 0.05 | 3 | CI above | FAIL |
| Easy case: both schedules end near zero collisions | near zero | 0.01, 0.02 | 3 | below 5 % | PASS |
"""
RECORD = """# Results

Findings of our own.

<!-- reproduce:begin -->
## How these results were made

- budget: `smoke`; seeds per study: table1 3, table1_chosen 2
  - `table1` (paper): 30 jobs (30 computed), 1.0 min; MLflow experiment `paper_smoke`, parent run `0123abcd`; `cmd`
- code: commit `89abcdef0123`; job code hashes train `0011223344556677`, evaluate `8899aabbccddeeff`
- wall time: 2.5 min on 2 cores (x86_64, Python 3.11.7);
<!-- reproduce:end -->
"""


def _runs(seeds: int, rng: np.random.Generator) -> pd.DataFrame:
    rows = [
        {
            "run_id": f"{model[0]}{seed}{scenario}",
            "model": model,
            "seed": seed,
            "scenario": scenario,
            "collision_rate": float(rng.uniform(0, 0.2)),
            "goal_rate": float(rng.uniform(0.5, 1)),
            "uncertainty_sum_var": float(rng.uniform(0.01, 0.1)),
        }
        for model in ("aware", "unaware")
        for seed in range(seeds)
        for scenario in SCENARIOS
    ]
    return pd.DataFrame(rows)


def make_results(root: Path) -> Path:
    """A small results folder: the paper study's files in it (runs, Table 1, claims, a figure, the run record) and
    the chosen study's runs in ``chosen/``."""
    import matplotlib  # deferred: matplotlib loads only where a figure is drawn

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # deferred: as above

    rng = np.random.default_rng(7)
    results = root / "results"
    (results / "chosen").mkdir(parents=True)
    runs = _runs(3, rng)
    runs.to_csv(results / "runs.csv", index=False)
    write_table1(table1(runs), results, budget="smoke")
    (results / "claims.md").write_text(CLAIMS)
    (results / "README.md").write_text(RECORD)
    fig, ax = plt.subplots(figsize=(2, 1.5))
    ax.plot([0, 1], [1, 0])
    fig.savefig(results / "trajectories.png", dpi=50)
    plt.close(fig)
    _runs(2, rng).to_csv(results / "chosen" / "runs.csv", index=False)
    return results


@pytest.fixture(scope="module")
def pages(tmp_path_factory) -> tuple[Path, list[Path]]:
    results = make_results(tmp_path_factory.mktemp("report"))
    return results, report.write_all(results)


def test_every_study_folder_gets_one_page_and_the_index_links_them(pages):
    results, written = pages
    assert written == [results / "report.html", results / "chosen" / "report.html", results / "index.html"]
    index = (results / "index.html").read_text()
    assert 'href="report.html"' in index and 'href="chosen/report.html"' in index
    assert all(p.stat().st_size < 5e6 for p in written)


def test_a_page_is_self_contained(pages):
    _, written = pages
    for page in written:
        html = page.read_text()
        assert "Content-Security-Policy" in html and "default-src 'none'" in html
        sources = re.findall(r'\bsrc="([^"]*)"', html)
        assert all(s.startswith("data:image/") for s in sources), page
        assert not re.search(r'(?:src|href)="(?:https?:)?//', html), page  # no fetch, no link off the machine
        assert "<link" not in html


def test_a_page_holds_the_folders_own_numbers(pages):
    results, _ = pages
    html = (results / "report.html").read_text()
    table = pd.read_csv(results / "table1.csv")
    noise = table.set_index("scenario").loc["noise"]
    assert f"{noise.ours_mean:.3g} ({noise.ours_std:.2g})" in html  # Table 1 beside the paper's, as table1.csv has it
    assert f"{noise.ratio_to_training_ours:.3g}" in html and "2.26" in html  # both ratios
    assert '<td class="verdict pass">PASS</td>' in html and '<td class="verdict fail">FAIL</td>' in html
    assert html.count("data:image/svg+xml") >= 2  # the per-seed dots and the ratio plot
    assert "trajectories.png" in html and "Failure gallery" in html
    assert "no provenance.json" in html and "89abcdef0123" in html and "0123abcd" in html  # from the run record
    assert "<code>+scenario=all,behaviour_noncooperative,behaviour_ga3c,behaviour_static</code>" in html  # settings


def test_what_a_folder_lacks_is_said(pages):
    results, _ = pages
    html = (results / "chosen" / "report.html").read_text()
    assert "No claims ledger in this folder" in html
    assert "No Table 1 beside the paper's in this folder" in html
    assert "None in this folder: no study writes a reliability diagram yet." in html
    assert "no study writes a battery" in html


def test_provenance_json_wins_over_the_record(tmp_path):
    results = make_results(tmp_path)
    fields = {
        "commit": "fedcba987654",
        "dirty": False,
        "code_versions": {"session": "aaaa000011112222"},
        "budget": "smoke",
        "seeds": {"table1": 3},
        "wall_time_s": 90.0,
        "mlflow": {"experiments": {"table1": "paper_smoke"}, "parent_runs": {"table1": "feed0001"}},
    }
    (results / "provenance.json").write_text(json.dumps(fields))
    found = report.provenance(results, results, [report.load_studies()["table1"]])
    assert found["source"] == "provenance.json"
    rows = dict(found["rows"])
    assert rows["commit"] == "fedcba987654" and rows["job-code hashes"] == "session: aaaa000011112222"
    assert rows["wall time"] == "1.5 min (90 s)" and "feed0001" in rows["MLflow"]


def test_the_same_files_make_the_same_page(pages):
    results, _ = pages
    before = (results / "report.html").read_bytes()
    report.write_study(results, ".", report.study_folders(results, report.load_studies())["."])
    assert (results / "report.html").read_bytes() == before


def test_verdicts_are_counted_per_verdict_column():
    text = "| claim | verdict | ours | verdict |\n|---|---|---|---|\n| a | PASS | 1 | FAIL (rule) |\n| b | FAIL | 2 | FAIL |\n"
    assert report.verdicts(text) == {
        "verdict": {"PASS": 1, "FAIL": 1, "not enough seeds": 0},
        "verdict 2": {"PASS": 0, "FAIL": 2, "not enough seeds": 0},
    }


def test_the_committed_results_have_their_pages():
    results = ROOT / "results"
    for name in report.study_folders(results, report.all_studies()):
        assert (results / name / "report.html").is_file(), f"results/{name}/report.html: run `make report`"
    assert (results / "index.html").is_file()


def test_the_command_refuses_a_missing_folder(tmp_path, capsys):
    assert report_command.main(["--results", str(tmp_path / "none")]) == 2
    assert "no results folder" in capsys.readouterr().err


def _spec(kind: str, scenario: str = "mask_pos", model: str = "aware", **extra):
    train = SimpleNamespace(lambda_var_start=extra.get("start", -50000.0), lambda_var_end=extra.get("end", 200.0))
    job = SimpleNamespace(
        model=model,
        seed=3,
        scenario=scenario,
        layout=extra.get("layout", "random"),
        training=train,
        env=SimpleNamespace(pedestrian="rvo"),
    )
    return SimpleNamespace(kind=kind, job=job, resolved={"setting_name": extra.get("setting", "default"), "budget": {}})


@pytest.mark.parametrize(
    ("spec", "name"),
    [
        (_spec("evaluate"), "aware · seed 3 · masked position · lambda_v -50000→200"),
        (_spec("evaluate", "noise", "unaware", start=0.0, end=0.0), "unaware · seed 3 · added noise"),
        (_spec("evaluate", "behaviour_ga3c", "unaware", start=0.0, end=0.0), "unaware · seed 3 · ga3c pedestrian"),
        (
            _spec("session", layout="challenging", start=200.0),
            "aware · seed 3 · training session · challenging layout · lambda_v 200",
        ),
        (
            _spec("detect", setting="sites_all"),
            "aware · seed 3 · fixed-state detection · lambda_v -50000→200 · setting sites_all",
        ),
        (
            _spec("evaluate_untrained", "clean", "unaware", start=0.0, end=0.0),
            "unaware · seed 3 · clean observations · untrained",
        ),
        (_spec("novelty_1d"), "1-D novelty · seed 3"),
    ],
)
def test_run_names_read_as_sentences(spec, name):
    assert run_name(spec) == name
    assert tags(spec)["mlflow.runName"] == name


def test_a_stage_run_is_named_after_its_session_and_cycle():
    result = {"label": "evaluate cycle=2 of session aware seed=3"}
    assert run_name_of(
        result, {"mlflow.runName": "aware · seed 3 · training session", "stage": "collect", "cycle": "2"}
    ) == ("collect · cycle 2 · aware · seed 3 · training session")
    assert run_name_of(result, {}) == result["label"]


def make_store(tmp: Path, results: Path) -> dict[str, str]:
    """A small MLflow store of one study, as a sweep and `reproduce` leave it, without training: a parent run, a
    training session's run with its curves per cycle, two evaluation runs, then the study published on it."""
    uri = f"sqlite:///{tmp / 'mlflow.db'}"
    tracker = Tracker(uri, "paper_smoke", str(tmp / "artifacts"))
    parent = tracker.parent_run("sweep0001", "sweep budget=smoke", {"command": "budget=smoke"}, {"budget": "smoke"})
    train = _spec("session")
    jobs = tmp / "jobs"
    jobs.mkdir(exist_ok=True)
    series = {
        "train/loss": [0.9, 0.5, 0.3],
        "train/collision_rate": [0.5, 0.2, 0.1],
        "train/goal_rate": [0.1, 0.4, 0.8],
    }
    runs = {"session": tracker.log_job(_result("session", series=series), jobs, parent, tags(train))}
    for scenario in ("clean", "mask_pos"):
        spec = _spec("evaluate", scenario)
        metrics = {"eval/collision_rate": 0.1, "eval/goal_rate": 0.8, "eval/uncertainty_sum_var": 0.05}
        runs[scenario] = tracker.log_job(_result(f"evaluate-{scenario}", metrics), jobs, parent, tags(spec))
    tracker.close_parent(parent)
    report.write_all(results)
    logged = report.publish(tracker.client, tracker.experiment_id, parent, "table1", results, "smoke", {"table1": 3})
    return {"uri": uri, "experiment_id": tracker.experiment_id, "parent": parent, "logged": ",".join(logged), **runs}


def _result(key: str, metrics: dict | None = None, series: dict | None = None) -> dict:
    return {
        "key": key,
        "kind": key.split("-")[0],
        "label": f"{key} (the job's log line)",
        "upstream": [],
        "config": {"seed": 3},
        "code_version": "0" * 16,
        "metrics": metrics or {},
        "series": series or {},
    }


def test_a_study_is_published_on_its_parent_run_and_experiment(tmp_path):
    results = make_results(tmp_path)
    store = make_store(tmp_path, results)
    client = tracking.mlflow_client(store["uri"])
    logged = store["logged"].split(",")
    assert "results/report.html" in logged and "results/claims.md" in logged
    assert "results/index.html" not in logged  # its links are to sibling files, which an artifact view cannot follow
    parent = client.get_run(store["parent"])
    assert parent.info.run_name == "table1 · smoke budget · 3 seeds"
    artifacts = {a.path for a in client.list_artifacts(store["parent"], "results")}
    assert {"results/report.html", "results/table1.csv", "results/runs.csv", "results/trajectories.png"} <= artifacts
    assert client.get_run(store["mask_pos"]).info.run_name == "aware · seed 3 · masked position · lambda_v -50000→200"
    steps = [m.step for m in client.get_metric_history(store["session"], "train/loss")]
    assert steps == [0, 1, 2]  # a training curve keeps its cycles as steps: the UI's charts draw them
    experiment = client.get_experiment(store["experiment_id"])
    note = experiment.tags["mlflow.note.content"]
    assert "**Study `table1`**" in note and "budget `smoke`: `budget=smoke`; 3 seeds 0-2" in note
    assert experiment.tags["safenav.studies"] == "table1" and experiment.tags["safenav.budget"] == "smoke"
    view = json.loads(experiment.tags["mlflow.sharedViewState.safenav-evaluations"])
    state = json.loads(view["state"])
    assert state["searchFilter"] == "tags.kind = 'evaluate'"
    assert "metrics.`eval/collision_rate`" in state["selectedColumns"]


def test_a_diagnosis_runs_file_written_before_the_renames_gets_its_plots(tmp_path):
    # the committed diagnosis files name the cell column `cell` and the training scenario `train`
    rng = np.random.default_rng(3)
    runs = pd.concat([_runs(2, rng).assign(setting=name) for name in ("base", "lambda_500")], ignore_index=True)
    runs = runs.rename(columns={"setting": "cell"})
    runs["scenario"] = runs["scenario"].replace({"clean": "train"})
    folder = tmp_path / "diagnosis"
    folder.mkdir()
    runs.to_csv(folder / "lambda_runs.csv", index=False)
    study = next(s for s in report.load_studies().values() if s.name == "diagnosis_lambda")
    ((name, read, by),) = report.runs_files(folder, [study])
    assert (name, by) == ("lambda_runs.csv", "setting") and "train" not in set(read["scenario"])
    assert report.per_seed_section(folder, [study])[0]["dots"] is not None


def test_the_gallery_shows_each_failure_drawing_inline_with_its_run_in_the_caption(tmp_path):
    from pipelines.reporting import failures

    results = make_results(tmp_path)
    rows = [
        {
            "file": "failure_unaware_noise_seed1_ep7.png",
            "run_id": "0123456789abcdef0123456789abcdef",
            "model": "unaware",
            "seed": 1,
            "scenario": "noise",
            "episode": 7,
            "outcome": "collision",
            "steps": 31,
            "replayed_outcome": "collision",
            "replayed_steps": 31,
            "reproduced": True,
        },
        {
            "file": "",
            "run_id": "fedcba9876543210fedcba9876543210",
            "model": "aware",
            "seed": 0,
            "scenario": "clean",
            "episode": 2,
            "outcome": "timeout",
            "steps": 90,
            "replayed_outcome": "goal",
            "replayed_steps": 80,
            "reproduced": False,
        },
    ]
    pd.DataFrame(rows, columns=list(failures.COLUMNS)).to_csv(results / failures.FAILURES_CSV, index=False)
    (results / "failure_unaware_noise_seed1_ep7.png").write_bytes((results / "trajectories.png").read_bytes())
    html = report.study_page(results, ".", report.study_folders(results, report.load_studies())["."])
    gallery = html.split('<section id="gallery">', 1)[1].split("</section>", 1)[0]
    figure = next(f for f in re.findall(r"<figure>.*?</figure>", gallery, re.S) if "failure_unaware" in f)
    assert 'src="data:image/png;base64,' in figure
    assert "MLflow run 0123456789abcdef0123456789abcdef" in figure
    assert "collision after 31 steps: unaware, seed 1, noise, evaluation episode 7" in figure
    assert "1 of 2 chosen" in gallery
    assert "fedcba9876543210fedcba9876543210" in gallery and "the replay gave goal after 80 steps" in gallery
    assert "failure_unaware" not in html.split('<section id="gallery">', 1)[0]  # in the gallery, nowhere before


def test_a_commands_own_study_gets_its_page_with_its_command(tmp_path):
    results = make_results(tmp_path)
    crowd = results / "crowd"
    crowd.mkdir()
    rng = np.random.default_rng(3)
    rows = [
        {
            "seed": seed,
            "model": model,
            "test": test,
            "kind": "condition",
            "collision_rate": rng.uniform(0, 0.2),
            "uncertainty_sum_var": rng.uniform(0.01, 0.1),
        }
        for seed in range(3)
        for model in ("aware", "unaware")
        for test in ("clean", "noise", "one_noise")
    ]
    pd.DataFrame(rows).to_csv(crowd / "runs.csv", index=False)
    (crowd / "table1.md").write_text("# Crowd Table 1\n\n| condition | ratio |\n|---|---|\n| noise | 1.07 |\n")
    written = report.write_all(results)
    assert crowd / "report.html" in written
    html = (crowd / "report.html").read_text()
    assert "<code>pipelines/crowd_study.py</code>" in html and "a command of its own" in html
    assert "The crowd study: the paper's claims with 5 pedestrians" in html  # its module's docstring
    assert "its own Table 1 is <code>table1.md</code>" in html and "Crowd Table 1" in html
    assert "one_noise" in html and "data:image/svg+xml" in html  # the conditions as the dots' scenarios
    assert "log their runs only" in html and "parent run carries this page" not in html
    assert "<th>test</th>" in html  # the interactive table keeps the file's own columns
    assert 'href="crowd/report.html"' in (results / "index.html").read_text()


def test_a_run_of_seeds_is_shown_as_a_range():
    assert (
        report._shown({"a": list(range(1000, 1500)), "b": [0, 1], "c": [3, 5, 6]})
        == "a: 1000-1499 (500); b: 0, 1; c: 3, 5, 6"
    )
