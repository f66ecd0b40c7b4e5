"""The per-frame pass of a trajectory through the model, and the per-frame quantities built on it
(jerk, speeds, motion energy, one-second blocks)."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from forecast import poses
from sim import drive, mjcf
from sim.plausibility.context import Context, context
from sim.plausibility.definitions import FREEZE_SMOOTH_S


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


def _velocities(model: mujoco.MjModel, qpos: np.ndarray, fps: float, lay: drive.Layout):
    """``qvel`` (centred) and ``qacc`` (second differences) of a qpos trajectory: what
    ``mj_differentiatePos`` gives for consecutive frames, vectorised over time."""
    T = len(qpos)
    back = np.zeros((T, model.nv))
    r = lay.root
    dr = int(model.jnt_dofadr[0])
    back[1:, dr : dr + 3] = np.diff(qpos[:, r : r + 3], axis=0) * fps
    back[1:, dr + 3 : dr + 6] = (
        poses.quat_difference(qpos[:-1, r + 3 : r + 7], qpos[1:, r + 3 : r + 7]) * fps
    )
    if len(lay.joints):
        cols = lay.addresses[:, None] + np.arange(4)
        q = qpos[:, cols]
        dofs = lay.dof_addresses[:, None] + np.arange(3)
        back[1:, dofs.reshape(-1)] = (poses.quat_difference(q[:-1], q[1:]) * fps).reshape(T - 1, -1)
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


def _smoothed_energy(rel: np.ndarray, fps: float) -> np.ndarray:
    """Per frame (from the second), the mean squared joint speed averaged over the last
    FREEZE_SMOOTH_S (trailing window), units^2 / s^2."""
    energy = (_speeds(rel, fps) ** 2).mean(axis=1)
    w = max(1, int(round(FREEZE_SMOOTH_S * fps)))
    csum = np.concatenate([[0.0], np.cumsum(energy)])
    idx = np.arange(len(energy))
    start = np.maximum(idx - w + 1, 0)
    return (csum[idx + 1] - csum[start]) / (idx + 1 - start)
