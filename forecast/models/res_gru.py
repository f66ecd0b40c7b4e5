"""Residual GRU sequence-to-sequence baseline.

Martinez, Black and Romero, "On human motion prediction using recurrent neural networks", CVPR 2017,
configured as in the HMR paper's Table 3 (6,684,726 parameters at D = 54): two untied GRU cells of
1024 units, an encoder run over observed frames p_1..p_{t-1} and a decoder that starts from the last
observed frame p_t; output y = Linear(h) + input (a residual connection, so it predicts velocities);
the decoder is fed its own predictions at every step, in training too ("sampling-based loss").

Choices where the paper is silent or PyTorch differs:
- "Untied": encoder and decoder have separate weights, which is what gives the 6.68 M count (two
  cells); Martinez et al.'s code also offers a tied variant.
- PyTorch's GRU applies the reset gate after the recurrent matrix product (the cuDNN variant);
  TensorFlow's GRUCell applies it before. The parameter count in TensorFlow's convention (one bias
  vector per layer, `count_parameters(tf_biases=True)`) is the paper's.
- The encoder is one `nn.GRU` call over the whole observed prefix (its input projection is batched
  over time); the decoder is an `nn.GRUCell` stepped one frame at a time. With a single observed
  frame the encoder is skipped and the decoder starts from a zero state.
- PyTorch's default initialisation; no dropout.
"""

from __future__ import annotations

from dataclasses import dataclass

from torch import Tensor, nn

from . import register
from .base import Feedback, ForecastModel, gru_cell, linear, residual_rollout


@dataclass(frozen=True)
class ResGRUConfig:
    """hidden: GRU units of both the encoder and the decoder cell."""

    hidden: int = 1024

    def __post_init__(self) -> None:
        if self.hidden < 1:
            raise ValueError(f"hidden must be >= 1, got {self.hidden}")


@register("res_gru", ResGRUConfig)
class ResGRU(ForecastModel):
    """Encoder GRU, untied decoder GRU cell, residual linear output."""

    def __init__(self, dim: int, config: ResGRUConfig | None = None) -> None:
        super().__init__(dim, config)
        config = self.config
        self.encoder = nn.GRU(dim, config.hidden, batch_first=True)
        self.decoder = nn.GRUCell(dim, config.hidden)
        self.out = nn.Linear(config.hidden, dim)

    def _step(self, frame: Tensor, state: Tensor | None) -> tuple[Tensor, Tensor]:
        state = gru_cell(self.decoder, frame, state)
        return linear(self.out, state), state

    def forward(self, observed: Tensor, horizon: int, feedback: Feedback | None = None) -> Tensor:
        self.check_input(observed, horizon)
        state = None
        if observed.shape[1] > 1:
            state = self.encoder(observed[:, :-1])[1][0]
        return residual_rollout(self._step, observed[:, -1], state, int(horizon),
                                feedback=feedback)  # fmt: skip
