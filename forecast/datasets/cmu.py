"""The CMU-Mocap exp-map benchmark of Li et al. 2018 (CVPR, convolutional seq2seq), as used by
LTD (Mao et al. 2019) and DMGNN.

Files: ``<root>/{train,test}/<action>/<action>_<i>.txt``, one frame per line, 117 comma-separated
numbers: root position (3), then 38 joints x 3 exp-map numbers in the layout of
:mod:`forecast.kinematics`, on the built-in ``cmu`` skeleton. ``<root>`` may also be a folder
above it holding ``cmu_mocap_expmap``, ``cmu_mocap`` or ``cmu``.

Units. The skeleton's offsets are the CMU ASF lengths x 70 (the literature's scale), but the
files' root positions are in ASF units (hip height ~17). The loader multiplies the three root
position columns by 70 so that root translation and bones share one unit (``mm`` of the
skeleton; 1 of them is 0.056444 m / 70 = 0.806 real mm).

Frame rate: 60 fps. The literature's loaders (Li et al.'s ``data_utils_cmu.load_data``, LTD's
``load_data_cmu``) keep every 2nd line (``range(0, n, 2)``) and state no rate. The lines are at
the CMU capture rate of 120 Hz: in the walking files the root advances 0.13-0.20 ASF units per
line (1.0 cm; 1.2 m/s at 120 Hz) with a gait cycle of ~115 lines (0.96 s), and in the running
files 0.4-0.5 units per line (3 m/s) with a ~82-line cycle (0.68 s); at any lower rate walking
would be half as fast and running slower than walking pace. Every 2nd line of 120 Hz is 60 fps,
which is what the motions carry (rollouts, spectra and simulation need true time). The published
tables print frame ``f`` of a forecast as ``40 (f + 1)`` ms, as if the data were 25 fps like
H3.6M; the protocol's ``report_frames`` (1, 3, 7, 9, 13, 24) with ``report_ms`` keep those
columns comparable, but they are 33-417 ms of real time.

Standard split: the benchmark's 8 actions with 5 training files each (``<action>_1 .. _5``) and
one test file (``<action>_1``); files beyond these that are present are loaded too. Absent files
are skipped and listed in ``missing`` (test files also warn).

Test protocols:

``ltd8`` (default) — LTD's ``load_data_cmu(is_test=True)`` (and Li et al.'s ``get_test_batch``):
    per test file a fresh ``np.random.RandomState(1234567890)``, 8 draws
    ``idx = rng.randint(0, T - 75)`` (``T``: the 60 fps length); window ``idx .. idx + 74``, i.e.
    ``k = idx + 50`` observing ``k - 50 .. k - 1`` and predicting ``k .. k + 24``.
``all`` — every valid start, stride 1 by default.
"""

from __future__ import annotations

import re
from dataclasses import replace
from functools import cache
from pathlib import Path

import numpy as np

from forecast import skeleton as skeletons
from forecast.datasets.base import Benchmark, Protocol, WindowSet, make_window, read_numeric
from forecast.errors import DataError
from forecast.motion import Motion
from forecast.skeleton import Skeleton

ACTIONS = (
    "basketball", "basketball_signal", "directing_traffic", "jumping", "running", "soccer",
    "walking", "washwindow",
)  # fmt: skip
TRAIN_FILES = 5
TEST_FILES = 1
SEED = 1234567890
ROOT_SCALE = 70.0  # ASF units -> the skeleton's units (skeleton.py: offsets are ASF x 70)
RAW_FPS = 120.0
DOWNSAMPLE = 2
_WINDOW, _OBSERVED = 75, 50  # the draw range and the observed part of LTD's test windows
_REPORT_FRAMES = (1, 3, 7, 9, 13, 24)
_REPORT_MS = (80, 160, 320, 400, 560, 1000)


def ltd_draws(num_frames: int, source: str = "") -> list[int]:
    """LTD's 8 seeded window starts ``idx`` (first observed frame) for one file."""
    if num_frames - _WINDOW <= 0:
        raise DataError(
            f"{source}: {num_frames} frames at 60 fps; the ltd8 windows need more than {_WINDOW}"
        )
    rng = np.random.RandomState(SEED)
    return [int(rng.randint(0, num_frames - _WINDOW)) for _ in range(8)]


@cache
def cmu_skeleton() -> Skeleton:
    """The built-in ``cmu`` skeleton at this benchmark's true 60 fps (one shared instance, so
    the per-skeleton caches of :mod:`forecast.kinematics` are hit)."""
    return replace(skeletons.get("cmu"), fps=RAW_FPS / DOWNSAMPLE)


def load_file(path: str | Path, *, downsample: int = DOWNSAMPLE) -> Motion:
    """One benchmark file, every ``downsample``-th line, root position scaled by 70."""
    path = Path(path)
    sk = cmu_skeleton()
    data = read_numeric(path, 3 + 3 * sk.num_joints, delimiter=",")[::downsample].copy()
    data[:, :3] *= ROOT_SCALE
    action, _, index = path.stem.rpartition("_")
    return Motion(
        sk, RAW_FPS / downsample, expmap=data, source=str(path),
        name=f"{action}/{index}" if action else path.stem,
        meta={"action": action or path.stem, "subaction": index, "dataset": "cmu"},
    )  # fmt: skip


class CMU(Benchmark):
    name = "cmu"
    description = "CMU-Mocap exp-map benchmark (Li et al. 2018), 60 fps, 38-joint skeleton"
    fps = RAW_FPS / DOWNSAMPLE
    splits = {
        "train": "train/<action>/<action>_1..5.txt, 8 actions",
        "test": "test/<action>/<action>_1.txt, 8 actions",
    }
    protocols = {
        "ltd8": Protocol(
            "ltd8", "8 seeded windows per test file (LTD / Li et al.), 50 -> 25",
            25, _REPORT_FRAMES, _REPORT_MS,
        ),
        "all": Protocol("all", "every valid start (stride 1)", 25, _REPORT_FRAMES, _REPORT_MS),
    }  # fmt: skip
    default_protocol = "ltd8"
    validation_by = "action"  # the test split is one unseen file per action
    sample_by = "sequence"  # as Li et al.'s loader; a few long files hold most training frames
    get_data = (
        "Get the benchmark's train/ and test/ folders from the repositories of LTD "
        "(wei-mao-2019/LearnTrajDep) or DMGNN (limaosen0/DMGNN, data/cmu)."
    )
    all_actions = ACTIONS
    folder_names = ("cmu_mocap_expmap", "cmu_mocap", "cmu")

    @property
    def skeleton(self) -> Skeleton:
        return cmu_skeleton()

    def is_root(self, folder: Path) -> bool:
        return (folder / "train").is_dir() or (folder / "test").is_dir()

    def split_paths(self, root: Path, split: str) -> list[Path]:
        """Per action the standard files, then the present ones numbered beyond them."""
        count = TRAIN_FILES if split == "train" else TEST_FILES
        paths = []
        for action in self.actions:
            folder = root / split / action
            paths.extend(folder / f"{action}_{i}.txt" for i in range(1, count + 1))
            if folder.is_dir():
                pat = re.compile(rf"{re.escape(action)}_(\d+)\.txt")
                numbered = [(int(m.group(1)), p) for p in folder.iterdir()
                            if (m := pat.fullmatch(p.name))]  # fmt: skip
                paths.extend(p for i, p in sorted(numbered) if i > count)
        return paths

    def load_sequence(self, path: Path) -> Motion:
        return load_file(path)

    def _protocol_windows(self, ws: WindowSet, motions: list[Motion]) -> None:
        for m in motions:
            for idx in ltd_draws(m.num_frames, m.source):
                make_window(ws, m.meta["action"], m, idx + _OBSERVED)
