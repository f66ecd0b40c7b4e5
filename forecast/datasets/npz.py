"""hmrsim's generic motion file: one ``.npz`` holding one or several sequences.

=====================  =====================================================================
``format_version``     1 (optional)
``fps``                frames per second (required)
``positions``          ``(T, J, 3)`` joint tracks, or
``expmap``             ``(T, 3 + 3 J)`` exp-map frames (layout of :mod:`forecast.kinematics`)
``skeleton``           a built-in skeleton name (``h36m``, ``cmu``, ``fish``, ``mouse``) or the
                       JSON of ``Skeleton.to_dict()``; required for ``expmap``
``parents``            ``(J,)`` parent indices (``-1`` first), for ``positions`` without a
                       ``skeleton``: one is built with median bone lengths
``joint_names``        ``(J,)`` names for ``parents`` (optional)
``units``              unit of lengths, for ``parents`` (optional)
``name``, ``action``   the sequence's name and action (optional)
=====================  =====================================================================

Several sequences: ``num_sequences`` = N and, for ``i < N``, ``positions_<i>`` or ``expmap_<i>``
(and optionally ``skeleton_<i>``, ``fps_<i>`` overriding the shared ones), with ``names``,
``actions`` and ``splits`` arrays of N strings (optional). Strings are stored as numpy unicode
arrays so the file loads with ``allow_pickle=False``.

A skeleton built from ``parents``: a single chain (``parents = -1, 0, 1, ...``) becomes
:func:`forecast.skeleton.chain` with 2-DoF bones and the per-bone median lengths; a tree keeps
3 DoF at every joint with children (0 at leaves, whose rotation positions cannot show) and takes
its rest directions from the first frame, bone vectors rescaled to the median lengths (2-DoF
bones only make sense on chains, where the rest pose is straight).
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from forecast import fileio
from forecast import skeleton as skeletons
from forecast.errors import DataError, UserError
from forecast.fileio import write_atomic
from forecast.motion import Motion
from forecast.rollout import resolve_skeleton
from forecast.skeleton import Skeleton

FORMAT_VERSION = 1


def skeleton_from_parents(
    name: str,
    positions: np.ndarray,
    parents,
    joint_names=None,
    *,
    units: str = "",
    fps: float = 25.0,
) -> Skeleton:
    """A skeleton for joint tracks ``(T, J, 3)`` with the given tree (see module docstring)."""
    positions = np.asarray(positions, dtype=np.float64)
    parents = tuple(int(p) for p in parents)
    J = positions.shape[1]
    if len(parents) != J:
        raise DataError(f"{name}: {len(parents)} parents for {J} joints")
    if parents[0] != -1 or any(not 0 <= p < j for j, p in enumerate(parents[1:], start=1)):
        raise DataError(f"{name}: parents must start with -1 and name earlier joints")
    lengths = skeletons.bone_lengths_from_positions(positions, parents)
    if np.any(lengths <= 0):
        raise DataError(f"{name}: a bone has zero median length (two joints on one point)")
    names = tuple(str(n) for n in joint_names) if joint_names is not None else None
    if parents == tuple(range(-1, J - 1)):
        return skeletons.chain(name, lengths, units=units, fps=fps, joint_names=names)
    offsets = np.zeros((J, 3))
    for j in range(1, J):
        v = positions[0, j] - positions[0, parents[j]]
        norm = np.linalg.norm(v)
        offsets[j] = v / norm * lengths[j - 1] if norm > 0 else (lengths[j - 1], 0.0, 0.0)
    has_kids = {p for p in parents[1:]}
    dof = tuple(6 if j == 0 else (3 if j in has_kids else 0) for j in range(J))
    return Skeleton(
        name, names or tuple(f"joint{j}" for j in range(J)), parents, offsets, dof,
        units=units, fps=fps,
    )  # fmt: skip


def _parents(data: dict, where: str) -> tuple[int, ...]:
    value = np.asarray(data["parents"])
    if value.ndim != 1 or value.dtype.kind not in "iu":
        raise DataError(f"{where}: 'parents' must be a list of whole numbers, got {value.dtype} "
                        f"of shape {value.shape}")  # fmt: skip
    return tuple(int(p) for p in value)


def _joint_names(data: dict, where: str) -> list[str] | None:
    return fileio.texts(data, "joint_names", where) if "joint_names" in data else None


def _skeleton_value(sk: Skeleton) -> str:
    if sk.is_builtin() and sk.fps == skeletons.get(sk.name).fps:
        return sk.name
    return json.dumps(sk.to_dict())


def load_npz(path: str | Path) -> list[Motion]:
    """Every sequence of an hmrsim ``.npz`` (module docstring); problems are a
    :class:`DataError` naming the file and the key."""
    path = Path(path)
    where = str(path)
    data = fileio.read_npz(path, "motion file")
    if "predicted" in data and "observed" in data:
        raise DataError(
            f"{path}: a rollout (a forecast written by hmrsim predict), not a motion file; give "
            f"a recording (hmrsim data convert writes one from BVH, ASF/AMC or keypoints)"
        )
    fileio.check_format_version(data, where, FORMAT_VERSION)
    if "fps" not in data:
        raise DataError(f"{path}: no 'fps'")
    if "num_sequences" in data:
        n = fileio.number(data, "num_sequences", where, integer=True)
        # Each sequence is an array of its own: more than the archive holds cannot be true.
        if not 1 <= n <= len(data):
            raise DataError(
                f"{path}: 'num_sequences' is {n}, but the file holds {len(data)} arrays"
            )
        keys = [(f"expmap_{i}", f"positions_{i}", f"skeleton_{i}", f"fps_{i}") for i in range(n)]
    else:
        n = 1
        keys = [("expmap", "positions", "skeleton", "fps")]
    lists = {k: fileio.texts(data, k, where) if k in data else None
             for k in ("names", "actions", "splits")}  # fmt: skip
    for what, arr in lists.items():
        if arr is not None and len(arr) != n:
            raise DataError(f"{path}: '{what}' has {len(arr)} entries for {n} sequences")
    names, actions, splits = lists["names"], lists["actions"], lists["splits"]
    out = []
    for i, (k_exp, k_pos, k_sk, k_fps) in enumerate(keys):
        fps = fileio.number(data, k_fps if k_fps in data else "fps", where)
        fallback = path.stem if n == 1 else f"{path.stem}_{i}"
        name = names[i] if names else fileio.text(data, "name", where, fallback)
        action = actions[i] if actions else fileio.text(data, "action", where, name)
        sk_text = fileio.text(data, k_sk, where, fileio.text(data, "skeleton", where, ""))
        if (k_exp in data) == (k_pos in data):
            raise DataError(f"{path}: sequence {i} needs exactly one of '{k_exp}' and '{k_pos}'")
        key = k_exp if k_exp in data else k_pos
        frames = fileio.frames(data[key], f"{path}: '{key}'", ndim=2 if key == k_exp else 3)
        try:
            if sk_text:
                sk = resolve_skeleton(sk_text)
            elif key == k_pos and "parents" in data:
                if frames.ndim != 3:
                    raise DataError(f"{path}: '{key}' must be (T, J, 3), is {frames.shape}")
                sk = skeleton_from_parents(
                    name, frames, _parents(data, where), _joint_names(data, where),
                    units=fileio.text(data, "units", where, ""), fps=fps,
                )  # fmt: skip
            else:
                raise DataError(f"{path}: sequence {i} has no 'skeleton' (or 'parents')")
        except DataError:
            raise
        except UserError as exc:
            raise DataError(f"{path}: {exc}") from None
        meta = {"action": action, "format": "npz"}
        if splits:
            meta["split"] = splits[i]
        kind = {"expmap": frames} if key == k_exp else {"positions": frames}
        try:
            out.append(Motion(sk, fps, **kind, source=str(path), name=name, meta=meta))
        except DataError as exc:
            raise DataError(f"{path}: '{key}': {exc}") from None
    return out


def save_npz(path: str | Path, motions: list[Motion]) -> Path:
    """Write motions as an hmrsim ``.npz``, atomically (a crash leaves no half file)."""
    if not motions:
        raise UserError("nothing to write: no sequences")
    arrays: dict[str, np.ndarray] = {
        "format_version": np.array(FORMAT_VERSION),
        "num_sequences": np.array(len(motions)),
        "fps": np.array(float(motions[0].fps)),
        "skeleton": np.array(_skeleton_value(motions[0].skeleton)),
        "names": np.array([m.name for m in motions]),
        "actions": np.array([str(m.meta.get("action", m.name)) for m in motions]),
        "splits": np.array([str(m.meta.get("split", "")) for m in motions]),
    }
    shared = arrays["skeleton"].item()
    for i, m in enumerate(motions):
        if m.expmap is not None:
            arrays[f"expmap_{i}"] = m.expmap
        else:
            arrays[f"positions_{i}"] = m.positions
        value = _skeleton_value(m.skeleton)
        if value != shared:
            arrays[f"skeleton_{i}"] = np.array(value)
        if m.fps != motions[0].fps:
            arrays[f"fps_{i}"] = np.array(float(m.fps))
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    return write_atomic(path, buffer.getvalue())
