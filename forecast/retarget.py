"""Recordings of another subject or rig carried onto a model's skeleton.

A model trained on the CMU benchmark skeleton (``cmu``) sees one set of bones; a CMU subject's own
ASF/AMC files, or a BVH export of them, have the same joints with other bone lengths, and BVH
files name them otherwise. :func:`retarget` carries an exp-map recording across by the joint
correspondence:

1. Each target joint is matched to a source joint by name. Names are compared case-blind through
   one of the naming schemes of :data:`SCHEMES` (the ASF names themselves; the two BVH exports
   of the CMU database in the shared data, fairmotion's ``LeftUpLeg`` and bvh11's ``LeftHip``),
   whichever matches the most source joints.
2. The source pose's world (global) rotations ``G`` are computed. A matched target joint ``j``
   with source ``k`` takes ``G_j = G_k T_j``, where ``T_j`` is the least rotation taking the
   target's rest direction of ``j``'s bone onto the source's rest direction of the same bone
   (from ``j`` to its first matched child): the bone then points where the source bone points,
   twist included, whatever the two rest poses. Unmatched joints, and joints the target fixes
   (0 DoF), keep their rest rotation relative to their parent. Local rotations are
   ``G_parent^T G_j``, as exp-maps of the target.
3. The root position is scaled by the ratio of the two skeletons' leg lengths (hip to ankle), so
   that the hips stay at the target's standing height (this also converts units).
4. The frame rate is resampled to the target's (every ``n``-th frame for a whole ratio, else
   rotations interpolated along the shortest arc and positions linearly).

What was changed is returned as a dict (the Rollout's ``meta["retargeted_from"]``): source
skeleton, scheme, matched and unmatched joints, the largest rest-direction correction, the root
scale and the frame rates.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from forecast import kinematics
from forecast.errors import UserError
from forecast.lie import minimal_rotation
from forecast.motion import Motion
from forecast.skeleton import Skeleton

# cmu joint -> source joint name, per naming scheme. Joints not listed are matched by their own
# name in every scheme (the ASF names of CMU subjects are the benchmark's).
_BVH_SIDES = {
    "fairmotion": {
        "root": "Hips", "hipjoint": "{S}HipJoint", "femur": "{Side}UpLeg", "tibia": "{Side}Leg",
        "foot": "{Side}Foot", "toes": "{Side}ToeBase", "clavicle": "{Side}Shoulder",
        "humerus": "{Side}Arm", "radius": "{Side}ForeArm", "wrist": "{Side}Hand",
        "hand": "{Side}FingerBase", "fingers": "{S}Fingers", "thumb": "{S}Thumb",
        "lowerback": "LowerBack", "upperback": "Spine", "thorax": "Spine1", "lowerneck": "Neck",
        "upperneck": "Neck1", "head": "Head",
    },
    "bvh11": {
        "root": "Hips", "hipjoint": "{S}HipJoint", "femur": "{Side}Hip", "tibia": "{Side}Knee",
        "foot": "{Side}Ankle", "toes": "{Side}Toe", "clavicle": "{Side}Collar",
        "humerus": "{Side}Shoulder", "radius": "{Side}Elbow", "wrist": "{Side}Wrist",
        "hand": "{s}hand", "fingers": "{S}Fingers", "thumb": "{S}Thumb",
        "lowerback": "lowerback", "upperback": "Chest", "thorax": "Chest2",
        "lowerneck": "lowerneck", "upperneck": "Neck", "head": "Head",
    },
}  # fmt: skip
_SIDED = ("hipjoint", "femur", "tibia", "foot", "toes", "clavicle", "humerus", "radius", "wrist",
          "hand", "fingers", "thumb")  # fmt: skip


def _scheme(table: dict[str, str]) -> dict[str, str]:
    out = {}
    for part, pattern in table.items():
        if part in _SIDED:
            for s, side in (("l", "Left"), ("r", "Right")):
                out[s + part] = pattern.format(S=s.upper(), Side=side, s=s)
        else:
            out[part] = pattern
    for name in list(out):
        if not name.endswith("_end"):
            out.setdefault(f"{name}_end", f"{out[name]}_end")
    return out


SCHEMES: dict[str, dict[str, str]] = {
    "same names": {},
    **{name: _scheme(table) for name, table in _BVH_SIDES.items()},
}


def correspondence(source: Skeleton, target: Skeleton) -> tuple[str, dict[int, int]]:
    """The naming scheme that matches the most joints, and target joint -> source joint."""
    index = {n.lower(): k for k, n in enumerate(source.joint_names)}
    best: tuple[str, dict[int, int]] = ("same names", {})
    for scheme, names in SCHEMES.items():
        match = {}
        for j, name in enumerate(target.joint_names):
            k = index.get(names.get(name, name).lower())
            if k is not None:
                match[j] = k
        if len(match) > len(best[1]):
            best = (scheme, match)
    return best


def _rest_positions(skeleton: Skeleton) -> np.ndarray:
    return kinematics.expmap_to_positions(np.zeros(3 + 3 * skeleton.num_joints), skeleton)


def _leg_length(skeleton: Skeleton, rest: np.ndarray, hip: int, ankle: int) -> float:
    total, k = 0.0, ankle
    while k != hip and k > 0:
        parent = skeleton.parents[k]
        total += float(np.linalg.norm(rest[k] - rest[parent]))
        k = parent
    return total


def resample(motion: Motion, fps: float) -> Motion:
    """A motion at another frame rate (module docstring, step 4; joint tracks linearly)."""
    if abs(motion.fps - fps) < 1e-9:
        return motion
    ratio = motion.fps / fps
    whole = abs(ratio - round(ratio)) < 1e-9 and round(ratio) >= 1
    if motion.expmap is None:
        x = motion.positions
        if whole:
            out = x[:: int(round(ratio))]
        else:
            t = np.arange(0.0, (len(x) - 1) / motion.fps + 1e-12, 1.0 / fps) * motion.fps
            i = np.minimum(np.floor(t).astype(int), max(len(x) - 2, 0))
            f = (t - i)[:, None, None]
            out = x[i] * (1 - f) + x[np.minimum(i + 1, len(x) - 1)] * f
        return Motion(motion.skeleton, float(fps), positions=out, source=motion.source,
                      name=motion.name, meta=dict(motion.meta))  # fmt: skip
    if whole:
        e = motion.expmap[:: int(round(ratio))]
    else:
        T, J = motion.num_frames, motion.skeleton.num_joints
        t = np.arange(0.0, (T - 1) / motion.fps + 1e-12, 1.0 / fps) * motion.fps
        i = np.minimum(np.floor(t).astype(int), max(T - 2, 0))
        f = (t - i)[:, None]
        i1 = np.minimum(i + 1, T - 1)
        x = motion.expmap
        root = x[i, :3] * (1 - f) + x[i1, :3] * f
        r0 = Rotation.from_rotvec(x[i, 3:].reshape(-1, 3))
        r1 = Rotation.from_rotvec(x[i1, 3:].reshape(-1, 3))
        step = (r0.inv() * r1).as_rotvec() * np.repeat(f, J, axis=0)
        rot = (r0 * Rotation.from_rotvec(step)).as_rotvec().reshape(len(t), 3 * J)
        e = np.concatenate([root, rot], axis=1)
    return Motion(motion.skeleton, float(fps), expmap=e, source=motion.source, name=motion.name,
                  meta=dict(motion.meta))  # fmt: skip


def retarget(motion: Motion, target: Skeleton, fps: float | None = None) -> tuple[Motion, dict]:
    """``motion`` on ``target`` at ``fps`` (default the target's), and what was changed
    (module docstring). A motion on a skeleton of the same tree and degrees of freedom (and, for
    exp-maps of the same joints, the same bones) at ``fps`` comes back as it is, with an empty
    dict; at another rate it is only resampled."""
    fps = float(fps if fps is not None else target.fps)
    source = motion.skeleton
    where = motion.source or motion.name or "recording"
    same_tree = source.parents == target.parents and source.dof == target.dof
    # The same tree is used as it is (the free parameters mean the same), except an exp-map
    # recording of the same joints with other bones, whose rest directions differ.
    other_bones = motion.expmap is not None and source.joint_names == target.joint_names
    if same_tree and not (other_bones and not source.same_bones(target)):
        if abs(motion.fps - fps) < 1e-9:
            return motion, {}
        return resample(motion, fps), _describe(motion, target, "same skeleton", {}, 0.0, 1.0, fps)
    if motion.expmap is None:
        raise UserError(
            f"{where}: joint tracks on skeleton {source.name!r} cannot be retargeted onto "
            f"{target.name!r} by joint names; fit them as keypoints (forecast.keypoints)"
        )
    scheme, match = correspondence(source, target)
    moving = [j for j in range(target.num_joints) if target.dof[j] > 0]
    if 0 not in match or sum(j in match for j in moving) < 0.75 * len(moving):
        found = sum(j in match for j in moving)
        raise UserError(
            f"{where}: skeleton {source.name!r} shares too few joints with the model's "
            f"{target.name!r} ({found} of its {len(moving)} moving joints by name); "
            "retargeting needs the same joints"
        )
    src = resample(motion, fps)
    rest_t, rest_s = _rest_positions(target), _rest_positions(source)
    T_align = np.broadcast_to(np.eye(3), (target.num_joints, 3, 3)).copy()
    worst = 0.0
    for j, k in match.items():
        kids = [c for c in target.children[j] if c in match]
        for c in kids:
            a, b = rest_t[c] - rest_t[j], rest_s[match[c]] - rest_s[k]
            if np.linalg.norm(a) > 1e-9 * target.size and np.linalg.norm(b) > 1e-9 * source.size:
                T_align[j] = minimal_rotation(a / np.linalg.norm(a), b / np.linalg.norm(b))
                worst = max(worst, float(np.degrees(Rotation.from_matrix(T_align[j]).magnitude())))
                break
    F = src.num_frames
    r = src.expmap[:, 3:].reshape(F, source.num_joints, 3)
    L = Rotation.from_rotvec(-r.reshape(-1, 3)).as_matrix().reshape(F, source.num_joints, 3, 3)
    G = np.empty_like(L)
    G[:, 0] = L[:, 0]
    for k in range(1, source.num_joints):
        G[:, k] = G[:, source.parents[k]] @ L[:, k]
    Gt = np.empty((F, target.num_joints, 3, 3))
    for j in range(target.num_joints):
        if j in match and (j == 0 or target.dof[j] > 0):
            Gt[:, j] = G[:, match[j]] @ T_align[j]
        else:
            Gt[:, j] = Gt[:, target.parents[j]]
    Lt = np.empty_like(Gt)
    Lt[:, 0] = Gt[:, 0]
    Lt[:, 1:] = np.swapaxes(Gt[:, list(target.parents[1:])], -1, -2) @ Gt[:, 1:]
    rt = -Rotation.from_matrix(Lt.reshape(-1, 3, 3)).as_rotvec().reshape(F, -1)
    scale = _root_scale(source, target, match, rest_s, rest_t)
    expmap = np.concatenate([src.expmap[:, :3] * scale, rt], axis=1)
    out = Motion(target, fps, expmap=expmap, source=motion.source, name=motion.name,
                 meta={**motion.meta, "retargeted_from": source.name})  # fmt: skip
    return out, _describe(motion, target, scheme, match, worst, scale, fps)


def _root_scale(source, target, match, rest_s, rest_t) -> float:
    """Target over source leg length (hip to ankle, each side that both have)."""
    ratios = []
    for hip, ankle in (("lfemur", "lfoot"), ("rfemur", "rfoot")):
        if hip not in target.joint_names or ankle not in target.joint_names:
            continue
        h, a = target.joint_index(hip), target.joint_index(ankle)
        if h in match and a in match:
            lt = _leg_length(target, rest_t, h, a)
            ls = _leg_length(source, rest_s, match[h], match[a])
            if lt > 0 and ls > 0:
                ratios.append(lt / ls)
    if ratios:
        return float(np.mean(ratios))
    return float(target.size / source.size)


def _describe(motion: Motion, target: Skeleton, scheme: str, match: dict[int, int],
              worst: float, scale: float, fps: float) -> dict:  # fmt: skip
    source = motion.skeleton
    moving = [j for j in range(target.num_joints) if target.dof[j] > 0]
    unmatched = [target.joint_names[j] for j in moving if j not in match] if match else []
    if not match:
        summary = f"resampled from {motion.fps:g} to {fps:g} fps"
    else:
        summary = (
            f"retargeted from skeleton {source.name!r} ({motion.fps:g} fps) onto "
            f"{target.name!r} ({fps:g} fps) by joint names ({scheme}; "
            f"{len(moving) - len(unmatched)} of {len(moving)} moving joints matched, rest "
            f"directions corrected by up to {worst:.1f} deg, root x {scale:.4g})"
        )
    return {
        "skeleton": source.name,
        "source": motion.source,
        "scheme": scheme,
        "matched": {target.joint_names[j]: source.joint_names[k] for j, k in match.items()},
        "unmatched": unmatched,
        "rest_correction_max_deg": round(worst, 3),
        "root_scale": scale,
        "fps": [float(motion.fps), fps],
        "summary": summary,
    }
