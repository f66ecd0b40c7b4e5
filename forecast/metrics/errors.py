"""Forecast errors at the protocol's horizons: the Euler-angle error of the literature, its form on
Lie rotation parameters, and the mean joint error."""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence

import numpy as np

from forecast.metrics.checks import (
    STD_THRESHOLD,
    channel_mask,
    check_pair,
)
from forecast.metrics.rotations import MARTINEZ_EPS, expmap_frames_to_euler

#: Reported horizons of the H3.6M / CMU angle protocol (Martinez et al. 2017, Table 1), in ms.
DEFAULT_HORIZONS_MS: tuple[int, ...] = (80, 160, 320, 400, 560, 640, 720, 1000)


def _window_l2(pred: np.ndarray, gt: np.ndarray, threshold: float) -> np.ndarray:
    """Per window, per frame L2 over the channels whose gt std over the window is > threshold;
    mean over windows. ``pred``, ``gt``: ``(W, T, K)``; returns ``(T,)``."""
    use = np.std(gt, axis=1) > threshold  # (W, K), np.std with ddof=0 as in the reference
    sq = np.where(use[:, None, :], (gt - pred) ** 2, 0.0)
    return np.mean(np.sqrt(np.sum(sq, axis=2)), axis=0)


def euler_angle_error(
    pred: np.ndarray,
    gt: np.ndarray,
    *,
    eps: float = MARTINEZ_EPS,
    threshold: float = STD_THRESHOLD,
) -> np.ndarray:
    """Mean angle error (MAE) of the H3.6M / CMU exp-map protocol, per predicted frame.

    Definition (Martinez et al. 2017 ``translate.py``, srnn evaluation; numpy port of S-RNN's
    ``motionGenerationError.m``), for each window ``w``:

    1. convert every joint's exp-map of ``pred[w]`` and ``gt[w]`` to SRNN Euler angles via the
       rotation matrix (:func:`expmap_frames_to_euler`), with the global translation and root
       rotation channels (the first 6 numbers) set to 0 in both;
    2. keep the Euler channels ``c`` whose ground-truth standard deviation over the window's ``T``
       frames is ``> threshold`` (``np.std``, ``ddof=0``; 1e-4);
    3. per frame ``t``: ``e[w, t] = sqrt(sum_c (gt[w, t, c] - pred[w, t, c])^2)``.

    The result is ``mean_w e[w, t]``. The channel selection depends on the window length: the
    reference computes the std over the predicted frames it evaluates (10 or 25), so pass the same
    ``T`` to compare with published numbers (Martinez Table 1: zero-velocity, srnn walking, 80 ms:
    0.39). Pick horizons with :func:`horizon_indices`. With ``T = 1`` no channel varies and the
    error is 0.

    Args:
        pred: predicted frames, unnormalised, ``(W, T, 3 + 3J)``: root position, then ``J``
            exp-maps, the first of which is the root rotation.
        gt: ground-truth frames, same shape.
        eps: axis-normalisation epsilon of :func:`expmap_to_rotmat`; the default is the
            reference's (``MARTINEZ_EPS``), 0 gives exact rotations (differences ~1e-7 rad).
        threshold: std threshold of the channel selection.

    Returns:
        ``(T,)`` error per predicted frame, in radians (sum over channels, not a mean per joint).
    """
    p, g = check_pair(pred, gt, ndim=3)
    if p.shape[2] < 6 or (p.shape[2] - 3) % 3 != 0:
        raise ValueError(
            f"pred and gt: last dimension must be 3 + 3*J with J >= 1, got {p.shape[2]}"
        )
    return _window_l2(
        expmap_frames_to_euler(p, eps=eps), expmap_frames_to_euler(g, eps=eps), threshold
    )


def horizon_indices(
    horizons_ms: Sequence[float] = DEFAULT_HORIZONS_MS,
    fps: float = 25,
    n_frames: int | None = None,
) -> dict[float, int]:
    """Map horizons in milliseconds to 0-based indices of the predicted frames.

    Definition: frame index ``round(ms * fps / 1000) - 1`` (the first predicted frame, index 0,
    lies one frame period after the last observed one), rounding halves up. At 25 fps:
    80 -> 1, 160 -> 3, 320 -> 7, 400 -> 9, 560 -> 13, 640 -> 15, 720 -> 17, 1000 -> 24, the
    columns of Martinez et al. 2017 Table 1.

    Args:
        horizons_ms: horizons in ms (each > 0 and at least one frame period).
        fps: frame rate of the predicted frames.
        n_frames: number of predicted frames; horizons at or beyond it are omitted. ``None``: keep
            all.

    Returns:
        Ordered ``{ms: index}`` for the horizons that fall inside the window.
    """
    if not (isinstance(fps, numbers.Real) and math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps: must be a finite number > 0, got {fps!r}")
    if n_frames is not None and (not isinstance(n_frames, numbers.Integral) or n_frames < 0):
        raise ValueError(f"n_frames: must be a non-negative int or None, got {n_frames!r}")
    out: dict[float, int] = {}
    for ms in horizons_ms:
        if not (isinstance(ms, numbers.Real) and math.isfinite(ms) and ms > 0):
            raise ValueError(f"horizons_ms: every horizon must be a finite number > 0, got {ms!r}")
        index = math.floor(ms * fps / 1000.0 + 0.5) - 1
        if index < 0:
            raise ValueError(
                f"horizons_ms: {ms} ms is shorter than half a frame at {fps} fps (no frame index)"
            )
        if n_frames is None or index < n_frames:
            out[ms] = index
    return out


def lie_angle_error(
    pred: np.ndarray,
    gt: np.ndarray,
    mask: np.ndarray | None = None,
    *,
    threshold: float = STD_THRESHOLD,
) -> np.ndarray:
    """Angle error on Lie rotation parameters (position-derived skeletons: fish, mouse), per frame.

    Definition: for each window ``w`` keep the channels ``c`` (within ``mask``) whose
    ground-truth std over the window's ``T`` frames is ``> threshold`` (``ddof=0``; the same
    selection as :func:`euler_angle_error`, for comparability); per frame
    ``e[w, t] = sqrt(sum_c (gt[w, t, c] - pred[w, t, c])^2)``; return ``mean_w e[w, t]``.

    The paper (Liu, Wu et al., CVPR 2019) reports an MAE for fish and mouse in its Table 2 without
    defining it; this L2-over-channels, mean-over-windows form, applied to the free rotation
    components ``omega`` of the bones (2 per fish/mouse bone: the twist about the bone is fixed at
    0), is hmrsim's choice, mirroring the human protocol. The caller decides whether the root's
    parameters are included (pass them out, or mask them out).

    Args:
        pred: predicted Lie rotation parameters, ``(W, T, K)``, radians.
        gt: ground truth, same shape.
        mask: optional boolean with ``K`` entries (any shape, flattened; e.g. the relevant part of
            a skeleton's DoF mask) choosing the channels that may enter; ``None``: all.
        threshold: std threshold of the channel selection.

    Returns:
        ``(T,)`` error per frame, radians.
    """
    p, g = check_pair(pred, gt, ndim=3)
    if mask is not None:
        m = channel_mask("mask", mask, p.shape[2])
        p, g = p[:, :, m], g[:, :, m]
    return _window_l2(p, g, threshold)


def joint_error(
    pred_pos: np.ndarray, gt_pos: np.ndarray, joints: Sequence[int] | None = None
) -> np.ndarray:
    """Mean joint error (MJE / MPJPE) per frame.

    Definition: ``e[t] = mean over windows w and chosen joints j of ||pred[w,t,j] - gt[w,t,j]||_2``.
    Positions are used as given (no alignment); hmrsim computes them by forward kinematics with the
    root fixed. The unit is the data's (mm for H3.6M); the caller must state which joints are
    averaged whenever a number is reported.

    Args:
        pred_pos: predicted joint positions, ``(W, T, J, 3)``.
        gt_pos: ground-truth positions, same shape.
        joints: indices of the joints to average (no duplicates); ``None``: all ``J``.

    Returns:
        ``(T,)`` mean Euclidean distance per frame.
    """
    p, g = check_pair(pred_pos, gt_pos, ndim=4, names=("pred_pos", "gt_pos"))
    if p.shape[3] != 3:
        raise ValueError(f"pred_pos and gt_pos: last dimension must be 3, got {p.shape[3]}")
    n_joints = p.shape[2]
    if joints is not None:
        idx = np.asarray(joints)
        if idx.ndim != 1 or idx.size == 0:
            raise ValueError(f"joints: must be a non-empty 1-D list of indices, got {joints!r}")
        if not np.issubdtype(idx.dtype, np.integer):
            raise ValueError(f"joints: indices must be integers, got dtype {idx.dtype}")
        if idx.min() < 0 or idx.max() >= n_joints:
            raise ValueError(f"joints: indices must lie in [0, {n_joints}), got {idx.tolist()}")
        if np.unique(idx).size != idx.size:
            raise ValueError(f"joints: indices repeat, got {idx.tolist()}")
        p, g = p[:, :, idx], g[:, :, idx]
    return np.mean(np.linalg.norm(p - g, axis=-1), axis=(0, 2))
