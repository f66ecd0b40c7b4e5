"""Validity and speed of the plausibility score (``sim.plausibility``).

1. Real motion scores as real (:mod:`bench.sources`): every real source in the data folder, in
   two sections, calibration data (what the references are made of) and unseen data (everything
   else), cut into windows of the calibration's shape (1 s observed + 2 s predicted, every
   second) and scored as if the real future were a forecast; per source the median, the 10th
   percentile and the AUC against frozen, constant-velocity, linear-position and jittered
   forecasts of the same observations. There are no H3.6M recordings here: h36m reports its
   joint ranges' false-alarm rate on the H3.6M marginals instead.
2. Controlled corruptions lower the score monotonically in their magnitude and move the metric
   that names them the most (largest increase of its score penalty over the clean windows):

   ================  ================================================================  =========
   freezing          pose held from a point of the forecast (magnitude: share frozen)   CMU
   jitter            Gaussian noise on every joint rotation (std, degrees)              CMU
   over_rotation     elbows bent backwards past their range (degrees beyond it)        CMU
   bone_stretch      position-space forecast whose bones grow to (1 + m) x by the end    CMU
   arm_through_torso left upper arm turned toward the spine (fraction of the way)       CMU
   fish_fold         extra lateral bend spread over the body (total, degrees)           fish
   ================  ================================================================  =========

3. Speed: scoring a 1,250-frame h36m rollout with a root trajectory (every metric but the
   spectra), pinned to one CPU core, median of repeated runs after a warm-up.

Use: ``hmrsim bench plausibility [--json OUT] [--data-dir DIR] [--windows N]``, or :func:`run`.
"""

from __future__ import annotations

import os
import statistics
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from bench import sources as real_sources
from forecast import poses
from forecast import skeleton as skeletons
from forecast.errors import UserError
from forecast.lie import minimal_rotation
from forecast.motion import Motion
from forecast.rollout import Rollout
from forecast.skeleton import Skeleton
from sim import mjcf
from sim import plausibility as pl
from sim import reference as references

CORRUPTIONS = {
    "freezing": ("cmu", (0.4, 0.6, 0.8, 1.0), "fraction of the forecast frozen", "freezing"),
    "jitter": ("cmu", (0.5, 1.0, 2.0, 4.0), "noise std, degrees", "smoothness"),
    "over_rotation": ("cmu", (10.0, 20.0, 40.0, 80.0), "elbow degrees beyond the range",
                      "joint_limits"),
    "bone_stretch": ("cmu", (0.05, 0.1, 0.2, 0.4), "final relative bone stretch", "bone_length"),
    "arm_through_torso": ("cmu", (0.6, 0.7, 0.8, 0.9), "fraction turned toward the spine",
                          "self_penetration"),
    "fish_fold": ("fish", (360.0, 420.0, 480.0, 540.0), "total extra bend, degrees",
                  "self_penetration"),
}  # fmt: skip
_RNG_SEED = 20230601


# ---------------------------------------------------------------------- windows


class Window:
    """One real window: its motion, frames and the free / pose arrays sliced from it."""

    def __init__(self, motion: Motion, pose: poses.Pose, free: np.ndarray, lo: int, obs: int,
                 pred: int) -> None:  # fmt: skip
        self.motion, self.lo, self.obs, self.pred = motion, lo, obs, pred
        hi = lo + obs + pred
        self.pose = pose.slice(lo, hi)
        self.free = free[lo:hi]
        self.skeleton = motion.skeleton
        self.label = f"{motion.name}@{lo}"

    def rollout(self, free: np.ndarray | None = None, root: np.ndarray | None = None,
                method: str = "real") -> Rollout:  # fmt: skip
        free = self.free if free is None else free
        root = self.pose.root if root is None else root
        return Rollout(self.skeleton, self.motion.fps, free[: self.obs], free[self.obs :],
                       method, root=root)  # fmt: skip


def windows_of(motions: Sequence[Motion], fps: float) -> list[Window]:
    obs = int(round(pl.WINDOW_OBSERVED_S * fps))
    pred = int(round(pl.WINDOW_PREDICTED_S * fps))
    stride = int(round(pl.WINDOW_STRIDE_S * fps))
    out = []
    for m in motions:
        m = references.resample(m, fps)
        if m.num_frames < obs + pred:
            continue
        pose = poses.from_motion(m)
        free = _free_from_pose(pose)
        for lo in range(0, m.num_frames - obs - pred + 1, stride):
            out.append(Window(m, pose, free, lo, obs, pred))
    return out


def _free_from_pose(pose: poses.Pose) -> np.ndarray:
    """The free vector of a pose trajectory (numpy; ``kinematics.pack`` of its Lie form)."""
    lie = poses.to_lie(pose)
    sk = pose.skeleton
    return lie.reshape(len(lie), -1)[:, np.flatnonzero(sk.dof_mask.reshape(-1))]


# ---------------------------------------------------------------------- corruptions


def _rotation_columns(sk: Skeleton) -> dict[int, list[int]]:
    """Free-vector columns of each moving joint's rotation components."""
    cols, i = {}, 0
    for j in range(sk.num_joints):
        n = int(sk.dof_mask[j].sum())
        if j > 0 and n:
            cols[j] = list(range(i, i + n))
        i += n
    return cols


def _with_rotations(w: Window, R: np.ndarray) -> np.ndarray:
    """The window's free vector with its predicted frames' rotations replaced by ``R``."""
    pose = poses.Pose(w.skeleton, w.pose.root, R)
    free = _free_from_pose(pose)
    free[: w.obs] = w.free[: w.obs]
    return free


RAMP_S = 0.5


def _ramp(w: Window) -> np.ndarray:
    """``(pred,)`` smoothstep from 0 to 1 over the first RAMP_S of the forecast: corruptions
    grow in smoothly, as a forecaster drifts, so that the jump at the first forecast frame (the
    discontinuity metric) is not what they test."""
    u = np.minimum(1.0, np.arange(1, w.pred + 1) / (RAMP_S * w.motion.fps))
    return u * u * (3 - 2 * u)


def corrupt(name: str, w: Window, m: float, rng: np.random.Generator) -> Rollout:
    """The window's rollout with corruption ``name`` of magnitude ``m`` on its forecast."""
    sk, obs = w.skeleton, w.obs
    free, root = w.free.copy(), w.pose.root.copy()
    ramp = _ramp(w)
    if name == "freezing":
        k = obs + int(round((1 - m) * w.pred))
        k = min(k, obs + w.pred - 1)
        free[k:], root[k:] = free[k], root[k]
        return w.rollout(free, root, "frozen")
    if name == "jitter":
        cols = [c for cs in _rotation_columns(sk).values() for c in cs]
        noise = rng.normal(0.0, np.radians(m), size=(w.pred, len(cols)))
        free[obs:, cols] += noise * ramp[:, None]
        return w.rollout(free, root, "jitter")
    if name == "over_rotation":
        R = w.pose.rotations.copy()
        ranges = mjcf.RangeSet(mjcf.joint_ranges(sk))
        # Elbows only: a knee bent past its range also shortens the leg, which lifts the feet
        # (floating), so it would not test the range alone.
        for joint in ("lradius", "rradius"):
            k = ranges.names.index(joint)
            single = mjcf.RangeSet({joint: ranges.ranges[joint]})
            j = ranges.ranges[joint].index
            c = single.best_coordinates(R[obs:, j : j + 1])[:, 0]
            # Shift the hinge angle so that even its largest value is m degrees past the lower
            # limit (hyper-extension), keeping the motion.
            c[:, 0] -= (c[:, 0].max() - ranges.lower[k, 0] + np.radians(m)) * ramp
            M = _euler_matrix(c)
            R[obs:, j] = ranges.P[k] @ M @ ranges.Q[k].T
        return w.rollout(_with_rotations(w, R), root, "over-rotated")
    if name == "bone_stretch":
        P = poses.positions(w.pose)
        out = P.copy()
        grow = 1.0 + m * (np.arange(1, w.pred + 1) / w.pred)
        for j in range(1, sk.num_joints):
            p = sk.parents[j]
            out[obs:, j] = out[obs:, p] + (P[obs:, j] - P[obs:, p]) * grow[:, None]
        flat = out.reshape(len(out), -1)
        return Rollout(sk, w.motion.fps, flat[:obs], flat[obs:], "stretched", space="positions",
                       root=root)  # fmt: skip
    if name == "arm_through_torso":
        R = w.pose.rotations.copy()
        G = _globals(R, sk)
        P = poses.positions(w.pose)
        arm, spine = sk.joint_index("lhumerus"), sk.joint_index("upperback")
        parent = sk.parents[arm]
        d = G[obs:, arm] @ np.array([1.0, 0.0, 0.0])
        target = P[obs:, spine] - P[obs:, arm]
        target /= np.linalg.norm(target, axis=-1, keepdims=True)
        new = _slerp_dirs(d, target, m * ramp[:, None])
        turn = minimal_rotation(d, new)
        R[obs:, arm] = np.swapaxes(G[obs:, parent], -1, -2) @ turn @ G[obs:, arm]
        return w.rollout(_with_rotations(w, R), root, "arm-through-torso")
    if name == "fish_fold":
        cols = _rotation_columns(sk)
        extra = np.radians(m) / len(cols)
        for cs in cols.values():
            free[obs:, cs[-1]] += extra * ramp  # the last component of a 2-DoF bone: w_z
        return w.rollout(free, root, "folded")
    raise UserError(f"unknown corruption {name!r}")


def _euler_matrix(c: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler("xyz", c).as_matrix()


def _globals(R: np.ndarray, sk: Skeleton) -> np.ndarray:
    G = np.empty_like(R)
    G[:, 0] = R[:, 0]
    for j in range(1, sk.num_joints):
        G[:, j] = G[:, sk.parents[j]] @ R[:, j]
    return G


def _slerp_dirs(a: np.ndarray, b: np.ndarray, f: np.ndarray) -> np.ndarray:
    cos = np.clip(np.sum(a * b, axis=-1, keepdims=True), -1.0, 1.0)
    ang = np.arccos(cos)
    sin = np.maximum(np.sin(ang), 1e-12)
    out = (np.sin((1 - f) * ang) * a + np.sin(f * ang) * b) / sin
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


# ---------------------------------------------------------------------- the benchmark


def _reference(name: str, data_dir: Path, fps: float):
    ref = references.builtin_reference(name, data_dir, "train")
    sk = ref.motions[0].skeleton
    return sk, pl.reference_stats(sk, ref, fps)


def h36m_ranges(data_dir: Path) -> dict:
    """The h36m joint ranges' false-alarm rate per joint on the real H3.6M marginals (the share
    of samples outside), or a note where the file is absent."""
    R = references.h36m_marginal_rotations(data_dir)
    if R is None:
        return {"note": f"no {references.H36M_MARGINALS} in the data folder"}
    ranges = mjcf.RangeSet(mjcf.joint_ranges(skeletons.get("h36m")))
    rate = np.mean(ranges.excess(R[:, ranges.joints]).max(axis=-1) > 0, axis=0)
    return {
        "samples": len(R),
        "false_alarm": dict(zip(ranges.names, map(float, rate), strict=True)),
        "max_false_alarm": float(rate.max()),
        "worst_joint": ranges.names[int(np.argmax(rate))],
    }


def corruption(name: str, data_dir: Path, max_windows: int | None = 12) -> dict:
    skeleton_name, magnitudes, unit, metric = CORRUPTIONS[name]
    test = list(references.builtin_reference(skeleton_name, data_dir, "test").motions)
    fps = test[0].fps
    sk, stats = _reference(skeleton_name, data_dir, fps)
    wins = real_sources.spread(
        windows_of([references._on_skeleton(m, sk) for m in test], fps), max_windows
    )
    rng = np.random.default_rng(_RNG_SEED)
    clean = [pl.score(w.rollout(), stats, timeline=False) for w in wins]
    # The baseline is the same corruption at magnitude 0 (for bone_stretch: the clean windows
    # as a position-space forecast), so only the corruption's own effect is measured.
    base = _penalties([pl.score(corrupt(name, w, 0.0, rng), stats, timeline=False)
                       for w in wins])  # fmt: skip
    scores, values, moved = [], [], []
    for m in magnitudes:
        reports = [pl.score(corrupt(name, w, m, rng), stats, timeline=False) for w in wins]
        scores.append(float(np.median([r.score for r in reports])))
        key = pl.TERMS[metric].key
        values.append(float(np.median([r.data["metrics"].get(metric, {}).get(key) or 0.0
                                       for r in reports])))  # fmt: skip
        pen = _penalties(reports)
        moved.append({t: pen.get(t, 0.0) - base.get(t, 0.0) for t in set(pen) | set(base)})
    largest = [max(d, key=d.get) for d in moved]
    return {
        "skeleton": skeleton_name,
        "magnitudes": list(magnitudes),
        "unit": unit,
        "scores": scores,
        "clean_score": float(np.median([r.score for r in clean])),
        "metric": metric,
        "metric_values": values,
        "windows": len(wins),
        "monotonic": bool(all(a > b for a, b in zip(scores, scores[1:], strict=False))),
        "moves_most": largest,
        "penalty_increase": [{t: round(v, 4) for t, v in sorted(d.items())} for d in moved],
    }


def _penalties(reports: list[pl.Report]) -> dict[str, float]:
    out: dict[str, list[float]] = {}
    for r in reports:
        for t, v in r.data["terms"].items():
            out.setdefault(t, []).append(v["penalty"])
    return {t: float(np.median(v)) for t, v in out.items()}


def speed(data_dir: Path, repeats: int = 7) -> dict:
    """Seconds to score a 1,250-frame h36m rollout (all metrics but the spectra), one core."""
    fps, frames = 25.0, 1250
    ref = references.builtin_reference("h36m", data_dir, "train")
    sk = ref.motions[0].skeleton
    stats = pl.reference_stats(sk, ref, fps)
    held_out = references.builtin_reference("h36m", data_dir, "test").motions
    pose = _concatenated_pose([references.resample(m, fps) for m in held_out], frames + 50)
    free = _free_from_pose(pose)
    rollout = Rollout(sk, fps, free[:50], free[50 : 50 + frames], "speed-test",
                      root=pose.root[: 50 + frames])  # fmt: skip
    pinned = _pin_one_core()
    try:
        pl.score(rollout, stats, spectra=False, timeline=False)  # warm-up: caches, model copy
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            pl.score(rollout, stats, spectra=False, timeline=False)
            times.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        pl.score(rollout, stats, spectra=True, timeline=True)
        with_spectra = time.perf_counter() - t0
    finally:
        _restore_cores(pinned)
    return {
        "score_1250_frames_h36m_s": float(statistics.median(times)),
        # Other processes only ever slow a run down: the fastest is the machine's own cost.
        "fastest_s": float(min(times)),
        "with_spectra_and_timeline_s": with_spectra,
        "repeats": repeats,
        "one_core": pinned is not None,
        "rollout": "h36m, 50 observed + 1250 predicted frames at 25 fps, with root trajectory "
        f"(CMU test motion re-targeted), reference: {stats.source}",
    }


def _concatenated_pose(motions: list[Motion], frames: int) -> poses.Pose:
    parts = [poses.from_motion(m) for m in motions]
    root = np.concatenate([p.root for p in parts])
    R = np.concatenate([p.rotations for p in parts])
    reps = int(np.ceil(frames / len(root)))
    return poses.Pose(parts[0].skeleton, np.tile(root, (reps, 1))[:frames],
                      np.tile(R, (reps, 1, 1, 1))[:frames])  # fmt: skip


def _pin_one_core():
    if not hasattr(os, "sched_setaffinity"):
        return None
    before = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {min(before)})
    return before


def _restore_cores(before) -> None:
    if before is not None:
        os.sched_setaffinity(0, before)


def run(data_dir: str | Path | None = None, *, max_windows: int | None = None,
        corruption_windows: int | None = 12, corruptions: Sequence[str] | None = None,
        source_names: tuple[str, ...] | None = None, timing: bool = True) -> dict:  # fmt: skip
    """The whole benchmark as a dict (see the module docstring)."""
    data_dir = Path(data_dir) if data_dir else references.default_data_dir()
    if data_dir is None or not Path(data_dir).is_dir():
        raise UserError("the plausibility benchmark needs real motion: pass --data-dir DIR")
    out: dict = {
        "definitions_version": pl.DEFINITIONS_VERSION,
        "protocol": f"windows of {pl.WINDOW_OBSERVED_S:g} s observed + "
        f"{pl.WINDOW_PREDICTED_S:g} s predicted every {pl.WINDOW_STRIDE_S:g} s; reference: "
        "each source's calibration data",
        "split": real_sources.__doc__.split("The data are split as follows. ")[1].strip(),
        "sources": real_sources.run_sources(data_dir, max_windows, source_names),
        "h36m_ranges": h36m_ranges(data_dir),
        "corruptions": {
            name: corruption(name, data_dir, corruption_windows)
            for name in (corruptions or CORRUPTIONS)
        },
    }
    if timing:
        out["speed"] = speed(data_dir)
    return out


def format_table(result: dict) -> str:
    lines = [f"plausibility score validity ({result['definitions_version']}; {result['protocol']})"]
    lines += real_sources.format_sources(result["sources"])
    h = result["h36m_ranges"]
    lines += ["", "h36m (no recordings): " + (
        h["note"] if "note" in h else f"joint ranges' false-alarm rate on {h['samples']} real "
        f"H3.6M marginal samples per joint: at most {100 * h['max_false_alarm']:.2f} % "
        f"({h['worst_joint']})")]  # fmt: skip
    lines += ["", f"{'corruption':<18} {'clean':>6}  scores at magnitudes (unit)  -> metric"]
    for name, c in result["corruptions"].items():
        pairs = ", ".join(f"{m:g}: {s:.1f}" for m, s in zip(c["magnitudes"], c["scores"],
                                                             strict=True))  # fmt: skip
        named = all(x == c["metric"] for x in c["moves_most"])
        lines.append(
            f"{name:<18} {c['clean_score']:>6.1f}  {pairs} ({c['unit']})  -> {c['metric']} "
            f"{'moves most' if named else 'NOT the largest: ' + ','.join(c['moves_most'])}"
            f"{'' if c['monotonic'] else ' (NOT monotonic)'}"
        )
    if "speed" in result:
        s = result["speed"]
        cores = "one core" if s["one_core"] else "all cores"
        lines += [
            "",
            f"speed: {s['score_1250_frames_h36m_s'] * 1e3:.1f} ms (median; fastest "
            f"{s['fastest_s'] * 1e3:.1f} ms) to score 1,250 h36m frames without spectra "
            f"({cores}; with spectra and timeline {s['with_spectra_and_timeline_s'] * 1e3:.0f} ms)",
        ]
    return "\n".join(lines)
