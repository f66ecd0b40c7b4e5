"""Training windows, validation split and normaliser (forecast.datasets.windows)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from forecast.datasets.windows import (
    Normalizer,
    TrainSampler,
    split_validation,
    validation_starts,
)
from forecast.errors import DataError, UserError


def _arrays(seed=0, lengths=(120, 75, 300), dim=6):
    rng = np.random.default_rng(seed)
    out = []
    for n in lengths:
        a = rng.normal(size=(n, dim)) * np.arange(1, dim + 1) + np.arange(dim)
        a[:, 2] = 3.5  # a constant dimension
        out.append(a)
    return out


# ---------------------------------------------------------------------- sampler


def test_sampler_windows_are_consecutive_frames_of_one_sequence():
    arrays = [np.arange(n)[:, None] * 1.0 + 1000 * k for k, n in enumerate((40, 25, 90))]
    s = TrainSampler(arrays, window=20, seed=1)
    assert s.num_windows == 21 + 6 + 71
    idx = s.sample_index(500)
    assert np.all((idx[:, 1] >= 0) & (idx[:, 1] <= np.array([20, 5, 70])[idx[:, 0]]))
    batch = s.sample(64)
    assert batch.shape == (64, 20, 1)
    steps = np.diff(batch[..., 0], axis=1)
    assert np.all(steps == 1.0)  # consecutive frames, never across sequences


def test_sampler_draws_every_window_about_equally():
    arrays = [np.zeros((30, 1)), np.zeros((12, 1))]
    s = TrainSampler(arrays, window=10, seed=0)
    idx = s.sample_index(24000)
    flat = np.where(idx[:, 0] == 0, idx[:, 1], 21 + idx[:, 1])
    counts = np.bincount(flat, minlength=24)
    assert counts.min() > 800 and counts.max() < 1200  # 1000 expected each


def test_sampler_is_seeded():
    a = TrainSampler(_arrays(), 30, seed=7).sample(16)
    b = TrainSampler(_arrays(), 30, seed=7).sample(16)
    c = TrainSampler(_arrays(), 30, seed=8).sample(16)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_sampler_resume_is_exact_through_json():
    straight = TrainSampler(_arrays(), 30, seed=3)
    expected = [straight.sample(16) for _ in range(10)]
    first = TrainSampler(_arrays(), 30, seed=3)
    got = [first.sample(16) for _ in range(4)]
    state = json.loads(json.dumps(first.state_dict()))
    assert state["draws"] == 64
    resumed = TrainSampler(_arrays(), 30, seed=99)
    resumed.load_state_dict(state)
    got += [resumed.sample(16) for _ in range(6)]
    for e, g in zip(expected, got, strict=True):
        np.testing.assert_array_equal(e, g)
    assert resumed.seed == 3 and resumed.draws == 160


def test_sampler_state_for_other_data_is_refused():
    state = TrainSampler(_arrays(), 30, seed=3).state_dict()
    other = TrainSampler(_arrays(lengths=(200,)), 30, seed=3)
    with pytest.raises(UserError, match="sampler state is for"):
        other.load_state_dict(state)
    with pytest.raises(UserError, match="invalid sampler state"):
        other.load_state_dict({"window": 30})


def test_sampler_needs_a_window_that_fits():
    with pytest.raises(DataError, match="no training sequence holds a 50-frame window"):
        TrainSampler([np.zeros((20, 3)), np.zeros((49, 3))], 50)
    with pytest.raises(DataError, match="one D"):
        TrainSampler([np.zeros((20, 3)), np.zeros((49, 2))], 5)


# ---------------------------------------------------------------------- validation split


def test_tail_validation_takes_the_last_tenth_without_overlap():
    arrays = _arrays(lengths=(200, 1000, 40))
    train, val = split_validation(arrays, 0.1, min_length=30)
    # 200 -> 30 (min_length beats 20); 1000 -> 100; 40 cannot give 30 + 30, stays in train
    assert [len(a) for a in train] == [170, 900, 40] and [len(a) for a in val] == [30, 100]
    np.testing.assert_array_equal(np.concatenate([train[0], val[0]]), arrays[0])
    np.testing.assert_array_equal(np.concatenate([train[1], val[1]]), arrays[1])
    assert split_validation(arrays, 0.0) == (arrays, [])


def test_subject_validation_holds_out_the_smallest_whole_subject():
    arrays = _arrays(lengths=(50, 60, 70, 80, 90))
    labels = ["S1", "S2", "S2", "S3", "S1"]  # frames: S1 140, S2 130, S3 80
    train, val = split_validation(arrays, by="subject", labels=labels, min_length=60)
    # S3 has the fewest frames; S2 holds a 60-frame window too but has more
    assert [len(a) for a in val] == [80] and [len(a) for a in train] == [50, 60, 70, 90]
    with pytest.raises(DataError, match="two training subjects"):
        split_validation(arrays, by="subject", labels=["S1"] * 5)
    with pytest.raises(UserError, match="one label per sequence"):
        split_validation(arrays, by="subject", labels=["S1"])


def test_action_validation_holds_out_the_shortest_file_of_each_action():
    arrays = _arrays(lengths=(50, 60, 70, 80, 90, 100))
    labels = ["walk", "walk", "walk", "run", "run", "jump"]
    train, val = split_validation(arrays, by="action", labels=labels, min_length=55)
    # walk: the 50-frame file cannot hold a window, so 60 goes; run: 80; jump has one file only
    assert [len(a) for a in val] == [60, 80] and [len(a) for a in train] == [50, 70, 90, 100]
    with pytest.raises(DataError, match="two sequences"):
        split_validation(arrays[:1], by="action", labels=labels[:1])
    with pytest.raises(UserError, match="fraction"):
        split_validation(arrays, 1.0)
    with pytest.raises(UserError, match="subject, action, tail"):
        split_validation(arrays, 0.1, by="random")


def test_validation_starts_draw_alike_from_each_sequence_within_bounds():
    chosen = validation_starts([300, 61, 20, 100], window=60, count=256, seed=4)
    per = {i: [s for j, s in chosen if j == i] for i in range(4)}
    assert [len(per[i]) for i in range(4)] == [86, 86, 0, 86]
    assert len(set(per[0])) == 86 and set(per[1]) <= {0, 1}  # repeats only where it must
    assert all(0 <= s <= n - 60 for i, n in enumerate([300, 61, 20, 100]) for s in per[i])
    assert validation_starts([300, 61, 20, 100], 60, 256, seed=4) == chosen
    with pytest.raises(DataError, match="holds a 60-frame window"):
        validation_starts([20], 60, 8, seed=0)


def test_sequence_sampling_weighs_every_sequence_alike():
    arrays = [np.full((1000, 1), 0.0), np.full((70, 1), 1.0)]
    by_window = TrainSampler(arrays, 60, seed=0).sample_index(4000)[:, 0].mean()
    by_sequence = TrainSampler(arrays, 60, seed=0, by="sequence").sample_index(4000)[:, 0]
    assert by_window < 0.03 and abs(by_sequence.mean() - 0.5) < 0.03
    assert by_sequence.max() == 1
    with pytest.raises(UserError, match="window, sequence"):
        TrainSampler(arrays, 60, by="action")


# ---------------------------------------------------------------------- normaliser


def test_normalizer_statistics_and_dropped_dimensions():
    arrays = _arrays()
    n = Normalizer.fit(arrays)
    data = np.concatenate(arrays)
    np.testing.assert_allclose(n.mean, data.mean(0))
    np.testing.assert_allclose(n.std, data.std(0))
    assert n.dim == 6 and n.used_dim == 5 and not n.used[2]
    z = n.normalize(data)
    assert z.shape == (len(data), 5)
    np.testing.assert_allclose(z.mean(0), 0, atol=1e-12)
    np.testing.assert_allclose(z.std(0), 1, atol=1e-12)


def test_normalizer_round_trip_numpy_and_torch():
    arrays = _arrays()
    n = Normalizer.fit(arrays)
    x = np.random.default_rng(2).normal(size=(4, 7, 6))
    x[..., 2] = 3.5
    back = n.denormalize(n.normalize(x))
    np.testing.assert_allclose(back, x, atol=1e-12)
    x[..., 2] = -1.0  # a dropped dimension comes back as its training mean
    assert np.all(n.denormalize(n.normalize(x))[..., 2] == 3.5)
    for dtype in (torch.float64, torch.float32):
        t = torch.as_tensor(x, dtype=dtype)
        zt = n.normalize(t)
        assert isinstance(zt, torch.Tensor) and zt.dtype == dtype and zt.shape == (4, 7, 5)
        np.testing.assert_allclose(zt.numpy(), n.normalize(x), rtol=1e-5, atol=1e-5)
        bt = n.denormalize(zt)
        assert bt.dtype == dtype and bt.shape == (4, 7, 6)
        np.testing.assert_allclose(bt.numpy(), n.denormalize(n.normalize(x)), rtol=1e-5,
                                   atol=1e-4)  # fmt: skip
    y = torch.zeros(2, 5, requires_grad=True)
    n.denormalize(y).sum().backward()  # differentiable through the torch path
    np.testing.assert_allclose(y.grad.numpy()[0], n.std[n.used])


def test_normalizer_state_dict_is_plain_json():
    n = Normalizer.fit(_arrays())
    state = json.loads(json.dumps(n.state_dict()))
    assert isinstance(state["mean"], list) and isinstance(state["used"][0], bool)
    m = Normalizer.from_state_dict(state)
    np.testing.assert_array_equal(m.mean, n.mean)
    np.testing.assert_array_equal(m.used, n.used)
    x = _arrays(seed=4)[0]
    np.testing.assert_array_equal(m.normalize(x), n.normalize(x))
    with pytest.raises(UserError, match="invalid normaliser state"):
        Normalizer.from_state_dict({"mean": [0.0]})
    bad = dict(state, used=[True] * 6)
    with pytest.raises(UserError, match="'used' does not match"):
        Normalizer.from_state_dict(bad)


def test_normalizer_rejects_wrong_widths_and_constant_data():
    n = Normalizer.fit(_arrays())
    with pytest.raises(UserError, match="expected 6"):
        n.normalize(np.zeros((3, 5)))
    with pytest.raises(UserError, match="expected 5"):
        n.denormalize(np.zeros((3, 6)))
    with pytest.raises(DataError, match="constant"):
        Normalizer.fit([np.ones((10, 3))])


def test_normalizer_on_real_free_parameters_drops_the_constant_exp_map_joints():
    from forecast import datasets

    motions = datasets.SyntheticHuman(train_sequences=2, train_frames=300).sequences(None, "train")
    n = Normalizer.fit([m.free for m in motions])
    assert n.dim == motions[0].skeleton.num_free
    assert 0 < n.used_dim <= n.dim
    x = motions[0].free[:50]
    np.testing.assert_allclose(n.denormalize(n.normalize(x))[:, n.used], x[:, n.used], atol=1e-9)
