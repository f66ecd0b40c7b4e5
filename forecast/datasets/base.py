"""What every dataset shares: test windows, protocols, the dataset base class, numeric text files.

A :class:`Window` is one evaluation case: ``observed`` frames ``k - observed .. k - 1`` of a
:class:`~forecast.motion.Motion` are shown to a forecaster, which predicts frames
``k .. k + predicted - 1``; ``k`` (``start``) is the first *predicted* frame, 0-based, so a window
keeps its targets when only the observed length changes (as Martinez et al.'s ``get_batch_srnn``
does). A :class:`WindowSet` holds a protocol's windows plus ``missing``: one readable line for
every file or window the protocol asks for that could not be had (absent file, window past the
end of a sequence), so an evaluation can say exactly what it did and did not score.
"""

from __future__ import annotations

import io
import warnings
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from forecast.errors import DataError, UserError
from forecast.motion import Motion
from forecast.skeleton import Skeleton

SPLITS = ("train", "test")
SPACES = ("free", "lie", "expmap", "positions", "raw")


class MissingDataWarning(UserWarning):
    """Files or windows a protocol needs are not there (listed in ``WindowSet.missing``)."""


# ---------------------------------------------------------------------- windows


@dataclass(frozen=True, eq=False)
class Window:
    """One test case: observe ``motion[start - observed : start]``, predict
    ``motion[start : start + predicted]``."""

    action: str
    motion: Motion
    start: int
    observed: int
    predicted: int

    def __post_init__(self) -> None:
        if self.observed < 1 or self.predicted < 1:
            raise UserError(f"window {self.label}: observed and predicted must be at least 1")
        if self.start - self.observed < 0 or self.start + self.predicted > self.motion.num_frames:
            raise DataError(
                f"window {self.label}: frames {self.start - self.observed}..."
                f"{self.start + self.predicted - 1} do not fit {self.motion.num_frames} frames"
            )

    @property
    def label(self) -> str:
        """``sequence@k``, the sequence's name and the first predicted frame (0-based)."""
        return f"{self.motion.name or self.motion.source}@{self.start}"

    @property
    def observed_slice(self) -> slice:
        return slice(self.start - self.observed, self.start)

    @property
    def future_slice(self) -> slice:
        return slice(self.start, self.start + self.predicted)

    def _frames(self, space: str) -> np.ndarray:
        m = self.motion
        if space == "free":
            return m.free
        if space == "lie":
            return m.lie
        if space == "positions":
            return m.joint_positions
        if space == "expmap":
            if m.expmap is None:
                raise UserError(f"{self.label}: a positions recording has no exp-maps")
            return m.expmap
        if space == "raw":
            return m.expmap if m.expmap is not None else m.positions
        raise UserError(f"unknown frame space {space!r}; choose one of {', '.join(SPACES)}")

    def observed_frames(self, space: str = "free") -> np.ndarray:
        """The frames shown to the forecaster. ``space``: ``free`` (the free Lie parameters the
        models see, ``(observed, num_free)``), ``lie`` (full Lie form), ``expmap``, ``positions``
        (joint positions on the skeleton's fixed bone lengths) or ``raw`` (as recorded)."""
        return self._frames(space)[self.observed_slice]

    def future_frames(self, space: str = "free") -> np.ndarray:
        """The ground truth of the predicted frames, in the same spaces as ``observed_frames``."""
        return self._frames(space)[self.future_slice]

    def frames(self, space: str = "free") -> np.ndarray:
        """Observed then future frames, ``(observed + predicted, ...)``."""
        return self._frames(space)[self.start - self.observed : self.start + self.predicted]


@dataclass(frozen=True)
class Protocol:
    """A named way of choosing test windows.

    ``predicted`` is the default forecast length. ``report_frames`` are the predicted-frame
    indices (0-based) that published tables list, with ``report_ms`` the milliseconds those
    tables print for them (which, for the CMU benchmark, assume 25 fps: see :mod:`.cmu`)."""

    name: str
    description: str
    predicted: int
    report_frames: tuple[int, ...] = ()
    report_ms: tuple[int, ...] = ()


@dataclass
class WindowSet:
    """The windows of one protocol, and what it asked for that was not available."""

    dataset: str
    protocol: str
    observed: int
    predicted: int
    fps: float
    windows: list[Window] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    report_frames: tuple[int, ...] = ()
    report_ms: tuple[int, ...] = ()

    def __len__(self) -> int:
        return len(self.windows)

    def __iter__(self) -> Iterator[Window]:
        return iter(self.windows)

    @property
    def actions(self) -> list[str]:
        """Actions in the order their first window appears."""
        return list(dict.fromkeys(w.action for w in self.windows))

    def by_action(self) -> dict[str, list[Window]]:
        out: dict[str, list[Window]] = {}
        for w in self.windows:
            out.setdefault(w.action, []).append(w)
        return out

    def stack(self, space: str = "free") -> tuple[np.ndarray, np.ndarray]:
        """``(observed (W, observed, ...), future (W, predicted, ...))`` arrays of all windows."""
        if not self.windows:
            raise DataError(f"{self.describe()}: no windows")
        obs = np.stack([w.observed_frames(space) for w in self.windows])
        fut = np.stack([w.future_frames(space) for w in self.windows])
        return obs, fut

    def describe(self) -> str:
        """The protocol in one line, to print beside every number computed on it."""
        text = (
            f"{self.dataset} {self.protocol}: {len(self.windows)} windows, "
            f"{self.observed} observed -> {self.predicted} predicted frames at {self.fps:g} fps"
        )
        if self.missing:
            text += f" ({len(self.missing)} unavailable)"
        return text


def make_window(
    ws: WindowSet, action: str, motion: Motion, start: int, what: str | None = None
) -> None:
    """Add the window with first predicted frame ``start`` to ``ws``, or say why it cannot be."""
    lo, hi = start - ws.observed, start + ws.predicted
    if lo < 0 or hi > motion.num_frames:
        ws.missing.append(
            f"{what or motion.name}: window needs frames {lo}..{hi - 1} "
            f"({ws.observed} observed -> {ws.predicted} predicted from frame {start}), "
            f"the sequence has {motion.num_frames} frames ({motion.source or motion.name})"
        )
        return
    ws.windows.append(Window(action, motion, start, ws.observed, ws.predicted))


def all_windows(ws: WindowSet, motions: Sequence[Motion], stride: int) -> None:
    """Every start ``k = observed, observed + stride, ...`` with ``k + predicted <= T``."""
    if stride < 1:
        raise UserError(f"stride must be at least 1, got {stride}")
    for m in motions:
        starts = range(ws.observed, m.num_frames - ws.predicted + 1, stride)
        if len(starts) == 0:
            ws.missing.append(
                f"{m.name}: {m.num_frames} frames, shorter than the "
                f"{ws.observed + ws.predicted} one window needs ({m.source or m.name})"
            )
        for k in starts:
            ws.windows.append(Window(m.meta.get("action", m.name), m, k, ws.observed, ws.predicted))


def warn_missing(dataset: str, what: str, missing: Sequence[str]) -> None:
    """One :class:`MissingDataWarning` listing (the first ten of) ``missing``."""
    if missing:
        shown = "; ".join(missing[:10])
        if len(missing) > 10:
            shown += f"; and {len(missing) - 10} more"
        warnings.warn(
            f"{dataset} {what}: {len(missing)} unavailable: {shown}",
            MissingDataWarning,
            stacklevel=3,
        )


# ---------------------------------------------------------------------- loaded splits


@dataclass
class Split:
    """The sequences of one split, and the files the standard split lists that are absent."""

    motions: list[Motion]
    missing: list[str] = field(default_factory=list)


# ---------------------------------------------------------------------- datasets


class Dataset(ABC):
    """A named benchmark or file format (see :func:`forecast.datasets.get`).

    Subclasses set the class attributes and implement :meth:`load_split` (and, for benchmarks
    with a fixed test protocol, :meth:`_protocol_windows`).

    ``splits`` describes the standard split in words (subjects or folders per split);
    ``protocols`` the test protocols, ``default_protocol`` the one used when none is named;
    ``needs_data`` is False for datasets generated in memory; ``get_data`` says where the files
    come from (printed when the data folder is missing); ``validation_by`` how ``hmrsim train``
    holds out validation sequences by default, like the test split (a whole ``subject``, or one
    sequence per ``action``; see :func:`forecast.datasets.windows.split_validation`);
    ``sample_by`` how it draws training windows by default (``window`` or ``sequence``, see
    :class:`forecast.datasets.windows.TrainSampler`)."""

    name: str = ""
    description: str = ""
    fps: float = 25.0
    splits: dict[str, str] = {}
    protocols: dict[str, Protocol] = {}
    default_protocol: str = "all"
    needs_data: bool = True
    get_data: str = ""
    validation_by: str = "subject"
    sample_by: str = "window"

    # -------------------------------------------------------------- skeleton

    @property
    def skeleton(self) -> Skeleton:
        """The skeleton the sequences are on (for data-derived skeletons, the reference one)."""
        raise UserError(f"dataset {self.name!r}: the skeleton comes from each file")

    def skeleton_for(self, data_dir: str | Path | None) -> Skeleton:
        """The skeleton of the sequences found in ``data_dir``."""
        return self.skeleton

    # -------------------------------------------------------------- sequences

    @abstractmethod
    def load_split(
        self, data_dir: str | Path | None, split: str, *, progress: bool | None = None
    ) -> Split:
        """The split's sequences and, in ``missing``, the standard files that are absent."""

    def sequences(
        self, data_dir: str | Path | None, split: str, *, progress: bool | None = None
    ) -> list[Motion]:
        """The sequences of ``split`` (``train`` or ``test``) found in ``data_dir``.

        Files the standard split lists but ``data_dir`` lacks are skipped (see
        :meth:`load_split` for the list; absent test files also raise a
        :class:`MissingDataWarning`). ``progress``: a tqdm bar on stderr (``None``: only on a
        terminal)."""
        loaded = self.load_split(data_dir, split, progress=progress)
        if split == "test":
            warn_missing(self.name, "test split", loaded.missing)
        return loaded.motions

    # -------------------------------------------------------------- test windows

    def test_windows(
        self,
        data_dir: str | Path | None,
        protocol: str | None = None,
        observed: int = 50,
        predicted: int | None = None,
        *,
        stride: int = 1,
        progress: bool | None = None,
    ) -> WindowSet:
        """The test windows of ``protocol`` (default: :attr:`default_protocol`).

        ``observed`` frames are shown, ``predicted`` (default: the protocol's) are scored.
        ``stride`` is the step between starts of the ``all`` protocol (every valid start,
        ``k = observed, observed + stride, ...`` while ``k + predicted <= T``)."""
        name = protocol or self.default_protocol
        if name not in self.protocols:
            raise UserError(
                f"dataset {self.name!r} has no protocol {name!r}; "
                f"known: {', '.join(self.protocols)}"
            )
        proto = self.protocols[name]
        observed = int(observed)
        predicted = int(predicted) if predicted is not None else proto.predicted
        if observed < 1 or predicted < 1:
            raise UserError("observed and predicted frames must be at least 1")
        ws = WindowSet(
            self.name, name, observed, predicted, self.fps,
            report_frames=tuple(f for f in proto.report_frames if f < predicted),
            report_ms=tuple(ms for f, ms in zip(proto.report_frames, proto.report_ms, strict=True)
                            if f < predicted),
        )  # fmt: skip
        split = self.load_split(data_dir, "test", progress=progress)
        ws.missing.extend(split.missing)
        if name == "all":
            all_windows(ws, split.motions, stride)
        else:
            self._protocol_windows(ws, split.motions)
        warn_missing(self.name, f"{name} test windows", ws.missing)
        return ws

    def _protocol_windows(self, ws: WindowSet, motions: list[Motion]) -> None:
        """Fill ``ws`` with the windows of ``ws.protocol`` (every protocol but ``all``)."""
        raise UserError(f"dataset {self.name!r} defines no windows for {ws.protocol!r}")

    # -------------------------------------------------------------- helpers

    def check_split(self, split: str) -> str:
        """``split`` if it is ``train`` or ``test``, else a :class:`UserError`."""
        if split not in SPLITS:
            raise UserError(f"unknown split {split!r}; choose train or test")
        return split

    def missing_folder(self, path: Path | None) -> DataError:
        """The error for an absent data folder: the path, and where the data come from."""
        where = f"{path}" if path is not None else "no data folder given"
        return DataError(
            f"{self.name} data not found ({where}; pass --data-dir / data_dir). {self.get_data}"
        )

    def summary(self) -> dict:
        """Name, description, fps, splits and protocols as plain data."""
        return {
            "name": self.name,
            "description": self.description,
            "fps": self.fps,
            "splits": dict(self.splits),
            "protocols": {k: p.description for k, p in self.protocols.items()},
            "default_protocol": self.default_protocol,
            "needs_data": self.needs_data,
            "validation_by": self.validation_by,
            "sample_by": self.sample_by,
        }


def find_root(
    data_dir: str | Path | None, marker: Callable[[Path], bool], names: Sequence[str]
) -> Path | None:
    """The folder under ``data_dir`` (itself, or one of ``names`` below it) that ``marker``
    accepts; ``None`` when there is none. Lets a user point at the shared data folder or at the
    dataset's own folder alike."""
    if data_dir is None:
        return None
    base = Path(data_dir).expanduser()
    for cand in [base, *(base / n for n in names)]:
        if cand.is_dir() and marker(cand):
            return cand
    return None


def progress_bar(items: Sequence, desc: str, progress: bool | None) -> tqdm:
    """A tqdm bar over ``items`` (``progress=None``: shown only when stderr is a terminal)."""
    disable = None if progress is None else not progress
    return tqdm(items, desc=desc, unit="file", disable=disable, leave=False)


class Benchmark(Dataset):
    """A published benchmark: named actions on a built-in skeleton, one text file per sequence,
    in a folder that ``data_dir`` is or that stands below it under one of ``folder_names``.

    Subclasses set ``all_actions`` and ``folder_names`` and implement :meth:`is_root`,
    :meth:`split_paths` and :meth:`load_sequence`."""

    all_actions: tuple[str, ...] = ()
    folder_names: tuple[str, ...] = ()

    def __init__(self, actions: tuple[str, ...] | None = None) -> None:
        self.actions = tuple(self.all_actions if actions is None else actions)

    @abstractmethod
    def is_root(self, folder: Path) -> bool:
        """Whether ``folder`` holds the benchmark's files."""

    @abstractmethod
    def split_paths(self, root: Path, split: str) -> list[Path]:
        """The split's files in order: the standard ones, present or not, and any others."""

    @abstractmethod
    def load_sequence(self, path: Path) -> Motion:
        """One file of the benchmark."""

    def root(self, data_dir: str | Path | None) -> Path:
        """The folder holding the files (``data_dir`` or one of ``folder_names`` below it)."""
        root = find_root(data_dir, self.is_root, self.folder_names)
        if root is None:
            raise self.missing_folder(Path(data_dir) if data_dir is not None else None)
        return root

    def load_split(
        self, data_dir: str | Path | None, split: str, *, progress: bool | None = None
    ) -> Split:
        """The :meth:`split_paths` that are there; absent ones are listed in ``missing``."""
        self.check_split(split)
        paths = self.split_paths(self.root(data_dir), split)
        out = Split([])
        for path in progress_bar(paths, f"{self.name} {split}", progress):
            if path.is_file():
                motion = self.load_sequence(path)
                motion.meta["split"] = split
                out.motions.append(motion)
            else:
                out.missing.append(f"{path}: file not found")
        return out


# ---------------------------------------------------------------------- numeric text files


def read_lines(path: str | Path) -> list[tuple[int, str]]:
    """The non-blank lines of a text file, stripped, with their 1-based numbers; a missing or
    unreadable file is a :class:`DataError` naming it."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: no such file")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"{path}: cannot read ({exc})") from None
    numbered = [(i + 1, ln.strip()) for i, ln in enumerate(text.splitlines())]
    return [(i, ln) for i, ln in numbered if ln]


def read_numeric(
    path: str | Path,
    columns: int | None = None,
    *,
    delimiter: str | None = None,
    multiple_of: int | None = None,
) -> np.ndarray:
    """A ``(T, C)`` float64 array from a text file of one frame per line.

    ``delimiter``: ``","`` or ``None`` (white space). ``columns``: the exact count per line;
    without it every line must have the first line's count (which, with ``multiple_of``, must
    be a multiple of that). Blank lines are skipped. Every problem is a :class:`DataError`
    naming the file, the line (1-based) and what is wrong: empty file, wrong column count,
    text that is not a number, NaN or inf."""
    path = Path(path)
    numbered = read_lines(path)
    if not numbered:
        raise DataError(f"{path}: empty file (no frames)")
    expect = columns
    if expect is None:
        expect = len(numbered[0][1].split(delimiter))
        if multiple_of is not None and expect % multiple_of:
            raise DataError(
                f"{path}:{numbered[0][0]}: {expect} numbers on the line, "
                f"not a multiple of {multiple_of}"
            )
    what = "comma-separated" if delimiter == "," else "space-separated"
    # Fast path: numpy's C parser. Any irregularity sends the file through parse_rows, which
    # finds the exact line and problem, so the speed never costs a vaguer message.
    try:
        body = io.StringIO("\n".join(ln for _, ln in numbered))
        data = np.loadtxt(body, delimiter=delimiter, comments=None, ndmin=2, dtype=np.float64)
    except ValueError:
        data = None
    if data is not None and data.shape == (len(numbered), expect) and np.all(np.isfinite(data)):
        return data
    return parse_rows(numbered, expect, str(path), delimiter, what)


def parse_rows(
    numbered: Sequence[tuple[int, str]],
    expect: int,
    source: str,
    delimiter: str | None = None,
    what: str = "space-separated",
) -> np.ndarray:
    """``(len(numbered), expect)`` floats from ``(line number, text)`` pairs split at
    ``delimiter`` (``None``: white space; numbers may carry spaces around a comma); a
    :class:`DataError` names the line of a wrong count, a non-number, a NaN or an inf."""
    # str.split runs in C; numpy's float parsing ignores the spaces a ", " leaves.
    rows = [ln.split(delimiter) for _, ln in numbered]
    for (number, _), parts in zip(numbered, rows, strict=True):
        if len(parts) != expect:
            raise DataError(
                f"{source}:{number}: expected {expect} {what} numbers, found {len(parts)}"
            )
    try:
        data = np.array(rows, dtype=np.float64).reshape(len(rows), expect)
    except ValueError:
        # Only now look for the culprit, so the common case pays for one conversion.
        for (number, _), parts in zip(numbered, rows, strict=True):
            for p in parts:
                try:
                    float(p)
                except ValueError:
                    raise DataError(
                        f"{source}:{number}: {p.strip()[:40]!r} is not a number"
                    ) from None
        raise
    bad = ~np.isfinite(data)
    if bad.any():
        row, col = (int(v) for v in np.argwhere(bad)[0])
        raise DataError(
            f"{source}:{numbered[row][0]}: {data[row, col]} (NaN or inf) in column {col + 1}"
        )
    return data
