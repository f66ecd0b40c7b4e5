"""DCT-MLP: the siMLPe forecaster.

Guo, Du, Ye, Ma, Xu, Kong, Wang and Wang, "Back to MLP: A Simple Baseline for Human Motion
Prediction", WACV 2023. The t observed frames are transformed with an orthonormal DCT along time,
a spatial fully-connected layer (D -> D) mixes the channels of each DCT coefficient, a stack of
temporal blocks (each: fully-connected t -> t across coefficients, layer norm, residual) mixes the
coefficients, a second spatial layer maps back, the inverse DCT returns to frames, and the last
observed pose is added (the network predicts offsets from it). The first `out_frames` frames of the
result are the forecast, all at once.

Configuration: in_frames t = 50, out_frames = 10 (the training horizon), blocks = 48 (siMLPe's
H3.6M setting), about 0.13 M parameters at D = 54 (siMLPe's 0.14 M is at D = 66).

Choices, following the siMLPe reference code where the paper is silent:
- Layer norm over the spatial axis (D channels, per DCT coefficient) with a learned scale and shift
  per channel, eps 1e-5: siMLPe's default `layernorm_axis = 'spatial'`.
- Initialisation: each temporal layer and the output spatial layer get Xavier-uniform weights with
  gain 1e-8 and zero biases, so the untrained model starts as the zero-velocity baseline; the input
  spatial layer keeps PyTorch's default.
- Observed sequences longer than in_frames use their last in_frames frames.
- Horizons beyond out_frames: the window slides over the model's own predictions (the last in_frames
  frames of observation + forecast so far predict the next out_frames), as siMLPe does for long-term
  evaluation.
- Applied here to normalised Lie parameters (siMLPe itself works on 3-D joint positions), and
  without siMLPe's velocity loss term, which is a trainer choice.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.fft
import torch
from torch import Tensor, nn

from . import register
from .base import Feedback, ForecastModel


@dataclass(frozen=True)
class DCTMLPConfig:
    """in_frames: observed frames t; out_frames: frames per pass; blocks: temporal blocks."""

    in_frames: int = 50
    out_frames: int = 10
    blocks: int = 48

    def __post_init__(self) -> None:
        if self.in_frames < 1 or self.out_frames < 1 or self.blocks < 0:
            raise ValueError(
                "need in_frames >= 1, out_frames >= 1, blocks >= 0; got "
                f"{self.in_frames}, {self.out_frames}, {self.blocks}"
            )
        if self.out_frames > self.in_frames:
            # The inverse DCT has in_frames outputs; the forecast is its first out_frames of them.
            raise ValueError(
                f"out_frames ({self.out_frames}) must not exceed in_frames ({self.in_frames})"
            )


class TemporalBlock(nn.Module):
    """x + LayerNorm_D(FC_t(x)) on (B, t, D)."""

    def __init__(self, frames: int, dim: int) -> None:
        super().__init__()
        self.fc = nn.Linear(frames, frames)
        self.norm = nn.LayerNorm(dim, eps=1e-5)
        nn.init.xavier_uniform_(self.fc.weight, gain=1e-8)
        nn.init.zeros_(self.fc.bias)

    def forward(self, x: Tensor) -> Tensor:
        return x + self.norm(self.fc(x.transpose(1, 2)).transpose(1, 2))


@register("dct_mlp", DCTMLPConfig)
class DCTMLP(ForecastModel):
    """siMLPe: DCT, spatial FC, temporal MLP blocks, spatial FC, inverse DCT, plus last pose."""

    def __init__(self, dim: int, config: DCTMLPConfig | None = None) -> None:
        super().__init__(dim, config)
        config = self.config
        frames = config.in_frames
        # Orthonormal DCT-II as a matrix: column k is the transform of the k-th unit vector, so
        # dct @ x transforms along time and its transpose is the inverse.
        dct = scipy.fft.dct(np.eye(frames), norm="ortho", axis=0)
        self.register_buffer("dct", torch.tensor(dct, dtype=torch.float32), persistent=False)
        self.register_buffer(
            "idct", torch.tensor(dct.T.copy(), dtype=torch.float32), persistent=False
        )
        self.fc_in = nn.Linear(dim, dim)
        self.blocks = nn.Sequential(*(TemporalBlock(frames, dim) for _ in range(config.blocks)))
        self.fc_out = nn.Linear(dim, dim)
        nn.init.xavier_uniform_(self.fc_out.weight, gain=1e-8)
        nn.init.zeros_(self.fc_out.bias)

    @property
    def min_observed(self) -> int:
        return self.config.in_frames

    def predict_chunk(self, window: Tensor) -> Tensor:
        """One pass: (B, in_frames, D) -> the next (B, out_frames, D)."""
        z = self.fc_out(self.blocks(self.fc_in(self.dct @ window)))
        return (self.idct[: self.config.out_frames] @ z) + window[:, -1:]

    def forward(self, observed: Tensor, horizon: int, feedback: Feedback | None = None) -> Tensor:
        self.check_input(observed, horizon)
        frames, horizon = self.config.in_frames, int(horizon)
        history = observed[:, -frames:]
        chunks: list[Tensor] = []
        produced = 0
        while produced < horizon:
            chunk = self.predict_chunk(history[:, -frames:])
            if feedback is not None:  # one frame at a time, as the recurrent models do
                chunk = torch.stack([feedback(f) for f in chunk.unbind(1)], dim=1)
            chunks.append(chunk)
            produced += chunk.shape[1]
            history = torch.cat([history, chunk], dim=1)[:, -frames:]
        return torch.cat(chunks, dim=1)[:, :horizon]
