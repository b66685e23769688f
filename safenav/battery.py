"""A graded novelty battery on fixed states: detection at several severities, a plain detector, calibration.

:mod:`safenav.detection` asks whether the summed variance tells one corruption per
paper condition apart from clean observations on the same states. This module asks
the same at graded severities (:data:`BATTERY`), with the detection literature's
metrics (:func:`auroc`, :func:`average_precision`, :func:`fpr_at_tpr`; novel is the
positive class), against a detector that knows nothing of the model
(:class:`KNNDetector`, the distance of the observation-history window to reference
windows), and together with the calibration of the sample mean P_coll that the MPC
uses (:func:`calibration`). :func:`monotonicity` summarises whether a metric follows
the severity.

The states are those of episodes already driven on clean observations; every level
corrupts that same observation sequence (:func:`corrupt_level`) and every pass draws
the same dropout masks (:func:`run_battery`), as :func:`safenav.detection.fixed_state_detection`
does. A level's positives are all steps of the corrupted sequence, also those a
partial mask (``share`` < 1) left unchanged at that step: their windows still hold
earlier masked steps, and a detector is judged on the sequence a sensor delivers.

The levels (``values`` says whether the values the corruption writes are ones the
clean training experience holds):

============  ==========================================  ================================  ==============
condition     severity (levels, mildest first)            value written                     values
============  ==========================================  ================================  ==============
noise         std of N(0, std) on position (m) and        clean + noise                     mixed: held at small
              velocity (m/s): 0.1, 0.25, 0.5, 1, 2                                          std; at >= 1 most
                                                                                            velocities exceed the
                                                                                            1 m/s top speed
dropped       drop probability: 0.05, 0.1, 0.2, 0.4,      zeros (position, velocity,        impossible (a
              0.8                                         radius)                           pedestrian of radius
                                                                                            0 at the robot's centre)
mask_vel      share of steps masked: 0.1, 0.25, 0.5, 1    velocity 0                        held (a standing
                                                                                            pedestrian)
mask_vel_fast share of steps masked: 0.1, 0.25, 0.5, 1    velocity (3, 3) m/s               impossible (4.2 m/s,
                                                                                            above the top speed)
mask_pos      share of steps masked: 0.1, 0.25, 0.5, 1    position 0                        impossible (at the
                                                                                            robot's centre)
mask_pos_far  share of steps masked: 0.1, 0.25, 0.5, 1    position (3, 3) m                 held (a place 4.2 m
                                                                                            away; only the jump
                                                                                            to it is new)
============  ==========================================  ================================  ==============

The paper's four conditions are levels of these: noise 0.5, dropped 0.2, and mask_vel and
mask_pos at share 1 (:data:`safenav.env.novelty.NOVEL_CONDITIONS`). ``share`` is the
per-step probability that a level's corruption applies (drawn independently per step);
it lives here, not in :class:`~safenav.env.novelty.ObservationCorruption`, so the
on-policy conditions and their cache keys stay as they are.

:data:`SHIFTS` go beyond the training environment instead of corrupting its observations:
the pedestrian's speed and radius, a turn or a speed change from :data:`CHANGE_AT` on
(:class:`ShiftedPedestrian`), a start nearer head-on than the training's crossing angles,
and the other pedestrian behaviours. Their states are other states, driven in the shifted
environment; :func:`shift_rows` scores them against the clean ones.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import torch
from scipy.stats import spearmanr

from safenav.agent.estimator import Estimator, sample_mean_and_variance
from safenav.detection import _CHUNK, _positions, auroc, corrupt_episodes, history_chunks
from safenav.env.novelty import ObservationCorruption, corrupt_observations
from safenav.env.pedestrians import PedestrianPolicy
from safenav.env.sim import EnvConfig

__all__ = [
    "BATTERY",
    "DETECTORS",
    "PAPER_LEVELS",
    "SHIFTS",
    "Level",
    "Shift",
    "ShiftedPedestrian",
    "PartiallyCorruptedAgent",
    "BatteryResult",
    "Calibration",
    "KNNDetector",
    "StepScores",
    "auroc",
    "average_precision",
    "calibration",
    "corrupt_level",
    "fpr_at_tpr",
    "history_windows",
    "get_level",
    "monotonicity",
    "roc_curve",
    "run_battery",
    "shift_rows",
    "step_scores",
]

VALUES = ("held", "impossible", "mixed")


@dataclass(frozen=True)
class Level:
    """One severity of a condition: a corruption applied to a ``share`` of the steps."""

    name: str
    corruption: ObservationCorruption
    #: the per-step probability that the corruption applies (1: every step)
    share: float = 1.0
    #: whether the values written are ones the clean training experience holds (:data:`VALUES`)
    values: str = "held"

    def __post_init__(self) -> None:
        if not (isinstance(self.share, int | float) and 0.0 < self.share <= 1.0):
            raise ValueError(f"share must lie in (0, 1], got {self.share!r}")
        if self.values not in VALUES:
            raise ValueError(f"unknown values {self.values!r}; valid: {list(VALUES)}")


def _noise(std: float) -> Level:
    values = "held" if std < 0.5 else "mixed"
    return Level(f"std={std:g}", ObservationCorruption(position_noise_std=std, velocity_noise_std=std), values=values)


def _masks(field_name: str, value: float, values: str) -> tuple[Level, ...]:
    corruption = ObservationCorruption(**{field_name: True}, mask_value=value)
    return tuple(Level(f"share={share:g}", corruption, share, values) for share in (0.1, 0.25, 0.5, 1.0))


#: The graded conditions, each its levels from mildest to most severe (module docstring).
BATTERY: dict[str, tuple[Level, ...]] = {
    "noise": tuple(_noise(std) for std in (0.1, 0.25, 0.5, 1.0, 2.0)),
    "dropped": tuple(
        Level(f"p={p:g}", ObservationCorruption(drop_prob=p), values="impossible") for p in (0.05, 0.1, 0.2, 0.4, 0.8)
    ),
    "mask_vel": _masks("mask_velocity", 0.0, "held"),
    "mask_vel_fast": _masks("mask_velocity", 3.0, "impossible"),
    "mask_pos": _masks("mask_position", 0.0, "impossible"),
    "mask_pos_far": _masks("mask_position", 3.0, "held"),
}


#: The paper's strength of each condition (Sec. IV-B), and share 1 for the masks of other values: the level the
#: ROC curves are drawn at.
PAPER_LEVELS = {
    "noise": "std=0.5",
    "dropped": "p=0.2",
    "mask_vel": "share=1",
    "mask_vel_fast": "share=1",
    "mask_pos": "share=1",
    "mask_pos_far": "share=1",
}


# -- shifts beyond the training ranges ---------------------------------------------------------------------
class ShiftedPedestrian(PedestrianPolicy):
    """``base`` with a change of mind at step ``after`` of each episode: its goal turned by ``turn`` rad
    (counter-clockwise) about its position then, and its preferred speed multiplied by ``speed_factor``.
    From then on ``base`` walks to the new goal at the new speed, avoiding the robot as before."""

    name = "shifted"

    def __init__(self, base: PedestrianPolicy, turn: float = 0.0, speed_factor: float = 1.0, after: int = 0) -> None:
        if not isinstance(base, PedestrianPolicy):
            raise ValueError(f"base must be a PedestrianPolicy, got {base!r}")
        if not (isinstance(speed_factor, int | float) and speed_factor > 0) or not isinstance(after, int) or after < 0:
            raise ValueError(f"speed_factor must be > 0 and after an integer >= 0, got {speed_factor!r}, {after!r}")
        self.base, self.turn, self.speed_factor, self.after = base, float(turn), float(speed_factor), after

    def check_crowd(self, num_pedestrians: int) -> None:
        if num_pedestrians != 1:
            raise ValueError(f"a change of mind applies to one pedestrian, got {num_pedestrians}")
        self.base.check_crowd(num_pedestrians)

    def velocities(self, state, dt: float) -> tuple[np.ndarray, np.ndarray]:
        now = state.steps == self.after  # (n_envs,): the episodes whose pedestrian changes its mind this step
        if now.any():
            gx, gy = state.ped_goal_x[now] - state.ped_x[now], state.ped_goal_y[now] - state.ped_y[now]
            c, s = math.cos(self.turn), math.sin(self.turn)
            state.ped_goal_x[now] = state.ped_x[now] + c * gx - s * gy
            state.ped_goal_y[now] = state.ped_y[now] + s * gx + c * gy
            state.ped_speed[now] *= self.speed_factor
        return self.base.velocities(state, dt)

    def __repr__(self) -> str:
        return f"ShiftedPedestrian({self.base!r}, turn={self.turn:g}, speed_factor={self.speed_factor:g}, after={self.after})"


#: When a mid-episode change of destination or pace comes (s after the episode's start): before the
#: pedestrian reaches the crossing in most episodes (it gets there after about 1-7 s at 1 m/s).
CHANGE_AT = 1.0

SHIFT_VALUES = ("held", "beyond")


@dataclass(frozen=True)
class Shift:
    """One level of a shift of the environment: fields of :class:`~safenav.env.sim.EnvConfig` replaced, and
    optionally a pedestrian that at :data:`CHANGE_AT` turns its goal by ``turn_deg`` or multiplies its speed
    by ``speed_factor`` (:class:`ShiftedPedestrian`). ``values`` says whether the training episodes hold
    such situations."""

    name: str
    env: tuple[tuple[str, Any], ...] = ()
    turn_deg: float = 0.0
    speed_factor: float = 1.0
    values: str = "beyond"

    def __post_init__(self) -> None:
        if self.values not in SHIFT_VALUES:
            raise ValueError(f"unknown values {self.values!r}; valid: {list(SHIFT_VALUES)}")
        names = set(EnvConfig.__dataclass_fields__)
        bad = [k for k, _ in self.env if k not in names]
        if bad:
            raise ValueError(f"unknown environment field(s) {bad}; valid: {sorted(names)}")

    @property
    def changes_mid_episode(self) -> bool:
        return self.turn_deg != 0.0 or self.speed_factor != 1.0

    def change_step(self, dt: float) -> int:
        """The step whose pedestrian velocities are the first after the change (0 without one)."""
        return int(round(CHANGE_AT / dt)) if self.changes_mid_episode else 0

    def first_step(self, dt: float) -> int:
        """The first step whose observation the shift can have changed: 0, or the one after the change (the
        velocities chosen at a step show in the next step's observation)."""
        return self.change_step(dt) + 1 if self.changes_mid_episode else 0

    def apply(self, env: EnvConfig) -> EnvConfig:
        """``env`` with this shift: its fields replaced, its pedestrian wrapped when it changes mid-episode."""
        changes = dict(self.env)
        if "pedestrian" in changes:  # another behaviour: the base pedestrian's arguments are not its
            changes.setdefault("pedestrian_kwargs", {})
        shifted = replace(env, **changes)
        if not self.changes_mid_episode:
            return shifted
        if shifted.num_pedestrians != 1:
            raise ValueError(f"a mid-episode change applies to one pedestrian, got {shifted.num_pedestrians}")
        pedestrian = ShiftedPedestrian(
            shifted.policy, math.radians(self.turn_deg), self.speed_factor, self.change_step(shifted.dt)
        )
        return replace(shifted, pedestrian=pedestrian, pedestrian_kwargs={})


def _field_shift(field_name: str, values: tuple[float, ...], unit: str) -> tuple[Shift, ...]:
    return tuple(Shift(f"{field_name.split('_')[1]}={v:g}{unit}", ((field_name, v),)) for v in values)


def _angles(low_deg: float, high_deg: float) -> Shift:
    return Shift(
        f"angle={low_deg:g}-{high_deg:g}deg", (("crossing_angle", (math.radians(low_deg), math.radians(high_deg))),)
    )


#: Shifts of the pedestrian's physics, behaviour and start, each from mildest to most severe. The training
#: environment (:class:`~safenav.env.sim.EnvConfig` defaults) has a pedestrian of radius 0.5 m at 1 m/s that
#: keeps its goal, crossing the robot's path at 45-135 degrees; every level lies outside that.
SHIFTS: dict[str, tuple[Shift, ...]] = {
    "ped_speed": _field_shift("pedestrian_speed", (1.25, 1.5, 2.0, 3.0), "m/s"),
    # (radius 1.25 m: about 2 % of the starts already overlap the robot, as the episode draw does not check)
    "ped_radius": _field_shift("pedestrian_radius", (0.65, 0.8, 1.0, 1.25), "m"),
    "turn": tuple(Shift(f"turn={d:g}deg", turn_deg=d) for d in (30.0, 60.0, 90.0, 135.0)),
    "speed_change": tuple(Shift(f"x{f:g}", speed_factor=f) for f in (1.5, 2.0, 3.0)),
    "head_on": (_angles(135, 150), _angles(150, 165), _angles(165, 180)),
    # categorical: the paper's other pedestrian behaviours (GA3C-CADRL needs its converted weights)
    "behaviour": tuple(Shift(n, (("pedestrian", n),)) for n in ("noncooperative", "static", "ga3c")),
}


def get_level(condition: str, level: int | str, battery: dict[str, tuple[Level, ...]] = BATTERY) -> Level:
    """A level of a condition by index or name; ValueError naming the valid choices otherwise."""
    if condition not in battery:
        raise ValueError(f"unknown condition {condition!r}; valid: {sorted(battery)}")
    levels = battery[condition]
    names = [lv.name for lv in levels]
    if isinstance(level, str):
        if level not in names:
            raise ValueError(f"unknown level {level!r} of {condition!r}; valid: {names}")
        return levels[names.index(level)]
    if isinstance(level, bool) or not isinstance(level, int | np.integer) or not 0 <= level < len(levels):
        raise ValueError(f"unknown level {level!r} of {condition!r}; valid: 0-{len(levels) - 1} or {names}")
    return levels[int(level)]


def corrupt_level(obs: np.ndarray, episode: np.ndarray, level: Level, rng: np.random.Generator) -> np.ndarray:
    """``obs`` (grouped by episode, in time order) under ``level``: its corruption on a ``share`` of the steps."""
    corrupted = corrupt_episodes(obs, episode, level.corruption, rng)
    if level.share < 1.0:
        applied = rng.random(len(corrupted)) < level.share  # (steps,)
        corrupted = np.where(applied[:, None], corrupted, np.asarray(obs, dtype=np.float32))
    return corrupted


class PartiallyCorruptedAgent:
    """An agent that observes a ``level``'s corruption on a ``share`` of its steps, for driving on policy.

    Wraps ``agent`` (an :class:`~safenav.agent.policy.EnsembleAgent`, or anything with its ``act``,
    ``record``, ``reset`` and ``weights``) for :func:`safenav.training.rollout`: the environment is
    the clean one and only what the agent sees changes, as under rollout's ``corruption``. At each
    decision every running episode's observation is corrupted with probability ``share``, drawn
    independently per episode and step from a stream of ``seed`` alone; a mask draws nothing else,
    so one seed masks the same steps under every mask of a share for as long as the same episodes
    run. The step's decision and the history it enters (``record``) see the same observation.
    Unlike rollout's ``corruption``, the batch rollout returns logs the clean observations (its
    ``obs``), and a corruption that draws (noise, drops) draws from this stream, not the
    environment wrapper's: only for a mask at share 1 are the two drives the same, decision for
    decision. Corruptions with memory are refused (a dropped observation that holds the last one).
    """

    def __init__(self, agent, level: Level, seed: int) -> None:
        corruption = level.corruption
        if corruption.drop_prob > 0 and corruption.dropped_encoding == "hold":
            raise ValueError(
                f"level {level.name!r} holds dropped observations (dropped_encoding='hold'), which needs each "
                "episode's last delivered observation; valid: a corruption without memory (dropped_encoding='zeros')"
            )
        self.agent = agent
        self.level = level
        self._rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5AFE, 0xBA77]))
        self._clean: np.ndarray | None = None
        self._seen: np.ndarray | None = None

    @property
    def weights(self):
        return self.agent.weights

    @weights.setter
    def weights(self, value) -> None:
        self.agent.weights = value

    def reset(self, rows: np.ndarray | None = None) -> None:
        self.agent.reset(rows)
        self._clean = self._seen = None

    def act(self, obs: np.ndarray, rows: np.ndarray | None = None) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        clean = np.asarray(obs, dtype=np.float32)
        corrupted, _ = corrupt_observations(clean, self.level.corruption, self._rng)
        if self.level.share < 1.0:
            applied = self._rng.random(len(clean)) < self.level.share  # (episodes,)
            corrupted = np.where(applied[:, None], corrupted, clean)
        self._clean, self._seen = clean.copy(), corrupted
        return self.agent.act(corrupted, rows)

    def record(self, obs: np.ndarray, actions: np.ndarray, rows: np.ndarray | None = None) -> None:
        if self._clean is None or not np.array_equal(np.asarray(obs, dtype=np.float32), self._clean):
            raise ValueError("record() takes the observations of the act() just before it (as rollout passes them)")
        self.agent.record(self._seen, actions, rows)


# -- detection metrics (novel = the positive class) ---------------------------------------------------------
def _ranked(novel: np.ndarray, clean: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """True and false positives at each distinct threshold, highest score first (a step scores novel at >= it)."""
    novel, clean = np.asarray(novel, dtype=np.float64), np.asarray(clean, dtype=np.float64)
    if len(novel) == 0 or len(clean) == 0:
        raise ValueError(f"the metrics need values on both sides, got {len(novel)} novel and {len(clean)} clean")
    scores = np.concatenate([novel, clean])
    positive = np.concatenate([np.ones(len(novel)), np.zeros(len(clean))])
    order = np.argsort(-scores, kind="stable")
    scores, positive = scores[order], positive[order]
    last = np.r_[np.flatnonzero(np.diff(scores)), len(scores) - 1]  # the last index of each distinct score
    tps = np.cumsum(positive)[last]
    return tps, (last + 1) - tps


def roc_curve(novel: np.ndarray, clean: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(fpr, tpr)`` at every distinct threshold, from (0, 0) to (1, 1)."""
    tps, fps = _ranked(novel, clean)
    return np.r_[0.0, fps / len(clean)], np.r_[0.0, tps / len(novel)]


def average_precision(novel: np.ndarray, clean: np.ndarray) -> float:
    """Area under the precision-recall curve as sum_n (R_n - R_{n-1}) P_n (sklearn's ``average_precision_score``).

    Chance level is the share of novel values, len(novel) / (len(novel) + len(clean)).
    """
    tps, fps = _ranked(novel, clean)
    precision, recall = tps / (tps + fps), tps / len(novel)
    return float(np.sum(np.diff(np.r_[0.0, recall]) * precision))


def fpr_at_tpr(novel: np.ndarray, clean: np.ndarray, tpr: float = 0.95) -> float:
    """The false-positive rate at the first threshold that flags at least ``tpr`` of the novel values (FPR95)."""
    if not 0.0 < tpr <= 1.0:
        raise ValueError(f"tpr must lie in (0, 1], got {tpr!r}")
    fpr, rates = roc_curve(novel, clean)
    return float(fpr[np.searchsorted(rates, tpr - 1e-12)])


# -- the model's scores ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class StepScores:
    """What the ensemble says at every step of one observation sequence, ``(steps,)`` each."""

    #: sum over primitives of the variance of all members x dropout samples (the MPC's, Table 1's)
    var: np.ndarray
    #: the same with dropout off: the members' disagreement alone (the bootstrapped ensemble only)
    var_ensemble: np.ndarray
    #: the same over the first member's dropout samples alone (MC-dropout only, one network)
    var_dropout: np.ndarray
    #: max - min over primitives of the variance: how regional the uncertainty is (the MPC steers on it)
    var_spread: np.ndarray
    #: the sample mean P(collision) of the primitive taken (the MPC's E_N(P)), for calibration
    prob_taken: np.ndarray


#: The detectors a :class:`StepScores` gives (the kNN detectors are ``knn_k<k>``).
DETECTORS = ("var", "var_ensemble", "var_dropout")


def step_scores(
    ensemble: Estimator, obs: np.ndarray, actions: np.ndarray, episode: np.ndarray, seed: int
) -> StepScores:
    """The ensemble's :class:`StepScores` on ``obs`` with the actions taken (histories as in
    :func:`safenav.detection.summed_variance`); the dropout masks come from a generator seeded with ``seed``."""
    actions = np.asarray(actions, dtype=np.int64)
    n = len(np.asarray(episode))
    out = {name: np.empty(n, dtype=np.float64) for name in StepScores.__dataclass_fields__}
    generator = torch.Generator().manual_seed(seed)
    for rows, history, valid, current in history_chunks(ensemble, obs, actions, episode):
        args = (torch.from_numpy(history), torch.from_numpy(valid), torch.from_numpy(current))
        with torch.inference_mode():
            samples = ensemble.primitive_samples(*args, generator=generator)  # (members, samples, rows, primitives)
            mean, var = sample_mean_and_variance(samples)  # (rows, primitives)
            _, var_dropout = sample_mean_and_variance(samples[:1])
            members = ensemble.primitive_samples(*args, dropout=False)[:, :1]  # (members, 1, rows, primitives)
            _, var_ensemble = sample_mean_and_variance(members)
        out["var"][rows] = var.double().sum(dim=1).numpy()
        out["var_ensemble"][rows] = var_ensemble.double().sum(dim=1).numpy()
        out["var_dropout"][rows] = var_dropout.double().sum(dim=1).numpy()
        spread = var.double().amax(dim=1) - var.double().amin(dim=1)
        out["var_spread"][rows] = spread.numpy()
        out["prob_taken"][rows] = mean.double()[torch.arange(len(rows)), torch.from_numpy(actions[rows])].numpy()
    return StepScores(**out)


# -- the plain input-space detector ----------------------------------------------------------------------
def history_windows(obs: np.ndarray, episode: np.ndarray, history_length: int) -> np.ndarray:
    """Each step's window of its ``history_length`` previous observations and its own, flattened oldest first:
    ``(steps, (history_length + 1) * obs_dim)``. Steps before an episode's start repeat its first observation
    (the model's zero padding would read as a pedestrian at the robot's centre)."""
    obs = np.asarray(obs, dtype=np.float64)
    episode = np.asarray(episode)
    position = _positions(episode)
    offsets = np.arange(-history_length, 1)  # (window,)
    rows = np.arange(len(obs))[:, None] + np.maximum(offsets[None, :], -position[:, None])  # (steps, window)
    return obs[rows].reshape(len(obs), -1)


@dataclass
class KNNDetector:
    """Distance to the k-th nearest reference window, each feature scaled by the reference's standard deviation.

    It knows nothing of the model: a window far from every clean window it was fitted on scores high.
    """

    reference: np.ndarray  # (references, features)
    _mean: np.ndarray = field(init=False, repr=False)
    _scale: np.ndarray = field(init=False, repr=False)
    _ref: torch.Tensor = field(init=False, repr=False)

    def __post_init__(self) -> None:
        reference = np.asarray(self.reference, dtype=np.float64)
        if reference.ndim != 2 or len(reference) < 2:
            raise ValueError(f"the reference must be (references >= 2, features), got shape {reference.shape}")
        self._mean = reference.mean(axis=0)
        # A feature constant in the reference (e.g. a fixed radius) scores any change to it as far.
        self._scale = np.maximum(reference.std(axis=0), 1e-3)
        self._ref = torch.from_numpy((reference - self._mean) / self._scale)

    def scores(self, windows: np.ndarray, ks: tuple[int, ...]) -> dict[int, np.ndarray]:
        """For each k of ``ks``, the distance of every window to its k-th nearest reference: ``(windows,)``."""
        bad = [
            k for k in ks if isinstance(k, bool) or not isinstance(k, int | np.integer) or not 1 <= k <= len(self._ref)
        ]
        if bad or not ks:
            raise ValueError(f"ks must be integers in [1, {len(self._ref)}] (the references), got {list(ks)}")
        query = torch.from_numpy((np.asarray(windows, dtype=np.float64) - self._mean) / self._scale)
        top = max(ks)
        out = np.empty((len(query), top))
        for start in range(0, len(query), _CHUNK):
            distance = torch.cdist(query[start : start + _CHUNK], self._ref)  # (chunk, references)
            out[start : start + _CHUNK] = distance.topk(top, dim=1, largest=False).values.numpy()
        return {int(k): out[:, k - 1] for k in ks}


# -- calibration -------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Calibration:
    """How well predicted probabilities match the frequency of the label, and the reliability diagram's bins."""

    ece: float  #: sum over bins of (bin count / n) |mean prediction - label frequency|
    brier: float  #: mean (p - y)^2
    nll: float  #: mean -[y ln p + (1 - y) ln(1 - p)], p clipped to [1e-7, 1 - 1e-7]
    bin_mean_prob: np.ndarray  # (bins,) NaN in an empty bin
    bin_frequency: np.ndarray  # (bins,) NaN in an empty bin
    bin_count: np.ndarray  # (bins,) int


def calibration(prob: np.ndarray, label: np.ndarray, bins: int = 15) -> Calibration:
    """ECE over ``bins`` equal-width bins of [0, 1] (1 falls in the last), Brier score and NLL of ``prob`` for
    the binary ``label``."""
    prob, label = np.asarray(prob, dtype=np.float64), np.asarray(label, dtype=np.float64)
    if prob.shape != label.shape or prob.ndim != 1 or len(prob) == 0:
        raise ValueError(f"prob and label must be equal-length non-empty vectors, got {prob.shape} and {label.shape}")
    if np.any((prob < 0) | (prob > 1)) or not np.all(np.isin(label, (0.0, 1.0))):
        raise ValueError("prob must lie in [0, 1] and label be 0 or 1")
    index = np.minimum((prob * bins).astype(np.int64), bins - 1)
    count = np.bincount(index, minlength=bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_prob = np.bincount(index, weights=prob, minlength=bins) / count
        frequency = np.bincount(index, weights=label, minlength=bins) / count
    filled = count > 0
    ece = float(np.sum(count[filled] / len(prob) * np.abs(mean_prob[filled] - frequency[filled])))
    clipped = np.clip(prob, 1e-7, 1 - 1e-7)
    nll = float(-np.mean(label * np.log(clipped) + (1 - label) * np.log1p(-clipped)))
    return Calibration(ece, float(np.mean((prob - label) ** 2)), nll, mean_prob, frequency, count)


# -- monotonicity ------------------------------------------------------------------------------------------
def monotonicity(
    values: np.ndarray, rng: np.random.Generator, num_resamples: int = 2000, confidence: float = 0.95
) -> tuple[float, float, float]:
    """Whether a metric follows the severity: Spearman's rho of the level index against the metric in each seed
    (``values`` ``(seeds, levels)``), averaged over seeds, with a percentile bootstrap CI over seeds:
    ``(rho, low, high)``. A seed whose values are all equal, or that has fewer than 3 finite ones, has no rho
    and is left out; the bounds are NaN with fewer than two seeds that have one."""
    values = np.asarray(values, dtype=np.float64)
    if values.ndim != 2 or values.shape[1] < 2:
        raise ValueError(f"values must be (seeds, levels >= 2), got shape {values.shape}")
    level = np.arange(values.shape[1])
    per_seed = []
    for row in values:
        keep = np.isfinite(row)
        if keep.sum() >= 3 and np.ptp(row[keep]) > 0:
            per_seed.append(spearmanr(level[keep], row[keep]).statistic)
    per_seed = np.asarray(per_seed)
    if len(per_seed) == 0:
        return float("nan"), float("nan"), float("nan")
    estimate = float(per_seed.mean())
    if len(per_seed) < 2:
        return estimate, float("nan"), float("nan")
    means = per_seed[rng.integers(0, len(per_seed), (num_resamples, len(per_seed)))].mean(axis=1)
    tail = (1 - confidence) / 2 * 100
    low, high = np.percentile(means, [tail, 100 - tail])
    return estimate, float(low), float(high)


# -- the whole battery -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class BatteryResult:
    """Every detector's per-step scores, clean and at every level, and the steps' labels."""

    clean: StepScores
    clean_knn: dict[int, np.ndarray]
    novel: dict[tuple[str, str], StepScores]  # (condition, level name) -> scores
    novel_knn: dict[tuple[str, str], dict[int, np.ndarray]]
    labels: np.ndarray  # (steps,) the training label of each step of the clean episodes
    battery: dict[str, tuple[Level, ...]] = field(default_factory=lambda: BATTERY)

    def detector_scores(self, key: tuple[str, str], detector: str) -> tuple[np.ndarray, np.ndarray]:
        """``(novel, clean)`` per-step scores of a detector (:data:`DETECTORS` or ``knn_k<k>``) at a level."""
        if detector.startswith("knn_k"):
            k = int(detector.removeprefix("knn_k"))
            return self.novel_knn[key][k], self.clean_knn[k]
        if detector not in DETECTORS:
            raise ValueError(f"unknown detector {detector!r}; valid: {[*DETECTORS, 'knn_k<k>']}")
        return getattr(self.novel[key], detector), getattr(self.clean, detector)

    def detectors(self) -> list[str]:
        return [*DETECTORS, *(f"knn_k{k}" for k in sorted(self.clean_knn))]

    def metrics(self) -> list[dict]:
        """One row per (condition, level, detector): AUROC, AUPR, FPR95 and the mean score novel over clean; and
        per (condition, level) the calibration of P_coll (detector ``calibration``), clean under level ``clean``."""
        rows = []
        clean_cal = calibration(self.clean.prob_taken, self.labels)
        rows.append(_calibration_row("clean", "clean", -1, clean_cal))
        for (condition, name), scores in self.novel.items():
            index = [lv.name for lv in self.battery[condition]].index(name)
            for detector in self.detectors():
                novel, clean = self.detector_scores((condition, name), detector)
                rows.append(
                    {
                        "condition": condition,
                        "level": name,
                        "level_index": index,
                        "detector": detector,
                        "auroc": auroc(novel, clean),
                        "aupr": average_precision(novel, clean),
                        "fpr95": fpr_at_tpr(novel, clean),
                        "ratio": float(novel.mean() / clean.mean()) if clean.mean() > 0 else float("nan"),
                    }
                )
            spread_clean = self.clean.var_spread.mean()
            rows.append(
                {
                    "condition": condition,
                    "level": name,
                    "level_index": index,
                    "detector": "var_spread",
                    "ratio": float(scores.var_spread.mean() / spread_clean) if spread_clean > 0 else float("nan"),
                }
            )
            rows.append(_calibration_row(condition, name, index, calibration(scores.prob_taken, self.labels)))
        return rows


def _calibration_row(condition: str, level: str, index: int, cal: Calibration) -> dict:
    return {
        "condition": condition,
        "level": level,
        "level_index": index,
        "detector": "calibration",
        "ece": cal.ece,
        "brier": cal.brier,
        "nll": cal.nll,
    }


def run_battery(
    ensemble: Estimator,
    obs: np.ndarray,
    actions: np.ndarray,
    episode: np.ndarray,
    labels: np.ndarray,
    reference_obs: np.ndarray,
    reference_episode: np.ndarray,
    seed: int,
    battery: dict[str, tuple[Level, ...]] = BATTERY,
    knn_ks: tuple[int, ...] = (1, 5, 20),
) -> BatteryResult:
    """Score the clean states and every level of ``battery`` on them with the ensemble and the kNN detector.

    ``obs``, ``actions``, ``episode`` and ``labels`` (the training label of each step) are the clean episodes'
    steps, grouped by episode in time order; ``reference_obs`` and ``reference_episode`` are the clean steps
    of other episodes the kNN detector is fitted on. Every ensemble pass draws its dropout masks from a
    generator seeded with ``seed``; level ``i`` of the ``j``-th condition (sorted by name) corrupts from its
    own stream.
    """
    if not battery:
        raise ValueError(f"give at least one condition, e.g. of safenav.battery.BATTERY: {sorted(BATTERY)}")
    labels = np.asarray(labels, dtype=np.float64)
    if labels.shape != np.shape(episode):
        raise ValueError(f"labels must be one per step, {np.shape(episode)}, got {labels.shape}")
    hist = ensemble.config.history_length
    detector = KNNDetector(history_windows(reference_obs, reference_episode, hist))
    clean = step_scores(ensemble, obs, actions, episode, seed)
    clean_knn = detector.scores(history_windows(obs, episode, hist), knn_ks)
    novel, novel_knn = {}, {}
    for j, condition in enumerate(sorted(battery)):
        for i, level in enumerate(battery[condition]):
            rng = np.random.default_rng(np.random.SeedSequence([seed, j, i]))
            corrupted = corrupt_level(obs, episode, level, rng)
            novel[condition, level.name] = step_scores(ensemble, corrupted, actions, episode, seed)
            novel_knn[condition, level.name] = detector.scores(history_windows(corrupted, episode, hist), knn_ks)
    return BatteryResult(clean, clean_knn, novel, novel_knn, labels, battery)


def shift_rows(
    ensemble: Estimator,
    condition: str,
    index: int,
    shift: Shift,
    obs: np.ndarray,
    actions: np.ndarray,
    episode: np.ndarray,
    labels: np.ndarray,
    dt: float,
    clean: BatteryResult,
    clean_episode: np.ndarray,
    reference_obs: np.ndarray,
    reference_episode: np.ndarray,
    seed: int,
    knn_ks: tuple[int, ...] = (1, 5, 20),
) -> list[dict]:
    """The rows of :meth:`BatteryResult.metrics` for one shift level, from the steps of episodes driven in the
    shifted environment (``obs``, ``actions``, ``episode``, ``labels`` as in :func:`run_battery`).

    The positives are the shifted episodes' steps from :meth:`Shift.first_step` on (before a mid-episode change
    the states are the training environment's), the negatives the steps of ``clean`` (whose episodes
    ``clean_episode`` numbers) from the same step on, so that both sides are as far into their episodes:
    other states, so the AUROC measures how far the shifted situations lie from the clean ones, not a
    corruption of the same states. Calibration is of P_coll against the shifted steps' own training label.
    No rows when either side has no step left.
    """
    labels = np.asarray(labels, dtype=np.float64)
    first = shift.first_step(dt)
    keep = _positions(np.asarray(episode)) >= first
    kept = _positions(np.asarray(clean_episode)) >= first
    if len(kept) != len(clean.clean.var):
        raise ValueError(f"clean_episode must number clean's {len(clean.clean.var)} steps, got {len(kept)}")
    if not keep.any() or not kept.any():
        return []
    clean = BatteryResult(
        StepScores(**{name: getattr(clean.clean, name)[kept] for name in StepScores.__dataclass_fields__}),
        {k: v[kept] for k, v in clean.clean_knn.items()},
        {},
        {},
        clean.labels[kept],
        {},
    )
    hist = ensemble.config.history_length
    scores = step_scores(ensemble, obs, actions, episode, seed)
    windows = history_windows(obs, episode, hist)[keep]
    knn = KNNDetector(history_windows(reference_obs, reference_episode, hist)).scores(windows, knn_ks)
    scores = StepScores(**{name: getattr(scores, name)[keep] for name in StepScores.__dataclass_fields__})
    key = (condition, shift.name)
    one = BatteryResult(clean.clean, clean.clean_knn, {key: scores}, {key: knn}, labels[keep], {condition: ()})
    rows = []
    for detector in one.detectors():
        novel, negatives = one.detector_scores(key, detector)
        rows.append(
            {
                "condition": condition,
                "level": shift.name,
                "level_index": index,
                "detector": detector,
                "auroc": auroc(novel, negatives),
                "aupr": average_precision(novel, negatives),
                "fpr95": fpr_at_tpr(novel, negatives),
                "ratio": float(novel.mean() / negatives.mean()) if negatives.mean() > 0 else float("nan"),
            }
        )
    spread_clean = clean.clean.var_spread.mean()
    rows.append(
        {
            "condition": condition,
            "level": shift.name,
            "level_index": index,
            "detector": "var_spread",
            "ratio": float(scores.var_spread.mean() / spread_clean) if spread_clean > 0 else float("nan"),
        }
    )
    rows.append(_calibration_row(condition, shift.name, index, calibration(scores.prob_taken, labels[keep])))
    return rows
