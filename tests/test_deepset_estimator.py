"""The set-input estimator: a permutation-invariant encoder over the crowd's slots, then each member's LSTM."""

from __future__ import annotations

import io

import numpy as np
import pytest
import torch

from pipelines.planning.config import ConfigError, build_job, compose_config
from safenav.agent.estimator import find_estimator, load_estimator, save_estimator
from safenav.agent.estimators.deepset import DeepSetConfig, DeepSetEnsemble
from safenav.agent.mpc import CostWeights
from safenav.agent.policy import EnsembleAgent
from safenav.env.primitives import NUM_PRIMITIVES
from safenav.env.sim import SLOT_WIDTH, EnvConfig, obs_dim
from safenav.training import Session, TrainConfig, rollout, train_session

N, HISTORY, BATCH = 4, 4, 6


def model(**settings) -> DeepSetEnsemble:
    config = DeepSetConfig(obs_dim=obs_dim(N), num_members=3, num_dropout_samples=4, **settings)
    return DeepSetEnsemble(config, generator=torch.Generator().manual_seed(3)).eval()


def crowd_steps(lead: tuple[int, ...], present: torch.Tensor | None = None, seed: int = 0) -> torch.Tensor:
    """Random crowd steps ``(*lead, 6N + 2 + P)``: slots (present unless ``present`` says), goal, one-hot action."""
    g = torch.Generator().manual_seed(seed)
    slots = torch.randn(*lead, N, SLOT_WIDTH, generator=g) * 2
    slots[..., 5] = 1.0 if present is None else present.float()
    goal = torch.randn(*lead, 2, generator=g) * 4
    action = torch.nn.functional.one_hot(torch.randint(NUM_PRIMITIVES, lead, generator=g), NUM_PRIMITIVES).float()
    return torch.cat([slots.reshape(*lead, -1), goal, action], dim=-1)


def permute_slots(x: torch.Tensor, order: list[int]) -> torch.Tensor:
    slots = x[..., : SLOT_WIDTH * N].reshape(*x.shape[:-1], N, SLOT_WIDTH)[..., order, :]
    return torch.cat([slots.reshape(*x.shape[:-1], -1), x[..., SLOT_WIDTH * N :]], dim=-1)


def decide(est: DeepSetEnsemble, steps: torch.Tensor, valid: torch.Tensor, seed: int = 7, dropout: bool = True):
    history, obs = steps[:, :HISTORY], steps[:, HISTORY, : obs_dim(N)]
    with torch.no_grad():
        return est.primitive_samples(
            history, valid, obs, generator=torch.Generator().manual_seed(seed), dropout=dropout
        )


@pytest.mark.parametrize("pooling", ["sum", "max"])
@pytest.mark.parametrize("sites", [("output",), ("input", "recurrent", "output")])
def test_the_prediction_is_the_same_for_every_order_of_the_slots(pooling, sites):
    est = model(pooling=pooling, dropout_sites=sites)
    steps, valid = crowd_steps((BATCH, HISTORY + 1)), torch.ones(BATCH, HISTORY, dtype=torch.bool)
    samples = decide(est, steps, valid)
    assert samples.shape == (3, 4, BATCH, NUM_PRIMITIVES)
    torch.testing.assert_close(decide(est, permute_slots(steps, [2, 0, 3, 1]), valid), samples, atol=1e-6, rtol=0)
    windows = steps.expand(3, -1, -1, -1)
    logits = est.sequence_logits(windows, torch.ones(3, BATCH, HISTORY + 1, dtype=torch.bool), dropout=False)
    permuted = est.sequence_logits(
        permute_slots(windows, [3, 2, 1, 0]), torch.ones_like(windows[..., 0], dtype=torch.bool), dropout=False
    )
    torch.testing.assert_close(permuted, logits, atol=1e-6, rtol=0)


@pytest.mark.parametrize("pooling", ["sum", "max"])
def test_an_empty_slot_adds_nothing_whatever_it_holds(pooling):
    est = model(pooling=pooling)
    present = torch.tensor([True, False, True, False]).expand(BATCH, HISTORY + 1, N)
    steps, valid = crowd_steps((BATCH, HISTORY + 1), present), torch.ones(BATCH, HISTORY, dtype=torch.bool)
    zeroed = steps.clone()
    slots = zeroed[..., : SLOT_WIDTH * N].view(BATCH, HISTORY + 1, N, SLOT_WIDTH)
    slots[..., [1, 3], :] = 0.0
    torch.testing.assert_close(decide(est, zeroed, valid), decide(est, steps, valid), atol=0, rtol=0)


def test_no_pedestrian_at_all_gives_finite_predictions():
    est = model(pooling="max")
    steps = crowd_steps((BATCH, HISTORY + 1), torch.zeros(BATCH, HISTORY + 1, N, dtype=torch.bool))
    samples = decide(est, steps, torch.ones(BATCH, HISTORY, dtype=torch.bool))
    assert torch.isfinite(samples).all()


def test_a_decision_is_the_training_window_that_ends_in_each_primitive():
    """Without dropout, primitive k's P at a decision equals sigmoid of the window whose last action is k."""
    est = model(dropout_sites=("input", "recurrent", "output"))
    steps = crowd_steps((BATCH, HISTORY + 1))
    valid = torch.ones(BATCH, HISTORY + 1, dtype=torch.bool)
    valid[:2, :2] = False  # two short histories, left-padded
    steps[~valid] = 0.0
    samples = decide(est, steps, valid[:, :HISTORY], dropout=False)  # (M, S, B, P)
    for k in range(NUM_PRIMITIVES):
        windows = steps.clone()
        windows[:, HISTORY, obs_dim(N) :] = torch.nn.functional.one_hot(torch.tensor(k), NUM_PRIMITIVES).float()
        with torch.no_grad():
            logits = est.sequence_logits(windows.expand(3, -1, -1, -1), valid.expand(3, -1, -1), dropout=False)
        for s in range(4):
            torch.testing.assert_close(samples[:, s, :, k], torch.sigmoid(logits), atol=1e-6, rtol=0)


def test_members_differ_and_dropout_samples_differ():
    est = model()
    steps, valid = crowd_steps((BATCH, HISTORY + 1)), torch.ones(BATCH, HISTORY, dtype=torch.bool)
    samples = decide(est, steps, valid)
    assert not torch.allclose(samples[0], samples[1])  # members have their own encoders and LSTMs
    assert not torch.allclose(samples[:, 0], samples[:, 1])  # output masks make the samples
    same = decide(est, steps, valid, dropout=False)
    assert torch.equal(same[:, 0], same[:, 3])


def test_training_reaches_the_encoder_and_a_crowd_session_learns():
    config = DeepSetConfig(obs_dim=obs_dim(5), num_members=2)
    est = DeepSetEnsemble(config, generator=torch.Generator().manual_seed(0))
    x = torch.zeros(2, 8, HISTORY + 1, config.input_size)
    x[..., 0:2], x[..., 5] = torch.randn(2, 8, HISTORY + 1, 2), 1.0
    est.sequence_logits(x, torch.ones(2, 8, HISTORY + 1, dtype=torch.bool)).sum().backward()
    assert est.encoder_weight1.grad.abs().sum() > 0 and est.encoder_weight2.grad.abs().sum() > 0
    env = EnvConfig(num_pedestrians=5, pedestrian="labrvo", dt=0.2)
    train = TrainConfig(num_cycles=2, episodes_per_cycle=8, train_steps_per_cycle=3)
    session = Session(3, env, config, train)
    initial = {k: v.clone() for k, v in session.ensemble.state_dict().items()}
    while not session.finished:
        session.run_cycle()
    assert len(session.cycles) == 2 and all(np.isfinite(c["loss"]) for c in session.cycles)
    trained = session.ensemble.state_dict()
    for name in ("encoder_weight1", "encoder_weight2", "lstm.weight_ih", "lstm.head_weight"):
        assert not torch.equal(trained[name], initial[name]), name  # the encoder trains with the LSTM
    again = train_session(3, env, config, train)
    np.testing.assert_equal(again.cycles, session.cycles)  # same seed, same numbers (NaN times included)
    assert all(torch.equal(again.ensemble.state_dict()[k], v) for k, v in trained.items())


def test_save_load_and_the_agent_drive_a_crowd():
    est = DeepSetEnsemble(DeepSetConfig(obs_dim=obs_dim(5)), generator=torch.Generator().manual_seed(1)).eval()
    buffer = io.BytesIO()
    save_estimator(est, buffer)
    loaded = load_estimator(buffer.getvalue())
    assert isinstance(loaded, DeepSetEnsemble) and loaded.config == est.config
    assert all(torch.equal(a, b) for a, b in zip(loaded.state_dict().values(), est.state_dict().values(), strict=True))
    agent = EnsembleAgent(loaded, CostWeights(lambda_var=200.0), 3, generator=torch.Generator().manual_seed(0))
    batch = rollout(agent, EnvConfig(num_pedestrians=5, pedestrian="labrvo"), 3, seed=100)
    assert np.all(batch.collision | batch.goal | batch.timeout) and batch.var_sum.max() > 0


def test_bad_settings_are_refused_with_the_valid_choices():
    assert find_estimator("deepset") is DeepSetEnsemble
    with pytest.raises(ValueError, match=r"6 N \+ 2 with N >= 2.*got 7"):
        DeepSetConfig()
    with pytest.raises(ValueError, match=r"unknown pooling 'mean'; valid: \['sum', 'max'\]"):
        DeepSetConfig(obs_dim=obs_dim(5), pooling="mean")
    with pytest.raises(ValueError, match="unknown dropout site"):
        DeepSetConfig(obs_dim=obs_dim(5), dropout_sites=("hidden",))
    with pytest.raises(ValueError, match="encoder_size"):
        DeepSetConfig(obs_dim=obs_dim(5), encoder_size=0)
    with pytest.raises(ValueError, match=r"inputs must have shape \(num_members=3"):
        model().sequence_logits(
            torch.zeros(2, 1, 5, obs_dim(N) + NUM_PRIMITIVES), torch.ones(2, 1, 5, dtype=torch.bool)
        )


def test_the_sweep_refuses_an_estimator_its_job_code_does_not_hash():
    with pytest.raises(
        ConfigError,
        match=r"model\.estimator=deepset: the sweep's job code does not hash.*valid: \['lstm', 'pairwise'\]",
    ):
        build_job(compose_config(["model.estimator=deepset", "+scenario=clean"]))
    with pytest.raises(ConfigError, match=r"does not hash the estimator module safenav\.agent\.estimators\.deepset"):
        build_job(
            compose_config(["model.estimator=safenav.agent.estimators.deepset:DeepSetEnsemble", "+scenario=clean"])
        )
    # Found through another module that imports it: refused by the class's own module.
    with pytest.raises(ConfigError, match=r"does not hash the estimator module safenav\.agent\.estimators\.deepset"):
        build_job(compose_config(["model.estimator=pipelines.crowd_study:DeepSetEnsemble", "+scenario=clean"]))
