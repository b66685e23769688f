"""The estimator ``deepset``: a permutation-invariant encoder over a crowd's pedestrian slots, then the LSTM.

The set-input design of the crowd issue, trained in crowds. A crowd's observation (``6 N + 2`` floats:
:data:`~safenav.env.sim.SLOT_FIELDS` slots nearest first, then the goal) carries N slots in an order that
changes whenever two pedestrians swap ranks. Each member encodes every present slot on its own, by the
same small network phi (position, velocity and radius, 5 floats -> ``encoder_size``; two layers, ReLU),
and pools the codes over the present slots (Zaheer et al. 2017, Deep Sets):

    z_t = pool_i phi(slot_i)      over the slots i present at step t (an empty slot adds nothing)

``sum`` pooling (the default) keeps how many pedestrians there are; ``max`` keeps the strongest code of
each unit. The pooled code, the goal and the one-hot action are one step's input to the member's LSTM
(:class:`~safenav.agent.ensemble.LSTMEnsemble`, whose ``obs_dim`` is ``encoder_size + 2``), which judges
the window as the one-pedestrian model does. So the prediction is the same for every order of the slots
and for any number of empty ones, and the model sees the whole crowd at once, unlike the pairwise design
(:mod:`safenav.agent.estimators.pairwise`), which judges each pedestrian alone and composes.

Every member has its own encoder (the ensemble's members share nothing, so each one's bootstrap sample
alone shapes it). MC-dropout is the LSTM's, on the sites ``dropout_sites`` (``input`` is the pooled code,
the goal and the action). Both training and decisions run torch's operations (autograd trains the encoder
through the LSTM); the compiled kernels of the LSTM ensemble take one input for all members, and these
inputs differ by member.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import torch
from torch import nn

from safenav._config import require_int
from safenav.agent.ensemble import DEFAULT_DROPOUT_SITES, EnsembleConfig, LSTMEnsemble
from safenav.agent.estimator import EstimatorConfig, adam
from safenav.env.sim import SLOT_FIELDS, SLOT_WIDTH, obs_dim

__all__ = ["ESTIMATOR", "POOLINGS", "DeepSetConfig", "DeepSetEnsemble"]

POOLINGS = ("sum", "max")
#: The slot's features the encoder reads: position, velocity, radius (the first five floats of a slot).
_FEATURES = slice(0, 5)
_PRESENT = SLOT_FIELDS["pedestrian_present"].start


def _num_pedestrians(width: int) -> int | None:
    n, rest = divmod(width - 2, SLOT_WIDTH)
    return n if rest == 0 and n >= 2 else None


@dataclass(frozen=True)
class DeepSetConfig(EstimatorConfig):
    """The set encoder's configuration: the shared settings (``obs_dim`` a crowd's ``6 N + 2``), the encoder's
    width and pooling, and the LSTM's own settings (as :class:`~safenav.agent.ensemble.EnsembleConfig`'s)."""

    encoder_size: int = 16
    pooling: str = "sum"
    hidden_size: int = 16
    dropout_sites: tuple[str, ...] = DEFAULT_DROPOUT_SITES

    def __post_init__(self) -> None:
        super().__post_init__()
        if _num_pedestrians(self.obs_dim) is None:
            raise ValueError(
                f"obs_dim must be a crowd's observation width 6 N + 2 with N >= 2 (e.g. {obs_dim(5)} for N = 5: "
                f"safenav.env.sim.obs_dim(N)), got {self.obs_dim}"
            )
        require_int("encoder_size", self.encoder_size, 1)
        if self.pooling not in POOLINGS:
            raise ValueError(f"unknown pooling {self.pooling!r}; valid: {list(POOLINGS)}")
        object.__setattr__(self, "dropout_sites", self.lstm_config().dropout_sites)  # checked and as a tuple

    @classmethod
    def estimator_class(cls) -> type[DeepSetEnsemble]:
        return DeepSetEnsemble

    @property
    def num_pedestrians(self) -> int:
        return _num_pedestrians(self.obs_dim)

    def lstm_config(self) -> EnsembleConfig:
        """The members' LSTMs: the shared settings with the pooled code and the goal as the observation."""
        shared = {f.name: getattr(self, f.name) for f in fields(EstimatorConfig)}
        return EnsembleConfig(
            **{**shared, "obs_dim": self.encoder_size + 2},
            hidden_size=self.hidden_size,
            dropout_sites=self.dropout_sites,
            training_backend="torch",
        )


class DeepSetEnsemble(nn.Module):
    """``num_members`` set encoders, each feeding its own LSTM (see the module docstring)."""

    config_class = DeepSetConfig

    def __init__(self, config: DeepSetConfig | None = None, *, generator: torch.Generator | None = None) -> None:
        if config is not None and not isinstance(config, DeepSetConfig):
            raise ValueError(f"config must be a DeepSetConfig or None, got {config!r}")
        super().__init__()
        self.config = config = config or DeepSetConfig(obs_dim=obs_dim(5))
        m, e, f = config.num_members, config.encoder_size, _FEATURES.stop - _FEATURES.start

        # nn.Linear's initialisation: U(-1/sqrt(fan_in), 1/sqrt(fan_in)) for weights and biases.
        def uniform(fan_in: int, *shape: int) -> nn.Parameter:
            bound = fan_in**-0.5
            return nn.Parameter(torch.empty(*shape).uniform_(-bound, bound, generator=generator))

        self.encoder_weight1 = uniform(f, m, f, e)
        self.encoder_bias1 = uniform(f, m, e)
        self.encoder_weight2 = uniform(e, m, e, e)
        self.encoder_bias2 = uniform(e, m, e)
        self.lstm = LSTMEnsemble(config.lstm_config(), generator=generator)

    @property
    def num_pedestrians(self) -> int:
        return self.config.num_pedestrians

    def encode(self, x: torch.Tensor, per_member: bool = False) -> torch.Tensor:
        """Steps ``(..., 6 N + 2 [+ P])`` (one input for all members) or, ``per_member``, ``(M, ..., 6 N + 2 [+ P])``
        (each member its own rows) -> ``(M, ..., encoder_size + 2 [+ P])``: the pooled code, then the goal (and
        the action) as given."""
        cfg = self.config
        n, m = cfg.num_pedestrians, cfg.num_members
        width = SLOT_WIDTH * n
        lead = x.shape[1:-1] if per_member else x.shape[:-1]
        slots = x[..., :width].reshape(*x.shape[:-1], n, SLOT_WIDTH)
        features, present = slots[..., _FEATURES], slots[..., _PRESENT : _PRESENT + 1] > 0.5
        rest = x[..., width:]
        if not per_member:
            features, present, rest = features.unsqueeze(0), present.unsqueeze(0), rest.unsqueeze(0)
        # (M, rows, N, 5) through the members' own two layers, every step and slot a row
        flat = features.expand(m, *lead, n, features.shape[-1]).reshape(m, -1, features.shape[-1])
        hidden = torch.relu(torch.baddbmm(self.encoder_bias1[:, None], flat, self.encoder_weight1))
        codes = torch.baddbmm(self.encoder_bias2[:, None], hidden, self.encoder_weight2)
        codes = codes.reshape(m, *lead, n, cfg.encoder_size)
        present = present.expand(m, *lead, n, 1)
        if cfg.pooling == "sum":
            pooled = (codes * present).sum(-2)
        else:  # max over the present slots; no slot present gives zeros
            pooled = codes.masked_fill(~present, float("-inf")).amax(-2)
            pooled = torch.where(present.any(-2), pooled, torch.zeros_like(pooled))
        return torch.cat([pooled, rest.expand(m, *lead, rest.shape[-1])], dim=-1)

    def sequence_logits(
        self, inputs: torch.Tensor, valid: torch.Tensor, generator: torch.Generator | None = None, dropout: bool = True
    ) -> torch.Tensor:
        """Collision logits of training windows: inputs ``(M, B, T, 6 N + 2 + P)``, valid ``(M, B, T)`` -> ``(M, B)``."""
        cfg = self.config
        if inputs.dim() != 4 or inputs.shape[0] != cfg.num_members or inputs.shape[3] != cfg.input_size:
            raise ValueError(
                f"inputs must have shape (num_members={cfg.num_members}, batch, steps, {cfg.input_size}), "
                f"got {tuple(inputs.shape)}"
            )
        return self.lstm.sequence_logits(
            self.encode(inputs, per_member=True), valid, generator=generator, dropout=dropout
        )

    def optimizer(self, learning_rate: float) -> torch.optim.Optimizer:
        return adam(self.parameters(), learning_rate)

    def primitive_samples(
        self,
        history: torch.Tensor,
        history_valid: torch.Tensor,
        obs: torch.Tensor,
        generator: torch.Generator | None = None,
        dropout: bool = True,
    ) -> torch.Tensor:
        """P(collision) of every primitive: history ``(B, l, 6N+2+P)``, valid ``(B, l)``, obs ``(B, 6N+2)`` ->
        ``(M, S, B, P)``, as :meth:`LSTMEnsemble.primitive_samples` with each member's own encoding."""
        cfg, lstm = self.config, self.lstm
        b = obs.shape[0]
        if obs.shape != (b, cfg.obs_dim) or history.shape != (b, cfg.history_length, cfg.input_size):
            raise ValueError(
                f"obs must be (batch, {cfg.obs_dim}) and history (batch, {cfg.history_length}, {cfg.input_size}), "
                f"got {tuple(obs.shape)} and {tuple(history.shape)}"
            )
        if history_valid.shape != (b, cfg.history_length):
            raise ValueError(f"history_valid must be ({b}, {cfg.history_length}), got {tuple(history_valid.shape)}")
        m, s = cfg.num_members, cfg.num_dropout_samples
        masks = lstm.draw_masks(s * b, generator, enabled=dropout)
        # Without input or recurrent masks every dropout sample of a member runs the same LSTM: run it once
        # per episode and let the output masks make the samples (rows = episodes), else row = sample * B + episode.
        shared = masks["input"] is None and masks["recurrent"] is None
        reps = 1 if shared else s
        hist = self.encode(history)  # (M, B, l, E + 2 + P)
        x_obs = self.encode(obs)  # (M, B, E + 2)

        def rows(t: torch.Tensor) -> torch.Tensor:
            return t.unsqueeze(1).expand(m, reps, *t.shape[1:]).reshape(m, reps * b, *t.shape[2:])

        valid = history_valid.unsqueeze(0).expand(m, b, cfg.history_length)
        h, c = lstm._run_history(rows(hist), rows(valid), masks)
        h_last = lstm._last_step(h, c, rows(x_obs), masks)
        return lstm._head_samples(h_last, masks["output"], shared, b)


ESTIMATOR = DeepSetEnsemble
