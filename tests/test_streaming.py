"""StreamingForecaster: every forecast equals the batch path's on the same window; resampling,
missing joints and bad input."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from forecast import StreamingForecaster, kinematics, lie, models, shipped
from forecast.datasets import load_path
from forecast.datasets.windows import Normalizer
from forecast.errors import UserError
from forecast.evaluate import root_frame_positions
from forecast.forecaster import Forecaster
from forecast.rootframe import unwrap_rotvecs
from forecast.streaming import _unwrap_to_last

RECORDINGS = {"cmu": "cmu_walking.npz", "fish": "fish_s6.npz", "mouse": "mouse_s2.npz"}
TOLERANCE = 1e-6


def recording(species: str):
    return load_path(shipped.data_path(RECORDINGS[species]))[0]


def jittered_times(n: int, fps: float, seed: int = 0) -> np.ndarray:
    """Timestamps around the model's rate: jitter of +-30 % of a frame, and frames dropped."""
    rng = np.random.default_rng(seed)
    t = (np.arange(n) + rng.uniform(-0.3, 0.3, n)) / fps
    keep = rng.random(n) > 0.1
    keep[:3] = True
    return t[keep]


def assert_streams_like_batch(fc: Forecaster, frames: np.ndarray, times: np.ndarray) -> int:
    """Push every frame; after each, the forecast equals Forecaster.forecast on the window
    (from the fewest frames the network takes, so that short windows are compared too)."""
    stream = StreamingForecaster(fc, seconds=0.4, min_frames=fc.model.min_observed)
    compared = 0
    for frame, t in zip(frames, times, strict=True):
        result = stream.push(frame, t)
        if result is None:
            assert len(stream.window) < fc.model.min_observed
            continue
        expected = fc.forecast(stream.window, stream.horizon)
        np.testing.assert_allclose(result.frames, expected, rtol=0, atol=TOLERANCE)
        assert result.observed == len(stream.window)
        compared += 1
    return compared


def test_a_compiled_stream_forecasts_as_the_uncompiled_one():
    fc = Forecaster.load("mouse_res_gru")
    motion = recording("mouse")
    compiled = StreamingForecaster(fc, seconds=0.4, compile=True)
    plain = StreamingForecaster(fc, seconds=0.4)
    full = 0
    for i, frame in enumerate(motion.free[:80]):
        a, b = compiled.push(frame, i / fc.fps), plain.push(frame, i / fc.fps)
        if b is None:
            assert a is None
            continue
        # Fused float32 kernels round differently: equal to float32 precision through the
        # recurrence, not bit for bit; the root's translation (3:6) relative to its size.
        scale = np.ones(b.frames.shape[1])
        scale[3:6] = np.abs(b.frames[:, 3:6]).max()
        np.testing.assert_allclose(a.frames / scale, b.frames / scale, rtol=0, atol=1e-5)
        full += len(compiled.window) == fc.observed
    assert full == 80 - fc.observed + 1


def test_no_forecast_until_the_window_is_full_unless_asked_and_then_no_bands():
    fc = Forecaster.load("mouse_hmr")
    frames = recording("mouse").free[: fc.observed]
    full, early = StreamingForecaster(fc), StreamingForecaster(fc, min_frames=2)
    for i, frame in enumerate(frames):
        a, b = full.push(frame, i / fc.fps), early.push(frame, i / fc.fps)
        assert (a is None) == (i + 1 < fc.observed)
        assert (b is None) == (i + 1 < 2)
        if b is not None:
            assert (b.bands is None) == (i + 1 < fc.observed)
    assert a.bands is not None and a.observed == b.observed == fc.observed
    np.testing.assert_array_equal(a.frames, b.frames)
    for bad in (1, fc.observed + 1, 2.5, True):
        with pytest.raises(UserError, match="min_frames must be a whole number from 2 to 50"):
            StreamingForecaster(fc, min_frames=bad)


def test_compile_must_be_a_bool():
    with pytest.raises(UserError, match="compile must be True or False"):
        StreamingForecaster(Forecaster.load("mouse_res_gru"), compile="yes")


@pytest.mark.parametrize("name", shipped.checkpoint_names())
def test_shipped_checkpoints_stream_like_the_batch_path(name):
    fc = Forecaster.load(name)
    motion = recording(name.split("_")[0])
    times = jittered_times(75, fc.fps)
    frames = motion.free[: len(times)]
    assert assert_streams_like_batch(fc, frames, times) > 20  # past the 50-frame window too


# Untrained small models of every type, root-relative as the shipped ones are.
BUILT = {
    "hmr": {"hidden": 16, "steps": 3},
    "res_gru": {"hidden": 24},
    "erd": {"encoder": 8, "hidden": 12, "decoder": 8, "decoder_bottleneck": 6},
    "lstm3lr": {"hidden": 12},
    "dct_mlp": {"in_frames": 10, "out_frames": 4, "blocks": 2},
    "zero_velocity": {},
    "xyz": {"hidden": 12},
}


def test_every_model_type_is_covered():
    assert set(BUILT) == set(models.available())


@pytest.mark.parametrize("name", sorted(BUILT))
def test_every_model_type_streams_like_the_batch_path(name):
    motion = recording("mouse")
    torch.manual_seed(0)
    space = models.MODELS[name].space
    if space == "lie":
        data = motion.free[:300]
        normalizer = Forecaster.load("mouse_hmr", bands=False).normalizer
    else:
        data = motion.joint_positions[:300].reshape(300, -1)
        normalizer = Normalizer.fit([data])
    model = models.build(name, normalizer.used_dim, **BUILT[name])
    fc = Forecaster(model, motion.skeleton, normalizer, fps=motion.skeleton.fps, method=name,
                    observed=20, relative_root=True)  # fmt: skip
    times = jittered_times(45, fc.fps, seed=1)
    assert assert_streams_like_batch(fc, data[: len(times)], times) > 10


def test_on_grid_timestamps_keep_the_frames():
    fc = Forecaster.load("cmu_res_gru")
    frames = recording("cmu").free[:60]
    stream = StreamingForecaster(fc)
    for i, frame in enumerate(frames):
        result = stream.push(frame, 10.0 + i / fc.fps)
    np.testing.assert_array_equal(stream.window, frames[-fc.observed :])
    np.testing.assert_allclose(result.times, 10.0 + (59 + np.arange(1, 25)) / fc.fps)
    assert result.frames.shape == (24, fc.raw_dim)


def test_epoch_clock_timestamps_lose_no_frame():
    fc = Forecaster.load("mouse_res_gru")
    frames = recording("mouse").free[:60]
    stream = StreamingForecaster(fc, min_frames=1)
    start = 1.7e9  # seconds since 1970: k / fps is rounded to about 2e-7 s there
    for i, frame in enumerate(frames):
        result = stream.push(frame, start + i / fc.fps)
        assert result.observed == min(i + 1, fc.observed)  # each push completes its own frame
    np.testing.assert_array_equal(stream.window, frames[-fc.observed :])


def test_a_long_gap_is_bridged_by_the_newest_window():
    fc = Forecaster.load("mouse_res_gru")
    frames = recording("mouse").free
    stream = StreamingForecaster(fc)
    stream.push(frames[0], 0.0)
    result = stream.push(frames[1], 3600.0)  # an hour later: 90,000 grid frames, 50 kept
    assert result.observed == fc.observed
    np.testing.assert_allclose(result.times[0], 3600.0 + 1 / fc.fps)
    np.testing.assert_array_equal(stream.window[-1], frames[1])


def test_jittered_timestamps_resample_close_to_the_recording():
    fc = Forecaster.load("cmu_hmr")
    frames = recording("cmu").free[:80]
    rng = np.random.default_rng(3)
    # Frames at jittered times t_i = (i + e_i) / fps, sampled from the recording itself.
    stream = StreamingForecaster(fc)
    grid = np.arange(len(frames)) / fc.fps
    for i in range(0, len(frames), 2):  # half the frames missing
        t = grid[i] + rng.uniform(-0.2, 0.2) / fc.fps if i else 0.0
        j = int(round(t * fc.fps))
        stream.push(frames[j], t)
    window = stream.window
    g = stream._grid  # grid frame k is at time k / fps
    truth, held = frames[g - len(window) : g], frames[g - len(window) - 1 : g - 1]

    def joint_error(a, b):
        sk = fc.skeleton
        pa = root_frame_positions(kinematics.unpack(a, sk), sk)
        return np.linalg.norm(pa - root_frame_positions(kinematics.unpack(b, sk), sk), axis=-1)

    # Well under the error of holding the previous frame (what a 30 Hz stream would give).
    assert joint_error(window, truth).mean() < 0.5 * joint_error(held, truth).mean()


def test_rotations_interpolate_along_the_shorter_arc():
    fc = Forecaster.load("cmu_res_gru")
    stream = StreamingForecaster(fc)
    a = recording("cmu").free[0].copy()
    b = a.copy()
    col = fc.ball_joints[0]
    a[col : col + 3], b[col : col + 3] = [0, 0, 3.0], [0, 0, -3.0]  # 0.28 rad apart through pi
    stream.push(a, 0.0)
    stream.push(b, 2.0 / fc.fps)  # the grid frame between is half way
    middle = stream.window[1, col : col + 3]
    np.testing.assert_allclose(lie.so3_exp(middle), lie.so3_exp(np.array([0, 0, np.pi])),
                               atol=1e-9)  # fmt: skip


def test_nearest_resampling_takes_the_nearer_frame():
    fc = Forecaster.load("mouse_res_gru")
    frames = recording("mouse").free[:3]
    stream = StreamingForecaster(fc, resample="nearest")
    stream.push(frames[0], 0.0)
    stream.push(frames[1], 1.7 / fc.fps)  # grid frame 1 is nearer frame 1 (0.7 of the way)
    np.testing.assert_array_equal(stream.window[1], frames[1])


def test_missing_joints_are_carried_then_refused():
    fc = Forecaster.load("mouse_hmr")
    frames = recording("mouse").free[:60]
    stream = StreamingForecaster(fc, max_carry=0.1)
    for i in range(55):
        stream.push(frames[i], i / fc.fps)
    joint = 2
    cols = np.nonzero(fc.skeleton.dof_mask)[0] == joint
    frame = frames[55].copy()
    frame[cols] = np.nan
    result = stream.push(frame, 55 / fc.fps)
    name = fc.skeleton.joint_names[joint]
    assert result.carried == {name: pytest.approx(1 / fc.fps)}
    np.testing.assert_array_equal(stream.window[-1, cols], frames[54, cols])
    result = stream.push(frame, 56 / fc.fps)
    assert result.carried[name] == pytest.approx(2 / fc.fps)
    before = stream.window
    with pytest.raises(UserError, match=f"missing for longer than max_carry=0.1 s: {name}"):
        stream.push(frame, 57 / fc.fps)
    np.testing.assert_array_equal(stream.window, before)  # a refused push changes nothing
    assert stream.push(frames[57], 57 / fc.fps).carried == {}


@pytest.mark.parametrize(
    ("frame", "t", "message"),
    [
        (np.zeros(5), 1.0, r"a frame of shape \(5,\), expected \(12,\)"),
        (np.zeros((2, 12)), 1.0, "a frame of shape"),
        (np.full(12, np.inf), 1.0, "contains inf"),
        (np.zeros(12), 0.0, "timestamps must increase"),
        (np.zeros(12), float("nan"), "not finite"),
        (np.zeros(12), "soon", "not a number"),
        ("frame", 1.0, "array of numbers"),
    ],
)
def test_bad_input_is_one_clear_error(frame, t, message):
    stream = StreamingForecaster.load("mouse_res_gru")
    stream.push(np.zeros(12), 0.0)
    with pytest.raises(UserError, match=message):
        stream.push(frame, t)


def test_a_first_frame_with_missing_joints_is_refused():
    stream = StreamingForecaster.load("mouse_res_gru")
    frame = np.zeros(12)
    frame[0] = np.nan
    with pytest.raises(UserError, match="the first frame has NaN for joints .*nothing to carry"):
        stream.push(frame, 0.0)


@pytest.mark.parametrize(
    ("options", "message"),
    [({"seconds": 0}, "seconds"), ({"frames": 0}, "frames"), ({"max_carry": -1}, "max_carry"),
     ({"resample": "cubic"}, "resample")],
)  # fmt: skip
def test_bad_options(options, message):
    with pytest.raises(UserError, match=message):
        StreamingForecaster.load("mouse_res_gru", **options)


def test_pushes_faster_than_the_rate_reuse_the_forecast():
    fc = Forecaster.load("mouse_res_gru")
    frames = recording("mouse").free
    stream = StreamingForecaster(fc)
    for i in range(52):
        result = stream.push(frames[i], i / fc.fps)
    again = stream.push(frames[52], 51.5 / fc.fps)  # before the next grid time
    assert again is result


def test_results_are_read_only():
    stream = StreamingForecaster.load("mouse_res_gru")
    for i in range(stream.forecaster.observed):
        result = stream.push(np.zeros(12), i / stream.forecaster.fps)
    for array in (result.frames, result.times, result.bands[0.9]):
        with pytest.raises(ValueError, match="read-only"):
            array[0] = 1.0


def test_reset_starts_a_new_stream():
    stream = StreamingForecaster.load("mouse_res_gru")
    stream.push(np.zeros(12), 5.0)
    stream.reset()
    stream.push(np.zeros(12), 1.0)  # earlier than before the reset: a new clock
    assert len(stream.window) == 1


def test_fast_unwrap_equals_the_loop():
    rng = np.random.default_rng(0)
    for _ in range(50):
        walk = lie.so3_log(lie.so3_exp(np.cumsum(rng.normal(size=(4, 50, 3)) * 0.4, axis=1)))
        walk[:, rng.integers(0, 50, 5)] = 0.0  # frames that did not turn
        walk[0, -1] = 0.0  # as the root of the newest frame
        start = rng.integers(0, 45)
        walk[1, start : start + 4] = 0.0  # a tracker's repeated frames: a run of them
        walk[2, -4:-1] = 0.0  # ... just before the newest frame
        np.testing.assert_allclose(_unwrap_to_last(walk), unwrap_rotvecs(walk, -1), atol=1e-9)
