"""Run folders: what ``hmrsim train`` writes and what ``Forecaster.load`` reads.

``RUN_DIR/config.json``  training and model configuration, skeleton, normalisation statistics,
                         the input space and dimension, hmrsim's version
``RUN_DIR/best.pt``      weights with the lowest validation loss (``best.json``: when, how low)
``RUN_DIR/last.pt``      weights, optimiser and scheduler state of the last checkpoint, and the
                         loop's state (iteration, data sampler, best so far) for ``--resume``:
                         one file, so that one rename replaces all of it
``RUN_DIR/log.jsonl``    one JSON object per logged iteration

Weights are plain ``torch.save`` dictionaries of tensors, read back with
``torch.load(weights_only=True)``, which executes no code. Every file is written atomically, and
every one records a SHA-256 digest of its content (``"sha256"``: over the tensors' names, types,
shapes and bytes, or over the JSON document without that key) that is checked when it is read,
so a damaged file (bit rot, a bad copy) is an error, never silently different weights. Files
without a digest (written by hmrsim before it recorded them) are read unchecked.

A training run holds an exclusive lock on its folder (:class:`RunLock`) for its whole life, so a
second ``hmrsim train`` into the same folder is refused instead of interleaving files.
"""

from __future__ import annotations

import fcntl
import hashlib
import io
import json
import os
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import torch

from forecast.errors import UserError
from forecast.fileio import write_atomic

DIGEST_KEY = "sha256"


class CheckpointError(UserError):
    """A run folder is missing, incomplete, corrupt, or does not match the model."""


def code_version() -> str:
    try:
        return version("hmrsim")
    except PackageNotFoundError:
        return "unknown"


def _update(h: Any, value: Any) -> None:
    """Feed ``value`` (nested dicts, lists, tensors, numbers, strings) into ``h`` canonically."""
    if isinstance(value, torch.Tensor):
        t = value.detach().cpu().contiguous()
        h.update(f"T{t.dtype}{tuple(t.shape)}".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    elif isinstance(value, dict):
        h.update(f"D{len(value)}".encode())
        for key in sorted(value, key=str):
            h.update(f"K{key!r}".encode())
            _update(h, value[key])
    elif isinstance(value, list | tuple):
        h.update(f"L{len(value)}".encode())
        for item in value:
            _update(h, item)
    else:
        h.update(f"V{value!r}".encode())


def digest(data: dict) -> str:
    """SHA-256 of ``data`` without its own digest entry."""
    h = hashlib.sha256()
    _update(h, {k: v for k, v in data.items() if k != DIGEST_KEY})
    return h.hexdigest()


def _check_digest(path: Path, data: dict) -> None:
    recorded = data.get(DIGEST_KEY)
    if recorded is not None and recorded != digest(data):
        raise CheckpointError(
            f"{path}: content does not match the digest recorded when it was written (the file "
            "is damaged; restore it from a copy)"
        )


def write_json(path: Path, data: dict) -> None:
    """A run folder's JSON document, with its digest."""
    record = {**data, DIGEST_KEY: digest(json.loads(json.dumps(data)))}
    write_atomic(path, (json.dumps(record, indent=2, sort_keys=True) + "\n").encode())


def read_json(path: Path) -> Any:
    if not path.is_file():
        raise CheckpointError(f"{path}: missing (is {path.parent} a run folder of 'hmrsim train'?)")
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
        reason = "nested too deeply" if isinstance(exc, RecursionError) else str(exc)
        raise CheckpointError(f"{path}: corrupt JSON ({reason})") from None
    if isinstance(data, dict):
        _check_digest(path, data)
        data.pop(DIGEST_KEY, None)
    return data


def save_tensors(path: Path, data: dict) -> None:
    buffer = io.BytesIO()
    torch.save({**data, DIGEST_KEY: digest(data)}, buffer)
    write_atomic(path, buffer.getvalue())


def load_tensors(path: Path) -> dict:
    if not path.is_file():
        raise CheckpointError(f"{path}: missing checkpoint")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a damaged file
        # torch's messages run to several lines of advice; the first says what failed.
        first = next((line.strip() for line in str(exc).splitlines() if line.strip()), "")
        reason = first.split(". ")[0] or type(exc).__name__
        raise CheckpointError(f"{path}: corrupt or unreadable checkpoint ({reason})") from None
    if not isinstance(data, dict) or "model" not in data:
        raise CheckpointError(f"{path}: not an hmrsim checkpoint (no model weights)")
    _check_digest(path, data)
    data.pop(DIGEST_KEY, None)
    return data


class RunLock:
    """An exclusive lock on a run folder for a training run's life (``fcntl.flock`` on
    ``RUN_DIR/.lock``: the system drops it when the process ends, however it ends)."""

    def __init__(self, run_dir: Path) -> None:
        self.path = Path(run_dir) / ".lock"
        self._fd: int | None = None

    def __enter__(self) -> RunLock:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "another process"
            os.close(fd)
            raise CheckpointError(
                f"{self.path.parent}: in use by another training run (pid {holder}); wait for "
                "it to end or use another --out"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        self._fd = fd
        return self

    def __exit__(self, *exc: object) -> None:
        if self._fd is not None:
            os.ftruncate(self._fd, 0)
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None


def load_weights(model: torch.nn.Module, path: Path) -> dict:
    """Load ``path``'s weights into ``model``; a shape or key mismatch is a CheckpointError."""
    data = load_tensors(path)
    try:
        model.load_state_dict(data["model"])
    except RuntimeError as exc:
        first = str(exc).strip().splitlines()
        detail = "; ".join(line.strip() for line in first[:3])
        raise CheckpointError(f"{path}: weights do not fit the model ({detail})") from None
    bad = [
        name
        for name, t in data["model"].items()
        if t.is_floating_point() and not t.isfinite().all()
    ]
    if bad:
        raise CheckpointError(f"{path}: weights {bad[0]!r} contain NaN or inf (a diverged run?)")
    return data
