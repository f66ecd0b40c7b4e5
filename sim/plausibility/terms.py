"""The metrics of a scored rollout (joint limits, self-penetration, smoothness, discontinuity,
freezing, bone length, spectrum, ground contact, root force) on its predicted frames."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from forecast import metrics as fmetrics
from forecast.errors import UserError
from sim.plausibility.context import Context
from sim.plausibility.definitions import (
    CONTACT_HEIGHT_M,
    FLOAT_TOLERANCE_M,
    FREEZE_FRACTION,
    FREEZE_STILL,
    SKID_INTERVAL_S,
    SKID_SPEED_M_S,
    SPEED_FLOOR,
    STRETCH_NOISE,
    TERMS,
)
from sim.plausibility.series import Series, _blocks, _jerk, _smoothed_energy, _speeds

if TYPE_CHECKING:
    from sim.plausibility.calibration import ReferenceStats


@dataclass
class Evaluation:
    values: dict[str, dict[str, float | int | None]]
    frame: dict[str, np.ndarray]  # per predicted frame: what the timeline aggregates
    notes: list[str]


def _frozen_fraction(rel: np.ndarray, obs: int, fps: float, stats: ReferenceStats):
    """Share of the forecast after which the smoothed motion energy stays below the freezing
    threshold, the freeze time, the per-frame flag and a note. Threshold: FREEZE_FRACTION of
    the observed motion's energy, and at most the reference's ``still_energy`` (a real pause,
    which keeps sway and breathing, is not a freeze)."""
    T = len(rel) - obs
    energy = (_speeds(rel, fps) ** 2).mean(axis=1)  # energy[t - 1]: frame t
    observed = energy[: max(obs - 1, 0)]
    # Only an observation that is itself as still as a freeze leaves nothing to tell apart.
    still = FREEZE_STILL * stats.still_energy if np.isfinite(stats.still_energy) else 0.0
    if obs < 2 or observed.mean() <= still:
        return 0.0, None, np.zeros(T, dtype=bool), "observed motion is static: not assessed"
    smooth = _smoothed_energy(rel, fps)[obs - 1 :]
    threshold = FREEZE_FRACTION * observed.mean()
    if np.isfinite(stats.still_energy):
        threshold = min(threshold, FREEZE_STILL * stats.still_energy)
    below = smooth < threshold
    # Frozen from the first frame after which every later frame is below.
    tail = np.flip(np.cumprod(np.flip(below))).astype(bool)
    frozen = int(tail.sum())
    if frozen == 0:
        return 0.0, None, tail, None
    return frozen / T, (T - frozen) / fps, tail, None


@dataclass(frozen=True)
class _Input:
    """What every metric reads: the whole series ``s``, its predicted frames ``P`` (``obs``
    observed before them), the reference's statistics and the model context."""

    s: Series
    P: Series
    obs: int
    stats: ReferenceStats
    ctx: Context

    @property
    def frames(self) -> int:
        return len(self.P.positions)


@dataclass
class _Measured:
    """One term's metric values (None: not assessed), its per-frame values for the timeline
    and its notes."""

    values: dict | None = None
    frame: np.ndarray | None = None
    notes: tuple[str, ...] = ()


# term -> its metric, in TERMS order (which is the order values and notes appear in a report).
METRICS: dict[str, Callable[[_Input], _Measured]] = {}


def _metric(term: str) -> Callable:
    def register(fn: Callable[[_Input], _Measured]) -> Callable[[_Input], _Measured]:
        METRICS[term] = fn
        return fn

    return register


@_metric("joint_limits")
def _joint_limits(x: _Input) -> _Measured:
    # Not for position-space fits of 3-DoF joints: positions do not show twists, so the fit's
    # twist, not the forecast's, would be judged.
    if x.s.bone_drift is not None and any(d == 3 for d in x.ctx.skeleton.dof):
        return _Measured(notes=(
            "joint_limits: not assessed for a position-space forecast of 3-DoF joints "
            "(positions do not determine twists)",
        ))  # fmt: skip
    if not x.s.limit_excess.shape[1]:
        return _Measured(notes=("joint_limits: the model has no ranges (no reference motion)",))
    ex = x.P.limit_excess * (180.0 / math.pi)
    per_frame = ex.max(axis=(1, 2))
    viol = ex[ex > 0]
    values = {
        "violation_rate": float(np.mean(per_frame > 0)),
        "mean_excess_deg": float(viol.mean()) if viol.size else 0.0,
        "max_excess_deg": float(per_frame.max()),
        "frame_excess_deg": float(per_frame.mean()),
    }
    worst = np.unravel_index(np.argmax(ex), ex.shape)
    if ex[worst] > 0:
        values["worst_joint"] = x.ctx.ranges.names[worst[1]]
    return _Measured(values, per_frame)


@_metric("self_penetration")
def _self_penetration(x: _Input) -> _Measured:
    """Raw contacts, and the depth beyond what real motion shows per pair."""
    T, ctx = x.frames, x.ctx
    raw, _ = x.P.contacts.deepest(T, None)
    depth, pair = x.P.contacts.deepest(T, x.stats.pair_allowance)
    depth_rel = depth / ctx.size
    values = {
        "rate": float(np.mean(raw > 0)),
        "mean_depth": float(raw[raw > 0].mean()) if np.any(raw > 0) else 0.0,
        "max_depth": float(raw.max()),
        "max_depth_rel": float(raw.max() / ctx.size),
        "excess_rate": float(np.mean(depth > 0)),
        "frame_depth_rel": float(depth_rel.mean()),
    }  # fmt: skip
    if np.any(depth > 0):
        b1, b2 = divmod(int(pair[int(np.argmax(depth))]), ctx.model.nbody)
        values["worst_pair"] = f"{ctx.model.body(b1).name}/{ctx.model.body(b2).name}"
    return _Measured(values, depth_rel)


@_metric("smoothness")
def _smoothness(x: _Input) -> _Measured:
    """Jerk relative to the reference's or, where the observation is noisier (a tracker's
    jitter), to the observed frames' own (median)."""
    rel, obs, fps = x.s.rel, x.obs, x.s.fps
    jerk = _jerk(rel[obs:], fps)
    observed_jerk = _jerk(rel[:obs], fps)
    noise_floor = float(np.median(observed_jerk)) if len(observed_jerk) else 0.0
    base_jerk = max(x.stats.jerk_ref, noise_floor)
    if not (len(jerk) and base_jerk > 0):
        return _Measured()
    values = {
        "jerk": float(jerk.mean()),
        "observed_jerk": noise_floor,
        "jerk_ratio": float(jerk.mean() / base_jerk),
    }
    return _Measured(values, np.concatenate([np.full(3, np.nan), jerk / base_jerk]))


@_metric("discontinuity")
def _discontinuity(x: _Input) -> _Measured:
    """The jump at the first forecast frame."""
    s, obs, fps = x.s, x.obs, x.s.fps
    if obs < 2:
        return _Measured()
    p = s.positions if s.has_root else s.rel
    jump = np.linalg.norm(p[obs] - 2 * p[obs - 1] + p[obs - 2], axis=-1).mean()
    observed_speed = _speeds(p[:obs], fps).mean() / fps
    # The observed frames' own mean second difference: a tracker's noise floor, which a real
    # continuation's first frame shows too.
    observed_accel = (
        np.linalg.norm(np.diff(p[:obs], 2, axis=0), axis=-1).mean() if obs >= 3 else 0.0
    )
    floor = SPEED_FLOOR * x.stats.speed_mean / fps
    return _Measured({
        "jump": float(jump),
        "observed_step": float(observed_speed),
        "observed_accel": float(observed_accel),
        "ratio": float(jump / max(observed_speed, observed_accel, floor)),
    })  # fmt: skip


@_metric("freezing")
def _freezing(x: _Input) -> _Measured:
    rel, obs, fps = x.s.rel, x.obs, x.s.fps
    frac, t_freeze, frozen, note = _frozen_fraction(rel, obs, fps, x.stats)
    values = {"frozen_fraction": frac, "freeze_time_s": t_freeze}
    energy = (_speeds(rel[max(obs - 1, 0) :], fps) ** 2).mean(axis=1)
    if len(energy) and x.stats.energy_mean > 0:
        values["energy_ratio"] = float(energy.mean() / x.stats.energy_mean)
    return _Measured(values, frozen.astype(float), (f"freezing: {note}",) if note else ())


@_metric("bone_length")
def _bone_length(x: _Input) -> _Measured:
    """Position-space forecasts only. Tracked input changes bone lengths from frame to frame
    (noise, and the skeleton's lengths are a median over other animals), so the forecast is
    judged on how far each bone's length moves away from its mean over the observed frames:
    noise averages out over the frames, a stretch does not."""
    s, P, obs = x.s, x.P, x.obs
    if P.bone_drift is None:
        return _Measured()
    rest = x.ctx.skeleton.lengths[1:]
    base = s.bone_lengths[:obs].mean(axis=0) if obs else rest[rest > 1e-9]
    change = np.abs(P.bone_lengths / base - 1.0)  # (T, B)
    stretch = np.abs(P.bone_lengths.mean(axis=0) / base - 1.0).mean()
    observed_drift = float(s.bone_drift[:obs].mean()) if obs else 0.0
    values = {
        "mean_drift": float(P.bone_drift.mean()),
        "max_drift": float(P.bone_drift.max()),
        "observed_drift": observed_drift,
        "stretch": float(stretch),
        "noise_ok": STRETCH_NOISE * observed_drift,
        "joint_residual_rel": float(P.joint_residual.mean() / x.ctx.size),
    }
    return _Measured(values, change.mean(axis=1))


@_metric("spectrum")
def _spectrum(x: _Input) -> _Measured:
    blocks = _blocks(x.s.rel[x.obs :], x.s.fps)
    if not (len(blocks) and len(x.stats.blocks)):
        return _Measured()
    # Only features that move in the forecast: a motionless one has no spectrum (that is the
    # freezing metric's business, not a spectral mismatch).
    moving = fmetrics.varying_channels(blocks)
    if not np.any(moving):
        return _Measured(notes=("spectrum: nothing moves in the forecast",))
    kl = fmetrics.ps_kl(blocks, x.stats.blocks, channels=moving)
    return _Measured({"kl": float(kl), "features": int(moving.sum())})


def _floor_height(x: _Input) -> float:
    """The floor under the observed frames (the model's without them)."""
    return x.s.lowest[: x.obs].min() if x.obs else x.ctx.floor


@_metric("ground_penetration")
def _ground_penetration(x: _Input) -> _Measured:
    if x.s.lowest is None:
        if x.ctx.ground and not x.s.has_root:
            return _Measured(notes=("ground metrics: the rollout has no root trajectory",))
        return _Measured()
    h = x.P.lowest - _floor_height(x)
    tol = x.ctx.unit(FLOAT_TOLERANCE_M)
    pen = np.maximum(-h - x.stats.ground_allowance, 0.0)
    return _Measured({
        "rate": float(np.mean(pen > tol)),
        "mean_depth_rel": float(pen.mean() / x.ctx.size),
        "max_depth_rel": float(pen.max() / x.ctx.size),
    }, pen / x.ctx.size)  # fmt: skip


@_metric("floating")
def _floating(x: _Input) -> _Measured:
    if x.s.lowest is None:
        return _Measured()
    h = x.P.lowest - _floor_height(x)
    flt = np.maximum(h - x.ctx.unit(FLOAT_TOLERANCE_M), 0.0)
    return _Measured({
        "rate": float(np.mean(flt > 0)),
        "mean_height_rel": float(flt.mean() / x.ctx.size),
        "max_height_rel": float(flt.max() / x.ctx.size),
    }, flt / x.ctx.size)  # fmt: skip


@_metric("foot_skating")
def _foot_skating(x: _Input) -> _Measured:
    s, ctx, obs, T, fps = x.s, x.ctx, x.obs, x.frames, x.s.fps
    k = max(1, int(round(SKID_INTERVAL_S * fps)))
    if s.lowest is None or not len(ctx.feet) or obs + T <= k:
        return _Measured()
    feet = s.positions[max(obs - k, 0) :, ctx.feet]
    fh = feet @ ctx.up - _floor_height(x)
    horiz = feet - fh[..., None] * ctx.up
    speed = np.linalg.norm(horiz[k:] - horiz[:-k], axis=-1) * fps / k
    low = fh < ctx.unit(CONTACT_HEIGHT_M)
    skid = np.any(low[k:] & low[:-k] & (speed > ctx.unit(SKID_SPEED_M_S)), axis=1)[-T:]
    per_frame = np.concatenate([np.zeros(T - len(skid)), skid.astype(float)])
    return _Measured({"ratio": float(skid.mean())}, per_frame)


@_metric("root_force")
def _root_force(x: _Input) -> _Measured:
    r = x.P.force_ratio
    if x.s.lowest is None or r is None or not np.any(np.isfinite(r)):
        return _Measured()
    thr = x.stats.force_p99 if np.isfinite(x.stats.force_p99) else np.inf
    finite = r[np.isfinite(r)]
    values = {
        "mean_ratio": float(finite.mean()),
        "max_ratio": float(finite.max()),
        "excess_rate": float(np.mean(finite > thr)),
    }
    return _Measured(values, np.where(np.isfinite(r), (r > thr).astype(float), np.nan))


assert list(METRICS) == list(TERMS), "every score term needs its metric, in TERMS order"


def evaluate(s: Series, obs: int, stats: ReferenceStats, ctx: Context) -> Evaluation:
    """Every metric on the predicted frames ``obs:`` of a series (``obs`` observed before)."""
    P = s.slice(obs, len(s.positions))
    if len(P.positions) < 1:
        raise UserError("rollout has no predicted frames")
    x = _Input(s, P, obs, stats, ctx)
    ev = Evaluation({}, {}, [])
    for term, metric in METRICS.items():
        m = metric(x)
        if m.values is not None:
            ev.values[term] = m.values
        if m.frame is not None:
            ev.frame[term] = m.frame
        ev.notes.extend(m.notes)
    return ev


def _second_values(ev: Evaluation, s: Series, obs: int, stats: ReferenceStats) -> list[dict]:
    """Per one-second block of the forecast, each per-frame metric's mean and the block's
    spectrum KL, as ``{term: {key: value}}``."""
    B = int(round(s.fps))
    n = (len(s.positions) - obs) // B
    rel = s.rel[obs:]
    out = []
    for k in range(n):
        sl = slice(k * B, (k + 1) * B)
        values: dict[str, dict] = {}
        for term, per_frame in ev.frame.items():
            x = per_frame[sl]
            x = x[np.isfinite(x)]
            values[term] = {TERMS[term].key: float(x.mean()) if x.size else None}
        block = rel[None, sl].reshape(1, B, -1)
        moving = fmetrics.varying_channels(block)
        if len(stats.blocks) and np.any(moving):
            kl = float(fmetrics.ps_kl(block, stats.blocks, channels=moving))
            values["spectrum"] = {"kl": kl}
        out.append(values)
    return out
