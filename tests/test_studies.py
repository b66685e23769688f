"""The studies of conf/studies/, the layouts of the local-minima study, and what the cache keys hash."""

import ast
import json
import shutil
import subprocess
import sys

import numpy as np
import pytest
from conftest import store_args

from pipelines import kinds, reproduce, sweep
from pipelines.planning.config import ConfigError, build_job, compose_config
from pipelines.planning.estimators import SWEEP_ESTIMATORS
from safenav.agent.estimator import estimator_names
from safenav.env.environment import PedestrianAvoidanceVectorEnv


def paths(tmp) -> list[str]:
    """Store and cache inside ``tmp``; the budget is the study's own."""
    return [a for a in store_args(tmp) if not a.startswith("budget=")]


@pytest.mark.parametrize("name", reproduce.STUDY_NAMES)
def test_every_study_plans_without_writing(name, tmp_path):
    study = reproduce.load_study(name)
    assert set(study.seeds) == set(study.budget) == set(reproduce.BUDGETS)
    plan = sweep.plan(study.overrides("smoke", study.seeds["smoke"], 1, paths(tmp_path)), prepare=False)
    assert plan.settings["experiment"] == f"{study.experiment}_smoke"  # one experiment per study and budget
    start = study.seed_start
    assert {spec.job.seed for spec in plan.jobs} == set(range(start, start + study.seeds["smoke"]))
    assert list(tmp_path.iterdir()) == []  # prepare=False creates nothing


def test_the_diagnosis_tunes_on_seeds_the_reported_studies_never_use(tmp_path):
    reported, tuning = set(), set()
    for name in reproduce.STUDY_NAMES:
        study = reproduce.load_study(name)
        seeds = set(range(study.seed_start, study.seed_start + study.seeds["paper"]))
        (tuning if study.role == "diagnosis" else reported).update(seeds)
    assert tuning == set(range(100, 105)) and not tuning & reported


def test_the_paper_studies_have_the_papers_sizes(tmp_path):
    table1 = sweep.plan(reproduce.load_study("table1").overrides("paper", 20, 1, paths(tmp_path)), prepare=False)
    # Five paper scenarios and three behaviour shifts per session; one fixed-state detection per session.
    assert len(table1.trains) == 2 * 20 and len(table1.evaluations) == 2 * 20 * 8 and len(table1.detections) == 40
    job = table1.trains[0].job
    assert (job.training.num_cycles, job.training.lambda_var_start, job.training.lambda_var_end) == (
        40,
        -50000.0,
        200.0,
    )
    assert job.eval_episodes == 50 and job.ensemble.num_members == 5 and job.ensemble.num_dropout_samples == 20
    minima = sweep.plan(reproduce.load_study("local_minima").overrides("paper", 5, 1, paths(tmp_path)), prepare=False)
    combos = {(s.job.layout, s.job.training.lambda_var_start, s.job.env.pedestrian) for s in minima.trains}
    assert combos == {(lay, start, "static") for lay in ("easy", "challenging") for start in (200.0, -50000.0)}
    assert len(minima.trains) == 4 * 5


def test_the_gentle_baseline_shares_the_table1_baseline_sessions(tmp_path):
    keys = {}
    for name in ("table1", "gentle"):
        plan = sweep.plan(reproduce.load_study(name).overrides("smoke", 2, 1, paths(tmp_path)), prepare=False)
        keys[name] = {s.job.model: set() for s in plan.trains}
        for s in plan.trains:
            keys[name][s.job.model].add(s.key)
    assert keys["table1"]["unaware"] == keys["gentle"]["unaware"]  # lambda_v = 0 either way: one computation
    assert not keys["table1"]["aware"] & keys["gentle"]["aware"]


def test_the_episode_label_study_differs_from_the_table1_baseline_only_in_its_label(tmp_path):
    plans = {
        name: sweep.plan(reproduce.load_study(name).overrides("smoke", 2, 1, paths(tmp_path)), prepare=False)
        for name in ("table1", "episode_label")
    }
    label = plans["episode_label"]
    assert {(s.job.model, s.job.training.label) for s in label.trains} == {("unaware", "horizon")}
    assert sorted({s.job.scenario for s in label.evaluations}) == ["clean", "noise"]
    baseline = {s.job.seed: s.job for s in plans["table1"].trains if s.job.model == "unaware"}
    for spec in label.trains:
        assert spec.job.training == baseline[spec.job.seed].training.__class__(
            **{**vars(baseline[spec.job.seed].training), "label": "horizon"}
        )
        assert spec.job.env == baseline[spec.job.seed].env and spec.job.ensemble == baseline[spec.job.seed].ensemble


@pytest.mark.parametrize("layout, obstacle_x", [("easy", 6.0), ("challenging", 2.0)])
def test_a_layout_places_every_episode_the_same(layout, obstacle_x):
    job = build_job(compose_config([f"layout={layout}", "pedestrian=static", "+scenario=clean"]))
    env = PedestrianAvoidanceVectorEnv(4, include_state=True, **job.env.to_kwargs())
    _, info = env.reset(seed=3, options=job.reset_options())
    state = info["state"]
    np.testing.assert_allclose(state["pedestrian_position"], [[obstacle_x, 0.0]] * 4)
    np.testing.assert_allclose(state["robot_position"], [[0.0, 0.0]] * 4)
    np.testing.assert_allclose(state["robot_goal"], [[10.0, 0.0]] * 4)
    random = build_job(compose_config(["+scenario=clean"]))
    assert random.layout == "random" and random.reset_options() is None


def test_a_layout_changes_the_cache_keys(tmp_path):
    specs = {}
    for layout in ("random", "easy"):
        job = build_job(compose_config([f"layout={layout}", "pedestrian=static", "+scenario=clean"]))
        train = kinds.spec("session", job, tmp_path)
        specs[layout] = (train.key, kinds.spec("evaluate", job, tmp_path, upstream={"session": train}).key)
    assert specs["random"][0] != specs["easy"][0] and specs["random"][1] != specs["easy"][1]


def _pipeline_imports(path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("pipelines"):
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names |= {a.name for a in node.names if a.name.startswith("pipelines")}
    return names


def test_the_code_hash_covers_every_pipeline_module_a_job_runs():
    # A kind's module may use the cache (jobs), the config dataclasses, the Kind type and the shared runner code
    # (kinds.common, hashed into every kind's key); nothing else of pipelines/.
    for name in kinds.registry():
        module = kinds.ROOT / kinds.code_files(name)[0]
        allowed = {"pipelines.planning.config", "pipelines.running.jobs", "pipelines.kinds", "pipelines.kinds.common"}
        assert _pipeline_imports(module) <= allowed, name
    assert _pipeline_imports(kinds.ROOT / "pipelines" / "kinds" / "common.py") <= {
        "pipelines.running.jobs",
        "pipelines.kinds",
    }


def test_each_kind_hashes_every_library_module_its_runner_imports(tmp_path):
    # Run every kind's runner in one fresh interpreter at the smoke budget, noting the safenav
    # modules each one loads beyond those loaded before it; every kind's list contains the
    # training's, so each kind's new modules must be in its own list.
    script = f"""
import json, sys
from pathlib import Path
from pipelines import kinds, sweep
from pipelines.running import jobs
cache = Path("{tmp_path}/cache")
overrides = ["budget=smoke", "seed=0", "+scenario=noise", "detection=true", "learning=true", "kinds=[battery]",
             f"paths.cache={{cache}}", "tracking.uri=sqlite:///{tmp_path}/mlflow.db"]
specs = {{s.kind: s for s in sweep.plan(overrides, prepare=False).jobs}}
specs.update({{s.kind: s for s in sweep.plan([*overrides, "task=novelty_1d"], prepare=False).jobs}})
loaded = {{}}
for kind in sorted(kinds.registry(), key=lambda k: kinds.get(k).task != "navigation"):  # the 1-D study last
    before = {{m for m in sys.modules if m.startswith("safenav")}}
    jobs.execute(specs[kind])
    after = {{m for m in sys.modules if m.startswith("safenav")}}
    loaded[kind] = {{"new": sorted(after - before), "all": sorted(after)}}
print(json.dumps(loaded))
"""
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=kinds.ROOT)
    assert done.returncode == 0, done.stderr[-2000:]
    loaded = json.loads(done.stdout.splitlines()[-1])
    assert set(loaded) == set(kinds.registry())

    def names(modules):
        # safenav.env.sim -> "env/sim", a package -> its "__init__" ("env/__init__")
        found = set()
        for m in modules:
            path = m.removeprefix("safenav").lstrip(".").replace(".", "/")
            is_package = (kinds.ROOT / "safenav" / path / "__init__.py").exists()
            found.add(f"{path}/__init__".lstrip("/") if is_package else path)
        return found

    # Everything loaded up to the end of the training (planning included) is the training's code.
    # Everything loaded before a kind ran is the code of the kinds before it, all of which hash LIBRARY.
    # The one exception: safenav.agent.estimator.estimator_spec imports every named estimator to find the
    # name of one, so a named estimator the sweep does not run (not in SWEEP_ESTIMATORS, refused by the
    # planning) is imported for that lookup alone, and none of its code runs in a job.
    looked_up = {f"agent/estimators/{n}" for n in estimator_names() if n not in SWEEP_ESTIMATORS}
    assert names(loaded["session"]["all"]) <= set(kinds.get("session").library) | looked_up
    for kind, found in loaded.items():
        assert names(found["new"]) <= set(kinds.get(kind).library) | looked_up, (kind, found["new"])
    # The check sees the imports it is meant to see.
    assert {"training", "agent/ensemble", "env/sim"} <= names(loaded["session"]["all"])
    assert "env/render" in names(loaded["evaluate"]["new"]) and "battery" in names(loaded["battery"]["new"])
    assert "detection" in names(loaded["detect"]["new"]) | names(loaded["battery"]["new"])  # whichever runs first
    assert "regional_1d" in names(loaded["novelty_1d"]["new"])


@pytest.fixture
def fresh_code_version():
    kinds.code_version.cache_clear()  # it is computed once per process
    yield lambda: (kinds.code_version.cache_clear(), kinds.code_version("session"))[1]
    kinds.code_version.cache_clear()


def test_editing_a_driver_keeps_the_keys_and_editing_job_code_changes_them(tmp_path, monkeypatch, fresh_code_version):
    for folder in ("safenav", "pipelines"):
        shutil.copytree(kinds.ROOT / folder, tmp_path / folder, ignore=shutil.ignore_patterns("__pycache__"))
    real = fresh_code_version()
    monkeypatch.setattr(kinds, "ROOT", tmp_path)
    before = fresh_code_version()
    assert before == real  # the copy hashes like the checkout
    for name in (
        "pipelines/reproduce.py",
        "pipelines/running/reproduction.py",
        "pipelines/planning/studies.py",
        "pipelines/reporting/provenance.py",
        "pipelines/sweep.py",
        "pipelines/reporting/claims.py",
        "pipelines/running/jobs.py",
        "pipelines/planning/config.py",
        "pipelines/kinds/__init__.py",
        "pipelines/kinds/detect.py",
        "pipelines/reporting/outputs.py",
        "safenav/env/render.py",
        "safenav/detection.py",
    ):
        with (tmp_path / name).open("a") as f:
            f.write("\n# an edit that cannot change a training\n")
        assert fresh_code_version() == before, name
    for name in (
        "pipelines/kinds/session.py",
        "pipelines/kinds/common.py",
        "safenav/agent/mpc.py",
        "safenav/training.py",
    ):
        with (tmp_path / name).open("a") as f:
            f.write("\n# a job-code edit\n")
        assert fresh_code_version() != before, name
        before = fresh_code_version()


def _write(folder, text):
    folder.mkdir(exist_ok=True)
    (folder / "bad.yaml").write_text(text)
    return folder


GOOD = {
    "experiment": "x",
    "role": "paper",
    "sweep": ["model=aware"],
    "seeds": {"smoke": 2, "quick": 2, "paper": 2},
    "budget": {"smoke": [], "quick": [], "paper": []},
}


@pytest.mark.parametrize(
    "change, pattern",
    [
        ({"role": "demo"}, r"role 'demo' is not one of paper, investigation, diagnosis"),
        ({"seeds": {"smoke": 1, "quick": 2, "paper": 2}}, r"seeds\.smoke must be an integer >= 2 .*got 1"),
        ({"budget": {"smoke": []}}, r"budget must give a value for each budget \['paper', 'quick', 'smoke'\]"),
        ({"sweep": "model=aware"}, r"sweep and every budget entry must be lists of override strings"),
        ({"extra": 1}, r"a study has the keys \['budget', 'experiment', 'role', 'seeds', 'sweep'\] and optionally"),
    ],
)
def test_a_bad_study_file_is_refused_with_the_field(change, pattern, tmp_path):
    import yaml

    folder = _write(tmp_path / "studies", yaml.safe_dump({**GOOD, **change}))
    with pytest.raises(ConfigError, match=pattern):
        reproduce.load_study("bad", folder)
    with pytest.raises(ConfigError, match=r"no study 'nope' in .*; valid: bad"):
        reproduce.load_study("nope", folder)
