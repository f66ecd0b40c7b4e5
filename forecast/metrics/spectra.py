"""Long-horizon naturalness of motion against a recording: power spectra, their entropy and KL
divergence (Hernandez et al. 2019) and NPSS (Gopalakrishnan et al. 2019), also per second."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Literal

import numpy as np

from forecast.metrics.checks import (
    STD_THRESHOLD,
    channel_mask,
    check_array,
    check_pair,
)

#: Added to every frequency bin of the pooled power before normalising, in the power-spectrum
#: entropy and KL divergence (the ``+ 1e-8`` of the published implementation).
SPECTRUM_EPS: float = 1e-8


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
    x = check_array("x", x, ndim=3)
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
    x = check_array("x", x, ndim=3)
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
    p, g = check_pair(pred, gt, ndim=3)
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
        return channel_mask(name, arr, d)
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


def _set_spectra(
    sets: tuple[np.ndarray, ...],
    channels: np.ndarray | Sequence[int] | None,
    eps: float,
    remove_mean: bool,
    onesided: bool,
) -> list[np.ndarray] | None:
    """The :func:`_set_spectrum` of each set over the same features: ``channels``, else those
    that move in any of the sets; ``None`` when no feature is used."""
    if channels is None:
        use = np.logical_or.reduce([_varying(x) for x in sets])
    else:
        use = _resolve_channels("channels", channels, sets[0].shape[2])
    if not np.any(use):
        return None
    return [_set_spectrum(x, use, eps, remove_mean, onesided) for x in sets]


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
    x = check_array("x", x, ndim=3)
    _check_spectral_options(eps, x.shape, "x")
    spectra = _set_spectra((x,), channels, eps, remove_mean, onesided)
    if spectra is None:
        return float("nan")
    (s,) = spectra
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
    a = check_array("p", p, ndim=3)
    b = check_array("q", q, ndim=3)
    if a.shape[1:] != b.shape[1:]:
        raise ValueError(f"p and q: frames and features must match (p {a.shape}, q {b.shape})")
    _check_spectral_options(eps, a.shape, "p")
    spectra = _set_spectra((a, b), channels, eps, remove_mean, onesided)
    if spectra is None:
        return float("nan")
    sp, sq = spectra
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
    x = check_array("pred", pred, ndim=3)
    y = None
    if gt is not None:
        y = check_array("gt", gt, ndim=3)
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
    p = check_array("pred", pred, ndim=2)
    g = check_array("gt", gt, ndim=2)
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
