"""Tests of forecast.metrics against independent, plainly written computations."""

from __future__ import annotations

import cmath
import math

import numpy as np
import pytest
from scipy.signal import periodogram
from scipy.spatial.transform import Rotation

from forecast import metrics as M

RNG_SEED = 20190616


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(RNG_SEED)


# --------------------------------------------------------------------------- scalar references
# Written per element with the math module, following Martinez et al.'s data_utils line by line.


def ref_expmap2rotmat(r, eps=M.MARTINEZ_EPS):
    theta = math.sqrt(r[0] ** 2 + r[1] ** 2 + r[2] ** 2)
    k = [v / (theta + eps) for v in r] if theta + eps > 0 else [0.0, 0.0, 0.0]
    K = [[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]]
    KK = [[sum(K[i][m] * K[m][j] for m in range(3)) for j in range(3)] for i in range(3)]
    s, c = math.sin(theta), 1.0 - math.cos(theta)
    return [
        [(1.0 if i == j else 0.0) + s * K[i][j] + c * KK[i][j] for j in range(3)] for i in range(3)
    ]


def ref_rotmat2euler(R):
    if R[0][2] == 1 or R[0][2] == -1:
        e3 = 0.0
        dlta = math.atan2(R[0][1], R[0][2])
        if R[0][2] == -1:
            e2 = math.pi / 2
            e1 = e3 + dlta
        else:
            e2 = -math.pi / 2
            e1 = -e3 + dlta
    else:
        e2 = -math.asin(R[0][2])
        c = math.cos(e2)
        e1 = math.atan2(R[1][2] / c, R[2][2] / c)
        e3 = math.atan2(R[0][1] / c, R[0][0] / c)
    return [e1, e2, e3]


def ref_pstd(values):
    mean = sum(values) / len(values)
    return math.sqrt(sum((v - mean) ** 2 for v in values) / len(values))


def ref_euler_error(pred, gt, eps=M.MARTINEZ_EPS):
    """Martinez translate.py srnn evaluation, one window and one frame at a time."""
    n_windows, n_frames, d = gt.shape
    errors = []
    for w in range(n_windows):
        eul = {}
        for name, arr in (("pred", pred), ("gt", gt)):
            rows = []
            for t in range(n_frames):
                row = [float(v) for v in arr[w, t]]
                for k in range(3, d, 3):
                    row[k : k + 3] = ref_rotmat2euler(ref_expmap2rotmat(row[k : k + 3], eps))
                row[0:6] = [0.0] * 6
                rows.append(row)
            eul[name] = rows
        use = [c for c in range(d) if ref_pstd([eul["gt"][t][c] for t in range(n_frames)]) > 1e-4]
        errors.append(
            [
                math.sqrt(sum((eul["gt"][t][c] - eul["pred"][t][c]) ** 2 for c in use))
                for t in range(n_frames)
            ]
        )
    return [sum(errors[w][t] for w in range(n_windows)) / n_windows for t in range(n_frames)]


def rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]], dtype=float)


def ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=float)


def rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=float)


# --------------------------------------------------------------------------- rotations


def test_expmap_to_rotmat_matches_scipy(rng):
    r = rng.normal(size=(200, 3)) * rng.uniform(0, 3.5, size=(200, 1))
    r[0] = 0.0
    r[1] = [1e-12, -2e-12, 0.0]
    r[2] = [math.pi, 0.0, 0.0]
    r[3] = [0.0, -4.0, 3.0]  # angle 5 > pi
    got = M.expmap_to_rotmat(r)
    want = Rotation.from_rotvec(r).as_matrix()
    np.testing.assert_allclose(got, want, atol=1e-13, rtol=0)
    np.testing.assert_array_equal(M.expmap_to_rotmat(np.zeros(3)), np.eye(3))


def test_expmap_to_rotmat_batched_shape_and_reference_eps(rng):
    r = rng.normal(size=(2, 5, 4, 3))
    got = M.expmap_to_rotmat(r)
    assert got.shape == (2, 5, 4, 3, 3)
    np.testing.assert_allclose(
        got[1, 3, 2], Rotation.from_rotvec(r[1, 3, 2]).as_matrix(), atol=1e-13
    )
    ref = M.expmap_to_rotmat(r, eps=M.MARTINEZ_EPS)
    for idx in np.ndindex(r.shape[:-1]):
        np.testing.assert_allclose(ref[idx], ref_expmap2rotmat(list(r[idx])), atol=1e-15, rtol=0)
    # the reference's eps moves R by O(1e-7) at most
    assert np.max(np.abs(ref - got)) < 2e-7


def test_hand_built_composition_is_what_srnn_euler_inverts():
    # Derivation: Rx(a) Ry(b) Rz(c) has R[0,2] = sin b, R[0,1] = -cos b sin c,
    # R[0,0] = cos b cos c, R[1,2] = -sin a cos b, R[2,2] = cos a cos b; with
    # (a, b, c) = (-E1, -E2, -E3) the SRNN formulas return (E1, E2, E3). Check the hand
    # matrices against scipy's conventions too.
    e1, e2, e3 = 0.3, -0.7, 2.1
    R = rx(-e1) @ ry(-e2) @ rz(-e3)
    np.testing.assert_allclose(
        R, Rotation.from_euler("XYZ", [-e1, -e2, -e3]).as_matrix(), atol=1e-15
    )
    np.testing.assert_allclose(
        R.T, Rotation.from_euler("ZYX", [e3, e2, e1]).as_matrix(), atol=1e-15
    )
    np.testing.assert_allclose(M.rotmat_to_euler_srnn(R), [e1, e2, e3], atol=1e-14)


def test_rotmat_to_euler_round_trip_away_from_gimbal(rng):
    n = 300
    e1 = rng.uniform(-math.pi + 1e-3, math.pi - 1e-3, n)
    e2 = rng.uniform(-math.pi / 2 + 0.05, math.pi / 2 - 0.05, n)
    e3 = rng.uniform(-math.pi + 1e-3, math.pi - 1e-3, n)
    Rs = np.stack([rx(-a) @ ry(-b) @ rz(-c) for a, b, c in zip(e1, e2, e3, strict=True)])
    got = M.rotmat_to_euler_srnn(Rs.reshape(3, 100, 3, 3))
    assert got.shape == (3, 100, 3)
    np.testing.assert_allclose(got.reshape(n, 3), np.stack([e1, e2, e3], 1), atol=1e-12)
    for i in range(0, n, 37):
        np.testing.assert_allclose(got.reshape(n, 3)[i], ref_rotmat2euler(Rs[i].tolist()))


def test_rotmat_to_euler_gimbal_special_cases():
    # R[0,2] == -1 exactly: E2 = +pi/2, E3 = 0, E1 = atan2(R[0,1], -1); R[0,1] is 0 there, so
    # E1 = pi (the reference's degenerate choice, copied). Rows 1 and 2 carry a rotation by
    # g = 0.4 that the reference cannot see.
    g = 0.4
    lock_neg = np.array(
        [[0.0, 0.0, -1.0], [math.sin(g), math.cos(g), 0.0], [math.cos(g), -math.sin(g), 0.0]]
    )
    np.testing.assert_allclose(lock_neg @ lock_neg.T, np.eye(3), atol=1e-15)
    assert np.isclose(np.linalg.det(lock_neg), 1.0)
    lock_pos = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    assert np.isclose(np.linalg.det(lock_pos), 1.0)
    batch = np.stack([lock_neg, lock_pos, rx(0.1) @ ry(0.2)])
    got = M.rotmat_to_euler_srnn(batch)
    np.testing.assert_allclose(got[0], [math.pi, math.pi / 2, 0.0], atol=0)
    np.testing.assert_allclose(got[1], [0.0, -math.pi / 2, 0.0], atol=0)
    np.testing.assert_allclose(got[0], ref_rotmat2euler(lock_neg.tolist()))
    np.testing.assert_allclose(got[1], ref_rotmat2euler(lock_pos.tolist()))
    np.testing.assert_allclose(got[2], ref_rotmat2euler(batch[2].tolist()), atol=1e-15)
    assert np.all(np.isfinite(got))


def test_rotmat_to_euler_rounding_past_one_takes_gimbal_branch():
    R = np.array([[0.0, 0.0, 1.0 + 2e-16], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    assert R[0, 2] > 1.0
    np.testing.assert_allclose(M.rotmat_to_euler_srnn(R), [0.0, -math.pi / 2, 0.0])


# --------------------------------------------------------------------------- Euler angle error


def _random_frames(rng, n_windows, n_frames, n_joints):
    frames = np.zeros((n_windows, n_frames, 3 + 3 * n_joints))
    frames[..., :3] = rng.normal(size=(n_windows, n_frames, 3)) * 100.0
    base = rng.normal(size=(n_windows, 1, 3 * n_joints)) * 0.8
    frames[..., 3:] = (
        base + np.cumsum(rng.normal(size=(n_windows, n_frames, 3 * n_joints)), 1) * 0.05
    )
    return frames


def test_euler_angle_error_zero_for_identical(rng):
    gt = _random_frames(rng, 4, 10, 6)
    np.testing.assert_array_equal(M.euler_angle_error(gt, gt.copy()), np.zeros(10))


def test_euler_angle_error_matches_loop_reference(rng):
    gt = _random_frames(rng, 3, 7, 5)
    pred = gt + rng.normal(size=gt.shape) * 0.1
    # constant joints in gt (like H3.6M's unused joints), one of them also constant in pred
    gt[:, :, 9:12] = [0.2, -0.1, 0.3]
    pred[:, :, 9:12] = [0.2, -0.1, 0.3]
    gt[:, :, 15:18] = 0.0
    got = M.euler_angle_error(pred, gt)
    want = ref_euler_error(pred, gt)
    assert got.shape == (7,)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-14)
    assert np.all(got > 0)
    got0 = M.euler_angle_error(pred, gt, eps=0.0)
    np.testing.assert_allclose(got0, ref_euler_error(pred, gt, eps=0.0), rtol=1e-12)


def test_euler_angle_error_excludes_channels_constant_in_gt(rng):
    gt = _random_frames(rng, 2, 8, 4)
    pred = gt.copy()
    # joint 2 (channels 9..11) is constant over each gt window but moves in pred
    gt[0, :, 9:12] = [0.5, 0.1, -0.2]
    gt[1, :, 9:12] = [-0.3, 0.0, 0.4]
    pred[:, :, 9:12] = gt[:, :, 9:12] + rng.normal(size=(2, 8, 3)) * 0.3
    # root position and root rotation differ too: never evaluated
    pred[:, :, :6] += rng.normal(size=(2, 8, 6))
    np.testing.assert_array_equal(M.euler_angle_error(pred, gt), np.zeros(8))
    np.testing.assert_allclose(M.euler_angle_error(pred, gt), ref_euler_error(pred, gt), atol=0)
    # the same motion in a joint that varies in gt is counted
    pred2 = gt.copy()
    pred2[:, :, 12:15] += 0.05
    assert np.all(M.euler_angle_error(pred2, gt) > 0)


def test_euler_angle_error_selection_is_per_window(rng):
    gt = _random_frames(rng, 2, 6, 3)
    gt[0, :, 6:9] = [0.1, 0.2, 0.3]  # constant in window 0 only
    pred = gt.copy()
    pred[:, :, 6:9] += 0.1
    got = M.euler_angle_error(pred, gt)
    single = M.euler_angle_error(pred[1:], gt[1:])
    np.testing.assert_allclose(got, single / 2, rtol=1e-12)
    np.testing.assert_allclose(got, ref_euler_error(pred, gt), rtol=1e-12)


def test_expmap_frames_to_euler_zeroes_root():
    frames = np.array([[1.0, 2.0, 3.0, 0.1, 0.2, 0.3, 0.0, 0.0, 0.5]])
    out = M.expmap_frames_to_euler(frames)
    np.testing.assert_array_equal(out[0, :6], 0.0)
    # a rotation about z by 0.5: R = Rz(0.5), and R = Rx(-E1) Ry(-E2) Rz(-E3) gives E3 = -0.5
    np.testing.assert_allclose(out[0, 6:], [0.0, 0.0, -0.5], atol=1e-7)


def test_horizon_indices():
    assert M.horizon_indices() == {
        80: 1,
        160: 3,
        320: 7,
        400: 9,
        560: 13,
        640: 15,
        720: 17,
        1000: 24,
    }
    assert M.DEFAULT_HORIZONS_MS == (80, 160, 320, 400, 560, 640, 720, 1000)
    assert M.horizon_indices(n_frames=10) == {80: 1, 160: 3, 320: 7, 400: 9}
    assert M.horizon_indices(n_frames=25)[1000] == 24
    assert 1000 not in M.horizon_indices(n_frames=24)
    assert M.horizon_indices((80, 1000), fps=50) == {80: 3, 1000: 49}
    with pytest.raises(ValueError, match="horizons_ms"):
        M.horizon_indices((10,), fps=25)
    with pytest.raises(ValueError, match="fps"):
        M.horizon_indices(fps=0)


# --------------------------------------------------------------------------- Lie and joint errors


def ref_lie_error(pred, gt, mask=None):
    n_windows, n_frames, k = gt.shape
    chans = [c for c in range(k) if mask is None or mask[c]]
    out = [0.0] * n_frames
    for w in range(n_windows):
        use = [c for c in chans if ref_pstd([gt[w, t, c] for t in range(n_frames)]) > 1e-4]
        for t in range(n_frames):
            out[t] += math.sqrt(sum((gt[w, t, c] - pred[w, t, c]) ** 2 for c in use)) / n_windows
    return out


def test_lie_angle_error_matches_loop(rng):
    gt = rng.normal(size=(4, 9, 12))
    gt[:, :, 3] = 0.7  # constant in gt
    gt[2, :, 5] = -0.1  # constant in one window
    pred = gt + rng.normal(size=gt.shape) * 0.2
    np.testing.assert_allclose(M.lie_angle_error(pred, gt), ref_lie_error(pred, gt), rtol=1e-12)
    mask = np.ones(12, dtype=bool)
    mask[[0, 1, 7]] = False
    np.testing.assert_allclose(
        M.lie_angle_error(pred, gt, mask=mask), ref_lie_error(pred, gt, mask), rtol=1e-12
    )
    np.testing.assert_allclose(
        M.lie_angle_error(pred, gt, mask=mask.reshape(3, 4)), ref_lie_error(pred, gt, mask)
    )
    np.testing.assert_array_equal(M.lie_angle_error(gt, gt), np.zeros(9))


def test_joint_error_345_triangle():
    gt = np.zeros((1, 2, 2, 3))
    pred = np.zeros((1, 2, 2, 3))
    pred[0, 0, 0] = [3.0, 4.0, 0.0]  # frame 0, joint 0: distance 5
    pred[0, 1, 1] = [0.0, 3.0, 4.0]  # frame 1, joint 1: distance 5
    np.testing.assert_allclose(M.joint_error(pred, gt), [2.5, 2.5])
    np.testing.assert_allclose(M.joint_error(pred, gt, joints=[0]), [5.0, 0.0])
    np.testing.assert_allclose(M.joint_error(pred, gt, joints=[1]), [0.0, 5.0])
    # two windows: mean over windows as well
    pred2 = np.concatenate([pred, np.zeros_like(pred)])
    gt2 = np.concatenate([gt, gt])
    np.testing.assert_allclose(M.joint_error(pred2, gt2, joints=[0]), [2.5, 0.0])


def test_joint_error_matches_loop(rng):
    pred = rng.normal(size=(3, 5, 6, 3))
    gt = rng.normal(size=(3, 5, 6, 3))
    joints = [0, 2, 5]
    want = [
        sum(math.dist(pred[w, t, j], gt[w, t, j]) for w in range(3) for j in joints)
        / (3 * len(joints))
        for t in range(5)
    ]
    np.testing.assert_allclose(M.joint_error(pred, gt, joints), want, rtol=1e-12)


# --------------------------------------------------------------------------- spectra


def test_power_spectrum_matches_scipy_periodogram(rng):
    x = rng.normal(size=(3, 50, 4)) + 5.0
    x[..., 1] += np.sin(2 * np.pi * 3 * np.arange(50) / 50)[None]
    ps = M.power_spectrum(x)
    assert ps.shape == (3, 26, 4)
    np.testing.assert_allclose(ps.sum(axis=1), 1.0, rtol=1e-12)
    for T in (50, 51):
        y = rng.normal(size=(2, T, 3))
        _, pxx = periodogram(y, axis=1, detrend="constant", window="boxcar", return_onesided=True)
        want = pxx / pxx.sum(axis=1, keepdims=True)
        np.testing.assert_allclose(M.power_spectrum(y), want, rtol=1e-10, atol=1e-15)


def test_power_spectrum_full_and_constant_features(rng):
    T = 12
    x = rng.normal(size=(2, T, 3))
    x[0, :, 2] = 0.1  # constant: excluded in sequence 0
    ps = M.power_spectrum(x, remove_mean=False, onesided=False)
    # plain DFT loop
    for n in range(2):
        for d in range(3):
            coeffs = [
                sum(x[n, t, d] * cmath.exp(-2j * math.pi * f * t / T) for t in range(T))
                for f in range(T)
            ]
            power = [abs(c) ** 2 for c in coeffs]
            np.testing.assert_allclose(
                ps[n, :, d], [p / sum(power) for p in power], rtol=1e-10, atol=1e-15
            )
    ps_centered = M.power_spectrum(x)
    assert np.all(np.isnan(ps_centered[0, :, 2]))
    assert not np.any(np.isnan(ps_centered[1]))
    zero = np.zeros((1, T, 1))
    assert np.all(np.isnan(M.power_spectrum(zero, remove_mean=False)))


def ref_npss(pred, gt, real_part=False):
    """Gopalakrishnan et al. compute_metrics, one sequence and feature at a time, DFT loop."""
    n, T, d = gt.shape
    emd_sum = 0.0
    weight_sum = 0.0
    for s in range(n):
        for j in range(d):
            spectra = []
            for x in (gt[s, :, j], pred[s, :, j]):
                coeffs = [
                    sum(x[t] * cmath.exp(-2j * math.pi * f * t / T) for t in range(T))
                    for f in range(T)
                ]
                power = [c.real**2 if real_part else abs(c) ** 2 for c in coeffs]
                total = sum(power)
                spectra.append(([p / total for p in power] if total != 0 else [0.0] * T, total))
            (g_norm, g_total), (p_norm, _) = spectra
            cg = cp = 0.0
            emd = 0.0
            for f in range(T):
                cg += g_norm[f]
                cp += p_norm[f]
                emd += abs(cp - cg)
            emd_sum += g_total * emd
            weight_sum += g_total
    return emd_sum / weight_sum


def test_npss_identical_is_zero_and_different_positive(rng):
    x = rng.normal(size=(3, 20, 4))
    assert M.npss(x, x.copy()) == 0.0
    assert M.npss(x + rng.normal(size=x.shape), x) > 0.0


def _tone(k: int, wave=np.sin, phase: float = 0.0, T: int = 16) -> np.ndarray:
    """One sequence ``(1, T, 1)`` of a pure tone at FFT bin ``k``."""
    t = np.arange(T)
    return wave(2 * np.pi * k * t / T + phase).reshape(1, T, 1)


def test_npss_two_sinusoids_hand_case():
    # gt: sin at bin 1, pred: sin at bin 3, T = 16. Full FFT, normalised power 1/2 at bins k and
    # T - k; the cumulative spectra differ by 1/2 over bins 1, 2 and 13, 14: EMD = 4 * 1/2 = 2.
    gt, pred = _tone(1), _tone(3)
    assert M.npss(pred, gt) == pytest.approx(2.0, abs=1e-12)
    assert M.npss(gt, pred) == pytest.approx(2.0, abs=1e-12)
    # in general |k1 - k2| for pure tones below Nyquist
    assert M.npss(_tone(5, phase=0.3), gt) == pytest.approx(4.0, abs=1e-12)


def test_npss_power_weighting_hand_case():
    tones = {k: _tone(k, np.cos) for k in (1, 2, 3)}
    gt = np.concatenate([tones[1], 2.0 * tones[2]], axis=-1)  # powers in ratio 1 : 4
    pred = np.concatenate([tones[3], 2.0 * tones[2]], axis=-1)  # EMDs 2 and 0
    assert M.npss(pred, gt) == pytest.approx((1 * 2.0 + 4 * 0.0) / 5, abs=1e-12)
    # cosines have real FFTs: the reference's real-part power agrees
    assert M.npss(pred, gt, reference_real_part=True) == pytest.approx(0.4, abs=1e-12)
    # pooled vs per-sequence weighting: second sequence has 4x the power, EMD 0
    gt2 = np.concatenate([gt[:, :, :1], 2.0 * gt[:, :, :1]])
    pred2 = np.concatenate([pred[:, :, :1], 2.0 * gt[:, :, :1]])
    assert M.npss(pred2, gt2) == pytest.approx((1 * 2.0 + 4 * 0.0) / 5, abs=1e-12)
    assert M.npss(pred2, gt2, weighting="per_sequence") == pytest.approx(1.0, abs=1e-12)


def test_npss_matches_loop_reference(rng):
    gt = rng.normal(size=(3, 12, 3)) + 0.5
    pred = rng.normal(size=(3, 12, 3))
    gt[1, :, 2] = 0.0  # zero power: zero weight
    pred[2, :, 0] = 0.0  # zero pred power: all-zero normalised spectrum
    np.testing.assert_allclose(M.npss(pred, gt), ref_npss(pred, gt), rtol=1e-12)
    np.testing.assert_allclose(
        M.npss(pred, gt, reference_real_part=True), ref_npss(pred, gt, True), rtol=1e-12
    )


def test_npss_reference_real_part_differs_on_phase_and_zero_gt_raises():
    # the same tone with another phase: identical |F|^2 spectra, but the reference's Re(F)^2
    # "spectrum" of a sine is rounding noise, so its NPSS is not 0
    gt, pred = _tone(2, np.cos), _tone(2)
    assert M.npss(pred, gt) == pytest.approx(0.0, abs=1e-12)
    assert M.npss(pred, gt, reference_real_part=True) > 0.1
    with pytest.raises(ValueError, match="gt: has no power"):
        M.npss(gt, np.zeros_like(gt))
    with pytest.raises(ValueError, match="gt: has no power"):
        M.npss(gt, np.zeros_like(gt), weighting="per_sequence")


def test_varying_channels(rng):
    x = rng.normal(size=(3, 10, 3))
    x[:, :, 1] = np.arange(3)[:, None]  # constant within each sequence, differs between them
    x[:, :, 2] = 0.0
    np.testing.assert_array_equal(M.varying_channels(x), [True, False, False])


def ref_set_spectrum(x, d, eps=M.SPECTRUM_EPS):
    """Mean-removed one-sided power (interior bins doubled) summed over sequences, + eps."""
    n, T, _ = x.shape
    n_bins = T // 2 + 1
    pooled = [0.0] * n_bins
    for s in range(n):
        mean = sum(x[s, :, d]) / T
        y = [v - mean for v in x[s, :, d]]
        for f in range(n_bins):
            c = sum(y[t] * cmath.exp(-2j * math.pi * f * t / T) for t in range(T))
            factor = 1.0 if f == 0 or (T % 2 == 0 and f == T // 2) else 2.0
            pooled[f] += factor * abs(c) ** 2
    pooled = [p + eps for p in pooled]
    total = sum(pooled)
    return [p / total for p in pooled]


def test_ps_entropy_sinusoid_below_white_noise(rng):
    T = 64
    t = np.arange(T)
    phases = rng.uniform(0, 2 * np.pi, size=(8, 1, 1))
    sine = np.sin(2 * np.pi * 5 * t[None, :, None] / T + phases) * np.ones((1, 1, 3))
    noise = rng.normal(size=(8, T, 3))
    h_sine = M.ps_entropy(sine)
    h_noise = M.ps_entropy(noise)
    assert h_sine < 1e-5
    assert h_noise > 2.5
    assert h_noise <= math.log(T // 2 + 1)
    assert h_sine < h_noise


def test_ps_entropy_hand_case_two_tones():
    T = 32
    t = np.arange(T)
    x = (np.sin(2 * np.pi * 2 * t / T) + np.cos(2 * np.pi * 7 * t / T)).reshape(1, T, 1)
    assert M.ps_entropy(x) == pytest.approx(math.log(2), abs=1e-6)


def test_ps_entropy_matches_loop(rng):
    x = rng.normal(size=(3, 11, 4))
    x[:, :, 3] = 2.0  # constant everywhere: not used
    ents = []
    for d in range(3):
        s = ref_set_spectrum(x, d)
        ents.append(-sum(p * math.log(p) for p in s))
    np.testing.assert_allclose(M.ps_entropy(x), sum(ents) / 3, rtol=1e-12)
    np.testing.assert_allclose(M.ps_entropy(x, channels=[0, 2]), (ents[0] + ents[2]) / 2)
    assert math.isnan(M.ps_entropy(np.ones((2, 8, 2))))


def test_ps_kl_zero_for_same_set_and_nonnegative(rng):
    x = rng.normal(size=(5, 25, 6))
    assert M.ps_kl(x, x.copy()) == pytest.approx(0.0, abs=1e-15)
    for _ in range(5):
        p = np.cumsum(rng.normal(size=(4, 25, 6)), axis=1)
        q = rng.normal(size=(7, 25, 6))
        assert M.ps_kl(p, q) >= 0.0
        assert M.ps_kl(q, p) >= 0.0


def test_ps_kl_hand_case_and_loop(rng):
    T = 32
    t = np.arange(T)
    p = (np.sin(2 * np.pi * 2 * t / T) + np.sin(2 * np.pi * 5 * t / T)).reshape(1, T, 1)
    q = (np.sin(2 * np.pi * 2 * t / T) + math.sqrt(3) * np.sin(2 * np.pi * 5 * t / T)).reshape(
        1, T, 1
    )
    want = 0.5 * math.log(0.5 / 0.25) + 0.5 * math.log(0.5 / 0.75)
    assert M.ps_kl(p, q) == pytest.approx(want, abs=1e-6)
    kl_pq, kl_qp = M.ps_kl_symmetric(p, q)
    assert kl_pq == M.ps_kl(p, q)
    assert kl_qp == pytest.approx(
        0.25 * math.log(0.25 / 0.5) + 0.75 * math.log(0.75 / 0.5), abs=1e-6
    )

    a = rng.normal(size=(2, 9, 3))
    b = np.cumsum(rng.normal(size=(4, 9, 3)), axis=1)
    kls = []
    for d in range(3):
        sa, sb = ref_set_spectrum(a, d), ref_set_spectrum(b, d)
        kls.append(sum(x * math.log(x / y) for x, y in zip(sa, sb, strict=True)))
    np.testing.assert_allclose(M.ps_kl(a, b), sum(kls) / 3, rtol=1e-12)


def test_ps_kl_frozen_forecast_is_penalised(rng):
    gt = np.cumsum(rng.normal(size=(4, 25, 2)), axis=1)
    frozen = np.repeat(gt[:, :1], 25, axis=1)
    assert M.ps_kl(gt, frozen) > 1.0
    assert math.isnan(M.ps_kl(frozen, frozen))


def test_per_second(rng):
    fps = 5
    pred = rng.normal(size=(3, 23, 2))  # 4 full seconds, 3 frames left over
    gt = rng.normal(size=(3, 23, 2))
    got = M.per_second(M.npss, pred, gt, fps)
    want = [
        M.npss(pred[:, k * fps : (k + 1) * fps], gt[:, k * fps : (k + 1) * fps]) for k in range(4)
    ]
    assert got == want
    ents = M.per_second(M.ps_entropy, pred, None, fps)
    assert ents == [M.ps_entropy(pred[:, k * fps : (k + 1) * fps]) for k in range(4)]
    kls = M.per_second(M.ps_kl, pred, gt[:2], fps, eps=1e-6)
    assert kls == [
        M.ps_kl(pred[:, k * fps : (k + 1) * fps], gt[:2, k * fps : (k + 1) * fps], eps=1e-6)
        for k in range(4)
    ]
    with pytest.raises(ValueError, match="fps"):
        M.per_second(M.npss, pred, gt, 2.5)
    with pytest.raises(ValueError, match="shorter than one second"):
        M.per_second(M.npss, pred, gt, 25)


# --------------------------------------------------------------------------- validation


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_inputs_raise(bad, rng):
    gt = _random_frames(rng, 2, 4, 3)
    pred = gt.copy()
    pred[1, 2, 5] = bad
    with pytest.raises(ValueError, match="pred: contains NaN or inf"):
        M.euler_angle_error(pred, gt)
    with pytest.raises(ValueError, match="gt: contains NaN or inf"):
        M.euler_angle_error(gt, pred)
    with pytest.raises(ValueError, match="r: contains NaN or inf"):
        M.expmap_to_rotmat(np.array([0.0, bad, 0.0]))
    with pytest.raises(ValueError, match="R: contains NaN or inf"):
        M.rotmat_to_euler_srnn(np.full((3, 3), bad))
    pos = np.zeros((1, 2, 3, 3))
    bad_pos = pos.copy()
    bad_pos[0, 0, 0, 0] = bad
    with pytest.raises(ValueError, match="gt_pos: contains NaN or inf"):
        M.joint_error(pos, bad_pos)
    seqs = rng.normal(size=(2, 10, 3))
    bad_seqs = seqs.copy()
    bad_seqs[0, 3, 1] = bad
    with pytest.raises(ValueError, match="gt: contains NaN or inf"):
        M.npss(seqs, bad_seqs)
    with pytest.raises(ValueError, match="x: contains NaN or inf"):
        M.ps_entropy(bad_seqs)
    with pytest.raises(ValueError, match="q: contains NaN or inf"):
        M.ps_kl(seqs, bad_seqs)
    with pytest.raises(ValueError, match="x: contains NaN or inf"):
        M.power_spectrum(bad_seqs)
    with pytest.raises(ValueError, match="pred: contains NaN or inf"):
        M.lie_angle_error(bad_seqs, seqs)


def test_shape_errors_raise(rng):
    a = rng.normal(size=(2, 5, 9))
    with pytest.raises(ValueError, match="pred and gt: shapes differ"):
        M.euler_angle_error(a, a[:, :4])
    with pytest.raises(ValueError, match="last dimension must be 3 \\+ 3\\*J"):
        M.euler_angle_error(a[..., :8], a[..., :8])
    with pytest.raises(ValueError, match="pred: expected 3 dimensions"):
        M.euler_angle_error(a[0], a)
    with pytest.raises(ValueError, match="r: expected shape"):
        M.expmap_to_rotmat(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="R: expected shape"):
        M.rotmat_to_euler_srnn(np.zeros((4, 3)))
    with pytest.raises(ValueError, match="pred_pos and gt_pos: shapes differ"):
        M.joint_error(np.zeros((1, 2, 3, 3)), np.zeros((1, 2, 4, 3)))
    with pytest.raises(ValueError, match="pred_pos: expected 4 dimensions"):
        M.joint_error(np.zeros((2, 3, 3)), np.zeros((2, 3, 3)))
    with pytest.raises(ValueError, match="joints: indices must lie"):
        M.joint_error(np.zeros((1, 2, 3, 3)), np.zeros((1, 2, 3, 3)), joints=[0, 3])
    with pytest.raises(ValueError, match="joints: must be a non-empty"):
        M.joint_error(np.zeros((1, 2, 3, 3)), np.zeros((1, 2, 3, 3)), joints=[])
    with pytest.raises(ValueError, match="mask: must have 9 entries"):
        M.lie_angle_error(a, a, mask=np.ones(8, dtype=bool))
    with pytest.raises(ValueError, match="p and q: frames and features must match"):
        M.ps_kl(a, a[:, :4])
    with pytest.raises(ValueError, match="pred and gt: shapes differ"):
        M.npss(a, a[:1])
    with pytest.raises(ValueError, match="x: needs at least 2 frames"):
        M.ps_entropy(a[:, :1])
    with pytest.raises(ValueError, match="weighting"):
        M.npss(a, a, weighting="mean")
    with pytest.raises(ValueError, match="pred: is empty"):
        M.euler_angle_error(np.zeros((0, 5, 9)), np.zeros((0, 5, 9)))
    with pytest.raises(ValueError, match="x: cannot be read"):
        M.power_spectrum([["a"]])


def test_versus_ground_truth_npss_by_hand():
    rng = np.random.default_rng(3)
    fps, seconds, d = 10, 3, 4
    t = np.arange(fps * seconds + 7)[:, None] / fps  # a partial fourth second, left out
    gt = np.sin(2 * np.pi * np.array([0.5, 1.0, 2.0, 3.0]) * t) + 0.1 * rng.standard_normal(
        (len(t), d)
    )
    pred = np.sin(2 * np.pi * np.array([0.7, 1.0, 1.5, 4.0]) * t)
    out = M.versus_ground_truth(pred, gt, fps)
    assert out["seconds"] == seconds and out["features"] == d
    for k in range(seconds):
        p, g = pred[k * fps : (k + 1) * fps], gt[k * fps : (k + 1) * fps]
        # NPSS, written out: full-FFT power normalised per feature, L1 of the cumulative spectra,
        # weighted by the ground truth's total power.
        pp, gp = np.abs(np.fft.fft(p, axis=0)) ** 2, np.abs(np.fft.fft(g, axis=0)) ** 2
        emd = np.abs(np.cumsum(pp / pp.sum(0), 0) - np.cumsum(gp / gp.sum(0), 0)).sum(0)
        expected = np.sum(gp.sum(0) * emd) / gp.sum()
        assert out["per_second"]["npss"][k] == pytest.approx(expected, rel=1e-12)
    assert out["mean"]["npss"] == pytest.approx(np.mean(out["per_second"]["npss"]), rel=1e-12)
    assert out["per_second"]["ps_kl_gt_pred"] == [
        pytest.approx(
            M.ps_kl(gt[None, k * fps : (k + 1) * fps], pred[None, k * fps : (k + 1) * fps])
        )
        for k in range(seconds)
    ]


def test_versus_ground_truth_rejects_bad_input():
    x = np.zeros((30, 3))
    with pytest.raises(ValueError, match="shorter than one second"):
        M.versus_ground_truth(x[:5], x[:5], 10)
    with pytest.raises(ValueError, match="features"):
        M.versus_ground_truth(x, x[:, :2], 10)
    with pytest.raises(ValueError, match="fps"):
        M.versus_ground_truth(x, x, 1)
