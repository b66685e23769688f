from pathlib import Path

import numpy as np
import pytest


def store_args(tmp: Path) -> list[str]:
    """Overrides that keep a sweep's cache, store and results inside ``tmp``, at the smoke budget."""
    return [
        f"paths.cache={tmp / 'cache'}",
        f"paths.results={tmp / 'results'}",
        f"tracking.uri=sqlite:///{tmp / 'mlruns' / 'mlflow.db'}",
        f"tracking.artifact_root={tmp / 'mlruns' / 'artifacts'}",
        "progress=false",
        "budget=smoke",
    ]


def result_metrics(metrics: dict) -> dict:
    """A run's metrics without ``job/`` ones (the job's compute time), which measure the machine, not the result."""
    return {k: v for k, v in metrics.items() if not k.startswith("job/")}


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture(autouse=True)
def no_reference_times(tmp_path_factory, monkeypatch):
    """Plans in tests estimate from their own caches only, not from the committed reference times
    (results/benchmarks/job_times.json), so that what they print does not depend on that file;
    a test that wants reference times points ``progress.REFERENCE`` at its own file."""
    from pipelines.running import progress

    monkeypatch.setattr(progress, "REFERENCE", tmp_path_factory.getbasetemp() / "no-job-times.json")
