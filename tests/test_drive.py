"""Driving the models: qpos is the Lie parameters exactly, MuJoCo's body origins are the joint
positions of forecast.kinematics, position-space forecasts are fitted with their residual."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from forecast import kinematics, poses
from forecast import skeleton as skeletons
from forecast.rollout import Rollout
from sim import drive, mjcf
from sim import plausibility as pl
from sim import reference as references


def _exact(traj: drive.Trajectory, lie: np.ndarray) -> None:
    sk = traj.skeleton
    expected = kinematics.lie_to_positions(lie, sk)
    np.testing.assert_allclose(drive.body_positions(traj), expected, rtol=0, atol=1e-6 * sk.size)


@pytest.mark.parametrize(("name", "frames"), [("cmu", 150), ("fish", 300), ("mouse", 400)])
def test_real_motion_drives_the_model_exactly(data_dir: Path, name: str, frames: int) -> None:
    """Every CMU test file, fish S6, mouse S2: body origins = lie_to_positions to 1e-6 x size."""
    motions = references.builtin_reference(name, data_dir, "test").motions
    assert motions
    for full in motions:
        motion = full.slice(0, frames)
        traj = drive.drive_motion(motion)
        assert traj.qpos.shape == (motion.num_frames, traj.model.nq)
        # Tracks are fitted: the exactness is against the fitted Lie parameters.
        _exact(traj, poses.to_lie(traj.pose))
        if motion.expmap is not None:
            _exact(traj, motion.lie)
            assert traj.fit is None
        else:
            assert traj.fit is not None and traj.fit.bone_drift.shape == (motion.num_frames,)


def test_random_h36m_poses_drive_exactly() -> None:
    sk = skeletons.get("h36m")
    rng = np.random.default_rng(11)
    e = np.zeros((64, 3 + 3 * sk.num_joints))
    e[:, :3] = rng.normal(size=(64, 3)) * 500
    for j in range(sk.num_joints):
        if sk.dof[j]:
            e[:, 3 + 3 * j : 6 + 3 * j] = rng.normal(size=(64, 3)) * 1.2
    lie = poses.expmap_to_lie(e, sk)
    traj = drive.drive_lie(lie, sk, 25.0)
    _exact(traj, lie)
    assert traj.welded_deviation < 1e-12


def test_qpos_is_the_lie_parameters() -> None:
    """Root qpos = (t_0, quat exp omega_0); each ball joint's qpos = quat exp(omega_j)."""
    sk = skeletons.get("cmu")
    rng = np.random.default_rng(2)
    free = rng.normal(size=(10, sk.num_free)) * 0.5
    lie = kinematics.unpack(free, sk)
    traj = drive.drive_rollout(Rollout(sk, 60.0, free[:4], free[4:], "x"))
    lay = drive.layout(traj.model, sk)
    t0 = np.einsum("tij,tj->ti", kinematics.lie.so3_left_jacobian(lie[:, 0, :3]), lie[:, 0, 3:])
    np.testing.assert_allclose(traj.qpos[:, :3], t0, atol=1e-12)
    for j, adr in zip(lay.joints, lay.addresses, strict=True):
        q = traj.qpos[:, adr : adr + 4]
        xyzw = Rotation.from_rotvec(lie[:, j, :3]).as_quat()
        wxyz = np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=1)
        wxyz *= np.sign(wxyz[:, :1])
        np.testing.assert_allclose(q, wxyz, atol=1e-12)
    _exact(traj, lie)
    back = drive.pose_from_qpos(traj.qpos, traj.model, sk)
    np.testing.assert_allclose(back.rotations, traj.pose.rotations, atol=1e-12)


def test_numpy_poses_match_forecast_kinematics() -> None:
    sk = skeletons.get("h36m")
    rng = np.random.default_rng(4)
    free = rng.normal(size=(30, sk.num_free)) * 0.8
    pose = poses.from_free(free, sk)
    np.testing.assert_allclose(poses.positions(pose), kinematics.free_to_positions(free, sk),
                               atol=1e-9 * sk.size)  # fmt: skip
    # to_lie is a log: angles come back in [0, pi], so compare the rotations they give.
    again = poses.from_lie(poses.to_lie(pose), sk)
    np.testing.assert_allclose(again.rotations, pose.rotations, atol=1e-9)
    np.testing.assert_allclose(again.root, pose.root, atol=1e-9 * sk.size)
    R = Rotation.random(500, random_state=1).as_matrix()
    q = poses.rotmat_to_quat(R)
    np.testing.assert_allclose(poses.quat_to_rotmat(q), R, atol=1e-12)


@pytest.mark.parametrize("name", skeletons.BUILTINS)
def test_position_fit_respects_the_degrees_of_freedom(name: str) -> None:
    """Positions on the skeleton are fitted exactly; on any positions every 0-DoF joint stays
    exactly at rest, so the free vector of the fit gives the fitted positions, and the Lie form
    of the fit is the pose's (one fit for data and simulation)."""
    sk = skeletons.get(name)
    rng = np.random.default_rng(12)
    free = rng.normal(size=(20, sk.num_free)) * 0.5
    P = kinematics.free_to_positions(free, sk)
    pose = poses.from_positions(P, sk)
    np.testing.assert_allclose(poses.positions(pose), P, atol=1e-9 * sk.size)
    noisy = P + rng.normal(size=P.shape) * 0.01 * sk.size
    pose = poses.from_positions(noisy, sk)
    fixed = [j for j in range(1, sk.num_joints) if sk.dof[j] == 0]
    assert np.array_equal(pose.rotations[:, fixed], np.broadcast_to(sk.rest_rotation[fixed],
                          pose.rotations[:, fixed].shape))  # fmt: skip
    fitted = poses.positions(pose)
    packed = kinematics.pack(poses.to_lie(pose), sk)
    np.testing.assert_allclose(kinematics.free_to_positions(packed, sk), fitted,
                               atol=1e-9 * sk.size)  # fmt: skip
    lie = poses.positions_to_lie(noisy.reshape(4, 5, sk.num_joints, 3), sk)
    np.testing.assert_allclose(kinematics.lie_to_positions(lie, sk).reshape(fitted.shape), fitted,
                               atol=1e-9 * sk.size)  # fmt: skip


def test_velocities_are_mujocos_differences() -> None:
    sk = skeletons.get("h36m")
    model = mjcf.load_model(sk)
    rng = np.random.default_rng(6)
    free = np.cumsum(rng.normal(size=(40, sk.num_free)) * 0.05, axis=0)
    traj = drive.drive_rollout(Rollout(sk, 25.0, free[:10], free[10:], "x"))
    qvel, qacc = pl._velocities(model, traj.qpos, 25.0, drive.layout(model, sk))
    back = np.zeros((40, model.nv))
    for t in range(1, 40):
        mujoco.mj_differentiatePos(model, back[t], 1 / 25.0, traj.qpos[t - 1], traj.qpos[t])
    np.testing.assert_allclose(qacc[1:-1], (back[2:] - back[1:-1]) * 25.0, atol=1e-8)
    np.testing.assert_allclose(qvel[1:-1], 0.5 * (back[1:-1] + back[2:]), atol=1e-10)


def test_position_space_fit_reports_its_residual() -> None:
    sk = skeletons.get("cmu")
    rng = np.random.default_rng(8)
    free = rng.normal(size=(12, sk.num_free)) * 0.3
    exact = kinematics.free_to_positions(free, sk)
    pose, fit = drive.fit_positions(exact, sk)
    assert fit.bone_drift.max() < 1e-9 and fit.joint_residual.max() < 1e-6 * sk.size
    stretched = exact * 1.1  # every bone 10 % longer (about the origin)
    pose, fit = drive.fit_positions(stretched, sk)
    moving = sk.lengths[1:] > 1e-9
    assert fit.bone_drift == pytest.approx(np.full(12, 0.1), abs=1e-9)
    assert fit.bone_drift_max == pytest.approx(np.full(12, 0.1), abs=1e-9)
    assert np.all(fit.joint_residual > 0) and moving.any()
    flat = stretched.reshape(12, -1)
    traj = drive.drive_rollout(Rollout(sk, 60.0, flat[:4], flat[4:], "xyz", space="positions"))
    assert traj.fit is not None
    np.testing.assert_allclose(traj.fit.bone_drift, 0.1, atol=1e-9)
    _exact(traj, poses.to_lie(traj.pose))


def test_rollout_root_trajectory_replaces_the_frames_translation() -> None:
    sk = skeletons.get("h36m")
    rng = np.random.default_rng(9)
    free = rng.normal(size=(8, sk.num_free)) * 0.2
    root = rng.normal(size=(8, 3)) * 1000
    traj = drive.drive_rollout(Rollout(sk, 25.0, free[:3], free[3:], "x", root=root))
    assert traj.has_root and traj.observed == 3
    np.testing.assert_allclose(drive.body_positions(traj)[:, 0], root, atol=1e-9)
    assert not drive.drive_rollout(Rollout(sk, 25.0, free[:3], free[3:], "x")).has_root
