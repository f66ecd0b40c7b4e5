"""The plausibility score: real held-out motion scores high, each controlled corruption lowers it
monotonically and moves the metric that names it the most; reports, CLI and errors."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import mujoco
import numpy as np
import pytest

from bench import plausibility as bench
from bench import sources as real_sources
from forecast import poses
from forecast import skeleton as skeletons
from forecast.rollout import Rollout
from sim import drive, mjcf
from sim import plausibility as pl
from sim import reference as references
from sim.cli import main


@pytest.fixture(scope="module", autouse=True)
def _private_cache(tmp_path_factory):
    """Reference statistics cached in a folder of this test run, not the user's."""
    old = os.environ.get("HMRSIM_CACHE")
    os.environ["HMRSIM_CACHE"] = str(tmp_path_factory.mktemp("cache"))
    yield
    if old is None:
        os.environ.pop("HMRSIM_CACHE")
    else:
        os.environ["HMRSIM_CACHE"] = old


@pytest.mark.parametrize("name", ["cmu test", "AMC 01_01", "fish S6", "mouse S2"])
def test_unseen_real_motion_scores_as_real(data_dir: Path, name: str) -> None:
    """Real recordings the references were not made of score high, and above frozen and
    linear-position forecasts of the same observations."""
    source = next(s for s in real_sources.SOURCES if s.name == name)
    assert source.section == "unseen"
    r = real_sources.evaluate_source(source, data_dir, max_windows=8)
    assert r["windows"] == 8 and r["median"] >= 90
    assert r["auc"]["frozen"] >= 0.99 and r["auc"]["linear_pos"] >= 0.99
    if name == "fish S6":  # tracked, noisy: still, 10 % jitter on its future is caught
        assert r["median_forecast"]["jitter"] < 80


def test_contacts_beyond_their_pair_allowance() -> None:
    """Per frame, the deepest contact beyond its body pair's allowance, and that pair."""
    contacts = pl.Contacts(np.array([0, 0, 1, 3]), np.array([5, 7, 5, 7]),
                           np.array([0.2, 0.5, 0.1, 0.3]))  # fmt: skip
    depth, pair = contacts.deepest(4, None)
    np.testing.assert_allclose(depth, [0.5, 0.1, 0.0, 0.3])
    assert list(pair) == [7, 5, -1, 7]
    allowance = np.zeros(8)
    allowance[7] = 0.45  # pair 7 touches this deep in real motion
    depth, pair = contacts.deepest(4, allowance)
    np.testing.assert_allclose(depth, [0.2, 0.1, 0.0, 0.0], atol=1e-12)
    assert list(pair) == [5, 5, -1, -1]
    assert list(contacts.slice(1, 4).frame) == [0, 2]


def test_h36m_ranges_false_alarm_in_the_benchmark(data_dir: Path) -> None:
    h = bench.h36m_ranges(data_dir)
    assert h["samples"] == 5000 and h["max_false_alarm"] <= 0.005


def test_auc_counts_ties_half() -> None:
    assert real_sources.auc([100.0, 90.0], [10.0, 90.0]) == pytest.approx(0.875)
    assert real_sources.auc([50.0], [60.0]) == 0.0


def test_amc_motion_lands_on_the_cmu_skeleton(data_dir: Path) -> None:
    from forecast import datasets

    amc = datasets.load_path(data_dir / "cmu_asfamc" / "01_01.amc")[0]
    m = real_sources.amc_on_cmu(amc)
    assert m.skeleton is skeletons.get("cmu") and m.num_frames == amc.num_frames
    # Root in cmu units: a 1.7 m subject's hips about 0.9-1.0 m up.
    hips_m = np.median(m.expmap[:, 1]) * mjcf.METERS_PER_UNIT["cmu"]
    assert 0.7 < hips_m < 1.2


@pytest.mark.parametrize("name", sorted(bench.CORRUPTIONS))
def test_corruption_lowers_the_score_and_moves_its_metric(data_dir: Path, name: str) -> None:
    c = bench.corruption(name, data_dir, max_windows=4)
    assert c["monotonic"], c["scores"]
    assert c["scores"][0] < c["clean_score"]
    assert all(m == c["metric"] for m in c["moves_most"]), c["penalty_increase"]
    values = c["metric_values"]
    assert all(a <= b for a, b in zip(values, values[1:], strict=False)), values


@pytest.fixture(scope="module")
def cmu(data_dir: Path):
    ref = references.builtin_reference("cmu", data_dir, "train")
    sk = ref.motions[0].skeleton
    stats = pl.reference_stats(sk, ref, 60.0)
    test = references.builtin_reference("cmu", data_dir, "test").motions
    return sk, stats, bench.windows_of(test, 60.0)


def test_root_force_is_the_newton_euler_residual(cmu) -> None:
    """mj_inverse's free-joint force with contacts off is M (a_com - g): checked against the
    centre of mass of the bodies, differenced twice."""
    sk, _, windows = cmu
    w = windows[3]
    traj = drive.drive_rollout(w.rollout())
    s = pl.frame_series(traj)
    model = traj.model
    data = mujoco.MjData(model)
    com = np.empty((traj.num_frames, 3))
    for t in range(traj.num_frames):
        data.qpos[:] = traj.qpos[t]
        mujoco.mj_kinematics(model, data)
        com[t] = (model.body_mass[:, None] * data.xipos).sum(0) / model.body_mass.sum()
    fps = traj.fps
    acc = (com[2:] - 2 * com[1:-1] + com[:-2]) * fps**2
    ratio = np.linalg.norm(acc - model.opt.gravity, axis=1) / np.linalg.norm(model.opt.gravity)
    np.testing.assert_allclose(s.force_ratio[1:-1], ratio, rtol=0, atol=0.05)
    assert np.isnan(s.force_ratio[0]) and np.isnan(s.force_ratio[-1])


def test_report_has_definitions_terms_and_json(cmu, tmp_path: Path) -> None:
    sk, stats, windows = cmu
    report = pl.score(windows[0].rollout(), stats)
    d = json.loads(report.to_json())
    assert d["definitions_version"] == pl.DEFINITIONS_VERSION
    assert set(d["terms"]) >= {"joint_limits", "self_penetration", "smoothness",
                               "discontinuity", "freezing", "spectrum", "ground_penetration",
                               "floating", "foot_skating", "root_force"}  # fmt: skip
    expected = 100 * np.prod([t["factor"] for t in d["terms"].values()])
    assert d["score"] == pytest.approx(expected)
    for t in d["terms"].values():
        assert t["factor"] == pytest.approx(1 / (1 + t["penalty"]))
    assert len(d["timeline"]["score"]) == 2  # a 2 s forecast
    report.save(tmp_path / "r.json")
    assert json.loads((tmp_path / "r.json").read_text()) == d


def test_fifty_second_rollout_has_a_per_second_timeline(data_dir: Path) -> None:
    ref = references.builtin_reference("mouse", data_dir, "train")
    sk = ref.motions[0].skeleton
    stats = pl.reference_stats(sk, ref, 25.0)
    test = references.builtin_reference("mouse", data_dir, "test").motions[0]
    pose = poses.from_motion(test)
    free = bench._free_from_pose(pose)
    frames = np.concatenate([free, free[::-1]])[: 50 + 1250]  # run it back for 50 s
    report = pl.score(Rollout(sk, 25.0, frames[:50], frames[50:], "real-mouse"), stats)
    tl = report.data["timeline"]
    assert tl["second"] == list(range(1, 51))
    assert len(tl["score"]) == 50 and all(0 <= x <= 100 for x in tl["score"])
    assert len(tl["joint_limits"]) == 50 and len(tl["spectrum"]) == 50
    assert np.median(tl["score"]) >= 90


def test_reference_statistics_are_cached_on_disk(data_dir: Path) -> None:
    ref = references.builtin_reference("mouse", data_dir, "train")
    sk = ref.motions[0].skeleton
    a = pl.reference_stats(sk, ref, 25.0)
    pl._STATS.clear()
    files = list((Path(os.environ["HMRSIM_CACHE"]) / "reference").glob("mouse-*.npz"))
    assert files
    b = pl.reference_stats(sk, references.builtin_reference("mouse", data_dir, "train"), 25.0)
    assert b.jerk_ref == a.jerk_ref and b.ok("spectrum") == a.ok("spectrum")
    np.testing.assert_array_equal(b.blocks, a.blocks)


def test_position_space_forecast_reports_bone_drift(cmu) -> None:
    sk, stats, windows = cmu
    rollout = bench.corrupt("bone_stretch", windows[1], 0.2, np.random.default_rng(0))
    report = pl.score(rollout, stats)
    assert report.data["metrics"]["bone_length"]["max_drift"] == pytest.approx(0.2, rel=1e-6)
    assert "joint_limits" not in report.data["terms"]
    assert any("twists" in n for n in report.data["notes"])


def test_ground_truth_spectra_per_second(data_dir: Path) -> None:
    ref = references.builtin_reference("mouse", data_dir, "train")
    sk = ref.motions[0].skeleton
    stats = pl.reference_stats(sk, ref, 25.0)
    test = references.builtin_reference("mouse", data_dir, "test").motions[0]
    free = bench._free_from_pose(poses.from_motion(test))[: 50 + 260]
    obs, future = free[:50], free[50:]
    frozen = np.repeat(obs[-1:], len(future), axis=0)
    rollout = Rollout(sk, 25.0, obs, frozen, "frozen", ground_truth=future)
    v = pl.score(rollout, stats, spectra=False, timeline=False).data["versus_ground_truth"]
    assert v["seconds"] == 10 and v["block_frames"] == 25 and v["features"] == 6
    assert all(len(values) == 10 for values in v["per_second"].values())
    # A frozen forecast has no power but the eps of every bin: its spectra are flat, the entropy
    # of 13 one-sided bins exactly.
    assert v["mean"]["ps_entropy_pred"] == pytest.approx(math.log(25 // 2 + 1), rel=1e-9)
    perfect = Rollout(sk, 25.0, obs, future, "truth", ground_truth=future)
    w = pl.versus_ground_truth(perfect)
    assert w["mean"]["npss"] == 0 and w["mean"]["ps_kl_pred_gt"] == pytest.approx(0, abs=1e-12)
    assert v["mean"]["ps_kl_pred_gt"] > 0.5
    # The same motion as joint positions (a position-space forecaster) is fitted back to the
    # same rotations: same figures.
    as_positions = Rollout(sk, 25.0, perfect.positions("observed").reshape(50, -1),
                           perfect.positions().reshape(len(future), -1), "xyz",
                           ground_truth=perfect.positions("ground_truth").reshape(len(future), -1),
                           space="positions")  # fmt: skip
    u = pl.versus_ground_truth(as_positions)
    for name, value in w["mean"].items():
        assert u["mean"][name] == pytest.approx(value, abs=1e-6), name
    assert pl.versus_ground_truth(Rollout(sk, 25.0, obs, frozen, "no truth")) is None


# ---------------------------------------------------------------------- CLI


def _save(path: Path, **arrays) -> Path:
    np.savez(path, **arrays)
    return path


def test_cli_scores_a_rollout_and_writes_json(cmu, data_dir: Path, tmp_path: Path,
                                              capsys) -> None:  # fmt: skip
    _, _, windows = cmu
    path = windows[2].rollout().save(tmp_path / "r.npz")
    out = tmp_path / "report.json"
    assert main(["score", str(path), "--data-dir", str(data_dir), "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "naturalness" in printed and "joint_limits" in printed
    d = json.loads(out.read_text())
    assert d["definitions_version"] == pl.DEFINITIONS_VERSION and 0 <= d["score"] <= 100


def test_cli_scores_several_rollouts(cmu, data_dir: Path, tmp_path: Path, capsys) -> None:
    _, stats, windows = cmu
    real = windows[2].rollout()
    frozen = Rollout(real.skeleton, real.fps, real.observed,
                     np.repeat(real.observed[-1:], len(real.predicted), axis=0), "frozen",
                     ground_truth=real.ground_truth)  # fmt: skip
    paths = [real.save(tmp_path / "real.npz"), frozen.save(tmp_path / "frozen.npz")]
    out = tmp_path / "scores.json"
    args = ["score", *map(str, paths), "--data-dir", str(data_dir), "--json", str(out)]
    assert main(args) == 0
    printed = capsys.readouterr().out
    d = json.loads(out.read_text())
    assert list(d["reports"]) == list(map(str, paths))
    expected = {m: pl.score(r, stats).score for m, r in (("real", real), ("frozen", frozen))}
    for method, score in expected.items():
        assert d["mean_score"]["cmu"][method] == pytest.approx(score, abs=1e-9)
        assert f"mean naturalness, {method} on cmu: {score:.1f} / 100 over 1" in printed
    assert expected["frozen"] < expected["real"]
    # One bad file among several: the others are scored and reported, then one error names it.
    out.unlink()
    bad = tmp_path / "bad.npz"
    bad.write_text("not an archive")
    with_bad = [
        "score",
        *map(str, paths),
        str(bad),
        "--data-dir",
        str(data_dir),
        "--json",
        str(out),
    ]
    assert main(with_bad) == 2
    captured = capsys.readouterr()
    assert captured.err.startswith("hmrsim: error: 1 of 3 rollouts could not be scored")
    assert "bad.npz" in captured.err and "\n" not in captured.err.strip()
    assert list(json.loads(out.read_text())["reports"]) == list(map(str, paths))
    _one_line_error([*args, "--plot", str(tmp_path / "p.png")], capsys, "single rollout")


def _one_line_error(argv, capsys, match: str) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("hmrsim: error:") and "\n" not in err and match in err, err


def test_cli_errors_are_one_line(tmp_path: Path, data_dir: Path, capsys) -> None:
    sk = skeletons.get("mouse")
    good = np.zeros((4, sk.num_free))
    unknown = _save(tmp_path / "u.npz", skeleton="dog", fps=25.0, observed=good, predicted=good)
    _one_line_error(["score", str(unknown), "--data-dir", str(data_dir)], capsys, "dog")
    bad_dim = _save(tmp_path / "d.npz", skeleton="mouse", fps=25.0, observed=good,
                    predicted=np.zeros((4, sk.num_free + 1)))  # fmt: skip
    _one_line_error(["score", str(bad_dim), "--data-dir", str(data_dir)], capsys, "shape")
    nan = good.copy()
    nan[2, 3] = np.nan
    with_nan = _save(tmp_path / "n.npz", skeleton="mouse", fps=25.0, observed=good, predicted=nan)
    _one_line_error(["score", str(with_nan), "--data-dir", str(data_dir)], capsys, "NaN")
    missing = tmp_path / "missing.npz"
    _one_line_error(["score", str(missing)], capsys, "no such rollout")


def test_cli_mjcf_that_fails_to_compile_is_one_line(tmp_path: Path, capsys) -> None:
    """A skeleton whose joint names repeat gives an MJCF MuJoCo rejects."""
    dup = skeletons.chain("dup", np.array([10.0, 10.0]), joint_names=("a", "a", "b"))
    T = 80
    rng = np.random.default_rng(1)
    positions = np.cumsum(rng.normal(size=(T, 3, 3)), axis=0)
    positions[:, 1] = positions[:, 0] + [10.0, 0, 0]
    positions[:, 2] = positions[:, 1] + [10.0, 0, 0]
    ref = _save(tmp_path / "ref.npz", positions=positions, fps=25.0,
                skeleton=json.dumps(dup.to_dict()))  # fmt: skip
    free = np.zeros((T, dup.num_free))
    rollout = Rollout(dup, 25.0, free[:20], free[20:], "x").save(tmp_path / "dup.npz")
    _one_line_error(["score", str(rollout), "--reference", str(ref)], capsys, "failed to compile")


def test_cli_build_models_needs_data(tmp_path: Path, capsys, monkeypatch) -> None:
    monkeypatch.delenv("HMRSIM_DATA", raising=False)
    _one_line_error(["sim", "build-models", "--out", str(tmp_path)], capsys, "--data-dir")
    _one_line_error(["sim", "build-models", "--out", str(tmp_path), "--data-dir",
                     str(tmp_path / "nope")], capsys, "no such data folder")  # fmt: skip


def test_non_builtin_skeleton_needs_a_reference(tmp_path: Path, capsys) -> None:
    sk = skeletons.chain("tail", np.array([5.0, 5.0, 5.0]))
    free = np.zeros((60, sk.num_free))
    path = Rollout(sk, 25.0, free[:20], free[20:], "x").save(tmp_path / "t.npz")
    _one_line_error(["score", str(path)], capsys, "--reference")


def test_model_context_reads_the_floor_and_feet() -> None:
    ctx = pl.context(skeletons.get("h36m"))
    assert ctx.ground and len(ctx.feet) == 2
    assert mjcf.custom_text(ctx.model, "species") == "human"
    assert not pl.context(skeletons.get("fish")).ground


def _tail_positions(T: int, amplitude: float, rng: np.random.Generator) -> np.ndarray:
    """A 7-point tail swimming with a travelling wave of ``amplitude`` rad per bone."""
    J = 7
    t = np.arange(T) / 50.0
    bend = amplitude * np.sin(2 * np.pi * 1.5 * t[:, None] - np.arange(J - 1)[None])
    heading = np.cumsum(bend, axis=1)
    steps = 10.0 * np.stack(
        [np.cos(heading), np.sin(heading), 0.01 * rng.normal(size=heading.shape)], -1
    )
    return np.concatenate([np.zeros((T, 1, 3)), np.cumsum(steps, axis=1)], axis=1)


def test_cli_custom_skeleton_with_a_reference_reports_joint_limits(tmp_path: Path,
                                                                   capsys) -> None:  # fmt: skip
    """A skeleton that is no built-in, scored with --reference: its model takes per-DoF ranges
    from the reference's data, the report says so, and a constant-velocity extrapolation that
    bends the chain far past anything in the reference is caught by them."""
    rng = np.random.default_rng(4)
    pos = _tail_positions(600, 0.3, rng)
    parents = np.arange(-1, 6)
    ref = tmp_path / "tail_ref.npz"
    np.savez(ref, positions=pos, parents=parents, fps=50.0)
    from forecast import datasets

    motion = datasets.load_path(ref)[0]
    sk = motion.skeleton
    free = poses.to_lie(poses.from_motion(motion))  # (T, J, 6)
    flat = free.reshape(len(free), -1)[:, np.flatnonzero(sk.dof_mask.reshape(-1))]
    real = Rollout(sk, 50.0, flat[400:450], flat[450:550], "real").save(tmp_path / "real.npz")
    velocity = flat[449] - flat[448]
    bent = flat[449] + velocity * np.arange(1, 101)[:, None] * 3.0
    cv = Rollout(sk, 50.0, flat[400:450], bent, "cv").save(tmp_path / "cv.npz")
    out = tmp_path / "report.json"
    assert main(["score", str(real), "--reference", str(ref), "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    d = json.loads(out.read_text())
    assert "joint_limits" in d["terms"] and "data interval of the reference" in printed
    assert "data interval" in d["assessed"]["joint_limits"]
    assert d["terms"]["joint_limits"]["factor"] > 0.9
    assert main(["score", str(cv), "--reference", str(ref), "--json", str(out)]) == 0
    bad = json.loads(out.read_text())
    assert bad["terms"]["joint_limits"]["factor"] < 0.5 and bad["score"] < d["score"]


def test_real_contacts_and_floor_set_the_allowances(cmu) -> None:
    """Calibrated on CMU training motion: the pairs real people bring into contact (a hand on
    the thigh) get an allowance, the others none; the floor estimated from observed frames
    gets a centimetre-scale one."""
    sk, stats, _ = cmu
    ground_mm = stats.ground_allowance * mjcf.METERS_PER_UNIT["cmu"] * 1000
    assert 5 < ground_mm < 40
    model = pl.context(sk).model
    pairs = {tuple(model.body(int(b)).name for b in divmod(int(q), model.nbody))
             for q in np.flatnonzero(stats.pair_allowance)}  # fmt: skip
    assert ("rfemur", "rhand") in pairs and len(pairs) < 20
    assert not any("lowerback" in p or "upperback" in p for p in pairs)


def test_h36m_joint_limits_are_not_calibrated_on_retargeted_cmu(data_dir: Path) -> None:
    """Without H3.6M recordings the h36m reference is CMU motion re-targeted, whose rotations are
    not H3.6M's: the joint-limit ok stays at its floor and the report says why."""
    cmu = references.builtin_reference("cmu", data_dir, "test").motions[0]
    motion = references.resample(references.cmu_as_h36m(cmu), 25.0)
    window = bench.windows_of([motion], 25.0)[0]
    report = pl.score(window.rollout(), data_dir=data_dir, timeline=False)
    assert report.data["terms"]["joint_limits"]["ok"] == pl.TERMS["joint_limits"].floor
    assert any("re-targeted" in n for n in report.data["notes"])
    assert report.data["reference"]["source"].startswith("no H3.6M recordings")
