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


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
