"""The root's six numbers as the models see them: relative to the last observed frame.

A free vector starts with the root's twist ``(omega, nu)`` (the root has 6 DoF and
:func:`~forecast.kinematics.pack` lists joints in order). As recorded, ``omega`` is the world
orientation with its angle in [0, pi]: a body turning through pi flips it to the opposite axis in
one frame (134 such jumps of more than 1 rad in the 6,618 mouse training frames), a jump the
motion does not have, and ``nu`` (``V(omega)^-1 t``) jumps with it. The global position and
heading are also unpredictable from the pose and irrelevant to the metrics, which factor the
root out.

So a window is re-expressed in the root frame of a reference frame ``ref`` (the last observed
one): frame ``t``'s root becomes ``G_ref^-1 G_t``, written as its rotation vector, made
continuous in time outward from ``ref`` (each frame takes the equivalent vector
``u (theta + 2 pi k)`` nearest its neighbour's), and its translation in ``ref``'s frame. The
reference frame's root is then exactly zero, and a forecast is mapped back by composing with
``G_ref``. The ball joints' rotation vectors (3 free numbers; their angle is in [0, pi] too, and
a CMU thumb, whose bone frame sits near half a turn from its parent's, wraps) are made
continuous the same way; the two-number bones of fish and mouse cannot bend through pi.
"""

from __future__ import annotations

import numpy as np

from forecast import lie
from forecast.skeleton import Skeleton

ROOT = slice(0, 6)
TINY_ANGLE = 1e-9


def nearest_equivalent(omega: np.ndarray, near: np.ndarray) -> np.ndarray:
    """The rotation vector of the same rotation as ``omega`` nearest ``near`` (``(..., 3)``).

    The equivalents of angle ``theta`` about axis ``u`` are ``u (theta + 2 pi k)``, integer
    ``k`` (a negative ``k`` flips the axis); the nearest has ``k = round((u . near - theta) /
    2 pi)``. A zero rotation takes ``near``'s direction as its axis."""
    omega = np.asarray(omega, dtype=np.float64)
    near = np.asarray(near, dtype=np.float64)
    theta = np.linalg.norm(omega, axis=-1, keepdims=True)
    near_norm = np.linalg.norm(near, axis=-1, keepdims=True)
    fallback = np.where(near_norm > TINY_ANGLE, near / np.maximum(near_norm, TINY_ANGLE), 0.0)
    axis = np.where(theta > TINY_ANGLE, omega / np.maximum(theta, TINY_ANGLE), fallback)
    k = np.round(((axis * near).sum(-1, keepdims=True) - theta) / (2 * np.pi))
    return axis * (theta + 2 * np.pi * k)


def unwrap_rotvecs(omega: np.ndarray, ref: int) -> np.ndarray:
    """``(..., T, 3)`` rotation vectors made continuous in time outward from frame ``ref``
    (which is kept as it is)."""
    out = np.array(omega, dtype=np.float64)
    T = out.shape[-2]
    ref = ref % T
    for t in range(ref + 1, T):
        out[..., t, :] = nearest_equivalent(out[..., t, :], out[..., t - 1, :])
    for t in range(ref - 1, -1, -1):
        out[..., t, :] = nearest_equivalent(out[..., t, :], out[..., t + 1, :])
    return out


def ball_joint_columns(skeleton: Skeleton) -> tuple[int, ...]:
    """The first column, in the free vector, of each non-root joint with a 3-number rotation."""
    joint = np.nonzero(skeleton.dof_mask)[0]  # the joint of each free number, in vector order
    return tuple(
        int(np.argmax(joint == j)) for j in range(1, skeleton.num_joints) if skeleton.dof[j] == 3
    )


def _transforms(twists: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    E = lie.se3_exp(twists)
    return E[..., :3, :3], E[..., :3, 3]


def to_root_frame(
    frames: np.ndarray, ref: int = -1, ball_joints: tuple[int, ...] = ()
) -> np.ndarray:
    """``(..., T, D)`` free vectors with the root relative to frame ``ref`` (module docstring):
    its first six numbers become the continuous rotation vector and the translation of
    ``G_ref^-1 G_t``. ``ball_joints`` (:func:`ball_joint_columns`): rotation vectors made
    continuous outward from ``ref``."""
    frames = np.asarray(frames, dtype=np.float64)
    R, t = _transforms(frames[..., ROOT])
    R_ref, t_ref = R[..., ref : ref + 1 or None, :, :], t[..., ref : ref + 1 or None, :]
    R_rel = np.swapaxes(R_ref, -1, -2) @ R
    t_rel = np.einsum("...ji,...j->...i", R_ref, t - t_ref)
    out = frames.copy()
    out[..., 0:3] = unwrap_rotvecs(lie.so3_log(R_rel), ref)
    out[..., 3:6] = t_rel
    if ball_joints:
        cols = _columns(ball_joints)  # every ball joint at once: (..., T, J, 3) -> (..., J, T, 3)
        joints = np.moveaxis(out[..., cols], -3, -2)
        out[..., cols] = np.moveaxis(unwrap_rotvecs(joints, ref), -2, -3)
    return out


def _columns(ball_joints: tuple[int, ...]) -> np.ndarray:
    """``(J, 3)`` indices of the ball joints' rotation vectors in the free vector."""
    return np.asarray(ball_joints)[:, None] + np.arange(3)


def from_root_frame(
    frames: np.ndarray, ref_root: np.ndarray, ball_joints: tuple[int, ...] = ()
) -> np.ndarray:
    """Inverse of :func:`to_root_frame`: ``(..., T, D)`` root-relative frames and the reference
    frame's recorded root twist ``(..., 6)`` -> free vectors with the world root; the
    ``ball_joints``' rotation vectors come back with angles in [0, pi], as recorded ones."""
    frames = np.asarray(frames, dtype=np.float64)
    R_ref, t_ref = _transforms(np.asarray(ref_root, dtype=np.float64)[..., None, :])
    R = R_ref @ lie.so3_exp(frames[..., 0:3])
    t = t_ref + np.einsum("...ij,...j->...i", R_ref, frames[..., 3:6])
    E = np.zeros((*R.shape[:-2], 4, 4))
    E[..., :3, :3], E[..., :3, 3], E[..., 3, 3] = R, t, 1.0
    out = frames.copy()
    out[..., ROOT] = lie.se3_log(E)
    if ball_joints:
        cols = _columns(ball_joints)
        out[..., cols] = lie.so3_log(lie.so3_exp(out[..., cols]))
    return out
