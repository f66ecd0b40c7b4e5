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
import io
import json
import os
import zipfile
from collections.abc import Sequence
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import torch

from forecast import fileio
from forecast.errors import CheckpointError, UserError
from forecast.fileio import DIGEST_KEY, check_digest, digest, read_json


def code_version() -> str:
    try:
        return version("hmrsim")
    except PackageNotFoundError:
        return "unknown"


def _tensor_bytes(value: Any) -> bytes | None:
    """A tensor's part of a checkpoint's digest: its type, shape and bytes."""
    if not isinstance(value, torch.Tensor):
        return None
    t = value.detach().cpu().contiguous()
    data = t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b""
    return f"T{t.dtype}{tuple(t.shape)}".encode() + data


def save_tensors(path: Path, data: dict) -> None:
    buffer = io.BytesIO()
    torch.save({**data, DIGEST_KEY: digest(data, _tensor_bytes)}, buffer)
    fileio.write_atomic(path, buffer.getvalue())


def load_tensors(path: Path) -> dict:
    if not path.is_file():
        raise CheckpointError(f"{path}: missing checkpoint")
    if not zipfile.is_zipfile(path):  # torch.save writes a zip archive; its end tells a cut one
        raise CheckpointError(
            f"{path}: truncated or not a checkpoint (not a complete torch.save archive; restore "
            f"it from a copy)"
        )
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a damaged file
        # torch's messages run to several lines of advice; the first says what failed.
        first = next((line.strip() for line in str(exc).splitlines() if line.strip()), "")
        reason = first.split(". ")[0] or type(exc).__name__
        raise CheckpointError(f"{path}: corrupt or unreadable checkpoint ({reason})") from None
    if not isinstance(data, dict) or "model" not in data:
        raise CheckpointError(f"{path}: not an hmrsim checkpoint (no model weights)")
    check_digest(path, data, _tensor_bytes)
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


def validation_curves(
    runs: Sequence[tuple[str | None, Path]],
) -> tuple[dict[str, tuple[list[dict], dict]], str]:
    """Each run's logged records and validation windows, by label (``None``: the run's model
    name), and the windows they share; runs validated on different windows are refused."""
    curves, held = {}, set()
    for label, run in runs:
        config = read_json(run / "config.json")
        if "validation" not in config:
            raise UserError(f"{run}: the run records no validation windows (an older run)")
        records = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
        curves[label if label is not None else config["model"]["name"]] = (
            records, config["validation"]
        )  # fmt: skip
        v = config["validation"]
        held.add(f"{config['train']['dataset']}, {v['windows']} windows held out by {v['by']}")
    if len(held) != 1:
        raise UserError(f"runs validated on different windows: {'; '.join(sorted(held))}")
    return curves, held.pop()
