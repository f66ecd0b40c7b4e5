"""The score: each term's factor, the per-second timeline, and :func:`score` itself."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from forecast import kinematics, poses
from forecast import metrics as fmetrics
from forecast.errors import UserError
from forecast.rollout import Rollout
from sim import drive
from sim import reference as references
from sim.plausibility.calibration import (
    ReferenceStats,
    _window_count,
    _without_spectra,
    reference_stats,
    resolve_reference,
    shipped_stats,
)
from sim.plausibility.context import Context, context
from sim.plausibility.definitions import (
    DEFINITIONS_VERSION,
    TERMS,
    WINDOW_OBSERVED_S,
    WINDOW_PREDICTED_S,
)
from sim.plausibility.series import Series, frame_series
from sim.plausibility.terms import Evaluation, _second_values, evaluate
from sim.report import Report


def term_factor(
    term: str,
    value: float | None,
    stats: ReferenceStats,
    per_second: bool = False,
    noise_ok: float = 0.0,
) -> dict:
    """``{value, ok, penalty, factor}`` of one score term; ``noise_ok``: a floor of ``ok`` the
    rollout's own observed frames set (their noise)."""
    scale, kind = TERMS[term].scale, TERMS[term].kind
    ok = max(stats.ok(term, per_second and term != "discontinuity"), noise_ok)
    if value is None or not np.isfinite(value):
        return {"value": None, "ok": ok, "penalty": 0.0, "factor": 1.0}
    if kind == "log":
        e = max(0.0, math.log2(max(value, 1e-12) / ok)) / scale
    else:
        e = max(0.0, value - ok) / (scale if scale is not None else ok)
    return {"value": float(value), "ok": ok, "penalty": e, "factor": 1.0 / (1.0 + e)}


def score_terms(
    values: dict, stats: ReferenceStats, per_second: bool = False
) -> tuple[float, dict]:
    """The score ``100 prod(factor)`` and each applicable term."""
    terms = {}
    total = 1.0
    for term, definition in TERMS.items():
        key = definition.key
        if term not in values or values[term].get(key) is None:
            continue
        noise_ok = values[term].get("noise_ok") or 0.0
        terms[term] = {
            "input": key,
            **term_factor(term, values[term][key], stats, per_second, noise_ok),
        }
        total *= terms[term]["factor"]
    return 100.0 * total, terms


def _timeline(ev: Evaluation, s: Series, obs: int, stats: ReferenceStats) -> dict:
    """Per-second values of the per-frame metrics and of the score (each second scored with
    the ``ok`` of real motion's one-second blocks; the discontinuity counts in the first)."""
    blocks = _second_values(ev, s, obs, stats)
    out: dict[str, list] = {"second": list(range(1, len(blocks) + 1)), "score": []}
    terms = sorted({t for b in blocks for t in b}, key=list(TERMS).index)
    for t in terms:
        key = TERMS[t].key
        out[t] = [b.get(t, {}).get(key) for b in blocks]
    for k, b in enumerate(blocks):
        if k == 0 and "discontinuity" in ev.values:
            b = {**b, "discontinuity": ev.values["discontinuity"]}
        out["score"].append(score_terms(b, stats, per_second=True)[0])
    # What real motion reaches in one second (99th percentile): the band plots draw.
    out["ok"] = {t: stats.ok(t, per_second=True) for t in terms}
    return out


def score(
    rollout: Rollout,
    reference: references.Reference | ReferenceStats | None = None,
    *,
    data_dir: str | Path | None = None,
    spectra: bool = True,
    timeline: bool = True,
) -> Report:
    """Score a rollout. ``reference``: real motion (or its precomputed statistics); by default
    the training split of the skeleton's dataset in ``data_dir`` / ``$HMRSIM_DATA``."""
    sk = rollout.skeleton
    ref = None
    if isinstance(reference, ReferenceStats):
        stats = reference
    elif reference is None and data_dir is None and references.default_data_dir() is None:
        stats = shipped_stats(sk, rollout.fps)
        if stats is None:
            raise UserError(
                f"no reference motion for skeleton {sk.name!r} at {rollout.fps:g} fps: pass "
                "--reference FILE or --data-dir DIR (or set HMRSIM_DATA)"
            )
    else:
        ref = reference if reference is not None else resolve_reference(sk, None, data_dir)
        stats = reference_stats(sk, ref, rollout.fps)
    if abs(stats.fps - rollout.fps) > 1e-6:
        raise UserError(
            f"reference statistics are at {stats.fps:g} fps, the rollout at {rollout.fps:g}"
        )
    traj = drive.drive_rollout(rollout)
    if not spectra:
        stats = _without_spectra(stats)
    ctx = context(sk, ref)
    s = frame_series(traj, ctx)
    ev = evaluate(s, traj.observed, stats, ctx)
    total, terms = score_terms(ev.values, stats)
    notes = list(ev.notes)
    if not ctx.ground and ctx.species != "fish":
        notes.append("ground metrics: not assessed (no feet with a known unit, so no floor)")
    if traj.welded_deviation > 1e-6:
        notes.append(
            f"the input rotates joints the skeleton fixes (up to "
            f"{math.degrees(traj.welded_deviation):.3g} deg); the model shows them at rest"
        )
    if traj.has_root and "trajectory" in rollout.meta:
        notes.append(f"root: forecast by the {rollout.meta['trajectory']} trajectory")
    if "retargeted_from" in rollout.meta:
        notes.append(f"input: {rollout.meta['retargeted_from'].get('summary', 'retargeted')}")
    if "keypoints" in rollout.meta:
        notes.append(f"input: {rollout.meta['keypoints'].get('summary', 'fitted keypoints')}")
    if not spectra:
        notes.append("spectrum: skipped")
    if "joint_limits" in terms and "joint_limits.frame_excess_deg" not in stats.windows:
        notes.append(
            "joint_limits: ok is the term's floor (the reference's rotations are another "
            "skeleton's re-targeted, so they do not calibrate this skeleton's ranges)"
        )
    data = {
        "definitions_version": DEFINITIONS_VERSION,
        "skeleton": sk.name,
        "method": rollout.method,
        "space": rollout.space,
        "fps": rollout.fps,
        "frames": {"observed": len(rollout.observed), "predicted": len(rollout.predicted)},
        "has_root": traj.has_root,
        "rollout_meta": dict(rollout.meta),
        "reference": {
            "source": stats.source,
            "frames": stats.frames,
            "windows": _window_count(stats),
            "window": f"{WINDOW_OBSERVED_S:g} s observed + {WINDOW_PREDICTED_S:g} s predicted",
        },
        "score": total,
        "terms": terms,
        "assessed": {term: _assessed_on(term, ctx, stats) for term in terms},
        "metrics": ev.values,
        "notes": notes,
    }
    if timeline:
        data["timeline"] = _timeline(ev, s, traj.observed, stats)
    versus = versus_ground_truth(rollout)
    if versus is not None:
        data["versus_ground_truth"] = versus
    return Report(data)


def _assessed_on(term: str, ctx: Context, stats: ReferenceStats) -> str:
    """What a term was judged against: its ranges or floor, and the real motion setting ok."""
    if term == "joint_limits":
        return f"ranges: {ctx.ranges_source}"
    if term in ("ground_penetration", "floating", "foot_skating"):
        return "the floor under the observed frames; ok from the reference"
    return f"ok from the reference ({stats.source})"


def versus_ground_truth(rollout: Rollout) -> dict | None:
    """Spectra of the forecast against the recording's continuation, where the rollout carries
    one of at least a second: :func:`forecast.metrics.versus_ground_truth` on the joint rotations
    (the free rotation parameters, radians; joint positions are first fitted to the skeleton).
    Not part of the naturalness score, which needs no ground truth."""
    block = int(round(rollout.fps))
    gt = rollout.ground_truth
    if gt is None or block < 2 or len(gt) < block:
        return None

    def rotations(frames: np.ndarray) -> np.ndarray:
        if rollout.space == "positions":
            points = frames.reshape(len(frames), -1, 3)
            frames = kinematics.pack(poses.positions_to_lie(points, rollout.skeleton),
                                     rollout.skeleton)  # fmt: skip
        return frames[:, kinematics.rotation_channels(rollout.skeleton)]

    out = fmetrics.versus_ground_truth(rotations(rollout.predicted), rotations(gt), block)
    return {"quantity": "joint rotations (rad)", "block_frames": block, **out}
