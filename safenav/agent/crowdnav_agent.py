"""The paper's agent as a robot of CrowdNav's protocol (:func:`safenav.env.crowdnav.run_cases`).

:class:`EnsembleRobot` wraps an :class:`~safenav.agent.policy.EnsembleAgent` (the MPC over a crowd estimator)
as a :class:`~safenav.env.crowdnav.RobotPolicy`. Each step it builds the observation the project's environment
gives a crowd (:data:`~safenav.env.sim.SLOT_FIELDS`, :func:`crowd_observations`): every human's position
relative to the robot and velocity, rotated into the robot's frame, its radius and a presence flag, nearest
first (centre distance; ties keep the human order), then the goal in the robot's frame. The agent picks a
primitive, which turns the heading by its angle, and the robot drives at its preferred speed along the new
heading: the project's unicycle, as :class:`~safenav.agent.robot_policies.PrimitiveGoalSeeker` drives.

The protocol's own geometry stays: its time step (0.25 s), radii (0.3 m) and CrowdNav's ORCA humans. A model
trained in the project's environment meets them here for the first time; the agent's goal cost uses the
protocol's time step.
"""

from __future__ import annotations

import numpy as np

from safenav.agent.policy import EnsembleAgent
from safenav.env.crowdnav import CrowdState, RobotAction, RobotPolicy
from safenav.env.primitives import PRIMITIVE_ANGLES
from safenav.env.sim import obs_dim

__all__ = ["EnsembleRobot", "crowd_observations"]


def crowd_observations(state: CrowdState) -> np.ndarray:
    """The project's crowd observation ``(episodes, 6 N + 2)`` float32 of every episode of ``state``."""
    e, n = state.num_episodes, state.scenario.num_humans
    c, s = np.cos(state.robot_heading)[:, None], np.sin(state.robot_heading)[:, None]

    def robot_frame(v: np.ndarray) -> np.ndarray:  # world vectors (e, k, 2) rotated by -heading
        return np.stack([c * v[..., 0] + s * v[..., 1], c * v[..., 1] - s * v[..., 0]], axis=-1)

    rel = state.human_position - state.robot_position[:, None]
    order = np.argsort(rel[..., 0] ** 2 + rel[..., 1] ** 2, axis=1, kind="stable")  # nearest first
    pick = np.arange(e)[:, None], order
    slots = np.empty((e, n, 6))
    slots[..., 0:2] = robot_frame(rel[pick])
    slots[..., 2:4] = robot_frame(state.human_velocity[pick])
    slots[..., 4] = state.scenario.human_radius
    slots[..., 5] = 1.0
    goal = robot_frame((state.robot_goal - state.robot_position)[:, None])[:, 0]
    return np.concatenate([slots.reshape(e, 6 * n), goal], axis=1).astype(np.float32)


class EnsembleRobot(RobotPolicy):
    """The paper's agent driving CrowdNav's robot (module docstring).

    Args:
        agent: an :class:`EnsembleAgent` over an estimator of ``6 N + 2`` floats, N the scenario's humans, with
            one row per case (its ``num_envs``) and the protocol's ``dt``.
        name: the policy's name in tables.
    """

    def __init__(self, agent: EnsembleAgent, name: str = "ensemble") -> None:
        if not isinstance(agent, EnsembleAgent):
            raise TypeError(f"agent must be an EnsembleAgent, got {type(agent).__name__}")
        self.agent, self.name = agent, name

    def reset(self, state: CrowdState) -> None:
        cfg = self.agent.ensemble.config
        rows = self.agent.history.shape[0]
        if cfg.obs_dim != obs_dim(state.scenario.num_humans) or rows != state.num_episodes:
            raise ValueError(
                f"the agent takes {cfg.obs_dim} floats for {rows} episodes; the scenario has "
                f"{state.scenario.num_humans} humans ({obs_dim(state.scenario.num_humans)} floats) and "
                f"{state.num_episodes} cases"
            )
        self.agent.reset()

    def act(self, state: CrowdState) -> RobotAction:
        obs = crowd_observations(state)
        rows = np.flatnonzero(state.active)
        heading = state.robot_heading.copy()
        if len(rows):
            chosen, _ = self.agent.act(obs[rows], rows)
            self.agent.record(obs[rows], chosen, rows)
            heading[rows] += PRIMITIVE_ANGLES[chosen]
        speed = state.scenario.robot_v_pref
        return RobotAction(speed * np.stack([np.cos(heading), np.sin(heading)], axis=1), heading)

    def __repr__(self) -> str:
        return f"EnsembleRobot({self.name!r})"
