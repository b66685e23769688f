"""What the crowd commands share, and what their numbers depend on beside the library.

:mod:`pipelines.crowd_designs` (the design, chosen on tuning seeds) and :mod:`pipelines.crowd_study` (the held-out
study) train and drive the crowd agent with these: the chosen settings as library values, each design's estimator
config, the sessions' training config, the seeded agent and the goal-seeker they drive, and the crowd's corrupted
episodes and fixed-state detection. The crowd study keys its cached sessions by this file and the library, not by
the commands' argument handling.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from safenav.agent.baselines import goal_seeking_action
from safenav.agent.ensemble import EnsembleConfig
from safenav.agent.estimators.deepset import DeepSetConfig
from safenav.agent.estimators.pairwise import PairwiseEstimator
from safenav.agent.mpc import CostWeights
from safenav.agent.policy import EnsembleAgent
from safenav.detection import DetectionResult, summed_variance
from safenav.env.layouts import layout_options
from safenav.env.novelty import NOVEL_CONDITIONS, ObservationCorruption, corrupt_observations
from safenav.env.sim import SLOT_WIDTH, EnvConfig, obs_dim
from safenav.training import EpisodeBatch, Session, SessionResult, TrainConfig, rollout

DESIGNS = ("pairwise", "flat", "deepset")
MODELS = ("aware", "unaware")
CONDITIONS = tuple(NOVEL_CONDITIONS)
NOVEL = tuple(c for c in CONDITIONS if c != "clean")
#: The chosen settings (conf/setting/chosen.yaml) as library values.
PEDESTRIAN, DT, LABEL, LAMBDA_START, LAMBDA_END = "labrvo", 0.2, "horizon", -500.0, 200.0
#: The share of a crowd's episodes, in training and in evaluation, drawn in the square crossing
#: (:mod:`safenav.env.layouts`); the others are the environment's circle crossing.
SQUARE_SHARE = 0.5


def env_config(num_pedestrians: int) -> EnvConfig:
    return EnvConfig(num_pedestrians=num_pedestrians, pedestrian=PEDESTRIAN, dt=DT)


def estimator_config(design: str, num_pedestrians: int):
    """The config a design's session trains (None: the default LSTM ensemble with one pedestrian)."""
    if design == "pairwise":
        return None
    if design == "flat":
        return EnsembleConfig(obs_dim=obs_dim(num_pedestrians))
    return DeepSetConfig(obs_dim=obs_dim(num_pedestrians))


def train_config(model: str, cycles: int, episodes: int, steps: int) -> TrainConfig:
    start, end = (LAMBDA_START, LAMBDA_END) if model == "aware" else (0.0, 0.0)
    return TrainConfig(
        num_cycles=cycles,
        episodes_per_cycle=episodes,
        train_steps_per_cycle=steps,
        label=LABEL,
        lambda_var_start=start,
        lambda_var_end=end,
    )


def crowd_episodes(config: EnvConfig, episodes: int, seed: int) -> dict[str, np.ndarray] | None:
    """The reset options of ``episodes`` crowd episodes, circle and square crossings (:data:`SQUARE_SHARE`), drawn
    from ``seed`` alone; None for one pedestrian, whose episodes are the environment's own."""
    if config.num_pedestrians < 2:
        return None
    return layout_options(config, episodes, seed, SQUARE_SHARE)[0]


class CrowdSession(Session):
    """The observe-act-train session (:class:`~safenav.training.Session`) whose episodes are
    :func:`crowd_episodes`: each cycle's from the seed that cycle's rollout runs with (so it takes no fixed
    ``episode_options``)."""

    def __init__(
        self,
        seed: int,
        env_config: EnvConfig | None = None,
        ensemble_config=None,
        config: TrainConfig | None = None,
    ) -> None:
        super().__init__(seed, env_config, ensemble_config, config)

    def collect(self) -> EpisodeBatch:
        episodes = self.config.episodes_per_cycle
        self.episode_options = crowd_episodes(self.env_config, episodes, self.env_seed + self.cycle * episodes)
        return super().collect()


def train_crowd_session(seed: int, env: EnvConfig, estimator, config: TrainConfig) -> SessionResult:
    """:func:`~safenav.training.train_session` on :func:`crowd_episodes` (one pedestrian: the same session)."""
    session = CrowdSession(seed, env, estimator, config)
    while not session.finished:
        session.run_cycle()
    return session.result()


def crowd_rollout(agent, env: EnvConfig, episodes: int, seed: int, corruption=None) -> EpisodeBatch:
    """:func:`~safenav.training.rollout` of :func:`crowd_episodes` (the same episodes for every agent)."""
    return rollout(agent, env, episodes, seed=seed, corruption=corruption, options=crowd_episodes(env, episodes, seed))


def seeded_agent(
    estimator, weights: CostWeights, episodes: int, seed: int, robot_speed: float, dt: float
) -> EnsembleAgent:
    """An agent for ``episodes`` parallel episodes, its dropout masks drawn from ``seed``."""
    return EnsembleAgent(
        estimator,
        weights,
        episodes,
        robot_speed=robot_speed,
        dt=dt,
        generator=torch.Generator().manual_seed(seed),
    )


class GoalSeeker:
    """The goal-seeker driving; the estimator still judges its steps (for the variance column)."""

    def __init__(self, agent: EnsembleAgent) -> None:
        self.agent, self.weights = agent, agent.weights

    def reset(self, rows=None) -> None:
        self.agent.reset(rows)

    def act(self, obs, rows=None):
        _, diagnostics = self.agent.act(obs, rows)
        return goal_seeking_action(obs), diagnostics

    def record(self, obs, actions, rows=None) -> None:
        self.agent.record(obs, actions, rows)


def crowd_estimator(session: dict[str, Any], crowd: int):
    from safenav.agent.estimator import build_estimator

    estimator = build_estimator(session["config"])
    estimator.load_state_dict(session["state"])
    estimator.eval()
    return PairwiseEstimator.wrap(estimator, crowd) if session["design"] == "pairwise" else estimator


def corrupt_crowd_episodes(
    obs: np.ndarray, episode: np.ndarray, corruption: ObservationCorruption, rng: np.random.Generator
) -> np.ndarray:
    """A crowd's ``obs`` (grouped by episode, in time order) as the corrupted sensor delivers it, step by step.

    :func:`safenav.detection.corrupt_episodes` keeps one pedestrian's held fields (5 floats); a crowd's held
    fields are its slots, so this walks the steps with :func:`~safenav.env.novelty.corrupt_observations`'s own.
    """
    starts = np.flatnonzero(np.r_[True, episode[1:] != episode[:-1]])
    position = np.arange(len(episode)) - np.repeat(starts, np.diff(np.r_[starts, len(episode)]))
    _, index = np.unique(episode, return_inverse=True)
    out, held = np.empty_like(obs), None
    for t in range(int(position.max()) + 1):
        rows = np.flatnonzero(position == t)
        previous = None if held is None else held[index[rows]]
        out[rows], fields = corrupt_observations(obs[rows], corruption, rng, previous)
        if held is None:
            held = np.zeros((index.max() + 1, fields.shape[1]), dtype=np.float32)
        held[index[rows]] = fields
    return out


def corrupt_nearest(obs: np.ndarray, corruption: ObservationCorruption, rng: np.random.Generator) -> np.ndarray:
    """``obs`` with only the nearest pedestrian's slot corrupted (each slot is drawn on its own, so slot 0 of a
    whole-crowd corruption is one slot's draw)."""
    corrupted, _ = corrupt_observations(obs, corruption, rng)
    out = np.array(obs, dtype=np.float32, copy=True)
    out[:, :SLOT_WIDTH] = corrupted[:, :SLOT_WIDTH]
    return out


#: The paper's four conditions on every pedestrian's slot: name -> (corruption, scope).
EVERY_SLOT = {c: (NOVEL_CONDITIONS[c], "all") for c in NOVEL}


def crowd_fixed_state(
    estimator,
    clean: EpisodeBatch,
    seed: int,
    conditions: dict[str, tuple[ObservationCorruption, str]] = EVERY_SLOT,
) -> dict[str, DetectionResult]:
    """:func:`safenav.detection.fixed_state_detection` for a crowd: each condition's summed variances on the clean
    states and the same states corrupted, with the same dropout masks. A condition's scope is ``all`` (every
    slot, step by step with the held fields) or ``nearest`` (:func:`corrupt_nearest`: no memory, so the steps
    can be drawn at once); condition i draws from ``SeedSequence([seed, i])``."""

    def variances(observed: np.ndarray) -> np.ndarray:
        generator = torch.Generator().manual_seed(seed)
        return summed_variance(estimator, observed, clean.actions, clean.episode, generator)

    base = variances(clean.obs)
    found = {}
    for index, (name, (corruption, scope)) in enumerate(conditions.items()):
        rng = np.random.default_rng(np.random.SeedSequence([seed, index]))
        if scope == "nearest":
            corrupted = corrupt_nearest(clean.obs, corruption, rng)
        else:
            corrupted = corrupt_crowd_episodes(clean.obs, clean.episode, corruption, rng)
        found[name] = DetectionResult(base, variances(corrupted))
    return found
