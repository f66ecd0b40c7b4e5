"""The Rollout file: the one thing the simulator needs from a forecast (docs/design.md section 7).

A ``.npz`` with

=================  ==========================================================================
``format_version``  1
``skeleton``        built-in skeleton name, or the JSON of an inline skeleton definition
``fps``             frames per second
``space``           ``lie`` (free Lie parameters, ``skeleton.num_free`` per frame) or
                    ``positions`` (joint positions, ``3 J`` per frame, for forecasters that
                    may stretch bones)
``observed``        ``(T_obs, D)`` the frames the forecaster saw
``predicted``       ``(T, D)`` the forecast
``ground_truth``    optional ``(T, D)``: what really happened next
``method``          the forecaster's name
``root``            optional ``(T_obs + T, 3)``: a world root trajectory, when the forecaster
                    predicts one (ground contact metrics need it)
``meta``            optional JSON object: what was done to the input or the forecast, e.g.
                    ``trajectory`` (how ``root`` was forecast, :mod:`forecast.trajectory`),
                    ``retargeted_from`` (the recording was on another skeleton,
                    :mod:`forecast.retarget`), ``keypoints`` (fitted from a keypoint layout,
                    :mod:`forecast.keypoints`)
=================  ==========================================================================

Positions are derived, never stored as truth (except in the ``positions`` space, where they are
the forecast itself). Any forecaster, ours or a user's, can write this file with ``numpy.savez``.
"""

from __future__ import annotations

import io
import json
import math
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path

import numpy as np

from forecast import fileio, kinematics
from forecast import skeleton as skeletons
from forecast.errors import DataError, UserError
from forecast.fileio import write_atomic
from forecast.skeleton import Skeleton

FORMAT_VERSION = 1


class Space(StrEnum):
    """What a forecast's frames hold: the skeleton's free Lie parameters, or joint positions
    (``3 J`` numbers a frame, for forecasters that may stretch bones)."""

    LIE = "lie"
    POSITIONS = "positions"


@dataclass(frozen=True, eq=False)
class Rollout:
    skeleton: Skeleton
    fps: float
    observed: np.ndarray
    predicted: np.ndarray
    method: str
    ground_truth: np.ndarray | None = None
    space: Space = Space.LIE
    root: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.space not in tuple(Space):
            spaces = tuple(s.value for s in Space)
            raise UserError(f"rollout: unknown space {self.space!r}; expected one of {spaces}")
        object.__setattr__(self, "space", Space(self.space))
        D = self.dim
        for name in ("observed", "predicted", "ground_truth"):
            value = getattr(self, name)
            if value is None:
                continue
            value = fileio.frames(value, f"rollout: {name}")
            if value.shape[1] != D:
                raise UserError(
                    f"rollout: {name} has shape {value.shape}, expected (T, {D}) for "
                    f"skeleton {self.skeleton.name!r} in the {self.space} space"
                )
            object.__setattr__(self, name, value)
        if self.ground_truth is not None and len(self.ground_truth) > len(self.predicted):
            object.__setattr__(self, "ground_truth", self.ground_truth[: len(self.predicted)])
        if self.root is not None:
            root = fileio.frames(self.root, "rollout: root")
            if root.shape != (len(self.observed) + len(self.predicted), 3):
                raise UserError(
                    f"rollout: root trajectory has shape {root.shape}, expected "
                    f"({len(self.observed) + len(self.predicted)}, 3)"
                )
            object.__setattr__(self, "root", root)
        if not (self.fps > 0 and math.isfinite(self.fps)):
            raise UserError(f"rollout: fps must be a positive number, got {self.fps}")
        if not isinstance(self.meta, dict):
            raise UserError(f"rollout: meta must be a JSON object, got {type(self.meta).__name__}")
        try:
            object.__setattr__(self, "meta", json.loads(json.dumps(self.meta)))
        except (TypeError, ValueError) as exc:
            raise UserError(f"rollout: meta is not JSON: {exc}") from None

    @property
    def dim(self) -> int:
        J = self.skeleton.num_joints
        return self.skeleton.num_free if self.space == Space.LIE else 3 * J

    def positions(self, which: str = "predicted") -> np.ndarray:
        """Joint positions ``(T, J, 3)`` of ``observed``, ``predicted`` or ``ground_truth``."""
        frames = getattr(self, which)
        if frames is None:
            raise UserError(f"rollout has no {which} frames")
        if self.space == Space.POSITIONS:
            return frames.reshape(len(frames), -1, 3)
        return kinematics.free_to_positions(frames, self.skeleton)

    def save(self, path: str | Path) -> Path:
        """Write atomically (a crash never leaves a half-written file)."""
        sk = self.skeleton
        arrays = {
            "format_version": np.array(FORMAT_VERSION),
            "skeleton": np.array(sk.name if sk.is_builtin() else json.dumps(sk.to_dict())),
            "fps": np.array(float(self.fps)),
            "space": np.array(self.space.value),
            "observed": self.observed,
            "predicted": self.predicted,
            "method": np.array(self.method),
        }
        if self.ground_truth is not None:
            arrays["ground_truth"] = self.ground_truth
        if self.root is not None:
            arrays["root"] = self.root
        if self.meta:
            arrays["meta"] = np.array(json.dumps(self.meta, sort_keys=True))
        buffer = io.BytesIO()
        np.savez_compressed(buffer, **arrays)
        return write_atomic(path, buffer.getvalue())


def resolve_skeleton(value: str) -> Skeleton:
    """A built-in skeleton name, or the JSON of an inline definition."""
    value = value.strip()
    if value.startswith("{"):
        try:
            definition = json.loads(value)
        except (json.JSONDecodeError, RecursionError) as exc:
            reason = "nested too deeply" if isinstance(exc, RecursionError) else str(exc)
            raise UserError(f"inline skeleton is not valid JSON: {reason}") from None
        return skeletons.from_dict(definition)
    return skeletons.get(value)


def load(path: str | Path) -> Rollout:
    """Read and validate a Rollout file; every problem is one :class:`UserError` naming it."""
    path = Path(path)
    data = fileio.read_npz(path, "rollout file")
    missing = [k for k in ("skeleton", "fps", "observed", "predicted") if k not in data]
    if missing:
        raise DataError(f"{path}: rollout lacks {', '.join(missing)}")
    where = str(path)
    fileio.check_format_version(data, where, FORMAT_VERSION)
    try:
        return Rollout(
            skeleton=resolve_skeleton(fileio.text(data, "skeleton", where)),
            fps=fileio.number(data, "fps", where),
            observed=data["observed"],
            predicted=data["predicted"],
            method=fileio.text(data, "method", where, default="unknown"),
            ground_truth=data.get("ground_truth"),
            space=fileio.text(data, "space", where, default=Space.LIE),
            root=data.get("root"),
            meta=_meta(data, where),
        )
    except UserError as exc:
        message = str(exc)
        raise DataError(message if message.startswith(where) else f"{where}: {message}") from None


def _meta(data: dict, where: str) -> dict:
    if "meta" not in data:
        return {}
    text = fileio.text(data, "meta", where)
    try:
        meta = json.loads(text)
    except (json.JSONDecodeError, RecursionError):
        raise DataError(f"{where}: meta is not valid JSON") from None
    if not isinstance(meta, dict):
        raise DataError(f"{where}: meta must be a JSON object")
    return meta
