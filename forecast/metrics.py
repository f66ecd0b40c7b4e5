"""Evaluation metrics: angle and joint errors, long-horizon spectral metrics (numpy, float64).

Every function validates its inputs (shape, finiteness) and raises ``ValueError`` naming the
argument and the problem. Shapes follow one convention:

* windows of forecasts: ``(W, T, D)`` (``W`` windows, ``T`` predicted frames, ``D`` channels);
  joint positions ``(W, T, J, 3)``;
* sets of sequences for spectral metrics: ``(N, T, D)`` (``N`` sequences, ``T`` frames, ``D``
  features).

Sources
-------
* Martinez, Black, Romero, "On human motion prediction using recurrent neural networks", CVPR 2017,
  code ``una-dinosauria/human-motion-prediction``: ``src/data_utils.py`` (``expmap2rotmat``,
  ``rotmat2euler``) and ``src/translate.py`` (srnn evaluation). These are numpy ports of the
  MATLAB code of Jain et al., "Structural-RNN", CVPR 2016 (``motionGenerationError.m``).
* Gopalakrishnan, Mali, Kifer, Giles, Ororbia, "A neural temporal model for human motion
  prediction", CVPR 2019, code ``cr7anand/neural_temporal_models``: ``metrics.py``
  (``compute_metrics``, NPSS).
* Hernandez, Gall, Moreno-Noguer, "Human motion prediction via spatio-temporal inpainting",
  ICCV 2019 (power-spectrum entropy and KL divergence), in the numpy form that Aksan et al. (3DV
  2021, ``eth-ait/motion-transformer``, ``metrics/distribution_metrics.py``) published from it.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Sequence
from typing import Literal

import numpy as np

__all__ = [
    "DEFAULT_HORIZONS_MS",
    "MARTINEZ_EPS",
    "STD_THRESHOLD",
    "SPECTRUM_EPS",
    "expmap_to_rotmat",
    "rotmat_to_euler_srnn",
    "expmap_frames_to_euler",
    "euler_angle_error",
    "horizon_indices",
    "lie_angle_error",
    "joint_error",
    "varying_channels",
    "power_spectrum",
    "npss",
    "ps_entropy",
    "ps_kl",
    "ps_kl_symmetric",
    "per_second",
    "versus_ground_truth",
]

#: Reported horizons of the H3.6M / CMU angle protocol (Martinez et al. 2017, Table 1), in ms.
DEFAULT_HORIZONS_MS: tuple[int, ...] = (80, 160, 320, 400, 560, 640, 720, 1000)

#: The ``np.finfo(np.float32).eps`` that Martinez et al.'s ``expmap2rotmat`` adds to the angle
#: before dividing the exp-map by it (``r / (theta + eps)``).
MARTINEZ_EPS: float = float(np.finfo(np.float32).eps)

#: Channels whose ground-truth standard deviation over a window is not above this are left out of
#: the angle errors (Martinez et al. 2017 ``translate.py``: ``np.std(gt_i, 0) > 1e-4``).
STD_THRESHOLD: float = 1e-4

#: Added to every frequency bin of the pooled power before normalising, in the power-spectrum
#: entropy and KL divergence (the ``+ 1e-8`` of the published implementation).
SPECTRUM_EPS: float = 1e-8


# --------------------------------------------------------------------------- validation


def _as_float_array(name: str, x: object) -> np.ndarray:
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: cannot be read as a float64 array ({exc})") from exc
    return arr


def _check(
    name: str,
    x: object,
    ndim: int | None = None,
    last: tuple[int, ...] | None = None,
    min_ndim: int | None = None,
) -> np.ndarray:
    """Convert ``x`` to float64 and check rank, trailing dimensions, emptiness and finiteness."""
    arr = _as_float_array(name, x)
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


def _check_pair(
    pred: object, gt: object, ndim: int, names: tuple[str, str] = ("pred", "gt")
) -> tuple[np.ndarray, np.ndarray]:
    p = _check(names[0], pred, ndim=ndim)
    g = _check(names[1], gt, ndim=ndim)
    if p.shape != g.shape:
        raise ValueError(
            f"{names[0]} and {names[1]}: shapes differ ({names[0]} {p.shape}, {names[1]} {g.shape})"
        )
    return p, g


# --------------------------------------------------------------------------- rotations


def expmap_to_rotmat(r: np.ndarray, *, eps: float = 0.0) -> np.ndarray:
    """Rotation matrices of exponential-map (rotation-vector) rotations, batched.

    Definition (Rodrigues' formula, Martinez et al. 2017 ``data_utils.expmap2rotmat``)::

        theta = |r|,  k = r / (theta + eps)
        K = hat(k) = [[0, -k3, k2], [k3, 0, -k1], [-k2, k1, 0]]
        R = I + sin(theta) K + (1 - cos(theta)) K @ K

    With the default ``eps = 0`` the axis is exactly unit and ``R`` is the exact rotation
    (``scipy.spatial.transform.Rotation.from_rotvec``); ``r = 0`` gives ``I``. The reference code
    uses ``eps = np.finfo(np.float32).eps`` (:data:`MARTINEZ_EPS`), which changes ``R`` by at most
    about 1.2e-7 (absolute); pass ``eps=MARTINEZ_EPS`` to reproduce it bit for bit.

    Args:
        r: exp-maps, shape ``(..., 3)``, radians.
        eps: added to ``theta`` before normalising the axis (``>= 0``).

    Returns:
        ``(..., 3, 3)`` matrices acting on column vectors.
    """
    r = _check("r", r, last=(3,), min_ndim=1)
    if not (math.isfinite(eps) and eps >= 0.0):
        raise ValueError(f"eps: must be a finite number >= 0, got {eps}")
    theta = np.linalg.norm(r, axis=-1)
    denom = theta + eps
    safe = np.where(denom > 0.0, denom, 1.0)
    k = np.where((denom > 0.0)[..., None], r / safe[..., None], 0.0)
    zero = np.zeros_like(theta)
    K = np.stack(
        [
            np.stack([zero, -k[..., 2], k[..., 1]], axis=-1),
            np.stack([k[..., 2], zero, -k[..., 0]], axis=-1),
            np.stack([-k[..., 1], k[..., 0], zero], axis=-1),
        ],
        axis=-2,
    )
    s = np.sin(theta)[..., None, None]
    c = (1.0 - np.cos(theta))[..., None, None]
    return np.eye(3) + s * K + c * (K @ K)


def rotmat_to_euler_srnn(R: np.ndarray) -> np.ndarray:
    """Euler angles ``[E1, E2, E3]`` of rotation matrices in the SRNN convention, batched.

    Definition (Martinez et al. 2017 ``data_utils.rotmat2euler``, from the S-RNN MATLAB code)::

        if R[0,2] == 1 or R[0,2] == -1:            # gimbal lock
            E3 = 0;  dlta = atan2(R[0,1], R[0,2])
            R[0,2] == -1:  E2 = +pi/2, E1 = E3 + dlta
            R[0,2] == +1:  E2 = -pi/2, E1 = -E3 + dlta
        else:
            E2 = -asin(R[0,2])
            E1 = atan2(R[1,2] / cos E2, R[2,2] / cos E2)
            E3 = atan2(R[0,1] / cos E2, R[0,0] / cos E2)

    Away from gimbal lock this inverts ``R = Rx(-E1) @ Ry(-E2) @ Rz(-E3)``, i.e.
    ``R.T = Rz(E3) @ Ry(E2) @ Rx(E1)`` (``Rotation.from_euler("XYZ", [-E1, -E2, -E3])``), with
    ``E2`` in ``(-pi/2, pi/2)`` and ``E1, E3`` in ``(-pi, pi]``.

    Copied as published, including two properties worth knowing: the gimbal branch is taken only
    on exact equality, and there ``dlta`` reads ``R[0,1]``, which is 0 for every rotation with
    ``R[0,2] = +-1``, so ``E1`` is 0 or +-pi whatever the rotation (the angles then do not rebuild
    ``R``). One deliberate deviation: ``R[0,2]`` is clipped to ``[-1, 1]`` first, so a value
    that rounding pushed past +-1 (where the reference returns NaN from ``asin``) takes the gimbal
    branch.

    Args:
        R: rotation matrices, shape ``(..., 3, 3)``.

    Returns:
        ``(..., 3)`` angles ``[E1, E2, E3]`` in radians.
    """
    R = _check("R", R, last=(3, 3), min_ndim=2)
    r02 = np.clip(R[..., 0, 2], -1.0, 1.0)
    lock_neg = r02 == -1.0
    lock_pos = r02 == 1.0
    lock = lock_neg | lock_pos

    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        e2 = -np.arcsin(r02)
        c2 = np.cos(e2)
        e1 = np.arctan2(R[..., 1, 2] / c2, R[..., 2, 2] / c2)
        e3 = np.arctan2(R[..., 0, 1] / c2, R[..., 0, 0] / c2)

    dlta = np.arctan2(R[..., 0, 1], r02)
    e3 = np.where(lock, 0.0, e3)
    e2 = np.where(lock_neg, np.pi / 2, np.where(lock_pos, -np.pi / 2, e2))
    e1 = np.where(lock, 0.0 + dlta, e1)  # E3 + dlta and -E3 + dlta with E3 = 0
    return np.stack([e1, e2, e3], axis=-1)


def expmap_frames_to_euler(frames: np.ndarray, *, eps: float = MARTINEZ_EPS) -> np.ndarray:
    """Convert exp-map frames ``(..., 3 + 3J)`` to SRNN Euler channels, root channels zeroed.

    Every joint's exp-map triplet (channels ``3 + 3j .. 5 + 3j``) goes through
    :func:`expmap_to_rotmat` (with the reference's ``eps`` by default) and
    :func:`rotmat_to_euler_srnn`; then the global translation and root rotation (the first 6
    channels) are set to 0, as in Martinez et al. 2017 ``translate.py`` and Gopalakrishnan et al.
    2019 ``metrics.py`` (S-RNN issue #6: the global translation and rotation are not evaluated).

    Args:
        frames: unnormalised frames, shape ``(..., 3 + 3J)`` with ``J >= 1`` (H3.6M: 99, CMU: 117).
        eps: passed to :func:`expmap_to_rotmat`.

    Returns:
        Array of the same shape: zeros in channels 0..5, Euler angles ``[E1, E2, E3]`` per joint.
    """
    frames = _check("frames", frames, min_ndim=1)
    d = frames.shape[-1]
    if d < 6 or (d - 3) % 3 != 0:
        raise ValueError(
            f"frames: last dimension must be 3 + 3*J with J >= 1 (root position then exp-maps), "
            f"got {d}"
        )
    joints = frames[..., 3:].reshape(*frames.shape[:-1], (d - 3) // 3, 3)
    euler = rotmat_to_euler_srnn(expmap_to_rotmat(joints, eps=eps))
    out = np.empty_like(frames)
    out[..., :3] = 0.0
    out[..., 3:] = euler.reshape(*frames.shape[:-1], d - 3)
    out[..., 3:6] = 0.0
    return out


# --------------------------------------------------------------------------- angle errors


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
    p, g = _check_pair(pred, gt, ndim=3)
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


def _channel_mask(name: str, mask: object, k: int) -> np.ndarray:
    arr = np.asarray(mask)
    if arr.size != k:
        raise ValueError(f"{name}: must have {k} entries (one per channel), got shape {arr.shape}")
    if arr.dtype != np.bool_:
        if not np.all(np.isin(arr, (0, 1))):
            raise ValueError(f"{name}: must be boolean (or 0/1), got dtype {arr.dtype}")
        arr = arr.astype(bool)
    return arr.reshape(k)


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
    p, g = _check_pair(pred, gt, ndim=3)
    if mask is not None:
        m = _channel_mask("mask", mask, p.shape[2])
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
    p, g = _check_pair(pred_pos, gt_pos, ndim=4, names=("pred_pos", "gt_pos"))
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


# --------------------------------------------------------------------------- spectra


def varying_channels(x: np.ndarray, threshold: float = STD_THRESHOLD) -> np.ndarray:
    """Boolean ``(D,)``: features that move over time within the sequences.

    Definition: ``sqrt(mean_n var_t x[n, :, d]) > threshold`` (``ddof=0``), i.e. the root mean
    within-sequence variance over time; differences between sequences that are each constant do
    not count (they carry no spectrum once the mean is removed). The threshold is the angle
    protocol's 1e-4.

    Args:
        x: sequences ``(N, T, D)``.
        threshold: std threshold.
    """
    x = _check("x", x, ndim=3)
    return _varying(x, threshold)


def _varying(x: np.ndarray, threshold: float = STD_THRESHOLD) -> np.ndarray:
    return np.sqrt(np.mean(np.var(x, axis=1), axis=0)) > threshold


def _raw_power(x: np.ndarray, remove_mean: bool, onesided: bool) -> np.ndarray:
    """Unnormalised power ``(N, F, D)`` over time; exactly 0 for a feature constant in a sequence
    (with ``remove_mean``) or all zero (without). One-sided: interior bins doubled."""
    if remove_mean:
        constant = np.ptp(x, axis=1, keepdims=True) == 0.0
        x = np.where(constant, 0.0, x - np.mean(x, axis=1, keepdims=True))
    if onesided:
        power = np.abs(np.fft.rfft(x, axis=1)) ** 2
        t = x.shape[1]
        last = power.shape[1] if t % 2 else power.shape[1] - 1  # Nyquist bin is not doubled
        power[:, 1:last] *= 2.0
    else:
        power = np.abs(np.fft.fft(x, axis=1)) ** 2
    return power


def power_spectrum(x: np.ndarray, *, remove_mean: bool = True, onesided: bool = True) -> np.ndarray:
    """Normalised power spectrum per sequence and feature.

    Definition: ``y = x - mean_t x`` (if ``remove_mean``); ``P[n, f, d] = |rfft_t y[n, :, d]|^2``
    with the interior bins (all but DC and, for even ``T``, Nyquist) doubled, the one-sided
    periodogram convention, so that ``P[f] / sum_f P`` is the fraction of the signal's variance
    at frequency ``f / T`` cycles per frame (Parseval); then normalised to sum 1 over ``f``.
    ``onesided=False`` uses the full ``fft`` (``T`` bins, no doubling).

    A feature with no power in a sequence (constant there when the mean is removed, all zero
    otherwise) has no spectrum: it is **excluded**, its column is NaN, so that any use of it is
    visible rather than silently uniform.

    Args:
        x: sequences ``(N, T, D)``, ``T >= 2``.
        remove_mean: subtract each sequence's per-feature mean first.
        onesided: ``rfft`` (``T // 2 + 1`` bins) rather than ``fft`` (``T`` bins).

    Returns:
        ``(N, F, D)`` spectra summing to 1 over axis 1 (NaN for excluded features).
    """
    x = _check("x", x, ndim=3)
    if x.shape[1] < 2:
        raise ValueError(f"x: needs at least 2 frames, got shape {x.shape}")
    power = _raw_power(x, remove_mean, onesided)
    total = power.sum(axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(total > 0.0, power / np.where(total > 0.0, total, 1.0), np.nan)


def npss(
    pred: np.ndarray,
    gt: np.ndarray,
    *,
    weighting: Literal["pooled", "per_sequence"] = "pooled",
    reference_real_part: bool = False,
) -> float:
    """Normalized Power Spectrum Similarity (Gopalakrishnan et al., CVPR 2019). Lower is better.

    Definition, following the authors' reference implementation (``metrics.py``,
    ``compute_metrics``) for every sequence ``s`` and feature ``d``:

    1. ``P = |fft_t x[s, :, d]|^2`` over all ``T`` bins in numpy order (full FFT, mean not
       removed), for gt and pred;
    2. normalise each to sum 1 over frequency; a spectrum with zero total power stays all zero;
    3. ``emd[s, d] = sum_f |cumsum(P_pred)[f] - cumsum(P_gt)[f]|`` (L1 distance of the cumulative
       spectra, the 1-D earth mover's distance);
    4. weight ``w[s, d]`` = total gt power of ``(s, d)``;
       ``npss = sum_{s,d} w emd / sum_{s,d} w`` (``np.average(emd, weights=w)``: one pooled weighted
       mean over sequences and features, so sequences with more gt power weigh more).

    ``weighting="per_sequence"`` instead takes, per sequence, the gt-power-weighted mean over
    features and then the plain mean over sequences (sequences without gt power are skipped).

    Deviation from the reference: its FFT coefficients are stored in a real array, which silently
    drops their imaginary parts (numpy ``ComplexWarning``), so its "power" is ``Re(F)^2``; hmrsim
    uses ``|F|^2``, the power spectrum the paper defines (later ports, e.g. ``jutanke/mocap``,
    made the same fix). ``reference_real_part=True`` reproduces the published code exactly.

    The features are whatever the caller passes; the published H3.6M numbers use the Euler
    channels of :func:`expmap_frames_to_euler` (root channels zeroed, so they carry no weight).

    Args:
        pred: predicted sequences ``(N, T, D)``, ``T >= 2``.
        gt: ground-truth sequences, same shape.
        weighting: ``"pooled"`` (reference) or ``"per_sequence"``.
        reference_real_part: use ``Re(fft)^2`` as the reference code does.

    Returns:
        The NPSS (a float >= 0).
    """
    p, g = _check_pair(pred, gt, ndim=3)
    if p.shape[1] < 2:
        raise ValueError(f"pred and gt: need at least 2 frames, got shape {p.shape}")
    if weighting not in ("pooled", "per_sequence"):
        raise ValueError(f"weighting: must be 'pooled' or 'per_sequence', got {weighting!r}")

    def spectrum(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        coeffs = np.fft.fft(x, axis=1)
        power = np.real(coeffs) ** 2 if reference_real_part else np.abs(coeffs) ** 2
        total = power.sum(axis=1)  # (N, D)
        norm = (
            np.where(total[:, None, :] != 0.0, power, 0.0)
            / np.where(total != 0.0, total, 1.0)[:, None, :]
        )
        return norm, total

    gt_norm, gt_total = spectrum(g)
    pred_norm, _ = spectrum(p)
    emd = np.sum(np.abs(np.cumsum(pred_norm, axis=1) - np.cumsum(gt_norm, axis=1)), axis=1)
    if weighting == "pooled":
        if not np.any(gt_total > 0.0):
            raise ValueError("gt: has no power in any sequence and feature (all zero)")
        return float(np.sum(gt_total * emd) / np.sum(gt_total))
    seq_total = gt_total.sum(axis=1)
    keep = seq_total > 0.0
    if not np.any(keep):
        raise ValueError("gt: has no power in any sequence and feature (all zero)")
    per_seq = np.sum(gt_total[keep] * emd[keep], axis=1) / seq_total[keep]
    return float(np.mean(per_seq))


def _resolve_channels(name: str, channels: object, d: int) -> np.ndarray:
    arr = np.asarray(channels)
    if arr.dtype == np.bool_:
        return _channel_mask(name, arr, d)
    if arr.ndim != 1 or not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"{name}: must be a boolean mask of {d} entries or a 1-D index list")
    if arr.size and (arr.min() < 0 or arr.max() >= d):
        raise ValueError(f"{name}: indices must lie in [0, {d}), got {arr.tolist()}")
    out = np.zeros(d, dtype=bool)
    out[arr] = True
    return out


def _set_spectrum(
    x: np.ndarray, use: np.ndarray, eps: float, remove_mean: bool, onesided: bool
) -> np.ndarray:
    """Hernandez et al. set spectrum ``(F, D_used)``: raw power summed over sequences, + eps per
    bin, normalised to sum 1 over frequency."""
    pooled = _raw_power(x[:, :, use], remove_mean, onesided).sum(axis=0) + eps
    return pooled / pooled.sum(axis=0, keepdims=True)


def _check_spectral_options(eps: float, x_shape: tuple[int, ...], name: str) -> None:
    if not (math.isfinite(eps) and eps > 0.0):
        raise ValueError(f"eps: must be a finite number > 0, got {eps}")
    if x_shape[1] < 2:
        raise ValueError(f"{name}: needs at least 2 frames, got shape {x_shape}")


def ps_entropy(
    x: np.ndarray,
    *,
    channels: np.ndarray | Sequence[int] | None = None,
    eps: float = SPECTRUM_EPS,
    remove_mean: bool = True,
    onesided: bool = True,
) -> float:
    """Power-spectrum entropy of a set of sequences (Hernandez et al., ICCV 2019), in nats.

    Definition: per feature ``d``, the set spectrum ``S_d = normalise(sum_n P[n, :, d] + eps)``
    where ``P`` is the power of :func:`power_spectrum` before normalisation (so the spectrum is
    averaged over the set, each sequence weighted by its power, as in the published
    implementation); ``H_d = -sum_f S_d[f] log S_d[f]``; the result is the mean of ``H_d`` over
    the features used. The ``eps = 1e-8`` per bin (absolute, same units as the power) is the
    published one and keeps ``log`` finite.

    Features used: ``channels`` if given, else those that move over time, root mean
    within-sequence std ``> 1e-4`` (:func:`varying_channels`). To compare the entropy of
    forecasts with that of ground truth, pass the same ``channels`` to both. With no feature to
    use, returns NaN.

    Differences from the published implementation (full ``fft``, mean kept, whole joints dropped
    when any coordinate has pooled std < 1e-4): by default the mean is removed (a pose offset is
    not motion) and the one-sided spectrum is used; ``remove_mean=False, onesided=False``
    restores their spectrum (their joint-wise feature selection is not reproduced).

    Args:
        x: sequences ``(N, T, D)``, ``T >= 2``.
        channels: boolean mask ``(D,)`` or index list of features to use.
        eps: added to every bin of the pooled power (> 0).
        remove_mean: subtract each sequence's per-feature mean first.
        onesided: one-sided (``rfft``) rather than full spectrum.

    Returns:
        Mean entropy over features, nats (``log`` of the number of bins at most).
    """
    x = _check("x", x, ndim=3)
    _check_spectral_options(eps, x.shape, "x")
    if channels is None:
        use = _varying(x)
    else:
        use = _resolve_channels("channels", channels, x.shape[2])
    if not np.any(use):
        return float("nan")
    s = _set_spectrum(x, use, eps, remove_mean, onesided)
    return float(np.mean(-np.sum(s * np.log(s), axis=0)))


def ps_kl(
    p: np.ndarray,
    q: np.ndarray,
    *,
    channels: np.ndarray | Sequence[int] | None = None,
    eps: float = SPECTRUM_EPS,
    remove_mean: bool = True,
    onesided: bool = True,
) -> float:
    """KL divergence ``KL(p || q)`` between the power spectra of two sets (Hernandez et al. 2019).

    Definition: per feature ``d``, the set spectra ``S^p_d`` and ``S^q_d`` of :func:`ps_entropy`
    (power summed over each set's sequences, ``+ eps`` per bin, normalised);
    ``KL_d = sum_f S^p_d[f] log(S^p_d[f] / S^q_d[f])``; the result is the mean of ``KL_d`` over the
    features used, in nats. Usually ``p`` = forecasts and ``q`` = ground truth, or the reverse
    (report both; see :func:`ps_kl_symmetric`). The two sets may differ in ``N`` but not in ``T``
    or ``D``.

    Features used: ``channels`` if given, else those that move over time
    (:func:`varying_channels`) in **either** set, so a forecast that freezes a moving feature is
    penalised rather than dropped; NaN when there is none. The ``eps`` keeps the ratio finite;
    its size relative to the power sets how hard an empty bin of ``q`` is penalised.

    Args:
        p: sequences ``(N_p, T, D)``.
        q: sequences ``(N_q, T, D)``.
        channels: boolean mask ``(D,)`` or index list of features to use.
        eps: added to every bin of the pooled power (> 0).
        remove_mean: subtract each sequence's per-feature mean first.
        onesided: one-sided (``rfft``) rather than full spectrum.

    Returns:
        Mean KL divergence over features, nats (>= 0).
    """
    a = _check("p", p, ndim=3)
    b = _check("q", q, ndim=3)
    if a.shape[1:] != b.shape[1:]:
        raise ValueError(f"p and q: frames and features must match (p {a.shape}, q {b.shape})")
    _check_spectral_options(eps, a.shape, "p")
    if channels is None:
        use = _varying(a) | _varying(b)
    else:
        use = _resolve_channels("channels", channels, a.shape[2])
    if not np.any(use):
        return float("nan")
    sp = _set_spectrum(a, use, eps, remove_mean, onesided)
    sq = _set_spectrum(b, use, eps, remove_mean, onesided)
    return float(np.mean(np.sum(sp * np.log(sp / sq), axis=0)))


def ps_kl_symmetric(
    p: np.ndarray,
    q: np.ndarray,
    **kwargs: object,
) -> tuple[float, float]:
    """Both directions ``(KL(p || q), KL(q || p))`` of :func:`ps_kl`, with the same channels.

    Keyword arguments are passed to :func:`ps_kl`. Hernandez et al. report both directions; their
    sum or mean is the symmetrised divergence.
    """
    return ps_kl(p, q, **kwargs), ps_kl(q, p, **kwargs)  # type: ignore[arg-type]


def per_second(
    metric_fn: Callable[..., float],
    pred: np.ndarray,
    gt: np.ndarray | None,
    fps: int,
    **kwargs: object,
) -> list[float]:
    """Evaluate a spectral metric over consecutive 1-second blocks (e.g. of a 50 s rollout).

    Definition: block ``k`` holds frames ``k*fps .. (k+1)*fps - 1`` of every sequence; the result
    is ``[metric_fn(pred[:, block_k], gt[:, block_k], **kwargs) for k]`` (or
    ``metric_fn(pred[:, block_k], **kwargs)`` when ``gt`` is None, for :func:`ps_entropy`). A
    trailing partial block (``T % fps`` frames) is left out.

    Args:
        metric_fn: e.g. :func:`npss`, :func:`ps_kl`, :func:`ps_entropy`.
        pred: sequences ``(N, T, D)``.
        gt: sequences with the same ``T`` and ``D`` (``N`` may differ for :func:`ps_kl`), or None.
        fps: frames per second, an int >= 2 (the block length).
        **kwargs: passed to ``metric_fn``.

    Returns:
        One value per complete second.
    """
    if not callable(metric_fn):
        raise ValueError(f"metric_fn: must be callable, got {metric_fn!r}")
    if isinstance(fps, bool) or not isinstance(fps, int | np.integer) or fps < 2:
        raise ValueError(f"fps: must be an int >= 2 (frames per block), got {fps!r}")
    x = _check("pred", pred, ndim=3)
    y = None
    if gt is not None:
        y = _check("gt", gt, ndim=3)
        if y.shape[1:] != x.shape[1:]:
            raise ValueError(
                f"pred and gt: frames and features must match (pred {x.shape}, gt {y.shape})"
            )
    n_blocks = x.shape[1] // fps
    if n_blocks == 0:
        raise ValueError(f"pred: shorter than one second ({x.shape[1]} frames at {fps} fps)")
    out = []
    for k in range(n_blocks):
        sl = slice(k * fps, (k + 1) * fps)
        if y is None:
            out.append(float(metric_fn(x[:, sl], **kwargs)))
        else:
            out.append(float(metric_fn(x[:, sl], y[:, sl], **kwargs)))
    return out


def versus_ground_truth(pred: np.ndarray, gt: np.ndarray, fps: int) -> dict[str, object]:
    """Spectral comparison of one long forecast with the recording it forecasts, second by second.

    For each complete second both cover (blocks of ``fps`` frames of ``pred, gt``, ``(T, D)``
    each, as in :func:`per_second`): :func:`npss`, :func:`ps_kl` both ways and :func:`ps_entropy`
    of each, and the mean of each over the seconds (NaN-skipping). Per second rather than over
    the whole span because these values grow with the number of frequency bins, so only
    same-length blocks compare (one second: the literature's long-horizon unit). The spectral
    sets hold this one sequence, so the values are noisier than set-level figures over many test
    windows. The same features serve every metric and second: those that move in either
    sequence over the span (:func:`varying_channels`). A second in which the ground truth has no
    power at all has NaN for NPSS.

    Returns:
        ``{"seconds": n, "features": d, "mean": {metric: float}, "per_second": {metric: [n]}}``
        with metrics ``npss``, ``ps_kl_pred_gt``, ``ps_kl_gt_pred``, ``ps_entropy_pred``,
        ``ps_entropy_gt``.
    """
    p = _check("pred", pred, ndim=2)
    g = _check("gt", gt, ndim=2)
    if isinstance(fps, bool) or not isinstance(fps, int | np.integer) or fps < 2:
        raise ValueError(f"fps: must be an int >= 2 (frames per block), got {fps!r}")
    if p.shape[1] != g.shape[1]:
        raise ValueError(f"pred and gt: features must match (pred {p.shape}, gt {g.shape})")
    frames = min(len(p), len(g)) // fps * fps
    if frames == 0:
        raise ValueError(f"gt: shorter than one second ({len(g)} frames at {fps} fps)")
    p, g = p[None, :frames], g[None, :frames]
    use = _varying(p) | _varying(g)

    def safe_npss(a: np.ndarray, b: np.ndarray) -> float:
        try:
            return npss(a[..., use], b[..., use])
        except ValueError:  # no ground-truth power in this block, or no feature moves
            return float("nan")

    metric_fns: dict[str, Callable[[np.ndarray, np.ndarray], float]] = {
        "npss": safe_npss,
        "ps_kl_pred_gt": lambda a, b: ps_kl(a, b, channels=use),
        "ps_kl_gt_pred": lambda a, b: ps_kl(b, a, channels=use),
        "ps_entropy_pred": lambda a, b: ps_entropy(a, channels=use),
        "ps_entropy_gt": lambda a, b: ps_entropy(b, channels=use),
    }
    seconds = {name: per_second(fn, p, g, fps) for name, fn in metric_fns.items()}
    mean = {}
    for name, values in seconds.items():
        finite = [v for v in values if math.isfinite(v)]
        mean[name] = float(np.mean(finite)) if finite else float("nan")
    return {"seconds": frames // fps, "features": int(use.sum()), "mean": mean,
            "per_second": seconds}  # fmt: skip
