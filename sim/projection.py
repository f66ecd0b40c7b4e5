"""Bring forecast frames back inside the simulator's joint ranges (``hmrsim predict --project``).

A long autoregressive forecast drifts: a joint that is a little beyond its range in one frame is
fed back and goes further in the next (a CMU forearm reaches 100 deg beyond its range within
20 s). :func:`joint_range_projection` returns a function that, applied to each predicted frame
before it is fed back, clamps every ranged joint's coordinates (those the score checks, in the
range's own frame: Euler angles, or twist and swing; :class:`sim.mjcf.RangeSet`) into the
model's range, and leaves every joint already inside its range exactly as it was.

:func:`contact_projection` does the same for self-contact: where two of the body's geoms
overlap deeper than real motion lets that pair overlap (the reference's per-pair allowance, as
the score counts it), a damped least-squares step on the joints' rotations (MuJoCo's contact
points, normals and Jacobians) moves them apart; a few such steps a frame. :func:`in_the_loop`
chains the two, ranges last.
"""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from forecast import kinematics, lie
from forecast.errors import UserError
from forecast.rootframe import nearest_equivalent
from forecast.skeleton import Skeleton
from sim import drive, mjcf
from sim.mjcf.ranges import swing_twist
from sim.plausibility import shipped_stats

Projection = Callable[[np.ndarray], np.ndarray]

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
        st = swing_twist(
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
    ranges = mjcf.RangeSet(mjcf.joint_ranges(skeleton))
    if not len(ranges):
        raise UserError(f"skeleton {skeleton.name!r}: its model has no joint ranges to project on")
    jmap = _JointMap(skeleton, ranges.joints)

    def project(free: np.ndarray) -> np.ndarray:
        free = np.asarray(free, dtype=np.float64)
        full = jmap.full(free)
        omega = jmap.omega(full)
        R, moved = clamp_rotations(ranges, lie.so3_exp(omega))
        if not np.any(moved):
            return free
        # The nearest equivalent rotation vector keeps a continuous track continuous.
        new = np.where(moved[..., None], nearest_equivalent(lie.so3_log(R), omega), omega)
        return jmap.free(full, new).reshape(free.shape)

    return project


class _JointMap:
    """Free vectors <-> the rotation vectors of chosen joints (``kinematics.unpack`` without
    the bones' translations, which a projection does not need)."""

    def __init__(self, skeleton: Skeleton, joints: np.ndarray) -> None:
        J = skeleton.num_joints
        self.J = J
        self.free_index = np.flatnonzero(skeleton.dof_mask.reshape(-1))
        self.template = np.zeros((J, 6))
        self.template[:, :3] = np.where(
            skeleton.dof_mask[:, :3], 0.0, kinematics.rest_omega(skeleton)
        )
        self.columns = (np.asarray(joints)[:, None] * 6 + np.arange(3)).reshape(-1)
        self.count = len(joints)

    def full(self, free: np.ndarray) -> np.ndarray:
        full = np.broadcast_to(self.template.reshape(-1), (*free.shape[:-1], self.J * 6)).copy()
        full[..., self.free_index] = free
        return full

    def omega(self, full: np.ndarray) -> np.ndarray:
        return full[..., self.columns].reshape(-1, self.count, 3)

    def free(self, full: np.ndarray, omega: np.ndarray) -> np.ndarray:
        full[..., self.columns] = omega.reshape(*full.shape[:-1], -1)
        return full[..., self.free_index]


def contact_projection(
    skeleton: Skeleton, allowance: np.ndarray | None = None, steps: int = 4
) -> Projection:
    """A function ``free (..., D) -> free`` that moves the joints of frames whose body parts
    overlap beyond ``allowance`` (``(nbody^2,)`` per body pair, as in the reference statistics;
    default none) apart (module docstring); frames without such contacts come back as given."""
    model = mjcf.load_model(skeleton)
    data = mujoco.MjData(model)
    lay = drive.layout(model, skeleton)
    joints = lay.joints
    jmap = _JointMap(skeleton, joints)
    nb = model.nbody
    allow = np.zeros(nb * nb) if allowance is None else np.asarray(allowance, dtype=np.float64)
    # The step moves only what the skeleton frees: each joint's free rotation components
    # (its local axes), never the root.
    usable = np.zeros(model.nv, dtype=bool)
    for j, dof in zip(joints, lay.dof_addresses, strict=True):
        usable[dof : dof + 3] = skeleton.dof_mask[j, :3]
    qcols = lay.addresses[:, None] + np.arange(4)
    body_of_geom = model.geom_bodyid
    jacp1, jacp2 = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    margin = 1e-3 * float(np.max(skeleton.lengths)) if len(skeleton.lengths) else 0.0

    def excess_rows(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)  # the Jacobians need the joints' motion axes (cdof)
        mujoco.mj_collision(model, data)
        rows, need = [], []
        for c in data.contact[: data.ncon]:
            b1, b2 = body_of_geom[c.geom1], body_of_geom[c.geom2]
            if b1 == 0 or b2 == 0:
                continue  # the floor is not the body's own
            over = -c.dist - allow[min(b1, b2) * nb + max(b1, b2)]
            if over <= 0:
                continue
            mujoco.mj_jac(model, data, jacp1, None, c.pos, b1)
            mujoco.mj_jac(model, data, jacp2, None, c.pos, b2)
            rows.append(c.frame[:3] @ (jacp2 - jacp1))  # separation speed along the normal
            need.append(over + margin)
        return np.asarray(rows), np.asarray(need)

    def project(free: np.ndarray) -> np.ndarray:
        free = np.asarray(free, dtype=np.float64)
        shape = free.shape
        flat = free.reshape(-1, shape[-1])
        full = jmap.full(flat)
        omega = jmap.omega(full)
        out_omega, changed = omega.copy(), False
        q = np.zeros(model.nq)
        q[lay.root + 3] = 1.0
        for n in range(len(flat)):
            q[qcols.reshape(-1)] = (
                Rotation.from_rotvec(omega[n]).as_quat(scalar_first=True).reshape(-1)
            )
            moved = False
            for _ in range(steps):
                A, b = excess_rows(q)
                if not len(b):
                    break
                A = A * usable
                # Damped least squares: the smallest joint motion that separates every pair.
                AAt = A @ A.T
                dq = A.T @ np.linalg.solve(
                    AAt + 1e-6 * np.trace(AAt) / len(b) * np.eye(len(b)) + 1e-12 * np.eye(len(b)), b
                )
                mujoco.mj_integratePos(model, q, dq, 1.0)
                moved = True
            if moved:
                quats = q[qcols]
                R = Rotation.from_quat(quats, scalar_first=True).as_rotvec()
                out_omega[n] = nearest_equivalent(R, omega[n])
                changed = True
        if not changed:
            return free
        return jmap.free(full, out_omega).reshape(shape)

    return project


def calibrated(skeleton: Skeleton, fps: float) -> Projection:
    """:func:`in_the_loop` with the contact allowances of the shipped statistics of real motion
    for ``skeleton`` at ``fps`` (the ones the score counts with; none where none ship)."""
    stats = shipped_stats(skeleton, fps)
    return in_the_loop(skeleton, None if stats is None else stats.pair_allowance)


def in_the_loop(skeleton: Skeleton, allowance: np.ndarray | None = None) -> Projection:
    """Contacts first, then ranges (a contact step may turn a joint past its range)."""
    contacts = contact_projection(skeleton, allowance)
    ranges = joint_range_projection(skeleton)

    def project(free: np.ndarray) -> np.ndarray:
        return ranges(contacts(free))

    return project
