"""Common interface of every forecaster in `forecast.models`.

A model maps observed, normalised frames `(B, t, D)` to `horizon` predicted frames
`(B, horizon, D)`. Every model is autoregressive (or, for the one-shot `dct_mlp`, slides its window
over its own output) so any horizon works, including 1,250 frames (50 s at 25 fps) from a 50-frame
observation. Models keep no Python-side state between calls, so they are safe under
`torch.inference_mode()` and reentrant.

Parameter counts follow TensorFlow's convention by default because the papers we compare against
(HMR's Table 3 in particular) count that way: a TensorFlow LSTM/GRU layer has one bias vector,
while PyTorch's recurrent layers carry two (`bias_ih_*` and `bias_hh_*`), so `count_parameters()`
skips the `bias_hh_*` vectors of `nn.LSTM`, `nn.GRU`, `nn.RNN` and their `*Cell` variants.
"""

from __future__ import annotations

import abc
from collections.abc import Callable
from typing import Any, ClassVar

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from forecast.rollout import Space


class ForecastModel(nn.Module, abc.ABC):
    """Base class; subclasses set the class attributes and implement `forward`.

    Class attributes: `name` and `Config` (registry key and the dataclass of hyper-parameters,
    both set by `register`), `space` (`Space.LIE` for Lie-algebra parameters, `Space.POSITIONS` for
    joint coordinates) and `trainable` (False for parameter-free baselines).
    """

    name: ClassVar[str] = ""
    Config: ClassVar[type]
    space: ClassVar[Space] = Space.LIE
    trainable: ClassVar[bool] = True

    def __init__(self, dim: int, config: Any = None) -> None:
        """`config`: an instance of the class's `Config`; None for its defaults."""
        super().__init__()
        if dim < 1:
            raise ValueError(f"dim must be >= 1, got {dim}")
        self.dim = int(dim)
        self.config = self.Config() if config is None else config

    @property
    def min_observed(self) -> int:
        """Fewest observed frames `forward` accepts."""
        return 1

    @abc.abstractmethod
    def forward(self, observed: Tensor, horizon: int, feedback: Feedback | None = None) -> Tensor:
        """``(B, t, D)`` observed normalised frames -> ``(B, horizon, D)`` forecast.
        ``feedback``: applied to each predicted ``(B, D)`` frame before it is output and fed
        back (e.g. a projection into the joint ranges)."""

    def check_input(self, observed: Tensor, horizon: int) -> None:
        """Raise a clear error for inputs `forward` cannot handle."""
        if observed.dim() != 3 or observed.shape[-1] != self.dim:
            raise ValueError(
                f"{self.name}: observed must be (batch, frames, {self.dim}), "
                f"got {tuple(observed.shape)}"
            )
        if observed.shape[1] < self.min_observed:
            raise ValueError(
                f"{self.name}: needs at least {self.min_observed} observed frames, "
                f"got {observed.shape[1]}"
            )
        if int(horizon) < 1:
            raise ValueError(f"{self.name}: horizon must be >= 1, got {horizon}")

    def count_parameters(self, tf_biases: bool = True) -> int:
        """Number of parameters; `tf_biases`: one bias vector per recurrent layer, as TF counts."""
        skip: set[int] = set()
        if tf_biases:
            for module in self.modules():
                if isinstance(module, nn.RNNBase | nn.RNNCellBase):
                    for pname, p in module.named_parameters(recurse=False):
                        if pname.startswith("bias_hh"):
                            skip.add(id(p))
        return sum(p.numel() for p in self.parameters() if id(p) not in skip)

    def extra_repr(self) -> str:
        return f"dim={self.dim}, config={self.config}"


Feedback = Callable[[Tensor], Tensor]

# The per-frame steps below call the kernels with the modules' own parameters instead of calling
# the modules: a module call costs 10-20 us of Python on CPU (``__call__`` and its hook checks),
# and a batch-1 forecast makes hundreds of them, a fifth of its time (``hmrsim bench stream``).
# The kernels and so the numbers are the modules' own.


def linear(layer: nn.Linear, x: Tensor) -> Tensor:
    """``layer(x)``."""
    return F.linear(x, layer.weight, layer.bias)


def lstm_cell(
    cell: nn.LSTMCell, x: Tensor, state: tuple[Tensor, Tensor] | None
) -> tuple[Tensor, Tensor]:
    """``cell(x, state)`` for a batched ``x`` (zero state when None)."""
    if state is None:
        zeros = x.new_zeros(x.shape[0], cell.hidden_size)
        state = (zeros, zeros)
    return torch.lstm_cell(x, state, cell.weight_ih, cell.weight_hh, cell.bias_ih, cell.bias_hh)


def gru_cell(cell: nn.GRUCell, x: Tensor, state: Tensor | None) -> Tensor:
    """``cell(x, state)`` for a batched ``x`` (zero state when None)."""
    if state is None:
        state = x.new_zeros(x.shape[0], cell.hidden_size)
    return torch.gru_cell(x, state, cell.weight_ih, cell.weight_hh, cell.bias_ih, cell.bias_hh)


def residual_rollout(
    step: Callable[[Tensor, Any], tuple[Tensor, Any]],
    first_input: Tensor,
    state: Any,
    horizon: int,
    residual: bool = True,
    feedback: Feedback | None = None,
) -> Tensor:
    """Feed a one-frame recurrent `step(frame, state) -> (delta_or_frame, state)` its own output.

    Shared by the recurrent models so each one only defines its cell. `first_input` is `(B, D)`;
    returns `(B, horizon, D)`;
    `feedback` as in `ForecastModel.forward`.
    """
    frame = first_input
    outputs = []
    for _ in range(horizon):
        out, state = step(frame, state)
        frame = out + frame if residual else out
        if feedback is not None:
            frame = feedback(frame)
        outputs.append(frame)
    return torch.stack(outputs, dim=1)


class LSTMStack(nn.Module):
    """Stacked `nn.LSTMCell`s stepped one frame at a time.

    Used instead of a multi-layer `nn.LSTM` because forecasters feed their own output back, one
    frame per call, and on CPU `nn.LSTM`'s per-call overhead makes single-frame steps several times
    slower.
    The mathematics (and the TensorFlow-convention parameter count) is the same.
    """

    def __init__(self, input_size: int, hidden: int, layers: int) -> None:
        super().__init__()
        if layers < 1:
            raise ValueError(f"layers must be >= 1, got {layers}")
        sizes = [input_size] + [hidden] * (layers - 1)
        self.cells = nn.ModuleList(nn.LSTMCell(size, hidden) for size in sizes)

    def forward(
        self, frame: Tensor, state: list[tuple[Tensor, Tensor]] | None = None
    ) -> tuple[Tensor, list[tuple[Tensor, Tensor]]]:
        new_state = []
        inp = frame
        for layer, cell in enumerate(self.cells):
            h, c = lstm_cell(cell, inp, None if state is None else state[layer])
            new_state.append((h, c))
            inp = h
        return inp, new_state

    def run(
        self, frames: Tensor, state: list[tuple[Tensor, Tensor]] | None = None
    ) -> tuple[Tensor, list[tuple[Tensor, Tensor]]]:
        """Step through `frames` (B, T, input_size); returns the last top-layer output and state."""
        out = frames.new_zeros(frames.shape[0], self.cells[-1].hidden_size)
        for j in range(frames.shape[1]):
            out, state = self(frames[:, j], state)
        return out, state
