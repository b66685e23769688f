"""Crowd layouts beyond the environment's own circle crossing, as reset options of the vector env.

A crowd of :class:`~safenav.env.sim.EnvConfig` (``num_pedestrians`` N > 1) starts in CrowdNav's circle crossing
around the midpoint of the robot's start and goal. :func:`layout_options` draws whole episodes instead, each in
the circle crossing or in CrowdNav's **square crossing** carried into the environment's geometry:

- the robot's start, goal and heading are :func:`~safenav.env.sim.sample_episode`'s (start at the origin, goal
  4-8 m away in a uniform direction);
- the square is centred on the midpoint of the robot's start and goal and aligned with its path, of width
  :data:`SQUARE_WIDTH_PER_RADIUS` times the crowd's start circle (CrowdNav: a 10 m square around a 4 m circle);
- each pedestrian starts on a uniformly drawn side of the robot's path (the lateral coordinate uniform in that
  half of the square, the coordinate along the path uniform over the square) and has its goal uniform in the
  other half, so it crosses the robot's path;
- a start is drawn again while it lies within the two radii plus 0.2 m of the robot's start or goal or of an
  earlier pedestrian's start, a goal likewise against the robot's goal and the earlier goals (CrowdNav's rule,
  with the robot's goal added: the environment's robot can meet a pedestrian standing there);
- a static pedestrian stands at a uniform point of the walk it would have taken, as in the circle crossing; its
  start, goal and point are drawn again until the point keeps the same clearance from the robot's start and
  goal and from every earlier pedestrian's start and goal (it stands at both). No pedestrian then starts on
  the robot, in either layout (the circle crossing's draw checks its static point the same way).

The options fix every episode's robot and pedestrians, so the environment's own draw is overridden; the same
``(config, episodes, seed, square_share)`` gives the same episodes, whatever drives them.
"""

from __future__ import annotations

import math

import numpy as np

from safenav.env.sim import CROWD_START_GAP, EnvConfig, sample_episode

__all__ = ["LAYOUTS", "SQUARE_WIDTH_PER_RADIUS", "layout_options", "square_crossing"]

LAYOUTS = ("circle", "square")
#: The square's width over the start circle's radius: CrowdNav's 10 m square beside its 4 m circle.
SQUARE_WIDTH_PER_RADIUS = 2.5
_TRIES = 1000
#: The keys :func:`layout_options` fixes (radius and speed stay the config's).
KEYS = (
    "robot_position",
    "robot_goal",
    "robot_heading",
    "pedestrian_position",
    "pedestrian_goal",
    "pedestrian_velocity",
)


def _names(config: EnvConfig) -> tuple[str, ...]:
    n = config.num_pedestrians
    return config.pedestrian if isinstance(config.pedestrian, tuple) else (config.pedestrian,) * n


def square_crossing(
    rng: np.random.Generator, config: EnvConfig, robot_goal: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray]:
    """A crowd's ``(starts, goals)``, each ``(N, 2)``, in the square crossing of the module docstring (the robot
    starts at the origin)."""
    n, radius, robot_radius = config.num_pedestrians, config.pedestrian_radius, config.robot_radius
    goal = np.asarray(robot_goal, dtype=np.float64)
    length = math.hypot(*goal)
    along = goal / length
    lateral = np.array([-along[1], along[0]])
    centre, width = goal / 2, SQUARE_WIDTH_PER_RADIUS * config.start_circle_radius
    clearance = radius + CROWD_START_GAP

    def point(side: float, u: np.ndarray) -> np.ndarray:
        return centre + lateral * (u[0] * width / 2 * side) + along * ((u[1] - 0.5) * width)

    def clear(p: np.ndarray, taken: list[tuple[np.ndarray, float]]) -> bool:
        return all(math.hypot(*(p - q)) >= clearance + r for q, r in taken)

    def too_crowded(what: str) -> ValueError:
        return ValueError(
            f"could not place the {what} of {n} pedestrians of radius {radius:g} m in a square of width "
            f"{width:g} m in {_TRIES} draws each: use a larger crowd_radius or fewer pedestrians"
        )

    def draw(side: float, taken: list[tuple[np.ndarray, float]], what: str) -> np.ndarray:
        for _ in range(_TRIES):
            p = point(side, rng.random(2))
            if clear(p, taken):
                return p
        raise too_crowded(what)

    starts_taken = [(np.zeros(2), robot_radius), (goal, robot_radius)]
    goals_taken = [(goal, robot_radius)]
    starts, goals = np.empty((n, 2)), np.empty((n, 2))
    for j, name in enumerate(_names(config)):
        side = -1.0 if rng.random() > 0.5 else 1.0
        if name == "static":  # stands somewhere on the walk it would have taken, clear of every start and goal
            for _ in range(_TRIES):
                start, end = draw(side, starts_taken, "starts"), draw(-side, goals_taken, "goals")
                start = end = start + rng.random() * (end - start)
                if clear(start, starts_taken) and clear(start, goals_taken):
                    break
            else:
                raise too_crowded("static members")
        else:
            start = draw(side, starts_taken, "starts")
            end = draw(-side, goals_taken, "goals")
        starts[j], goals[j] = start, end
        starts_taken.append((start, radius))
        goals_taken.append((end, radius))
    return starts, goals


def layout_options(
    config: EnvConfig, episodes: int, seed: int, square_share: float = 0.5
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Reset options of a vector env of ``episodes`` sub-envs, and which episodes are square crossings
    (``(episodes,)`` bool): every episode drawn whole, in the square crossing with probability ``square_share``
    and else in the environment's circle crossing (module docstring), from ``SeedSequence([seed, 0x1A7])``
    alone."""
    if config.num_pedestrians < 2:
        raise ValueError(f"a layout places a crowd: num_pedestrians must be at least 2, got {config.num_pedestrians}")
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be an integer >= 1, got {episodes!r}")
    if isinstance(square_share, bool) or not 0.0 <= float(square_share) <= 1.0:
        raise ValueError(f"square_share must be a probability in [0, 1], got {square_share!r}")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x1A7]))
    drawn: dict[str, list] = {k: [] for k in KEYS}
    squares = np.zeros(episodes, dtype=bool)
    for i in range(episodes):
        square = squares[i] = rng.random() < square_share
        episode = sample_episode(rng, config)
        if square:
            episode["pedestrian_position"], episode["pedestrian_goal"] = square_crossing(
                rng, config, episode["robot_goal"]
            )
        for key in KEYS:
            drawn[key].append(np.asarray(episode[key], dtype=np.float64))
    return {key: np.stack(values) for key, values in drawn.items()}, squares
