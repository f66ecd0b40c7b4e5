"""``Motion``: one recorded sequence on a skeleton, as every loader returns it."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from forecast import kinematics, poses
from forecast.errors import DataError
from forecast.skeleton import Skeleton


@dataclass(frozen=True, eq=False)
class Motion:
    """A sequence of poses of one skeleton.

    Exactly one of ``expmap`` (``(T, 3 + 3 J)``, the exp-map layout of H3.6M / CMU: root position
    in the skeleton's units, then each joint's rotation vector relative to its parent) and
    ``positions`` (``(T, J, 3)`` joint tracks) is the recording; the Lie form and, for exp-map
    data, the positions are derived from it."""

    skeleton: Skeleton
    fps: float
    expmap: np.ndarray | None = None
    positions: np.ndarray | None = None
    source: str = ""
    name: str = ""
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if (self.expmap is None) == (self.positions is None):
            raise DataError(f"{self.source or self.name}: a motion needs exp-maps or positions")
        J = self.skeleton.num_joints
        if self.expmap is not None:
            data = np.asarray(self.expmap, dtype=np.float64)
            if data.ndim != 2 or data.shape[1] != 3 + 3 * J:
                raise DataError(
                    f"{self.source or self.name}: exp-map frames of shape {data.shape}, "
                    f"expected (T, {3 + 3 * J}) for skeleton {self.skeleton.name!r}"
                )
            object.__setattr__(self, "expmap", data)
        else:
            data = np.asarray(self.positions, dtype=np.float64)
            if data.ndim != 3 or data.shape[1:] != (J, 3):
                raise DataError(
                    f"{self.source or self.name}: positions of shape {data.shape}, "
                    f"expected (T, {J}, 3) for skeleton {self.skeleton.name!r}"
                )
            object.__setattr__(self, "positions", data)
        if len(data) == 0:
            raise DataError(f"{self.source or self.name}: no frames")
        if not np.all(np.isfinite(data)):
            bad = int(np.argwhere(~np.isfinite(data.reshape(len(data), -1)))[0, 0])
            raise DataError(f"{self.source or self.name}: NaN or inf in frame {bad}")
        if not self.fps > 0:
            raise DataError(f"{self.source or self.name}: frame rate must be positive")

    @property
    def num_frames(self) -> int:
        return len(self.expmap if self.expmap is not None else self.positions)

    @property
    def kind(self) -> str:
        return "expmap" if self.expmap is not None else "positions"

    @cached_property
    def lie(self) -> np.ndarray:
        """Full Lie form ``(T, J, 6)``; from positions, a chain's root rolls level with the
        recording's floor (:func:`~forecast.poses.floor_normal`)."""
        if self.expmap is not None:
            return poses.expmap_to_lie(self.expmap, self.skeleton)
        up = poses.floor_normal(self.positions, self.skeleton)
        return poses.positions_to_lie(self.positions, self.skeleton, up)

    @cached_property
    def free(self) -> np.ndarray:
        """The free Lie parameters ``(T, num_free)`` the models see."""
        return kinematics.pack(self.lie, self.skeleton)

    @cached_property
    def joint_positions(self) -> np.ndarray:
        """Joint positions ``(T, J, 3)`` on the skeleton's fixed bone lengths."""
        if self.expmap is not None:
            return kinematics.expmap_to_positions(self.expmap, self.skeleton)
        return kinematics.lie_to_positions(self.lie, self.skeleton)

    def slice(self, start: int, stop: int) -> Motion:
        """Frames ``start:stop`` as a new motion."""
        if self.expmap is not None:
            return replace(self, expmap=self.expmap[start:stop], meta=dict(self.meta))
        return replace(self, positions=self.positions[start:stop], meta=dict(self.meta))
