"""World root forecasts: the extrapolations, the rollout's root, ground terms in the score."""

import json

import numpy as np
import pytest

from forecast import kinematics, lie, trajectory
from forecast import rollout as rollouts
from forecast import skeleton as skeletons
from forecast.datasets import load_path
from forecast.errors import UserError
from forecast.forecaster import Forecaster
from forecast.shipped import data_path

UP = np.array([0.0, 1.0, 0.0])


@pytest.fixture
def run_cli(capsys):
    from sim.cli import main

    def run(*argv):
        code = main(list(argv))
        out, err = capsys.readouterr()
        return code, out, err

    return run


def _walk(T: int, fps: float, speed: float, yaw_rate: float) -> np.ndarray:
    """Root twists of a body walking a circle (speed units/s, yaw rate rad/s), y up."""
    t = np.arange(T) / fps
    heading = yaw_rate * t
    R = lie.so3_exp(heading[:, None] * UP)
    forward = np.einsum("tij,j->ti", R, [0.0, 0.0, 1.0])
    if yaw_rate:
        r = speed / yaw_rate
        p = np.stack([r * (1 - np.cos(heading)), np.full(T, 900.0), r * np.sin(heading)], 1)
    else:
        p = np.stack([np.zeros(T), np.full(T, 900.0), speed * t], 1)
    assert np.allclose(np.gradient(p, axis=0)[1:-1] * fps, speed * forward[1:-1], rtol=1e-2)
    E = np.zeros((T, 4, 4))
    E[:, :3, :3], E[:, :3, 3], E[:, 3, 3] = R, p, 1.0
    return lie.se3_log(E)


def test_body_frame_keeps_a_curve_and_constant_velocity_goes_straight():
    fps, obs, horizon = 60.0, 50, 120
    whole = _walk(obs + horizon, fps, 1000.0, 0.8)
    truth = trajectory.root_transforms(whole[obs:])[1]
    kw = {"decay_seconds": 0.0}
    bf = trajectory.extrapolate(whole[:obs], horizon, fps, UP, "body_frame", **kw)
    cv = trajectory.extrapolate(whole[:obs], horizon, fps, UP, "constant_velocity", **kw)
    hold = trajectory.extrapolate(whole[:obs], horizon, fps, UP, "hold")
    e_bf = trajectory.position_error(bf.positions, truth, UP)[-1]
    e_cv = trajectory.position_error(cv.positions, truth, UP)[-1]
    e_hold = trajectory.position_error(hold.positions, truth, UP)[-1]
    # What is left is the chord's shortfall from the arc over the fit window.
    assert e_bf < 0.05 * min(e_cv, e_hold)
    assert np.allclose(bf.yaw[-1], 0.8 * horizon / fps, rtol=1e-6)
    assert np.allclose(hold.positions, trajectory.root_transforms(whole[obs - 1 : obs])[1])


def test_decay_stops_the_body_and_sway_is_held():
    fps = 60.0
    whole = _walk(50, fps, 1000.0, 0.0)
    track = trajectory.extrapolate(whole, 3000, fps, UP, "body_frame", size=1000.0)
    start = trajectory.root_transforms(whole[-1:])[1][0]
    travelled = np.linalg.norm(track.positions[-1] - start)
    # The step n is exp(-n / (tau fps)) of the last: the whole way is about speed times tau.
    steps = 1.0 / np.expm1(1.0 / (trajectory.DECAY_SECONDS * fps))
    assert travelled == pytest.approx(1000.0 / fps * steps, rel=1e-6)
    slow = trajectory.extrapolate(whole, 100, fps, UP, "body_frame", size=1e5)
    assert np.ptp(slow.positions, axis=0).max() == 0.0


def test_apply_moves_the_root_keeps_its_height_and_turns_its_heading():
    fps = 60.0
    whole = _walk(80, fps, 1000.0, 0.5)
    obs, pred = whole[:50], whole[50:].copy()
    pred[:, :6] = whole[49, :6]  # a forecast whose root stands still
    track = trajectory.extrapolate(obs, len(pred), fps, UP, "body_frame", decay_seconds=0.0)
    moved = trajectory.apply(pred, obs, track)
    R, p = trajectory.root_transforms(moved)
    assert np.allclose(p[:, [0, 2]], track.positions[:, [0, 2]], atol=1e-9)
    assert np.allclose(p[:, 1], 900.0)
    R_last = trajectory.root_transforms(obs[-1:])[0][0]
    yaw = lie.so3_log(R @ R_last.T) @ UP
    assert np.allclose(yaw, track.yaw, atol=1e-9)


def test_up_axis_per_skeleton():
    assert np.allclose(trajectory.up_axis(skeletons.get("cmu")), UP)
    assert np.allclose(trajectory.up_axis(skeletons.get("mouse")), [0.0, 0.0, 1.0])


def test_unknown_method_is_a_user_error():
    with pytest.raises(UserError, match="trajectory 'straight': unknown"):
        trajectory.check_method("straight")


@pytest.fixture(scope="module")
def cmu_rollout():
    motion = load_path(data_path("cmu_walking.npz"))[0]
    fc = Forecaster.load("cmu_hmr")
    return motion, fc.predict(motion.free[:50], seconds=4, ground_truth=motion.free[50:])


def test_forecaster_writes_a_world_root(cmu_rollout, tmp_path):
    motion, r = cmu_rollout
    assert r.meta["trajectory"] == "body_frame"
    assert r.root.shape == (len(r.observed) + len(r.predicted), 3)
    # The root is the frames' own, so the rollout is consistent whichever is read.
    assert np.allclose(r.root, trajectory.world_root(r.observed, r.predicted))
    assert np.allclose(
        r.root[:50], kinematics.free_to_positions(motion.free[:50], r.skeleton)[:, 0]
    )
    back = rollouts.load(r.save(tmp_path / "r.npz"))
    assert back.meta == {"trajectory": "body_frame"}
    assert np.array_equal(back.root, r.root)
    none = Forecaster.load("cmu_hmr").predict(motion.free[:50], frames=10, root=None)
    assert none.root is None and none.meta == {}


def test_score_assesses_ground_terms_for_a_human_forecast(cmu_rollout):
    from sim import score

    _, r = cmu_rollout
    report = score(r, timeline=False, spectra=False)
    assert report.data["has_root"] is True
    for term in ("ground_penetration", "floating", "foot_skating"):
        assert term in report.data["terms"]
    assert not any("no root trajectory" in n for n in report.data["notes"])
    json.dumps(report.data["rollout_meta"])


def test_cli_predict_trajectory_option(tmp_path, run_cli):
    out = tmp_path / "walk.npz"
    code, _, _ = run_cli("predict", "--model", "zero_velocity", "--input",
                         str(data_path("cmu_walking.npz")), "--seconds", "2",
                         "--trajectory", "hold", "-o", str(out))  # fmt: skip
    assert code == 0
    r = rollouts.load(out)
    assert r.meta["trajectory"] == "hold"
    assert np.allclose(r.root[50:], r.root[49])
    with pytest.raises(SystemExit) as exc:
        run_cli(
            "predict",
            "--model",
            "zero_velocity",
            "--input",
            str(data_path("cmu_walking.npz")),
            "--trajectory",
            "sideways",
            "-o",
            str(out),
        )
    assert exc.value.code == 2


def test_ground_offsets_remove_drift_and_keep_strides():
    fps = 60.0
    t = np.arange(600) / fps
    stride = 20.0 * np.abs(np.sin(np.pi * t))  # the lowest joint's rise and fall, 1 s a stride
    observed = stride[:60]
    # Inside the observed heights: nothing moves (a held pose, the real future).
    assert np.array_equal(trajectory.ground_offsets(observed, stride[60:], fps), np.zeros(540))
    # A forecast sinking 1 unit a frame comes back to the observed span, its strides kept.
    drifting = stride[60:] - np.arange(540)
    grounded = drifting + trajectory.ground_offsets(observed, drifting, fps)
    mean = np.convolve(grounded, np.ones(60) / 60, mode="valid")  # (the offsets vary a little
    # over a stride, so its mean is the clipped one only to a fraction of the span)
    assert mean.min() >= observed.min() - 1.0 and mean.max() <= observed.max() + 1.0
    assert np.allclose(np.diff(grounded[100:160]), np.diff(stride[160:220]), atol=1.0)


def test_a_long_human_forecast_keeps_its_lowest_joint_on_the_observed_floor():
    motion = load_path(data_path("cmu_walking.npz"))[0]
    fc = Forecaster.load("cmu_walking_hmr")
    r = fc.predict(motion.free[:50], seconds=30)
    own = fc.predict(motion.free[:50], seconds=30, root="model")
    up = trajectory.up_axis(r.skeleton)
    observed = trajectory.lowest_heights(r.observed, r.skeleton, up)
    lowest = {k: trajectory.lowest_heights(x.predicted, r.skeleton, up) for k, x in
              (("grounded", r), ("own", own))}  # fmt: skip
    span = np.ptp(observed)
    # Its own height drifts far off the floor; grounded, each second stays within the span.
    assert np.abs(lowest["own"] - observed.mean()).max() > 10 * span
    per_second = lowest["grounded"][: 30 * 60].reshape(30, 60).mean(axis=1)
    assert np.all(np.abs(per_second - observed.mean()) < span)
