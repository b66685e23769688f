"""Pedestrian policies: how the dynamic obstacle chooses its velocity each step.

A policy is called on the whole batch of episodes at once. It receives the
simulator's state (:class:`~safenav.sim.BatchState`) and returns the
pedestrians' new velocities ``(vx, vy)``. In a batch every field is an array
shaped ``(n_envs,)`` and ``ops`` is :data:`~safenav.ops.ARRAY_OPS`; in the single
environment every field is a Python float and ``ops`` is
:data:`~safenav.ops.SCALAR_OPS` (a policy that needs arrays can convert). The
simulator then moves the pedestrians by ``velocity * dt``. A pedestrian within
``goal_tolerance`` of its goal stops, whatever its policy.

Policies (Lütjens et al. 2019, Sec. IV-B: "RVO, GA3C-CADRL, or non-cooperative
or static"):

=================  ==============================================================
``rvo``            ORCA (RVO2) with the robot as its only neighbour: time horizon
                   5 s, radii inflated by 5 %, max speed = preferred speed, and a
                   preferred velocity pointing at its own goal (the defaults of
                   gym-collision-avoidance's RVO policy).
``noncooperative`` straight at its goal at its preferred speed, ignoring the robot.
``static``         does not move.
=================  ==============================================================

A learned policy (GA3C-CADRL) fits the same interface: subclass
:class:`PedestrianPolicy` and add it to :data:`PEDESTRIAN_POLICIES`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from safenav.ops import ARRAY_OPS, Ops
from safenav.orca import orca_velocity_one_neighbor

if TYPE_CHECKING:
    from safenav.sim import BatchState

__all__ = [
    "PEDESTRIAN_POLICIES",
    "NonCooperativePedestrian",
    "PedestrianPolicy",
    "RVOPedestrian",
    "StaticPedestrian",
    "make_pedestrian_policy",
]


class PedestrianPolicy:
    """Base class: maps the batched simulator state to pedestrian velocities."""

    name: ClassVar[str]

    def velocities(self, state: BatchState, dt: float, ops: Ops = ARRAY_OPS) -> tuple[Any, Any]:
        """New pedestrian velocities ``(vx, vy)`` in m/s, each shaped like the state's fields."""
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


def preferred_velocity(state: BatchState, dt: float, ops: Ops = ARRAY_OPS) -> tuple[Any, Any]:
    """Velocity at the preferred speed towards the pedestrian's goal, slowed so as not to overshoot it."""
    to_x = state.ped_goal_x - state.ped_x
    to_y = state.ped_goal_y - state.ped_y
    dist = ops.sqrt(to_x * to_x + to_y * to_y)
    with ops.errstate():
        scale = ops.where(dist > 0, ops.minimum(state.ped_speed, dist / dt) * ops.inv(dist), 0.0)
    return to_x * scale, to_y * scale


class NonCooperativePedestrian(PedestrianPolicy):
    """Drives straight to its goal at its preferred speed and ignores the robot."""

    name = "noncooperative"

    def velocities(self, state: BatchState, dt: float, ops: Ops = ARRAY_OPS) -> tuple[Any, Any]:
        return preferred_velocity(state, dt, ops)


class StaticPedestrian(PedestrianPolicy):
    """Stands still."""

    name = "static"

    def velocities(self, state: BatchState, dt: float, ops: Ops = ARRAY_OPS) -> tuple[Any, Any]:
        zero = state.ped_x * 0.0
        return zero, zero


class RVOPedestrian(PedestrianPolicy):
    """ORCA pedestrian that treats the robot as a reciprocating RVO agent.

    Args:
        time_horizon: ORCA time horizon (s). gym-collision-avoidance uses 5 s; a
            comment there says 1 s was used in the follow-up paper.
        radius_inflation: factor on both agents' radii inside ORCA (a safety margin).
    """

    name = "rvo"

    def __init__(self, time_horizon: float = 5.0, radius_inflation: float = 1.05) -> None:
        if not (np.isfinite(time_horizon) and time_horizon > 0):
            raise ValueError(f"time_horizon must be a positive number of seconds, got {time_horizon!r}")
        if not (np.isfinite(radius_inflation) and radius_inflation > 0):
            raise ValueError(f"radius_inflation must be > 0 (1.0 = none), got {radius_inflation!r}")
        self.time_horizon = float(time_horizon)
        self.radius_inflation = float(radius_inflation)

    def velocities(self, state: BatchState, dt: float, ops: Ops = ARRAY_OPS) -> tuple[Any, Any]:
        pref_x, pref_y = preferred_velocity(state, dt, ops)
        robot_vx = state.robot_speed * state.heading_cos
        robot_vy = state.robot_speed * state.heading_sin
        return orca_velocity_one_neighbor(
            state.ped_x, state.ped_y, state.ped_vx, state.ped_vy,
            state.ped_radius * self.radius_inflation, pref_x, pref_y, state.ped_speed,
            state.robot_x, state.robot_y, robot_vx, robot_vy,
            state.robot_radius * self.radius_inflation,
            self.time_horizon, dt, ops,
        )  # fmt: skip

    def __repr__(self) -> str:
        return f"RVOPedestrian(time_horizon={self.time_horizon}, radius_inflation={self.radius_inflation})"


#: Policy name -> class. The names are the values of the env's ``pedestrian`` argument.
PEDESTRIAN_POLICIES: dict[str, type[PedestrianPolicy]] = {
    cls.name: cls for cls in (RVOPedestrian, NonCooperativePedestrian, StaticPedestrian)
}


def make_pedestrian_policy(policy: str | PedestrianPolicy, **kwargs) -> PedestrianPolicy:
    """Build a policy from its name (keyword arguments go to its constructor) or pass one through."""
    if isinstance(policy, PedestrianPolicy):
        if kwargs:
            raise ValueError(f"pedestrian_kwargs {sorted(kwargs)} given with a ready policy {policy!r}")
        return policy
    if policy not in PEDESTRIAN_POLICIES:
        raise ValueError(
            f"unknown pedestrian policy {policy!r}; valid choices: {sorted(PEDESTRIAN_POLICIES)}"
        )
    try:
        return PEDESTRIAN_POLICIES[policy](**kwargs)
    except TypeError as err:
        raise ValueError(f"bad arguments for pedestrian policy {policy!r}: {err}") from None
