"""`make reproduce` end to end at the smoke budget: every output, traceable to tracked runs.

The smoke run takes 4-5 minutes on two cores, so its tests are marked slow (`make test-all` and CI run them);
`make test` keeps the argument checks."""

import json
import re
from pathlib import Path

import pandas as pd
import pytest
from mlflow.tracking import MlflowClient

from pipelines import kinds, reproduce
from pipelines.planning.config import ROOT
from pipelines.planning.studies import folders, load_all
from pipelines.reporting.provenance import Provenance
from pipelines.running import reproduction
from safenav.battery import BATTERY


def fresh_store(tmp) -> list[str]:
    """reproduce's trailing overrides that give a run its own empty cache and MLflow store under ``tmp``."""
    return [
        "progress=false",
        f"paths.cache={tmp / 'cache'}",
        f"tracking.uri=sqlite:///{tmp / 'db.sqlite'}",
        f"tracking.artifact_root={tmp / 'art'}",
    ]


def remake(tmp, *args: str) -> Path:
    """A smoke-budget reproduce run with ``args`` into ``tmp/results``, from its own empty cache and store."""
    again = tmp / "results"
    assert reproduce.main(["--budget", "smoke", *args, "--out", str(again), *fresh_store(tmp)]) == 0
    return again


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("reproduce")
    return remake(tmp, "--n-jobs", "2"), f"sqlite:///{tmp / 'db.sqlite'}"


@pytest.mark.slow
def test_every_output_is_written(smoke_run):
    out, _ = smoke_run
    expected = {
        "table1.csv",
        "table1.md",
        "table1.tex",
        "collisions.png",
        "claims.md",
        "README.md",
        "local_minima.png",
        "local_minima.csv",
        "novelty_1d.png",
        "novelty_1d.csv",
        "runs.csv",
        "regional_uncertainty.png",
        "trajectories.png",
        "failures.csv",
        "gentle",
        "noncooperative",
        "episode_label",
        "learning.md",
        "learning.csv",
    }
    assert expected <= {p.name for p in out.iterdir()}
    # the failure gallery: every chosen episode replayed to its table's outcome, and drawn
    failed = pd.read_csv(out / "failures.csv", keep_default_na=False)
    assert len(failed) <= 6 and failed["reproduced"].astype(bool).all(), failed
    assert set(failed["outcome"]) <= {"collision", "timeout"}
    assert all((out / name).is_file() for name in failed["file"])
    for name in ("gentle", "noncooperative"):
        assert {"table1.md", "collisions.png", "claims.md", "runs.csv", "learning.md"} <= {
            p.name for p in (out / name).iterdir()
        }
    assert {p.name for p in (out / "episode_label").iterdir()} == {
        "runs.csv",
        "learning.csv",
        "learning.md",
        "provenance.json",
        "report.html",
    }
    labels = pd.read_csv(out / "episode_label" / "runs.csv")
    assert set(labels["model"]) == {"unaware"} and sorted(set(labels["scenario"])) == ["clean", "noise"]
    table = pd.read_csv(out / "table1.csv")
    assert table["paper_mean"].tolist() == [0.363, 0.820, 1.93, 1.37, 2.41]
    assert (table["seeds"] == 2).all() and table["ours_mean"].notna().all()
    text = (out / "claims.md").read_text()
    assert text.startswith(
        "Claims of the paper at budget `smoke` (seeds, i.e. training sessions, per study: "
        "table1 2, local_minima 2, novelty_1d 2)"
    )
    rows = [line for line in text.splitlines() if line.startswith("| ") and not line.startswith("| claim |")]
    cells = [[c.strip() for c in row.strip("|").split(" | ")] for row in rows]
    # the plan's claims by both rules (14 columns), then those outside the plan by the old rule (6): at 2 seeds,
    # no verdict by either
    assert [len(c) for c in cells] == [14] * 11 + [6] * 4, rows
    for row, c in zip(rows, cells, strict=True):
        seeds, verdict = (c[10], c[12]) if len(c) == 14 else (c[3], c[5])
        assert seeds == "2" and verdict == "not enough seeds (2 < 5)", row
        assert len(c) == 6 or (c[4] == "2" and c[8].startswith("no verdict (2 < ")), row
        assert "PASS" not in row and "FAIL" not in row
    # every table states its budget and seeds
    assert "budget `smoke`, mean (std) over 2 seeds" in (out / "table1.md").read_text()
    assert set(table["budget"]) == {"smoke"} and set(pd.read_csv(out / "runs.csv")["budget"]) == {"smoke"}
    assert "at budget `smoke`, 2 seeds" in (out / "learning.md").read_text()
    assert "budget `smoke`" in (out / "gentle" / "claims.md").read_text()
    readme = (out / "README.md").read_text()
    assert "budget: `smoke`; seeds per study: local_minima 2, novelty_1d 2, table1 2" in readme
    for study in reproduce.STUDY_NAMES:
        assert f"- `{study}` (" in readme and "python -m pipelines.sweep " in readme
    assert "'seed=range(0,2)'" in readme and " seed=range(" not in readme  # the commands paste into a shell
    # every table and claims file names the commit and the job code too
    made = Provenance.of_checkout().text()
    assert f"budget `smoke`, mean (std) over 2 seeds, {made}." in (out / "table1.md").read_text()
    assert (out / "table1.tex").read_text().startswith(f"% budget smoke, 2 seeds, {Provenance.of_checkout().text('')}")
    assert set(table["code_hash"]) == {Provenance.of_checkout().code_hash}
    assert f"novelty_1d 2), {made}.\n" in text and f"{made})" in (out / "learning.md").read_text()
    for name in ("behaviour.md", "detection.md", "gentle/claims.md", "diagnosis/history.md"):
        assert made in (out / name).read_text(), name
    assert "`provenance.json`" in readme
    # the battery pairs both models on policy at every corruption level, the partial masks included
    paired = pd.read_csv(out / "battery" / "battery_on_policy.csv")
    for condition, levels in BATTERY.items():
        assert set(paired.loc[paired["condition"] == condition, "level"]) == {level.name for level in levels}
    assert paired["collision_aware"].notna().all() and paired["collision_unaware"].notna().all()


@pytest.mark.slow
def test_table1_comes_from_finished_evaluation_runs(smoke_run):
    out, uri = smoke_run
    runs = pd.read_csv(out / "runs.csv", dtype={"code_version": str})
    assert len(runs) == 2 * 2 * 8  # the five paper scenarios and three behaviour shifts
    client = MlflowClient(tracking_uri=uri)
    for row in runs.itertuples():
        run = client.get_run(row.run_id)
        assert run.info.status == "FINISHED" and run.data.tags["kind"] == "evaluate"
        assert run.data.metrics["eval/uncertainty_sum_var"] == row.uncertainty_sum_var
        # the settings that tell runs apart are the run's own tags and params
        tags, params = run.data.tags, run.data.params
        assert (row.code_version, row.setting, row.pedestrian, row.budget, row.label) == (
            tags["code_version"],
            tags["setting"],
            tags["pedestrian"],
            "smoke",
            params["training.label"],
        )
        assert row.dt == float(params["env.dt"]) and params["model.lstm.dropout_sites"] == "['output']"
        assert row.estimator == params["model.estimator"] == "lstm"
        assert (row.lambda_var_start, row.lambda_var_end) == tuple(
            float(tags[f"lambda_var_{end}"]) for end in ("start", "end")
        )
    assert set(runs["dropout_sites"]) == {"output"} and set(runs["setting"]) == {"stated"}
    assert set(runs["code_version"]) == {kinds.code_version("evaluate")}
    table = pd.read_csv(out / "table1.csv").set_index("scenario")
    aware = runs[runs["model"] == "aware"].groupby("scenario")["uncertainty_sum_var"].mean()
    assert set(table.index) == {"clean", "noise", "dropped", "mask_vel", "mask_pos"}  # behaviour shifts: own table
    assert table["ours_mean"].to_dict() == pytest.approx(aware.loc[table.index].to_dict())
    behaviour = (out / "behaviour.md").read_text()
    assert all(f"| behaviour_{p} |" in behaviour for p in ("ga3c", "noncooperative", "static"))


@pytest.mark.slow
def test_local_minima_comes_from_the_training_runs_metric_history(smoke_run):
    out, uri = smoke_run
    curves = pd.read_csv(out / "local_minima.csv")
    # 2 layouts x 2 schedules x 2 seeds, 2 cycles each at the smoke budget
    assert len(curves["run_id"].unique()) == 8 and len(curves) == 16
    assert set(curves["layout"]) == {"easy", "challenging"}
    assert set(zip(curves["lambda_var_start"], curves["lambda_var_end"], strict=True)) == {(200, 200), (-50000, 200)}
    client = MlflowClient(tracking_uri=uri)
    for run_id, group in curves.groupby("run_id"):
        run = client.get_run(run_id)
        assert run.data.tags["kind"] == "session" and run.data.params["pedestrian.policy"] == "static"
        history = sorted((m.step, m.value) for m in client.get_metric_history(run_id, "train/collision_rate"))
        assert history == sorted(zip(group["cycle"], group["collision_rate"], strict=True))


@pytest.mark.slow
def test_novelty_1d_comes_from_tracked_runs(smoke_run):
    out, uri = smoke_run
    runs = pd.read_csv(out / "novelty_1d.csv")
    assert sorted(runs["seed"]) == [0, 1]
    client = MlflowClient(tracking_uri=uri)
    for row in runs.itertuples():
        run = client.get_run(row.run_id)
        assert run.data.tags["kind"] == "novelty_1d"
        assert run.data.metrics["novelty_1d/novel_mean_variance"] == row.novel_mean_variance
        assert "curves.npz" in {a.path for a in client.list_artifacts(row.run_id)}


@pytest.mark.slow
def test_each_study_logs_its_outputs_to_its_parent_run(smoke_run):
    out, uri = smoke_run
    client = MlflowClient(tracking_uri=uri)
    # one experiment per study and budget: the smoke run's beside, never inside, the paper's
    expected = {
        "paper_smoke": {"table1.md", "collisions.png", "trajectories.png"},
        "paper_local_minima_smoke": {"local_minima.png"},
        "paper_novelty_1d_smoke": {"novelty_1d.png"},
        "paper_gentle_smoke": {"gentle"},
        "paper_noncooperative_smoke": {"noncooperative"},
        "paper_episode_label_smoke": {"episode_label"},
    }
    assert client.get_experiment_by_name("paper") is None
    for experiment, files in expected.items():
        found = client.get_experiment_by_name(experiment)
        (parent,) = client.search_runs([found.experiment_id], filter_string="tags.kind = 'sweep'")
        assert parent.info.status == "FINISHED" and parent.data.tags["budget"] == "smoke"
        logged = {a.path.removeprefix("results/") for a in client.list_artifacts(parent.info.run_id, "results")}
        assert files | {"claims.md", "README.md"} <= logged, experiment
        # its folder's page, and a parent run named as a sentence (pipelines.reporting.report.publish)
        sub = next((f for f in files if "." not in f), None)
        where = "results" if sub is None else f"results/{sub}"
        pages = {a.path.rpartition("/")[2] for a in client.list_artifacts(parent.info.run_id, where)}
        assert {"report.html", "provenance.json"} <= pages, experiment
        assert "· smoke budget" in client.get_run(parent.info.run_id).info.run_name, experiment
    for folder in ("", "gentle/", "noncooperative/", "episode_label/"):
        assert (out / folder / "report.html").is_file(), folder
    assert (out / "index.html").is_file()


PROVENANCE = {
    "schema",
    "folder",
    "commit",
    "dirty",
    "code_hash",
    "code_versions",
    "budget",
    "command",
    "overrides",
    "packages",
    "machine",
    "finished",
    "wall_time_s",
    "sizes",
    "seeds",
    "mlflow",
    "studies",
}
STUDY_ENTRY = {
    "role",
    "overrides",
    "command",
    "kinds",
    "jobs",
    "computed",
    "wall_time_s",
}


@pytest.mark.slow
def test_every_results_folder_has_its_provenance(smoke_run, capsys):
    out, uri = smoke_run
    client = MlflowClient(tracking_uri=uri)
    made = Provenance.of_checkout()
    places = folders(load_all())
    assert len(places) == 7
    for folder, names in places.items():
        text = (out / folder / "provenance.json").read_text()
        assert str(ROOT) not in text  # no path of this machine's checkout
        data = json.loads(text)
        assert set(data) == PROVENANCE and data["folder"] == folder and data["budget"] == "smoke"
        assert (data["commit"], data["dirty"], data["code_hash"]) == (made.commit, made.dirty, made.code_hash)
        assert data["code_versions"] == {kind: kinds.code_version(kind) for kind in kinds.registry()}
        assert data["command"].startswith("python -m pipelines.reproduce --budget smoke")
        assert data["overrides"][0] == "progress=false" and len(data["overrides"]) == 4
        assert set(data["packages"]) == {"torch", "numpy", "mlflow", "hydra-core", "gymnasium", "numba", "pandas"} | {
            "python"
        }
        assert all(data["packages"].values())
        machine = data["machine"]
        assert machine["cpu"] and machine["cores"] >= 1 and machine["torch_cpu_capability"]
        assert data["wall_time_s"] > 0 and data["mlflow"]["tracking_uri"].endswith("/db.sqlite")
        assert list(data["studies"]) == list(data["seeds"]) == list(data["mlflow"]["experiments"]) == names
        for name, entry in data["studies"].items():
            study = reproduce.load_study(name)
            mlflow = data["mlflow"]["experiments"][name]
            assert set(entry) == STUDY_ENTRY and mlflow["experiment"] == f"{study.experiment}_smoke"
            parent = client.get_run(mlflow["parent_run"])
            assert parent.data.tags["kind"] == "sweep" and parent.info.status == "FINISHED"
            assert data["seeds"][name] == [study.seed_start, study.seed_start + 1]
            assert entry["overrides"][-4:] == data["overrides"] and "budget=smoke" in entry["overrides"]
            assert entry["kinds"] and all(kinds.code_version(k) == v for k, v in entry["kinds"].items())
            sizes = data["sizes"][name]["novelty_1d" if name == "novelty_1d" else "budget"]
            assert sizes and all(
                set(s) >= ({"steps"} if name == "novelty_1d" else {"name", "num_cycles"}) for s in sizes
            )
    minima = json.loads((out / "provenance.json").read_text())["sizes"]["local_minima"]["budget"]
    assert minima == [
        {"name": "smoke", "num_cycles": 2, "episodes_per_cycle": 4, "train_steps_per_cycle": 3, "eval_episodes": 4}
    ]
    capsys.readouterr()
    assert reproduce.main(["--status", "--out", str(out)]) == 0  # the code that made them: all current
    lines = capsys.readouterr().out.splitlines()
    assert all(": current (commit " in line for line in lines[:-1]) and len(lines) == 8
    assert lines[-1].startswith("7 current, 0 stale of 7 results folders")


def test_reproduce_rejects_bad_arguments(tmp_path, capsys):
    assert reproduce.main(["--budget", "huge", "--out", str(tmp_path / "r")]) == 2
    assert "unknown budget 'huge'; valid: ['paper', 'quick', 'smoke']" in capsys.readouterr().err
    assert reproduce.main(["--seeds", "1", "--out", str(tmp_path / "r")]) == 2
    assert not (tmp_path / "r").exists()


def test_studies_names_its_studies_and_those_their_outputs_read():
    studies = load_all(reproduce.STUDY_NAMES)
    assert list(reproduction.chosen_studies(studies, None)) == list(studies)
    assert list(reproduction.chosen_studies(studies, "gentle")) == ["gentle"]
    # a side study writes nothing itself: the Table 1 whose claims write its files comes too
    assert set(reproduction.chosen_studies(studies, "local_minima")) == {"table1", "local_minima", "novelty_1d"}
    # a Table 1's claims read its side studies; a compare reads the study it sets beside
    assert set(reproduction.chosen_studies(studies, "table1_chosen")) == {
        "table1_chosen",
        "table1",
        "local_minima",
        "novelty_1d",
    }
    diagnosis = {name for name, study in studies.items() if "diagnosis" in study.outputs}
    assert len(diagnosis) > 1 and set(reproduction.chosen_studies(studies, "diagnosis_lambda")) == diagnosis
    assert list(reproduction.chosen_studies(studies, "noncooperative, gentle")) == [
        name for name in studies if name in ("gentle", "noncooperative")
    ]


@pytest.mark.parametrize(
    ("given", "says"),
    [
        (["--studies", "gentle,tabel1"], "--studies 'gentle,tabel1': ['tabel1'] is not a study; valid: "),
        (["--studies", ""], "--studies '': [''] is not a study; valid: "),
        (["--studies", "gentle", "--out", str(ROOT / "results")], "is the folder of a run of every study"),
        (["--studies", "gentle", "--out", str(ROOT / "results" / "paper-5-seeds")], "of a run of every study"),
        (["--studies", "gentle", "--budget", "quick", "--out", str(ROOT / "results" / "quick")], "every study"),
    ],
)
def test_reproduce_refuses_bad_studies_before_anything_is_written(tmp_path, capsys, given, says):
    def written():  # every file under results/ (a checkout's own paper-studies/ too), with its time
        return sorted((str(p), p.stat().st_mtime_ns) for p in (ROOT / "results").rglob("*"))

    before = written()
    assert reproduce.main([*given, f"paths.cache={tmp_path / 'cache'}"]) == 2
    err = capsys.readouterr().err
    assert says in err and ("valid: local_minima" in err or "valid" not in says)
    assert written() == before and not (tmp_path / "cache").exists()


def test_some_studies_go_to_a_folder_of_their_budget_and_seeds():
    studies = load_all(reproduce.STUDY_NAMES)
    for given, folder in (
        ([], "paper-studies"),
        (["--seeds", "5"], "paper-5-seeds-studies"),
        (["--budget", "quick"], "quick-studies"),
    ):
        args = reproduction.parser("reproduce").parse_args([*given, "--studies", "gentle"])
        assert reproduction.results_folder(args, studies) == ROOT / "results" / folder


def test_status_of_some_studies_lists_their_folders_only(capsys):
    assert reproduce.main(["--status", "--studies", "gentle,episode_label"]) == 0
    lines = [line for line in capsys.readouterr().out.splitlines() if not line.startswith("note: ")]
    assert [line.split(":")[0] for line in lines[:-1]] == ["results/episode_label", "results/gentle"]
    assert "of 2 results folders" in lines[-1]


@pytest.mark.slow
def test_some_studies_from_an_empty_cache_remake_their_folders_byte_identical(smoke_run, tmp_path):
    out, _ = smoke_run
    again = remake(tmp_path, "--studies", "gentle,episode_label")
    made = {p.relative_to(again) for p in again.rglob("*") if p.is_file() and p.name not in RUN_SPECIFIC}
    assert {p.parts[0] for p in made} == {"gentle", "episode_label"}
    differ = [str(p) for p in sorted(made) if not _same_file(out / p, again / p)]
    assert made and not differ


@pytest.mark.slow
def test_learning_compares_trained_and_untrained_agents_on_the_same_tracked_episodes(smoke_run):
    out, uri = smoke_run
    client = MlflowClient(tracking_uri=uri)
    studies = (
        ("", "paper_smoke", 2),
        ("gentle", "paper_gentle_smoke", 2),
        ("noncooperative", "paper_noncooperative_smoke", 2),
        ("episode_label", "paper_episode_label_smoke", 1),
    )
    for folder, experiment, models in studies:
        summary = pd.read_csv(out / folder / "learning.csv")
        expected = [("aware", "clean"), ("aware", "noise"), ("unaware", "clean"), ("unaware", "noise")][-2 * models :]
        assert sorted(zip(summary["model"], summary["scenario"], strict=True)) == expected
        assert (summary["episodes"] == 2 * 4).all() and (summary["seeds"] == 2).all()  # smoke: 4 episodes per seed
        assert "Criterion" in (out / folder / "learning.md").read_text()
        found = client.get_experiment_by_name(experiment)
        untrained = client.search_runs([found.experiment_id], filter_string="tags.kind = 'evaluate_untrained'")
        assert len(untrained) == 2 * 2 * models and all(r.info.status == "FINISHED" for r in untrained)
        parent = client.search_runs([found.experiment_id], filter_string="tags.kind = 'sweep'")[0].info.run_id
        rates: dict = {}
        evaluations = {
            tuple(r.data.tags[k] for k in ("model", "seed", "scenario")): r
            for r in client.search_runs([found.experiment_id], filter_string="tags.kind = 'evaluate'")
        }
        for run in untrained:
            tags = run.data.tags
            trained = evaluations[tuple(tags[k] for k in ("model", "seed", "scenario"))]
            assert trained.info.status == "FINISHED" and tags["mlflow.parentRunId"] == parent
            assert tags["agent"] == "untrained" and tags["upstream"] == ""  # an untrained agent reads no training
            for agent, r in (("untrained", run), ("trained", trained)):
                rates.setdefault((tags["model"], tags["scenario"], agent), []).append(
                    r.data.metrics["eval/collision_rate"]
                )
        without = client.search_runs([found.experiment_id], filter_string="tags.kind = 'evaluate_without_variance'")
        aware = 2 * 2 if models == 2 else 0  # without_variance: the aware model's evaluations only
        assert {r.data.tags["model"] for r in without} <= {"aware"} and len(without) == aware
        # lambda_v = 0: the variance term separates no primitive; the trained run it repeats uses lambda_v = 200
        assert all(r.data.metrics["eval/spread_var_term"] == 0.0 for r in without)
        assert all(
            evaluations[tuple(r.data.tags[k] for k in ("model", "seed", "scenario"))].data.metrics[
                "eval/spread_var_term"
            ]
            > 0
            for r in without
        )
        assert summary.groupby("model")["without_variance_goal_rate"].count().get("aware", 0) == aware // 2
        assert summary.groupby("model")["without_variance_goal_rate"].count().get("unaware", 0) == 0
        for row in summary.itertuples():
            for agent in ("untrained", "trained"):
                expected = sum(rates[(row.model, row.scenario, agent)]) / 2
                assert getattr(row, f"{agent}_collision_rate") == pytest.approx(expected), (folder, row, agent)


@pytest.mark.slow
def test_learning_finds_its_runs_instead_of_running_them_again(smoke_run, tmp_path):
    from pipelines import sweep
    from pipelines.reporting import learning

    out, uri = smoke_run
    tmp = out.parent
    study = reproduce.load_study("table1")
    extra = [
        "progress=false",
        f"paths.cache={tmp / 'cache'}",
        f"tracking.uri={uri}",
        f"tracking.artifact_root={tmp / 'art'}",
    ]
    plan = sweep.plan(study.overrides("smoke", 2, 1, extra), prepare=False)
    client = MlflowClient(tracking_uri=uri)
    experiment = client.get_experiment_by_name("paper_smoke").experiment_id

    def counterparts() -> set[str]:
        return {
            r.info.run_id
            for kind in ("evaluate_untrained", "evaluate_without_variance")
            for r in client.search_runs([experiment], filter_string=f"tags.kind = '{kind}'")
        }

    before = counterparts()
    assert len(before) == 8 + 4  # untrained for every evaluation, without_variance for the aware ones
    # The counterparts are jobs of the sweep: a second run finds them all in the cache and logs none again.
    outcome = sweep.run(plan)
    assert all(r["cached"] for r in outcome["results"]) and counterparts() == before
    assert len(learning.load_episodes(plan)) == 2 * 2 * 2 * 4 * 2 + 2 * 2 * 4  # trained + untrained, + w/o variance
    # A plan whose evaluations were never run is refused before anything is read.
    fresh = sweep.plan(study.overrides("smoke", 3, 1, extra), prepare=False)
    with pytest.raises(
        RuntimeError, match=r"no FINISHED evaluate run for (aware|unaware) seed 2 .*run the study first"
    ):
        learning.load_episodes(fresh)


#: Files that name what differs between two runs of the same commit by design: MLflow run ids, wall times and
#: the time the run finished (the provenance, the run record, the pages that show them). Every other file must be
#: byte-identical, but the per-run tables' run-id columns (each row names its MLflow run).
RUN_SPECIFIC = {"provenance.json", "README.md", "report.html", "index.html"}
RUN_ID_COLUMN = re.compile(r"(^|_)run(_id)?$")


def _same_file(a, b) -> bool:
    if a.read_bytes() == b.read_bytes():
        return True
    if a.suffix != ".csv":
        return False
    first, second = (pd.read_csv(p, dtype=str, keep_default_na=False) for p in (a, b))
    ids = [c for c in first.columns if RUN_ID_COLUMN.search(c)]
    return bool(ids) and first.drop(columns=ids).equals(second.drop(columns=ids, errors="ignore"))


@pytest.mark.slow
def test_the_same_commit_from_an_empty_cache_writes_byte_identical_tables(smoke_run, tmp_path):
    out, _ = smoke_run
    again = remake(tmp_path, "--n-jobs", "1")  # another worker count too: the results do not depend on n_jobs
    first = {p.relative_to(out) for p in out.rglob("*") if p.is_file()}
    second = {p.relative_to(again) for p in again.rglob("*") if p.is_file()}
    assert first == second
    # the failure gallery names its runs (MLflow run ids) in its table and its drawings' titles
    compared = [p for p in sorted(first) if p.name not in RUN_SPECIFIC and not p.name.startswith("failure")]
    assert any(p.name == "table1.csv" for p in compared) and any(p.suffix == ".png" for p in compared)
    differ = [str(p) for p in compared if not _same_file(out / p, again / p)]
    assert not differ
