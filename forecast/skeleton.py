"""Skeletons: kinematic trees of rigid bones with fixed lengths and per-joint degrees of freedom.

A :class:`Skeleton` is immutable. Joint ``j`` has a parent ``parents[j]`` (``-1`` for the root, and
parents always come before their children) and a rest offset ``offsets[j]``: the vector from the
parent joint to joint ``j`` in the parent's rotation frame at rest, as in the exp-map literature
(Martinez et al. 2017, Mao et al. 2019). The root's offset is a constant added to the root position.

Bone-aligned frames (docs/design.md section 3): frame ``j`` sits at joint ``j``; its x-axis points
along the bone to joint ``j``'s *primary child* (the child with a non-zero offset heading the
largest subtree), or along the incoming bone for a leaf. ``align[j]`` is the constant rotation from
joint ``j``'s exp-map frame to its bone frame, and ``bone_t[j]`` the constant position of joint
``j`` in its parent's bone frame: ``(l_j, 0, 0)`` for a primary child, the rest offset re-expressed
for the other children of a branching joint. Bone lengths never change because ``bone_t`` is
constant.

Degrees of freedom per joint: 6 for the root (rotation and position), 3 for a ball joint, 2 for a
bone of a position-derived chain (fish, mouse: the twist about the bone cannot be seen, it is 0),
0 for a joint that never moves in the data (end sites, fingers of the H3.6M skeleton).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from forecast.errors import UserError
from forecast.lie import minimal_rotation

_EX = np.array([1.0, 0.0, 0.0])
_EPS_LENGTH = 1e-9


class SkeletonError(UserError):
    """A skeleton definition is inconsistent, or an unknown skeleton was requested."""


@dataclass(frozen=True, eq=False)
class Skeleton:
    name: str
    joint_names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: np.ndarray
    dof: tuple[int, ...]
    units: str = "mm"
    fps: float = 25.0
    description: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        offsets = np.array(self.offsets, dtype=np.float64)
        J = len(self.parents)
        if J == 0:
            raise SkeletonError(f"skeleton {self.name!r}: no joints")
        if offsets.shape != (J, 3):
            raise SkeletonError(
                f"skeleton {self.name!r}: offsets have shape {offsets.shape}, expected ({J}, 3)"
            )
        if len(self.joint_names) != J or len(self.dof) != J:
            raise SkeletonError(f"skeleton {self.name!r}: names, parents and dof differ in length")
        if self.parents[0] != -1 or any(p == -1 for p in self.parents[1:]):
            raise SkeletonError(f"skeleton {self.name!r}: joint 0 must be the only root")
        for j, p in enumerate(self.parents[1:], start=1):
            if not 0 <= p < j:
                raise SkeletonError(
                    f"skeleton {self.name!r}: parent {p} of joint {j} must come before it"
                )
        if self.dof[0] != 6 or any(d not in (0, 2, 3) for d in self.dof[1:]):
            raise SkeletonError(f"skeleton {self.name!r}: root needs 6 DoF, other joints 0, 2 or 3")
        if not np.all(np.isfinite(offsets)):
            raise SkeletonError(f"skeleton {self.name!r}: offsets contain NaN or inf")
        offsets.setflags(write=False)
        object.__setattr__(self, "offsets", offsets)
        object.__setattr__(self, "joint_names", tuple(self.joint_names))
        object.__setattr__(self, "parents", tuple(int(p) for p in self.parents))
        object.__setattr__(self, "dof", tuple(int(d) for d in self.dof))

    # ------------------------------------------------------------------ structure

    @property
    def num_joints(self) -> int:
        return len(self.parents)

    @cached_property
    def lengths(self) -> np.ndarray:
        """Length of the bone from each joint's parent to the joint (0 for the root)."""
        lengths = np.linalg.norm(self.offsets, axis=-1)
        lengths[0] = 0.0
        lengths.setflags(write=False)
        return lengths

    @cached_property
    def children(self) -> tuple[tuple[int, ...], ...]:
        kids: list[list[int]] = [[] for _ in self.parents]
        for j, p in enumerate(self.parents[1:], start=1):
            kids[p].append(j)
        return tuple(tuple(k) for k in kids)

    @cached_property
    def descendants(self) -> np.ndarray:
        """Number of joints below each joint (not counting itself)."""
        count = np.zeros(self.num_joints, dtype=np.int64)
        for j in range(self.num_joints - 1, 0, -1):
            count[self.parents[j]] += count[j] + 1
        return count

    @cached_property
    def primary_child(self) -> tuple[int, ...]:
        """For each joint, the child its bone frame's x-axis points at (``-1``: none)."""
        primary = []
        for kids in self.children:
            moving = [k for k in kids if self.lengths[k] > _EPS_LENGTH]
            primary.append(max(moving, key=lambda k: self.descendants[k]) if moving else -1)
        return tuple(primary)

    @cached_property
    def chains(self) -> tuple[tuple[int, ...], ...]:
        """Maximal root-to-leaf paths (human: spine and four limbs, plus end sites)."""
        paths = []
        for leaf in range(self.num_joints):
            if self.children[leaf]:
                continue
            path = [leaf]
            while self.parents[path[-1]] != -1:
                path.append(self.parents[path[-1]])
            paths.append(tuple(reversed(path)))
        return tuple(paths)

    @cached_property
    def size(self) -> float:
        """A length scale: the longest path between two joints along the bones (body length of a
        chain; toe tip to finger tip for a human). Tolerances are stated relative to it."""
        reach = np.zeros(self.num_joints)  # longest path down from each joint
        best = 0.0
        for j in range(self.num_joints - 1, -1, -1):
            arms = sorted((reach[k] + self.lengths[k] for k in self.children[j]), reverse=True)
            best = max(best, sum(arms[:2]))
            reach[j] = arms[0] if arms else 0.0
        return float(best)

    # ------------------------------------------------------------------ bone frames

    @cached_property
    def axis_child(self) -> tuple[int, ...]:
        """The child whose bone each frame's x-axis follows (``-1``: none).

        The primary child, except at a branching root (a pelvis): its frame stays aligned with the
        exp-map frame so that no leg or spine frame starts half a turn away from it (a rest
        rotation near pi would put the Lie parameters on the log's cut locus)."""
        axis = list(self.primary_child)
        if len(self.children[0]) > 1:
            axis[0] = -1
        return tuple(axis)

    @cached_property
    def align(self) -> np.ndarray:
        """``(J, 3, 3)``: rotation from each joint's exp-map frame to its bone-aligned frame.

        Parallel transport down the tree: each frame is its parent's turned by the least rotation
        that takes the parent's x-axis onto this joint's bone, so the rest rotation between
        consecutive frames is the angle between consecutive bones (never half a turn for a
        bone that does not fold back on its parent)."""
        C = np.zeros((self.num_joints, 3, 3))
        for j in range(self.num_joints):
            base = C[self.parents[j]] if j > 0 else np.eye(3)
            k = self.axis_child[j]
            if k >= 0:
                direction = self.offsets[k] / self.lengths[k]
            elif j > 0 and self.lengths[j] > _EPS_LENGTH:
                direction = self.offsets[j] / self.lengths[j]
            else:
                C[j] = base
                continue
            C[j] = minimal_rotation(base @ _EX, direction) @ base
        C.setflags(write=False)
        return C

    def _in_parent_frames(self, values: np.ndarray) -> np.ndarray:
        """A copy of ``values`` (a vector or matrix per joint) with every non-root joint's carried
        from its exp-map frame into its parent's bone frame, ``align[parent].T @ values[j]``."""
        out = np.array(values)
        for j in range(1, self.num_joints):
            out[j] = self.align[self.parents[j]].T @ values[j]
        return out

    @cached_property
    def bone_t(self) -> np.ndarray:
        """``(J, 3)``: joint position in the parent's bone frame (root: its constant offset)."""
        t = self._in_parent_frames(self.offsets)
        for j in range(1, self.num_joints):
            if self.axis_child[self.parents[j]] == j:
                t[j] = (self.lengths[j], 0.0, 0.0)  # exact, not merely to rounding
        t.setflags(write=False)
        return t

    @cached_property
    def rest_rotation(self) -> np.ndarray:
        """``(J, 3, 3)``: relative rotation of each bone frame to its parent's at rest."""
        R = self._in_parent_frames(self.align)
        R.setflags(write=False)
        return R

    # ------------------------------------------------------------------ DoF

    @cached_property
    def dof_mask(self) -> np.ndarray:
        """``(J, 6)`` booleans: which numbers of the full Lie form are free.

        Root: all six. Ball joint: the rotation ``omega``. Two-DoF bone: ``omega_y, omega_z``
        (its twist ``omega_x`` is 0). The translation parts ``nu`` of non-root joints are never
        free: they follow from ``omega`` and the fixed bone vector."""
        mask = np.zeros((self.num_joints, 6), dtype=bool)
        mask[0] = True
        for j, d in enumerate(self.dof[1:], start=1):
            if d == 3:
                mask[j, :3] = True
            elif d == 2:
                mask[j, 1:3] = True
        mask.setflags(write=False)
        return mask

    @property
    def num_free(self) -> int:
        """Number of free parameters the models see (paper: fish 44, mouse 12)."""
        return int(self.dof_mask.sum())

    def joint_index(self, name: str) -> int:
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise SkeletonError(f"skeleton {self.name!r} has no joint {name!r}") from None

    def summary(self) -> dict:
        return {
            "name": self.name,
            "joints": self.num_joints,
            "free_dof": self.num_free,
            "units": self.units,
            "fps": self.fps,
            "size": self.size,
            "chains": len(self.chains),
        }

    # ------------------------------------------------------------------ identity

    def same_bones(self, other: Skeleton) -> bool:
        """The same tree, degrees of freedom and bone offsets (names and frame rate aside)."""
        return (
            self.parents == other.parents
            and self.dof == other.dof
            and self.offsets.shape == other.offsets.shape
            and np.array_equal(self.offsets, other.offsets)
        )

    def variant_of(self) -> str | None:
        """The built-in skeleton this is a variant of (same name, joints, tree and DoF), if any.

        Bone lengths may differ (the animal loaders rebuild them from the training files'
        medians, the CMU loader changes the frame rate): models for such variants are built on
        the fly with exact lengths but share the built-in's species geometry, ranges and
        calibration."""
        if self.name not in BUILTINS:
            return None
        b = get(self.name)
        same = self.joint_names == b.joint_names and self.parents == b.parents and self.dof == b.dof
        return self.name if same else None

    def is_builtin(self) -> bool:
        """Exactly a built-in skeleton, bone lengths included (the frame rate aside)."""
        base = self.variant_of()
        return base is not None and self.same_bones(get(base))

    def fingerprint(self) -> str:
        """A text that differs between any two skeletons that differ but for the frame rate."""
        d = self.to_dict()
        d.pop("fps", None)
        return json.dumps(d, sort_keys=True)

    def to_dict(self) -> dict:
        """Plain data (for checkpoints and rollout files); inverse of :func:`from_dict`."""
        return {
            "name": self.name,
            "joint_names": list(self.joint_names),
            "parents": list(self.parents),
            "offsets": self.offsets.tolist(),
            "dof": list(self.dof),
            "units": self.units,
            "fps": self.fps,
        }


def from_dict(d: dict) -> Skeleton:
    """A skeleton from :meth:`Skeleton.to_dict`'s form (e.g. parsed JSON), every field checked."""
    if not isinstance(d, dict):
        raise SkeletonError(f"a skeleton definition must be an object, got {type(d).__name__}")
    missing = [k for k in ("name", "joint_names", "parents", "offsets", "dof") if k not in d]
    if missing:
        raise SkeletonError(f"incomplete skeleton definition: no {', '.join(missing)}")
    name = d["name"]
    if not isinstance(name, str):
        raise SkeletonError("skeleton definition: 'name' must be a string")
    label = f"skeleton {name!r}"

    def whole_numbers(key: str) -> tuple[int, ...]:
        v = d[key]
        if not isinstance(v, list | tuple) or not all(_is_int(x) for x in v):
            raise SkeletonError(f"{label}: '{key}' must be a list of whole numbers")
        return tuple(v)

    names = d["joint_names"]
    if not isinstance(names, list | tuple) or not all(isinstance(x, str) for x in names):
        raise SkeletonError(f"{label}: 'joint_names' must be a list of strings")
    rows = d["offsets"]
    ok = isinstance(rows, list | tuple) and all(
        isinstance(r, list | tuple) and len(r) == 3 and all(_is_real(x) for x in r) for r in rows
    )
    if not ok:
        raise SkeletonError(f"{label}: 'offsets' must be a list of [x, y, z] numbers per joint")
    units, fps = d.get("units", ""), d.get("fps", 25.0)
    if not isinstance(units, str):
        raise SkeletonError(f"{label}: 'units' must be a string")
    if not _is_real(fps) or not (math.isfinite(fps) and fps > 0):
        raise SkeletonError(f"{label}: 'fps' must be a positive number, got {fps!r}")
    return Skeleton(
        name=name,
        joint_names=tuple(names),
        parents=tuple(int(p) for p in whole_numbers("parents")),
        offsets=np.array(rows, dtype=np.float64).reshape(-1, 3),
        dof=tuple(int(k) for k in whole_numbers("dof")),
        units=units,
        fps=float(fps),
    )


def _is_int(x) -> bool:
    return isinstance(x, int | np.integer) and not isinstance(x, bool)


def _is_real(x) -> bool:
    return isinstance(x, int | float | np.integer | np.floating) and not isinstance(x, bool)


def chain(
    name: str,
    lengths: np.ndarray,
    *,
    units: str = "",
    fps: float = 25.0,
    joint_names: tuple[str, ...] | None = None,
) -> Skeleton:
    """A single chain of ``len(lengths) + 1`` joints whose bones carry 2 DoF (paper Fig. 1).

    The first bone's frame is the root's (6 DoF); every following bone turns by a rotation with no
    twist (2 DoF); the last joint ends the chain (0 DoF). Offsets lie along x."""
    lengths = np.asarray(lengths, dtype=np.float64)
    if lengths.ndim != 1 or len(lengths) < 1 or np.any(lengths <= 0):
        raise SkeletonError(f"chain {name!r}: bone lengths must be a non-empty positive vector")
    J = len(lengths) + 1
    offsets = np.zeros((J, 3))
    offsets[1:, 0] = lengths
    dof = (6,) + (2,) * (J - 2) + (0,)
    names = joint_names or tuple(f"{name}_{j}" for j in range(J))
    return Skeleton(name, names, tuple(range(-1, J - 1)), offsets, dof, units=units, fps=fps)


def bone_lengths_from_positions(positions: np.ndarray, parents: tuple[int, ...]) -> np.ndarray:
    """Median over frames of each bone's length, from joint tracks ``(T, J, 3)``.

    The median, because tracked lengths vary frame to frame (depth-image tracking) and have
    outliers (tracking jumps); it is what the fixed-length skeleton of a recording is set to."""
    positions = np.asarray(positions, dtype=np.float64)
    p = np.asarray(parents)
    lengths = np.linalg.norm(positions[:, 1:] - positions[:, p[1:]], axis=-1)
    return np.median(lengths, axis=0)


def chain_from_positions(name: str, positions: np.ndarray, *, units: str = "", fps: float = 25.0):
    """A chain skeleton whose bone lengths are the medians of a recording ``(T, J, 3)``."""
    positions = np.asarray(positions, dtype=np.float64)
    parents = tuple(range(-1, positions.shape[1] - 1))
    return chain(name, bone_lengths_from_positions(positions, parents), units=units, fps=fps)


# ---------------------------------------------------------------------- built-ins

# Human3.6M, 32 joints: tree and rest offsets (mm) of the exp-map literature (Martinez et al. 2017,
# forward_kinematics.py). Joints with DoF 0 never move in the data: their exp-map channels have
# zero variance in H3.6M (the literature's 54 used dimensions are the root's 6 plus these joints').
_H36M_NAMES = (
    "Hips", "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase", "RightToeSite",
    "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "LeftToeSite",
    "Spine", "Spine1", "Neck", "Head", "HeadSite",
    "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand", "LeftHandThumb", "LeftThumbSite",
    "LeftWristEnd", "LeftWristSite",
    "RightShoulder", "RightArm", "RightForeArm", "RightHand", "RightHandThumb", "RightThumbSite",
    "RightWristEnd", "RightWristSite",
)  # fmt: skip
_H36M_PARENTS = (
    -1, 0, 1, 2, 3, 4, 0, 6, 7, 8, 9, 0, 11, 12, 13, 14,
    12, 16, 17, 18, 19, 20, 19, 22, 12, 24, 25, 26, 27, 28, 27, 30,
)  # fmt: skip
_H36M_OFFSETS = (
    (0, 0, 0), (-132.948591, 0, 0), (0, -442.894612, 0), (0, -454.206447, 0),
    (0, 0, 162.767078), (0, 0, 74.999437), (132.948826, 0, 0), (0, -442.894413, 0),
    (0, -454.206590, 0), (0, 0, 162.767426), (0, 0, 74.999948), (0, 0.1, 0),
    (0, 233.383263, 0), (0, 257.077681, 0), (0, 121.134938, 0), (0, 115.002227, 0),
    (0, 257.077681, 0), (0, 151.034226, 0), (0, 278.882773, 0), (0, 251.733451, 0),
    (0, 0, 0), (0, 0, 99.999627), (0, 100.000188, 0), (0, 0, 0),
    (0, 257.077681, 0), (0, 151.031437, 0), (0, 278.892924, 0), (0, 251.728680, 0),
    (0, 0, 0), (0, 0, 99.999888), (0, 137.499922, 0), (0, 0, 0),
)  # fmt: skip
_H36M_MOVING = {1, 2, 3, 4, 6, 7, 8, 9, 11, 12, 13, 14, 16, 17, 18, 19, 24, 25, 26, 27}

# CMU-Mocap benchmark, 38 joints (Li et al. 2018; Mao et al. 2019 `_some_variables_cmu`): the CMU
# ASF skeleton in ASF length units scaled by 70 (the literature's scale; 1 ASF unit is 0.056444 m,
# so one of these "mm" is 0.806 real mm). Moving joints: those whose exp-map channels vary in the
# benchmark's training files.
_CMU_NAMES = (
    "root", "lhipjoint", "lfemur", "ltibia", "lfoot", "ltoes", "ltoes_end",
    "rhipjoint", "rfemur", "rtibia", "rfoot", "rtoes", "rtoes_end",
    "lowerback", "upperback", "thorax", "lowerneck", "upperneck", "head", "head_end",
    "lclavicle", "lhumerus", "lradius", "lwrist", "lhand", "lfingers", "lfingers_end",
    "lthumb", "lthumb_end",
    "rclavicle", "rhumerus", "rradius", "rwrist", "rhand", "rfingers", "rfingers_end",
    "rthumb", "rthumb_end",
)  # fmt: skip
_CMU_PARENTS = (
    -1, 0, 1, 2, 3, 4, 5, 0, 7, 8, 9, 10, 11, 0, 13, 14, 15, 16, 17, 18,
    15, 20, 21, 22, 23, 24, 25, 23, 27, 15, 29, 30, 31, 32, 33, 34, 32, 36,
)  # fmt: skip
_CMU_OFFSETS_ASF = (
    (0, 0, 0), (0, 0, 0), (1.65674, -1.80282, 0.62477), (2.5972, -7.13576, 0),
    (2.49236, -6.8477, 0), (0.19704, -0.54136, 2.14581), (0, 0, 1.11249), (0, 0, 0),
    (-1.6107, -1.80282, 0.62476), (-2.59502, -7.12977, 0), (-2.4678, -6.78024, 0),
    (-0.23024, -0.63258, 2.13368), (0, 0, 1.11569), (0, 0, 0), (0.01961, 2.0545, -0.14112),
    (0.01021, 2.06436, -0.05921), (0, 0, 0), (0.00713, 1.56711, 0.14968),
    (0.03429, 1.56041, -0.10006), (0.01305, 1.6256, -0.05265), (0, 0, 0),
    (3.54205, 0.90436, -0.17364), (4.86513, 0, 0), (3.35554, 0, 0), (0, 0, 0),
    (0.66117, 0, 0), (0.53306, 0, 0), (0, 0, 0), (0.5412, 0, 0.5412), (0, 0, 0),
    (-3.49802, 0.75994, -0.32616), (-5.02649, 0, 0), (-3.36431, 0, 0), (0, 0, 0),
    (-0.73041, 0, 0), (-0.58887, 0, 0), (0, 0, 0), (-0.59786, 0, 0.59786),
)  # fmt: skip
_CMU_SCALE = 70.0
_CMU_MOVING = {2, 3, 4, 5, 8, 9, 10, 11, 13, 14, 15, 16, 17, 18, 21, 22, 23, 24, 25, 27,
               30, 31, 32, 33, 34, 36}  # fmt: skip

# Median bone lengths of the paper's tracks (training subjects: mouse S1, S3, S4; fish S1, S2),
# in the recordings' own units; `chain_from_positions` rebuilds them from any recording.
_MOUSE_LENGTHS = (12.891, 11.041, 11.919, 16.982)
_FISH_LENGTHS = (86.566,) * 20


def _tree(name, names, parents, offsets, moving, units, fps, description) -> Skeleton:
    dof = tuple(6 if j == 0 else (3 if j in moving else 0) for j in range(len(parents)))
    return Skeleton(name, names, parents, np.asarray(offsets, float), dof, units, fps, description)


def _builtin(name: str) -> Skeleton:
    if name == "h36m":
        return _tree(
            "h36m", _H36M_NAMES, _H36M_PARENTS, _H36M_OFFSETS, _H36M_MOVING, "mm", 25.0,
            "Human3.6M 32-joint exp-map skeleton (Martinez et al. 2017)",
        )  # fmt: skip
    if name == "cmu":
        return _tree(
            "cmu", _CMU_NAMES, _CMU_PARENTS, np.asarray(_CMU_OFFSETS_ASF) * _CMU_SCALE,
            _CMU_MOVING, "mm", 60.0, "CMU-Mocap benchmark 38-joint skeleton (Mao et al. 2019)",
        )  # fmt: skip
    if name == "mouse":
        return chain("mouse", _MOUSE_LENGTHS, units="data", fps=25.0)
    if name == "fish":
        return chain("fish", _FISH_LENGTHS, units="data", fps=50.0)
    raise SkeletonError(f"unknown skeleton {name!r}; built-in skeletons: {', '.join(BUILTINS)}")


BUILTINS = ("h36m", "cmu", "fish", "mouse")
_CACHE: dict[str, Skeleton] = {}


def get(name: str) -> Skeleton:
    """A built-in skeleton by name: ``h36m``, ``cmu``, ``fish`` or ``mouse``."""
    if name not in _CACHE:
        _CACHE[name] = _builtin(name)
    return _CACHE[name]
