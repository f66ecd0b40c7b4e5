"""Zero-velocity baseline: every predicted frame repeats the last observed one.

Martinez, Black and Romero, "On human motion prediction using recurrent neural networks", CVPR 2017,
section 4, showed this parameter-free baseline beats the recurrent models of the time at short
horizons; it is the sanity check with published values for the H3.6M protocols. It has no parameters
and no configuration (`trainable` is False, so a trainer skips it).
"""

from __future__ import annotations

from dataclasses import dataclass

from torch import Tensor

from . import register
from .base import Feedback, ForecastModel


@dataclass(frozen=True)
class ZeroVelocityConfig:
    """No hyper-parameters."""


@register("zero_velocity", ZeroVelocityConfig)
class ZeroVelocity(ForecastModel):
    """Repeat the last observed frame `horizon` times."""

    trainable = False

    def forward(self, observed: Tensor, horizon: int, feedback: Feedback | None = None) -> Tensor:
        self.check_input(observed, horizon)
        last = observed[:, -1:] if feedback is None else feedback(observed[:, -1])[:, None]
        return last.expand(-1, int(horizon), -1).clone()
