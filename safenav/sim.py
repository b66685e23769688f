"""The batched simulator core: many robot-pedestrian episodes stepped in lockstep.

Everything here works on arrays shaped ``(n_envs,)``; the single environment is
this core with ``n_envs = 1`` and the vector environment is the same core with
more rows, so both produce the same trajectories for the same seeds. A step
uses only additions, multiplications, divisions and square roots (headings are
carried as unit vectors), which numpy computes identically whatever the batch
size.

Physics of one step (``dt`` seconds), in this order:

1. the pedestrian policy picks the pedestrians' velocities from the state at
   time t (the RVO pedestrian sees the robot's current velocity);
2. the robot turns its heading by the chosen primitive's angle and drives
   ``robot_speed * dt`` along it (a unicycle at constant speed);
3. the pedestrian moves ``velocity * dt``; one within ``goal_tolerance`` of its
   goal has stopped;
4. collision if the centre distance is at most the sum of the radii; goal if the
   robot is within ``goal_tolerance`` of its goal (a collision in the same step wins).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from safenav.ops import ARRAY_OPS, SCALAR_OPS
from safenav.pedestrians import PedestrianPolicy, make_pedestrian_policy
from safenav.primitives import NUM_PRIMITIVES, PRIMITIVE_COS, PRIMITIVE_SIN

__all__ = [
    "OBS_DIM",
    "OBS_FIELDS",
    "RESET_OPTION_KEYS",
    "SCALAR_OPTION_KEYS",
    "VECTOR_OPTION_KEYS",
    "BatchState",
    "EnvConfig",
    "Simulator",
    "sample_episode",
    "validate_episode_options",
]

#: Observation layout, in the robot's frame (x forward along the heading, y to the left).
OBS_FIELDS: dict[str, slice] = {
    "pedestrian_position": slice(0, 2),  # m, pedestrian centre relative to the robot centre
    "pedestrian_velocity": slice(2, 4),  # m/s, the pedestrian's velocity (world velocity, rotated)
    "pedestrian_radius": slice(4, 5),  # m
    "goal_position": slice(5, 7),  # m, the robot's goal relative to the robot
}
OBS_DIM = 7
# Columns of the robot-frame x components of the three rotated vectors (y follows each).
_OBS_X = (0, 2, 5)


def _positive(name: str, value: float) -> None:
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")


def _range(name: str, value: tuple[float, float], lo: float, hi: float, unit: str) -> None:
    ok = (
        isinstance(value, tuple | list)
        and len(value) == 2
        and all(isinstance(v, int | float) and math.isfinite(v) for v in value)
        and lo <= value[0] <= value[1] <= hi
    )
    if not ok:
        raise ValueError(f"{name} must be a (low, high) pair with {lo} <= low <= high <= {hi} {unit}, got {value!r}")


@dataclass(frozen=True)
class EnvConfig:
    """Parameters of the pedestrian-avoidance environment.

    Defaults are the two-agent test case of gym-collision-avoidance (the paper's
    simulator; see DESIGN.md) where the paper is silent.

    Episode generation (each draw uses the environment's ``np_random``): the robot
    starts at the origin heading for a goal ``goal_distance`` away in a uniformly
    random direction. The paths cross at a point ``crossing_fraction`` of the way
    along the robot's path, at an angle ``crossing_angle`` (sign uniform) between
    the two directions of travel. The pedestrian starts ``d_p`` before the crossing
    point and its goal lies ``d_p`` beyond it, where ``d_p`` is the robot's distance
    to the crossing times ``ped_speed / robot_speed`` times ``timing_jitter``, so
    both would reach the crossing at about the same time. A static pedestrian
    stands on the crossing point.
    """

    robot_radius: float = 0.5  #: m
    robot_speed: float = 1.0  #: m/s
    pedestrian_radius: float = 0.5  #: m
    pedestrian_speed: float = 1.0  #: m/s, preferred (and maximum) speed
    dt: float = 0.1  #: s, the time step
    goal_tolerance: float = 0.2  #: m, goal reached within this distance
    #: truncation after this multiple of the straight-line time to the goal
    time_limit_factor: float = 2.0
    pedestrian: str = "rvo"  #: one of safenav.pedestrians.PEDESTRIAN_POLICIES
    pedestrian_kwargs: dict[str, Any] = field(default_factory=dict)
    goal_distance: tuple[float, float] = (4.0, 8.0)  #: m
    crossing_fraction: tuple[float, float] = (0.3, 0.7)
    crossing_angle: tuple[float, float] = (math.pi / 4, 3 * math.pi / 4)  #: rad, magnitude
    timing_jitter: tuple[float, float] = (0.8, 1.25)

    def __post_init__(self) -> None:
        for name in ("robot_radius", "robot_speed", "pedestrian_radius", "pedestrian_speed", "dt",
                     "goal_tolerance", "time_limit_factor"):  # fmt: skip
            _positive(name, getattr(self, name))
        _range("goal_distance", self.goal_distance, 1e-9, math.inf, "m")
        _range("crossing_fraction", self.crossing_fraction, 0.0, 1.0, "")
        _range("crossing_angle", self.crossing_angle, 0.0, math.pi, "rad")
        _range("timing_jitter", self.timing_jitter, 1e-9, math.inf, "")
        if not isinstance(self.pedestrian_kwargs, dict):
            raise ValueError(f"pedestrian_kwargs must be a dict, got {self.pedestrian_kwargs!r}")
        # Builds (and so validates) the policy now, before any episode runs.
        object.__setattr__(self, "_policy", make_pedestrian_policy(self.pedestrian, **self.pedestrian_kwargs))

    @property
    def policy(self) -> PedestrianPolicy:
        return self._policy  # type: ignore[attr-defined]

    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> EnvConfig:
        """Build from keyword arguments, naming the valid ones if one is unknown."""
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(kwargs) - names)
        if unknown:
            raise ValueError(f"unknown environment argument(s) {unknown}; valid: {sorted(names)}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in kwargs.items()})


# Per-episode quantities, the keys of an episode dict and of reset(options=...).
VECTOR_OPTION_KEYS = ("robot_position", "robot_goal", "pedestrian_position", "pedestrian_goal", "pedestrian_velocity")
SCALAR_OPTION_KEYS = ("robot_heading", "robot_radius", "pedestrian_radius", "pedestrian_speed")
#: Keys accepted by ``reset(options=...)``; unspecified ones keep the random draw.
RESET_OPTION_KEYS = VECTOR_OPTION_KEYS + SCALAR_OPTION_KEYS


def _lerp(bounds: tuple[float, float], u: float) -> float:
    return bounds[0] + (bounds[1] - bounds[0]) * u


def sample_episode(rng: np.random.Generator, config: EnvConfig) -> dict[str, Any]:
    """Draw one episode (see :class:`EnvConfig` for the distributions); positions are ``(x, y)`` tuples."""
    u = rng.random(6).tolist()  # one call: resets are on the vector env's hot path
    goal_dist = _lerp(config.goal_distance, u[0])
    direction = _lerp((-math.pi, math.pi), u[1])
    fraction = _lerp(config.crossing_fraction, u[2])
    angle = _lerp(config.crossing_angle, u[3]) * (1.0 if u[4] < 0.5 else -1.0)
    jitter = _lerp(config.timing_jitter, u[5])
    ux, uy = math.cos(direction), math.sin(direction)
    cross = (fraction * goal_dist * ux, fraction * goal_dist * uy)
    if config.pedestrian == "static":
        ped_start = ped_goal = cross
    else:
        ped_dist = fraction * goal_dist * config.pedestrian_speed / config.robot_speed * jitter
        px, py = ped_dist * math.cos(direction + angle), ped_dist * math.sin(direction + angle)
        ped_start, ped_goal = (cross[0] - px, cross[1] - py), (cross[0] + px, cross[1] + py)
    return {
        "robot_position": (0.0, 0.0),
        "robot_goal": (goal_dist * ux, goal_dist * uy),
        "robot_heading": direction,
        "pedestrian_position": ped_start,
        "pedestrian_goal": ped_goal,
        "pedestrian_velocity": (0.0, 0.0),
        "robot_radius": config.robot_radius,
        "pedestrian_radius": config.pedestrian_radius,
        "pedestrian_speed": config.pedestrian_speed,
    }


def validate_episode_options(options: Any) -> dict[str, Any]:
    """Check ``reset(options=...)`` and return it with arrays; raise ValueError naming the problem."""
    if options is None:
        return {}
    if not isinstance(options, dict):
        raise ValueError(f"reset options must be a dict with keys from {list(RESET_OPTION_KEYS)}, got {type(options).__name__}")
    unknown = sorted(set(options) - set(RESET_OPTION_KEYS))
    if unknown:
        raise ValueError(f"unknown reset option(s) {unknown}; valid keys: {list(RESET_OPTION_KEYS)}")
    out: dict[str, Any] = {}
    for key, value in options.items():
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"reset option {key!r} must be numeric, got {value!r}") from None
        shape = (2,) if key in VECTOR_OPTION_KEYS else ()
        if arr.shape != shape:
            raise ValueError(f"reset option {key!r} must have shape {shape}, got {arr.shape} ({value!r})")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"reset option {key!r} must be finite, got {value!r}")
        if key in ("robot_radius", "pedestrian_radius", "pedestrian_speed") and not arr > 0:
            raise ValueError(f"reset option {key!r} must be > 0, got {value!r}")
        out[key] = arr if shape else float(arr)
    if "robot_goal" in out or "robot_position" in out:
        if "robot_heading" not in out:
            out["_heading_to_goal"] = True
    return out


@dataclass
class BatchState:
    """The true state of the episodes: one field per quantity.

    In a batch each field is an array shaped ``(n_envs,)``; in the single
    environment each is a Python float (an int for the step counters).
    """

    robot_x: Any
    robot_y: Any
    heading_cos: Any
    heading_sin: Any
    goal_x: Any
    goal_y: Any
    ped_x: Any
    ped_y: Any
    ped_vx: Any
    ped_vy: Any
    ped_goal_x: Any
    ped_goal_y: Any
    robot_radius: Any
    robot_speed: Any
    ped_radius: Any
    ped_speed: Any
    steps: Any  # steps taken in the episode
    max_steps: Any  # truncation after this many steps

    @classmethod
    def zeros(cls, n: int | None) -> BatchState:
        """A batch of ``n`` zero states, or one scalar state for ``n=None``."""
        kw: dict[str, Any] = {f.name: 0.0 if n is None else np.zeros(n) for f in fields(cls)}
        kw["steps"] = 0 if n is None else np.zeros(n, dtype=np.int64)
        kw["max_steps"] = 1 if n is None else np.ones(n, dtype=np.int64)
        kw["heading_cos"] = 1.0 if n is None else np.ones(n)
        return cls(**kw)


# The order of the values _episode_row returns.
_ROW_FIELDS = (
    "robot_x", "robot_y", "goal_x", "goal_y", "heading_cos", "heading_sin",
    "ped_x", "ped_y", "ped_vx", "ped_vy", "ped_goal_x", "ped_goal_y",
    "robot_radius", "robot_speed", "ped_radius", "ped_speed", "max_steps",
)  # fmt: skip


class Simulator:
    """Episodes of one robot and one pedestrian, stepped together.

    ``n_envs`` rows of arrays, or, with ``n_envs=None``, one episode held in
    Python floats (the single environment's fast path; see :mod:`safenav.ops`).
    Both run the same kernels and produce bit-identical trajectories.

    The simulator owns no randomness: episodes come from :func:`sample_episode`
    with a generator the caller owns, so each row can have its own seed.
    """

    def __init__(self, config: EnvConfig, n_envs: int | None) -> None:
        if n_envs is not None and not (isinstance(n_envs, int) and n_envs >= 1):
            raise ValueError(f"n_envs must be a positive integer (or None for one scalar episode), got {n_envs!r}")
        self.config = config
        self.batched = n_envs is not None
        self.n_envs = n_envs if self.batched else 1
        self.ops = ARRAY_OPS if self.batched else SCALAR_OPS
        self.policy = config.policy
        self.state = BatchState.zeros(n_envs)
        # Rotations of the heading by each primitive, indexed by the action(s).
        self._turn_cos = PRIMITIVE_COS if self.batched else tuple(PRIMITIVE_COS.tolist())
        self._turn_sin = PRIMITIVE_SIN if self.batched else tuple(PRIMITIVE_SIN.tolist())

    def set_episode(self, index: int, episode: dict[str, Any], options: dict[str, Any] | None = None) -> None:
        """Start row ``index`` (ignored for a scalar simulator) on ``episode``, overridden by validated ``options``."""
        self.set_episodes([index], [{**episode, **options} if options else episode])

    def set_episodes(self, indices: list[int], episodes: list[dict[str, Any]]) -> None:
        """Start rows ``indices`` on ``episodes`` (dicts from :func:`sample_episode`, possibly overridden)."""
        rows = [self._episode_row(ep) for ep in episodes]
        s = self.state
        if not self.batched:
            for name, value in zip(_ROW_FIELDS, rows[0], strict=True):
                setattr(s, name, value)
            s.steps = 0
            return
        columns = np.array(rows, dtype=np.float64).T  # (fields, len(indices))
        idx = np.asarray(indices, dtype=np.int64)
        for name, column in zip(_ROW_FIELDS, columns, strict=True):
            getattr(s, name)[idx] = column
        s.steps[idx] = 0

    def _episode_row(self, episode: dict[str, Any]) -> tuple:
        cfg = self.config
        (rx, ry), (gx, gy) = episode["robot_position"], episode["robot_goal"]
        dist = math.hypot(gx - rx, gy - ry)
        if episode.get("_heading_to_goal") and dist > 0:
            heading = math.atan2(gy - ry, gx - rx)
        else:
            heading = float(episode["robot_heading"])
        (px, py), (vx, vy) = episode["pedestrian_position"], episode["pedestrian_velocity"]
        pgx, pgy = episode["pedestrian_goal"]
        max_steps = max(1, math.ceil(cfg.time_limit_factor * dist / cfg.robot_speed / cfg.dt - 1e-9))
        return tuple(float(v) for v in (
            rx, ry, gx, gy, math.cos(heading), math.sin(heading), px, py, vx, vy, pgx, pgy,
            episode["robot_radius"], cfg.robot_speed, episode["pedestrian_radius"], episode["pedestrian_speed"],
        )) + (max_steps,)  # fmt: skip

    def step(self, actions) -> tuple[Any, Any, Any]:
        """Advance every row by one step; return ``(collision, goal_reached, truncated)``.

        ``actions`` is an int array ``(n_envs,)`` (an int for a scalar simulator);
        the results are bool arrays (bools).
        """
        s, dt, ops = self.state, self.config.dt, self.ops
        tol_sq = self.config.goal_tolerance * self.config.goal_tolerance
        with ops.errstate():
            ped_vx, ped_vy = self.policy.velocities(s, dt, ops)
            # A pedestrian at its goal has finished and stands still.
            gx = s.ped_goal_x - s.ped_x
            gy = s.ped_goal_y - s.ped_y
            arrived = gx * gx + gy * gy <= tol_sq
            s.ped_vx = ops.where(arrived, 0.0, ped_vx)
            s.ped_vy = ops.where(arrived, 0.0, ped_vy)
            c, sn = self._turn_cos[actions], self._turn_sin[actions]
            hc = s.heading_cos * c - s.heading_sin * sn
            hs = s.heading_sin * c + s.heading_cos * sn
            # Rotating a unit vector by a unit rotation keeps its length to rounding (1e-13 after 1000 steps).
            s.heading_cos = hc
            s.heading_sin = hs
            stride = s.robot_speed * dt
            s.robot_x = s.robot_x + stride * s.heading_cos
            s.robot_y = s.robot_y + stride * s.heading_sin
            s.ped_x = s.ped_x + s.ped_vx * dt
            s.ped_y = s.ped_y + s.ped_vy * dt
            s.steps = s.steps + 1
            dx = s.ped_x - s.robot_x
            dy = s.ped_y - s.robot_y
            reach = s.robot_radius + s.ped_radius
            dist_sq = dx * dx + dy * dy
            collision = dist_sq <= reach * reach
            clear = dist_sq > reach * reach
            ex = s.goal_x - s.robot_x
            ey = s.goal_y - s.robot_y
            goal_dist_sq = ex * ex + ey * ey
            goal = (goal_dist_sq <= tol_sq) & clear
            truncated = (s.steps >= s.max_steps) & clear & (goal_dist_sq > tol_sq)
        return collision, goal, truncated

    def check_actions(self, actions: Any) -> np.ndarray:
        """Actions as an int array of shape ``(n_envs,)``; ValueError for anything else."""
        arr = np.asarray(actions)
        if arr.shape != (self.n_envs,) or not np.issubdtype(arr.dtype, np.integer):
            raise ValueError(f"actions must be {self.n_envs} integers in [0, {NUM_PRIMITIVES}), got {actions!r}")
        if arr.min() < 0 or arr.max() >= NUM_PRIMITIVES:
            raise ValueError(f"actions must lie in [0, {NUM_PRIMITIVES}), got {actions!r}")
        return arr

    def observe(self) -> np.ndarray:
        """Observations in each robot's frame (see :data:`OBS_FIELDS`), float32.

        ``(n_envs, OBS_DIM)`` for a batch, ``(OBS_DIM,)`` for a scalar simulator.
        """
        s = self.state
        c, sn = s.heading_cos, s.heading_sin
        # World vectors (pedestrian offset, pedestrian velocity, goal offset), rotated by -heading.
        xs = (s.ped_x - s.robot_x, s.ped_vx, s.goal_x - s.robot_x)
        ys = (s.ped_y - s.robot_y, s.ped_vy, s.goal_y - s.robot_y)
        if not self.batched:
            (ax, ay), (bx, by), (gx, gy) = ((c * x + sn * y, c * y - sn * x) for x, y in zip(xs, ys, strict=True))
            return np.array((ax, ay, bx, by, s.ped_radius, gx, gy), dtype=np.float32)
        obs = np.empty((self.n_envs, OBS_DIM), dtype=np.float32)
        for column, x, y in zip(_OBS_X, xs, ys, strict=True):
            obs[:, column] = c * x + sn * y
            obs[:, column + 1] = c * y - sn * x
        obs[:, 4] = s.ped_radius
        return obs

    def true_state(self, index: int | None = None) -> dict[str, Any]:
        """The true world-frame state as named arrays: all rows, or row ``index`` (a scalar simulator has one)."""
        s = self.state
        if not self.batched:
            def get(name):
                return getattr(s, name)
        elif index is None:
            def get(name):
                return getattr(s, name).copy()
        else:
            def get(name):
                return getattr(s, name)[index]

        def vec(x, y):
            return np.stack([get(x), get(y)], axis=-1) if self.batched and index is None else np.array([get(x), get(y)])

        speed = get("robot_speed")
        return {
            "robot_position": vec("robot_x", "robot_y"),
            "robot_heading": np.arctan2(get("heading_sin"), get("heading_cos")),
            "robot_velocity": vec("heading_cos", "heading_sin") * (speed[..., None] if np.ndim(speed) else speed),
            "robot_goal": vec("goal_x", "goal_y"),
            "robot_radius": get("robot_radius"),
            "pedestrian_position": vec("ped_x", "ped_y"),
            "pedestrian_velocity": vec("ped_vx", "ped_vy"),
            "pedestrian_goal": vec("ped_goal_x", "ped_goal_y"),
            "pedestrian_radius": get("ped_radius"),
            "time": get("steps") * self.config.dt,
        }
