"""The graded novelty battery: its levels, metrics, the kNN detector, calibration and monotonicity."""

import math

import numpy as np
import pandas as pd
import pytest
import torch

from safenav import NOVEL_CONDITIONS
from safenav.agent.ensemble import EnsembleConfig, LSTMEnsemble
from safenav.agent.mpc import CostWeights
from safenav.agent.policy import EnsembleAgent
from safenav.battery import (
    BATTERY,
    KNNDetector,
    Level,
    PartiallyCorruptedAgent,
    Shift,
    ShiftedPedestrian,
    average_precision,
    calibration,
    corrupt_level,
    fpr_at_tpr,
    get_level,
    history_windows,
    monotonicity,
    roc_curve,
    run_battery,
    step_scores,
)
from safenav.detection import corrupt_episodes, summed_variance
from safenav.env.novelty import ObservationCorruption
from safenav.env.sim import EnvConfig
from safenav.training import rollout

sklearn_metrics = pytest.importorskip("sklearn.metrics")


@pytest.fixture(scope="module")
def episodes():
    ensemble = LSTMEnsemble(EnsembleConfig(dropout_sites=("output",)), generator=torch.Generator().manual_seed(0))
    agent = EnsembleAgent(ensemble, CostWeights(200.0), 6, generator=torch.Generator().manual_seed(1), dropout=False)
    return ensemble, rollout(agent, EnvConfig(), 6, seed=5)


def test_levels_are_graded_and_hold_the_papers_conditions():
    assert all(4 <= len(levels) <= 5 for levels in BATTERY.values())
    for condition, paper in (
        ("noise", "std=0.5"),
        ("dropped", "p=0.2"),
        ("mask_vel", "share=1"),
        ("mask_pos", "share=1"),
    ):
        level = get_level(condition, paper)
        assert level.corruption == NOVEL_CONDITIONS[condition] and level.share == 1.0
    assert get_level("mask_pos", 3).values == "impossible" and get_level("mask_vel", 3).values == "held"
    with pytest.raises(ValueError, match=r"unknown condition 'nosie'; valid: \['dropped'"):
        get_level("nosie", 0)
    with pytest.raises(ValueError, match=r"unknown level 'share=2' of 'mask_pos'; valid: \['share=0.1'"):
        get_level("mask_pos", "share=2")
    with pytest.raises(ValueError, match="unknown level 7 of 'noise'; valid: 0-4"):
        get_level("noise", 7)
    with pytest.raises(ValueError, match="share must lie in"):
        Level("x", ObservationCorruption(), share=0.0)


def test_a_partial_mask_changes_about_its_share_of_steps():
    obs = np.random.default_rng(0).normal(size=(4000, 7)).astype(np.float32) + 5.0
    episode = np.repeat(np.arange(40), 100)
    full = corrupt_level(obs, episode, get_level("mask_pos", "share=1"), np.random.default_rng(1))
    np.testing.assert_array_equal(
        full, corrupt_episodes(obs, episode, NOVEL_CONDITIONS["mask_pos"], np.random.default_rng(1))
    )
    part = corrupt_level(obs, episode, get_level("mask_pos", "share=0.25"), np.random.default_rng(1))
    masked = np.all(part[:, :2] == 0.0, axis=1)
    assert 0.22 < masked.mean() < 0.28
    np.testing.assert_array_equal(part[~masked], obs[~masked])


def _driver(ensemble, episodes=6):
    return EnsembleAgent(ensemble, CostWeights(200.0), episodes, generator=torch.Generator().manual_seed(1))


def test_a_partially_corrupted_agent_masking_every_step_drives_as_the_corruption_wrapper(episodes):
    ensemble, _ = episodes
    level = get_level("mask_pos", "share=1")
    wrapped = rollout(PartiallyCorruptedAgent(_driver(ensemble), level, seed=3), EnvConfig(), 6, seed=5)
    reference = rollout(_driver(ensemble), EnvConfig(), 6, seed=5, corruption=level.corruption)
    np.testing.assert_array_equal(wrapped.actions, reference.actions)
    np.testing.assert_array_equal(wrapped.var_sum, reference.var_sum)
    np.testing.assert_array_equal(wrapped.collision, reference.collision)


def test_a_partially_corrupted_agent_masks_the_same_steps_for_the_same_seed(episodes):
    ensemble, _ = episodes

    def drive(condition, seed):
        return rollout(
            PartiallyCorruptedAgent(_driver(ensemble, 12), get_level(condition, "share=0.5"), seed=seed),
            EnvConfig(),
            12,
            seed=5,
        )

    first, again, other = drive("mask_pos", 3), drive("mask_pos", 3), drive("mask_pos", 4)
    np.testing.assert_array_equal(first.actions, again.actions)
    np.testing.assert_array_equal(first.var_sum, again.var_sum)
    assert not np.array_equal(first.var_sum[: len(other.var_sum)], other.var_sum[: len(first.var_sum)])

    # the variance at the first decision of each episode: masked or not, by the seed's first draw alone, whatever
    # is written there (a mask draws nothing else)
    def at_start(batch):
        return batch.var_sum[np.flatnonzero(np.r_[True, np.diff(batch.episode) != 0])]  # (episodes,)

    clean = at_start(rollout(_driver(ensemble, 12), EnvConfig(), 12, seed=5))
    masked_here = at_start(first) != clean
    masked_far = at_start(drive("mask_pos_far", 3)) != clean
    assert 0 < masked_here.sum() < len(clean)
    np.testing.assert_array_equal(masked_here, masked_far)


def test_a_partially_corrupted_agent_sees_the_mask_on_about_its_share_of_steps(episodes):
    ensemble, _ = episodes
    seen, episode = [], []

    class Spy:  # the agent under the wrapper: records what it is shown
        def __init__(self, inner):
            self.inner, self.weights = inner, inner.weights

        def reset(self, rows=None):
            self.inner.reset(rows)

        def act(self, obs, rows=None):
            seen.append(obs.copy())
            episode.append(rows)
            return self.inner.act(obs, rows)

        def record(self, obs, actions, rows=None):
            np.testing.assert_array_equal(obs, seen[-1])  # the history gets what the decision saw
            self.inner.record(obs, actions, rows)

    level = get_level("mask_vel_fast", "share=0.25")
    batch = rollout(PartiallyCorruptedAgent(Spy(_driver(ensemble, 20)), level, seed=3), EnvConfig(), 20, seed=5)
    shown = np.concatenate(seen)[np.argsort(np.concatenate(episode), kind="stable")]  # rollout's order
    masked = np.all(shown[:, 2:4] == 3.0, axis=1)
    assert len(shown) == len(batch.obs) > 500
    assert 0.2 < masked.mean() < 0.3
    np.testing.assert_array_equal(shown[~masked], batch.obs[~masked])  # rollout logs the clean observations
    assert not np.array_equal(shown[masked], batch.obs[masked])


def test_a_partially_corrupted_agent_refuses_a_corruption_with_memory_and_a_foreign_record(episodes):
    ensemble, _ = episodes
    held = Level("held", ObservationCorruption(drop_prob=0.2, dropped_encoding="hold"), share=0.5)
    with pytest.raises(ValueError, match="holds dropped observations.*valid: a corruption without memory"):
        PartiallyCorruptedAgent(_driver(ensemble), held, seed=0)
    agent = PartiallyCorruptedAgent(_driver(ensemble, 2), get_level("mask_pos", "share=0.5"), seed=0)
    obs = np.ones((2, 7), dtype=np.float32)
    chosen, _ = agent.act(obs)
    with pytest.raises(ValueError, match="record\\(\\) takes the observations of the act\\(\\) just before it"):
        agent.record(obs + 1.0, chosen)


def test_metrics_match_sklearn_on_small_arrays():
    rng = np.random.default_rng(3)
    for novel, clean in [
        (np.array([0.9, 0.8, 0.3]), np.array([0.1, 0.4, 0.35, 0.2])),
        (rng.integers(0, 4, 30).astype(float), rng.integers(0, 3, 25).astype(float)),  # ties
    ]:
        y = np.r_[np.ones(len(novel)), np.zeros(len(clean))]
        s = np.r_[novel, clean]
        assert average_precision(novel, clean) == pytest.approx(sklearn_metrics.average_precision_score(y, s))
        fpr, tpr, _ = sklearn_metrics.roc_curve(y, s, drop_intermediate=False)
        mine_fpr, mine_tpr = roc_curve(novel, clean)
        np.testing.assert_allclose(mine_fpr, fpr)
        np.testing.assert_allclose(mine_tpr, tpr)
        assert fpr_at_tpr(novel, clean) == pytest.approx(fpr[np.argmax(tpr >= 0.95)])
    # By hand: thresholds 0.9, 0.8 flag 2/3 novel and no clean; 0.4 adds a clean, 0.35 another, 0.3 the last novel.
    assert fpr_at_tpr(np.array([0.9, 0.8, 0.3]), np.array([0.1, 0.4, 0.35, 0.2])) == 0.5
    assert average_precision(np.array([2.0, 3.0]), np.array([0.0, 1.0])) == 1.0


def test_calibration_of_a_constructed_case():
    # Bin [0, 1/15): p = 0 four times, one positive -> |0 - 0.25|; bin [14/15, 1]: p = 1 four times, all positive.
    prob = np.r_[np.zeros(4), np.ones(4)]
    label = np.r_[1, 0, 0, 0, np.ones(4)]
    cal = calibration(prob, label)
    assert cal.ece == pytest.approx(0.5 * 0.25)
    assert cal.brier == pytest.approx(1 / 8)
    assert cal.nll == pytest.approx(-np.log(1e-7) / 8, rel=1e-6)
    assert cal.bin_count[0] == 4 and cal.bin_count[-1] == 4 and cal.bin_count.sum() == 8
    assert cal.bin_frequency[0] == 0.25 and np.isnan(cal.bin_mean_prob[7])
    assert calibration(np.full(10, 0.3), np.r_[np.ones(3), np.zeros(7)]).ece == pytest.approx(0.0)
    with pytest.raises(ValueError, match="prob must lie in"):
        calibration(np.array([1.5]), np.array([1.0]))


def test_knn_scores_a_far_window_above_near_ones():
    rng = np.random.default_rng(0)
    detector = KNNDetector(rng.normal(size=(200, 3)))
    near, far = np.zeros((1, 3)), np.full((1, 3), 10.0)
    scores = detector.scores(np.r_[near, far], (1, 5))
    assert scores[1][1] > scores[1][0] and scores[5][1] > scores[5][0] and scores[5][0] >= scores[1][0]
    with pytest.raises(ValueError, match=r"ks must be integers in \[1, 200\]"):
        detector.scores(near, (0,))


def test_history_windows_repeat_the_first_observation_before_an_episode_starts():
    obs = np.arange(10, dtype=float).reshape(5, 2)
    windows = history_windows(obs, np.array([0, 0, 0, 1, 1]), 2)  # (steps, 3 steps x 2)
    np.testing.assert_array_equal(windows[0], [0, 1, 0, 1, 0, 1])
    np.testing.assert_array_equal(windows[2], [0, 1, 2, 3, 4, 5])
    np.testing.assert_array_equal(windows[4], [6, 7, 6, 7, 8, 9])


def test_monotonicity():
    rising = np.tile(np.arange(5.0), (6, 1)) + np.random.default_rng(0).normal(0, 0.01, (6, 5))
    rho, low, high = monotonicity(rising, np.random.default_rng(1), num_resamples=200)
    assert rho == pytest.approx(1.0) and low == pytest.approx(1.0) and high == pytest.approx(1.0)
    rho, low, high = monotonicity(-rising[:1], np.random.default_rng(1))
    assert rho == pytest.approx(-1.0) and np.isnan(low) and np.isnan(high)
    flat = np.c_[np.ones((3, 4)), np.full((3, 1), np.nan)]  # no seed varies: no rho
    assert all(np.isnan(monotonicity(flat, np.random.default_rng(0))))
    with pytest.raises(ValueError, match="levels >= 2"):
        monotonicity(np.ones((3, 1)), np.random.default_rng(0))


def test_step_scores_agree_with_the_detection_module(episodes):
    ensemble, batch = episodes
    scores = step_scores(ensemble, batch.obs, batch.actions, batch.episode, seed=3)
    again = summed_variance(ensemble, batch.obs, batch.actions, batch.episode, torch.Generator().manual_seed(3))
    np.testing.assert_allclose(scores.var, again, rtol=1e-6)
    # detection's dropout=False repeats each of the 5 members 20 times (N - 1 = 99); here N - 1 = 4.
    members = summed_variance(ensemble, batch.obs, batch.actions, batch.episode, dropout=False)
    np.testing.assert_allclose(scores.var_ensemble, members * 99 / 80, rtol=1e-5)
    assert np.all(scores.var_spread >= 0) and np.all((scores.prob_taken >= 0) & (scores.prob_taken <= 1))


def test_the_identity_level_detects_nothing(episodes):
    ensemble, batch = episodes
    battery = {"none": (Level("a", ObservationCorruption()), Level("b", ObservationCorruption()))}
    labels = np.zeros(len(batch.episode))
    labels[::7] = 1.0
    result = run_battery(
        ensemble, batch.obs, batch.actions, batch.episode, labels, batch.obs, batch.episode, 3, battery, (1, 2)
    )
    rows = [r for r in result.metrics() if r["detector"] not in ("calibration", "var_spread")]
    assert {r["detector"] for r in rows} == {"var", "var_ensemble", "var_dropout", "knn_k1", "knn_k2"}
    assert all(r["auroc"] == 0.5 for r in rows)
    calibrations = [r for r in result.metrics() if r["detector"] == "calibration"]
    assert len({r["ece"] for r in calibrations}) == 1  # the same states, masks and labels: the same calibration
    with pytest.raises(ValueError, match="labels must be one per step"):
        run_battery(ensemble, batch.obs, batch.actions, batch.episode, labels[:3], batch.obs, batch.episode, 3, battery)


def test_the_writer_summarises_seeds_and_levels(tmp_path):
    from pipelines.reporting import battery as writer

    rows, roc, bins = [], [], []
    for seed in range(3):
        for model in ("aware", "unaware"):
            base = {"setting": "chosen", "model": model, "seed": seed, "run_id": f"r{seed}{model}"}
            rows.append(
                {
                    **base,
                    "condition": "clean",
                    "level": "clean",
                    "level_index": -1,
                    "detector": "calibration",
                    "ece": 0.1,
                }
            )
            for index, level in enumerate(("share=0.1", "share=0.25", "share=0.5", "share=1")):
                for detector in ("var", f"knn_k{writer.CHOSEN_K}"):
                    auroc = 0.5 + 0.1 * index + 0.01 * seed
                    rows.append(
                        {
                            **base,
                            "condition": "mask_pos",
                            "level": level,
                            "level_index": index,
                            "detector": detector,
                            "auroc": auroc,
                            "ratio": 1 + index,
                        }
                    )
                rows.append(
                    {
                        **base,
                        "condition": "mask_pos",
                        "level": level,
                        "level_index": index,
                        "detector": "calibration",
                        "ece": 0.2,
                    }
                )
            collides = 0.1 if model == "aware" else 0.3
            rows.append(
                {
                    **base,
                    "condition": "clean",
                    "level": "clean",
                    "level_index": -1,
                    "detector": "on_policy",
                    "collision": collides,
                    "goal": 0.8,
                    "ratio": 1.0,
                }
            )
            for index, level in enumerate(("speed=1.25m/s", "speed=1.5m/s", "speed=2m/s")):
                rows.append(
                    {
                        **base,
                        "condition": "ped_speed",
                        "level": level,
                        "level_index": index,
                        "detector": "var",
                        "auroc": 0.6 + 0.1 * index,
                        "ratio": 1.1 + index,
                    }
                )
                rows.append(
                    {
                        **base,
                        "condition": "ped_speed",
                        "level": level,
                        "level_index": index,
                        "detector": "on_policy",
                        "collision": collides + 0.1 * index + 0.01 * seed,
                        "goal": 0.5,
                        "ratio": 1.2,
                    }
                )
            roc += [
                {**base, "condition": "mask_pos", "level": "share=1", "detector": "var", "fpr": x, "tpr": x}
                for x in (0.0, 1.0)
            ]
            bins += [
                {
                    **base,
                    "condition": "clean",
                    "level": "clean",
                    "bin": 0,
                    "mean_prob": 0.05,
                    "frequency": 0.1,
                    "count": 4,
                }
            ]
    data = {"battery": pd.DataFrame(rows), "roc": pd.DataFrame(roc), "reliability": pd.DataFrame(bins)}
    files = writer.write(data, tmp_path, "battery", "a title", "commit x")
    assert all(f.exists() for f in files) and {f.suffix for f in files} == {".md", ".csv", ".png"}
    summary = pd.read_csv(tmp_path / "battery.csv")
    top = summary[(summary["model"] == "aware") & (summary["detector"] == "var") & (summary["level"] == "share=1")]
    assert top["auroc"].iloc[0] == pytest.approx(0.81) and top["seeds"].iloc[0] == 3
    assert top["values"].iloc[0] == "impossible"
    shifted = summary[(summary["condition"] == "ped_speed") & (summary["detector"] == "var")]
    assert set(shifted["values"]) == {"beyond"} and len(shifted) == 6
    # On policy: aware - unaware per seed is -0.2 at every level and seed.
    paired = pd.read_csv(tmp_path / "battery_on_policy.csv")
    assert list(paired["condition"]) == ["clean", "ped_speed", "ped_speed", "ped_speed"]
    assert paired["collision_diff"].to_numpy() == pytest.approx(-0.2) and (paired["seeds"] == 3).all()
    assert paired["goal_diff"].to_numpy() == pytest.approx(0.0)
    assert {f.name for f in files} >= {"battery_shifts.png", "battery_on_policy.png", "battery_severity.png"}
    text = (tmp_path / "battery.md").read_text()
    assert "on policy, aware against unaware (paired by seed)" in text and "| ped_speed | speed=2m/s |" in text
    mono = pd.read_csv(tmp_path / "battery_monotonicity.csv")
    assert np.allclose(mono["rho"], 1.0)  # every seed's AUROC and ratio rise with the level
    text = (tmp_path / "battery.md").read_text()
    assert text.startswith("# a title") and "| mask_pos | share=1 | impossible | 0.81 ± 0.01 |" in text


def test_every_shift_lies_outside_the_training_environment():
    from safenav.battery import SHIFTS

    train = EnvConfig()
    assert set(SHIFTS) == {"ped_speed", "ped_radius", "turn", "speed_change", "head_on", "behaviour"}
    for condition, levels in SHIFTS.items():
        assert len(levels) >= 3 and len({lv.name for lv in levels}) == len(levels), condition
        for shift in levels:
            env = shift.apply(train)
            if shift.changes_mid_episode:
                assert isinstance(env.policy, ShiftedPedestrian) and env.policy.after == 10
                assert shift.first_step(train.dt) == 11  # velocities chosen at step 10 are observed at step 11
            elif condition != "behaviour" or dict(shift.env)["pedestrian"] != "ga3c":
                assert env != train and shift.first_step(train.dt) == 0
    speeds = [dict(s.env)["pedestrian_speed"] for s in SHIFTS["ped_speed"]]
    assert speeds == sorted(speeds) and min(speeds) > train.pedestrian_speed
    low, high = train.crossing_angle
    assert all(dict(s.env)["crossing_angle"][0] >= high for s in SHIFTS["head_on"])
    with pytest.raises(ValueError, match="unknown environment field"):
        Shift("bad", (("pedestrian_sped", 2.0),))
    with pytest.raises(ValueError, match="unknown values"):
        Shift("bad", values="novel")


def test_a_shifted_pedestrian_changes_its_goal_and_speed_at_its_step():
    from safenav.env.environment import PedestrianAvoidanceVectorEnv
    from safenav.env.pedestrians import NonCooperativePedestrian

    env = PedestrianAvoidanceVectorEnv(3, pedestrian="noncooperative")
    env.reset(seed=0)
    state = env.sim.state
    base = NonCooperativePedestrian()
    shifted = ShiftedPedestrian(base, math.pi / 2, 2.0, after=1)
    state.steps[:] = [0, 1, 5]
    to_old = np.array([state.ped_goal_x - state.ped_x, state.ped_goal_y - state.ped_y])  # (2, n_envs)
    speed_old = state.ped_speed.copy()
    bx, by = base.velocities(state, 0.1)
    sx, sy = shifted.velocities(state, 0.1)
    to_new = np.array([state.ped_goal_x - state.ped_x, state.ped_goal_y - state.ped_y])
    # Only the episode at step 1 changes its mind: its goal turned 90 degrees about the pedestrian, twice as fast.
    np.testing.assert_allclose(to_new[:, [0, 2]], to_old[:, [0, 2]])
    np.testing.assert_allclose([sx[0], sy[0], sx[2], sy[2]], [bx[0], by[0], bx[2], by[2]])
    np.testing.assert_allclose(to_new[:, 1], [-to_old[1, 1], to_old[0, 1]])
    np.testing.assert_allclose(state.ped_speed, speed_old * [1, 2, 1])
    heading = np.array([sx[1], sy[1]]) / math.hypot(sx[1], sy[1])
    np.testing.assert_allclose(heading, to_new[:, 1] / np.linalg.norm(to_new[:, 1]))
    assert math.hypot(sx[1], sy[1]) == pytest.approx(min(2 * speed_old[1], np.linalg.norm(to_new[:, 1]) / 0.1))
    with pytest.raises(ValueError, match="speed_factor must be > 0"):
        ShiftedPedestrian(base, 0.0, 0.0)
    with pytest.raises(ValueError, match="one pedestrian"):
        ShiftedPedestrian(base).check_crowd(3)


def test_shift_rows_score_the_shifted_episodes_against_the_clean_ones(episodes):
    from safenav.battery import SHIFTS, shift_rows

    ensemble, batch = episodes
    labels = np.zeros(len(batch.episode))
    labels[::5] = 1.0
    clean = run_battery(
        ensemble, batch.obs, batch.actions, batch.episode, labels, batch.obs, batch.episode, 3, {"none": ()}, (1,)
    )
    agent = EnsembleAgent(ensemble, CostWeights(200.0), 6, generator=torch.Generator().manual_seed(1), dropout=False)
    for shift in (SHIFTS["ped_radius"][-1], SHIFTS["turn"][-1]):
        env = shift.apply(EnvConfig())
        shifted = rollout(agent, env, 6, seed=5)
        rows = shift_rows(
            ensemble,
            "x",
            0,
            shift,
            shifted.obs,
            shifted.actions,
            shifted.episode,
            np.zeros(len(shifted.episode)),
            env.dt,
            clean,
            batch.episode,
            batch.obs,
            batch.episode,
            3,
            (1,),
        )
        by = {r["detector"]: r for r in rows}
        assert set(by) == {"var", "var_ensemble", "var_dropout", "knn_k1", "var_spread", "calibration"}
        assert all(0.0 <= by[d]["auroc"] <= 1.0 for d in ("var", "knn_k1"))
        if shift.name.startswith("radius"):  # the radius is part of the observation: every window is far
            assert by["knn_k1"]["auroc"] == 1.0
    # A mid-episode change that comes after every episode ended leaves no step to score.
    late = Shift("late", turn_deg=10.0)  # observed from step 11 at dt 0.1
    short = np.zeros(3, dtype=np.int64)
    assert (
        shift_rows(
            ensemble,
            "x",
            0,
            late,
            batch.obs[:3],
            batch.actions[:3],
            short,
            np.zeros(3),
            0.1,
            clean,
            batch.episode,
            batch.obs,
            batch.episode,
            3,
            (1,),
        )
        == []
    )


def test_a_mid_episode_change_shows_first_at_its_first_step(episodes):
    from safenav.battery import SHIFTS
    from safenav.detection import _positions

    ensemble, _ = episodes
    shift = SHIFTS["turn"][-1]
    runs = {}
    for name, env in (("plain", EnvConfig()), ("shifted", shift.apply(EnvConfig()))):
        agent = EnsembleAgent(
            ensemble, CostWeights(200.0), 6, generator=torch.Generator().manual_seed(1), dropout=False
        )
        runs[name] = rollout(agent, env, 6, seed=5)
    first = shift.first_step(EnvConfig().dt)
    plain, shifted = runs["plain"], runs["shifted"]
    for e in range(6):
        a, b = plain.obs[plain.episode == e], shifted.obs[shifted.episode == e]
        np.testing.assert_array_equal(a[:first], b[:first])  # the same states up to the change
        if min(len(a), len(b)) > first:
            assert not np.array_equal(a[first], b[first])  # its velocities show in the next observation
    assert (_positions(shifted.episode) >= first).any()
