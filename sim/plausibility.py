"""Physical plausibility and naturalness of a rollout, scored against real motion of the skeleton.

Definitions (units, formulas, sources) are in ``docs/plausibility.md``; the version string
:data:`DEFINITIONS_VERSION` goes into every report. In short, on the predicted frames of a
rollout driven through the skeleton's MuJoCo model (:mod:`sim.drive`):

=====================  ======================================================================
``joint_limits``       per-DoF range excess of every moving joint (:mod:`sim.mjcf` ranges)
``self_penetration``   depth of MuJoCo contacts between the body's own geoms
``smoothness``         jerk of root-relative joint positions / the reference motion's
``discontinuity``      jump in velocity at the first forecast frame / observed speed
``freezing``           share of the forecast after which motion energy stays below 5 % of the
                       observed motion's and below real motion's stillest ("converges to a
                       motionless state")
``bone_length``        raw bone-length drift of position-space forecasts (fit residual too)
``spectrum``           power-spectrum KL divergence to the reference (``forecast.metrics``)
``ground_*``           with a root trajectory (humans): penetration, floating, foot skating,
``root_force``         and MuJoCo inverse-dynamics root force / body weight (contacts off)
=====================  ======================================================================

Each metric's reference value is measured on real motion of the same skeleton (the training
split, or ``--reference``), on windows of 1 s observed + 2 s predicted: ``ok`` is its 95th
percentile there. A metric beyond ``ok`` is penalised, ``e = excess / scale`` (``log2`` of the
ratio for ratio metrics), and its factor is ``s = 1 / (1 + e)``; the naturalness score is
``100 * prod(s)`` over the metrics that apply. Per-second timelines score each second of the
forecast the same way, against real motion's one-second blocks. Reference statistics are cached
on disk (``$HMRSIM_CACHE``, else ``$XDG_CACHE_HOME/hmrsim``, else ``~/.cache/hmrsim``), keyed by
the definitions version, the model and the reference files.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import io
import json
import math
import os
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np

from forecast import kinematics
from forecast import metrics as fmetrics
from forecast.errors import UserError
from forecast.motion import Motion
from forecast.rollout import Rollout, write_atomic
from forecast.skeleton import Skeleton
from sim import drive, mjcf
from sim import reference as references
from sim.report import Report

DEFINITIONS_VERSION = "hmrsim-plausibility-2"

# Window shape of the calibration (seconds): what a forecaster sees and what it predicts.
WINDOW_OBSERVED_S = 1.0
WINDOW_PREDICTED_S = 2.0
WINDOW_STRIDE_S = 1.0
# ok: the 99th percentile of real reference windows. Each window faces about ten terms, so at the
# 95th as many as two in five real windows were penalised somewhere (in-sample, more on new data).
OK_PERCENTILE = 99.0
# Freezing: motion energy (mean squared joint speed), smoothed over FREEZE_SMOOTH_S, below this
# fraction of the observed motion's and below FREEZE_STILL of real motion's 5th percentile, to
# the end. Real pauses keep sway and marker noise (CMU's stillest seconds sit at about half of
# that percentile); a forecast that has stopped falls far below a tenth of it.
FREEZE_FRACTION = 0.05
FREEZE_STILL = 0.1
FREEZE_SMOOTH_S = 0.25
SPEED_FLOOR = 0.1  # discontinuity denominator: at least 10 % of the reference's mean speed
# Contacts real motion makes (upper arm on the trunk, thighs together): each body pair may
# penetrate as deep as real reference motion does in all but PAIR_PERCENTILE % of its frames.
PAIR_PERCENTILE = 99.0
# The floor is estimated from the observed frames, so real motion dips below it (marker noise; a
# foot's capsules reach lower when it rolls from heel to toes): the depth below it that real
# predicted frames stay within 99 % of the time is allowed.
GROUND_PERCENTILE = 99.0
# Tracked input: its bones' mean length may move over a forecast by up to this multiple of the
# observed frames' mean bone-length drift (their tracking noise and body proportions) before
# it counts as a stretch; real tracks (fish S6, mouse S2) stay within twice it.
STRETCH_NOISE = 2.0
# Ground contact (PhysDiff-style penetrate / float / skate on the capsule body; the skating
# ratio of Karunratanakul et al. 2023): metres, converted with the model's unit.
FLOAT_TOLERANCE_M = 0.005
CONTACT_HEIGHT_M = 0.05
SKID_SPEED_M_S = 0.5  # 2.5 cm per frame at 20 fps
SKID_INTERVAL_S = 0.05  # ... measured over 1/20 s whatever the frame rate (less noise-bound)
SPECTRUM_MAX_BLOCKS = 128  # one-second blocks of reference motion the spectra compare with
CALIBRATION_SPECTRA = 64  # reference windows whose spectra (and timeline blocks) calibrate

# term: (the metric value it scores, scale, kind, floor of ok). The penalty is the excess over
# ok divided by the scale (so an excess of one scale halves the factor); "log" terms measure the
# excess as log2(value / ok); a scale of None means "ok itself". The floor keeps ok from being
# 0 where real motion never shows the artefact (any trace would otherwise be infinitely bad).
TERMS = {
    "joint_limits": ("frame_excess_deg", 10.0, "linear", 0.5),
    "self_penetration": ("frame_depth_rel", 0.005, "linear", 1e-4),
    "smoothness": ("jerk_ratio", 0.5, "log", 1.0),
    "discontinuity": ("ratio", 1.0, "log", 0.05),
    "freezing": ("frozen_fraction", 0.2, "linear", 0.0),
    "bone_length": ("stretch", 0.02, "linear", 0.01),
    "spectrum": ("kl", None, "linear", 1e-3),
    "ground_penetration": ("mean_depth_rel", 0.005, "linear", 1e-4),
    "floating": ("mean_height_rel", 0.02, "linear", 1e-3),
    "foot_skating": ("ratio", 0.25, "linear", 0.01),
    "root_force": ("excess_rate", 0.25, "linear", 0.01),
}


# ---------------------------------------------------------------------- model context


@dataclass
class Context:
    """Everything scoring needs from a skeleton's model, prepared once."""

    skeleton: Skeleton
    model: mujoco.MjModel  # a private copy: the floor does not collide, flags get toggled
    data: mujoco.MjData
    ranges: mjcf.RangeSet
    capsules: tuple[mjcf.Capsule, ...]
    up: np.ndarray
    floor: float
    size: float
    meters_per_unit: float | None
    species: str
    feet: np.ndarray
    bodies: np.ndarray
    xml_hash: str
    ranges_source: str  # where the joint ranges come from (the report says so)

    @property
    def ground(self) -> bool:
        """Ground metrics apply: a legged species with feet and a known unit (humans)."""
        return self.species == "human" and len(self.feet) > 0 and bool(self.meters_per_unit)

    def unit(self, metres: float) -> float:
        return metres / self.meters_per_unit if self.meters_per_unit else float("nan")


_CONTEXTS: dict[str, Context] = {}


def _own_reference(
    skeleton: Skeleton, reference: references.Reference | None
) -> references.Reference | None:
    """The reference a model is built from: only for a skeleton that is no built-in (nor a
    variant of one), whose ranges can come from nothing else."""
    if reference is None or references.builtin_name(skeleton) is not None:
        return None
    return reference


def context(skeleton: Skeleton, reference: references.Reference | None = None) -> Context:
    """The scoring context of ``skeleton``'s model. A skeleton that is not a built-in gets a
    model built from ``reference`` (per-DoF ranges from its data interval, see
    :mod:`sim.mjcf`); without one it has no ranges."""
    own = _own_reference(skeleton, reference)
    key = mjcf._fingerprint(skeleton) + (f"|{_reference_material(own)}" if own else "")
    if key in _CONTEXTS:
        return _CONTEXTS[key]
    motions = [references._on_skeleton(m, skeleton) for m in own.motions] if own else None
    xml = mjcf.model_xml(skeleton, motions)
    model = copy.deepcopy(mjcf.load_model(skeleton, motions))
    floor_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    if floor_id >= 0:
        # Ground contact is measured geometrically (it needs distances above the floor too).
        model.geom_contype[floor_id] = 0
        model.geom_conaffinity[floor_id] = 0
    species = mjcf.species_for(skeleton)
    up = mjcf.custom_numeric(model, "up")
    floor = mjcf.custom_numeric(model, "floor")
    mpu = mjcf.custom_numeric(model, "meters_per_unit")
    feet_text = mjcf.custom_text(model, "feet") or ""
    feet = np.array([skeleton.joint_index(n) for n in feet_text.split()], dtype=int)
    ranges = mjcf.RangeSet(mjcf.ranges_from_model(model, skeleton))
    base = references.builtin_name(skeleton)
    if not len(ranges):
        ranges_source = "none (no reference motion of this skeleton)"
    elif own is not None:
        ranges_source = f"the data interval of the reference ({own.source})"
    else:
        ranges_source = f"the {base} model's (docs/plausibility.md, section 1)"
    ctx = Context(
        skeleton=skeleton,
        model=model,
        data=mujoco.MjData(model),
        ranges=ranges,
        capsules=species.capsules,
        up=np.asarray(up if up is not None else species.up, dtype=float),
        floor=float(floor[0]) if floor is not None else species.floor,
        size=skeleton.size,
        meters_per_unit=float(mpu[0]) if mpu is not None and mpu[0] > 0 else None,
        species=mjcf.custom_text(model, "species") or species.kind,
        feet=feet,
        bodies=drive.layout(model, skeleton).bodies,
        xml_hash=hashlib.sha1(xml.encode()).hexdigest()[:16],
        ranges_source=ranges_source,
    )
    _CONTEXTS[key] = ctx
    return ctx


# ---------------------------------------------------------------------- per-frame pass


@dataclass
class Contacts:
    """Every penetrating self-contact of a trajectory: its frame, body pair and depth."""

    frame: np.ndarray  # (N,) int
    pair: np.ndarray  # (N,) int: b1 * nbody + b2, b1 < b2
    depth: np.ndarray  # (N,) skeleton units, > 0

    def slice(self, lo: int, hi: int) -> Contacts:
        keep = (self.frame >= lo) & (self.frame < hi)
        return Contacts(self.frame[keep] - lo, self.pair[keep], self.depth[keep])

    def deepest(self, frames: int, allowance: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """Per frame, the largest depth beyond its pair's ``allowance`` (0: none) and that
        pair (-1: none)."""
        excess = self.depth - (allowance[self.pair] if allowance is not None else 0.0)
        keep = excess > 0
        f, e, q = self.frame[keep], excess[keep], self.pair[keep]
        depth, pair = np.zeros(frames), np.full(frames, -1)
        if len(f):
            order = np.lexsort((e, f))  # by frame, then depth: each frame's deepest is last
            f, e, q = f[order], e[order], q[order]
            last = np.r_[np.flatnonzero(np.diff(f)), len(f) - 1]
            depth[f[last]], pair[f[last]] = e[last], q[last]
        return depth, pair


@dataclass
class Series:
    """Per-frame quantities of a trajectory (one MuJoCo pass); metrics slice them."""

    fps: float
    positions: np.ndarray  # (T, J, 3) world joint positions (MuJoCo xpos)
    limit_excess: np.ndarray  # (T, K, 3) radians
    contacts: Contacts
    has_root: bool
    lowest: np.ndarray | None = None  # (T,) lowest body point along up (ground skeletons)
    force_ratio: np.ndarray | None = None  # (T,) root force / weight, NaN at the ends
    bone_drift: np.ndarray | None = None  # (T,) position-space fits
    joint_residual: np.ndarray | None = None
    bone_lengths: np.ndarray | None = None  # (T, B) raw bone lengths of position-space input

    @property
    def rel(self) -> np.ndarray:
        return self.positions - self.positions[:, :1]

    def slice(self, lo: int, hi: int) -> Series:
        def cut(x):
            return None if x is None else x[lo:hi]

        return Series(
            self.fps, self.positions[lo:hi], self.limit_excess[lo:hi],
            self.contacts.slice(lo, hi), self.has_root, cut(self.lowest), cut(self.force_ratio),
            cut(self.bone_drift), cut(self.joint_residual), cut(self.bone_lengths),
        )  # fmt: skip


def _quat_log_diff(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Rotation vector of ``q1^-1 q2`` (local frame), as ``mju_subQuat``; ``(..., 3)``."""
    w1, v1 = q1[..., :1], q1[..., 1:]
    w2, v2 = q2[..., :1], q2[..., 1:]
    w = w1 * w2 + np.sum(v1 * v2, axis=-1, keepdims=True)
    v = w1 * v2 - w2 * v1 - np.cross(v1, v2)
    sign = np.where(w < 0, -1.0, 1.0)  # the shorter way round
    w, v = w * sign, v * sign
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2 * np.arctan2(n, w)
    return v * np.where(n > 1e-12, angle / np.where(n > 1e-12, n, 1.0), 2.0 / np.maximum(w, 1e-12))


def _velocities(model: mujoco.MjModel, qpos: np.ndarray, fps: float, lay: drive.Layout):
    """``qvel`` (centred) and ``qacc`` (second differences) of a qpos trajectory: what
    ``mj_differentiatePos`` gives for consecutive frames, vectorised over time."""
    T = len(qpos)
    back = np.zeros((T, model.nv))
    r = lay.root
    dr = int(model.jnt_dofadr[0])
    back[1:, dr : dr + 3] = np.diff(qpos[:, r : r + 3], axis=0) * fps
    back[1:, dr + 3 : dr + 6] = (
        _quat_log_diff(qpos[:-1, r + 3 : r + 7], qpos[1:, r + 3 : r + 7]) * fps
    )
    if len(lay.joints):
        cols = lay.addresses[:, None] + np.arange(4)
        q = qpos[:, cols]
        dofs = lay.dof_addresses[:, None] + np.arange(3)
        back[1:, dofs.reshape(-1)] = (_quat_log_diff(q[:-1], q[1:]) * fps).reshape(T - 1, -1)
    back[0] = back[1] if T > 1 else 0.0
    qvel = back.copy()
    qvel[:-1] = 0.5 * (back[:-1] + back[1:])
    qacc = np.zeros_like(back)
    qacc[:-1] = (back[1:] - back[:-1]) * fps
    return qvel, qacc


def frame_series(traj: drive.Trajectory, ctx: Context | None = None) -> Series:
    """Run the model over a trajectory: kinematics and self-collision at every frame, inverse
    dynamics (contacts off) when a root trajectory is present on a ground skeleton."""
    ctx = ctx or context(traj.skeleton)
    m, d = ctx.model, ctx.data
    T = traj.num_frames
    qpos = traj.qpos
    ground = traj.has_root and ctx.ground and T >= 3
    xpos = np.empty((T, m.nbody, 3))
    hits: list[tuple[int, np.ndarray, np.ndarray]] = []
    force = np.full((T, 3), np.nan) if ground else None
    flags = int(m.opt.disableflags)
    no_contact = flags | int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    if ground:
        qvel, qacc = _velocities(m, qpos, traj.fps, drive.layout(m, traj.skeleton))
    geom_body = m.geom_bodyid
    # Views and functions bound once: this loop is most of the cost of a score.
    opt, q, xp = m.opt, d.qpos, d.xpos
    inverse, kinematics, collision = mujoco.mj_inverse, mujoco.mj_kinematics, mujoco.mj_collision
    if ground:
        v, a, f = d.qvel, d.qacc, d.qfrc_inverse
    for t in range(T):
        q[:] = qpos[t]
        if ground:
            v[:] = qvel[t]
            a[:] = qacc[t]
            opt.disableflags = no_contact
            inverse(m, d)  # also computes the kinematics the collision needs
            opt.disableflags = flags
            force[t] = f[:3]
        else:
            kinematics(m, d)
        collision(m, d)
        xpos[t] = xp
        if d.ncon:
            dist = d.contact.dist
            k = np.flatnonzero(dist < 0)
            if len(k):
                b1, b2 = geom_body[d.contact.geom1[k]], geom_body[d.contact.geom2[k]]
                hits.append((t, np.minimum(b1, b2) * m.nbody + np.maximum(b1, b2), -dist[k]))
    positions = xpos[:, ctx.bodies]
    excess = ctx.ranges.excess(traj.pose.rotations[:, ctx.ranges.joints]) if len(
        ctx.ranges
    ) else np.zeros((T, 0, 3))  # fmt: skip
    contacts = Contacts(
        np.concatenate([np.full(len(q), t) for t, q, _ in hits]).astype(int) if hits
        else np.zeros(0, dtype=int),
        np.concatenate([q for _, q, _ in hits]).astype(int) if hits else np.zeros(0, dtype=int),
        np.concatenate([e for _, _, e in hits]) if hits else np.zeros(0),
    )  # fmt: skip
    s = Series(traj.fps, positions, excess, contacts, traj.has_root)
    if ground:
        s.lowest = mjcf.lowest_points(positions, ctx.capsules, ctx.up)
        weight = float(np.sum(m.body_mass)) * float(np.linalg.norm(m.opt.gravity))
        ratio = np.linalg.norm(force, axis=1) / weight
        ratio[0] = ratio[-1] = np.nan  # no second difference at the ends
        s.force_ratio = ratio
    if traj.fit is not None:
        s.bone_drift = traj.fit.bone_drift
        s.joint_residual = traj.fit.joint_residual
        s.bone_lengths = traj.fit.bone_lengths
    return s


# ---------------------------------------------------------------------- reference statistics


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
        """The metric's 95th percentile over the reference windows (over their one-second
        blocks for the timeline), at least the term's floor."""
        key, _, _, floor = TERMS[term]
        values = self.windows.get(f"second:{term}.{key}") if per_second else None
        if values is None:
            values = self.windows.get(f"{term}.{key}")
        if values is None or not np.any(np.isfinite(values)):
            return floor
        return max(float(np.nanpercentile(values, OK_PERCENTILE)), floor)

    def median(self, term: str) -> float:
        key = TERMS[term][0]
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


def _jerk(rel: np.ndarray, fps: float) -> np.ndarray:
    """``(T - 3,)`` mean over joints of the jerk magnitude (third difference x fps^3)."""
    if len(rel) < 4:
        return np.zeros(0)
    j = rel[3:] - 3 * rel[2:-1] + 3 * rel[1:-2] - rel[:-3]
    return np.linalg.norm(j, axis=-1).mean(axis=-1) * fps**3


def _speeds(x: np.ndarray, fps: float) -> np.ndarray:
    """``(T - 1, J)`` joint speeds, units / s."""
    return np.linalg.norm(np.diff(x, axis=0), axis=-1) * fps


def _blocks(rel: np.ndarray, fps: float) -> np.ndarray:
    """Consecutive one-second blocks ``(N, B, 3 J)`` of root-relative positions."""
    B = int(round(fps))
    n = len(rel) // B
    return rel[: n * B].reshape(n, B, rel.shape[1] * rel.shape[2])


def _cache_dir() -> Path:
    if os.environ.get("HMRSIM_CACHE"):
        return Path(os.environ["HMRSIM_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "hmrsim"


def _reference_material(ref: references.Reference) -> str:
    """What identifies a reference's data: its files' fingerprint, else (motions made in
    memory) a digest of their content."""
    if ref.fingerprint is not None:
        return ref.fingerprint
    digest = hashlib.sha1()
    for m in ref.motions:
        digest.update(np.ascontiguousarray(m.expmap if m.expmap is not None else m.positions))
    return digest.hexdigest()


def _reference_key(ctx: Context, ref: references.Reference, fps: float) -> str:
    """Definitions version, model, skeleton, frame rate and the reference's files."""
    text = json.dumps([DEFINITIONS_VERSION, ctx.xml_hash, mjcf._fingerprint(ctx.skeleton),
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


# ---------------------------------------------------------------------- metrics


@dataclass
class Evaluation:
    values: dict[str, dict[str, float | int | None]]
    frame: dict[str, np.ndarray]  # per predicted frame: what the timeline aggregates
    notes: list[str]


def _smoothed_energy(rel: np.ndarray, fps: float) -> np.ndarray:
    """Per frame (from the second), the mean squared joint speed averaged over the last
    FREEZE_SMOOTH_S (trailing window), units^2 / s^2."""
    energy = (_speeds(rel, fps) ** 2).mean(axis=1)
    w = max(1, int(round(FREEZE_SMOOTH_S * fps)))
    csum = np.concatenate([[0.0], np.cumsum(energy)])
    idx = np.arange(len(energy))
    start = np.maximum(idx - w + 1, 0)
    return (csum[idx + 1] - csum[start]) / (idx + 1 - start)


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


# ---------------------------------------------------------------------- score


def term_factor(
    term: str,
    value: float | None,
    stats: ReferenceStats,
    per_second: bool = False,
    noise_ok: float = 0.0,
) -> dict:
    """``{value, ok, penalty, factor}`` of one score term; ``noise_ok``: a floor of ``ok`` the
    rollout's own observed frames set (their noise)."""
    key, scale, kind, _ = TERMS[term]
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
    for term, (key, *_rest) in TERMS.items():
        if term not in values or values[term].get(key) is None:
            continue
        noise_ok = values[term].get("noise_ok") or 0.0
        terms[term] = {
            "input": key,
            **term_factor(term, values[term][key], stats, per_second, noise_ok),
        }
        total *= terms[term]["factor"]
    return 100.0 * total, terms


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


def _timeline(ev: Evaluation, s: Series, obs: int, stats: ReferenceStats) -> dict:
    """Per-second values of the per-frame metrics and of the score (each second scored with
    the ``ok`` of real motion's one-second blocks; the discontinuity counts in the first)."""
    blocks = _second_values(ev, s, obs, stats)
    out: dict[str, list] = {"second": list(range(1, len(blocks) + 1)), "score": []}
    terms = sorted({t for b in blocks for t in b}, key=list(TERMS).index)
    for t in terms:
        key = TERMS[t][0]
        out[t] = [b.get(t, {}).get(key) for b in blocks]
    for k, b in enumerate(blocks):
        if k == 0 and "discontinuity" in ev.values:
            b = {**b, "discontinuity": ev.values["discontinuity"]}
        out["score"].append(score_terms(b, stats, per_second=True)[0])
    # What real motion reaches in one second (95th percentile): the band plots draw.
    out["ok"] = {t: stats.ok(t, per_second=True) for t in terms}
    return out


def resolve_reference(
    skeleton: Skeleton, reference: str | Path | None = None, data_dir: str | Path | None = None
) -> references.Reference:
    """The reference motion for ``skeleton``: ``reference`` (a file or folder), else the
    training split of its dataset in ``data_dir`` (or ``$HMRSIM_DATA``)."""
    if reference is not None:
        return references.load_reference(reference, skeleton)
    base = references.builtin_name(skeleton)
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
    if not spectra:
        notes.append("spectrum: skipped")
    data = {
        "definitions_version": DEFINITIONS_VERSION,
        "skeleton": sk.name,
        "method": rollout.method,
        "space": rollout.space,
        "fps": rollout.fps,
        "frames": {"observed": len(rollout.observed), "predicted": len(rollout.predicted)},
        "has_root": traj.has_root,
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
            frames = kinematics.pack(kinematics.positions_to_lie(points, rollout.skeleton),
                                     rollout.skeleton)  # fmt: skip
        return frames[:, kinematics.rotation_channels(rollout.skeleton)]

    out = fmetrics.versus_ground_truth(rotations(rollout.predicted), rotations(gt), block)
    return {"quantity": "joint rotations (rad)", "block_frames": block, **out}


# Reference statistics shipped with the package, so rollouts of the built-in skeletons can be
# scored with no data folder: the training split of each dataset at its own frame rate.
SHIPPED_REFERENCES = {"cmu": ("cmu", 60.0), "fish": ("fish", 50.0), "mouse": ("mouse", 25.0)}


def _shipped_path(name: str, fps: float):
    return resources.files("sim") / "assets" / "reference" / f"{name}_{fps:g}fps.npz"


def shipped_stats(skeleton: Skeleton, fps: float) -> ReferenceStats | None:
    """The shipped statistics for a built-in skeleton at ``fps``, if there are any."""
    base = references.builtin_name(skeleton)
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
