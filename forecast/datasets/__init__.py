"""Datasets, test protocols and training windows (docs/design.md sections 2 and 5).

Every dataset is registered by name::

    from forecast import datasets
    ds = datasets.get("h36m")                         # UserError for an unknown name
    train = ds.sequences("/data/h3.6m", "train")     # list[Motion]
    ws = ds.test_windows("/data/h3.6m")               # the default protocol, srnn8
    for w in ws:
        w.observed_frames(), w.future_frames()        # free Lie parameters (T, D)
    ws.missing                                        # what the protocol lacked, in words

=====================  ======================================================================
``h36m``               Human3.6M exp-maps, Martinez et al. layout (:mod:`.h36m`)
``cmu``                CMU-Mocap exp-map benchmark of Li et al. 2018 (:mod:`.cmu`)
``fish``, ``mouse``    the HMR paper's 3-D tracks (:mod:`.animals`)
``bvh``, ``asfamc``,   file formats, a folder or one file (:mod:`.formats`, :mod:`.bvh`,
``npz``                :mod:`.asfamc`, :mod:`.npz`)
``synthetic-human``,   seeded procedural motion that needs no data (:mod:`.synthetic`)
``synthetic-fish``,
``synthetic-mouse``
=====================  ======================================================================

:func:`load_path` reads one file or folder with the loader its suffix implies.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from forecast.datasets import animals
from forecast.datasets.animals import AnimalDataset, Fish, Mouse
from forecast.datasets.asfamc import load_asfamc
from forecast.datasets.base import (
    Benchmark,
    Dataset,
    MissingDataWarning,
    Protocol,
    Split,
    Window,
    WindowSet,
)
from forecast.datasets.bvh import load_bvh
from forecast.datasets.cmu import CMU
from forecast.datasets.formats import ASFAMCDataset, BVHDataset, FileDataset, NPZDataset
from forecast.datasets.h36m import H36M
from forecast.datasets.npz import load_npz, save_npz
from forecast.datasets.synthetic import SyntheticFish, SyntheticHuman, SyntheticMouse
from forecast.errors import DataError, UserError
from forecast.motion import Motion
from forecast.skeleton import chain_from_positions

_REGISTRY: dict[str, Callable[..., Dataset]] = {
    "h36m": H36M,
    "cmu": CMU,
    "fish": Fish,
    "mouse": Mouse,
    "bvh": BVHDataset,
    "asfamc": ASFAMCDataset,
    "npz": NPZDataset,
    "synthetic-human": SyntheticHuman,
    "synthetic-fish": SyntheticFish,
    "synthetic-mouse": SyntheticMouse,
}
_DEFAULTS: dict[str, Dataset] = {}


def available() -> list[str]:
    """Names of the registered datasets."""
    return list(_REGISTRY)


def get(name: str, **options) -> Dataset:
    """The dataset called ``name``; ``options`` go to its constructor (e.g. ``smooth=True`` for
    ``fish``, ``scale=56.444`` for ``bvh``). Without options the same instance is returned."""
    if name not in _REGISTRY:
        raise UserError(f"unknown dataset {name!r}; known datasets: {', '.join(_REGISTRY)}")
    if options:
        try:
            return _REGISTRY[name](**options)
        except TypeError as exc:
            raise UserError(f"dataset {name!r}: {exc}") from None
    if name not in _DEFAULTS:
        _DEFAULTS[name] = _REGISTRY[name]()
    return _DEFAULTS[name]


def register(name: str, factory: Callable[..., Dataset]) -> None:
    """Add a dataset (a :class:`Dataset` subclass or a factory returning one)."""
    _REGISTRY[name] = factory
    _DEFAULTS.pop(name, None)


_BY_SUFFIX = {".bvh": "bvh", ".amc": "asfamc", ".asf": "asfamc", ".npz": "npz"}


def format_of(path: str | Path) -> str:
    """The loader a file's suffix (or, for a folder, its files' common suffix) implies."""
    path = Path(path).expanduser()
    if not path.exists():
        raise DataError(f"{path}: no such file or folder")
    if path.is_file():
        kind = _BY_SUFFIX.get(path.suffix.lower())
        if kind is None:
            raise UserError(
                f"{path}: cannot tell the format from the suffix {path.suffix!r}; "
                f"name it with --dataset ({', '.join(available())})"
            )
        return kind
    # A folder's .asf files are the skeletons of its .amc files, not more recordings.
    kinds = sorted({_BY_SUFFIX[p.suffix.lower()] for p in path.rglob("*")
                    if p.suffix.lower() in _BY_SUFFIX and p.suffix.lower() != ".asf"})  # fmt: skip
    if len(kinds) != 1:
        found = f"files of several formats ({', '.join(kinds)})" if kinds else (
            "no .bvh, .amc or .npz files"
        )  # fmt: skip
        raise UserError(f"{path}: {found}; name the loader with --dataset")
    return kinds[0]


def load_path(path: str | Path, dataset: str | None = None, **options) -> list[Motion]:
    """Every sequence in a file or folder.

    ``dataset`` names the loader (any registered name; for ``h36m``, ``cmu``, ``fish`` and
    ``mouse`` a single ``.txt`` file is read with that dataset's layout, a folder as the
    dataset's train and test splits); without it :func:`format_of` decides (``.bvh``, ``.amc``
    with its ASF beside it, ``.asf`` with its ``.amc`` files beside it, ``.npz``). ``options``
    go to the dataset (e.g. ``scale`` for BVH)."""
    path = Path(path).expanduser()
    if not path.exists():
        raise DataError(f"{path}: no such file or folder")
    dataset = dataset or format_of(path)
    ds = get(dataset, **options)
    if path.is_file() and dataset in ("h36m", "cmu", "fish", "mouse"):
        return [_single_text_file(ds, path)]
    if isinstance(ds, FileDataset):
        if path.is_file():
            return ds.load_file(path)
        motions = ds.sequences(path, "train")
        if (path / "test").is_dir():
            motions += ds.sequences(path, "test")
        return motions
    return ds.sequences(path, "train") + ds.sequences(path, "test")


def _single_text_file(ds: Dataset, path: Path) -> Motion:
    if isinstance(ds, Benchmark):
        return ds.load_sequence(path)
    assert isinstance(ds, AnimalDataset)
    tracks = animals.read_tracks(path, ds.joints)
    if ds.smooth:
        tracks = animals.smooth3(tracks)
    # A lone track file has no training subjects beside it: its own medians give the bones.
    sk = chain_from_positions(ds.name, tracks, units="data", fps=ds.fps)
    return Motion(sk, ds.fps, positions=tracks, source=str(path), name=path.stem,
                  meta={"action": ds.name, "subject": path.stem})  # fmt: skip


__all__ = [
    "CMU",
    "H36M",
    "ASFAMCDataset",
    "BVHDataset",
    "Benchmark",
    "Dataset",
    "FileDataset",
    "Fish",
    "MissingDataWarning",
    "Motion",
    "Mouse",
    "NPZDataset",
    "Protocol",
    "Split",
    "SyntheticFish",
    "SyntheticHuman",
    "SyntheticMouse",
    "Window",
    "WindowSet",
    "available",
    "format_of",
    "get",
    "load_asfamc",
    "load_bvh",
    "load_npz",
    "load_path",
    "register",
    "save_npz",
]
