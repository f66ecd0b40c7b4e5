"""``Forecaster``: a trained model with everything needed to use it on raw frames.

It wraps the network, its normalisation statistics and its skeleton, takes observed frames in the
model's space (free Lie parameters, or flattened joint positions for the ``xyz`` baseline) and
returns forecasts in the same space, or a :class:`~forecast.rollout.Rollout`::

    fc = Forecaster.load("runs/mouse_hmr")      # or a shipped name, e.g. "mouse_hmr"
    rollout = fc.predict(observed, seconds=50)  # observed: (T_obs, D) raw frames
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from forecast import models, trajectory
from forecast import skeleton as skeletons
from forecast import threads as torch_threads
from forecast.checkpoint import load_weights
from forecast.datasets.windows import Normalizer
from forecast.errors import CheckpointError, UserError
from forecast.fileio import read_json
from forecast.models.base import Feedback
from forecast.motion import Motion
from forecast.rollout import Rollout, Space
from forecast.rootframe import ROOT, ball_joint_columns, from_root_frame, to_root_frame
from forecast.shipped import checkpoint_names, checkpoint_path
from forecast.skeleton import Skeleton

if TYPE_CHECKING:
    from forecast.bands import Bands

# Raw (B, D) frames -> the same frames moved where they must be (returned as given if nothing
# moved).
Projection = Callable[[np.ndarray], np.ndarray]


def model_arrays(motion: Motion, space: Space) -> np.ndarray:
    """A motion as the ``(T, D)`` frames a model of ``space`` sees."""
    if space == Space.LIE:
        return motion.free
    positions = motion.positions if motion.positions is not None else motion.joint_positions
    return positions.reshape(len(positions), -1)


def _resolve(source: str | Path) -> Path:
    path = Path(source)
    if path.is_dir():
        return path
    shipped = checkpoint_path(str(source))
    if shipped is not None:
        return shipped
    names = ", ".join(checkpoint_names()) or "none"
    raise CheckpointError(f"{source}: not a run folder or shipped checkpoint (shipped: {names})")


class Forecaster:
    def __init__(
        self,
        model: models.ForecastModel,
        skeleton: Skeleton,
        normalizer: Normalizer | None,
        *,
        fps: float,
        method: str,
        observed: int = 50,
        source: str = "",
        relative_root: bool = False,
        anchor_every: int = 0,
    ) -> None:
        self.model = model.eval()
        self.skeleton = skeleton
        self.normalizer = normalizer
        self.space = model.space
        self.fps = float(fps)
        self.method = method
        self.observed = int(observed)
        self.source = source
        # The model sees the root relative to the last observed frame (forecast.rootframe).
        self.relative_root = bool(relative_root) and self.space == Space.LIE
        self.ball_joints = ball_joint_columns(skeleton)
        # Long forecasts in chunks of this many frames, each re-anchored on the last observed
        # or forecast frames (train setting ``anchor_every``); 0: one pass.
        self.anchor_every = int(anchor_every)
        self.bands: Bands | None = None  # set by load() from the run's bands.json

    @property
    def raw_dim(self) -> int:
        J = self.skeleton.num_joints
        return self.skeleton.num_free if self.space == Space.LIE else 3 * J

    # ------------------------------------------------------------------ construction

    @classmethod
    def zero_velocity(cls, skeleton: Skeleton, fps: float | None = None) -> Forecaster:
        """The sanity baseline: repeat the last observed frame (no training, no statistics)."""
        model = models.build("zero_velocity", skeleton.num_free)
        return cls(model, skeleton, None, fps=fps or skeleton.fps, method="zero_velocity")

    @classmethod
    def load(cls, source: str | Path, which: str = "best", *, bands: bool = True) -> Forecaster:
        """A run folder of ``hmrsim train`` (``which``: ``best`` or ``last`` weights), or the
        name of a shipped checkpoint; ``bands``: read its error bands (:mod:`forecast.bands`)
        when it has them."""
        run_dir = _resolve(source)
        config = read_json(run_dir / "config.json")
        try:
            skeleton = skeletons.from_dict(config["skeleton"])
            normalizer = Normalizer.from_state_dict(config["normalizer"])
            name = config["model"]["name"]
            model = models.build(name, int(config["dim"]), **config["model"]["config"])
            observed = config["train"].get("observed", 50)
            if isinstance(observed, bool) or not isinstance(observed, int) or observed < 1:
                raise ValueError(f"train.observed must be a whole number >= 1, got {observed!r}")
            root = config["train"].get("root", "absolute")
            if root not in ("relative", "absolute"):
                raise ValueError(f"train.root must be relative or absolute, got {root!r}")
            anchor_every = config["train"].get("anchor_every", 0)
            if (
                isinstance(anchor_every, bool)
                or not isinstance(anchor_every, int)
                or (anchor_every < 0)
            ):
                raise ValueError(f"train.anchor_every must be a whole number >= 0, got "
                                 f"{anchor_every!r}")  # fmt: skip
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise CheckpointError(
                f"{run_dir / 'config.json'}: incomplete or invalid ({exc})"
            ) from None
        weights = run_dir / f"{which}.pt"
        if which == "best" and not weights.is_file():
            weights = run_dir / "last.pt"
        load_weights(model, weights)
        fc = cls(
            model, skeleton, normalizer, fps=skeleton.fps, method=name,
            observed=observed, source=str(run_dir),
            relative_root=root == "relative", anchor_every=anchor_every,
        )  # fmt: skip
        if bands:
            from forecast import bands as error_bands

            fc.bands = error_bands.load(run_dir, fc, weights.stem)
        return fc

    # ------------------------------------------------------------------ use

    def error_bands(self, frames: int) -> dict[float, np.ndarray] | None:
        """quantile -> ``(frames, J)`` error bound of each forecast joint (:mod:`forecast.bands`;
        NaN past the bands' horizon), or None when the checkpoint ships none."""
        return None if self.bands is None else self.bands.for_frames(int(frames))

    def forecast(
        self,
        observed: np.ndarray,
        horizon: int,
        *,
        threads: int | None = None,
        project: Projection | None = None,
    ) -> np.ndarray:
        """Forecast ``horizon`` frames after ``observed`` (``(T_obs, D)`` or ``(B, T_obs, D)``
        raw frames); returns raw frames of the same leading shape, float64. ``threads``: torch
        threads for this call (default: one, the measured best for a forecast; see
        :mod:`forecast.threads`). ``project``: a function of raw ``(B, D)`` frames applied to every
        predicted frame before it is fed back (e.g. ``sim.projection.joint_range_projection``);
        Lie-space models only."""
        x = np.asarray(observed, dtype=np.float64)
        single = x.ndim == 2
        if single:
            x = x[None]
        if x.ndim != 3 or x.shape[-1] != self.raw_dim:
            raise UserError(
                f"{self.method}: observed frames of shape {np.shape(observed)}, expected "
                f"(T, {self.raw_dim}) for skeleton {self.skeleton.name!r}"
            )
        if not np.all(np.isfinite(x)):
            raise UserError(f"{self.method}: observed frames contain NaN or inf")
        if int(horizon) < 1:
            raise UserError(f"{self.method}: horizon must be at least one frame")
        if x.shape[1] < self.model.min_observed:
            raise UserError(
                f"{self.method}: needs at least {self.model.min_observed} observed frames, got "
                f"{x.shape[1]}"
            )
        if project is not None and self.space != Space.LIE:
            raise UserError(f"{self.method}: projection needs a Lie-space model, not {self.space}")
        with torch_threads.using(threads, "forecast"), torch.inference_mode():
            if not self.anchor_every or horizon <= self.anchor_every:
                pred = self._one_pass(x[:, -self.observed :], int(horizon), project)
            else:
                pred = self._anchored(x, int(horizon), project)
        return pred[0] if single else pred

    def _anchored(self, x: np.ndarray, horizon: int, project: Projection | None) -> np.ndarray:
        """``horizon`` frames in chunks of :attr:`anchor_every`, each forecast from the last
        ``observed`` frames seen or forecast so far."""
        history, chunks, made = x[:, -self.observed :], [], 0
        while made < horizon:
            chunk = self._one_pass(history, min(self.anchor_every, horizon - made), project)
            chunks.append(chunk)
            made += chunk.shape[1]
            history = np.concatenate([history, chunk], axis=1)[:, -self.observed :]
        return np.concatenate(chunks, axis=1)

    def _one_pass(self, x: np.ndarray, horizon: int, project: Projection | None) -> np.ndarray:
        seen = to_root_frame(x, -1, self.ball_joints) if self.relative_root else x
        norm = self.normalizer.normalize(seen) if self.normalizer is not None else seen
        feedback = None if project is None else self._feedback(project)
        out = self.model(torch.as_tensor(norm, dtype=torch.float32), horizon, feedback)
        out = out.double().numpy()
        pred = self.normalizer.denormalize(out) if self.normalizer is not None else out
        if self.relative_root:
            pred = from_root_frame(pred, x[:, -1, ROOT], self.ball_joints)
        return pred

    def _feedback(self, project: Projection) -> Feedback:
        """``project`` on the model's normalised frames. The joints' rotations do not depend on
        the root's frame, so a projection of joints works on root-relative frames as well."""
        norm = self.normalizer

        def feedback(frame: torch.Tensor) -> torch.Tensor:
            y = frame.double().numpy()
            raw = norm.denormalize(y) if norm is not None else y
            out = project(raw)
            if out is raw:
                return frame  # nothing moved
            back = norm.normalize(out) if norm is not None else out
            return torch.as_tensor(back, dtype=frame.dtype)

        return feedback

    def predict(
        self,
        observed: np.ndarray,
        seconds: float | None = None,
        frames: int | None = None,
        ground_truth: np.ndarray | None = None,
        *,
        threads: int | None = None,
        project: Projection | None = None,
        root: str | None = trajectory.DEFAULT,
        meta: dict | None = None,
    ) -> Rollout:
        """A :class:`Rollout` of ``seconds`` (or ``frames``) after ``observed`` (``(T_obs, D)``);
        ``threads`` and ``project`` as for :meth:`forecast`. ``root``: how the world root is
        forecast (one of :data:`forecast.trajectory.METHODS`, written into the rollout's ``root``
        and its ``meta["trajectory"]``), or None for no world root. ``meta``: more for the
        rollout's ``meta``."""
        if frames is None:
            if seconds is None:
                raise UserError("give seconds or frames to forecast")
            frames = int(round(float(seconds) * self.fps))
        observed = np.asarray(observed, dtype=np.float64)
        predicted = self.forecast(observed, frames, threads=threads, project=project)
        info = dict(meta or {})
        world = None
        if root is not None:
            predicted, world = self._world_root(observed, predicted, trajectory.check_method(root))
            info["trajectory"] = root
        return Rollout(
            skeleton=self.skeleton, fps=self.fps, observed=observed, predicted=predicted,
            method=self.method, ground_truth=ground_truth, space=self.space, root=world,
            meta=info,
        )  # fmt: skip

    def _world_root(
        self, observed: np.ndarray, predicted: np.ndarray, method: str
    ) -> tuple[np.ndarray, np.ndarray]:
        """The forecast with its root moved onto the ``method``'s track, and the world root."""
        sk = self.skeleton
        if self.space == Space.POSITIONS:
            J = sk.num_joints
            obs = observed.reshape(len(observed), J, 3)
            pred = predicted.reshape(len(predicted), J, 3).copy()
            if method != "model":
                # Joint tracks carry no root rotation to turn: the body is moved, not turned.
                up = trajectory.up_axis(sk)
                track = _track_of_positions(obs, len(pred), self.fps, up, method, sk.size)
                shift = track - pred[:, 0]
                pred += (shift - np.outer(shift @ up, up))[:, None]
                if trajectory.stands(sk):  # on the observed floor, as trajectory.grounded
                    lowest = (obs @ up).min(axis=1), (pred @ up).min(axis=1)
                    pred += np.outer(trajectory.ground_offsets(*lowest, self.fps), up)[:, None]
            flat = pred.reshape(len(pred), -1)
            return flat, np.concatenate([obs[:, 0], pred[:, 0]])
        if method != "model":
            up = trajectory.up_axis(sk)
            track = trajectory.extrapolate(observed, len(predicted), self.fps, up, method,
                                           size=sk.size,
                                           decay_seconds=trajectory.decay_for(sk))  # fmt: skip
            predicted = trajectory.apply(predicted, observed, track)
            if trajectory.stands(sk):
                predicted = trajectory.grounded(predicted, observed, sk, up, self.fps)
        return predicted, trajectory.world_root(observed, predicted)


def _track_of_positions(obs: np.ndarray, horizon: int, fps: float, up: np.ndarray, method: str,
                        size: float) -> np.ndarray:  # fmt: skip
    """The root path of joint tracks ``obs (T, J, 3)``, extrapolated as free vectors would be:
    a root frame with no rotation at joint 0's positions."""
    frames = np.zeros((len(obs), 6))
    frames[:, 3:] = obs[:, 0]  # with no rotation the twist's nu is the translation
    return trajectory.extrapolate(frames, horizon, fps, up, method, size=size,
                                  decay_seconds=trajectory.DECAY_SECONDS).positions  # fmt: skip
