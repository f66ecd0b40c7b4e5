"""Input checks shared by the metrics: every array is float64, of the expected shape, non-empty
and finite, or a ``ValueError`` names the argument and the problem."""

from __future__ import annotations

import numpy as np

#: Channels whose ground-truth standard deviation over a window is not above this are left out of
#: the angle errors (Martinez et al. 2017 ``translate.py``: ``np.std(gt_i, 0) > 1e-4``).
STD_THRESHOLD: float = 1e-4


def as_float_array(name: str, x: object) -> np.ndarray:
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: cannot be read as a float64 array ({exc})") from exc
    return arr


def check_array(
    name: str,
    x: object,
    ndim: int | None = None,
    last: tuple[int, ...] | None = None,
    min_ndim: int | None = None,
) -> np.ndarray:
    """Convert ``x`` to float64 and check rank, trailing dimensions, emptiness and finiteness."""
    arr = as_float_array(name, x)
    if ndim is not None and arr.ndim != ndim:
        raise ValueError(f"{name}: expected {ndim} dimensions, got shape {arr.shape}")
    if min_ndim is not None and arr.ndim < min_ndim:
        raise ValueError(f"{name}: expected at least {min_ndim} dimensions, got shape {arr.shape}")
    if last is not None and tuple(arr.shape[arr.ndim - len(last) :]) != last:
        want = "(..., " + ", ".join(str(s) for s in last) + ")"
        raise ValueError(f"{name}: expected shape {want}, got {arr.shape}")
    if arr.size == 0:
        raise ValueError(f"{name}: is empty (shape {arr.shape})")
    if not np.all(np.isfinite(arr)):
        bad = int(np.count_nonzero(~np.isfinite(arr)))
        raise ValueError(f"{name}: contains NaN or inf ({bad} of {arr.size} values)")
    return arr


def check_pair(
    pred: object, gt: object, ndim: int, names: tuple[str, str] = ("pred", "gt")
) -> tuple[np.ndarray, np.ndarray]:
    p = check_array(names[0], pred, ndim=ndim)
    g = check_array(names[1], gt, ndim=ndim)
    if p.shape != g.shape:
        raise ValueError(
            f"{names[0]} and {names[1]}: shapes differ ({names[0]} {p.shape}, {names[1]} {g.shape})"
        )
    return p, g


def channel_mask(name: str, mask: object, k: int) -> np.ndarray:
    arr = np.asarray(mask)
    if arr.size != k:
        raise ValueError(f"{name}: must have {k} entries (one per channel), got shape {arr.shape}")
    if arr.dtype != np.bool_:
        if not np.all(np.isin(arr, (0, 1))):
            raise ValueError(f"{name}: must be boolean (or 0/1), got dtype {arr.dtype}")
        arr = arr.astype(bool)
    return arr.reshape(k)
