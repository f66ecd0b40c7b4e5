"""Keypoint layouts fitted onto the cmu skeleton: a CMU recording re-expressed in each layout and
fitted back gives the same forecast inputs on what the layout determines."""

import os
from pathlib import Path

import numpy as np
import pytest

from forecast import keypoints, kinematics, poses
from forecast import rollout as rollouts
from forecast import skeleton as skeletons
from forecast.datasets import load_path
from forecast.errors import UserError
from forecast.motion import Motion
from forecast.shipped import data_path
from sim.cli import main

CMU = skeletons.get("cmu")
TIGHT = 1e-9  # of the skeleton's size, or radians: exact up to rounding
LIMBS = [("lfemur", "ltibia"), ("ltibia", "lfoot"), ("lhumerus", "lradius"),
         ("lradius", "lwrist"), ("rfemur", "rtibia"), ("rtibia", "rfoot"),
         ("rhumerus", "rradius"), ("rradius", "rwrist")]  # fmt: skip


@pytest.fixture(scope="module", params=["walking", "test_soccer"])
def recording(request, data_dir_optional):
    if request.param == "walking":
        return load_path(data_path("cmu_walking.npz"))[0]
    if data_dir_optional is None:
        pytest.skip("real data not found")
    path = data_dir_optional / "cmu_mocap_expmap" / "test" / "soccer" / "soccer_1.txt"
    return load_path(path, "cmu")[0]


@pytest.fixture(scope="module")
def data_dir_optional():
    root = Path(
        os.environ.get("HMRSIM_DATA", Path(__file__).resolve().parents[2] / "shared" / "data")
    )
    return root if root.is_dir() else None


def _free_columns(joints) -> np.ndarray:
    owner = np.nonzero(CMU.dof_mask)[0]
    return np.flatnonzero(np.isin(owner, [CMU.joint_index(j) for j in joints]))


def _reference(motion: Motion) -> Motion:
    """The recording's joint positions fitted as they are: the best any positions can give
    (the twists about the bones are at rest in it, as in every positions fit)."""
    return Motion(CMU, motion.fps, positions=motion.joint_positions)


@pytest.mark.parametrize("name", ["smpl24", "kinect25"])
def test_layouts_with_a_pelvis_give_the_same_inputs(recording, name):
    ref = _reference(recording)
    kp = keypoints.from_cmu_positions(recording.joint_positions, name)
    fitted = keypoints.to_motion(kp * 0.001, name, recording.fps)  # metres in, scaled back
    assert fitted.meta["keypoints"]["scale"] == pytest.approx(1000.0, rel=1e-12)
    det = keypoints.determined(name)
    cols = _free_columns(("root", *det))
    assert np.abs(fitted.free[:, cols] - ref.free[:, cols]).max() < 1e-7
    # Every keypoint's joint lands where the recording's is.
    mapped = [CMU.joint_index(j) for j in keypoints.layout(name).joints]
    P = kinematics.free_to_positions(fitted.free, CMU)[:, mapped]
    assert np.abs(P - recording.joint_positions[:, mapped]).max() < 1e-7 * CMU.size
    # What the layout cannot show is at rest: e.g. the toes (no keypoint beyond them).
    rest = _free_columns(fitted.meta["keypoints"]["at_rest"])
    free_rest = kinematics.pack(poses.expmap_to_lie(np.zeros(3 + 3 * 38), CMU), CMU)
    assert np.abs(fitted.free[:, rest] - free_rest[rest]).max() < 1e-9


def test_coco_limbs_point_the_same_way_and_the_trunk_is_close(recording):
    ref = _reference(recording)
    kp = keypoints.from_cmu_positions(recording.joint_positions, "coco17")
    fitted = keypoints.to_motion(kp, "coco17", recording.fps)
    P = kinematics.free_to_positions(fitted.free, CMU)
    Q = kinematics.free_to_positions(ref.free, CMU)
    for a, b in LIMBS:
        i, j = CMU.joint_index(a), CMU.joint_index(b)
        u, v = P[:, j] - P[:, i], Q[:, j] - Q[:, i]
        cos = (u * v).sum(-1) / np.linalg.norm(u, axis=-1) / np.linalg.norm(v, axis=-1)
        assert np.arccos(np.clip(cos, -1, 1)).max() < 1e-6, (a, b)
    # The root and thorax come from the hips and shoulders by the rest pose: the pelvis' tilt
    # against the trunk and the spine's bend are not COCO's to show, so the root moves, and the
    # keypoints' joints with it. Measured: 0.7 % (walking) and 1.5 % (soccer) of the size at
    # most (docs/keypoints.md has every CMU test action: up to 4.8 %, jumping).
    err = np.linalg.norm(P - Q, axis=-1) / CMU.size
    mapped = [0] + [CMU.joint_index(j) for j in keypoints.layout("coco17").joints]
    assert err[:, mapped].max() < 0.025


def test_determined_joints_per_layout():
    assert "lfoot" not in keypoints.determined("coco17")  # no toe keypoint
    assert "lfoot" in keypoints.determined("smpl24")
    assert "lthumb" in keypoints.determined("kinect25")
    assert "lthumb" not in keypoints.determined("smpl24")
    for name in keypoints.LAYOUTS:
        assert {"lfemur", "ltibia", "lhumerus", "lradius"} <= set(keypoints.determined(name))


def test_z_up_keypoints(recording):
    kp = keypoints.from_cmu_positions(recording.joint_positions, "smpl24")
    z_up = np.stack([kp[..., 0], -kp[..., 2], kp[..., 1]], axis=-1)  # y-up -> z-up
    a = keypoints.to_motion(kp, "smpl24", recording.fps)
    b = keypoints.to_motion(z_up, "smpl24", recording.fps, up="z")
    assert np.allclose(a.positions, b.positions, atol=1e-9 * CMU.size)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            ("smpl24", np.zeros((5, 17, 3))),
            r"keypoints of shape \(5, 17, 3\), expected \(T, 24, 3\)",
        ),
        (("openpose", np.zeros((5, 17, 3))), r"keypoint layout 'openpose': unknown; choose one"),
        (("coco17", np.zeros((0, 17, 3))), r"expected \(T, 17, 3\)"),
    ],
)
def test_bad_keypoints_are_one_clear_error(args, message):
    name, kp = args
    with pytest.raises(UserError, match=message):
        keypoints.to_motion(kp, name, 30.0)


def test_nan_names_the_frame_and_keypoint():
    kp = keypoints.from_cmu_positions(load_path(data_path("cmu_walking.npz"))[0]
                                      .joint_positions[:5], "coco17")  # fmt: skip
    kp[3, 9, 1] = np.nan
    with pytest.raises(UserError, match=r"f.npy: keypoint 'left_wrist' is NaN or inf in frame 3"):
        keypoints.to_motion(kp, "coco17", 30.0, source="f.npy")


def _run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_forecasts_keypoints(tmp_path, capsys):
    motion = load_path(data_path("cmu_walking.npz"))[0]
    kp = keypoints.from_cmu_positions(motion.joint_positions, "kinect25") / 1000.0
    path = tmp_path / "kinect.npy"
    np.save(path, kp)
    out = tmp_path / "k.npz"
    code, text, _ = _run(capsys, "predict", "--model", "cmu_hmr", "--input", str(path),
                         "--keypoints", "kinect25", "--seconds", "1", "-o", str(out))  # fmt: skip
    assert code == 0 and "fitted from kinect25 keypoints" in text
    r = rollouts.load(out)
    assert r.meta["keypoints"]["layout"] == "kinect25" and r.skeleton.name == "cmu"
    ref = _reference(motion)
    assert np.abs(r.observed[:, :6] - ref.free[:50, :6]).max() < 1e-7
    bad = tmp_path / "bad.npy"
    np.save(bad, kp[:, :20])
    code, _, err = _run(capsys, "predict", "--model", "cmu_hmr", "--input", str(bad),
                        "--keypoints", "kinect25", "-o", str(out))  # fmt: skip
    assert code == 2 and str(bad) in err and "expected (T, 25, 3)" in err
    assert len(err.strip().splitlines()) == 1
