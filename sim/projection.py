"""Bring forecast frames back inside the simulator's joint ranges (``hmrsim predict --project``).

A long autoregressive forecast drifts: a joint that is a little beyond its range in one frame is
fed back and goes further in the next (a CMU forearm reaches 100 deg beyond its range within
20 s). :func:`joint_range_projection` returns a function that, applied to each predicted frame
before it is fed back, clamps every ranged joint's coordinates (those the score checks, in the
range's own frame: Euler angles, or twist and swing; :class:`sim.mjcf.RangeSet`) into the
model's range, and leaves every joint already inside its range exactly as it was. Self-contact
is not projected: moving a limb out of contact needs the contact's geometry, and the score keeps
judging it.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.spatial.transform import Rotation

from forecast import kinematics, lie
from forecast.rootframe import nearest_equivalent
from forecast.skeleton import Skeleton
from sim import mjcf

_EX = np.array([1.0, 0.0, 0.0])


def _from_coordinates(c: np.ndarray, euler: np.ndarray) -> np.ndarray:
    """``(N, 3, 3)`` rotations in the range frame from coordinates ``c (N, 3)``: extrinsic
    Euler x-y-z where ``euler``, else twist about the bone (x) and the swing's rotation vector
    (0, y, z), ``M = swing Rx(twist)`` (the inverses of :meth:`RangeSet.coordinates`)."""
    out = np.empty((len(c), 3, 3))
    if np.any(euler):
        out[euler] = Rotation.from_euler("xyz", c[euler]).as_matrix()
    if not np.all(euler):
        st = c[~euler]
        swing = Rotation.from_rotvec(np.column_stack([np.zeros(len(st)), st[:, 1], st[:, 2]]))
        out[~euler] = (swing * Rotation.from_rotvec(st[:, :1] * _EX)).as_matrix()
    return out


def clamp_rotations(ranges: mjcf.RangeSet, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(N, K, 3, 3)`` rotations of the ranged joints, each moved to the nearest point of its
    range box in its coordinates; returns them and an ``(N, K)`` mask of those that moved."""
    coords = ranges.best_coordinates(R)  # (N, K, 3)
    if np.any(ranges.cone):
        # A cone range bounds the swing's angle: scale the swing (y, z) back to it.
        st = mjcf._swing_twist(
            (np.swapaxes(ranges.P, -1, -2) @ R @ ranges.Q)[:, ranges.cone].reshape(-1, 3, 3)
        ).reshape(len(R), -1, 3)
        coords[:, ranges.cone] = st
    lower = np.where(ranges.checked, ranges.lower, -np.inf)
    upper = np.where(ranges.checked, ranges.upper, np.inf)
    clamped = np.clip(coords, lower, upper)
    if np.any(ranges.cone):
        angle = np.linalg.norm(coords[:, ranges.cone, 1:], axis=-1)
        limit = np.where(ranges.checked[ranges.cone, 1], ranges.upper[ranges.cone, 1], np.inf)
        scale = np.where(angle > limit, limit / np.maximum(angle, 1e-12), 1.0)
        clamped[:, ranges.cone, 1:] = coords[:, ranges.cone, 1:] * scale[..., None]
    moved = np.any(clamped != coords, axis=-1)
    out = R.copy()
    if np.any(moved):
        n, k = np.nonzero(moved)
        M = _from_coordinates(clamped[n, k], ranges.euler[k])
        out[n, k] = ranges.P[k] @ M @ np.swapaxes(ranges.Q[k], -1, -2)
    return out, moved


def joint_range_projection(skeleton: Skeleton) -> Callable[[np.ndarray], np.ndarray]:
    """A function ``free (..., D) -> free`` that clamps every ranged joint of ``skeleton``'s
    MuJoCo model into its range (module docstring). Raises :class:`forecast.errors.UserError`
    where the model has no ranges."""
    from forecast.errors import UserError

    ranges = mjcf.RangeSet(mjcf.joint_ranges(skeleton))
    if not len(ranges):
        raise UserError(f"skeleton {skeleton.name!r}: its model has no joint ranges to project on")
    # Where each ranged joint's rotation vector lives: free numbers where the joint has them,
    # the rest rotation's (a constant) where it does not (kinematics.unpack, without the bones'
    # translations, which a projection does not need).
    J = skeleton.num_joints
    free_index = np.flatnonzero(skeleton.dof_mask.reshape(-1))
    template = np.zeros((J, 6))
    template[:, :3] = np.where(skeleton.dof_mask[:, :3], 0.0, kinematics.rest_omega(skeleton))
    columns = (ranges.joints[:, None] * 6 + np.arange(3)).reshape(-1)

    def project(free: np.ndarray) -> np.ndarray:
        free = np.asarray(free, dtype=np.float64)
        shape = free.shape
        full = np.broadcast_to(template.reshape(-1), (*shape[:-1], J * 6)).copy()
        full[..., free_index] = free
        omega = full[..., columns].reshape(-1, len(ranges), 3)
        R, moved = clamp_rotations(ranges, lie.so3_exp(omega))
        if not np.any(moved):
            return free
        # The nearest equivalent rotation vector keeps a continuous track continuous.
        new = np.where(moved[..., None], nearest_equivalent(lie.so3_log(R), omega), omega)
        full[..., columns] = new.reshape(*shape[:-1], -1)
        return full[..., free_index]

    return project
