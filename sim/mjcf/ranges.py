"""Per-DoF joint ranges: the rules, their sources, and the check of a trajectory against them.

A range is a box on three coordinates of a moving joint's rotation ``R_j`` (relative to its
parent's bone frame); MuJoCo's ball-joint range is one cone on the total angle, so the boxes are
kept in the model's ``<custom>`` data and checked by :mod:`sim.plausibility`:

* ``euler_xyz`` (human built-ins): the extrinsic x-y-z Euler angles of ``M = P^T R_j Q``, with
  ``P``, ``Q`` constant per joint such that ``M`` is the rotation of the CMU ASF convention
  (``M = C^T L C`` with ``L`` the exp-map local rotation and ``C`` the bone's ASF ``axis``);
  those angles are the AMC ``rx ry rz`` values, so the CMU ASF limits apply directly. Every
  rotation has two Euler triples; a pose is within range when either is.
* ``rotvec`` (animals, any other skeleton): the twist of ``R_j`` about the bone and the rotation
  vector of its swing (for 2-DoF bones, whose twist is 0, the Lie parameters ``w_y``, ``w_z``).
* ``cone`` (3-DoF joints of other skeletons whose reference is joint tracks): the swing's angle
  alone, which does not depend on the parent's twist that tracks leave open.

Digits (joints whose bones are all shorter than ``DIGIT_FRACTION`` of the size) get no range,
nor, with a joint-track reference, joints whose children all sit on them.

Sources: CMU ASF limits (subject 01's ``01.asf`` from VICON BodyBuilder, the same per-bone limits
dm_control's ``humanoid_CMU.xml`` uses), widened wherever the reference motion (training split)
goes beyond them: ``[p0.1 - m, p99.9 + m]`` with margin ``m = max(5 deg, 10 % of the span)``;
DoFs the ASF locks, and every DoF of other skeletons, take that data interval alone. h36m takes
the data interval of real H3.6M rotations (the per-joint marginal samples of the training
subjects, :func:`sim.reference.h36m_marginal_rotations`) on the ASF axes turned to the data's
mean (:func:`marginal_ranges`); without that file, CMU's limits carried through the joint
correspondence of :mod:`sim.reference`, widened by CMU motion re-targeted onto h36m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from forecast.skeleton import Skeleton
from sim import reference as references

_EX = np.array([1.0, 0.0, 0.0])
_DEG = math.pi / 180.0

# CMU ASF bone axes (degrees, XYZ) and the limits of the DoFs it lists, from subject 01's
# 01.asf (VICON BodyBuilder); the same per-bone limits dm_control's humanoid_CMU.xml carries.
# Bones without DoF (hip joints) are absent.
ASF_LIMITS: dict[str, tuple[tuple[float, float, float], str, tuple[tuple[float, float], ...]]] = {
    "lfemur": ((0, 0, 20), "xyz", ((-160, 20), (-70, 70), (-60, 70))),
    "ltibia": ((0, 0, 20), "x", ((-10, 170),)),
    "lfoot": ((-90, 0, 20), "xz", ((-45, 90), (-70, 20))),
    "ltoes": ((-90, 0, 20), "x", ((-90, 20),)),
    "rfemur": ((0, 0, -20), "xyz", ((-160, 20), (-70, 70), (-70, 60))),
    "rtibia": ((0, 0, -20), "x", ((-10, 170),)),
    "rfoot": ((-90, 0, -20), "xz", ((-45, 90), (-20, 70))),
    "rtoes": ((-90, 0, -20), "x", ((-90, 20),)),
    "lowerback": ((0, 0, 0), "xyz", ((-20, 45), (-30, 30), (-30, 30))),
    "upperback": ((0, 0, 0), "xyz", ((-20, 45), (-30, 30), (-30, 30))),
    "thorax": ((0, 0, 0), "xyz", ((-20, 45), (-30, 30), (-30, 30))),
    "lowerneck": ((0, 0, 0), "xyz", ((-20, 45), (-30, 30), (-30, 30))),
    "upperneck": ((0, 0, 0), "xyz", ((-20, 45), (-30, 30), (-30, 30))),
    "head": ((0, 0, 0), "xyz", ((-20, 45), (-30, 30), (-30, 30))),
    "lclavicle": ((0, 0, 0), "yz", ((-20, 10), (0, 20))),
    "lhumerus": ((180, -30, -90), "xyz", ((-60, 90), (-90, 90), (-90, 90))),
    "lradius": ((180, -30, -90), "x", ((-10, 170),)),
    "lwrist": ((0, 90, 90), "y", ((-180, 0),)),
    "lhand": ((0, 90, 90), "xz", ((-90, 90), (-45, 45))),
    "lfingers": ((0, 90, 90), "x", ((0, 90),)),
    "lthumb": ((-90, 45, 0), "xz", ((-45, 45), (-45, 45))),
    "rclavicle": ((0, 0, 0), "yz", ((-10, 20), (-20, 0))),
    "rhumerus": ((180, 30, 90), "xyz", ((-90, 60), (-90, 90), (-90, 90))),
    "rradius": ((180, 30, 90), "x", ((-10, 170),)),
    "rwrist": ((0, -90, -90), "y", ((-180, 0),)),
    "rhand": ((0, -90, -90), "xz", ((-90, 90), (-45, 45))),
    "rfingers": ((0, -90, -90), "x", ((0, 90),)),
    "rthumb": ((-90, -45, 0), "xz", ((-45, 45), (-45, 45))),
}

RANGE_MARGIN_DEG = 5.0
RANGE_MARGIN_FRACTION = 0.10
RANGE_PERCENTILES = (0.1, 99.9)
# Digits: a joint whose bones are all shorter than this fraction of the skeleton size (fingers,
# thumbs, the hand's short bones) gets no range. Its angle is marker noise over a short lever
# (1 cm over a 4 cm bone is 14 deg): real CMU and BVH thumbs leave any range fitted to other
# recordings by 5-10 deg, while what they do is hardly visible.
DIGIT_FRACTION = 0.025


@dataclass(frozen=True)
class JointRange:
    """The per-DoF range of one moving joint (angles in radians; see the module docstring)."""

    joint: str
    index: int
    kind: str  # "euler_xyz", "rotvec" (twist, swing y, swing z) or "cone" (swing angle in y)
    checked: tuple[bool, bool, bool]
    lower: np.ndarray
    upper: np.ndarray
    P: np.ndarray
    Q: np.ndarray
    sources: tuple[str, str, str]


class RangeSet:
    """All ranges of a model, stacked so a whole trajectory is checked at once."""

    def __init__(self, ranges: dict[str, JointRange]):
        self.ranges = ranges
        items = list(ranges.values())
        self.joints = np.array([r.index for r in items], dtype=int)
        self.names = [r.joint for r in items]
        self.euler = np.array([r.kind == "euler_xyz" for r in items], dtype=bool)
        self.cone = np.array([r.kind == "cone" for r in items], dtype=bool)
        self.checked = np.array([r.checked for r in items], dtype=bool).reshape(-1, 3)
        self.lower = np.array([r.lower for r in items]).reshape(-1, 3)
        self.upper = np.array([r.upper for r in items]).reshape(-1, 3)
        self.P = np.array([r.P for r in items]).reshape(-1, 3, 3)
        self.Q = np.array([r.Q for r in items]).reshape(-1, 3, 3)

    def __len__(self) -> int:
        return len(self.names)

    def coordinates(self, R: np.ndarray) -> np.ndarray:
        """``(..., K, 2, 3)`` coordinates (radians) of rotations ``R (..., K, 3, 3)`` of the ranged
        joints: both Euler triples for ``euler_xyz`` joints, the rotation vector twice for
        ``rotvec`` ones."""
        M = np.swapaxes(self.P, -1, -2) @ R @ self.Q
        e = _euler_xyz(M)
        other = _wrap(np.stack([e[..., 0] + np.pi, np.pi - e[..., 1], e[..., 2] + np.pi], -1))
        out = np.stack([e, other], axis=-2)
        if not np.all(self.euler):
            flat = M[..., ~self.euler, :, :]
            st = swing_twist(flat.reshape(-1, 3, 3)).reshape(*flat.shape[:-1])
            out[..., ~self.euler, :, :] = st[..., None, :]
        if np.any(self.cone):
            # The swing's angle alone, in y: it does not depend on how the parent is twisted.
            c = out[..., self.cone, :, :]
            c[..., 1] = np.linalg.norm(c[..., 1:], axis=-1)
            c[..., 2] = 0.0
            out[..., self.cone, :, :] = c
        return out

    def _pick(self, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c = self.coordinates(R)
        ex = np.maximum(np.maximum(self.lower[:, None, :] - c, c - self.upper[:, None, :]), 0.0)
        ex *= self.checked[:, None, :]
        second = ex[..., 1, :].max(axis=-1) < ex[..., 0, :].max(axis=-1)  # the better triple
        pick = second[..., None]
        return (
            np.where(pick, c[..., 1, :], c[..., 0, :]),
            np.where(pick, ex[..., 1, :], ex[..., 0, :]),
        )

    def excess(self, R: np.ndarray) -> np.ndarray:
        """``(..., K, 3)`` how far (radians, >= 0) each checked DoF is outside its range, for the
        coordinate triple that is closer to the box."""
        return self._pick(R)[1]

    def best_coordinates(self, R: np.ndarray) -> np.ndarray:
        """``(..., K, 3)``: the coordinate triple each range check uses."""
        return self._pick(R)[0]


def swing_twist(M: np.ndarray) -> np.ndarray:
    """``(N, 3)``: the twist angle of rotations ``M (N, 3, 3)`` about the bone (x) and the
    rotation vector ``(0, y, z)`` of the swing that turns the bone, ``M = swing Rx(twist)``.
    For a twist-free rotation (2-DoF bones) this is its rotation vector; for 3-DoF joints it
    keeps the swing's range apart from the twist, which references without rotations (joint
    tracks) do not determine."""
    q = Rotation.from_matrix(M).as_quat()  # x, y, z, w
    twist = 2.0 * np.arctan2(q[:, 0], q[:, 3])
    swing = Rotation.from_matrix(M) * Rotation.from_rotvec(-twist[:, None] * _EX)
    out = swing.as_rotvec()
    out[:, 0] = _wrap(twist)
    return out


def _wrap(a: np.ndarray) -> np.ndarray:
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def _euler_xyz(M: np.ndarray) -> np.ndarray:
    """Extrinsic x-y-z Euler angles ``(a, b, c)``, ``M = Rz(c) Ry(b) Rx(a)``, ``|b| <= pi/2``."""
    b = -np.arcsin(np.clip(M[..., 2, 0], -1.0, 1.0))
    a = np.arctan2(M[..., 2, 1], M[..., 2, 2])
    c = np.arctan2(M[..., 1, 0], M[..., 0, 0])
    # At the singularity (|b| = pi/2) only a - c (or a + c) is defined; put it all in a.
    lock = np.abs(M[..., 2, 0]) > 1 - 1e-12
    a = np.where(lock, np.arctan2(-M[..., 1, 2], M[..., 1, 1]), a)
    c = np.where(lock, 0.0, c)
    return np.stack([a, b, c], axis=-1)


def _human_frames(skeleton: Skeleton, base: str) -> dict[int, tuple[np.ndarray, np.ndarray, tuple]]:
    """``P``, ``Q`` and the cited limits for each moving joint of a human built-in."""
    align = skeleton.align
    out = {}
    if base == "cmu":
        for j, name in enumerate(skeleton.joint_names):
            if skeleton.dof[j] != 3:
                continue
            axis, dofs, limits = ASF_LIMITS.get(name, ((0, 0, 0), "", ()))
            C = Rotation.from_euler("xyz", axis, degrees=True).as_matrix()
            P = align[skeleton.parents[j]].T @ C
            Q = align[j].T @ C
            out[j] = (P, Q, _cited(dofs, limits, f"CMU ASF ({name})"))
        return out
    T = references.h36m_alignment()
    for j, name in enumerate(skeleton.joint_names):
        if skeleton.dof[j] != 3 or name not in references.H36M_FROM_CMU:
            continue
        group = references.H36M_CMU_GROUPS.get(name, (references.H36M_FROM_CMU[name],))
        axis = ASF_LIMITS.get(group[0], ((0, 0, 0), "", ()))[0]
        C = Rotation.from_euler("xyz", axis, degrees=True).as_matrix()
        p = skeleton.parents[j]
        Tp = T[skeleton.joint_names[p]]
        P = align[p].T @ Tp.T @ C
        Q = align[j].T @ T[name].T @ C
        lo, hi, have = np.zeros(3), np.zeros(3), [False] * 3
        for member in group:
            if member not in ASF_LIMITS:
                continue
            _, dofs, limits = ASF_LIMITS[member]
            for d, (a, b) in zip(dofs, limits, strict=True):
                k = "xyz".index(d)
                lo[k] += a
                hi[k] += b
                have[k] = True
        label = "+".join(group)
        cited = tuple(
            (lo[k], hi[k], f"CMU ASF ({label}) via the h36m correspondence")
            if have[k] else None
            for k in range(3)
        )  # fmt: skip
        out[j] = (P, Q, cited)
    return out


def _cited(dofs: str, limits: tuple, label: str) -> tuple:
    cited: list = [None, None, None]
    for d, (a, b) in zip(dofs, limits, strict=True):
        cited["xyz".index(d)] = (float(a), float(b), label)
    return tuple(cited)


def _data_interval(values: np.ndarray) -> tuple[float, float]:
    lo, hi = np.percentile(values, RANGE_PERCENTILES)
    margin = max(RANGE_MARGIN_DEG * _DEG, RANGE_MARGIN_FRACTION * (hi - lo))
    return float(lo - margin), float(hi + margin)


def compute_ranges(
    skeleton: Skeleton, reference_rotations: np.ndarray | None, twist_known: bool = True
) -> dict[str, JointRange]:
    """Per-DoF ranges of every moving joint (see the module docstring for the rules).

    ``reference_rotations``: ``(N, J, 3, 3)`` relative bone-frame rotations of real motion on
    ``skeleton`` (:class:`forecast.poses.Pose`), or None (then only cited limits exist: human
    built-ins keep those, other skeletons get no ranges). ``twist_known``: False where they
    were fitted to joint tracks, which show no twist: then a 3-DoF joint's twist is not
    checked."""
    base = skeleton.variant_of()
    human = base in ("cmu", "h36m")
    frames = _human_frames(skeleton, base) if human else {}
    R_all = reference_rotations
    # Joint tracks determine a joint's rotation only through bones leaving it; a joint whose
    # children all sit on it (a wrist with the hand joint at zero offset) could have any share
    # of its subtree's rotation, so a fitted reference says nothing about it.
    lever = np.zeros(skeleton.num_joints)  # each joint's longest bone
    for k in range(1, skeleton.num_joints):
        p = skeleton.parents[k]
        lever[p] = max(lever[p], float(np.linalg.norm(skeleton.offsets[k])))
    turns_a_bone = lever > 1e-9 * skeleton.size
    digit = (lever < DIGIT_FRACTION * skeleton.size) & turns_a_bone
    out: dict[str, JointRange] = {}
    for j, name in enumerate(skeleton.joint_names):
        if j == 0 or skeleton.dof[j] == 0 or digit[j] or not (twist_known or turns_a_bone[j]):
            continue
        if human and j in frames:
            P, Q, cited = frames[j]
            kind, checked = "euler_xyz", (True, True, True)
        elif human:
            continue
        else:
            if R_all is None:
                continue
            P = Q = np.eye(3)
            cited = (None, None, None)
            # Without twists (a reference fitted to joint tracks), a 3-DoF joint's swing
            # components depend on its parent's unknown twist: only the swing angle is checked.
            kind = "cone" if skeleton.dof[j] == 3 and not twist_known else "rotvec"
            checked = (skeleton.dof[j] == 3 and twist_known, True, kind == "rotvec")
        lower, upper, sources = np.zeros(3), np.zeros(3), ["", "", ""]
        coords = None
        if R_all is not None:
            # The data's coordinates, of the Euler triple nearer the cited box (a DoF the ASF
            # locks counts as the box [0, 0]).
            cited_lo = np.array([c[0] * _DEG if c else 0.0 for c in cited])
            cited_hi = np.array([c[1] * _DEG if c else 0.0 for c in cited])
            box = JointRange(name, j, kind, checked, cited_lo, cited_hi, P, Q, ("", "", ""))
            coords = RangeSet({name: box}).best_coordinates(R_all[:, j : j + 1])[:, 0]
        for k in range(3):
            if not checked[k]:
                sources[k] = (
                    "not a DoF (twist of a 2-DoF bone is 0)" if skeleton.dof[j] == 2
                    else "not checked: the reference, joint tracks, shows no twist" if k == 0
                    else "not checked: the swing angle (y) stands for both swing components"
                )  # fmt: skip
                continue
            c = cited[k]
            if coords is not None:
                d_lo, d_hi = _data_interval(coords[:, k])
            if c is not None:
                lo, hi = c[0] * _DEG, c[1] * _DEG
                src = c[2]
                if coords is not None and (d_lo < lo or d_hi > hi):
                    ends = [w for w, past in (("lower", d_lo < lo), ("upper", d_hi > hi)) if past]
                    lo, hi = min(lo, d_lo), max(hi, d_hi)
                    src += f", {' and '.join(ends)} end widened to the data"
            elif human:
                if coords is None:
                    lo, hi = -RANGE_MARGIN_DEG * _DEG, RANGE_MARGIN_DEG * _DEG
                    src = f"no DoF in the CMU ASF: +-{RANGE_MARGIN_DEG:g} deg"
                else:
                    lo, hi = d_lo, d_hi
                    src = "no DoF in the CMU ASF; the data"
            else:
                lo, hi = d_lo, d_hi
                src = "the data"
            lower[k], upper[k], sources[k] = lo, hi, src
        out[name] = JointRange(name, j, kind, checked, lower, upper, P, Q, tuple(sources))
    return out


def marginal_ranges(skeleton: Skeleton, rotations: np.ndarray, label: str) -> dict[str, JointRange]:
    """Ranges of a human built-in's moving joints from real per-joint samples ``rotations``
    (``(N, J, 3, 3)``; only each joint's own column is used, so marginal samples will do).

    The Euler axes stay the ASF ones of :func:`_human_frames`, turned so that the coordinates'
    zero is the samples' mean rotation (``P' = P M_mean``): then real motion lies around zero,
    far from the angle wrap at 180 deg, and each DoF takes the data interval. The cited CMU
    limits are not used: they hold for CMU's rest pose, not for another skeleton's twists."""
    out: dict[str, JointRange] = {}
    for j, (P, Q, _cited_limits) in _human_frames(skeleton, skeleton.variant_of()).items():
        name = skeleton.joint_names[j]
        M = np.swapaxes(P, -1, -2) @ rotations[:, j] @ Q
        P = P @ Rotation.from_matrix(M).mean().as_matrix()
        zero = JointRange(name, j, "euler_xyz", (True,) * 3, np.zeros(3), np.zeros(3), P, Q,
                          ("",) * 3)  # fmt: skip
        coords = RangeSet({name: zero}).best_coordinates(rotations[:, j : j + 1])[:, 0]
        bounds = np.array([_data_interval(coords[:, k]) for k in range(3)])
        out[name] = JointRange(name, j, "euler_xyz", (True,) * 3, bounds[:, 0], bounds[:, 1], P,
                               Q, (f"{label}: the data interval",) * 3)  # fmt: skip
    return out
