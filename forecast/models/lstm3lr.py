"""LSTM-3LR: three stacked LSTM layers with a linear read-out.

Fragkiadaki, Levine, Felsen and Malik, "Recurrent Network Models for Human Dynamics", ICCV 2015,
section 4 (the "LSTM-3LR" baseline): 3 LSTM layers of 1000 units, a linear output layer, trained
as a next-frame predictor.

Configuration and choices where the paper is silent:
- hidden 1000, layers 3 (the paper's); output y = Linear(h3), non-residual as in the original
  (`residual=True` adds the input frame, i.e. predicts velocities, as Martinez et al. 2017 do).
- Conditioning: the network steps through all observed frames p_1..p_t (teacher forcing), its
  output after p_t is the first prediction, and from then on it is fed its own predictions. This is
  the same recurrence as "encode p_1..p_{t-1}, start decoding from p_t" used by the other models.
- The original's training-time input-noise curriculum is a trainer concern, not part of the model.
- PyTorch's default initialisation; no dropout; layers are `nn.LSTMCell`s (see `LSTMStack`).
"""

from __future__ import annotations

from dataclasses import dataclass

from torch import Tensor, nn

from . import register
from .base import Feedback, ForecastModel, LSTMStack, linear, residual_rollout


@dataclass(frozen=True)
class LSTM3LRConfig:
    """hidden: units per LSTM layer; layers: stacked layers; residual: add input to output."""

    hidden: int = 1000
    layers: int = 3
    residual: bool = False

    def __post_init__(self) -> None:
        if self.hidden < 1 or self.layers < 1:
            raise ValueError(f"hidden and layers must be >= 1, got {self.hidden}, {self.layers}")


@register("lstm3lr", LSTM3LRConfig)
class LSTM3LR(ForecastModel):
    """Stacked LSTM with a linear output, fed its own predictions."""

    def __init__(self, dim: int, config: LSTM3LRConfig | None = None) -> None:
        super().__init__(dim, config)
        config = self.config
        self.lstm = LSTMStack(dim, config.hidden, config.layers)
        self.out = nn.Linear(config.hidden, dim)

    def _step(self, frame: Tensor, state: list) -> tuple[Tensor, list]:
        top, state = self.lstm(frame, state)
        return linear(self.out, top), state

    def forward(self, observed: Tensor, horizon: int, feedback: Feedback | None = None) -> Tensor:
        self.check_input(observed, horizon)
        _, state = self.lstm.run(observed[:, :-1])
        return residual_rollout(self._step, observed[:, -1], state, int(horizon),
                                residual=self.config.residual, feedback=feedback)  # fmt: skip
