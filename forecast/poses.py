"""Poses in numpy (float64): the one home of the maps that data and simulation use.

A :class:`Pose` holds, per frame, the root frame's world position ``t_0`` and every bone frame's
rotation ``R_j = exp(omega_j)`` relative to its parent's (the root's: to the world); with the
constant ``skeleton.bone_t`` that is all forward kinematics and a MuJoCo model's qpos need. The
conventions are :mod:`forecast.lie`'s; the Lie form and its free vector are
:mod:`forecast.kinematics`', whose torch maps (forward kinematics,
:func:`~forecast.kinematics.unpack`) carry gradients for training. Everything here serves
recordings and rollouts, so it is numpy:

* exp-maps: ``R_j = C_parent^T exp(-r_j) C_j`` (:func:`from_expmap`, :func:`expmap_to_lie`), exact;
* joint positions: :func:`from_positions` / :func:`positions_to_lie`, the fit below;
* free vectors: :func:`from_free`, through :func:`forecast.kinematics.unpack`;
* quaternions in MuJoCo's order ``(w, x, y, z)`` with ``w >= 0``, every conversion through
  ``scipy.spatial.transform.Rotation`` (its series near 0 are exact there).

The positions fit. A joint that can move is fitted to the joints rigidly attached to it: its
children, and the descendants reached through joints that cannot move, at their rest positions
in its frame (every 0-DoF joint between at its rest rotation). Several directions: the rotation
that best maps those rest vectors onto the observed ones (Kabsch, least squares on the joint
positions, so each target counts by its bone's length and a short, noisy bone cannot turn a
pelvis); one direction: the least rotation from the rest direction (no twist, which positions
cannot show). Fixed joints with children (CMU's hip joints and clavicles, H3.6M's thumb and
wrist ends) keep their rest rotation: that is what the free vector and the welded model can
show, and their children's directions count toward the nearest moving ancestor's frame instead.
Bone lengths are the skeleton's, so positions that stretch bones are projected onto it.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial.transform import Rotation

from forecast import kinematics, lie
from forecast.errors import UserError
from forecast.skeleton import Skeleton

if TYPE_CHECKING:
    from forecast.motion import Motion


@dataclass(frozen=True, eq=False)
class Pose:
    """``root (T, 3)``: world position of the root frame; ``rotations (T, J, 3, 3)``: each bone
    frame relative to its parent's (the root's relative to the world)."""

    skeleton: Skeleton
    root: np.ndarray
    rotations: np.ndarray
    quats: np.ndarray | None = None  # (T, J, 4) the same rotations as quaternions, if known

    @property
    def num_frames(self) -> int:
        return len(self.root)

    def slice(self, start: int, stop: int) -> Pose:
        q = None if self.quats is None else self.quats[start:stop]
        return Pose(self.skeleton, self.root[start:stop], self.rotations[start:stop], q)


# ------------------------------------------------------------------ quaternions


def _from_scipy(q_xyzw: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    q = np.concatenate([q_xyzw[:, 3:], q_xyzw[:, :3]], axis=1).reshape(*shape, 4)
    return q * np.where(q[..., :1] < 0, -1.0, 1.0)


def _to_scipy(q: np.ndarray) -> Rotation:
    flat = np.asarray(q, dtype=np.float64).reshape(-1, 4)
    return Rotation.from_quat(np.concatenate([flat[:, 1:], flat[:, :1]], axis=1))


def rotmat_to_quat(R: np.ndarray) -> np.ndarray:
    """Quaternions ``(..., 4)`` of rotation matrices ``(..., 3, 3)``."""
    R = np.asarray(R, dtype=np.float64)
    return _from_scipy(Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat(), R.shape[:-2])


def rotvec_to_quat(omega: np.ndarray) -> np.ndarray:
    """Quaternions ``(..., 4)`` of ``exp(omega)``, straight from rotation vectors ``(..., 3)``."""
    omega = np.asarray(omega, dtype=np.float64)
    return _from_scipy(Rotation.from_rotvec(omega.reshape(-1, 3)).as_quat(), omega.shape[:-1])


def quat_to_rotmat(q: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` of quaternions ``(..., 4)``."""
    return _to_scipy(q).as_matrix().reshape(*np.shape(q)[:-1], 3, 3)


def quat_angle(q: np.ndarray) -> np.ndarray:
    """Rotation angles (radians, in [0, pi]) of unit quaternions ``(..., 4)``, accurate at 0
    (an arccos of the trace is blind below about 1e-8 rad)."""
    return 2 * np.arctan2(np.linalg.norm(q[..., 1:], axis=-1), np.abs(q[..., 0]))


def quat_difference(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Rotation vectors ``(..., 3)`` of ``q1^-1 q2`` (in ``q1``'s frame, the shorter way round),
    what ``mju_subQuat`` gives."""
    return (_to_scipy(q1).inv() * _to_scipy(q2)).as_rotvec().reshape(*np.shape(q1)[:-1], 3)


# ------------------------------------------------------------------ poses from the Lie form


def _check_frames(x: np.ndarray, shape: tuple[int, ...], what: str, skeleton: Skeleton):
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 1 + len(shape) or x.shape[1:] != shape:
        expected = ", ".join(map(str, ("T", *shape)))
        raise UserError(
            f"{what} of shape {x.shape}, expected ({expected}) for skeleton {skeleton.name!r}"
        )
    if not np.all(np.isfinite(x)):
        bad = int(np.argwhere(~np.isfinite(x.reshape(len(x), -1)))[0, 0])
        raise UserError(f"{what}: NaN or inf in frame {bad}")
    return x


def _fixed(skeleton: Skeleton) -> list[int]:
    return [j for j in range(1, skeleton.num_joints) if skeleton.dof[j] == 0]


def from_lie(lie_params: np.ndarray, skeleton: Skeleton) -> Pose:
    """From the full Lie form ``(T, J, 6)``: ``R_j = exp(omega_j)``, ``t_0 = V(omega_0) nu_0``."""
    x = _check_frames(lie_params, (skeleton.num_joints, 6), "Lie parameters", skeleton)
    root = np.einsum("tij,tj->ti", lie.so3_left_jacobian(x[:, 0, :3]), x[:, 0, 3:])
    return Pose(skeleton, root, lie.so3_exp(x[..., :3]))


def from_free(free: np.ndarray, skeleton: Skeleton) -> Pose:
    """From the free vector ``(T, num_free)`` the models see (:func:`kinematics.unpack`)."""
    x = _check_frames(free, (skeleton.num_free,), "free Lie parameters", skeleton)
    full = kinematics.unpack(x, skeleton)
    pose = from_lie(full, skeleton)
    fixed = _fixed(skeleton)
    pose.rotations[:, fixed] = np.asarray(skeleton.rest_rotation)[fixed]  # exactly, not to rounding
    # The moving joints' quaternions straight from the rotation vectors (one rounding fewer).
    return Pose(skeleton, pose.root, pose.rotations, rotvec_to_quat(full[..., :3]))


def _expmap_pose(e: np.ndarray, skeleton: Skeleton) -> tuple[np.ndarray, np.ndarray]:
    """Root positions and relative rotations of exp-map frames ``(N, 3 + 3 J)``."""
    J = skeleton.num_joints
    L = lie.so3_exp(-e[:, 3:].reshape(len(e), J, 3))
    C = np.asarray(skeleton.align)
    parent_C = C[[max(p, 0) for p in skeleton.parents]].copy()
    parent_C[0] = np.eye(3)
    return e[:, :3] + skeleton.bone_t[0], np.swapaxes(parent_C, -1, -2) @ L @ C


def from_expmap(expmap: np.ndarray, skeleton: Skeleton) -> Pose:
    """From exp-map frames ``(T, 3 + 3 J)`` (root position, then local rotations); exact."""
    e = _check_frames(expmap, (3 + 3 * skeleton.num_joints,), "exp-map frames", skeleton)
    root, R = _expmap_pose(e, skeleton)
    return Pose(skeleton, root, R)


def from_motion(motion: Motion) -> Pose:
    """A recorded motion's poses (exp-map recordings exactly, tracks fitted with no floor)."""
    if motion.expmap is not None:
        return from_expmap(motion.expmap, motion.skeleton)
    return from_positions(motion.positions, motion.skeleton)


def _lie(root: np.ndarray, R: np.ndarray, skeleton: Skeleton) -> np.ndarray:
    """The full Lie form ``(N, J, 6)`` of root positions ``(N, 3)`` and rotations."""
    omega = lie.so3_log(R)
    t = np.broadcast_to(np.asarray(skeleton.bone_t), R.shape[:-1]).copy()
    t[:, 0] = root
    nu = np.einsum("njab,njb->nja", lie.so3_left_jacobian_inverse(omega), t)
    return np.concatenate([omega, nu], axis=-1)


def to_lie(pose: Pose) -> np.ndarray:
    """The full Lie form ``(T, J, 6)`` of a pose trajectory."""
    return _lie(pose.root, pose.rotations, pose.skeleton)


def positions(pose: Pose) -> np.ndarray:
    """Forward kinematics (eq. 2): joint positions ``(T, J, 3)``."""
    sk = pose.skeleton
    G = np.empty((pose.num_frames, sk.num_joints, 3, 3))
    p = np.empty((pose.num_frames, sk.num_joints, 3))
    G[:, 0], p[:, 0] = pose.rotations[:, 0], pose.root
    t = np.asarray(sk.bone_t)
    for j in range(1, sk.num_joints):
        q = sk.parents[j]
        p[:, j] = p[:, q] + G[:, q] @ t[j]
        G[:, j] = G[:, q] @ pose.rotations[:, j]
    return p


def _flat(x: np.ndarray, tail: tuple[int, ...], what: str, skeleton: Skeleton) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    kinematics.check_shape(x, tail, what, skeleton)
    return x.reshape(-1, *tail)


def expmap_to_lie(expmap: np.ndarray, skeleton: Skeleton) -> np.ndarray:
    """Full Lie form ``(..., J, 6)`` from exp-map frames ``(..., 3 + 3 J)``; exact."""
    e = _flat(expmap, (3 + 3 * skeleton.num_joints,), "exp-map frames", skeleton)
    out = _lie(*_expmap_pose(e, skeleton), skeleton)
    return out.reshape(*np.shape(expmap)[:-1], skeleton.num_joints, 6)


# ------------------------------------------------------------------ the positions fit


def rest_frame(skeleton: Skeleton, ancestor: int, joint: int) -> np.ndarray:
    """Rotation of ``joint``'s frame in ``ancestor``'s when every joint between them (``joint``
    included) is at its rest rotation."""
    R = np.eye(3)
    k = joint
    while k != ancestor:
        R = skeleton.rest_rotation[k] @ R
        k = skeleton.parents[k]
    return R


@lru_cache(maxsize=64)
def _frame_plan(skeleton: Skeleton) -> tuple[tuple[str, tuple[int, ...], np.ndarray], ...]:
    """How each joint's frame is found from positions (the module docstring's rules):
    ``kabsch`` when its rigidly attached joints span more than one direction, ``minimal`` when
    they lie on one line (then the bone toward ``skeleton.axis_child``), ``rest`` when there
    are none or the joint cannot move. ``(how, targets, vectors)``, with the targets' rest
    positions in the joint's frame."""
    bone_t = skeleton.bone_t
    plan = []
    for j in range(skeleton.num_joints):
        if j > 0 and skeleton.dof[j] == 0:
            plan.append(("rest", (), np.zeros((0, 3))))
            continue
        targets, vectors = [], []
        stack = [(c, bone_t[c].copy()) for c in skeleton.children[j]]
        while stack:
            k, offset = stack.pop(0)
            if np.linalg.norm(offset) > 1e-9 * skeleton.size:
                targets.append(k)
                vectors.append(offset)
            if skeleton.dof[k] == 0:
                frame = rest_frame(skeleton, j, k)
                stack.extend((c, offset + frame @ bone_t[c]) for c in skeleton.children[k])
        if not targets:
            plan.append(("rest", (), np.zeros((0, 3))))
            continue
        vectors = np.array(vectors)
        dirs = vectors / np.linalg.norm(vectors, axis=1, keepdims=True)
        if len(targets) > 1 and np.linalg.svd(dirs, compute_uv=False)[1] > 1e-6:
            plan.append(("kabsch", tuple(targets), vectors))
        else:
            axis = skeleton.axis_child[j]
            first = targets.index(axis) if axis in targets else 0
            plan.append(("minimal", (targets[first],), vectors[first : first + 1]))
    return tuple(plan)


def _kabsch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotations ``(N, 3, 3)`` minimising ``sum_k |R a_k - b_k|^2``; ``a (K, 3)``,
    ``b (N, K, 3)``."""
    H = np.einsum("ki,nkj->nij", a, b)
    U, _, Vt = np.linalg.svd(H)
    V = np.swapaxes(Vt, -1, -2)
    D = np.ones((len(b), 3))
    D[:, 2] = np.sign(np.linalg.det(V @ np.swapaxes(U, -1, -2)))
    return V @ (D[:, :, None] * np.swapaxes(U, -1, -2))


def _upright_frame(v: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Columns ``v``, ``w``, ``v x w`` with ``w`` the unit vector along ``up x v``: the frame
    of unit vectors ``v`` with no roll about them relative to ``up``."""
    w = np.cross(np.broadcast_to(up, v.shape), v)
    w = w / np.maximum(np.linalg.norm(w, axis=-1, keepdims=True), 1e-12)
    return np.stack([v, w, np.cross(v, w)], axis=-1)


def _upright_rotation(a: np.ndarray, b: np.ndarray, up: np.ndarray) -> np.ndarray:
    """The rotation taking unit vector ``a`` onto unit vectors ``b`` (``(N, 3)``) and the
    world's z axis, as seen across ``a``, onto ``up`` as seen across ``b`` (yaw and pitch about
    ``up``, no roll)."""
    rest = _upright_frame(np.broadcast_to(a, b.shape), np.array([0.0, 0.0, 1.0]))
    return _upright_frame(b, up) @ np.swapaxes(rest, -1, -2)


def _fit(x: np.ndarray, skeleton: Skeleton, up: np.ndarray | None) -> np.ndarray:
    """Relative rotations ``(N, J, 3, 3)`` fitted to joint positions ``(N, J, 3)``."""
    rest = np.asarray(skeleton.rest_rotation)
    N = len(x)
    frames: list[np.ndarray] = []
    R = np.empty((N, skeleton.num_joints, 3, 3))
    for j, (how, kids, vectors) in enumerate(_frame_plan(skeleton)):
        parent = frames[skeleton.parents[j]] if j > 0 else np.broadcast_to(np.eye(3), (N, 3, 3))
        if how == "rest":
            R[:, j] = rest[j]
        else:
            # The observed vectors in the parent's frame.
            d = np.einsum("nba,nkb->nka", parent, x[:, list(kids)] - x[:, j : j + 1])
            if how == "kabsch":
                R[:, j] = _kabsch(vectors, d)
            else:
                u = rest[j] @ (vectors[0] / np.linalg.norm(vectors[0]))
                v = d[:, 0] / np.maximum(np.linalg.norm(d[:, 0], axis=-1, keepdims=True), 1e-300)
                if j == 0 and up is not None:
                    R[:, j] = _upright_rotation(u, v, np.asarray(up, dtype=np.float64)) @ rest[j]
                else:
                    R[:, j] = lie.minimal_rotation(u, v) @ rest[j]
        frames.append(parent @ R[:, j])
    return R


def from_positions(positions: np.ndarray, skeleton: Skeleton, up: np.ndarray | None = None) -> Pose:
    """Joint positions ``(T, J, 3)`` fitted onto the skeleton (the module docstring's fit).

    The exact inverse of :func:`positions` for positions that fit the skeleton. A root whose
    frame one bone sets (the fish and mouse chains) cannot show its roll about that bone: the
    least rotation from the rest direction leaves it at rest, but it flips by up to pi in one
    frame whenever the bone passes the direction opposite its rest one. Given ``up`` (e.g.
    :func:`floor_normal`, what :attr:`Motion.lie` passes), the roll is held level with it
    instead (yaw and pitch about ``up``), continuous unless the bone points along ``up``."""
    x = _check_frames(positions, (skeleton.num_joints, 3), "joint positions", skeleton)
    return Pose(skeleton, x[:, 0] + 0.0, _fit(x, skeleton, up))


def positions_to_lie(
    positions: np.ndarray, skeleton: Skeleton, up: np.ndarray | None = None
) -> np.ndarray:
    """Full Lie form ``(..., J, 6)`` of joint positions ``(..., J, 3)`` (:func:`from_positions`)."""
    x = _flat(positions, (skeleton.num_joints, 3), "joint positions", skeleton)
    out = _lie(x[:, 0], _fit(x, skeleton, up), skeleton)
    return out.reshape(*np.shape(positions)[:-2], skeleton.num_joints, 6)


def floor_normal(positions: np.ndarray, skeleton: Skeleton) -> np.ndarray | None:
    """The unit normal (towards +z) of the plane the root's bone keeps closest to over a
    sequence ``(T, J, 3)``, for a root whose frame one bone sets; ``None`` otherwise. A camera
    tilted against the floor tilts that plane: measured over a whole recording, it gives the
    root's roll the floor as its reference whatever the camera's pose."""
    how, kids, _ = _frame_plan(skeleton)[0]
    x = np.asarray(positions, dtype=np.float64)
    if how != "minimal" or x.ndim != 3 or len(x) < 3:
        return None
    d = x[:, kids[0]] - x[:, 0]
    d = d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-300)
    normal = np.linalg.svd(d, full_matrices=False)[2][-1]
    return normal if normal[2] >= 0 else -normal
