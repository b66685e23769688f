"""The crowd layouts of safenav.env.layouts: the square crossing's geometry, the mix, and the env's reset."""

from __future__ import annotations

import math

import numpy as np
import pytest

from safenav.env.environment import PedestrianAvoidanceVectorEnv
from safenav.env.layouts import SQUARE_WIDTH_PER_RADIUS, layout_options, square_crossing
from safenav.env.sim import CROWD_START_GAP, EnvConfig

CROWD = EnvConfig(num_pedestrians=5, pedestrian="labrvo", dt=0.2)


def _path_frame(goal: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lateral, along) coordinates of ``points`` about the midpoint of the robot's path (start at the origin)."""
    along = goal / np.linalg.norm(goal)
    lateral = np.array([-along[1], along[0]])
    rel = points - goal / 2
    return rel @ lateral, rel @ along


def test_square_crossing_geometry():
    rng = np.random.default_rng(0)
    half = SQUARE_WIDTH_PER_RADIUS * CROWD.start_circle_radius / 2
    clearance = 2 * CROWD.pedestrian_radius + CROWD_START_GAP
    for _ in range(200):
        angle = rng.uniform(-math.pi, math.pi)
        goal = rng.uniform(4, 8) * np.array([math.cos(angle), math.sin(angle)])
        starts, goals = square_crossing(rng, CROWD, tuple(goal))
        s_lat, s_along = _path_frame(goal, starts)
        g_lat, g_along = _path_frame(goal, goals)
        # every pedestrian crosses the robot's path: start and goal on opposite sides, inside the square
        assert np.all(s_lat * g_lat <= 0)
        assert np.all(np.abs(np.r_[s_lat, g_lat, s_along, g_along]) <= half + 1e-9)
        # starts clear of each other and of the robot's start and goal; goals clear of each other and of its goal
        for points, robot in ((starts, (np.zeros(2), goal)), (goals, (goal,))):
            gaps = np.linalg.norm(points[:, None] - points[None], axis=-1)[np.triu_indices(5, 1)]
            assert gaps.min() >= clearance
            for r in robot:
                assert np.linalg.norm(points - r, axis=1).min() >= CROWD.robot_radius + CROWD.pedestrian_radius + 0.2


def test_static_members_stand_clear_of_every_start_and_goal():
    mixed = EnvConfig(num_pedestrians=5, pedestrian=("labrvo", "static", "labrvo", "static", "static"), dt=0.2)
    rng = np.random.default_rng(3)
    for _ in range(300):
        goal = np.array([rng.uniform(4, 8), 0.0])
        starts, goals = square_crossing(rng, mixed, tuple(goal))
        assert np.array_equal(starts[[1, 3, 4]], goals[[1, 3, 4]])
        assert not np.array_equal(starts[0], goals[0])
        for j in (1, 3, 4):  # every other pedestrian's start and goal, and the robot's, keep their clearance
            others = np.concatenate([np.delete(starts, j, axis=0), np.delete(goals, j, axis=0)])
            assert np.linalg.norm(others - starts[j], axis=1).min() >= 2 * mixed.pedestrian_radius + CROWD_START_GAP
            robot_gap = np.linalg.norm(np.stack([np.zeros(2), goal]) - starts[j], axis=1).min()
            assert robot_gap >= mixed.robot_radius + mixed.pedestrian_radius + CROWD_START_GAP


def test_layout_options_are_seeded_mixed_and_accepted_by_the_env():
    options, square = layout_options(CROWD, 400, seed=7)
    again, square_again = layout_options(CROWD, 400, seed=7)
    assert np.array_equal(square, square_again)
    assert all(np.array_equal(options[k], again[k]) for k in options)
    assert 0.4 < square.mean() < 0.6
    other, _ = layout_options(CROWD, 400, seed=8)
    assert not np.array_equal(options["pedestrian_position"], other["pedestrian_position"])
    # circle crossings walk through the path's midpoint; square crossings do not
    mid = options["robot_goal"][:, None] / 2
    through = np.linalg.norm(options["pedestrian_position"] + options["pedestrian_goal"] - 2 * mid, axis=-1)
    assert np.allclose(through[~square], 0, atol=1e-9)
    assert np.all(through[square].max(axis=1) > 1e-3)
    # the vector env starts each sub-env on its episode
    env = PedestrianAvoidanceVectorEnv(400, **CROWD.to_kwargs())
    env.reset(seed=0, options=options)
    for i in (0, 1, 399):
        state = env.sim.true_state(i)
        assert np.allclose(state["pedestrian_position"], options["pedestrian_position"][i])
        assert np.allclose(state["robot_goal"], options["robot_goal"][i])
    assert layout_options(CROWD, 5, seed=1, square_share=0.0)[1].sum() == 0
    assert layout_options(CROWD, 5, seed=1, square_share=1.0)[1].all()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"config": EnvConfig(), "episodes": 5, "seed": 0}, "num_pedestrians must be at least 2, got 1"),
        ({"config": CROWD, "episodes": 0, "seed": 0}, "episodes must be an integer >= 1, got 0"),
        ({"config": CROWD, "episodes": 5, "seed": 0, "square_share": 1.5}, r"probability in \[0, 1\], got 1.5"),
    ],
)
def test_bad_layout_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        layout_options(**kwargs)


def test_too_small_a_square_is_refused_with_the_fix():
    tight = EnvConfig(num_pedestrians=40, pedestrian="labrvo", crowd_radius=1.0)
    with pytest.raises(ValueError, match="larger crowd_radius or fewer pedestrians"):
        square_crossing(np.random.default_rng(0), tight, (6.0, 0.0))


def test_a_crowd_session_trains_on_both_layouts_and_repeats():
    import torch

    from pipelines.crowd_common import CrowdSession, crowd_episodes, estimator_config, train_config

    config = train_config("aware", 2, 8, 2)

    def run():
        session = CrowdSession(3, CROWD, estimator_config("deepset", 5), config)
        batches = []
        while not session.finished:
            batches.append(session.collect())
            session.resample()
            session.fit()
        return session, batches

    first, batches = run()
    second, _ = run()
    a, b = first.ensemble.state_dict(), second.ensemble.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    # each cycle's first observation is its episodes' start in crowd_episodes, from that cycle's rollout seed
    for cycle, batch in enumerate(batches):
        options = crowd_episodes(CROWD, 8, first.env_seed + cycle * 8)
        env = PedestrianAvoidanceVectorEnv(8, **CROWD.to_kwargs())
        obs, _ = env.reset(seed=first.env_seed + cycle * 8, options=options)
        starts = batch.obs[np.r_[True, batch.episode[1:] != batch.episode[:-1]]]
        assert np.array_equal(starts, obs)
    squares = [layout_options(CROWD, 8, first.env_seed + cycle * 8)[1] for cycle in range(2)]
    assert 0 < np.concatenate(squares).sum() < 16  # both layouts among the 16 training episodes
    assert crowd_episodes(EnvConfig(), 8, 0) is None


@pytest.mark.parametrize("pedestrians", [2, 5])
def test_as_many_episodes_as_pedestrians_are_read_per_episode(pedestrians):
    # (episodes, N, 2) with episodes == N: the leading axis is still the episodes'
    config = EnvConfig(num_pedestrians=pedestrians, pedestrian="labrvo", dt=0.2)
    options, _ = layout_options(config, pedestrians, seed=4, square_share=0.5)
    env = PedestrianAvoidanceVectorEnv(pedestrians, **config.to_kwargs())
    env.reset(seed=0, options=options)
    for i in range(pedestrians):
        state = env.sim.true_state(i)
        assert np.allclose(state["pedestrian_position"], options["pedestrian_position"][i])
        assert np.isclose(state["robot_heading"], options["robot_heading"][i])


def test_no_episode_starts_the_robot_on_a_static_pedestrian():
    # a static member's walk in the square crossing can pass over the robot's start; it never stands there
    statics = EnvConfig(num_pedestrians=5, pedestrian=("labrvo",) * 3 + ("static",) * 2, dt=0.2)
    options, _ = layout_options(statics, 300, seed=0)
    gaps = np.linalg.norm(options["pedestrian_position"] - options["robot_position"][:, None], axis=-1)
    assert gaps.min() > statics.robot_radius + statics.pedestrian_radius
    PedestrianAvoidanceVectorEnv(300, **statics.to_kwargs()).reset(seed=0, options=options)  # check_start accepts
