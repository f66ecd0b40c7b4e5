"""Dataset registry, benchmark loaders and their test protocols.

Human3.6M cannot be redistributed, so its loader is tested on files generated here in the same
layout; CMU, fish and mouse run on the real files under ``data_dir`` (see conftest.py)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from forecast import datasets, metrics
from forecast import skeleton as skeletons
from forecast.datasets import cmu as cmu_mod
from forecast.datasets import h36m as h36m_mod
from forecast.datasets.base import MissingDataWarning, Window
from forecast.errors import DataError, UserError

# ---------------------------------------------------------------------- registry


def test_registry_lists_every_loader():
    names = datasets.available()
    for name in ("h36m", "cmu", "fish", "mouse", "bvh", "asfamc", "npz"):
        assert name in names
    for name in ("synthetic-human", "synthetic-fish", "synthetic-mouse"):
        assert name in names
    assert datasets.get("h36m") is datasets.get("h36m")


def test_unknown_dataset_lists_known_ones():
    with pytest.raises(UserError, match="unknown dataset 'nope'.*h36m.*synthetic-mouse"):
        datasets.get("nope")


def test_dataset_objects_know_skeleton_fps_split_protocol():
    h = datasets.get("h36m")
    assert h.skeleton.name == "h36m" and h.fps == 25.0 and h.default_protocol == "srnn8"
    assert "S5" in h.splits["test"] and "S11" in h.splits["train"]
    c = datasets.get("cmu")
    assert c.skeleton.name == "cmu" and c.fps == 60.0 and c.skeleton.fps == 60.0
    assert c.default_protocol == "ltd8"
    assert datasets.get("fish").fps == 50.0 and datasets.get("mouse").fps == 25.0
    assert datasets.get("fish").protocols["paper"].predicted == 100
    assert datasets.get("mouse").protocols["paper"].predicted == 75


# ---------------------------------------------------------------------- h36m (generated files)


def _write_h36m(path, frames, rng):
    """A Martinez-layout file: 99 comma-separated numbers per line (50 fps); returns what an
    independent reader (``np.loadtxt``) makes of it."""
    data = rng.normal(scale=0.3, size=(frames, 99))
    data[:, :3] = rng.normal(scale=500.0, size=(frames, 3))
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(path, data, fmt="%.5f", delimiter=",")
    return np.loadtxt(path, delimiter=",")


@pytest.fixture(scope="module")
def h36m_root(tmp_path_factory):
    """S5 (all 15 actions x 2) and S1 (two actions) with random lengths, as raw 50 fps files."""
    root = tmp_path_factory.mktemp("h36m")
    rng = np.random.default_rng(0)
    raw = {}
    for action in h36m_mod.ACTIONS:
        for sub in (1, 2):
            frames = int(rng.integers(340, 420))
            raw[(5, action, sub)] = _write_h36m(root / "S5" / f"{action}_{sub}.txt", frames, rng)
    for action in ("walking", "eating"):
        for sub in (1, 2):
            raw[(1, action, sub)] = _write_h36m(root / "S1" / f"{action}_{sub}.txt", 400, rng)
    return root, raw


@pytest.fixture(scope="module")
def h36m_srnn8(h36m_root):
    return datasets.get("h36m").test_windows(h36m_root[0])


def _ref_find_indices_srnn(t1, t2):
    """Martinez et al.'s find_indices_srnn, written out plainly."""
    rng = np.random.RandomState(1234567890)
    prefix, suffix = 50, 100
    idx = []
    idx.append(rng.randint(16, t1 - prefix - suffix))
    idx.append(rng.randint(16, t2 - prefix - suffix))
    idx.append(rng.randint(16, t1 - prefix - suffix))
    idx.append(rng.randint(16, t2 - prefix - suffix))
    idx.append(rng.randint(16, t1 - prefix - suffix))
    idx.append(rng.randint(16, t2 - prefix - suffix))
    idx.append(rng.randint(16, t1 - prefix - suffix))
    idx.append(rng.randint(16, t2 - prefix - suffix))
    return idx


def test_h36m_sequences_downsample_to_25fps(h36m_root):
    root, raw = h36m_root
    ds = datasets.get("h36m")
    test = ds.sequences(root, "test")
    assert len(test) == 30
    m = next(m for m in test if m.name == "walking/1")
    assert m.fps == 25.0 and m.skeleton.name == "h36m" and m.meta["action"] == "walking"
    np.testing.assert_array_equal(m.expmap[:, 6:], raw[(5, "walking", 1)][::2, 6:])
    np.testing.assert_allclose(
        m.expmap[:, :6], h36m_mod.integrate_root(raw[(5, "walking", 1)])[::2, :6], atol=1e-9
    )
    assert m.num_frames == (len(raw[(5, "walking", 1)]) + 1) // 2


def _known_root_trajectory(frames: int) -> tuple[np.ndarray, np.ndarray]:
    """World root positions (mm) and row-convention rotations of a subject walking about 40 m
    around a circle (turning to face its way) while swaying, at 50 fps."""
    t = np.arange(frames) / 50.0
    heading = 0.3 * t + 0.2 * np.sin(1.3 * t)
    sway = np.stack([0.1 * np.sin(5.0 * t), heading, 0.05 * np.cos(3.0 * t)], axis=1)
    R = Rotation.from_euler("xyz", sway).as_matrix().transpose(0, 2, 1)
    T = np.stack([4000 * np.sin(0.3 * t), 900 + 30 * np.sin(10 * t), 4000 * np.cos(0.3 * t)], 1)
    return T, R


def test_h36m_loader_integrates_the_root_deltas(tmp_path):
    """A file whose first six columns are the per-frame deltas of a known world trajectory
    (d_t = R_{t-1} (T_t - T_{t-1}), r_t = log(R_t R_{t-1}^T), from T = 0, R = I) loads as that
    trajectory, every second frame."""
    T, R = _known_root_trajectory(1000)
    before_T = np.concatenate([np.zeros((1, 3)), T[:-1]])
    before_R = np.concatenate([np.eye(3)[None], R[:-1]])
    rng = np.random.default_rng(3)
    data = rng.normal(scale=0.3, size=(len(T), 99))
    data[:, :3] = np.einsum("tij,tj->ti", before_R, T - before_T)
    data[:, 3:6] = Rotation.from_matrix(R @ before_R.transpose(0, 2, 1)).as_rotvec()
    path = tmp_path / "S1" / "walking_1.txt"
    path.parent.mkdir()
    np.savetxt(path, data, fmt="%.10f", delimiter=",")
    m = h36m_mod.load_file(path)
    np.testing.assert_allclose(m.expmap[:, :3], T[::2], atol=1e-3)  # mm, from 10-digit text
    got = Rotation.from_rotvec(m.expmap[:, 3:6]).as_matrix()
    np.testing.assert_allclose(got, R[::2], atol=1e-6)
    # Forward kinematics puts the hips on that path (the root's offset aside), 40 m of it.
    hips = m.joint_positions[:, 0] - m.skeleton.offsets[0]
    np.testing.assert_allclose(hips, T[::2], atol=1e-3)
    assert np.linalg.norm(np.diff(hips, axis=0), axis=1).sum() > 20_000


def test_h36m_train_split_skips_absent_files_quietly(h36m_root):
    root, _ = h36m_root
    ds = datasets.get("h36m")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        loaded = ds.load_split(root, "train")
    assert sorted(m.name for m in loaded.motions) == [
        "eating/1", "eating/2", "walking/1", "walking/2"
    ]  # fmt: skip
    assert all(m.meta["subject"] == "S1" for m in loaded.motions)
    assert len(loaded.missing) == 6 * 15 * 2 - 4


def test_h36m_srnn8_matches_martinez(h36m_root, h36m_srnn8):
    _, raw = h36m_root
    ws = h36m_srnn8
    assert ws.protocol == "srnn8" and ws.observed == 50 and ws.predicted == 100
    assert len(ws) == 15 * 8 and ws.missing == []
    assert ws.report_frames == (1, 3, 7, 9, 13, 15, 17, 24)
    by_action = ws.by_action()
    for action in h36m_mod.ACTIONS:
        seq1 = raw[(5, action, 1)][::2]
        seq2 = raw[(5, action, 2)][::2]
        idx = _ref_find_indices_srnn(len(seq1), len(seq2))
        windows = by_action[action]
        assert [w.start for w in windows] == [i + 50 for i in idx]
        for i, w in enumerate(windows):
            seq = seq1 if i % 2 == 0 else seq2
            assert w.motion.meta["subaction"] == str(i % 2 + 1)
            # get_batch_srnn: data_sel = seq[idx : idx + 150]; 50 observed, 100 to predict.
            data_sel = seq[idx[i] : idx[i] + 150]
            # The joints as in the file; the root integrated (the protocol zeroes it).
            np.testing.assert_array_equal(w.observed_frames("raw")[:, 6:], data_sel[:50, 6:])
            np.testing.assert_array_equal(w.future_frames("raw")[:, 6:], data_sel[50:, 6:])
            # Martinez's Euler error zeroes the root's six channels: the file's deltas and
            # the integrated root give the same numbers.
            np.testing.assert_allclose(
                metrics.euler_angle_error(w.future_frames("raw")[None], data_sel[None, 50:]),
                0.0, atol=1e-12,
            )  # fmt: skip


def test_h36m_w256_extends_srnn8_and_all_covers_every_start(h36m_root, h36m_srnn8):
    root, raw = h36m_root
    ds = datasets.get("h36m")
    w256 = ds.test_windows(root, "w256")
    assert len(w256) == 15 * 256
    srnn = h36m_srnn8
    walk256 = w256.by_action()["walking"]
    assert [w.start for w in walk256[:8]] == [w.start for w in srnn.by_action()["walking"]]
    assert {w.motion.meta["subaction"] for w in walk256} == {"1", "2"}
    allw = ds.test_windows(root, "all", observed=10, predicted=25, stride=5)
    n1 = len(raw[(5, "walking", 1)][::2])
    starts = [w.start for w in allw.by_action()["walking"] if w.motion.name == "walking/1"]
    assert starts == list(range(10, n1 - 25 + 1, 5))


def test_h36m_missing_file_warns_and_is_listed(h36m_root, tmp_path):
    root, raw = h36m_root
    for action in ("walking", "eating"):
        for sub in (1, 2):
            if (action, sub) != ("walking", 2):
                src = root / "S5" / f"{action}_{sub}.txt"
                (tmp_path / "S5").mkdir(exist_ok=True)
                (tmp_path / "S5" / src.name).write_text(src.read_text())
    ds = h36m_mod.H36M(actions=("walking", "eating"))
    with pytest.warns(MissingDataWarning, match="walking_2.txt"):
        ws = ds.test_windows(tmp_path)
    assert len(ws) == 8 and {w.action for w in ws} == {"eating"}
    assert any("walking_2.txt" in line for line in ws.missing)
    assert any(line.startswith("walking: no srnn8 windows") for line in ws.missing)
    with pytest.warns(MissingDataWarning, match="walking_2.txt"):
        assert len(ds.sequences(tmp_path, "test")) == 3


def test_h36m_longer_observation_keeps_targets_and_reports_misfits(h36m_root, h36m_srnn8):
    root, _ = h36m_root
    ds = datasets.get("h36m")
    base = h36m_srnn8
    short = ds.test_windows(root, observed=10, predicted=25)
    assert [w.start for w in short] == [w.start for w in base]
    with pytest.warns(MissingDataWarning):
        long = ds.test_windows(root, observed=80)
    # draws start at 16, so k - 80 < 0 whenever the draw is below 46
    expected = sum(1 for w in base if w.start - 80 >= 0)
    assert len(long) == expected and len(long.missing) == len(base) - expected


def test_h36m_sequence_too_short_for_srnn8(tmp_path):
    rng = np.random.default_rng(1)
    _write_h36m(tmp_path / "S5" / "walking_1.txt", 300, rng)  # 150 frames at 25 fps
    _write_h36m(tmp_path / "S5" / "walking_2.txt", 400, rng)
    ds = h36m_mod.H36M(actions=("walking",))
    with pytest.raises(DataError, match="subaction 1 has 150 frames"):
        ds.test_windows(tmp_path)


def test_h36m_window_helpers(h36m_srnn8):
    w = h36m_srnn8.windows[0]
    assert isinstance(w, Window)
    sk = skeletons.get("h36m")
    assert w.observed_frames().shape == (50, sk.num_free)
    assert w.future_frames("positions").shape == (100, sk.num_joints, 3)
    assert w.frames("expmap").shape == (150, 99)
    assert w.label.startswith(w.motion.name)


# ---------------------------------------------------------------------- cmu (real files)


@pytest.fixture(scope="module")
def cmu_splits(data_dir):
    ds = datasets.get("cmu")
    return ds.load_split(data_dir, "train"), ds.load_split(data_dir, "test")


def test_cmu_train_and_test_counts(cmu_splits, data_dir):
    train, test = cmu_splits
    assert len(train.motions) == 32 and len(test.motions) == 6
    assert len(train.missing) == 8 and len(test.missing) == 2
    assert any("washwindow_1.txt" in s for s in train.missing)
    assert any("basketball_signal_1.txt" in s for s in test.missing)
    names = {m.name for m in test.motions}
    assert names == {f"{a}/1" for a in ("basketball", "jumping", "running", "soccer", "walking",
                                        "washwindow")}  # fmt: skip
    raw_lines = {"walking": 359, "running": 163, "washwindow": 2754, "jumping": 2086}
    for m in test.motions:
        a = m.meta["action"]
        if a in raw_lines:
            assert m.num_frames == (raw_lines[a] + 1) // 2
        assert m.fps == 60.0 and m.skeleton.name == "cmu"
    assert sum(m.num_frames for m in train.motions) == sum(
        (len((data_dir / "cmu_mocap_expmap" / "train" / m.meta["action"] /
              f"{m.name.replace('/', '_')}.txt").read_text().splitlines()) + 1) // 2
        for m in train.motions
    )  # fmt: skip


def test_cmu_root_position_scaled_to_skeleton_units(data_dir):
    path = data_dir / "cmu_mocap_expmap" / "test" / "walking" / "walking_1.txt"
    raw = np.loadtxt(path, delimiter=",")
    m = cmu_mod.load_file(path)
    np.testing.assert_allclose(m.expmap[:, :3], raw[::2, :3] * 70.0)
    np.testing.assert_allclose(m.expmap[:, 3:], raw[::2, 3:])
    # hip height ~17 ASF units -> ~1200 skeleton mm, the scale of the legs (~ 70 * 15)
    assert 900 < m.expmap[:, 1].mean() < 1500


def test_cmu_ltd8_matches_the_literature_loader(data_dir, cmu_splits):
    _, test = cmu_splits
    with pytest.warns(MissingDataWarning, match="directing_traffic_1.txt"):
        ws = datasets.get("cmu").test_windows(data_dir)
    assert len(ws) == 6 * 8 and ws.predicted == 25
    assert ws.report_frames == (1, 3, 7, 9, 13, 24)
    by_action = ws.by_action()
    for m in test.motions:
        rng = np.random.RandomState(1234567890)
        idx = [rng.randint(0, m.num_frames - 75) for _ in range(8)]
        windows = by_action[m.meta["action"]]
        assert [w.start for w in windows] == [i + 50 for i in idx]
        for w, i in zip(windows, idx, strict=True):
            np.testing.assert_array_equal(w.frames("raw"), m.expmap[i : i + 75])


def test_cmu_short_test_file_is_an_error(tmp_path):
    folder = tmp_path / "test" / "walking"
    folder.mkdir(parents=True)
    rows = np.zeros((140, 117))  # 70 frames at 60 fps, fewer than the 75 a window spans
    (folder / "walking_1.txt").write_text("\n".join(",".join("0" for _ in r) for r in rows))
    ds = cmu_mod.CMU(actions=("walking",))
    with pytest.raises(DataError, match="70 frames"):
        ds.test_windows(tmp_path)


# ---------------------------------------------------------------------- fish and mouse (real)


FISH_FRAMES = {"S1": 1652, "S2": 351, "S6": 2000}
MOUSE_FRAMES = {"S1": 1967, "S2": 1147, "S3": 2071, "S4": 2580}


@pytest.mark.parametrize(
    ("name", "frames", "train", "test", "joints"),
    [("fish", FISH_FRAMES, ["S1", "S2"], ["S6"], 21),
     ("mouse", MOUSE_FRAMES, ["S1", "S3", "S4"], ["S2"], 5)],
)  # fmt: skip
def test_animal_subjects_and_median_bones(data_dir, name, frames, train, test, joints):
    ds = datasets.get(name)
    tr, te = ds.sequences(data_dir, "train"), ds.sequences(data_dir / "animals", "test")
    assert [m.name for m in tr] == train and [m.name for m in te] == test
    for m in tr + te:
        assert m.num_frames == frames[m.name] and m.positions.shape[1:] == (joints, 3)
        assert m.meta["action"] == name and m.kind == "positions"
    sk = tr[0].skeleton
    assert sk.name == name and sk.num_joints == joints and te[0].skeleton is sk
    folder = data_dir / "animals" / name.capitalize()
    raw = np.concatenate([np.loadtxt(folder / f"{s}.txt").reshape(-1, joints, 3) for s in train])
    medians = np.median(np.linalg.norm(raw[:, 1:] - raw[:, :-1], axis=-1), axis=0)
    np.testing.assert_allclose(sk.lengths[1:], medians, rtol=1e-12)
    np.testing.assert_allclose(sk.lengths, skeletons.get(name).lengths, atol=3e-3)  # built-in
    assert sk.num_free == skeletons.get(name).num_free


def test_fish_paper_windows(data_dir):
    ws = datasets.get("fish").test_windows(data_dir)
    assert [w.start for w in ws] == [s - 1 + 50 for s in range(1, 1402, 200)]
    raw = np.loadtxt(data_dir / "animals" / "Fish" / "S6.txt").reshape(-1, 21, 3)
    for w, s in zip(ws, range(1, 1402, 200), strict=True):
        np.testing.assert_array_equal(w.observed_frames("raw"), raw[s - 1 : s - 1 + 50])
        assert w.future_frames("raw").shape == (100, 21, 3)
    assert ws.missing == [] and ws.fps == 50.0


def test_mouse_paper_windows_and_misfits(data_dir):
    ds = datasets.get("mouse")
    ws = ds.test_windows(data_dir)
    starts = (1, 243, 374, 499, 624, 749, 878, 1003)
    assert [w.start - 50 + 1 for w in ws] == list(starts) and ws.predicted == 75
    with pytest.warns(MissingDataWarning, match="window at frame 1003"):
        long = ds.test_windows(data_dir, predicted=120)  # 1052 + 120 > 1147 frames
    assert len(long) == 7 and len(long.missing) == 1 and "1003" in long.missing[0]


def test_fish_smoothing_is_a_centred_three_frame_mean(data_dir):
    raw = datasets.get("fish").sequences(data_dir, "test")[0].positions
    smooth = datasets.get("fish", smooth=True).sequences(data_dir, "test")[0].positions
    np.testing.assert_allclose(smooth[1:-1], (raw[:-2] + raw[1:-1] + raw[2:]) / 3)
    np.testing.assert_allclose(smooth[0], (raw[0] + raw[1]) / 2)


def test_animal_missing_test_subject_is_reported(tmp_path, data_dir):
    folder = tmp_path / "Mouse"
    folder.mkdir()
    for s in ("S1", "S3", "S4"):
        (folder / f"{s}.txt").write_text((data_dir / "animals" / "Mouse" / f"{s}.txt").read_text())
    with pytest.warns(MissingDataWarning, match="S2.txt"):
        ws = datasets.get("mouse").test_windows(tmp_path)
    assert len(ws) == 0 and len(ws.missing) == 1 + 8


# ---------------------------------------------------------------------- synthetic


@pytest.mark.parametrize(
    ("name", "skeleton", "kind", "predicted"),
    [("synthetic-human", "h36m", "expmap", 100), ("synthetic-fish", "fish", "positions", 100),
     ("synthetic-mouse", "mouse", "positions", 75)],
)  # fmt: skip
def test_synthetic_needs_no_data_and_is_deterministic(name, skeleton, kind, predicted):
    ds = datasets.get(name)
    assert not ds.needs_data
    small = type(ds)(train_sequences=2, train_frames=400)
    train = small.sequences(None, "train")
    assert len(train) == 2 and all(m.kind == kind and m.skeleton.name == skeleton for m in train)
    again = type(ds)(train_sequences=2, train_frames=400).sequences(None, "train")
    a, b = (train[0].expmap, again[0].expmap) if kind == "expmap" else (
        train[0].positions, again[0].positions)  # fmt: skip
    np.testing.assert_array_equal(a, b)
    other = train[1].expmap if kind == "expmap" else train[1].positions
    assert not np.allclose(a, other)
    ws = small.test_windows(None)
    assert len(ws) == 16 and ws.missing == [] and ws.predicted == predicted
    test_seeds = {m.meta["seed"] for m in small.sequences(None, "test")}
    assert test_seeds.isdisjoint({m.meta["seed"] for m in train})
    free = train[0].free
    assert free.shape == (400, skeletons.get(skeleton).num_free) and np.all(np.isfinite(free))


def test_synthetic_human_walks_forward_on_its_feet():
    m = datasets.SyntheticHuman(train_sequences=1, train_frames=500).sequences(None, "train")[0]
    sk = m.skeleton
    p = m.joint_positions
    head, foot = p[:, sk.joint_index("Head"), 1], p[:, sk.joint_index("LeftFoot"), 1]
    hand, shoulder = p[:, sk.joint_index("LeftHand"), 1], p[:, sk.joint_index("LeftArm"), 1]
    assert np.all(head > p[:, 0, 1]) and np.all(foot < p[:, 0, 1] - 450)
    assert np.all(hand < shoulder - 300)  # arms hang
    # travel follows the direction the feet point
    vel = np.diff(p[:, 0, [0, 2]], axis=0)
    toe = (p[:, sk.joint_index("LeftToeBase")] - p[:, sk.joint_index("LeftFoot")])[:-1, [0, 2]]
    cos = (vel * toe).sum(1) / np.linalg.norm(vel, axis=1) / np.linalg.norm(toe, axis=1)
    assert cos.mean() > 0.9
    speed = np.linalg.norm(vel, axis=1) * m.fps / 1000.0
    assert 0.4 < speed.min() and speed.max() < 2.0


def test_synthetic_animals_keep_bone_lengths_and_rear():
    fish = datasets.SyntheticFish(train_sequences=1, train_frames=600).sequences(None, "train")[0]
    bones = np.linalg.norm(np.diff(fish.positions, axis=1), axis=-1)
    np.testing.assert_allclose(bones, np.broadcast_to(fish.skeleton.lengths[1:], bones.shape))
    np.testing.assert_allclose(fish.joint_positions, fish.positions, atol=1e-6)
    mouse = datasets.SyntheticMouse(train_sequences=1, train_frames=3000).sequences(None, "train")
    p = mouse[0].positions
    assert np.ptp(p[:, 0, 2]) > 10  # the head rises when rearing
    np.testing.assert_allclose(p[:, -1, 2], 4.0)  # the hind end stays on the ground
