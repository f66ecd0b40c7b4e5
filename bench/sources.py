"""Real motion scored as if it were a forecast, per source, against simple non-natural forecasts.

Each source is real motion of one skeleton with the reference that calibrates it. Every window
(1 s observed + 2 s predicted, every second) is scored as it was recorded, and four forecasts of
the same observation are scored against it:

=================  ==========================================================================
``frozen``         the last observed pose held (and the root with it)
``constant_vel``   the last observed velocity of the free Lie parameters (the root's too)
                   continued: each joint keeps turning, past anything real
``linear_pos``     every joint position continued along its last observed velocity (a
                   position-space forecast; bones stretch and shrink)
``jitter``         the real future plus Gaussian noise on every joint position, its RMS 10 %
                   of the mean bone length (a position-space forecast)
=================  ==========================================================================

Per source: the median and 10th percentile of the real windows' scores and, per forecast kind,
the AUC: the chance that a real window scores above a forecast window (ties count half).

The data are split as follows. **Calibration data** are what the references are made of (the
training splits: CMU ``cmu_mocap_expmap/train``, fish S1 S2, mouse S1 S3 S4, and the BVH clips
01_01 and 131_01 for BVH skeletons), scored in-sample. **Unseen data** are everything else in
the data folder: the CMU test split, the ASF/AMC clip 01_01 (CMU subject 01, a subject the
benchmark split does not have) on the cmu skeleton, the BVH clip 131_02 on its own skeleton (a
skeleton that is no built-in, with 01_01.bvh and 131_01.bvh as ``--reference``; those two are
its calibration data), fish S6 and mouse S2. Tracked animals (fish, mouse) are scored as
position-space forecasts of the raw tracks, which is what a tracker gives; the mocap sources as
Lie-space forecasts.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from forecast import datasets, poses
from forecast import skeleton as skeletons
from forecast.errors import UserError
from forecast.motion import Motion
from forecast.rollout import Rollout
from forecast.skeleton import Skeleton
from sim import mjcf
from sim import plausibility as pl
from sim import reference as references

FORECASTS = ("frozen", "constant_vel", "linear_pos", "jitter")
JITTER_RMS = 0.10  # of the mean bone length
_SEED = 20240101


@dataclass(frozen=True)
class Source:
    """Real motion of one skeleton and the reference calibrating it."""

    name: str
    section: str  # "calibration" or "unseen"
    what: str
    motions: Callable[[Path], list[Motion]]
    reference: Callable[[Path, Motion], references.Reference]
    fps: float
    tracked: bool = False  # raw joint tracks: scored as position-space forecasts


def _split(name: str, split: str) -> Callable[[Path], list[Motion]]:
    return lambda d: list(references.builtin_reference(name, d, split).motions)


def _train(name: str) -> Callable[[Path, Motion], references.Reference]:
    return lambda d, m: references.builtin_reference(name, d, "train").on(m.skeleton)


def _bvh(*stems: str) -> Callable[[Path], list[Motion]]:
    return lambda d: [datasets.load_path(d / "cmu_bvh" / f"{s}.bvh")[0] for s in stems]


_BVH_CALIBRATION = ("01_01", "131_01")


def _bvh_reference(d: Path, m: Motion) -> references.Reference:
    """The calibration BVH clips carried onto ``m``'s skeleton (its own file's skeleton)."""
    paths = [d / "cmu_bvh" / f"{s}.bvh" for s in _BVH_CALIBRATION]
    motions = tuple(references._on_skeleton(datasets.load_path(p)[0], m.skeleton) for p in paths)
    return references.Reference(
        motions, f"cmu_bvh {' + '.join(_BVH_CALIBRATION)}", str(d / "cmu_bvh"),
        fingerprint=f"bvh:{references.files_fingerprint(*paths)}",
    )  # fmt: skip


def amc_on_cmu(motion: Motion) -> Motion:
    """An ASF/AMC motion of a CMU subject on the built-in cmu skeleton: same joints and tree,
    exp-maps in the benchmark's layout (the ASF rotations ``C M C^-1``), root position from
    millimetres into the cmu skeleton's unit. The subject's own bone lengths are not kept."""
    cmu = skeletons.get("cmu")
    sk = motion.skeleton
    if sk.joint_names != cmu.joint_names or sk.parents != cmu.parents or motion.expmap is None:
        raise UserError(f"{motion.source}: not a CMU ASF/AMC motion (other joints)")
    J = cmu.num_joints
    frames = motion.expmap.copy()
    rot = frames[:, 3:].reshape(len(frames), J, 3)
    rot[:, [j for j in range(J) if cmu.dof[j] == 0]] = 0.0  # joints the benchmark fixes
    frames[:, :3] *= 1e-3 / mjcf.METERS_PER_UNIT["cmu"]
    return Motion(cmu, motion.fps, expmap=frames, source=motion.source, name=motion.name)


def _amc(d: Path) -> list[Motion]:
    return [amc_on_cmu(m) for m in datasets.load_path(d / "cmu_asfamc" / "01_01.amc")]


SOURCES = (
    Source("cmu train", "calibration", "cmu_mocap_expmap/train (its own reference)",
           _split("cmu", "train"), _train("cmu"), 60.0),
    Source("fish S1 S2", "calibration", "fish training tracks (their own reference)",
           _split("fish", "train"), _train("fish"), 50.0, tracked=True),
    Source("mouse S1 S3 S4", "calibration", "mouse training tracks (their own reference)",
           _split("mouse", "train"), _train("mouse"), 25.0, tracked=True),
    Source("BVH 01_01 131_01", "calibration", "cmu_bvh/01_01.bvh and 131_01.bvh, each on its own "
           "skeleton (both its reference)", _bvh(*_BVH_CALIBRATION), _bvh_reference, 60.0),
    Source("cmu test", "unseen", "cmu_mocap_expmap/test; reference: the train split",
           _split("cmu", "test"), _train("cmu"), 60.0),
    Source("AMC 01_01", "unseen", "cmu_asfamc/01_01.amc on the cmu skeleton; reference: cmu "
           "train", _amc, _train("cmu"), 60.0),
    Source("BVH 131_02", "unseen", "cmu_bvh/131_02.bvh on its own skeleton; reference: "
           "01_01.bvh + 131_01.bvh", _bvh("131_02"), _bvh_reference, 60.0),
    Source("fish S6", "unseen", "fish test tracks; reference: S1 S2",
           _split("fish", "test"), _train("fish"), 50.0, tracked=True),
    Source("mouse S2", "unseen", "mouse test tracks; reference: S1 S3 S4",
           _split("mouse", "test"), _train("mouse"), 25.0, tracked=True),
)  # fmt: skip


@dataclass
class Clip:
    """One window of real motion: its free vector, world root and joint positions."""

    skeleton: Skeleton
    fps: float
    free: np.ndarray
    root: np.ndarray
    positions: np.ndarray  # raw tracks for tracked sources, else forward kinematics
    obs: int
    tracked: bool  # the real window is scored as its raw tracks (position space)


def clips(motion: Motion, fps: float, tracked: bool) -> list[Clip]:
    """The calibration-shaped windows of a motion at ``fps``."""
    obs = int(round(pl.WINDOW_OBSERVED_S * fps))
    pred = int(round(pl.WINDOW_PREDICTED_S * fps))
    stride = int(round(pl.WINDOW_STRIDE_S * fps))
    m = references.resample(motion, fps)
    if m.num_frames < obs + pred:
        return []
    pose = poses.from_motion(m)
    lie = poses.to_lie(pose)
    free = lie.reshape(len(lie), -1)[:, np.flatnonzero(m.skeleton.dof_mask.reshape(-1))]
    positions = m.positions if tracked else poses.positions(pose)
    out = []
    for lo in range(0, m.num_frames - obs - pred + 1, stride):
        hi = lo + obs + pred
        out.append(
            Clip(m.skeleton, fps, free[lo:hi], pose.root[lo:hi], positions[lo:hi], obs, tracked)
        )
    return out


def _position_rollout(c: Clip, positions: np.ndarray, method: str) -> Rollout:
    flat = positions.reshape(len(positions), -1)
    return Rollout(c.skeleton, c.fps, flat[: c.obs], flat[c.obs :], method, space="positions",
                   root=c.root)  # fmt: skip


def _continued(x: np.ndarray, obs: int) -> np.ndarray:
    """``x`` with its frames from ``obs`` on continued at the last observed velocity."""
    out = x.copy()
    k = np.arange(1, len(x) - obs + 1).reshape(-1, *([1] * (x.ndim - 1)))
    out[obs:] = x[obs - 1] + k * (x[obs - 1] - x[obs - 2])
    return out


def rollout_of(c: Clip, kind: str, rng: np.random.Generator) -> Rollout:
    """The real window (``kind="real"``) or one of :data:`FORECASTS` of its observation."""
    obs = c.obs
    if kind == "real":
        if c.tracked:
            return _position_rollout(c, c.positions, "real")
        return Rollout(c.skeleton, c.fps, c.free[:obs], c.free[obs:], "real", root=c.root)
    if kind == "frozen":
        free, root = c.free.copy(), c.root.copy()
        free[obs:], root[obs:] = free[obs - 1], root[obs - 1]
        return Rollout(c.skeleton, c.fps, free[:obs], free[obs:], kind, root=root)
    if kind == "constant_vel":
        free, root = _continued(c.free, obs), _continued(c.root, obs)
        return Rollout(c.skeleton, c.fps, free[:obs], free[obs:], kind, root=root)
    if kind == "linear_pos":
        return _position_rollout(c, _continued(c.positions, obs), kind)
    if kind == "jitter":
        bone = float(np.mean([b for b in c.skeleton.lengths[1:] if b > 0]))
        noise = rng.normal(0.0, JITTER_RMS * bone / np.sqrt(3), size=c.positions[obs:].shape)
        noisy = c.positions.copy()
        noisy[obs:] += noise
        return _position_rollout(c, noisy, kind)
    raise UserError(f"unknown forecast kind {kind!r}")


def auc(real: list[float], other: list[float]) -> float:
    """P(a real window scores above a forecast window), ties counted half."""
    a, b = np.asarray(real)[:, None], np.asarray(other)[None, :]
    return float(np.mean((a > b) + 0.5 * (a == b)))


def spread(items: list, n: int | None) -> list:
    if n is None or len(items) <= n:
        return items
    return [items[i] for i in np.linspace(0, len(items) - 1, n).round().astype(int)]


def evaluate_source(src: Source, data_dir: Path, max_windows: int | None = None) -> dict:
    """Scores of a source's real windows and of the four forecasts of each."""
    rng = np.random.default_rng(_SEED)
    motions = src.motions(data_dir)
    by_clip = []
    for m in motions:
        ref = src.reference(data_dir, m)
        by_clip += [(c, ref) for c in clips(m, src.fps, src.tracked)]
    by_clip = spread(by_clip, max_windows)
    scores: dict[str, list[float]] = {k: [] for k in ("real", *FORECASTS)}
    worst: dict[str, int] = {}
    for c, ref in by_clip:
        for kind in scores:
            report = pl.score(rollout_of(c, kind, rng), ref, timeline=False)
            scores[kind].append(report.score)
            if kind == "real" and report.score < 90:
                term = min(report.data["terms"].items(), key=lambda t: t[1]["factor"])[0]
                worst[term] = worst.get(term, 0) + 1
    real = scores["real"]
    return {
        "section": src.section,
        "what": src.what,
        "windows": len(real),
        "median": float(np.median(real)),
        "p10": float(np.percentile(real, 10)),
        "auc": {k: auc(real, scores[k]) for k in FORECASTS},
        "median_forecast": {k: float(np.median(scores[k])) for k in FORECASTS},
        "below_90_by_term": worst,
    }


def run_sources(data_dir: Path, max_windows: int | None = None,
                names: tuple[str, ...] | None = None) -> dict:  # fmt: skip
    return {s.name: evaluate_source(s, data_dir, max_windows) for s in SOURCES
            if names is None or s.name in names}  # fmt: skip


def format_sources(result: dict) -> list[str]:
    columns = "  ".join(f"{'AUC ' + k:>16}" for k in FORECASTS)
    head = (
        f"{'source':<19} {'windows':>7} {'median':>7} {'p10':>6}  {columns}  below 90: worst term"
    )
    lines = []
    for section, title in (("calibration", "calibration data"), ("unseen", "unseen data")):
        rows = {n: r for n, r in result.items() if r["section"] == section}
        if not rows:
            continue
        lines += ["", title, head]
        for n, r in rows.items():
            aucs = "  ".join(f"{r['auc'][k]:>16.3f}" for k in FORECASTS)
            worst = ", ".join(f"{t} {c}" for t, c in sorted(r["below_90_by_term"].items()))
            lines.append(f"{n:<19} {r['windows']:>7} {r['median']:>7.1f} {r['p10']:>6.1f}  "
                         f"{aucs}  {worst or '-'}")  # fmt: skip
    return lines
