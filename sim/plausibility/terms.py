"""The metrics of a scored rollout (joint limits, self-penetration, smoothness, discontinuity,
freezing, bone length, spectrum, ground contact, root force) on its predicted frames."""

from __future__ import annotations

import math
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


def evaluate(s: Series, obs: int, stats: ReferenceStats, ctx: Context) -> Evaluation:
    """Every metric on the predicted frames ``obs:`` of a series (``obs`` observed before)."""
    fps = s.fps
    P = s.slice(obs, len(s.positions))
    T = len(P.positions)
    if T < 1:
        raise UserError("rollout has no predicted frames")
    values: dict[str, dict] = {}
    frame: dict[str, np.ndarray] = {}
    notes: list[str] = []
    deg = 180.0 / math.pi
    # Joint limits (not for position-space fits of 3-DoF joints: positions do not show twists,
    # so the fit's twist, not the forecast's, would be judged).
    twistless = s.bone_drift is not None and any(d == 3 for d in ctx.skeleton.dof)
    if twistless:
        notes.append(
            "joint_limits: not assessed for a position-space forecast of 3-DoF joints "
            "(positions do not determine twists)"
        )
    elif s.limit_excess.shape[1]:
        ex = P.limit_excess * deg
        per_frame = ex.max(axis=(1, 2))
        viol = ex[ex > 0]
        values["joint_limits"] = {
            "violation_rate": float(np.mean(per_frame > 0)),
            "mean_excess_deg": float(viol.mean()) if viol.size else 0.0,
            "max_excess_deg": float(per_frame.max()),
            "frame_excess_deg": float(per_frame.mean()),
        }
        frame["joint_limits"] = per_frame
        worst = np.unravel_index(np.argmax(ex), ex.shape)
        if ex[worst] > 0:
            values["joint_limits"]["worst_joint"] = ctx.ranges.names[worst[1]]
    else:
        notes.append("joint_limits: the model has no ranges (no reference motion)")
    # Self-penetration: raw contacts, and the depth beyond what real motion shows per pair.
    raw, _ = P.contacts.deepest(T, None)
    depth, pair = P.contacts.deepest(T, stats.pair_allowance)
    depth_rel = depth / ctx.size
    values["self_penetration"] = {
        "rate": float(np.mean(raw > 0)),
        "mean_depth": float(raw[raw > 0].mean()) if np.any(raw > 0) else 0.0,
        "max_depth": float(raw.max()),
        "max_depth_rel": float(raw.max() / ctx.size),
        "excess_rate": float(np.mean(depth > 0)),
        "frame_depth_rel": float(depth_rel.mean()),
    }  # fmt: skip
    frame["self_penetration"] = depth_rel
    if np.any(depth > 0):
        b1, b2 = divmod(int(pair[int(np.argmax(depth))]), ctx.model.nbody)
        values["self_penetration"]["worst_pair"] = (
            f"{ctx.model.body(b1).name}/{ctx.model.body(b2).name}"
        )
    rel = s.rel
    # Smoothness: jerk of the predicted frames, relative to the reference's or, where the
    # observation is noisier (a tracker's jitter), to the observed frames' own (median).
    jerk = _jerk(rel[obs:], fps)
    observed_jerk = _jerk(rel[:obs], fps)
    noise_floor = float(np.median(observed_jerk)) if len(observed_jerk) else 0.0
    base_jerk = max(stats.jerk_ref, noise_floor)
    if len(jerk) and base_jerk > 0:
        values["smoothness"] = {
            "jerk": float(jerk.mean()),
            "observed_jerk": noise_floor,
            "jerk_ratio": float(jerk.mean() / base_jerk),
        }
        frame["smoothness"] = np.concatenate([np.full(3, np.nan), jerk / base_jerk])
    # Discontinuity at the first forecast frame.
    if obs >= 2:
        x = s.positions if s.has_root else rel
        jump = np.linalg.norm(x[obs] - 2 * x[obs - 1] + x[obs - 2], axis=-1).mean()
        observed_speed = _speeds(x[:obs], fps).mean() / fps
        # The observed frames' own mean second difference: a tracker's noise floor, which a
        # real continuation's first frame shows too.
        observed_accel = (
            np.linalg.norm(np.diff(x[:obs], 2, axis=0), axis=-1).mean() if obs >= 3 else 0.0
        )
        floor = SPEED_FLOOR * stats.speed_mean / fps
        values["discontinuity"] = {
            "jump": float(jump),
            "observed_step": float(observed_speed),
            "observed_accel": float(observed_accel),
            "ratio": float(jump / max(observed_speed, observed_accel, floor)),
        }
    # Freezing.
    frac, t_freeze, frozen, note = _frozen_fraction(rel, obs, fps, stats)
    values["freezing"] = {"frozen_fraction": frac, "freeze_time_s": t_freeze}
    frame["freezing"] = frozen.astype(float)
    energy = (_speeds(rel[max(obs - 1, 0) :], fps) ** 2).mean(axis=1)
    if len(energy) and stats.energy_mean > 0:
        values["freezing"]["energy_ratio"] = float(energy.mean() / stats.energy_mean)
    if note:
        notes.append(f"freezing: {note}")
    # Bone lengths (position-space forecasts).
    if P.bone_drift is not None:
        # Tracked input changes bone lengths from frame to frame (noise, and the skeleton's
        # lengths are a median over other animals), so the forecast is judged on how far each
        # bone's length moves away from its mean over the observed frames: noise averages out
        # over the frames, a stretch does not.
        rest = ctx.skeleton.lengths[1:]
        base = s.bone_lengths[:obs].mean(axis=0) if obs else rest[rest > 1e-9]
        change = np.abs(P.bone_lengths / base - 1.0)  # (T, B)
        stretch = np.abs(P.bone_lengths.mean(axis=0) / base - 1.0).mean()
        observed_drift = float(s.bone_drift[:obs].mean()) if obs else 0.0
        values["bone_length"] = {
            "mean_drift": float(P.bone_drift.mean()),
            "max_drift": float(P.bone_drift.max()),
            "observed_drift": observed_drift,
            "stretch": float(stretch),
            "noise_ok": STRETCH_NOISE * observed_drift,
            "joint_residual_rel": float(P.joint_residual.mean() / ctx.size),
        }
        frame["bone_length"] = change.mean(axis=1)
    # Spectrum.
    blocks = _blocks(rel[obs:], fps)
    if len(blocks) and len(stats.blocks):
        # Only features that move in the forecast: a motionless one has no spectrum (that is
        # the freezing metric's business, not a spectral mismatch).
        moving = fmetrics.varying_channels(blocks)
        if np.any(moving):
            kl = fmetrics.ps_kl(blocks, stats.blocks, channels=moving)
            values["spectrum"] = {"kl": float(kl), "features": int(moving.sum())}
        else:
            notes.append("spectrum: nothing moves in the forecast")
    # Ground and dynamics.
    if s.lowest is not None:
        base = s.lowest[:obs].min() if obs else ctx.floor
        h = P.lowest - base
        tol = ctx.unit(FLOAT_TOLERANCE_M)
        pen = np.maximum(-h - stats.ground_allowance, 0.0)
        flt = np.maximum(h - tol, 0.0)
        values["ground_penetration"] = {
            "rate": float(np.mean(pen > tol)),
            "mean_depth_rel": float(pen.mean() / ctx.size),
            "max_depth_rel": float(pen.max() / ctx.size),
        }
        values["floating"] = {
            "rate": float(np.mean(flt > 0)),
            "mean_height_rel": float(flt.mean() / ctx.size),
            "max_height_rel": float(flt.max() / ctx.size),
        }
        frame["ground_penetration"] = pen / ctx.size
        frame["floating"] = flt / ctx.size
        k = max(1, int(round(SKID_INTERVAL_S * fps)))
        if len(ctx.feet) and obs + T > k:
            first = max(obs - k, 0)
            feet = s.positions[first:, ctx.feet]
            fh = feet @ ctx.up - base
            horiz = feet - fh[..., None] * ctx.up
            speed = np.linalg.norm(horiz[k:] - horiz[:-k], axis=-1) * fps / k
            low = fh < ctx.unit(CONTACT_HEIGHT_M)
            skid = np.any(low[k:] & low[:-k] & (speed > ctx.unit(SKID_SPEED_M_S)), axis=1)
            skid = skid[-T:]
            values["foot_skating"] = {"ratio": float(skid.mean())}
            frame["foot_skating"] = np.concatenate([np.zeros(T - len(skid)), skid.astype(float)])
        r = P.force_ratio
        if r is not None and np.any(np.isfinite(r)):
            thr = stats.force_p99 if np.isfinite(stats.force_p99) else np.inf
            finite = r[np.isfinite(r)]
            values["root_force"] = {
                "mean_ratio": float(finite.mean()),
                "max_ratio": float(finite.max()),
                "excess_rate": float(np.mean(finite > thr)),
            }
            frame["root_force"] = np.where(np.isfinite(r), (r > thr).astype(float), np.nan)
    elif ctx.ground and not s.has_root:
        notes.append("ground metrics: the rollout has no root trajectory")
    return Evaluation(values, frame, notes)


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
            values[term] = {TERMS[term][0]: float(x.mean()) if x.size else None}
        block = rel[None, sl].reshape(1, B, -1)
        moving = fmetrics.varying_channels(block)
        if len(stats.blocks) and np.any(moving):
            kl = float(fmetrics.ps_kl(block, stats.blocks, channels=moving))
            values["spectrum"] = {"kl": kl}
        out.append(values)
    return out
