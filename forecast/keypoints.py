"""3-D keypoints of common layouts fitted onto the built-in ``cmu`` skeleton.

A keypoint detector or body model gives joint positions in its own layout: COCO's 17 keypoints
(lifted to 3-D), the 24 joints of SMPL, the 25 joints of the Kinect v2. :func:`to_motion` turns
``(T, K, 3)`` keypoints of a layout into a :class:`~forecast.motion.Motion` on the ``cmu``
skeleton, whose free parameters are what the CMU models forecast from:

1. The keypoints are rotated so that ``up`` is +y (the skeleton's vertical) and scaled by the
   ratio of the skeleton's leg length (hip to ankle) to theirs, the median over frames: the fit
   uses only bone directions, but the root's position is in the skeleton's unit.
2. Each ``cmu`` joint takes the keypoint it corresponds to (``docs/keypoints.md`` has the tables),
   or is derived by the layout's rule for what it lacks: COCO has no pelvis, spine, neck or
   head joints, so the root and the thorax are placed at their rest offsets from the hips and
   the shoulders (frames from the left-right line and the hips-to-shoulders direction), the
   spine and neck run straight (root to thorax, thorax to the ears' midpoint).
3. Joints no keypoint determines (toes, finger and thumb ends, the head's end; COCO's feet and
   hands) are placed where their joint's rotation is at rest relative to its parent: the
   rotations such a layout cannot show are the rest pose's, not guesses.
4. The positions fit (:func:`forecast.poses.positions_to_lie`, the ``Motion`` of positions)
   gives the free parameters. Twist about a bone is never determined by positions (it stays at
   rest), nor is any rotation whose child keypoint the layout lacks (3 above).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from forecast import fileio, kinematics, lie, poses
from forecast import skeleton as skeletons
from forecast.errors import DataError, UserError
from forecast.motion import Motion


@dataclass(frozen=True)
class Layout:
    """``names``: the keypoints in file order. ``joints``: cmu joint -> keypoint it takes.
    ``unused``: keypoints the fit does not use, and why."""

    name: str
    description: str
    names: tuple[str, ...]
    joints: dict[str, str]
    unused: dict[str, str] = field(default_factory=dict)
    derived: tuple[str, ...] = ()  # cmu joints placed by the layout's rule (module docstring)

    @property
    def count(self) -> int:
        return len(self.names)


_LIMBS = {
    "coco17": {
        "lfemur": "left_hip", "ltibia": "left_knee", "lfoot": "left_ankle",
        "lhumerus": "left_shoulder", "lradius": "left_elbow", "lwrist": "left_wrist",
    },
    "smpl24": {
        "lfemur": "L_Hip", "ltibia": "L_Knee", "lfoot": "L_Ankle", "ltoes": "L_Foot",
        "lhumerus": "L_Shoulder", "lradius": "L_Elbow", "lwrist": "L_Wrist", "lfingers": "L_Hand",
    },
    "kinect25": {
        "lfemur": "HipLeft", "ltibia": "KneeLeft", "lfoot": "AnkleLeft", "ltoes": "FootLeft",
        "lhumerus": "ShoulderLeft", "lradius": "ElbowLeft", "lwrist": "WristLeft",
        "lfingers": "HandLeft", "lfingers_end": "HandTipLeft", "lthumb_end": "ThumbLeft",
    },
}  # fmt: skip


def _both_sides(left: dict[str, str]) -> dict[str, str]:
    out = dict(left)
    for joint, key in left.items():
        other = key.replace("left", "right").replace("Left", "Right").replace("L_", "R_")
        out["r" + joint[1:]] = other
    return out


LAYOUTS: dict[str, Layout] = {
    "coco17": Layout(
        "coco17", "COCO's 17 keypoints (e.g. lifted to 3-D): face, shoulders to wrists, hips to "
        "ankles; no pelvis, spine or feet",
        ("nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder",
         "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hip",
         "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle"),
        _both_sides(_LIMBS["coco17"]),
        {"nose": "the head's turn is a twist the fit cannot show",
         "left_eye": "as the nose", "right_eye": "as the nose"},
        ("root", "lowerback", "upperback", "thorax", "lowerneck", "upperneck", "head",
         "head_end"),
    ),
    "smpl24": Layout(
        "smpl24", "the 24 joints of the SMPL body model",
        ("Pelvis", "L_Hip", "R_Hip", "Spine1", "L_Knee", "R_Knee", "Spine2", "L_Ankle",
         "R_Ankle", "Spine3", "L_Foot", "R_Foot", "Neck", "L_Collar", "R_Collar", "Head",
         "L_Shoulder", "R_Shoulder", "L_Elbow", "R_Elbow", "L_Wrist", "R_Wrist", "L_Hand",
         "R_Hand"),
        {"root": "Pelvis", "upperback": "Spine1", "thorax": "Spine2", "upperneck": "Neck",
         "head": "Head", **_both_sides(_LIMBS["smpl24"])},
        {"Spine3": "cmu has two spine bones (Spine1, Spine2 give them)",
         "L_Collar": "cmu's clavicles are fixed (0 DoF): the shoulders give the thorax",
         "R_Collar": "as L_Collar"},
        ("lowerback", "lowerneck"),
    ),
    "kinect25": Layout(
        "kinect25", "the 25 joints of the Kinect v2 body tracker (SDK JointType order)",
        ("SpineBase", "SpineMid", "Neck", "Head", "ShoulderLeft", "ElbowLeft", "WristLeft",
         "HandLeft", "ShoulderRight", "ElbowRight", "WristRight", "HandRight", "HipLeft",
         "KneeLeft", "AnkleLeft", "FootLeft", "HipRight", "KneeRight", "AnkleRight",
         "FootRight", "SpineShoulder", "HandTipLeft", "ThumbLeft", "HandTipRight",
         "ThumbRight"),
        {"root": "SpineBase", "upperback": "SpineMid", "thorax": "SpineShoulder",
         "upperneck": "Neck", "head": "Head", **_both_sides(_LIMBS["kinect25"])},
        {},
        ("lowerback", "lowerneck"),
    ),
}  # fmt: skip


def layout(name: str) -> Layout:
    """A layout by name; an unknown name is a :class:`UserError` listing the known ones."""
    if name not in LAYOUTS:
        raise UserError(f"keypoint layout {name!r}: unknown; choose one of {', '.join(LAYOUTS)}")
    return LAYOUTS[name]


def _rest() -> np.ndarray:
    sk = skeletons.get("cmu")
    return kinematics.expmap_to_positions(np.zeros(3 + 3 * sk.num_joints), sk)


def _frames(lateral: np.ndarray, up: np.ndarray) -> np.ndarray:
    """``(..., 3, 3)`` rotations with columns: ``lateral``, ``up`` made orthogonal to it, and
    their cross product."""
    x = lateral / np.linalg.norm(lateral, axis=-1, keepdims=True)
    y = up - (up * x).sum(-1, keepdims=True) * x
    y = y / np.linalg.norm(y, axis=-1, keepdims=True)
    return np.stack([x, y, np.cross(x, y)], axis=-1)


def _placed(points: dict[str, np.ndarray], left: str, right: str, up: np.ndarray,
            rest: np.ndarray, sk, at: str) -> np.ndarray:  # fmt: skip
    """The position of joint ``at`` rigid with the pair ``left``/``right`` (the hips or the
    shoulders) at its rest offset from their midpoint, its frame turned as the pair's
    left-right line and ``up`` turn from the rest pose."""
    l, r = sk.joint_index(left), sk.joint_index(right)
    mid = (points[left] + points[right]) / 2
    rest_up = np.array([0.0, 1.0, 0.0])
    R = _frames(points[left] - points[right], up) @ _frames(rest[l] - rest[r], rest_up).T
    offset = rest[sk.joint_index(at)] - (rest[l] + rest[r]) / 2
    return mid + np.einsum("tij,j->ti", R, offset)


def _coco_trunk(points: dict[str, np.ndarray], kp: dict[str, np.ndarray], rest, sk) -> None:
    """COCO's rule for the joints it lacks (module docstring, step 2)."""
    hips = (points["lfemur"] + points["rfemur"]) / 2
    shoulders = (points["lhumerus"] + points["rhumerus"]) / 2
    trunk = shoulders - hips
    points["root"] = _placed(points, "lfemur", "rfemur", trunk, rest, sk, "root")
    points["thorax"] = _placed(points, "lhumerus", "rhumerus", trunk, rest, sk, "thorax")
    points["lowerback"] = points["root"]
    a, b = sk.lengths[sk.joint_index("upperback")], sk.lengths[sk.joint_index("thorax")]
    points["upperback"] = points["root"] + (points["thorax"] - points["root"]) * (a / (a + b))
    points["lowerneck"] = points["thorax"]
    ears = (kp["left_ear"] + kp["right_ear"]) / 2
    d = ears - points["thorax"]
    d = d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-300)
    reach = 0.0
    for joint in ("upperneck", "head", "head_end"):
        reach += sk.lengths[sk.joint_index(joint)]
        points[joint] = points["thorax"] + reach * d


def determined(name: str) -> tuple[str, ...]:
    """The cmu joints whose rotation (but for the twist about its bone) a layout determines:
    every moving joint whose fitted child positions all come from keypoints or the layout's
    rule. The rest hold their rest rotation (module docstring, step 3)."""
    lay = layout(name)
    sk = skeletons.get("cmu")
    known = set(lay.joints) | set(lay.derived)
    for j, joint in enumerate(sk.joint_names):  # parents first: at a known parent is known
        if j > 0 and sk.lengths[j] <= 1e-9 * sk.size and sk.joint_names[sk.parents[j]] in known:
            known.add(joint)
    out = []
    for j, joint in enumerate(sk.joint_names):
        if sk.dof[j] == 0 or joint not in known:
            continue
        kids = _fit_children(sk, j)
        if kids and all(sk.joint_names[k] in known for k in kids):
            out.append(joint)
    return tuple(out)


def _fit_children(sk, j: int) -> list[int]:
    """The joints whose positions set joint ``j``'s frame in the fit: children (through fixed
    joints) at a non-zero offset."""
    out, stack = [], list(sk.children[j])
    while stack:
        k = stack.pop()
        if sk.lengths[k] > 1e-9 * sk.size:
            out.append(k)
        if sk.dof[k] == 0:
            stack.extend(sk.children[k])
    return out


def check(keypoints: np.ndarray, name: str, where: str = "keypoints") -> np.ndarray:
    """``keypoints`` as ``(T, K, 3)`` float64 for layout ``name``; a wrong shape or a NaN is a
    :class:`UserError` naming ``where``, the frame and the keypoint."""
    lay = layout(name)
    x = np.asarray(keypoints)
    if x.dtype.kind not in "fiu":
        raise UserError(f"{where}: keypoints must be numbers, got {x.dtype}")
    x = x.astype(np.float64)
    if x.ndim == 2 and x.shape[1] == 3 * lay.count:
        x = x.reshape(len(x), lay.count, 3)
    if x.ndim != 3 or x.shape[1:] != (lay.count, 3) or len(x) == 0:
        raise UserError(
            f"{where}: keypoints of shape {x.shape}, expected (T, {lay.count}, 3) for layout "
            f"{lay.name!r} ({lay.count} keypoints)"
        )
    bad = ~np.all(np.isfinite(x), axis=-1)
    if bad.any():
        t, k = np.argwhere(bad)[0]
        raise UserError(
            f"{where}: keypoint {lay.names[k]!r} is NaN or inf in frame {t} (fill or drop "
            "missing detections before fitting)"
        )
    return x


def to_positions(keypoints: np.ndarray, name: str, *, up: str = "y",
                 where: str = "keypoints") -> tuple[np.ndarray, float]:  # fmt: skip
    """cmu joint positions ``(T, 38, 3)`` from keypoints of layout ``name`` (steps 1-3 of the
    module docstring), and the scale applied to the keypoints."""
    lay = layout(name)
    x = check(keypoints, name, where)
    if up not in ("y", "z"):
        raise UserError(f"up {up!r}: the keypoints' vertical must be y or z")
    if up == "z":  # z-up to y-up, right-handed: (x, y, z) -> (x, z, -y)
        x = np.stack([x[..., 0], x[..., 2], -x[..., 1]], axis=-1)
    sk = skeletons.get("cmu")
    rest = _rest()
    kp = {n: x[:, i] for i, n in enumerate(lay.names)}
    ratios = []
    for side in "lr":
        hip, knee, ankle = (kp[lay.joints[side + j]] for j in ("femur", "tibia", "foot"))
        leg = np.linalg.norm(knee - hip, axis=-1) + np.linalg.norm(ankle - knee, axis=-1)
        target = sum(sk.lengths[sk.joint_index(side + j)] for j in ("tibia", "foot"))
        ratios.append(target / np.maximum(leg, 1e-300))
    scale = float(np.median(np.concatenate(ratios)))
    if not (np.isfinite(scale) and scale < 1e12):
        raise UserError(f"{where}: the keypoints' legs have no length; cannot scale them")
    kp = {n: v * scale for n, v in kp.items()}
    points = {joint: kp[key] for joint, key in lay.joints.items()}
    if name == "coco17":
        _coco_trunk(points, kp, rest, sk)
    else:
        points["lowerback"] = points["root"]
        points["lowerneck"] = points["thorax"]
    T = len(x)
    P = np.zeros((T, sk.num_joints, 3))
    known = np.zeros(sk.num_joints, dtype=bool)
    for j, joint in enumerate(sk.joint_names):
        if joint in points:
            P[:, j], known[j] = points[joint], True
        elif sk.lengths[j] <= 1e-9 * sk.size:
            P[:, j], known[j] = P[:, sk.parents[j]], True  # at its parent, like the skeleton
    return _rest_fill(P, known, sk), scale


def _rest_fill(P: np.ndarray, known: np.ndarray, sk) -> np.ndarray:
    """Unknown joints placed where their parent's rotation is at rest (step 3): fit the known
    ones with the unknown at a provisional place, set the rotations they alone would set to
    rest, and take the unknown joints' forward-kinematics positions."""
    if known.all():
        return P
    P = P.copy()
    for j in np.flatnonzero(~known):  # provisional: the parent's place plus the rest offset
        P[:, j] = P[:, sk.parents[j]] + sk.bone_t[j]
    full = poses.positions_to_lie(P, sk)
    R = lie.so3_exp(full[..., :3])
    rest = np.asarray(sk.rest_rotation)
    for j in range(1, sk.num_joints):
        kids = _fit_children(sk, j)
        if kids and not any(known[k] for k in kids):
            R[:, j] = rest[j]
    G = np.empty_like(R)
    X = np.empty_like(P)
    G[:, 0], X[:, 0] = R[:, 0], P[:, 0]
    for j in range(1, sk.num_joints):
        p = sk.parents[j]
        G[:, j] = G[:, p] @ R[:, j]
        X[:, j] = X[:, p] + G[:, p] @ sk.bone_t[j]
    P[:, ~known] = X[:, ~known]
    return P


def to_motion(keypoints: np.ndarray, name: str, fps: float, *, up: str = "y",
              source: str = "") -> Motion:  # fmt: skip
    """A :class:`Motion` on the ``cmu`` skeleton from keypoints ``(T, K, 3)`` of layout
    ``name`` at ``fps``; its ``meta["keypoints"]`` records the layout, the scale and the joints
    the layout leaves at rest."""
    if not (fps > 0 and np.isfinite(fps)):
        raise UserError(f"{source or 'keypoints'}: fps must be a positive number, got {fps}")
    P, scale = to_positions(keypoints, name, up=up, where=source or "keypoints")
    sk = skeletons.get("cmu")
    moving = [sk.joint_names[j] for j in range(sk.num_joints) if sk.dof[j] > 0]
    fixed = [j for j in moving if j not in determined(name)]
    note = {
        "layout": name,
        "scale": scale,
        "up": up,
        "at_rest": fixed,
        "summary": f"fitted from {name} keypoints (x {scale:.4g}); at rest: "
        + (", ".join(fixed) if fixed else "none"),
    }
    return Motion(sk, float(fps), positions=P, source=source, name=source or name,
                  meta={"keypoints": note})  # fmt: skip


def from_cmu_positions(positions: np.ndarray, name: str) -> np.ndarray:
    """Keypoints ``(T, K, 3)`` of layout ``name`` computed from cmu joint positions
    ``(T, 38, 3)`` by the same correspondence (the inverse of :func:`to_positions` on what a
    layout determines); keypoints the fit does not use are placed plausibly (``docs``)."""
    lay = layout(name)
    sk = skeletons.get("cmu")
    P = np.asarray(positions, dtype=np.float64)
    at = {joint: P[:, sk.joint_index(joint)] for joint in sk.joint_names}
    out = {key: at[joint] for joint, key in lay.joints.items()}
    lateral = at["lhumerus"] - at["rhumerus"]
    lateral = lateral / np.linalg.norm(lateral, axis=-1, keepdims=True)
    if name == "coco17":
        d = at["head"] - at["thorax"]
        d = d / np.linalg.norm(d, axis=-1, keepdims=True)
        ears = at["thorax"] + d * sum(sk.lengths[sk.joint_index(j)] for j in ("upperneck", "head"))
        half = 0.3 * sk.lengths[sk.joint_index("head")]
        out["left_ear"], out["right_ear"] = ears + half * lateral, ears - half * lateral
        forward = np.cross(lateral, d)
        out["nose"] = ears + 2 * half * forward
        out["left_eye"] = out["nose"] + 0.5 * half * (lateral + d)
        out["right_eye"] = out["nose"] + 0.5 * half * (d - lateral)
    elif name == "smpl24":
        out["Spine3"] = (at["thorax"] + at["upperneck"]) / 2
        out["L_Collar"] = (at["thorax"] + at["lhumerus"]) / 2
        out["R_Collar"] = (at["thorax"] + at["rhumerus"]) / 2
    return np.stack([out[key] for key in lay.names], axis=1)


def read_file(path: str | Path) -> np.ndarray:
    """The keypoint array of a ``.npy`` file, an ``.npz`` file's ``keypoints`` array (or its
    only array), or a text file of one frame a line (``K * 3`` numbers, comma- or
    space-separated)."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: no such keypoint file")
    suffix = path.suffix.lower()
    try:
        if suffix == ".npz":
            data = fileio.read_npz(path, "keypoint file")
            if "keypoints" in data:
                return data["keypoints"]
            if len(data) == 1:
                return next(iter(data.values()))
            raise DataError(f"{path}: no 'keypoints' array (arrays: {', '.join(data)})")
        if suffix == ".npy":
            return np.load(path, allow_pickle=False)
        text = path.read_text().replace(",", " ")
        return np.array([[float(v) for v in line.split()] for line in text.splitlines()
                         if line.strip() and not line.lstrip().startswith("#")])  # fmt: skip
    except DataError:
        raise
    except (OSError, ValueError, EOFError) as exc:
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise DataError(f"{path}: not a readable keypoint file ({reason})") from None


def load(path: str | Path, name: str, fps: float, *, up: str = "y") -> Motion:
    """:func:`to_motion` of the keypoints in a file (:func:`read_file`)."""
    return to_motion(read_file(path), name, fps, up=up, source=str(path))
