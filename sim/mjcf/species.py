"""Species geometry of a model: capsules, vertical axis, floor, unit and neutral pose.

Human capsule radii come from anthropometric girths (ANSUR II, Gordon et al. 2014, male means,
rounded; see ``HUMAN_RADII_MM``) scaled by the figure's height; a fish body tapers along the
profile of Kern & Koumoutsakos (2006); a mouse has a trunk.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from forecast import kinematics, poses
from forecast import skeleton as skeletons
from forecast.skeleton import Skeleton
from sim import reference as references

# Capsule radius per body segment, mm, for a figure of the ANSUR II male mean stature (1756 mm):
# the girth at the middle of the segment / 2 pi, from ANSUR II male means (Gordon et al. 2014,
# "2012 Anthropometric Survey of U.S. Army Personnel", NATICK/TR-15/007), rounded: thigh (mean of
# upper-thigh and knee girth), shin (mean of calf and ankle girth), upper arm (biceps girth),
# forearm (mean of forearm and wrist girth), neck (neck girth); trunk: half the chest depth;
# pelvis: half the buttock depth less the soft tissue the hip-joint capsule already covers;
# head: half the head breadth; foot, hand: a third and a quarter of foot and hand breadth;
# shoulder girdle and digits by judgement. Approximate by design: capsules are a crude body.
HUMAN_RADII_MM = {
    "pelvis": 90.0, "trunk": 125.0, "neck": 60.0, "head": 78.0, "shoulder": 50.0,
    "upper_arm": 50.0, "forearm": 37.0, "hand": 25.0, "finger": 10.0, "thumb": 10.0,
    "thigh": 80.0, "shin": 50.0, "foot": 35.0, "toe": 22.0,
}  # fmt: skip
ANSUR_STATURE_MM = 1756.0

# The segment each body's capsules belong to (the body of joint j holds the bones j -> child).
_CMU_SEGMENTS = {
    "lhipjoint": "pelvis", "rhipjoint": "pelvis", "lfemur": "thigh", "rfemur": "thigh",
    "ltibia": "shin", "rtibia": "shin", "lfoot": "foot", "rfoot": "foot", "ltoes": "toe",
    "rtoes": "toe", "lowerback": "trunk", "upperback": "trunk", "thorax": "trunk",
    "lowerneck": "neck", "upperneck": "neck", "head": "head", "lclavicle": "shoulder",
    "rclavicle": "shoulder", "lhumerus": "upper_arm", "rhumerus": "upper_arm",
    "lradius": "forearm", "rradius": "forearm", "lwrist": "hand", "rwrist": "hand",
    "lhand": "hand", "rhand": "hand", "lfingers": "finger", "rfingers": "finger",
    "lthumb": "thumb", "rthumb": "thumb",
}  # fmt: skip
_H36M_SEGMENTS = {
    "Hips": "pelvis", "RightUpLeg": "thigh", "LeftUpLeg": "thigh", "RightLeg": "shin",
    "LeftLeg": "shin", "RightFoot": "foot", "LeftFoot": "foot", "RightToeBase": "toe",
    "LeftToeBase": "toe", "Spine": "trunk", "Spine1": "trunk", "Neck": "neck", "Head": "head",
    "LeftShoulder": "shoulder", "RightShoulder": "shoulder", "LeftArm": "upper_arm",
    "RightArm": "upper_arm", "LeftForeArm": "forearm", "RightForeArm": "forearm",
    "LeftHand": "hand", "RightHand": "hand", "LeftHandThumb": "thumb",
    "RightHandThumb": "thumb", "LeftWristEnd": "finger", "RightWristEnd": "finger",
}  # fmt: skip
# The joints at the balls of the feet: foot contact and skating are judged on them (an ankle
# joint stands several centimetres above the floor).
HUMAN_FEET = {"cmu": ("ltoes", "rtoes"), "h36m": ("LeftToeBase", "RightToeBase")}
# Length of one skeleton unit in metres, where it is known (fish units are not stated; mouse
# values look like millimetres, as the data's README says).
METERS_PER_UNIT = {"h36m": 1e-3, "cmu": 0.056444 / 70.0, "mouse": 1e-3}

# Fish half-width along the body (Kern & Koumoutsakos 2006, J. Exp. Biol. 209, "Simulations of
# optimized anguilliform swimming", eq. 1): w(s) = sqrt(2 w_h s - s^2) up to s_b, a parabola to
# s_t, then linear to the tail tip; s_b = w_h = 0.04 L, s_t = 0.95 L, w_t = 0.01 L.
_FISH_PROFILE = {"w_h": 0.04, "s_b": 0.04, "s_t": 0.95, "w_t": 0.01}
# Mouse trunk, radius per bone as a fraction of the tracked chain length (head -> neck, neck ->
# back, back -> hips, hips -> tail base): an adult laboratory mouse is about 3 times as long as
# it is wide, widest at the hips (approximate proportions).
_MOUSE_RADII = (0.10, 0.15, 0.17, 0.15)

_TINY_BONE = 0.01  # bones shorter than this fraction of the skeleton size get no capsule


@dataclass(frozen=True)
class Capsule:
    """The geom of one bone, in the body of its start joint ``body``: the segment
    ``p_body + s (p_child - p_body)`` for ``s`` in ``[s0, s1]``, swept by a ball of ``radius``.

    Each capsule is shortened by its radius at both ends, so that its caps end at the joints
    rather than bulging past them: then a limb's capsule does not reach into the trunk at the
    shoulder or hip, and those pairs stay in collision checking (an arm through the chest is
    seen). A bone shorter than its diameter becomes a ball at its middle (``s0 = s1 = 0.5``)."""

    body: int
    child: int
    radius: float
    s0: float
    s1: float


@dataclass(frozen=True)
class Species:
    kind: str  # human, fish, mouse, generic
    up: np.ndarray
    floor: float
    meters_per_unit: float | None
    capsules: tuple[Capsule, ...]
    segment: dict[int, str]  # body (joint) -> default class of its geoms
    feet: tuple[str, ...]
    neutral: np.ndarray  # full Lie form (J, 6) of the neutral pose


def _neutral_lie(skeleton: Skeleton, base: str | None) -> np.ndarray:
    if base in ("cmu", "h36m"):
        e = references.neutral_expmap(skeletons.get(base))
    else:
        e = np.zeros(3 + 3 * skeleton.num_joints)
    return poses.expmap_to_lie(e, skeleton)


def _bones(skeleton: Skeleton) -> list[tuple[int, int]]:
    """Bones that get a geom: ``(body j, child k)``, skipping near-zero lengths and duplicates
    (h36m's neck and both shoulders start at one point)."""
    out, seen = [], set()
    for k in range(1, skeleton.num_joints):
        j = skeleton.parents[k]
        if skeleton.lengths[k] < _TINY_BONE * skeleton.size:
            continue
        key = (j, tuple(np.round(skeleton.bone_t[k], 9)))
        if key in seen:
            continue
        seen.add(key)
        out.append((j, k))
    return out


def _fish_half_width(s: float) -> float:
    p = _FISH_PROFILE
    if s < p["s_b"]:
        return math.sqrt(max(2 * p["w_h"] * s - s * s, 0.0))
    if s < p["s_t"]:
        return p["w_h"] - (p["w_h"] - p["w_t"]) * ((s - p["s_b"]) / (p["s_t"] - p["s_b"])) ** 2
    return p["w_t"] * (1 - s) / (1 - p["s_t"])


def _up_axis(
    kind: str, positions: np.ndarray | None, neutral_pos: np.ndarray, size: float
) -> np.ndarray:
    """Vertical axis. Humans: +y (their data are y-up). Animals: the direction in which the
    reference tracks vary least (they move on a floor or in a shallow tank), pointing toward the
    camera at the origin. Others: +y if the rest pose stands along y, else +z."""
    if kind == "human":
        return np.array([0.0, 1.0, 0.0])
    if positions is None:
        extent = np.ptp(neutral_pos, axis=0)
        return np.array([0.0, 1.0, 0.0]) if extent[1] >= 0.5 * size else np.eye(3)[2]
    flat = positions.reshape(-1, 3)
    _, vecs = np.linalg.eigh(_covariance(flat))
    up = vecs[:, 0]
    return -up if up @ -flat.mean(0) < 0 else up


def _covariance(points: np.ndarray) -> np.ndarray:
    """The 3x3 covariance of ``points (N, 3)``, each entry an exactly rounded sum (``math.fsum``)
    so that it does not depend on the BLAS kernel or thread count that ``np.cov`` would use."""
    centred = points - np.array([math.fsum(c) / len(points) for c in points.T])
    cov = np.empty((3, 3))
    for a in range(3):
        for b in range(a, 3):
            cov[a, b] = cov[b, a] = math.fsum(centred[:, a] * centred[:, b]) / (len(points) - 1)
    return cov


def capsule_ends(
    positions: np.ndarray, capsules: Sequence[Capsule]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``a, b (..., G, 3)`` segment ends and ``r (G,)`` radii of the capsules at ``positions``."""
    j = np.array([c.body for c in capsules], dtype=int)
    k = np.array([c.child for c in capsules], dtype=int)
    s0 = np.array([c.s0 for c in capsules])[:, None]
    s1 = np.array([c.s1 for c in capsules])[:, None]
    d = positions[..., k, :] - positions[..., j, :]
    return (
        positions[..., j, :] + s0 * d,
        positions[..., j, :] + s1 * d,
        np.array([c.radius for c in capsules]),
    )


def lowest_points(positions: np.ndarray, capsules: Sequence[Capsule], up: np.ndarray) -> np.ndarray:
    """Per frame, the height along ``up`` of the lowest surface point of the body ``(...,)``."""
    a, b, r = capsule_ends(positions, capsules)
    return np.min(np.minimum(a @ up, b @ up) - r, axis=-1)


def _capsule(j: int, k: int, radius: float, length: float) -> Capsule:
    if length > 2 * radius:
        return Capsule(j, k, radius, radius / length, 1 - radius / length)
    return Capsule(j, k, radius, 0.5, 0.5)


def species_for(skeleton: Skeleton, reference_positions: np.ndarray | None = None) -> Species:
    """Geometry, vertical axis, floor and neutral pose of ``skeleton``'s model."""
    base = skeleton.variant_of()
    kind = {"cmu": "human", "h36m": "human", "fish": "fish", "mouse": "mouse"}.get(base, "generic")
    neutral = _neutral_lie(skeleton, base)
    neutral_pos = kinematics.lie_to_positions(neutral, skeleton)
    bones = _bones(skeleton)
    radii, segment = {}, {}
    if kind == "human":
        table = _CMU_SEGMENTS if base == "cmu" else _H36M_SEGMENTS
        scale = float(np.ptp(neutral_pos[:, 1])) / ANSUR_STATURE_MM
        for j, k in bones:
            segment[j] = table.get(skeleton.joint_names[j], "trunk")
            radii[k] = HUMAN_RADII_MM[segment[j]] * scale
    elif kind in ("fish", "mouse"):
        total = float(sum(skeleton.lengths[k] for _, k in bones))
        along = 0.0
        for i, (j, k) in enumerate(bones):
            segment[j] = kind
            if kind == "fish":
                radii[k] = _fish_half_width((along + 0.5 * skeleton.lengths[k]) / total) * total
            else:
                radii[k] = _MOUSE_RADII[min(i, len(_MOUSE_RADII) - 1)] * total
            along += skeleton.lengths[k]
    else:
        for j, k in bones:
            segment[j] = "limb"
            radii[k] = float(np.clip(0.15 * skeleton.lengths[k], 0.01 * skeleton.size,
                                     0.04 * skeleton.size))  # fmt: skip
    capsules = tuple(_capsule(j, k, radii[k], float(skeleton.lengths[k])) for j, k in bones)
    up = _up_axis(kind, reference_positions, neutral_pos, skeleton.size)
    # The floor: under the reference motion's lowest body points (5th percentile over frames,
    # so tracking outliers do not set it), or where the neutral pose stands.
    if reference_positions is not None and capsules:
        floor = float(np.percentile(lowest_points(reference_positions, capsules, up), 5.0))
    elif capsules:
        floor = float(lowest_points(neutral_pos, capsules, up))
    else:
        floor = float((neutral_pos @ up).min())
    feet = HUMAN_FEET.get(base, ()) if kind == "human" else ()
    mpu = METERS_PER_UNIT.get(base) if base else None
    if kind == "human" and mpu is None:
        mpu = ANSUR_STATURE_MM * 1e-3 / float(np.ptp(neutral_pos[:, 1]))
    return Species(kind, up, floor, mpu, capsules, segment, feet, neutral)
