"""Statistics of real reference motion: the window values that set each term's ``ok``, the
per-pair contact and floor allowances, their caches and the statistics shipped with the package."""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import math
import os
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from forecast.errors import UserError
from forecast.fileio import write_atomic
from forecast.motion import Motion
from forecast.skeleton import Skeleton
from sim import drive
from sim import reference as references
from sim.plausibility.context import Context, _reference_material, context
from sim.plausibility.definitions import (
    CALIBRATION_SPECTRA,
    DEFINITIONS_VERSION,
    GROUND_PERCENTILE,
    OK_PERCENTILE,
    PAIR_PERCENTILE,
    SPECTRUM_MAX_BLOCKS,
    TERMS,
    WINDOW_OBSERVED_S,
    WINDOW_PREDICTED_S,
    WINDOW_STRIDE_S,
)
from sim.plausibility.series import Series, _blocks, _jerk, _smoothed_energy, _speeds, frame_series
from sim.plausibility.terms import _second_values, evaluate


@dataclass
class ReferenceStats:
    """Real motion's values of the metrics, at one frame rate."""

    fps: float
    source: str
    frames: int
    jerk_ref: float  # median over windows of the mean |jerk| (root-relative), units / s^3
    speed_mean: float  # mean joint speed (root-relative), units / s
    energy_mean: float  # mean of the per-frame mean squared joint speed, units^2 / s^2
    still_energy: float  # 5th percentile of that energy (smoothed): how still real motion gets
    force_p99: float  # 99th percentile of the frame root force / weight (NaN: n/a)
    blocks: np.ndarray  # (N, fps, D) one-second blocks of root-relative positions
    windows: dict[str, np.ndarray] = field(default_factory=dict)  # metric -> window values
    # Per body pair (b1 * nbody + b2), how deep real motion's contacts go (PAIR_PERCENTILE).
    pair_allowance: np.ndarray | None = None
    ground_allowance: float = 0.0  # depth below the observed floor real motion reaches, units

    def ok(self, term: str, per_second: bool = False) -> float:
        """The metric's OK_PERCENTILE (99th) over the reference windows (over their one-second
        blocks for the timeline), at least the term's floor."""
        key, floor = TERMS[term].key, TERMS[term].floor
        values = self.windows.get(f"second:{term}.{key}") if per_second else None
        if values is None:
            values = self.windows.get(f"{term}.{key}")
        if values is None or not np.any(np.isfinite(values)):
            return floor
        return max(float(np.nanpercentile(values, OK_PERCENTILE)), floor)

    def median(self, term: str) -> float:
        key = TERMS[term].key
        values = self.windows.get(f"{term}.{key}")
        if values is None or not np.any(np.isfinite(values)):
            return float("nan")
        return float(np.nanmedian(values))

    def to_bytes(self) -> bytes:
        meta = {
            "fps": self.fps, "source": self.source, "frames": self.frames,
            "jerk_ref": self.jerk_ref, "speed_mean": self.speed_mean,
            "energy_mean": self.energy_mean, "still_energy": self.still_energy,
            "force_p99": self.force_p99, "ground_allowance": self.ground_allowance,
            "definitions": DEFINITIONS_VERSION,
        }  # fmt: skip
        arrays = {f"w:{k}": v for k, v in self.windows.items()}
        if self.pair_allowance is not None:
            arrays["pair_allowance"] = self.pair_allowance
        buffer = io.BytesIO()
        np.savez_compressed(buffer, meta=np.array(json.dumps(meta)), blocks=self.blocks, **arrays)
        return buffer.getvalue()

    @classmethod
    def from_file(cls, path: Path) -> ReferenceStats:
        with np.load(path, allow_pickle=False) as f:
            meta = json.loads(str(f["meta"]))
            windows = {k[2:]: f[k] for k in f.files if k.startswith("w:")}
            blocks = f["blocks"]
            pairs = f["pair_allowance"] if "pair_allowance" in f.files else None
        if meta.get("definitions") != DEFINITIONS_VERSION:
            raise ValueError(f"{path}: statistics of definitions {meta.get('definitions')}")
        return cls(
            meta["fps"], meta["source"], meta["frames"], meta["jerk_ref"], meta["speed_mean"],
            meta["energy_mean"], meta["still_energy"], meta["force_p99"], blocks, windows,
            pairs, meta["ground_allowance"],
        )  # fmt: skip


def _cache_dir() -> Path:
    if os.environ.get("HMRSIM_CACHE"):
        return Path(os.environ["HMRSIM_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "hmrsim"


def _reference_key(ctx: Context, ref: references.Reference, fps: float) -> str:
    """Definitions version, model, skeleton, frame rate and the reference's files."""
    text = json.dumps([DEFINITIONS_VERSION, ctx.xml_hash, ctx.skeleton.fingerprint(),
                       round(fps, 6), ref.source, _reference_material(ref)])  # fmt: skip
    return hashlib.sha1(text.encode()).hexdigest()[:20]


_STATS: dict[str, ReferenceStats] = {}


def reference_stats(
    skeleton: Skeleton, ref: references.Reference, fps: float, *, cache: bool = True
) -> ReferenceStats:
    """Statistics of real motion ``ref`` on ``skeleton`` at ``fps`` (cached in memory and on
    disk; recomputed when the definitions, the model or the files change)."""
    ctx = context(skeleton, ref)
    key = _reference_key(ctx, ref, fps)
    if key in _STATS:
        return _STATS[key]
    path = _cache_dir() / "reference" / f"{skeleton.name}-{key}.npz"
    if cache and path.is_file():
        try:
            stats = ReferenceStats.from_file(path)
            _STATS[key] = stats
            return stats
        except (OSError, ValueError, KeyError):
            pass  # a damaged cache entry is recomputed below
    stats = _compute_reference(ctx, ref, fps)
    _STATS[key] = stats
    if cache:
        try:
            write_atomic(path, stats.to_bytes())
        except OSError:
            pass  # an unwritable cache only costs the recomputation next time
    return stats


def _drive_reference(m: Motion, skeleton: Skeleton, fps: float) -> drive.Trajectory:
    m = references.resample(references._on_skeleton(m, skeleton), fps)
    return drive.drive_motion(m)


def _compute_reference(ctx: Context, ref: references.Reference, fps: float) -> ReferenceStats:
    series = []
    for m in ref.motions:
        if m.num_frames / m.fps * fps < 8:
            continue
        series.append(frame_series(_drive_reference(m, ctx.skeleton, fps), ctx))
    if not series:
        raise UserError(f"reference motion for {ctx.skeleton.name!r} is too short to use")
    rel = [s.rel for s in series]
    speeds = np.concatenate([_speeds(r, fps) for r in rel])
    ratios = [s.force_ratio for s in series if s.force_ratio is not None]
    force = np.concatenate(ratios) if ratios else np.array([np.nan])
    blocks = np.concatenate([_blocks(r, fps) for r in rel])
    if len(blocks) > SPECTRUM_MAX_BLOCKS:
        pick = np.linspace(0, len(blocks) - 1, SPECTRUM_MAX_BLOCKS).round().astype(int)
        blocks = blocks[pick]
    stats = ReferenceStats(
        fps=fps,
        source=ref.source,
        frames=int(sum(len(r) for r in rel)),
        jerk_ref=float("nan"),
        speed_mean=float(speeds.mean()),
        energy_mean=float((speeds**2).mean()),
        still_energy=float("nan"),
        force_p99=float(np.nanpercentile(force, 99)) if np.any(np.isfinite(force)) else math.nan,
        blocks=blocks,
    )
    obs, pred = _window_frames(fps)
    stride = max(1, int(round(WINDOW_STRIDE_S * fps)))
    starts = [(s, lo) for s in series for lo in range(0, len(s.positions) - obs - pred + 1, stride)]
    if not starts:
        raise UserError(
            f"reference motion for {ctx.skeleton.name!r} has no {WINDOW_OBSERVED_S:g} + "
            f"{WINDOW_PREDICTED_S:g} s window"
        )
    stats.pair_allowance = _pair_allowance(series, ctx.model.nbody)
    if all(s.lowest is not None for s in series):
        stats.ground_allowance = _ground_allowance(starts, obs, pred)
    smooth = np.concatenate([_smoothed_energy(r, fps) for r in rel])
    # Floored so that an exactly motionless forecast is always below it, even where tracking
    # dropouts (repeated frames) make real motion's low percentiles zero.
    stats.still_energy = max(float(np.percentile(smooth, 5.0)), 1e-6 * stats.energy_mean)
    # Jerk is heavy-tailed (marker noise spikes): the typical window's, not the global mean.
    stats.jerk_ref = float(np.median([
        _jerk(s.rel[lo + obs : lo + obs + pred], fps).mean() for s, lo in starts
    ]))  # fmt: skip
    collected: dict[str, list[float]] = {}
    # Spectra (and the one-second blocks calibrating the timeline) on an even spread of at most
    # CALIBRATION_SPECTRA windows: each spectrum costs a pass over all the reference blocks.
    every = max(1, -(-len(starts) // CALIBRATION_SPECTRA))
    no_spectra = _without_spectra(stats)
    for i, (s, lo) in enumerate(starts):
        window = s.slice(lo, lo + obs + pred)
        ev = evaluate(window, obs, stats if i % every == 0 else no_spectra, ctx)
        for term, metrics in ev.values.items():
            for k, v in metrics.items():
                if isinstance(v, int | float):
                    collected.setdefault(f"{term}.{k}", []).append(float(v))
        if i % every == 0:
            for block in _second_values(ev, window, obs, stats):
                for term, metrics in block.items():
                    for k, v in metrics.items():
                        if v is not None:
                            collected.setdefault(f"second:{term}.{k}", []).append(float(v))
    if ref.retargeted:
        # Its rotations are another skeleton's carried over (h36m from CMU: the head alone sits
        # ~80 deg from H3.6M's): the ranges' own floor stands as ok instead.
        collected = {k: v for k, v in collected.items() if "joint_limits." not in k}
    stats.windows = {k: np.array(v) for k, v in collected.items()}
    return stats


def _pair_allowance(series: list[Series], nbody: int) -> np.ndarray:
    """``(nbody^2,)``: per body pair, the PAIR_PERCENTILE of its deepest contact per frame over
    all reference frames (frames without one count as 0), so contacts real motion makes often
    are allowed as deep as it makes them, and rare ones not at all."""
    frames = sum(len(s.positions) for s in series)
    per_pair: dict[int, list[np.ndarray]] = {}
    for s in series:
        c = s.contacts
        key = c.frame * (nbody * nbody) + c.pair
        order = np.lexsort((c.depth, key))  # each (frame, pair)'s deepest contact last
        key, depth = key[order], c.depth[order]
        last = np.r_[np.flatnonzero(np.diff(key)), len(key) - 1] if len(key) else key
        for q in np.unique(c.pair):
            per_pair.setdefault(int(q), []).append(depth[last][key[last] % (nbody * nbody) == q])
    out = np.zeros(nbody * nbody)
    for q, parts in per_pair.items():
        depths = np.concatenate(parts)
        full = np.concatenate([np.zeros(frames - len(depths)), depths])
        out[q] = float(np.percentile(full, PAIR_PERCENTILE))
    return out


def _ground_allowance(starts: list[tuple[Series, int]], obs: int, pred: int) -> float:
    """How far below the floor estimated from a window's observed frames real predicted frames
    go (GROUND_PERCENTILE over all reference windows' predicted frames)."""
    depths = []
    for s, lo in starts:
        low = s.lowest[lo : lo + obs + pred]
        depths.append(np.maximum(low[:obs].min() - low[obs:], 0.0))
    return float(np.percentile(np.concatenate(depths), GROUND_PERCENTILE))


def _window_frames(fps: float) -> tuple[int, int]:
    return int(round(WINDOW_OBSERVED_S * fps)), int(round(WINDOW_PREDICTED_S * fps))


def resolve_reference(
    skeleton: Skeleton, reference: str | Path | None = None, data_dir: str | Path | None = None
) -> references.Reference:
    """The reference motion for ``skeleton``: ``reference`` (a file or folder), else the
    training split of its dataset in ``data_dir`` (or ``$HMRSIM_DATA``)."""
    if reference is not None:
        return references.load_reference(reference, skeleton)
    base = skeleton.variant_of()
    data_dir = data_dir or references.default_data_dir()
    if base is None:
        raise UserError(
            f"skeleton {skeleton.name!r} is not a built-in: pass --reference FILE with real "
            "motion of it"
        )
    if data_dir is None:
        raise UserError(
            f"no reference motion for {skeleton.name!r}: pass --reference FILE or --data-dir DIR "
            "(or set HMRSIM_DATA)"
        )
    return references.builtin_reference(base, data_dir, "train").on(skeleton)


def _without_spectra(stats: ReferenceStats) -> ReferenceStats:
    return dataclasses.replace(stats, blocks=stats.blocks[:0])


# Reference statistics shipped with the package, so rollouts of the built-in skeletons can be
# scored with no data folder: the training split of each dataset at its own frame rate.
SHIPPED_REFERENCES = {"cmu": ("cmu", 60.0), "fish": ("fish", 50.0), "mouse": ("mouse", 25.0)}


def _shipped_path(name: str, fps: float):
    return resources.files("sim") / "assets" / "reference" / f"{name}_{fps:g}fps.npz"


def shipped_stats(skeleton: Skeleton, fps: float) -> ReferenceStats | None:
    """The shipped statistics for a built-in skeleton at ``fps``, if there are any."""
    base = skeleton.variant_of()
    if base is None:
        return None
    path = _shipped_path(base, fps)
    if not path.is_file():
        return None
    with resources.as_file(path) as real:
        return ReferenceStats.from_file(Path(real))


def build_shipped_references(data_dir: str | Path, out: str | Path) -> list[Path]:
    """Compute and write the shipped statistics from the datasets' training splits."""
    from forecast import datasets

    written = []
    for name, (dataset, fps) in SHIPPED_REFERENCES.items():
        skeleton = datasets.get(dataset).sequences(data_dir, "train")[0].skeleton
        ref = resolve_reference(skeleton, None, data_dir)
        stats = reference_stats(skeleton, ref, fps, cache=False)
        written.append(write_atomic(Path(out) / f"{name}_{fps:g}fps.npz", stats.to_bytes()))
    return written


def _window_count(stats: ReferenceStats) -> int:
    values = stats.windows.get("freezing.frozen_fraction")
    return int(len(values)) if values is not None else 0
