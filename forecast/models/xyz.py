"""XYZ baseline: a recurrent forecaster on raw joint coordinates instead of Lie parameters.

Liu, Wu, et al., "Towards Natural and Accurate Future Motion Prediction of Humans and Animals",
CVPR 2019: the raw-coordinate baseline against which the paper shows the benefit of the Lie-algebra
representation: 3 stacked LSTM layers on joint positions (D = 3 x joints, e.g. 96 for H3.6M's 32
joints), `space = Space.POSITIONS`.

Configuration and choices where the paper is silent:
- hidden 1000 per layer (as LSTM-3LR, which it mirrors), 3 layers, linear output.
- Residual output (y = Linear(h3) + input): coordinates change little between frames, and without
  it the network must reproduce absolute positions; predicting displacements is the stronger
  baseline.
- Same conditioning and feed-back as `lstm3lr` (whose implementation this subclasses). Bone lengths
  are not constrained; the plausibility report measures their drift.
"""

from __future__ import annotations

from dataclasses import dataclass

from forecast.rollout import Space

from . import register
from .lstm3lr import LSTM3LR, LSTM3LRConfig


@dataclass(frozen=True)
class XYZConfig(LSTM3LRConfig):
    """LSTM-3LR's settings, with a residual output by default (the module docstring)."""

    residual: bool = True


@register("xyz", XYZConfig)
class XYZ(LSTM3LR):
    """Stacked LSTM on joint coordinates with a residual output."""

    space = Space.POSITIONS
