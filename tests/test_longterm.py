"""Long forecasts: re-anchored chunks, per-frame feedback, the joint-range projection, the
training settings they need, and the long-term experiment's summary."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from forecast import kinematics, lie, models
from forecast.errors import UserError
from forecast.forecaster import Forecaster
from forecast.train import dataset_for
from forecast.train_config import TrainConfig
from sim import longterm, mjcf
from sim.projection import joint_range_projection


def _cmu_window(data_dir):
    from forecast import datasets

    ws = datasets.get("cmu", actions=("walking",)).test_windows(
        data_dir / "cmu_mocap_expmap", progress=False
    )
    return ws.windows[0].observed_frames()


def test_anchored_forecast_is_made_of_chunks_from_the_last_frames(data_dir):
    fc = Forecaster.load("cmu_res_gru")
    obs = _cmu_window(data_dir)
    whole = fc.forecast(obs, 25)
    fc.anchor_every = 10
    chunked = fc.forecast(obs, 25)
    np.testing.assert_array_equal(chunked[:10], whole[:10])  # the first chunk is one pass
    second = fc.forecast(np.concatenate([obs, chunked[:10]])[-50:], 10)
    fc.anchor_every = 0
    np.testing.assert_allclose(chunked[10:20], fc.forecast(np.concatenate([obs, chunked[:10]]), 10))
    np.testing.assert_allclose(chunked[10:20], second)


@pytest.mark.parametrize("name", ["hmr", "res_gru", "erd", "lstm3lr", "dct_mlp", "zero_velocity"])
def test_feedback_acts_on_every_fed_back_frame(name):
    torch.manual_seed(0)
    small = {"hmr": {"hidden": 16}, "res_gru": {"hidden": 16},
             "erd": {"encoder": 8, "hidden": 16, "decoder": 8, "decoder_bottleneck": 4},
             "lstm3lr": {"hidden": 16}, "dct_mlp": {"in_frames": 12, "out_frames": 3,
                                                    "blocks": 2}}.get(name, {})  # fmt: skip
    model = models.build(name, 5, **small).eval()
    obs = torch.randn(2, 12, 5)
    with torch.no_grad():
        plain = model(obs, 7)
        same = model(obs, 7, lambda f: f)
        clamped = model(obs, 7, lambda f: f.clamp(-0.01, 0.01))
    torch.testing.assert_close(same, plain)
    assert clamped.abs().max() <= 0.01 + 1e-7


def test_projection_clamps_out_of_range_frames_and_keeps_the_rest():
    sk = Forecaster.load("cmu_hmr").skeleton
    ranges = mjcf.RangeSet(mjcf.joint_ranges(sk))
    project = joint_range_projection(sk)
    rng = np.random.default_rng(0)
    free = np.zeros((40, sk.num_free))
    free[20:] = rng.normal(0.0, 1.2, (20, sk.num_free))  # far beyond human ranges
    free[:20] = project(free[20:])  # in range by construction

    def excess_deg(x):
        full = kinematics.unpack(x, sk)
        return np.degrees(ranges.excess(lie.so3_exp(full[:, ranges.joints, :3]))).max(axis=(1, 2))

    assert excess_deg(free[20:]).min() > 10.0
    out = project(free)
    assert np.median(excess_deg(out[20:])) < 0.5
    np.testing.assert_array_equal(out[:20][excess_deg(free[:20]) == 0],
                                  free[:20][excess_deg(free[:20]) == 0])  # fmt: skip
    np.testing.assert_array_equal(out[:, :6], free[:, :6])  # the root is not a joint range


def test_a_forecast_with_the_projection_stays_in_range(data_dir):
    fc = Forecaster.load("cmu_hmr")
    sk = fc.skeleton
    ranges = mjcf.RangeSet(mjcf.joint_ranges(sk))
    obs = _cmu_window(data_dir)
    pred = fc.forecast(obs, 300, project=joint_range_projection(sk))
    full = kinematics.unpack(pred, sk)
    ex = np.degrees(ranges.excess(lie.so3_exp(full[:, ranges.joints, :3])))
    assert np.median(ex.max(axis=(1, 2))) < 0.5


def test_actions_setting_restricts_the_dataset_and_refuses_unknown_ones():
    assert dataset_for(TrainConfig(dataset="cmu", actions="walking")).actions == ("walking",)
    with pytest.raises(UserError, match="flying"):
        dataset_for(TrainConfig(dataset="cmu", actions="walking,flying"))
    with pytest.raises(UserError, match="no actions"):
        dataset_for(TrainConfig(dataset="fish", actions="swim"))
    with pytest.raises(UserError, match="input_noise"):
        TrainConfig(input_noise=-1.0)


def _report(score, timeline, frozen=0.0, freeze=None, jerk=1.0, drift=None):
    metrics = {"freezing": {"frozen_fraction": frozen, "freeze_time_s": freeze},
               "smoothness": {"jerk_ratio": jerk}, "joint_limits": {"frame_excess_deg": 0.0},
               "self_penetration": {"rate": 0.0}}  # fmt: skip
    if drift is not None:
        metrics["bone_length"] = {"mean_drift": drift}
    return {"score": score, "timeline": {"score": timeline}, "metrics": metrics,
            "terms": {"smoothness": {"ok": 6.0}}}  # fmt: skip


def test_summary_and_the_papers_sentences():
    records = [{"rollout": f"x/{model}/window_{k}.npz", "report": rep}
               for model, reps in {
                   "hmr": [_report(90, [100] * 48 + [40, 40]) for _ in range(3)],
                   "lstm3lr": [_report(10, [60] + [5] * 49, 0.98, 0.5) for _ in range(3)],
                   "res_gru": [_report(20, [80] * 6 + [5] * 44, 0.8, 6.0) for _ in range(3)],
                   "erd": [_report(30, [30] * 50, jerk=20.0) for _ in range(3)],
                   "xyz": [_report(30, [30] * 50, drift=0.001) for _ in range(3)],
               }.items() for k, rep in enumerate(reps)]  # fmt: skip
    table = longterm.summarise(records, ["hmr", "lstm3lr", "res_gru", "erd", "xyz"])
    assert table["hmr"]["first_below_50_s"] == 48.0
    assert table["hmr"]["seconds_at_least_50"] == 48.0
    assert table["res_gru"]["freeze_time_s"] == 6.0
    verdicts = {c["model"]: c["confirmed"] for c in longterm.claims(table)}
    assert verdicts == {"lstm3lr": True, "erd": True, "res_gru": True, "xyz": False, "hmr": True}
    text = longterm.format_table({"table": table, "short_term_mae": {}, "claims":
                                  longterm.claims(table)})  # fmt: skip
    assert "| hmr | 90 |" in text and "**no**" in text


def test_long_term_experiment_end_to_end(data_dir, tmp_path):
    setup = longterm.Setup("cmu", str(data_dir / "cmu_mocap_expmap"), ("walking",), seconds=2.0)
    result = longterm.run(setup, tmp_path, models=["hmr"], runs={"hmr": "cmu_hmr"},
                          project=["hmr"], workers=1, video=False, progress=False)  # fmt: skip
    assert set(result["table"]) == {"zero_velocity", "hmr", "hmr+project"}
    assert result["table"]["hmr"]["rollouts"] == 8
    assert len(result["table"]["hmr"]["timeline"]) == 2
    assert set(result["short_term_mae"]) == {"zero_velocity", "hmr", "hmr+project"}
    for name in ("table.md", "result.json", "timeline.png"):
        assert (tmp_path / name).stat().st_size > 0
    # A rerun keeps what is there: same rollouts, same scores.
    again = longterm.run(setup, tmp_path, models=["hmr"], runs={"hmr": "cmu_hmr"},
                         project=["hmr"], workers=1, video=False, progress=False)  # fmt: skip
    assert again["table"] == result["table"]


def _deepest_excess(free, sk, allowance):
    from forecast.rollout import Rollout
    from sim import drive
    from sim.plausibility import context, frame_series

    r = Rollout(skeleton=sk, fps=60.0, observed=free[:1], predicted=free, method="x", space="lie")
    s = frame_series(drive.drive_rollout(r), context(sk))
    return s.contacts.deepest(len(free) + 1, allowance)[0][1:]


def test_contact_projection_pulls_crossed_thighs_apart(data_dir):
    from sim.plausibility import shipped_stats
    from sim.projection import contact_projection

    fc = Forecaster.load("cmu_hmr")
    sk = fc.skeleton
    allowance = shipped_stats(sk, 60.0).pair_allowance
    frame = _cmu_window(data_dir)[-1]
    lfemur = sk.joint_names.index("lfemur")
    col = int(np.flatnonzero(np.nonzero(sk.dof_mask)[0] == lfemur)[0])
    crossed = np.repeat(frame[None], 6, axis=0)
    for k in range(6):  # the left thigh swung across the right one, further each frame
        R = lie.so3_exp(crossed[k, col : col + 3]) @ lie.so3_exp(np.array([0, 0, -0.15 * (k + 1)]))
        crossed[k, col : col + 3] = lie.so3_log(R)
    before = _deepest_excess(crossed, sk, allowance)
    assert before.max() > 20.0  # skeleton units (mm of the CMU skeleton)
    after = _deepest_excess(contact_projection(sk, allowance)(crossed), sk, allowance)
    assert after.max() < 0.25 * before.max()
    untouched = contact_projection(sk, allowance)(frame[None])
    np.testing.assert_array_equal(untouched, frame[None])  # a real frame comes back as it was


def test_a_stream_of_a_re_anchored_run_equals_the_batch_path(data_dir):
    from forecast import StreamingForecaster

    fc = Forecaster.load("cmu_walking_hmr")
    assert fc.anchor_every == 100
    stream = StreamingForecaster(fc, seconds=2.0)  # 120 frames: two chunks
    frames = _cmu_window(data_dir)
    for i, frame in enumerate(frames):
        result = stream.push(frame, i / fc.fps)
    assert len(result.frames) == 120
    np.testing.assert_allclose(result.frames, fc.forecast(stream.window, 120), rtol=0, atol=1e-9)
