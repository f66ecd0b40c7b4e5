"""File formats as datasets: a folder (or one file) of BVH, ASF/AMC or hmrsim ``.npz`` files.

Each file carries its own skeleton, so these datasets have none of their own. Splits: a folder
holding ``train/`` and ``test/`` sub-folders uses them; otherwise every file found is the
``train`` split and there is no ``test`` split (asking for one is an error rather than a silent
re-use of the training files). Protocol: ``all`` (every valid start; ``stride`` between starts).
"""

from __future__ import annotations

from abc import abstractmethod
from pathlib import Path

from forecast.datasets import asfamc, bvh, npz
from forecast.datasets.base import Dataset, Protocol, Split, progress_bar
from forecast.errors import DataError, UserError
from forecast.motion import Motion


class FileDataset(Dataset):
    suffix: str = ""
    default_protocol = "all"
    protocols = {"all": Protocol("all", "every valid start (stride 1)", 25)}
    splits = {
        "train": "DIR/train/* (or every file in DIR)",
        "test": "DIR/test/* (required for a test split)",
    }

    @abstractmethod
    def load_file(self, path: Path) -> list[Motion]:
        """Every sequence in one file."""

    def files(self, data_dir: str | Path | None, split: str) -> list[Path]:
        """The files of ``split`` (see the module docstring)."""
        if data_dir is None:
            raise self.missing_folder(None)
        base = Path(data_dir).expanduser()
        if base.is_file():
            if split == "test":
                raise UserError(f"{base}: a single file has no test split")
            return [base]
        if not base.is_dir():
            raise self.missing_folder(base)
        folder = base / split
        if not folder.is_dir():
            if split == "test":
                raise UserError(
                    f"{base}: no test/ folder, so no test split (put test files in {base}/test)"
                )
            folder = base
        found = sorted(folder.glob(f"*{self.suffix}"))
        if not found:
            raise DataError(f"{folder}: no {self.suffix} files")
        return found

    def load_split(
        self, data_dir: str | Path | None, split: str, *, progress: bool | None = None
    ) -> Split:
        self.check_split(split)
        out = Split([])
        for path in progress_bar(self.files(data_dir, split), f"{self.name} {split}", progress):
            for motion in self.load_file(path):
                motion.meta.setdefault("split", split)
                out.motions.append(motion)
        return out


class BVHDataset(FileDataset):
    name = "bvh"
    description = "BVH files (any channel and rotation order; skeleton from the HIERARCHY)"
    suffix = ".bvh"
    fps = 120.0
    get_data = "Point --data-dir at a .bvh file or a folder of them."

    def __init__(self, scale: float = 1.0, units: str = "") -> None:
        self.scale, self.units = float(scale), units

    def load_file(self, path: Path) -> list[Motion]:
        return [bvh.load_bvh(path, scale=self.scale, units=self.units)]


class ASFAMCDataset(FileDataset):
    name = "asfamc"
    description = "Acclaim ASF skeleton + AMC motion files (CMU database, 120 Hz)"
    suffix = ".amc"
    fps = asfamc.CMU_FPS
    get_data = "Point --data-dir at an .amc file or a folder of them beside their .asf files."

    def __init__(self, fps: float = asfamc.CMU_FPS, units: str = "mm") -> None:
        self.fps, self.units = float(fps), units

    def load_file(self, path: Path) -> list[Motion]:
        """One ``.amc`` on the ASF beside it, or, for an ``.asf``, every ``.amc`` beside it that
        is its subject's."""
        if path.suffix.lower() == ".asf":
            return [asfamc.load_asfamc(path, amc, fps=self.fps, units=self.units)
                    for amc in asfamc.amc_files(path)]  # fmt: skip
        return [asfamc.load_asfamc(asfamc.find_asf(path), path, fps=self.fps, units=self.units)]


class NPZDataset(FileDataset):
    name = "npz"
    description = "hmrsim .npz motion files (positions or exp-maps; see forecast.datasets.npz)"
    suffix = ".npz"
    get_data = "Point --data-dir at an .npz file or a folder of them."

    def load_file(self, path: Path) -> list[Motion]:
        return npz.load_npz(path)
