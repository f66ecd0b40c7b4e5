"""Reading and writing files safely: atomic writes, JSON documents (optionally with a digest of
their content, checked on reading), and ``.npz`` archives read with every field checked, so that
a damaged or malformed file is one :class:`~forecast.errors.DataError` naming the file and the
field, never a traceback or a silent wrong value.

An ``.npz`` is a zip archive of ``.npy`` arrays; :func:`read_npz` refuses archives that are not
zip files, that fail their CRC (bit rot, truncation), that hold pickled objects, or that would
unpack to more than :data:`MAX_NPZ_BYTES`.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import zipfile
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from forecast.errors import CheckpointError, DataError

MAX_NPZ_BYTES = 8 << 30
"""The most an archive may unpack to (8 GiB): beyond it a file is refused before it is read."""

MAX_ABS_VALUE = 1e15
"""The largest magnitude a motion value may have. Larger finite values are no motion in any unit
(1e15 mm is 7,000 times the distance to the sun); their squares overflow, which would surface as
numerical failures deep inside scoring instead of a message about the file."""


def write_atomic(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = temporary_beside(path, ".tmp")
    try:
        # mkstemp creates 0600 files; give the result the permissions a plain open() would.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


DIGEST_KEY = "sha256"
"""The key under which a document records the digest of the rest of its content."""


def digest(data: dict, leaf: Callable[[Any], bytes | None] | None = None) -> str:
    """SHA-256 of ``data`` (nested dicts, lists, numbers, strings) without its own digest entry;
    ``leaf`` may give the bytes of values the canonical form does not know (tensors)."""
    h = hashlib.sha256()
    _update(h, {k: v for k, v in data.items() if k != DIGEST_KEY}, leaf)
    return h.hexdigest()


def _update(h: Any, value: Any, leaf: Callable[[Any], bytes | None] | None) -> None:
    special = leaf(value) if leaf is not None else None
    if special is not None:
        h.update(special)
    elif isinstance(value, dict):
        h.update(f"D{len(value)}".encode())
        for key in sorted(value, key=str):
            h.update(f"K{key!r}".encode())
            _update(h, value[key], leaf)
    elif isinstance(value, list | tuple):
        h.update(f"L{len(value)}".encode())
        for item in value:
            _update(h, item, leaf)
    else:
        h.update(f"V{value!r}".encode())


def check_digest(path: Path, data: dict, leaf: Callable[[Any], bytes | None] | None = None) -> None:
    """A recorded digest must match ``data``; documents written without one pass unchecked."""
    recorded = data.get(DIGEST_KEY)
    if recorded is not None and recorded != digest(data, leaf):
        raise CheckpointError(
            f"{path}: content does not match the digest recorded when it was written (the file "
            "is damaged; restore it from a copy)"
        )


def write_json(path: str | Path, data: Any, *, with_digest: bool = False) -> Path:
    """``data`` as indented JSON, atomically. ``with_digest``: keys sorted and the content's
    digest recorded under :data:`DIGEST_KEY` (a run folder's documents), checked by
    :func:`read_json`."""
    if not with_digest:
        return write_atomic(path, (json.dumps(data, indent=2) + "\n").encode())
    record = {**data, DIGEST_KEY: digest(json.loads(json.dumps(data)))}
    return write_atomic(path, (json.dumps(record, indent=2, sort_keys=True) + "\n").encode())


def read_json(path: Path) -> Any:
    """A run folder's JSON document, its digest checked and removed."""
    if not path.is_file():
        raise CheckpointError(f"{path}: missing (is {path.parent} a run folder of 'hmrsim train'?)")
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
        reason = "nested too deeply" if isinstance(exc, RecursionError) else str(exc)
        raise CheckpointError(f"{path}: corrupt JSON ({reason})") from None
    if isinstance(data, dict):
        check_digest(path, data)
        data.pop(DIGEST_KEY, None)
    return data


def temporary_beside(path: Path, suffix: str) -> tuple[int, str]:
    """A new temporary file in ``path``'s folder (``mkstemp``); a refusal names ``path``, the
    file the user asked for, not the temporary name."""
    try:
        return tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror, str(path)) from None


def read_npz(path: str | Path, what: str = ".npz file") -> dict[str, np.ndarray]:
    """Every array of an ``.npz`` archive, checked as the module docstring says."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: no such {what}")
    if not zipfile.is_zipfile(path):
        with path.open("rb") as f:
            started = f.read(4) == b"PK\x03\x04"  # a zip's first entry, without its directory
        if started:
            raise DataError(f"{path}: truncated or damaged .npz archive (its end is missing)")
        raise DataError(f"{path}: not an .npz archive (a {what} is written by numpy.savez)")
    try:
        with zipfile.ZipFile(path) as archive:
            size = sum(info.file_size for info in archive.infolist())
        if size > MAX_NPZ_BYTES:
            raise DataError(f"{path}: unpacks to {size / 2**30:.1f} GiB, more than the 8 GiB read")
        with np.load(path, allow_pickle=False) as f:
            return {key: f[key] for key in f.files}
    except DataError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error, KeyError) as exc:
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise DataError(f"{path}: damaged or unreadable {what} ({reason})") from None


def _describe(value: np.ndarray) -> str:
    if value.dtype.kind in "US":
        return f"text {str(value)[:40]!r}" if value.ndim == 0 else f"text array {value.shape}"
    if value.ndim:
        return f"a {value.dtype} array of shape {value.shape}"
    return f"{value.dtype} {value}"


def number(data: dict, key: str, where: str, *, integer: bool = False) -> float | int:
    """The scalar ``data[key]``: a real number (an integer when ``integer``), finite."""
    value = np.asarray(data[key])
    ok = value.ndim == 0 and value.dtype.kind in ("iu" if integer else "fiu")
    if ok and not integer:
        ok = bool(np.isfinite(value))
    if not ok and integer and value.ndim == 0 and value.dtype.kind == "f":
        ok = bool(np.isfinite(value)) and float(value).is_integer()
    if not ok:
        kind = "a whole number" if integer else "a finite number"
        raise DataError(f"{where}: '{key}' must be {kind}, got {_describe(value)}")
    return int(value) if integer else float(value)


def check_format_version(data: dict, where: str, newest: int) -> None:
    """An optional ``format_version`` must be a format this code reads (1 to ``newest``)."""
    if "format_version" not in data:
        return
    version = number(data, "format_version", where, integer=True)
    if version > newest:
        raise DataError(f"{where}: format {version} is newer than this hmrsim reads ({newest})")
    if version < 1:
        raise DataError(f"{where}: 'format_version' {version} is not a format (1 is the first)")


def text(data: dict, key: str, where: str, default: str | None = None) -> str:
    """The string ``data[key]`` (``default`` when absent and a default is given)."""
    if key not in data:
        if default is None:
            raise DataError(f"{where}: no '{key}'")
        return default
    value = np.asarray(data[key])
    if value.ndim != 0 or value.dtype.kind not in "US":
        raise DataError(f"{where}: '{key}' must be a string, got {_describe(value)}")
    return str(value)


def texts(data: dict, key: str, where: str) -> list[str]:
    """The 1-D string array ``data[key]``."""
    value = np.asarray(data[key])
    if value.ndim != 1 or value.dtype.kind not in "US":
        raise DataError(f"{where}: '{key}' must be a list of strings, got {_describe(value)}")
    return [str(s) for s in value]


def frames(value, where: str, ndim: int | tuple[int, ...] = 2) -> np.ndarray:
    """A numeric array of ``ndim`` dimensions with at least one frame, finite and within
    :data:`MAX_ABS_VALUE`, as float64."""
    array = np.asarray(value)
    dims = (ndim,) if isinstance(ndim, int) else ndim
    if array.dtype.kind not in "fiu":
        raise DataError(f"{where} must be numbers, got {_describe(array)}")
    if array.ndim not in dims or len(array) == 0:
        shape = " or ".join(f"{d}-D" for d in dims)
        raise DataError(f"{where} must be a non-empty {shape} array, got shape {array.shape}")
    array = array.astype(np.float64)
    finite = np.isfinite(array)
    if not np.all(finite):
        bad = int(np.argwhere(~finite.reshape(len(array), -1))[0, 0])
        raise DataError(f"{where} has NaN or inf in frame {bad}")
    too_big = np.abs(array) > MAX_ABS_VALUE
    if np.any(too_big):
        bad = int(np.argwhere(too_big.reshape(len(array), -1))[0, 0])
        raise DataError(f"{where} has a value beyond {MAX_ABS_VALUE:.0e} in frame {bad}")
    return array
