"""ERD: Encoder-Recurrent-Decoder.

Fragkiadaki, Levine, Felsen and Malik, "Recurrent Network Models for Human Dynamics", ICCV 2015,
configured as in the comparisons of Martinez et al. 2017 and the HMR paper (CVPR 2019): a
fully-connected encoder (500 ReLU -> 500), two LSTM layers of 1000 units, a fully-connected decoder
(500 ReLU -> 100 ReLU -> D).

Choices where the papers are silent:
- The encoder's second layer is linear (it feeds the LSTM, whose gates are themselves non-linear);
  the decoder's hidden layers use ReLU and its last layer is linear.
- Non-residual by default, as in the original (the decoder outputs the next pose);
  `residual=True` adds the input frame instead (predicting velocities).
- Conditioning: the network steps through the observed frames (teacher forcing), its output after
  p_t is the first prediction, then it is fed its own predictions, like the other models here.
- The original's training-time input-noise curriculum is a trainer concern, not part of the model.
- PyTorch's default initialisation; no dropout; LSTM layers are `nn.LSTMCell`s (see `LSTMStack`).
"""

from __future__ import annotations

from dataclasses import dataclass

from torch import Tensor, nn

from . import register
from .base import Feedback, ForecastModel, LSTMStack, residual_rollout


@dataclass(frozen=True)
class ERDConfig:
    """Layer widths of encoder, LSTM and decoder; residual: add the input to the output."""

    encoder: int = 500
    hidden: int = 1000
    layers: int = 2
    decoder: int = 500
    decoder_bottleneck: int = 100
    residual: bool = False

    def __post_init__(self) -> None:
        sizes = (self.encoder, self.hidden, self.layers, self.decoder, self.decoder_bottleneck)
        if min(sizes) < 1:
            raise ValueError(f"all ERD sizes must be >= 1, got {sizes}")


@register("erd", ERDConfig)
class ERD(ForecastModel):
    """Dense encoder, stacked LSTM, dense decoder, fed its own predictions."""

    def __init__(self, dim: int, config: ERDConfig | None = None) -> None:
        super().__init__(dim, config)
        config = self.config
        self.encoder = nn.Sequential(
            nn.Linear(dim, config.encoder), nn.ReLU(), nn.Linear(config.encoder, config.encoder)
        )
        self.lstm = LSTMStack(config.encoder, config.hidden, config.layers)
        self.decoder = nn.Sequential(
            nn.Linear(config.hidden, config.decoder),
            nn.ReLU(),
            nn.Linear(config.decoder, config.decoder_bottleneck),
            nn.ReLU(),
            nn.Linear(config.decoder_bottleneck, dim),
        )

    def _step(self, frame: Tensor, state: list) -> tuple[Tensor, list]:
        top, state = self.lstm(self.encoder(frame), state)
        return self.decoder(top), state

    def forward(self, observed: Tensor, horizon: int, feedback: Feedback | None = None) -> Tensor:
        self.check_input(observed, horizon)
        # The encoder MLP is per-frame, so the observed prefix goes through it in one batch.
        _, state = self.lstm.run(self.encoder(observed[:, :-1]))
        return residual_rollout(self._step, observed[:, -1], state, int(horizon),
                                residual=self.config.residual, feedback=feedback)  # fmt: skip
