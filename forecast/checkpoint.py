"""Run folders: what ``hmrsim train`` writes and what ``Forecaster.load`` reads.

``RUN_DIR/config.json``  training and model configuration, skeleton, normalisation statistics,
                         the input space and dimension, hmrsim's version
``RUN_DIR/best.pt``      weights with the lowest validation loss (``best.json``: when, how low)
``RUN_DIR/last.pt``      weights, optimiser and scheduler state of the last checkpoint
``RUN_DIR/last.json``    iteration, data-sampler state and best-so-far, for ``--resume``
``RUN_DIR/log.jsonl``    one JSON object per logged iteration

Weights are plain ``torch.save`` dictionaries of tensors, read back with
``torch.load(weights_only=True)``, which executes no code. Every file is written atomically.
"""

from __future__ import annotations

import io
import json
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import torch

from forecast.errors import UserError
from forecast.rollout import write_atomic


class CheckpointError(UserError):
    """A run folder is missing, incomplete, corrupt, or does not match the model."""


def code_version() -> str:
    try:
        return version("hmrsim")
    except PackageNotFoundError:
        return "unknown"


def write_json(path: Path, data: Any) -> None:
    write_atomic(path, (json.dumps(data, indent=2, sort_keys=True) + "\n").encode())


def read_json(path: Path) -> Any:
    if not path.is_file():
        raise CheckpointError(f"{path}: missing (is {path.parent} a run folder of 'hmrsim train'?)")
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CheckpointError(f"{path}: corrupt JSON ({exc})") from None


def save_tensors(path: Path, data: dict) -> None:
    buffer = io.BytesIO()
    torch.save(data, buffer)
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
    return data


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
