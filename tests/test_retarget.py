"""Recordings of another subject or rig forecast by the CMU model: retargeting, ``.asf`` input."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from forecast import datasets, retarget
from forecast import rollout as rollouts
from forecast import skeleton as skeletons
from forecast.errors import UserError
from forecast.forecaster import Forecaster
from forecast.predict import forecast_motion
from forecast.rootframe import ball_joint_columns
from sim.cli import main

CMU = skeletons.get("cmu")


def _run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def _joint_error(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per frame, the mean angle (rad) between the ball joints' rotations of two free vectors."""
    cols = np.array(ball_joint_columns(CMU))[:, None] + np.arange(3)
    ra = Rotation.from_rotvec(a[:, cols].reshape(-1, 3))
    rb = Rotation.from_rotvec(b[:, cols].reshape(-1, 3))
    return (ra.inv() * rb).magnitude().reshape(len(a), -1).mean(1)


@pytest.fixture(scope="module")
def amc(data_dir):
    return datasets.load_path(data_dir / "cmu_asfamc" / "01_01.amc")[0]


@pytest.mark.parametrize(
    "path", ["cmu_asfamc/01_01.amc", "cmu_bvh/01_01.bvh", "cmu_bvh/131_02.bvh"]
)
def test_every_matched_bone_points_where_the_recording_s_does(data_dir, path):
    motion = datasets.load_path(data_dir / path)[0]
    out, info = retarget.retarget(motion, CMU)
    assert out.skeleton is CMU and out.fps == 60.0 and info["unmatched"] == []
    src = retarget.resample(motion, 60.0).joint_positions
    P = out.joint_positions
    _, match = retarget.correspondence(motion.skeleton, CMU)
    for j, k in match.items():
        if CMU.dof[j] == 0:
            continue  # the benchmark skeleton fixes these: at rest relative to the parent
        for c in CMU.children[j]:
            if c in match and CMU.lengths[c] > 0:
                a, b = P[:, c] - P[:, j], src[:, match[c]] - src[:, k]
                cos = (a * b).sum(-1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
                assert cos.min() > 1 - 1e-9, (CMU.joint_names[j], CMU.joint_names[c])


def test_the_same_trial_as_amc_and_as_bvh_lands_on_the_same_poses(data_dir, amc):
    bvh = datasets.load_path(data_dir / "cmu_bvh" / "01_01.bvh")[0]
    a = retarget.retarget(amc, CMU)[0].joint_positions
    b = retarget.retarget(bvh, CMU)[0].joint_positions
    n = min(len(a), len(b))
    gap = np.linalg.norm(a[1:n] - b[1:n], axis=-1)
    # Two exports of one capture (different rest poses, units and joint names): 7.9 units apart
    # on average (about 6 mm; the cmu skeleton's unit is 0.81 mm), the 99th percentile 29.
    assert gap.mean() < 12.0 and np.percentile(gap, 99) < 40.0


def test_a_cmu_model_forecasts_another_subject_from_the_cli(data_dir, tmp_path, capsys):
    out = tmp_path / "s01.npz"
    code, text, _ = _run(capsys, "predict", "--model", "cmu_hmr", "--input",
                         str(data_dir / "cmu_asfamc" / "01_01.amc"), "--start", "400",
                         "--seconds", "1", "-o", str(out))  # fmt: skip
    assert code == 0 and "retargeted from skeleton '01'" in text
    r = rollouts.load(out)
    note = r.meta["retargeted_from"]
    assert note["skeleton"] == "01" and note["fps"] == [120.0, 60.0] and note["unmatched"] == []
    assert note["root_scale"] == pytest.approx(1.24, abs=0.02)  # mm -> the cmu unit (0.81 mm)
    assert r.skeleton.name == "cmu" and r.fps == 60.0 and len(r.predicted) == 60
    hmr = _joint_error(r.predicted[:10], r.ground_truth[:10])
    motion = datasets.load_path(data_dir / "cmu_asfamc" / "01_01.amc")[0]
    zv = forecast_motion(Forecaster.zero_velocity(CMU, 60.0), motion, 400, seconds=1, root=None)
    zero = _joint_error(zv.predicted[:10], zv.ground_truth[:10])
    # On this window the model is closer than a held pose at each of the first 10 frames (on
    # all 22 windows a second apart it is not: 0.086 rad against 0.071, see the README).
    assert np.all(hmr < zero) and hmr[0] < 0.05
    code, text, _ = _run(capsys, "score", str(out))
    assert code == 0 and "input: retargeted from skeleton '01'" in text


def test_a_bvh_recording_too(data_dir, tmp_path, capsys):
    out = tmp_path / "bvh.npz"
    code, _, _ = _run(capsys, "predict", "--model", "cmu_hmr", "--input",
                      str(data_dir / "cmu_bvh" / "01_01.bvh"), "--start", "400", "--seconds",
                      "1", "-o", str(out))  # fmt: skip
    assert code == 0
    r = rollouts.load(out)
    assert r.meta["retargeted_from"]["scheme"] == "fairmotion"
    assert _joint_error(r.predicted[:1], r.ground_truth[:1])[0] < 0.05


def test_asf_input_lists_its_amc_files(data_dir, tmp_path, capsys):
    code, out, _ = _run(capsys, "data", "info", str(data_dir / "cmu_asfamc" / "01.asf"))
    assert code == 0 and "1 sequence" in out and "01_01: 2751 frames at 120 fps" in out
    lone = tmp_path / "01.asf"
    lone.write_bytes((data_dir / "cmu_asfamc" / "01.asf").read_bytes())
    code, _, err = _run(capsys, "data", "info", str(lone))
    assert code == 2 and str(lone) in err and "no motion files beside it" in err
    assert len(err.strip().splitlines()) == 1


def test_a_skeleton_with_other_joints_is_refused_clearly(data_dir):
    fish = Forecaster.load("fish_hmr")
    motion = datasets.load_path(data_dir / "cmu_asfamc" / "01_01.amc")[0]
    with pytest.raises(UserError, match=r"01_01.amc: skeleton '01' shares too few joints"):
        forecast_motion(fish, motion, seconds=1)
