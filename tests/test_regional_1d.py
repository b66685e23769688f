"""The 1-D regional-novelty experiment."""

import math

import numpy as np
import pytest

from safenav.regional_1d import Geometry, collision_label, make_dataset, train_mlp_ensemble


def test_collision_label_geometry():
    g = Geometry()  # obstacle 2 m away, radii sum 1 m: collisions within asin(0.5) = 30 degrees
    assert collision_label(np.array([0.0]), np.array([0.0]), g)[0] == 1.0
    assert collision_label(np.array([math.radians(29)]), np.array([0.0]), g)[0] == 1.0
    assert collision_label(np.array([math.radians(31)]), np.array([0.0]), g)[0] == 0.0
    assert collision_label(np.array([math.radians(-80)]), np.array([math.radians(80)]), g)[0] == 0.0


def test_dataset_sides_and_bad_side():
    x, y = make_dataset(1000, np.random.default_rng(0), "right")
    assert x.shape == (1000, 2) and (x[:, 1] >= 0).all() and 0.1 < y.mean() < 0.5
    x, _ = make_dataset(1000, np.random.default_rng(0), "left")
    assert (x[:, 1] <= 0).all()
    with pytest.raises(ValueError, match="unknown side 'up'"):
        make_dataset(10, np.random.default_rng(0), "up")


def test_novel_side_is_more_uncertain():
    import torch

    torch.set_num_threads(1)
    x, y = make_dataset(2000, np.random.default_rng(0), "right")
    model = train_mlp_ensemble(x, y, seed=0, steps=400)
    variance = {}
    for side in ("right", "left"):
        xs, ys = make_dataset(2000, np.random.default_rng(1), side)
        mean, var = model.mean_and_variance(xs, 20, torch.Generator().manual_seed(0))
        variance[side] = var.mean()
        if side == "right":
            assert ((mean > 0.5) == (ys > 0.5)).mean() > 0.9  # it learned the training side
    assert variance["left"] > 2 * variance["right"]
