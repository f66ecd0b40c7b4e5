"""Error bands: how far from the truth a checkpoint's forecast joints land, per joint and per
horizon step, as empirical quantiles (50 % and 90 % by default) of validation residuals.

The error is the one the ``mje`` metric averages (:mod:`forecast.evaluate`): the Euclidean
distance between a forecast joint and the true one after forward kinematics, in the root's frame
(root position and orientation factored out), in the data's unit. A band ``b[q][k, j]`` claims
that the error of joint ``j`` at forecast frame ``k`` is at most ``b`` with probability ``q``.

Where the residuals come from. The validation windows of the run's training (the held-out
sequences ``hmrsim train`` chose, never the test split), with the same seeded starts
(:func:`~forecast.datasets.windows.validation_starts`), but each long enough for the bands'
horizon (3 s by default) rather than the training horizon. The quantile of ``n`` residuals is
the conformal one: the ``ceil((n + 1) q)``-th smallest, which covers at least ``q`` of a new
exchangeable window (split conformal prediction's finite-sample correction); ``n`` is the
number of windows, per joint and step.

Each checkpoint folder ships its bands as ``bands.json`` (written atomically with a digest,
:func:`forecast.checkpoint.write_json`), tied to its ``best.pt`` by that file's SHA-256: bands
of other weights are refused on load. ``hmrsim bands --run DIR`` computes them for a run.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from forecast import datasets, kinematics
from forecast.datasets.windows import split_validation, validation_starts
from forecast.errors import CheckpointError, UserError
from forecast.fileio import DIGEST_KEY, digest, read_json, write_atomic
from forecast.forecaster import Forecaster, model_arrays
from forecast.rollout import Space

BANDS_FILE = "bands.json"
FORMAT = "hmrsim-error-bands"
FORMAT_VERSION = 1
QUANTILES = (0.5, 0.9)
SECONDS = 3.0
EXACT = 1e-9  # errors below this (in the data's unit) are rounding
QUANTITY = "joint position error in the root frame (root position and orientation factored out)"


@dataclass(frozen=True)
class Bands:
    """``values``: ``(Q, H, J)`` error quantiles for ``quantiles`` over ``H`` forecast frames."""

    quantiles: tuple[float, ...]
    values: np.ndarray
    units: str

    @property
    def frames(self) -> int:
        return int(self.values.shape[1])

    def for_frames(self, frames: int) -> dict[float, np.ndarray]:
        """quantile -> ``(frames, J)``; NaN past the bands' horizon (no claim is made there)."""
        out = np.full((len(self.quantiles), frames, self.values.shape[2]), np.nan)
        n = min(frames, self.frames)
        out[:, :n] = self.values[:, :n]
        return {q: out[i] for i, q in enumerate(self.quantiles)}


def joint_errors(fc: Forecaster, windows: np.ndarray, observed: int) -> np.ndarray:
    """``(W, H, J)`` joint-position errors (module docstring) of ``fc``'s forecasts of raw
    ``(W, observed + H, D)`` windows."""
    from forecast.evaluate import positions_in_root_frame, root_frame_positions

    sk = fc.skeleton
    obs, future = windows[:, :observed], windows[:, observed:]
    pred = fc.forecast(obs, future.shape[1])
    if fc.space == Space.LIE:
        pred_pos = root_frame_positions(kinematics.unpack(pred, sk), sk)
        true_pos = root_frame_positions(kinematics.unpack(future, sk), sk)
    else:
        shape = (*pred.shape[:2], -1, 3)
        pred_pos = positions_in_root_frame(pred.reshape(shape), sk)
        true_pos = positions_in_root_frame(future.reshape(shape), sk)
    return np.linalg.norm(pred_pos - true_pos, axis=-1)


def conformal_quantile(errors: np.ndarray, q: float) -> np.ndarray:
    """The ``ceil((n + 1) q)``-th smallest of ``n`` values along axis 0 (the largest when that
    rank exceeds ``n``)."""
    n = errors.shape[0]
    rank = min(n, math.ceil((n + 1) * q))
    return np.sort(errors, axis=0)[rank - 1]


def quantile_bands(errors: np.ndarray, quantiles: tuple[float, ...] = QUANTILES) -> np.ndarray:
    """``(Q, H, J)`` bands from ``(W, H, J)`` residuals."""
    return np.stack([conformal_quantile(errors, q) for q in quantiles])


def validation_windows(
    run_dir: str | Path, data_dir: str | Path | None = None, seconds: float = SECONDS
) -> tuple[np.ndarray, dict]:
    """The run's validation windows (module docstring), raw ``(W, observed + H, D)``, and where
    they come from."""
    run_dir = Path(run_dir)
    config = read_json(run_dir / "config.json")
    try:
        train = config["train"]
        space, observed = config["space"], int(train.get("observed", 50))
        horizon, seed = int(train["horizon"]), int(train["seed"])
        data_dir = data_dir if data_dir is not None else train.get("data_dir")
        actions = tuple(a.strip() for a in str(train.get("actions") or "").split(",") if a)
        dataset = datasets.get(train["dataset"], **({"actions": actions} if actions else {}))
        val_by = train.get("val_by") or dataset.validation_by
        recorded = list(config["validation"]["held_out"])
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{run_dir / 'config.json'}: incomplete ({exc})") from None
    from forecast.train import validation_label

    motions = dataset.sequences(data_dir, "train", progress=False)
    arrays = [model_arrays(m, space) for m in motions]
    labels = [validation_label(m, val_by) for m in motions]
    _, val = split_validation(arrays, float(train.get("val_fraction", 0.1)),
                              min_length=observed + horizon, by=val_by, labels=labels)  # fmt: skip
    held = [m.name for m, a in zip(motions, arrays, strict=True) if any(a is v for v in val)]
    if held != recorded:
        raise UserError(
            f"{run_dir}: the data in {data_dir} holds out {held}, but the run was validated on "
            f"{recorded}; give the run's own data"
        )
    fps = float(config["skeleton"]["fps"])
    window = observed + max(horizon, round(seconds * fps))
    starts = validation_starts([len(a) for a in val], window, int(train.get("val_windows", 256)),
                               seed + 1)  # fmt: skip
    windows = np.stack([val[i][s : s + window] for i, s in starts])
    info = {"by": val_by, "held_out": held, "windows": len(windows), "seed": seed + 1}
    return windows, info


def weights_digest(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def compute(
    run_dir: str | Path,
    data_dir: str | Path | None = None,
    seconds: float = SECONDS,
    quantiles: tuple[float, ...] = QUANTILES,
) -> dict:
    """The ``bands.json`` document of a run's best weights."""
    run_dir = Path(run_dir)
    if not all(0.0 < q < 1.0 for q in quantiles) or list(quantiles) != sorted(set(quantiles)):
        raise UserError(f"quantiles must be increasing numbers in (0, 1), got {list(quantiles)}")
    fc = Forecaster.load(run_dir, bands=False)
    windows, info = validation_windows(run_dir, data_dir, seconds)
    errors = joint_errors(fc, windows, fc.observed)
    values = quantile_bands(errors, tuple(quantiles))
    # The root and the joints fixed to it are exact in the root frame, up to rounding.
    values[values < EXACT] = 0.0
    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "quantity": QUANTITY,
        "units": fc.skeleton.units,
        "fps": fc.fps,
        "observed": fc.observed,
        "frames": int(values.shape[1]),
        "joints": list(fc.skeleton.joint_names),
        "quantiles": [float(q) for q in quantiles],
        "quantile_rule": "ceil((n + 1) q)-th smallest of n validation residuals",
        "validation": info,
        "weights_sha256": weights_digest(run_dir / "best.pt"),
        "bands": {str(q): _rounded(values[i]) for i, q in enumerate(quantiles)},
    }


def _rounded(values: np.ndarray) -> list:
    """Four significant digits, rounded up (a band may only widen), to keep the file small."""
    scale = 10.0 ** (np.floor(np.log10(np.maximum(values, 1e-12))) - 3)
    up = np.ceil(values / scale) * scale
    return [[float(f"{v:.4g}") for v in row] for row in up]


def coverage(fc: Forecaster, windows: np.ndarray, observed: int, q: float) -> dict:
    """How often the ``q`` band holds the true joint, over raw ``(W, observed + H, D)`` windows:
    the fraction of (window, frame, joint) errors at most the band, over the joints whose band is
    not zero (the root and the joints fixed to it are exact in the root frame), and its standard
    error with the windows as the independent units (frames and joints of one window are not)."""
    if fc.bands is None or q not in fc.bands.quantiles:
        raise UserError(f"{fc.source}: no {q:g} error band")
    errors = joint_errors(fc, windows, observed)
    band = fc.error_bands(errors.shape[1])[q]
    moving = (band > 0).any(axis=0)
    band, errors = band[:, moving], errors[:, :, moving]
    known = ~np.isnan(band)
    per_window = (errors <= band)[:, known].mean(axis=1)
    se = per_window.std(ddof=1) / np.sqrt(len(per_window)) if len(per_window) > 1 else math.nan
    return {"coverage": float(per_window.mean()), "se": float(se), "windows": len(per_window),
            "cells": int(known.sum()) * len(per_window)}  # fmt: skip


def write(run_dir: str | Path, document: dict) -> Path:
    """``run_dir/bands.json``, atomically, with its digest (as :func:`write_json`), one line per
    band row so that the file stays small and readable."""
    path = Path(run_dir) / BANDS_FILE
    record = {**document, DIGEST_KEY: digest(json.loads(json.dumps(document)))}
    text = json.dumps(record, indent=2, sort_keys=True)
    text = re.sub(
        r"\[\s+([^\[\]{}]*?)\s+\]", lambda m: "[" + re.sub(r",\s+", ", ", m[1]) + "]", text
    )
    write_atomic(path, (text + "\n").encode())
    return path


def load(run_dir: str | Path, fc: Forecaster, which: str = "best") -> Bands | None:
    """The bands shipped in ``run_dir`` for ``fc`` (None when there are none, or ``which`` is
    not ``best``: they describe the best weights only); a malformed file, or one for other
    weights or another skeleton, is a :class:`CheckpointError`."""
    path = Path(run_dir) / BANDS_FILE
    if which != "best" or not path.is_file():
        return None
    doc = read_json(path)
    try:
        if doc["format"] != FORMAT or int(doc["format_version"]) > FORMAT_VERSION:
            raise ValueError(f"not a version <= {FORMAT_VERSION} {FORMAT} file")
        quantiles = tuple(float(q) for q in doc["quantiles"])
        values = np.array([doc["bands"][str(q)] for q in quantiles], dtype=np.float64)
        J = fc.skeleton.num_joints
        if values.ndim != 3 or values.shape[2] != J or values.shape[1] < 1:
            raise ValueError(f"bands of shape {values.shape}, expected (Q, H, {J})")
        if list(doc["joints"]) != list(fc.skeleton.joint_names):
            raise ValueError("its joints are not the checkpoint skeleton's")
        if float(doc["fps"]) != fc.fps:
            raise ValueError(f"made at {doc['fps']} fps, the checkpoint runs at {fc.fps}")
        if not (all(0 < q < 1 for q in quantiles) and list(quantiles) == sorted(set(quantiles))):
            raise ValueError(f"quantiles {list(quantiles)} are not increasing in (0, 1)")
        if not np.all(np.isfinite(values)) or np.any(values < 0):
            raise ValueError("bands must be finite and non-negative")
        if np.any(np.diff(values, axis=0) < 0):
            raise ValueError("a higher quantile's band is below a lower one's")
        weights = Path(run_dir) / "best.pt"
        if weights.is_file() and doc["weights_sha256"] != weights_digest(weights):
            raise ValueError(
                f"made for other weights than {weights.name}; recompute with "
                f"'hmrsim bands --run {run_dir}'"
            )
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{path}: invalid error bands ({exc})") from None
    return Bands(quantiles, values, str(doc.get("units", "")))
