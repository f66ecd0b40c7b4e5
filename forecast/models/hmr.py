"""HMR: hierarchical motion recurrent network.

Liu, Wu, et al., "Towards Natural and Accurate Future Motion Prediction of Humans and Animals",
CVPR 2019, section 3.2, as reconstructed in docs/design.md section 4 (the paper gives the cell
equations only inside its Fig. 3; the state hierarchy follows the Sentence-State LSTM of Zhang et
al., ACL 2018).

Configuration (paper, human skeletons): hidden H = 300 (800 fish, 100 mouse), n = 10 recurrent
steps, context window w = 3, two-layer LSTM decoder. With H = 300 and D = 54 the
TensorFlow-convention parameter count is 4,422,654, the paper's Table 3 figure.

Encoder, on observed p_1..p_t (normalised); it sees p_1..p_{t-1}, the decoder starts from p_t:
  step 0:  x_j = W p_j + b;  h_j = c_j = x_j;  g = c_g = mean_j h_j
  step n (synchronous: every right-hand side uses step n-1 values), N_j = [h_{j-k}, .., h_{j+k}]:
    k_j  = gate(U_k N_j + W_k x_j + Z_k g + b_k)          for the 2k+4 frame gates
    c_j' = sum_{m=-k..k, m!=0} n^m_j * c_{j+m} + f_j * c_j + q_j * c_g + i_j * x_j
    h_j' = o_j * tanh(c_j')
    fg = gate(Wg_g g + Zg_g hbar + b), f_j = gate(Wg_f g + Zg_f h_j + b), og = sigmoid(Wg_o g + ..)
    c_g' = fg * c_g + sum_j f_j * c_j;  g' = og * tanh(c_g')       (hbar = mean_j h_j)
  Window w = 3 gives the paper's left/right gates l = n^-1 and r = n^+1; w = 1 drops them (no
  neighbours); any odd w = 2k+1 adds a gate per extra neighbour, the natural generalisation.
Decoder: 2-layer LSTM; both cells start at mean_j c_j, layer 1's hidden state at mean_j h_j and
layer 2's at (sum_j h_j + g) / t; y = Linear(h2) + input (it predicts velocities); fed its own
prediction at every step, in training too.

Choices where the paper is silent (documented in docs/design.md where it already decides):
- Gate normalisation (`normalise_gates`, default True): the gates competing for one cell go
  through a softmax across gates, element-wise per hidden unit, as in the Sentence-State LSTM:
  {neighbours, f, q, i} for a frame cell and {fg, f_1..f_{t-1}} for the sequence cell. Without it
  the sequence cell sums t-1 sigmoid-gated frame cells and grows with t. The output gates o_j and
  og are always sigmoids. `normalise_gates=False` gives plain sigmoids everywhere.
- The input gate admits the embedded pose x_j (the paper names no candidate weights); the official
  TensorFlow code gates the old cell instead, which we treat as a bug.
- Deviations of the official code not copied: hidden 100, 3 steps, window 1, output gate reusing the
  input gate's weights, dropout active at test time, LSTM initial states swapped. (Training-side
  deviations, unapplied gradient clipping and model selection on the test subject, concern the
  trainer.)
- No dropout; PyTorch's default initialisation of every layer.
- The decoder uses two `nn.LSTMCell`s rather than a 2-layer `nn.LSTM`: the mathematics is
  identical, but the decoder runs one frame per call and on CPU `nn.LSTM`'s per-call overhead
  (oneDNN RNN set-up) made single-frame steps 2-10x slower in our measurements. PyTorch's second
  bias vector per layer (`bias_hh`) is redundant with the first; `count_parameters()` leaves it
  out, as TensorFlow has none.

Implementation notes (speed without changing the mathematics):
- The frame update is vectorised over frames and batch: the context window is the hidden states
  shifted along time with zero padding, so each step is one (B*(t-1), wH) x (wH, G*H) GEMM.
- All gates of one input kind are fused into one weight: `frame_u` (U_k on N_j), `frame_w`
  (W_k x_j + b_k) and `frame_z` (Z_k g). W_k x_j + b_k does not change across steps and is
  computed once.
- Frame-gate layout along the G*H output axis, in blocks of H: [o, q, i, n^-k, .., n^-1, f, n^1, ..,
  n^k]; the competing gates are every block but o, ordered so that their candidates [c_g, x_j,
  window of c] stack in the same order as the window of h that U sees. Sequence gates: `seq_w` gives
  [Wg_g g, Wg_f g, Wg_o g] + b, `seq_z_mean` [Zg_g hbar, Zg_o hbar], `seq_z_frame` Zg_f h_j.
- Tried and not kept, as they gained nothing measurable or cost more than they gave on a 2-core
  CPU: the context-window product as a `conv1d`, a hand-written autograd function for the window
  shifts, and `torch.compile` (about 15% faster training after about a minute of compilation).

Speed on CPU (`hmrsim bench speed`, which counts the FLOPs and measures the machine's peak
matrix-product rate): at the paper's sizes one training iteration (batch 16, forward and backward)
costs 85 GFLOP against Res-GRU's 18.4, and a 10-frame forecast 1.77 GFLOP against 0.39, 4.6x
in both cases; U on the context window alone is 10 steps x 784 frames x 900 x 1800 multiply-adds
per forward pass. HMR's advantage is parallelism: 10 synchronous steps of large matrix products
instead of Res-GRU's 59 sequential small ones, which pays on a GPU, where Res-GRU's small products
leave most of the chip idle (the paper's 2.0x training and 2.3x test speed-ups). A CPU core is
already kept busy by Res-GRU's products, and HMR's training runs at about two thirds of the core's
peak rate, so even a perfect implementation of these equations could not reach the paper's ratios
on a CPU (the benchmark prints the bound); HMR is faster there only for long rollouts, whose cost
is its small decoder (a 300-unit LSTM against a 1024-unit GRU).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from . import register
from .base import Feedback, ForecastModel, linear, lstm_cell, residual_rollout

# The paper's hidden sizes where they differ from the human one.
SPECIES_HIDDEN = {"fish": 800, "mouse": 100}


@dataclass(frozen=True)
class HMRConfig:
    """hidden: H; steps: recurrent steps n; window: context window w (odd, 1 = no neighbours);
    normalise_gates: softmax over competing gates (True) or plain sigmoids (False)."""

    hidden: int = 300
    steps: int = 10
    window: int = 3
    normalise_gates: bool = True

    @classmethod
    def skeleton_defaults(cls, skeleton: str) -> dict[str, int]:
        """The paper's hidden size for the species (300 for humans and any other skeleton)."""
        return {"hidden": SPECIES_HIDDEN.get(skeleton, cls.hidden)}

    def __post_init__(self) -> None:
        if self.hidden < 1:
            raise ValueError(f"hidden must be >= 1, got {self.hidden}")
        if self.steps < 1:
            raise ValueError(f"steps must be >= 1, got {self.steps}")
        if self.window < 1 or self.window % 2 == 0:
            raise ValueError(f"window must be a positive odd number, got {self.window}")


@register("hmr", HMRConfig)
class HMR(ForecastModel):
    """Hierarchical motion recurrent network (see the module docstring)."""

    DECODER_LAYERS = 2  # the decoder's state initialisation is defined for exactly two layers

    def __init__(self, dim: int, config: HMRConfig | None = None) -> None:
        super().__init__(dim, config)
        config = self.config
        hidden = config.hidden
        self.reach = config.window // 2
        self.n_gates = 4 + 2 * self.reach  # o, q, i and one per window position (f in the middle)
        gates = self.n_gates * hidden
        self.embed = nn.Linear(dim, hidden)
        self.frame_u = nn.Linear(config.window * hidden, gates, bias=False)
        self.frame_w = nn.Linear(hidden, gates)
        self.frame_z = nn.Linear(hidden, gates, bias=False)
        self.seq_w = nn.Linear(hidden, 3 * hidden)
        self.seq_z_mean = nn.Linear(hidden, 2 * hidden, bias=False)
        self.seq_z_frame = nn.Linear(hidden, hidden, bias=False)
        self.dec1 = nn.LSTMCell(dim, hidden)
        self.dec2 = nn.LSTMCell(hidden, hidden)
        self.out = nn.Linear(hidden, dim)

    @property
    def min_observed(self) -> int:
        return 2  # the encoder needs at least one frame before the decoder's first input

    def _window(self, s: Tensor) -> Tensor:
        """(B, T, H) -> (B, T, w, H): s_{j-k}..s_{j+k} for every frame, zero beyond the ends."""
        if self.reach == 0:
            return s.unsqueeze(2)
        frames = s.shape[1]
        padded = F.pad(s, (0, 0, self.reach, self.reach))
        return torch.stack([padded[:, m : m + frames] for m in range(self.config.window)], dim=2)

    def _compete(self, logits: Tensor, dim: int) -> Tensor:
        if self.config.normalise_gates:
            return torch.softmax(logits, dim=dim)
        return torch.sigmoid(logits)

    def encode(self, frames: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """State hierarchy on `frames` (B, T, D); returns h, c (B, T, H) and g, c_g (B, H)."""
        batch, length, _ = frames.shape
        hidden, n_gates = self.config.hidden, self.n_gates
        gates = n_gates * hidden
        x = linear(self.embed, frames)
        h, c = x, x
        g = c_g = x.mean(dim=1)
        wx = linear(self.frame_w, x).view(batch * length, gates)
        x_cand = x.unsqueeze(2)
        # The products of g and of h with their weights, each as one GEMM a step: [Z_k; Wg] g
        # and [Zg_f; Zg_g; Zg_o] h_j, whose mean over frames is Zg hbar.
        on_g = torch.cat([self.frame_z.weight, self.seq_w.weight])
        on_g_bias = torch.cat([self.seq_w.bias.new_zeros(gates), self.seq_w.bias])
        on_h = torch.cat([self.seq_z_frame.weight, self.seq_z_mean.weight])
        for _ in range(self.config.steps):
            from_g = F.linear(g, on_g, on_g_bias)
            from_h = F.linear(h, on_h)
            # Frame cells: one GEMM over every frame of every sequence; W x + b is reused.
            context = self._window(h).reshape(batch * length, -1)
            pre = torch.addmm(wx, context, self.frame_u.weight.t()).view(batch, length, gates)
            pre = (pre + from_g[:, None, :gates]).view(batch, length, n_gates, hidden)
            out_gate = torch.sigmoid(pre[:, :, 0])
            competing = self._compete(pre[:, :, 1:], dim=2)
            candidates = torch.cat(
                [c_g[:, None, None, :].expand(batch, length, 1, hidden), x_cand, self._window(c)],
                dim=2,
            )
            c_new = (competing * candidates).sum(dim=2)
            h_new = out_gate * torch.tanh(c_new)

            # Sequence cell, from the same step n-1 values.
            a_g, a_f, a_o = from_g[:, gates:].chunk(3, dim=-1)
            z_g, z_o = from_h[:, :, hidden:].mean(dim=1).chunk(2, dim=-1)
            own = a_f.unsqueeze(1) + from_h[:, :, :hidden]
            logits = torch.cat([(a_g + z_g).unsqueeze(1), own], dim=1)
            weights = self._compete(logits, dim=1)
            c_g = (weights * torch.cat([c_g.unsqueeze(1), c], dim=1)).sum(dim=1)
            g = torch.sigmoid(a_o + z_o) * torch.tanh(c_g)
            h, c = h_new, c_new
        return h, c, g, c_g

    def decoder_state(
        self, h: Tensor, c: Tensor, g: Tensor
    ) -> tuple[tuple[Tensor, Tensor], tuple[Tensor, Tensor]]:
        """Initial (hidden, cell) of both decoder layers from the encoder's final states."""
        c_bar = c.mean(dim=1)
        top = (h.sum(dim=1) + g) / (h.shape[1] + 1)
        return (h.mean(dim=1), c_bar), (top, c_bar)

    def _step(
        self, frame: Tensor, state: tuple[tuple[Tensor, Tensor], tuple[Tensor, Tensor]]
    ) -> tuple[Tensor, tuple[tuple[Tensor, Tensor], tuple[Tensor, Tensor]]]:
        first = lstm_cell(self.dec1, frame, state[0])
        second = lstm_cell(self.dec2, first[0], state[1])
        return linear(self.out, second[0]), (first, second)

    def forward(self, observed: Tensor, horizon: int, feedback: Feedback | None = None) -> Tensor:
        self.check_input(observed, horizon)
        h, c, g, _ = self.encode(observed[:, :-1])
        state = self.decoder_state(h, c, g)
        return residual_rollout(self._step, observed[:, -1], state, int(horizon),
                                feedback=feedback)  # fmt: skip
