"""Human3.6M in the exp-map text layout of Martinez et al. 2017 (and SRNN before them).

Files: ``<root>/S<k>/<action>_<subaction>.txt``, one frame per line, 99 comma-separated numbers
at 50 fps: the root's translation since the previous frame (mm, in the previous frame's root
orientation), the root's rotation since the previous frame (exp-map), then the other 31 joints'
local exp-maps. :func:`integrate_root` turns the first six into the world root pose as Martinez
et al.'s ``revert_coordinate_space`` does (``T_t = T_{t-1} + R_{t-1}^T d_t``, ``R_t = exp(r_t)
R_{t-1}``, from ``T = 0``, ``R = I``), at the file's 50 fps; then, as in every paper since SRNN,
frames 0, 2, 4, ... are kept, giving 25 fps. The motions therefore carry the world root (the
layout of :mod:`forecast.kinematics`, on the built-in ``h36m`` skeleton); the Euler-angle
protocol zeroes those six channels, so its errors do not depend on it.

``<root>`` may be the folder holding ``S1 .. S11`` or one above it (``h3.6m/dataset``, as in
Martinez's download). Standard split: train S1 S6 S7 S8 S9 S11, test S5, 15 actions x 2
subactions.

Test protocols (all on S5):

``srnn8`` (default) — exactly Martinez's ``find_indices_srnn`` / ``get_batch_srnn``: per action
    a fresh ``np.random.RandomState(1234567890)``; 8 draws ``rng.randint(16, T_s - 150)``
    alternating subaction 1, 2, 1, 2, ... (``T_s``: that subaction's 25 fps length); with
    ``k = draw + 50`` a window observes ``k - 50 .. k - 1`` and predicts ``k .. k + 99``. The
    draws consume both subactions' lengths, so an action lacking either file has no windows.
``w256`` — the 256-window protocol of Mao et al. 2020 (``find_indices_256``): the same seed and
    draws continued for 128 rounds of (subaction 1, subaction 2); listed in draw order, so the
    first 8 windows are ``srnn8``'s.
``all`` — every valid start: ``k = observed, observed + stride, ...`` (stride 1 by default)
    while ``k + predicted <= T_s``, on both subactions.

Human3.6M may not be redistributed: get it from the dataset's site (vision.imar.ro/human3.6m) or
the exp-map archive linked from Martinez's repository (una-dinosauria/human-motion-prediction).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from forecast import skeleton as skeletons
from forecast.datasets.base import Benchmark, Protocol, WindowSet, make_window, read_numeric
from forecast.errors import DataError
from forecast.motion import Motion
from forecast.skeleton import Skeleton

ACTIONS = (
    "walking", "eating", "smoking", "discussion", "directions", "greeting", "phoning", "posing",
    "purchases", "sitting", "sittingdown", "takingphoto", "waiting", "walkingdog",
    "walkingtogether",
)  # fmt: skip
TRAIN_SUBJECTS = (1, 6, 7, 8, 9, 11)
TEST_SUBJECTS = (5,)
SEED = 1234567890
# SRNN's window geometry: 50 frames of context before k, 100 after, draws from 16 on.
_PREFIX, _SUFFIX, _LOW = 50, 100, 16
_REPORT_FRAMES = (1, 3, 7, 9, 13, 15, 17, 24)
_REPORT_MS = (80, 160, 320, 400, 560, 640, 720, 1000)


def srnn_draws(t1: int, t2: int, rounds: int, source: str = "") -> list[tuple[int, int]]:
    """``(subaction, draw)`` pairs of SRNN's seeded sampler: ``rounds`` rounds of
    ``randint(16, T1 - 150)`` then ``randint(16, T2 - 150)`` from one fresh RandomState."""
    for sub, t in ((1, t1), (2, t2)):
        if t - _PREFIX - _SUFFIX <= _LOW:
            raise DataError(
                f"{source}subaction {sub} has {t} frames at 25 fps; the SRNN windows need "
                f"more than {_LOW + _PREFIX + _SUFFIX}"
            )
    rng = np.random.RandomState(SEED)
    out = []
    for _ in range(rounds):
        out.append((1, int(rng.randint(_LOW, t1 - _PREFIX - _SUFFIX))))
        out.append((2, int(rng.randint(_LOW, t2 - _PREFIX - _SUFFIX))))
    return out


def integrate_root(frames: np.ndarray) -> np.ndarray:
    """Frames of the file layout with the root's per-frame deltas (columns 0-5) replaced by the
    world root position and rotation they integrate to (``revert_coordinate_space``).

    ``R`` is the row-vector rotation of the layout's forward kinematics (a local row vector ``v``
    lands at ``v R``), so ``R_{t-1}^T d_t`` is the step ``d_t`` carried into the world."""
    step = Rotation.from_rotvec(frames[:, 3:6]).as_matrix()
    R = np.empty_like(step)
    previous = np.eye(3)
    for t in range(len(frames)):  # a running product: each frame needs the one before
        R[t] = previous = step[t] @ previous
    before = np.concatenate([np.eye(3)[None], R[:-1]])
    out = np.array(frames, dtype=np.float64)
    out[:, :3] = np.cumsum(np.einsum("tji,tj->ti", before, frames[:, :3]), axis=0)
    out[:, 3:6] = Rotation.from_matrix(R).as_rotvec()
    return out


def load_file(path: str | Path, *, downsample: int = 2) -> Motion:
    """One Martinez-layout file as a 25 fps motion with its world root (integrated at the file's
    50 fps, then every ``downsample``-th frame kept)."""
    path = Path(path)
    sk = skeletons.get("h36m")
    data = integrate_root(read_numeric(path, 3 + 3 * sk.num_joints, delimiter=","))
    action, _, sub = path.stem.rpartition("_")
    return Motion(
        sk, 50.0 / downsample, expmap=data[::downsample], source=str(path),
        name=f"{action}/{sub}" if action else path.stem,
        meta={"action": action or path.stem, "subaction": sub, "subject": path.parent.name,
              "dataset": "h36m"},
    )  # fmt: skip


class H36M(Benchmark):
    name = "h36m"
    description = "Human3.6M exp-maps (Martinez et al. 2017 layout), 25 fps, 32-joint skeleton"
    fps = 25.0
    splits = {
        "train": "subjects S1 S6 S7 S8 S9 S11, 15 actions x 2 subactions",
        "test": "subject S5, 15 actions x 2 subactions",
    }
    protocols = {
        "srnn8": Protocol(
            "srnn8", "8 seeded windows per action on S5 (Martinez/SRNN), 50 -> 100",
            100, _REPORT_FRAMES, _REPORT_MS,
        ),
        "w256": Protocol(
            "w256", "256 seeded windows per action on S5 (Mao et al. 2020), 50 -> 100",
            100, _REPORT_FRAMES, _REPORT_MS,
        ),
        "all": Protocol(
            "all", "every valid start on S5 (stride 1)", 100, _REPORT_FRAMES, _REPORT_MS
        ),
    }  # fmt: skip
    default_protocol = "srnn8"
    get_data = (
        "Human3.6M cannot be redistributed: download the exp-map files (S1..S11/<action>_<1|2>"
        ".txt) via una-dinosauria/human-motion-prediction or vision.imar.ro/human3.6m."
    )
    all_actions = ACTIONS
    folder_names = ("h3.6m/dataset", "dataset", "h3.6m", "h36m")

    @property
    def skeleton(self) -> Skeleton:
        return skeletons.get("h36m")

    def is_root(self, folder: Path) -> bool:
        return any((folder / f"S{k}").is_dir() for k in TRAIN_SUBJECTS + TEST_SUBJECTS)

    def split_paths(self, root: Path, split: str) -> list[Path]:
        """Every ``S<k>/<action>_<1|2>.txt`` of the split."""
        subjects = TRAIN_SUBJECTS if split == "train" else TEST_SUBJECTS
        return [
            root / f"S{k}" / f"{a}_{s}.txt" for k in subjects for a in self.actions for s in (1, 2)
        ]

    def load_sequence(self, path: Path) -> Motion:
        return load_file(path)

    def _protocol_windows(self, ws: WindowSet, motions: list[Motion]) -> None:
        rounds = {"srnn8": 4, "w256": 128}[ws.protocol]
        table: dict[str, dict[str, Motion]] = {}
        for m in motions:
            table.setdefault(m.meta["action"], {})[m.meta["subaction"]] = m
        for action in self.actions:
            subs = table.get(action, {})
            if "1" not in subs or "2" not in subs:
                ws.missing.append(
                    f"{action}: no {ws.protocol} windows (the seeded draws need both S5 "
                    f"subactions; missing {', '.join(s for s in '12' if s not in subs)})"
                )
                continue
            first, second = subs["1"], subs["2"]
            draws = srnn_draws(first.num_frames, second.num_frames, rounds, f"h36m S5 {action}: ")
            for sub, draw in draws:
                motion = first if sub == 1 else second
                make_window(ws, action, motion, draw + _PREFIX, f"{action}/{sub}")
