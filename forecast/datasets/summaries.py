"""What ``hmrsim data info`` reports of a dataset or a motion file: per split and per sequence,
frames, rates, skeleton sizes and value ranges."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from forecast import datasets
from forecast.datasets.formats import FileDataset
from forecast.motion import Motion


def sequence_info(m: Motion) -> dict:
    """What ``data info`` reports of one sequence."""
    sk = m.skeleton
    bones = sk.lengths[1:][sk.lengths[1:] > 1e-9]
    info = {
        "name": m.name,
        "source": m.source,
        "action": m.meta.get("action", ""),
        "kind": m.kind,
        "frames": m.num_frames,
        "fps": m.fps,
        "seconds": m.num_frames / m.fps,
        "skeleton": sk.name,
        "joints": sk.num_joints,
        "free_dof": sk.num_free,
        "units": sk.units,
        "bone_length": {
            "min": float(bones.min()) if bones.size else 0.0,
            "median": float(np.median(bones)) if bones.size else 0.0,
            "max": float(bones.max()) if bones.size else 0.0,
        },
    }
    if m.expmap is not None:
        root = m.expmap[:, :3]
        rot = m.expmap[:, 3:]
        angle = np.linalg.norm(rot.reshape(len(rot), -1, 3), axis=-1)
        info["ranges"] = {
            "root_position": [
                [float(lo), float(hi)] for lo, hi in zip(root.min(0), root.max(0), strict=True)
            ],
            "rotation_vector": [float(rot.min()), float(rot.max())],
            "max_angle_rad": float(angle.max()),
        }
    else:
        p = m.positions.reshape(-1, 3)
        tracked = np.linalg.norm(m.positions[:, 1:] - m.positions[:, list(sk.parents[1:])], axis=-1)
        info["ranges"] = {
            "position": [[float(lo), float(hi)] for lo, hi in zip(p.min(0), p.max(0), strict=True)],
            "tracked_bone_length": [float(tracked.min()), float(tracked.max())],
        }
    return info


def split_info(
    ds: datasets.Dataset, data_dir: str | Path | None, split: str, per_sequence: bool
) -> dict:
    """What ``data info`` reports of one split of a dataset."""
    loaded = ds.load_split(data_dir, split)
    frames = [m.num_frames for m in loaded.motions]
    out = {
        "split": split,
        "standard": ds.splits.get(split, ""),
        "sequences": len(loaded.motions),
        "frames": {
            "total": int(sum(frames)),
            "min": int(min(frames)) if frames else 0,
            "median": float(np.median(frames)) if frames else 0.0,
            "max": int(max(frames)) if frames else 0,
        },
        "missing": loaded.missing,
    }
    if loaded.motions:
        sk = loaded.motions[0].skeleton
        out["skeleton"] = sk.summary()
    if per_sequence:
        out["per_sequence"] = [sequence_info(m) for m in loaded.motions]
    return out


def present_splits(ds: datasets.Dataset, data_dir: str | Path | None) -> list[str]:
    """The splits a dataset has in ``data_dir`` (a file dataset may hold only a training one)."""
    if isinstance(ds, FileDataset):
        base = Path(data_dir) if data_dir else None
        return ["train", "test"] if base is not None and (base / "test").is_dir() else ["train"]
    return ["train", "test"]
