"""The root relative to the last observed frame: continuous headings, exact round trip, and no
jump in a training target that the recorded motion does not have."""

import numpy as np
import pytest

from forecast import datasets, kinematics, lie, poses
from forecast import skeleton as S
from forecast.forecaster import Forecaster
from forecast.rootframe import ball_joint_columns, from_root_frame, to_root_frame, unwrap_rotvecs
from forecast.train import train

DATA = {"cmu": "cmu_mocap_expmap", "fish": "animals", "mouse": "animals"}
OBSERVED, WINDOW = 50, 60


def test_unwrap_follows_a_heading_through_several_turns():
    heading = np.linspace(-1.0, 14.0, 200)  # more than two full turns
    wrapped = lie.so3_log(lie.so3_exp(heading[:, None] * [0.0, 0.0, 1.0]))
    assert np.abs(np.diff(wrapped, axis=0)).max() > 6  # the log jumps at pi
    ref = 20
    out = unwrap_rotvecs(wrapped, ref)
    k = np.round((heading[ref] - wrapped[ref, 2]) / (2 * np.pi))
    np.testing.assert_allclose(out[:, 2], heading - 2 * np.pi * k, atol=1e-9)
    np.testing.assert_allclose(out[:, :2], 0.0, atol=1e-9)


def test_root_frame_round_trip_and_reference():
    rng = np.random.default_rng(0)
    frames = rng.normal(size=(3, 12, 10)) * [2, 2, 2, 50, 50, 50, 1, 1, 1, 1]
    rel = to_root_frame(frames, ref=7)
    np.testing.assert_allclose(rel[:, 7, :6], 0.0, atol=1e-12)
    np.testing.assert_array_equal(rel[..., 6:], frames[..., 6:])
    back = from_root_frame(rel, frames[:, 7, :6])
    np.testing.assert_allclose(lie.se3_exp(back[..., :6]), lie.se3_exp(frames[..., :6]), atol=1e-9)


def _rotation_steps(rotations: np.ndarray) -> np.ndarray:
    """Geodesic angle between consecutive ``(..., T, 3, 3)`` rotations, ``(..., T - 1)``."""
    rel = np.swapaxes(rotations[..., :-1, :, :], -1, -2) @ rotations[..., 1:, :, :]
    return np.linalg.norm(lie.so3_log(rel), axis=-1)


def _direction_steps(positions: np.ndarray, skeleton) -> np.ndarray:
    """``(J - 1, T - 1)``: the turn of each bone's direction between consecutive frames."""
    bones = positions[:, 1:] - positions[:, list(skeleton.parents[1:])]
    unit = bones / np.linalg.norm(bones, axis=-1, keepdims=True)
    cos = np.clip((unit[1:] * unit[:-1]).sum(-1), -1, 1)
    return np.arccos(cos).T


@pytest.mark.parametrize("name", sorted(DATA))
def test_no_target_jumps_where_the_recorded_motion_does_not(data_dir, name):
    """A jump: more than 1 rad between consecutive frames in any rotation number the model
    sees. No target may hold one unless the recording itself turns by more than 0.25 rad at that
    step, or by more than 2 rad at a step of the window (a capture glitch, after which a
    rotation vector made continuous may sit near 2 pi, where small turns are large steps): a
    joint's recorded rotation (exp-map data) or a bone's direction (position data)."""
    wraps_as_recorded = 0
    for motion in datasets.get(name).sequences(data_dir / DATA[name], "train"):
        if motion.num_frames < WINDOW:
            continue
        free = motion.free
        windows = np.stack([free[s : s + WINDOW] for s in range(motion.num_frames - WINDOW + 1)])
        channels = np.r_[0:3, kinematics.rotation_channels(motion.skeleton)]
        if motion.expmap is not None:
            rotvecs = motion.expmap[:, 3:].reshape(motion.num_frames, -1, 3)
            recorded = _rotation_steps(np.swapaxes(lie.so3_exp(rotvecs), 0, 1))
        else:
            recorded = _direction_steps(motion.positions, motion.skeleton)
        steps = np.arange(len(windows))[:, None] + np.arange(WINDOW - 1)
        glitch = (recorded.max(0)[steps] > 2.0).any(-1, keepdims=True)
        targets = steps[:, OBSERVED - 1 :]
        seen = to_root_frame(windows, OBSERVED - 1, ball_joint_columns(motion.skeleton))
        jump = np.abs(np.diff(seen[:, OBSERVED - 1 :, channels], axis=1)).max(-1) > 1.0
        assert not np.any(jump & (recorded.max(0)[targets] <= 0.25) & ~glitch), motion.name
        # As recorded, the root's own numbers jump where its bone or rotation barely turns.
        raw = np.abs(np.diff(windows[:, OBSERVED - 1 :, :3], axis=1)).max(-1) > 1.0
        wraps_as_recorded += int(np.sum(raw & (recorded[0][targets] <= 0.25)))
    assert wraps_as_recorded > 0


def test_a_chain_turning_through_pi_keeps_its_root_frame_continuous():
    sk = S.get("mouse")
    heading = np.linspace(0.0, 2.5 * np.pi, 400)  # turns in the image plane, head bobbing
    pitch = 0.4 * np.sin(heading * 3)
    G = np.zeros((len(heading), sk.num_joints, 6))
    G[:, 0, :3] = lie.so3_log(
        lie.so3_exp(heading[:, None] * [0.0, 0.0, 1.0]) @ lie.so3_exp(pitch[:, None] * [0, 1, 0])
    )
    positions = kinematics.lie_to_positions(kinematics.unpack(kinematics.pack(G, sk), sk), sk)
    fitted = poses.positions_to_lie(positions, sk, np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(kinematics.lie_to_positions(fitted, sk), positions, atol=1e-6)
    steps = _rotation_steps(lie.so3_exp(fitted[:, 0, :3]))
    turn = _direction_steps(positions[:, :2], S.chain("one", [1.0]))[0]
    assert steps.max() < 3 * turn.max()  # no flip where the heading passes pi
    np.testing.assert_allclose(fitted[:, 1:, :3], 0.0, atol=1e-6)  # the body stays straight


def test_a_tilted_camera_leaves_the_bones_parameters_unchanged():
    sk = S.get("mouse")
    motion = datasets.get("synthetic-mouse").sequences(None, "test")[0]
    tilt = lie.so3_exp(np.array([0.35, -0.2, 0.7]))
    tilted = motion.positions @ tilt.T
    up = poses.floor_normal(tilted, sk)
    np.testing.assert_allclose(up, tilt @ poses.floor_normal(motion.positions, sk), atol=1e-9)
    a = poses.positions_to_lie(motion.positions, sk, poses.floor_normal(motion.positions, sk))
    b = poses.positions_to_lie(tilted, sk, up)
    np.testing.assert_allclose(b[:, 1:, :3], a[:, 1:, :3], atol=1e-6)


def test_a_relative_root_forecast_moves_with_the_observed_root(tmp_path):
    settings = {"dataset": "synthetic-mouse", "model": "res_gru", "hidden": 8, "batch_size": 4,
                "observed": 10, "horizon": 4, "val_every": 3, "val_windows": 8,
                "iterations": 3}  # fmt: skip
    train(settings, tmp_path / "run", progress=False)
    fc = Forecaster.load(tmp_path / "run")
    sk = S.get("mouse")
    observed = datasets.get("synthetic-mouse").sequences(None, "test")[0].free[:10]
    moved = observed.copy()
    G = lie.se3_exp(np.array([0.3, -2.0, 1.1, 40.0, -7.0, 12.0]))
    moved[:, :6] = lie.se3_log(G @ lie.se3_exp(observed[:, :6]))
    a, b = fc.forecast(observed, 6), fc.forecast(moved, 6)
    np.testing.assert_allclose(b[:, 6:], a[:, 6:], atol=1e-5)
    np.testing.assert_allclose(
        lie.se3_exp(b[:, :6]), G @ lie.se3_exp(a[:, :6]), atol=1e-4 * sk.size
    )
