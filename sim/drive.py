"""Drive a skeleton's MuJoCo model with motion: Rollout, Motion or Lie array -> qpos trajectory.

The map is exact (see :mod:`sim.mjcf`): the free root's qpos is ``(t_0, quat exp omega_0)``,
each ball joint's the quaternion of ``exp(omega_j)``; after ``mj_kinematics`` the bodies' origins
(``data.xpos``) are the joint positions of :func:`forecast.kinematics.lie_to_positions`.

Position-space rollouts (forecasters that output joint positions, which may stretch bones) are
fitted onto the skeleton (:func:`forecast.poses.from_positions`, the fit the data get too); what
the fit cannot represent is reported, not hidden (:class:`PositionFit`: per-frame bone-length
drift and joint residual).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from forecast import poses
from forecast.errors import UserError
from forecast.motion import Motion
from forecast.poses import Pose
from forecast.rollout import Rollout, Space
from forecast.skeleton import Skeleton
from sim import mjcf


@dataclass(frozen=True)
class PositionFit:
    """What fitting raw joint positions onto the skeleton changed, per frame ``(T,)``.

    ``bone_drift``: mean over bones of ``|l_t - l| / l`` (raw bone length against the
    skeleton's); ``bone_drift_max``: the largest bone's. ``joint_residual``: mean over joints of
    the distance between the raw and the fitted position, skeleton units;
    ``joint_residual_max``: the largest. ``bone_lengths``: ``(T, B)`` the raw length of each
    bone of non-zero rest length."""

    bone_drift: np.ndarray
    bone_drift_max: np.ndarray
    joint_residual: np.ndarray
    joint_residual_max: np.ndarray
    bone_lengths: np.ndarray


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A qpos trajectory ``(T, nq)`` of ``model`` and the poses it came from.

    ``observed``: how many leading frames are the forecaster's input (0 for plain motion);
    ``has_root``: the root translation is a real world trajectory (ground metrics apply);
    ``fit``: residuals of a position-space fit; ``welded_deviation``: the largest angle
    (radians) by which an input rotated a 0-DoF joint away from its rest rotation (the model
    welds them, so such a rotation cannot be shown)."""

    skeleton: Skeleton
    model: mujoco.MjModel
    qpos: np.ndarray
    fps: float
    pose: Pose
    observed: int = 0
    has_root: bool = False
    fit: PositionFit | None = None
    welded_deviation: float = 0.0

    @property
    def num_frames(self) -> int:
        return len(self.qpos)


@dataclass(frozen=True)
class Layout:
    """Where each skeleton joint's qpos lives: the free root at ``root``, ball joints
    ``joints[i]`` at ``addresses[i]`` (their velocities at ``dof_addresses[i]``); ``bodies[j]``:
    the body id of joint ``j``."""

    root: int
    joints: np.ndarray
    addresses: np.ndarray
    dof_addresses: np.ndarray
    bodies: np.ndarray


_LAYOUTS: dict[tuple, Layout] = {}


def layout(model: mujoco.MjModel, skeleton: Skeleton) -> Layout:
    """The qpos layout of a model built by :mod:`sim.mjcf` for ``skeleton``."""
    # Models built for one skeleton share one layout, so a reused id() cannot mislead this.
    key = (id(model), skeleton.joint_names, skeleton.dof)
    if key in _LAYOUTS:
        return _LAYOUTS[key]
    names = skeleton.joint_names
    try:
        bodies = np.array([model.body(n).id for n in names], dtype=int)
        root = int(model.jnt_qposadr[model.joint(names[0]).id])
        moving = [j for j in range(1, skeleton.num_joints) if skeleton.dof[j] > 0]
        adr = [int(model.jnt_qposadr[model.joint(names[j]).id]) for j in moving]
        dof = [int(model.jnt_dofadr[model.joint(names[j]).id]) for j in moving]
    except KeyError as exc:
        raise UserError(f"model does not fit skeleton {skeleton.name!r}: {exc}") from None
    if model.nq != 7 + 4 * len(moving):
        raise UserError(
            f"model has {model.nq} qpos, skeleton {skeleton.name!r} needs {7 + 4 * len(moving)}"
        )
    out = Layout(root, np.array(moving, dtype=int), np.array(adr, dtype=int),
                 np.array(dof, dtype=int), bodies)  # fmt: skip
    _LAYOUTS[key] = out
    return out


def qpos_from_pose(pose: Pose, model: mujoco.MjModel) -> np.ndarray:
    """``(T, nq)``: the exact qpos of every frame."""
    lay = layout(model, pose.skeleton)
    T = pose.num_frames
    qpos = np.empty((T, model.nq))
    qpos[:, lay.root : lay.root + 3] = pose.root
    if pose.quats is not None:
        qpos[:, lay.root + 3 : lay.root + 7] = pose.quats[:, 0]
    else:
        qpos[:, lay.root + 3 : lay.root + 7] = poses.rotmat_to_quat(pose.rotations[:, 0])
    if len(lay.joints):
        if pose.quats is not None:
            quats = pose.quats[:, lay.joints]
        else:
            quats = poses.rotmat_to_quat(pose.rotations[:, lay.joints])
        cols = lay.addresses[:, None] + np.arange(4)
        qpos[:, cols.reshape(-1)] = quats.reshape(T, -1)
    return qpos


def pose_from_qpos(qpos: np.ndarray, model: mujoco.MjModel, skeleton: Skeleton) -> Pose:
    """Inverse of :func:`qpos_from_pose` (0-DoF joints at their rest rotation)."""
    lay = layout(model, skeleton)
    qpos = np.asarray(qpos, dtype=np.float64)
    T = len(qpos)
    R = np.broadcast_to(np.asarray(skeleton.rest_rotation), (T, skeleton.num_joints, 3, 3)).copy()
    R[:, 0] = poses.quat_to_rotmat(qpos[:, lay.root + 3 : lay.root + 7])
    if len(lay.joints):
        cols = lay.addresses[:, None] + np.arange(4)
        R[:, lay.joints] = poses.quat_to_rotmat(qpos[:, cols])
    return Pose(skeleton, qpos[:, lay.root : lay.root + 3].copy(), R)


def _welded_deviation(pose: Pose) -> float:
    sk = pose.skeleton
    fixed = [j for j in range(1, sk.num_joints) if sk.dof[j] == 0]
    if not fixed:
        return 0.0
    rest = np.asarray(sk.rest_rotation)[fixed]
    D = np.swapaxes(rest, -1, -2) @ pose.rotations[:, fixed]
    # From the quaternion (arccos of the trace is blind below ~1e-8 rad).
    return float(poses.quat_angle(poses.rotmat_to_quat(D)).max())


def trajectory(
    pose: Pose,
    fps: float,
    *,
    observed: int = 0,
    has_root: bool = False,
    fit: PositionFit | None = None,
    model: mujoco.MjModel | None = None,
    welded_at_rest: bool = False,
) -> Trajectory:
    """``welded_at_rest``: the pose's 0-DoF rotations are the rest rotations by construction
    (poses from free vectors), so their deviation need not be measured."""
    model = model if model is not None else mjcf.load_model(pose.skeleton)
    deviation = 0.0 if welded_at_rest else _welded_deviation(pose)
    return Trajectory(
        pose.skeleton, model, qpos_from_pose(pose, model), float(fps), pose, observed, has_root,
        fit, deviation,
    )  # fmt: skip


def fit_positions(positions: np.ndarray, skeleton: Skeleton) -> tuple[Pose, PositionFit]:
    """Fit raw joint positions ``(T, J, 3)`` onto the skeleton and measure the residual."""
    raw = np.asarray(positions, dtype=np.float64)
    if raw.ndim != 3 or raw.shape[1:] != (skeleton.num_joints, 3):
        raise UserError(
            f"joint positions of shape {raw.shape}, expected (T, {skeleton.num_joints}, 3) for "
            f"skeleton {skeleton.name!r}"
        )
    pose = poses.from_positions(raw, skeleton)
    fitted = poses.positions(pose)
    bones = [k for k in range(1, skeleton.num_joints) if skeleton.lengths[k] > 1e-9]
    parents = np.array(skeleton.parents)[bones]
    length = np.linalg.norm(raw[:, bones] - raw[:, parents], axis=-1)
    drift = np.abs(length - skeleton.lengths[bones]) / skeleton.lengths[bones]
    residual = np.linalg.norm(raw - fitted, axis=-1)
    fit = PositionFit(drift.mean(1), drift.max(1), residual.mean(1), residual.max(1), length)
    return pose, fit


def drive_lie(lie: np.ndarray, skeleton: Skeleton, fps: float | None = None) -> Trajectory:
    """A full Lie array ``(T, J, 6)``; its root translation is taken as a world trajectory."""
    return trajectory(poses.from_lie(lie, skeleton), fps or skeleton.fps, has_root=True)


def drive_motion(motion: Motion) -> Trajectory:
    """A recorded motion (exp-map recordings exactly; tracks fitted, residual in ``fit``)."""
    if motion.positions is not None:
        pose, fit = fit_positions(motion.positions, motion.skeleton)
        return trajectory(pose, motion.fps, has_root=True, fit=fit)
    return trajectory(poses.from_motion(motion), motion.fps, has_root=True)


def drive_rollout(rollout: Rollout, *, include_observed: bool = True) -> Trajectory:
    """A rollout's predicted frames, preceded by its observed ones (``include_observed``).

    The root translation is a world trajectory only when the rollout carries ``root`` (then it
    replaces the one in the frames); otherwise ground metrics do not apply."""
    sk = rollout.skeleton
    parts = [rollout.observed, rollout.predicted] if include_observed else [rollout.predicted]
    frames = np.concatenate(parts)
    fit = None
    if rollout.space == Space.POSITIONS:
        pose, fit = fit_positions(frames.reshape(len(frames), sk.num_joints, 3), sk)
    else:
        pose = poses.from_free(frames, sk)
    has_root = rollout.root is not None
    if has_root:
        root = rollout.root if include_observed else rollout.root[len(rollout.observed) :]
        pose = Pose(sk, np.array(root, dtype=np.float64), pose.rotations, pose.quats)
    observed = len(rollout.observed) if include_observed else 0
    return trajectory(pose, rollout.fps, observed=observed, has_root=has_root, fit=fit,
                      welded_at_rest=True)  # fmt: skip


def drive(x: Rollout | Motion | np.ndarray, skeleton: Skeleton | None = None,
          fps: float | None = None) -> Trajectory:  # fmt: skip
    """:func:`drive_rollout`, :func:`drive_motion` or :func:`drive_lie`, by the type of ``x``."""
    if isinstance(x, Rollout):
        return drive_rollout(x)
    if isinstance(x, Motion):
        return drive_motion(x)
    if skeleton is None:
        raise UserError("driving a Lie array needs its skeleton")
    return drive_lie(np.asarray(x), skeleton, fps)


def body_positions(traj: Trajectory) -> np.ndarray:
    """``(T, J, 3)``: MuJoCo's body origins (joint positions) after ``mj_kinematics``."""
    model = traj.model
    data = mujoco.MjData(model)
    bodies = layout(model, traj.skeleton).bodies
    out = np.empty((traj.num_frames, len(bodies), 3))
    for t in range(traj.num_frames):
        data.qpos[:] = traj.qpos[t]
        mujoco.mj_kinematics(model, data)
        out[t] = data.xpos[bodies]
    return out
