"""Training windows, the validation split and normalisation statistics.

All of it works on plain ``(T, D)`` arrays (the models' frames: ``Motion.free`` for Lie models),
so it knows nothing of skeletons or files.

* :class:`TrainSampler` draws random windows of ``window = observed + horizon`` consecutive
  frames from the training sequences with a seeded ``numpy.random.Generator``. ``by="window"``:
  every valid window is equally likely (a sequence is picked with probability proportional to
  its number of windows, then a start uniformly); ``by="sequence"``: every sequence that holds a
  window is equally likely, then a start uniformly (the CMU benchmark's loaders, whose test set
  weighs every action alike while a few long files hold most training frames).
  ``state_dict()`` is plain JSON (the generator's state as hex strings), so a resumed run draws
  exactly the batches an uninterrupted one would.
* :func:`split_validation` carves validation frames out of the *training* split only, in one of
  three ways (``by``). ``subject``: every sequence of one whole training subject (the one with
  the fewest frames, so training keeps the most), as the fish, mouse and H3.6M test sets are
  subjects never trained on. ``action``: per action, its shortest sequence that holds a window
  (actions with a single such sequence keep it), as the CMU test set is one unseen file per
  action. ``tail``: the last ``fraction`` of every sequence, which on the animal data is not
  representative (the fish's last frames are almost still), kept for data without subjects or
  actions. :func:`validation_starts` then draws seeded windows from the held-out sequences, the
  same number from each, as the test protocols draw the same number per test file.
* :class:`Normalizer`: per-dimension mean and standard deviation over every training frame
  (``ddof=0``, as in the literature); dimensions whose std is below ``1e-4`` are dropped from the
  model input (Martinez et al.'s ``dimensions_to_ignore``), and filled back with their mean on
  the way out, so ``denormalize(normalize(x))`` is ``x`` on every used dimension and the training
  mean on the dropped ones (which are constant in training). numpy or torch in, the same out.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch

from forecast.errors import DataError, UserError

STD_THRESHOLD = 1e-4
SAMPLERS = ("window", "sequence")


def _as_arrays(arrays: Sequence[np.ndarray], what: str) -> list[np.ndarray]:
    out = [np.asarray(a, dtype=np.float64) for a in arrays]
    if not out:
        raise DataError(f"{what}: no sequences")
    dims = {a.shape[1] if a.ndim == 2 else None for a in out}
    if None in dims or len(dims) != 1:
        raise DataError(
            f"{what}: sequences must be (T, D) arrays of one D, got {[a.shape for a in out]}"
        )
    return out


# ---------------------------------------------------------------------- sampler


class TrainSampler:
    """Seeded random training windows ``(batch, window, D)`` (module docstring).

    ``window``: frames per window (``observed + horizon``; the caller splits them)."""

    def __init__(
        self, arrays: Sequence[np.ndarray], window: int, seed: int = 0, by: str = "window"
    ) -> None:
        if by not in SAMPLERS:
            raise UserError(f"unknown sampling {by!r}; choose one of {', '.join(SAMPLERS)}")
        self.by = by
        self.arrays = _as_arrays(arrays, "training windows")
        self.window = int(window)
        if self.window < 1:
            raise UserError(f"window must be at least one frame, got {window}")
        counts = np.array([max(0, len(a) - self.window + 1) for a in self.arrays])
        if counts.sum() == 0:
            longest = max(len(a) for a in self.arrays)
            raise DataError(
                f"no training sequence holds a {self.window}-frame window (longest: {longest})"
            )
        self.counts = counts
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        self.draws = 0

    @property
    def num_windows(self) -> int:
        """How many distinct windows there are to draw from."""
        return int(self.counts.sum())

    def sample_index(self, batch_size: int) -> np.ndarray:
        """``(batch, 2)`` rows of (sequence, start) for the next batch."""
        if self.by == "sequence":
            usable = np.flatnonzero(self.counts)
            seq = usable[self.rng.integers(0, len(usable), size=int(batch_size))]
            start = self.rng.integers(0, self.counts[seq])
        else:
            flat = self.rng.integers(0, self.num_windows, size=int(batch_size))
            edges = np.cumsum(self.counts)
            seq = np.searchsorted(edges, flat, side="right")
            start = flat - (edges[seq] - self.counts[seq])
        self.draws += int(batch_size)
        return np.stack([seq, start], axis=1)

    def sample(self, batch_size: int) -> np.ndarray:
        """The next ``(batch, window, D)`` float64 batch."""
        idx = self.sample_index(batch_size)
        return np.stack([self.arrays[s][t : t + self.window] for s, t in idx])

    def state_dict(self) -> dict:
        """JSON-serialisable state: seed, draws so far and the generator's exact state."""
        state = self.rng.bit_generator.state
        return {
            "seed": self.seed,
            "draws": self.draws,
            "window": self.window,
            "num_windows": self.num_windows,
            "bit_generator": state["bit_generator"],
            "state": {k: hex(v) for k, v in state["state"].items()},
            "has_uint32": int(state["has_uint32"]),
            "uinteger": hex(state["uinteger"]),
        }

    def load_state_dict(self, state: dict) -> None:
        """Continue exactly where :meth:`state_dict` was taken (same data and window)."""
        try:
            if int(state["window"]) != self.window or int(state["num_windows"]) != self.num_windows:
                raise UserError(
                    f"sampler state is for {state['num_windows']} windows of {state['window']} "
                    f"frames, this data has {self.num_windows} of {self.window}"
                )
            rng = np.random.default_rng()
            rng.bit_generator.state = {
                "bit_generator": state["bit_generator"],
                "state": {k: int(v, 16) for k, v in state["state"].items()},
                "has_uint32": int(state["has_uint32"]),
                "uinteger": int(state["uinteger"], 16),
            }
        except (KeyError, TypeError, ValueError) as exc:
            raise UserError(f"invalid sampler state ({exc})") from None
        self.rng = rng
        self.seed = int(state["seed"])
        self.draws = int(state["draws"])


# ---------------------------------------------------------------------- validation split


VALIDATION_SPLITS = ("subject", "action", "tail")


def split_validation(
    arrays: Sequence[np.ndarray],
    fraction: float = 0.1,
    min_length: int = 1,
    by: str = "tail",
    labels: Sequence[str] | None = None,
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """``(train, validation)`` arrays carved from the training sequences (module docstring).

    ``by="tail"``: per sequence of ``T`` frames, the last ``max(ceil(fraction T), min_length)``
    frames are validation when at least ``min_length`` frames remain for training; otherwise
    the sequence stays whole in training. ``by="subject"`` / ``"action"``: ``labels`` names each
    sequence's subject / action and whole sequences are held out (``fraction`` is not used);
    only sequences of at least ``min_length`` frames are ever held out."""
    arrays = list(arrays)
    if by not in VALIDATION_SPLITS:
        raise UserError(
            f"unknown validation split {by!r}; choose one of {', '.join(VALIDATION_SPLITS)}"
        )
    if by == "tail":
        return _split_tails(arrays, fraction, int(min_length))
    if labels is None or len(labels) != len(arrays):
        raise UserError(f"validation by {by}: one label per sequence is needed")
    held = _held_out(arrays, list(labels), by, int(min_length))
    return (
        [a for a, h in zip(arrays, held, strict=True) if not h],
        [a for a, h in zip(arrays, held, strict=True) if h],
    )


def _held_out(arrays: list[np.ndarray], labels: list[str], by: str, min_length: int) -> list[bool]:
    fits = [len(a) >= min_length for a in arrays]
    kinds = list(dict.fromkeys(labels))
    if by == "subject":
        fitting = {lab for f, lab in zip(fits, labels, strict=True) if f}
        candidates = [k for k in kinds if k in fitting]
        if len(kinds) < 2 or not candidates:
            raise DataError(
                "validation by subject needs two training subjects, one with a sequence of at "
                f"least {min_length} frames (found {len(kinds)}: {', '.join(kinds)})"
            )
        frames = {k: sum(len(a) for a, lab in zip(arrays, labels, strict=True) if lab == k)
                  for k in kinds}  # fmt: skip
        chosen = min(candidates, key=lambda k: (frames[k], -kinds.index(k)))
        return [lab == chosen for lab in labels]
    held = [False] * len(arrays)
    for k in kinds:
        usable = [i for i, lab in enumerate(labels) if lab == k and fits[i]]
        if len(usable) >= 2:
            held[min(usable, key=lambda i: (len(arrays[i]), -i))] = True
    if not any(held):
        raise DataError(
            f"validation by action needs an action with two sequences of at least {min_length} "
            "frames"
        )
    return held


def _split_tails(
    arrays: list[np.ndarray], fraction: float, min_length: int
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    if not 0.0 <= fraction < 1.0:
        raise UserError(f"validation fraction must be in [0, 1), got {fraction}")
    if fraction == 0.0:
        return arrays, []
    train, val = [], []
    for a in arrays:
        n = len(a)
        m = max(math.ceil(fraction * n), min_length)
        if n - m >= min_length:
            train.append(a[: n - m])
            val.append(a[n - m :])
        else:
            train.append(a)
    return train, val


def validation_starts(
    lengths: Sequence[int], window: int, count: int, seed: int
) -> list[tuple[int, int]]:
    """``(sequence, start)`` of about ``count`` seeded validation windows, the same number from
    every sequence that holds one (without repeats where it has enough starts), in order."""
    usable = [i for i, n in enumerate(lengths) if n >= window]
    if not usable:
        raise DataError(f"no validation sequence holds a {window}-frame window")
    rng = np.random.default_rng(seed)
    each = math.ceil(count / len(usable))
    out = []
    for i in usable:
        n = lengths[i] - window + 1
        starts = rng.choice(n, size=each, replace=n < each)
        out += [(i, int(s)) for s in np.sort(starts)]
    return out


# ---------------------------------------------------------------------- normaliser


class Normalizer:
    """Per-dimension standardisation over the training frames (module docstring)."""

    def __init__(self, mean, std, threshold: float = STD_THRESHOLD) -> None:
        self.mean = np.asarray(mean, dtype=np.float64).reshape(-1)
        self.std = np.asarray(std, dtype=np.float64).reshape(-1)
        if self.mean.shape != self.std.shape or self.mean.size == 0:
            raise UserError("normaliser: mean and std must be non-empty vectors of one length")
        if not (np.all(np.isfinite(self.mean)) and np.all(np.isfinite(self.std))):
            raise UserError("normaliser: mean and std must be finite")
        self.threshold = float(threshold)
        self.used = self.std >= self.threshold
        if not self.used.any():
            raise DataError("normaliser: every dimension is constant over the training frames")
        self._index = np.flatnonzero(self.used)
        self._cache: dict = {}

    @classmethod
    def fit(cls, arrays: Sequence[np.ndarray], threshold: float = STD_THRESHOLD) -> Normalizer:
        """Statistics of every frame of ``arrays`` (the training split, never the test split)."""
        data = np.concatenate(_as_arrays(arrays, "normaliser"), axis=0)
        if not np.all(np.isfinite(data)):
            raise DataError("normaliser: training frames contain NaN or inf")
        return cls(data.mean(axis=0), data.std(axis=0), threshold)

    @property
    def dim(self) -> int:
        """Dimensions of the raw frames."""
        return int(self.mean.size)

    @property
    def used_dim(self) -> int:
        """Dimensions the model sees."""
        return int(self._index.size)

    def _consts(self, like: torch.Tensor):
        key = (like.dtype, like.device)
        if key not in self._cache:
            self._cache[key] = tuple(
                torch.as_tensor(v, dtype=like.dtype, device=like.device)
                for v in (self.mean, self.std, self._index)
            )
        mean, std, index = self._cache[key]
        return mean, std, index.long()

    def _check(self, x, dim: int, what: str) -> None:
        if x.shape[-1] != dim:
            raise UserError(f"normaliser: {what} has {x.shape[-1]} dimensions, expected {dim}")

    def normalize(self, x):
        """``(..., D)`` raw frames -> ``(..., D_used)`` standardised model input."""
        self._check(x, self.dim, "input")
        if isinstance(x, torch.Tensor):
            mean, std, index = self._consts(x)
            return (x.index_select(-1, index) - mean[index]) / std[index]
        x = np.asarray(x, dtype=np.float64)
        # C order whatever layout the fancy index picks, so that every caller hands the model
        # the same strides (a compiled model is specialised on them; GEMM kernels round by them).
        used = (x[..., self._index] - self.mean[self._index]) / self.std[self._index]
        return np.ascontiguousarray(used)

    def denormalize(self, y):
        """``(..., D_used)`` model output -> ``(..., D)`` raw frames (dropped dims = their mean)."""
        self._check(y, self.used_dim, "model output")
        if isinstance(y, torch.Tensor):
            mean, std, index = self._consts(y)
            full = mean.expand(*y.shape[:-1], self.dim).clone()
            return full.index_copy(-1, index, y * std[index] + mean[index])
        y = np.asarray(y, dtype=np.float64)
        full = np.broadcast_to(self.mean, (*y.shape[:-1], self.dim)).copy()
        full[..., self._index] = y * self.std[self._index] + self.mean[self._index]
        return full

    def state_dict(self) -> dict:
        """Plain lists and numbers (JSON, or safetensors metadata once dumped to a string)."""
        return {
            "mean": self.mean.tolist(),
            "std": self.std.tolist(),
            "used": self.used.tolist(),
            "threshold": self.threshold,
        }

    @classmethod
    def from_state_dict(cls, state: dict) -> Normalizer:
        try:
            out = cls(state["mean"], state["std"], float(state.get("threshold", STD_THRESHOLD)))
        except (KeyError, TypeError, ValueError) as exc:
            raise UserError(f"invalid normaliser state ({exc})") from None
        if "used" in state and list(map(bool, state["used"])) != out.used.tolist():
            raise UserError("invalid normaliser state: 'used' does not match std and threshold")
        return out
