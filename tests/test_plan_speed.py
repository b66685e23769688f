"""The fast plan (each distinct choice of config groups composed once, the rest derived) plans exactly the jobs of
the one-by-one plan (every combination composed on its own): the same keys, labels and resolved configs for every
study of conf/studies/ at the smoke budget, the same configs, and the same errors. Nothing here is timed
(benchmarks/plan.py measures the speed)."""

from __future__ import annotations

import argparse
import json

import pytest
from omegaconf import OmegaConf

from pipelines import reproduce, sweep
from pipelines.planning import plan as planning
from pipelines.planning.config import ConfigError, build_job, build_jobs, compose_config
from pipelines.planning.studies import load_all
from pipelines.running import reproduction


def store(tmp_path) -> list[str]:
    """Extra overrides of every study (reproduce's trailing ``key=value`` arguments): outputs inside tmp_path."""
    return [
        f"paths.cache={tmp_path / 'cache'}",
        f"paths.results={tmp_path / 'results'}",
        f"tracking.uri=sqlite:///{tmp_path / 'mlruns' / 'mlflow.db'}",
        f"tracking.artifact_root={tmp_path / 'mlruns' / 'artifacts'}",
    ]


def smoke_overrides(name: str, tmp_path) -> list[str]:
    """A study's sweep overrides at the smoke budget, as reproduce builds them."""
    study = reproduce.load_study(name)
    return study.overrides("smoke", study.seeds["smoke"], -1, store(tmp_path))


def assert_same_plan(fast: sweep.Plan, slow: sweep.Plan) -> None:
    assert fast.fast and not slow.fast  # the fast path was taken (it did not fall back)
    assert fast.rows == slow.rows and fast.settings == slow.settings
    assert list(fast.by_kind) == list(slow.by_kind)
    for kind, specs in slow.by_kind.items():
        assert [s.key for s in fast.by_kind[kind]] == [s.key for s in specs], kind
        assert [s.label for s in fast.by_kind[kind]] == [s.label for s in specs], kind
        assert fast.by_kind[kind] == specs, kind  # job, key_inputs config, upstream keys, code, cache folder
        for mine, theirs in zip(fast.by_kind[kind], specs, strict=True):
            assert json.dumps(mine.resolved) == json.dumps(theirs.resolved), mine.label  # keys in the same order too


@pytest.mark.parametrize("name", reproduce.STUDY_NAMES)
def test_the_fast_plan_of_every_study_equals_the_one_by_one_plan(name, tmp_path, monkeypatch):
    overrides = smoke_overrides(name, tmp_path)
    with monkeypatch.context() as one_by_one:  # every combination built by build_job too, none from another seed's
        one_by_one.setattr(planning, "build_jobs", lambda: lambda cfg, resolved: build_job(cfg))
        slow = sweep.plan(overrides, prepare=False, fast=False)
    with sweep.shared_composition():  # as reproduce plans its studies
        fast = sweep.plan(overrides, prepare=False)
    assert_same_plan(fast, slow)
    assert_same_plan(sweep.plan(overrides, prepare=False), slow)  # and with a composer of its own
    assert not (tmp_path / "cache").exists()


@pytest.mark.parametrize(
    "name",
    [
        "table1",  # the scenarios, merged last into each model's config
        "diagnosis_budget",  # +scenario=all before +setting=base: the setting's files come after the scenario's
        "local_minima",  # no scenario: the training distribution's, added after composing
        "novelty_1d",  # the 1-D task: no scenario
    ],
)
def test_the_fast_configs_equal_the_composed_ones(name, tmp_path):
    combos = sweep.expand_overrides(smoke_overrides(name, tmp_path))
    slow = {
        index: (OmegaConf.to_yaml(cfg), OmegaConf.is_struct(cfg))
        for index, cfg, _ in planning._composed_one_by_one(combos)
    }
    fast = {}
    for index, cfg, resolved in planning._Composer().configs(combos):
        assert resolved == OmegaConf.to_container(cfg)
        fast[index] = (OmegaConf.to_yaml(cfg), OmegaConf.is_struct(cfg))  # read now: the config is shared
    assert fast == slow


def test_compose_config_inside_a_shared_composition_gives_the_same_config(tmp_path):
    cases = [
        ["+scenario=clean"],
        smoke_overrides("table1", tmp_path)[:1] + ["+scenario=noise", "seed=3", "model=unaware"],
        ["+setting=chosen", "+scenario=behaviour_ga3c", "seed=7", "study=elsewhere", *store(tmp_path)],
        ["task=novelty_1d", "novelty_1d.steps=5"],
    ]
    outside = [OmegaConf.to_yaml(compose_config(overrides)) for overrides in cases]
    with sweep.shared_composition():
        inside = [OmegaConf.to_yaml(compose_config(overrides)) for overrides in cases]
        with pytest.raises(ConfigError, match="Valid options for 'model'"):
            compose_config(["model=nosuch"])  # refused: compose_config says why, as always
    assert inside == outside


@pytest.mark.parametrize(
    "bad, message",
    [
        ("seed=0,-1", "seed must be an integer >= 0, got -1"),
        ("model=aware,nosuch", "Could not find 'model/nosuch'"),
        ("budget.eval_episodes=3,0", "budget.eval_episodes must be an integer >= 1, got 0"),
    ],
)
def test_a_refused_combination_gives_the_one_by_one_error(bad, message, tmp_path):
    overrides = ["budget=smoke", "+scenario=clean,noise", bad, *store(tmp_path)]
    errors = []
    for fast in (True, False):
        with pytest.raises(ConfigError, match=message) as err:
            sweep.plan(overrides, prepare=False, fast=fast)
        errors.append(str(err.value))
    assert errors[0] == errors[1]


def test_what_the_fast_path_cannot_derive_is_composed_one_by_one(tmp_path):
    overrides = ["budget=smoke", "+scenario=clean", "seed=0,1", "hydra.job.chdir=false", *store(tmp_path)]
    checked = sweep.plan(overrides, prepare=False)
    assert not checked.fast  # a Hydra override: the fast path composes no Hydra node
    assert [s.key for s in checked.jobs] == [s.key for s in sweep.plan(overrides, prepare=False, fast=False).jobs]


def test_reproduce_plans_its_studies_inside_one_shared_composition(tmp_path, monkeypatch):
    composers = []
    one_by_one = sweep.plan

    def recording(overrides, **kwargs):
        composers.append(planning._SHARED.get())
        return one_by_one(overrides, **kwargs)

    monkeypatch.setattr(sweep, "plan", recording)
    args = argparse.Namespace(
        budget="smoke", seeds=None, n_jobs=-1, out=tmp_path / "results", overrides=store(tmp_path)
    )
    planned = reproduction.plan_studies(args, load_all(("table1", "local_minima", "novelty_1d")))
    assert len(composers) == 3 and composers[0] is not None
    assert all(composer is composers[0] for composer in composers)  # one composer for all, not one each
    for one in planned.values():
        slow = one_by_one(one.overrides, prepare=False, fast=False)
        assert one.plan.fast and [s.key for s in one.plan.jobs] == [s.key for s in slow.jobs]


def test_a_job_built_for_another_seed_is_the_job_of_its_own_seed():
    built: dict = {}
    build = build_jobs(built)
    configs = [compose_config(["+scenario=noise", f"seed={seed}"]) for seed in (0, 7)]
    other = compose_config(["+scenario=noise", "seed=7", "model=unaware"])
    jobs = [build(cfg, OmegaConf.to_container(cfg)) for cfg in (*configs, other)]
    assert jobs == [build_job(cfg) for cfg in (*configs, other)]
    assert len(built) == 2 and jobs[1].env is jobs[0].env  # seed 7's job was seed 0's, not built again
    assert jobs[2].env is not jobs[0].env
    bad = compose_config(["+scenario=noise", "seed=0"])
    bad.seed = -1  # the seed is still checked when the rest of the job comes from another seed's
    with pytest.raises(ConfigError, match="seed"):
        build(bad, OmegaConf.to_container(bad))
