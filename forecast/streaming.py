"""``StreamingForecaster``: a forecast after every frame of a live stream (a robot's perception
loop at 25-60 Hz)::

    stream = StreamingForecaster.load("mouse_hmr", seconds=0.4)
    for frame, t in sensor:                 # frame: (D,) raw, t: seconds, increasing
        result = stream.push(frame, t)      # None until the window is full
        if result is not None:
            act_on(result.frames, result.times, result.bands)

Warm-up. A forecast needs ``min_frames`` grid frames, by default the model's whole observed
window (what it was trained, validated and given its bands on); until then a push returns None.
A smaller ``min_frames`` (down to what the network accepts) forecasts sooner, from a shorter
window than the model knows; such forecasts carry no bands.

Timestamps. Frames may arrive jittered, faster or slower than the model's rate, or with frames
missing; they are resampled onto the model's grid ``t0 + k / fps`` (``t0``: the first frame's
time). ``resample="linear"`` interpolates between the two received frames around each grid time,
correctly for rotations: the 3-number rotations (the root's and the ball joints') by spherical
interpolation, ``R_a exp(s log(R_a^T R_b))``; the root's position linearly; the 1- and 2-number
bone parameters and joint positions (the ``xyz`` model) linearly. ``resample="nearest"`` takes the
nearer received frame. Timestamps within a thousandth of a frame of a grid time count as on it
(so that epoch-time clocks lose no frame to rounding). A gap is bridged by interpolation however
long it is: after an outage, :meth:`StreamingForecaster.reset`. A push that completes no grid
frame returns the previous forecast.

Missing joints. A joint whose numbers are NaN is carried from its last seen value for at most
``max_carry`` seconds (since it was last seen); the result's ``carried`` names each carried joint
and for how long it has been missing. Beyond the limit the push raises
:class:`~forecast.errors.UserError` and leaves the stream as it was, so that a node can skip the
frame, or :meth:`StreamingForecaster.reset`: a forecast from a joint frozen that long is not one
to act on silently.

Equality with the batch path. Every forecast equals ``Forecaster.forecast`` on the same window
(:attr:`StreamingForecaster.window`, the last ``observed`` grid frames); tests hold them to 1e-6.
What is kept across pushes, then, is what depends on one frame alone: the resampled frames and,
for root-relative models (every shipped checkpoint), each frame's root transform. The networks'
states are not carried: root-relative input re-expresses every observed frame in the newest
frame's root frame, so every input changes with every push, and a sliding window starts its
encoder afresh at the window's first frame; a state carried from earlier pushes would give a
different forecast from the one the model was trained and tested on (docs/design.md has the
per-model detail and the latency this leaves).

Compiling. ``compile=True`` compiles the network with ``torch.compile`` for the stream's one
input shape (a full window, batch 1) and horizon, at construction: a one-time cost of seconds to
a minute, and a C++ compiler on the machine (PyTorch's CPU code generator needs one). On a CPU the
network's time is mostly the Python and dispatch cost of hundreds of small operations, which the
compiled code fuses: an HMR push takes 24-34 % less (``hmrsim bench stream --compile``). The
forecasts equal the uncompiled ones to float32 rounding (relative 1e-5, tested), not bit for bit;
forecasts from a shorter window (``min_frames``) run uncompiled, so that no other shape is
compiled.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from forecast import lie
from forecast import threads as torch_threads
from forecast.errors import UserError
from forecast.forecaster import Forecaster
from forecast.rollout import Space
from forecast.rootframe import ROOT, TINY_ANGLE

RESAMPLING = ("linear", "nearest")

# Timestamps within this fraction of a frame of the grid count as on it: float rounding of
# t0 + k / fps (at epoch-time clocks, 1e9 s, a double resolves about 2e-7 s).
_ON_GRID = 1e-3


@dataclass(frozen=True)
class StreamForecast:
    """One forecast of a stream.

    Its arrays are read-only (a push that completes no grid frame returns the same result).
    ``frames``: ``(H, D)`` raw frames in the model's space, float64; ``times``: ``(H,)`` their
    timestamps, on the caller's clock; ``observed``: grid frames the forecast was made from;
    ``bands``: quantile -> ``(H, J)`` joint-position error bound (:mod:`forecast.bands`; NaN past
    the bands' horizon), or None when the checkpoint has none or the window is not yet full;
    ``carried``: joint name -> seconds since the joint was last seen, for each joint whose
    newest value is carried."""

    frames: np.ndarray
    times: np.ndarray
    observed: int
    bands: dict[float, np.ndarray] | None = None
    carried: dict[str, float] = field(default_factory=dict)


class StreamingForecaster:
    """Push frames one at a time, get a forecast back after each (module docstring)."""

    def __init__(
        self,
        forecaster: Forecaster,
        seconds: float = 0.4,
        *,
        frames: int | None = None,
        max_carry: float = 0.2,
        resample: str = "linear",
        threads: int | None = 1,
        compile: bool = False,
        min_frames: int | None = None,
    ) -> None:
        if not isinstance(compile, bool):
            raise UserError(f"compile must be True or False, got {compile!r}")
        if resample not in RESAMPLING:
            raise UserError(f"resample must be one of {', '.join(RESAMPLING)}, got {resample!r}")
        if not (isinstance(max_carry, int | float) and max_carry >= 0 and math.isfinite(max_carry)):
            raise UserError(f"max_carry must be a finite number of seconds >= 0, got {max_carry!r}")
        if frames is None:
            if not (isinstance(seconds, int | float) and seconds > 0 and math.isfinite(seconds)):
                raise UserError(f"seconds must be a positive number, got {seconds!r}")
            frames = max(1, round(float(seconds) * forecaster.fps))
        if isinstance(frames, bool) or not isinstance(frames, int) or frames < 1:
            raise UserError(f"frames must be a whole number >= 1, got {frames!r}")
        self.forecaster = fc = forecaster
        least, window = fc.model.min_observed, fc.observed
        if min_frames is None:
            min_frames = window
        if (
            isinstance(min_frames, bool)
            or not isinstance(min_frames, int)
            or not (least <= min_frames <= window)
        ):
            raise UserError(
                f"min_frames must be a whole number from {least} to {window} (the model's "
                f"window), got {min_frames!r}"
            )
        self.min_frames = min_frames
        self.horizon = frames
        self.max_carry = float(max_carry)
        self.resample = resample
        self.threads = threads
        self.dt = 1.0 / fc.fps
        sk = fc.skeleton
        if fc.space == Space.LIE:
            self._joint_of = np.nonzero(sk.dof_mask)[0]  # the joint of each free number
        else:
            self._joint_of = np.repeat(np.arange(sk.num_joints), 3)
        self._joint_names = list(sk.joint_names)
        # Spherical interpolation for the 3-number rotations; the root's (0:3) separately,
        # as its translation goes with it.
        self._ball = np.asarray(fc.ball_joints, dtype=int)[:, None] + np.arange(3)
        linear = np.ones(fc.raw_dim, dtype=bool)
        if fc.space == Space.LIE:
            linear[ROOT] = False
            linear[self._ball.reshape(-1)] = False
        self._linear = np.flatnonzero(linear)
        self._bands = fc.error_bands(frames)
        for band in (self._bands or {}).values():
            band.flags.writeable = False  # one array for every result
        self._compiled = self._compile() if compile else None
        self.reset()

    def _compile(self) -> Callable[[torch.Tensor, int], torch.Tensor]:
        """The network compiled for a full window and this horizon, run once (module
        docstring)."""
        fc = self.forecaster
        model = torch.compile(fc.model, dynamic=False)
        dummy = torch.zeros(1, fc.observed, fc.model.dim)
        try:
            with torch_threads.using(self.threads, "forecast"), torch.inference_mode():
                model(dummy, self.horizon)
        except Exception as exc:  # the compiler's errors have no common type
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise UserError(
                f"{fc.source}: compile=True failed ({first}); it needs a working C++ compiler "
                "(g++ or clang on the PATH, or $CXX): use compile=False"
            ) from None
        return model

    @classmethod
    def load(cls, source: str | Path, **options) -> StreamingForecaster:
        """A run folder or shipped checkpoint name (as :meth:`Forecaster.load`); ``options``
        as for the constructor."""
        return cls(Forecaster.load(source), **options)

    def reset(self) -> None:
        """Forget every frame (a new stream, or after a failure upstream)."""
        cap = 2 * self.forecaster.observed
        D = self.forecaster.raw_dim
        self._frames = np.empty((cap, D))
        self._R = np.empty((cap, 3, 3))
        self._t = np.empty((cap, 3))
        self._count = 0  # grid frames held, the newest last
        self._start = 0
        self._grid = 0  # grid frames emitted since the stream's first frame
        self._t0 = math.nan
        self._last_time = -math.inf
        self._last_frame: np.ndarray | None = None
        self._seen = np.full(self.forecaster.skeleton.num_joints, -math.inf)
        self._result: StreamForecast | None = None

    @property
    def window(self) -> np.ndarray:
        """The grid frames the next forecast is made from, ``(T, D)``, oldest first (a copy)."""
        n = min(self._count, self.forecaster.observed)
        end = self._start + self._count
        return self._frames[end - n : end].copy()

    # ------------------------------------------------------------------ input

    def _checked(
        self, frame: np.ndarray, t: float
    ) -> tuple[np.ndarray, float, dict[str, float], np.ndarray]:
        """The frame with missing joints carried, its time, the carried joints and their
        indices; raises before anything changes."""
        name = self.forecaster.method
        try:
            x = np.array(frame, dtype=np.float64)
        except (TypeError, ValueError):
            raise UserError(f"{name}: a frame must be an array of numbers") from None
        if x.shape != (self.forecaster.raw_dim,):
            raise UserError(
                f"{name}: a frame of shape {x.shape}, expected ({self.forecaster.raw_dim},) for "
                f"skeleton {self.forecaster.skeleton.name!r}"
            )
        try:
            t = float(t)
        except (TypeError, ValueError):
            raise UserError(f"{name}: timestamp {t!r} is not a number") from None
        if not math.isfinite(t):
            raise UserError(f"{name}: timestamp {t} is not finite")
        if t <= self._last_time:
            raise UserError(
                f"{name}: timestamps must increase; got {t:.6f} s after {self._last_time:.6f} s"
            )
        if np.isinf(x).any():
            raise UserError(f"{name}: frame at {t:.6f} s contains inf")
        missing_cols = np.isnan(x)
        carried: dict[str, float] = {}
        missing = np.unique(self._joint_of[missing_cols])
        if len(missing):
            if self._last_frame is None:
                names = ", ".join(self._joint_names[j] for j in missing)
                raise UserError(
                    f"{name}: the first frame has NaN for joints {names}: nothing to carry"
                )
            stale = [j for j in missing if t - self._seen[j] > self.max_carry + _ON_GRID * self.dt]
            if stale:
                names = ", ".join(
                    f"{self._joint_names[j]} (unseen for {t - self._seen[j]:.3f} s)" for j in stale
                )
                raise UserError(
                    f"{name}: joints missing for longer than max_carry={self.max_carry:g} s: "
                    f"{names}"
                )
            cols = np.isin(self._joint_of, missing)
            x[cols] = self._last_frame[cols]
            # Rounded to the microsecond: float differences of timestamps carry noise digits.
            carried = {self._joint_names[j]: round(t - float(self._seen[j]), 6) for j in missing}
        return x, t, carried, missing

    def push(self, frame: np.ndarray, t: float) -> StreamForecast | None:
        """Add the frame observed at time ``t`` (seconds) and return the current forecast, or
        None while fewer grid frames than the model needs have arrived. ``frame``: ``(D,)`` raw
        numbers in the model's space; NaN marks a missing joint (module docstring)."""
        x, t, carried, missing = self._checked(frame, t)
        seen = np.ones(len(self._seen), dtype=bool)
        seen[missing] = False
        self._seen[seen] = t
        added = False
        if self._last_frame is None:
            self._t0 = t
            self._append(x)
            added = True
        else:
            due = math.floor((t - self._t0) / self.dt + _ON_GRID) + 1 - self._grid
            if due > self.forecaster.observed:
                # After a long gap only the newest window's worth of grid frames can be seen.
                self._start = self._count = 0
                self._grid += due - self.forecaster.observed
            while True:
                at = self._t0 + self._grid * self.dt
                if at > t + _ON_GRID * self.dt:
                    break
                s = (at - self._last_time) / (t - self._last_time)
                self._append(self._between(self._last_frame, x, s))
                added = True
        self._last_frame, self._last_time = x, t
        if added:
            self._result = self._forecast()
        if self._result is None:
            return None
        if carried or self._result.carried:
            self._result = StreamForecast(
                self._result.frames, self._result.times, self._result.observed,
                self._result.bands, carried,
            )  # fmt: skip
        return self._result

    def _between(self, a: np.ndarray, b: np.ndarray, s: float) -> np.ndarray:
        """The frame a fraction ``s`` (in [0, 1]) of the way from ``a`` to ``b``."""
        if s >= 1.0 - _ON_GRID:
            return b
        if s <= _ON_GRID:
            return a
        if self.resample == "nearest":
            return a if s < 0.5 else b
        out = np.empty_like(a)
        out[self._linear] = (1 - s) * a[self._linear] + s * b[self._linear]
        if self.forecaster.space != Space.LIE:
            return out
        E = lie.se3_exp(np.stack([a[ROOT], b[ROOT]]))
        R = _slerp(E[0, :3, :3], E[1, :3, :3], s)
        G = np.eye(4)
        G[:3, :3], G[:3, 3] = R, (1 - s) * E[0, :3, 3] + s * E[1, :3, 3]
        out[ROOT] = lie.se3_log(G)
        if len(self._ball):
            Ra, Rb = lie.so3_exp(a[self._ball]), lie.so3_exp(b[self._ball])
            out[self._ball] = lie.so3_log(_slerp(Ra, Rb, s))
        return out

    def _append(self, x: np.ndarray) -> None:
        fc = self.forecaster
        end = self._start + self._count
        if end == len(self._frames):  # full: keep the newest observed - 1 at the front
            keep = fc.observed - 1
            for buf in (self._frames, self._R, self._t):
                buf[:keep] = buf[end - keep : end]
            self._start, self._count, end = 0, keep, keep
        self._frames[end] = x
        if fc.relative_root:
            E = lie.se3_exp(x[ROOT])
            self._R[end], self._t[end] = E[:3, :3], E[:3, 3]
        self._count += 1
        if self._count > fc.observed:
            self._start += 1
            self._count -= 1
        self._grid += 1

    # ------------------------------------------------------------------ forecast

    def _forecast(self) -> StreamForecast | None:
        fc = self.forecaster
        if self._count < self.min_frames:
            return None
        lo, hi = self._start, self._start + self._count
        x = self._frames[lo:hi]
        if fc.anchor_every and self.horizon > fc.anchor_every:
            # Re-anchored chunks (long-term runs): the batch path's, to stay equal to it.
            pred = fc.forecast(x, self.horizon, threads=self.threads)
            return self._package(pred, len(x))
        seen = x
        if fc.relative_root:
            # forecast.rootframe.to_root_frame with each frame's transform computed once.
            R, t = self._R[lo:hi], self._t[lo:hi]
            seen = x.copy()
            seen[:, 0:3] = _unwrap_to_last(_so3_log(R[-1].T @ R))
            seen[:, 3:6] = np.einsum("ji,tj->ti", R[-1], t - t[-1])
            if len(self._ball):
                joints = np.moveaxis(seen[:, self._ball], 0, 1)  # (J, T, 3)
                seen[:, self._ball] = np.moveaxis(_unwrap_to_last(joints), 1, 0)
        norm = fc.normalizer.normalize(seen) if fc.normalizer is not None else seen
        inp = torch.from_numpy(norm.astype(np.float32))[None]
        full = self._compiled is not None and len(x) == fc.observed
        model = self._compiled if full else fc.model
        with torch_threads.using(self.threads, "forecast"), torch.inference_mode():
            out = model(inp, self.horizon)[0].double().numpy()
        pred = fc.normalizer.denormalize(out) if fc.normalizer is not None else out
        if fc.relative_root:
            pred = self._from_root_frame(pred, R[-1], t[-1])
        return self._package(pred, len(x))

    def _package(self, pred: np.ndarray, observed: int) -> StreamForecast:
        last = self._t0 + (self._grid - 1) * self.dt
        times = last + self.dt * np.arange(1, self.horizon + 1)
        pred.flags.writeable = times.flags.writeable = False  # returned again until a new frame
        full = observed == self.forecaster.observed  # the bands hold for full windows only
        return StreamForecast(pred, times, observed, self._bands if full else None)

    def _from_root_frame(
        self, frames: np.ndarray, R_ref: np.ndarray, t_ref: np.ndarray
    ) -> np.ndarray:
        """:func:`~forecast.rootframe.from_root_frame` for one forecast from the newest frame's
        root transform ``(R_ref, t_ref)``, about twice as fast: the rotations' logarithm skips
        SciPy's re-orthonormalisation (these are exact rotations) and the ball joints' angles
        are brought into [0, pi] without rotation matrices."""
        R = R_ref @ lie.so3_exp(frames[:, 0:3])
        t = t_ref + frames[:, 3:6] @ R_ref.T
        omega = _so3_log(R)
        out = frames.copy()
        out[:, 0:3] = omega
        out[:, 3:6] = np.einsum("tij,tj->ti", lie.so3_left_jacobian_inverse(omega), t)
        if len(self._ball):
            out[:, self._ball] = _principal(out[:, self._ball])
        return out


def _so3_log(R: np.ndarray) -> np.ndarray:
    """:func:`forecast.lie.so3_log` of matrices known to be rotations."""
    flat = R.reshape(-1, 3, 3)
    return Rotation.from_matrix(flat, assume_valid=True).as_rotvec().reshape(*R.shape[:-2], 3)


def _principal(omega: np.ndarray) -> np.ndarray:
    """The rotation vectors of the same rotations with angles in [0, pi] (``(..., 3)``), as
    ``so3_log(so3_exp(omega))`` gives them: the angle taken modulo 2 pi, the axis flipped when
    that is above pi."""
    theta = np.linalg.norm(omega, axis=-1, keepdims=True)
    wrapped = np.mod(theta, 2 * np.pi)
    angle = np.where(wrapped > np.pi, wrapped - 2 * np.pi, wrapped)  # signed, in (-pi, pi]
    return np.where(theta > 1e-12, omega * (angle / np.maximum(theta, 1e-12)), omega)


def _slerp(Ra: np.ndarray, Rb: np.ndarray, s: float) -> np.ndarray:
    """``R_a exp(s log(R_a^T R_b))`` for ``(..., 3, 3)`` rotations."""
    rel = lie.so3_log(np.swapaxes(Ra, -1, -2) @ Rb)
    return Ra @ lie.so3_exp(s * rel)


def _unwrap_to_last(omega: np.ndarray) -> np.ndarray:
    """:func:`~forecast.rootframe.unwrap_rotvecs` from the last frame of ``(..., T, 3)``.

    The loop there takes, frame by frame backwards, the equivalent ``axis (theta + 2 pi k)``
    nearest the next frame's vector. Only the angles ``theta + 2 pi k`` need the loop (the axes
    are each frame's own), so it runs on those; and when every ``k`` is 0, which is almost
    always, not at all. A zero rotation (a root that did not turn since the newest frame, a
    repeated frame of a tracker) has no axis of its own: there it takes the next frame's, as
    the loop does, and so the axis of the next frame that has one."""
    theta = np.linalg.norm(omega, axis=-1)
    tiny = theta <= TINY_ANGLE
    axis = np.where(tiny[..., None], 0.0, omega / np.maximum(theta, TINY_ANGLE)[..., None])
    if tiny[..., :-1].any():
        T = theta.shape[-1]
        # For each frame, the first frame from it on with an axis (T where none is left).
        index = np.where(tiny, T, np.arange(T))
        source = np.minimum.accumulate(index[..., ::-1], axis=-1)[..., ::-1]
        padded = np.concatenate([axis, np.zeros_like(axis[..., :1, :])], axis=-2)
        axis = np.take_along_axis(padded, source[..., None], axis=-2)
    dots = (axis[..., :-1, :] * axis[..., 1:, :]).sum(-1)
    two_pi = 2 * np.pi
    angle = theta.copy()
    k = np.round((dots * angle[..., 1:] - theta[..., :-1]) / two_pi)
    if np.any(k != 0):
        for t in range(theta.shape[-1] - 2, -1, -1):
            k_t = np.round((dots[..., t] * angle[..., t + 1] - theta[..., t]) / two_pi)
            angle[..., t] = theta[..., t] + two_pi * k_t
    out = axis * angle[..., None]
    out[..., -1, :] = omega[..., -1, :]
    return out


__all__ = ["RESAMPLING", "StreamForecast", "StreamingForecaster"]
