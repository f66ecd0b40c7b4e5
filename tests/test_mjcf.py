"""MJCF models: the committed files are what the generator writes, they compile cleanly, their
ranges and contact exclusions are what the module promises, and any skeleton gets a model."""

from __future__ import annotations

import os
import platform
import re
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from forecast import kinematics, poses
from forecast import skeleton as skeletons
from forecast.motion import Motion
from sim import mjcf
from sim import reference as references
from sim.cli import main

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def built(data_dir: Path, tmp_path_factory) -> Path:
    """``hmrsim sim build-models`` into a fresh folder (real data needed for the ranges)."""
    out = tmp_path_factory.mktemp("models")
    assert main(["sim", "build-models", "--out", str(out), "--data-dir", str(data_dir)]) == 0
    return out


@pytest.mark.parametrize("name", skeletons.BUILTINS)
def test_committed_model_is_what_build_models_writes(built: Path, name: str) -> None:
    committed = (ROOT / "models_xml" / f"{name}.xml").read_bytes()
    assert (built / f"{name}.xml").read_bytes() == committed


@pytest.mark.skipif(platform.machine() != "x86_64", reason="OpenBLAS kernel names are x86's")
def test_build_models_is_the_same_with_other_blas_kernels(data_dir: Path, tmp_path: Path) -> None:
    """Another machine's floating-point path: OpenBLAS's oldest x86 kernels, one thread. The last
    bits of the computed numbers change; the files must not."""
    env = dict(os.environ, OPENBLAS_CORETYPE="Prescott", OPENBLAS_NUM_THREADS="1")
    command = [sys.executable, "-m", "sim.cli", "sim", "build-models", "--out", str(tmp_path)]
    subprocess.run([*command, "--data-dir", str(data_dir)], env=env, check=True, cwd=ROOT,
                   capture_output=True)  # fmt: skip
    for name in skeletons.BUILTINS:
        assert (tmp_path / f"{name}.xml").read_bytes() == (
            ROOT / "models_xml" / f"{name}.xml"
        ).read_bytes()


@pytest.mark.parametrize("scale", [1.0, 1068.5, 0.05])
def test_model_numbers_are_fixed_steps_of_their_scale(scale: float) -> None:
    x = np.random.default_rng(0).normal(size=2000) * scale
    text = [mjcf.printer._num(v, scale) for v in x]
    np.testing.assert_allclose([float(t) for t in text], x, rtol=0, atol=0.5e-8 * scale)
    assert text == [mjcf.printer._num(v * (1 + 4e-16), scale) for v in x]  # last bits do not show
    num = mjcf.printer._num
    assert num(-1e-17) == "0" and num(1.0) == "1" and num(-2.5, 100) == "-2.5"


def test_load_model_reads_the_installed_package_file() -> None:
    path = mjcf.builtin_xml_path("cmu")
    assert Path(str(path)).parent.name == "models_xml" and path.is_file()
    assert mjcf.model_xml(skeletons.get("cmu")) == path.read_text()
    assert mjcf.load_model(skeletons.get("cmu")) is mjcf.load_model(skeletons.get("cmu"))


@pytest.mark.parametrize("name", skeletons.BUILTINS)
def test_models_compile_and_step_without_warnings(name: str, capfd) -> None:
    messages: list[str] = []
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(messages.append)
    try:
        model = mujoco.MjModel.from_xml_string(mjcf.builtin_xml_path(name).read_text())
        data = mujoco.MjData(model)
        mujoco.mj_resetDataKeyframe(model, data, 0)
        mujoco.mj_forward(model, data)
        mujoco.mj_step(model, data)
    finally:
        mujoco.set_mju_user_warning(previous)
    assert messages == []
    assert all(w.number == 0 for w in data.warning)
    assert capfd.readouterr().err == ""


@pytest.mark.parametrize("name", [*skeletons.BUILTINS, "chain"])
def test_the_file_compiles_to_the_spec_model(name: str) -> None:
    """The file is the spec printed: every number went into the spec as the file prints it."""
    ranges = None
    if name == "chain":
        sk = skeletons.chain("chain", np.array([3.0, 2.0, 1.5]), fps=30.0)
    else:  # a variant: no data needed, the built-in's ranges and floor
        base = skeletons.get(name)
        offsets = (np.asarray(base.offsets) * 1.1).tolist()
        sk = skeletons.from_dict({**base.to_dict(), "name": f"{name}_variant", "offsets": offsets})
        ranges = mjcf.joint_ranges(base)
    spec, plan = mjcf.model_spec(sk, ranges=ranges)
    ours, theirs = spec.compile(), mjcf.compile_xml(mjcf.printer.mjcf_text(spec, plan))
    fields = ("body_pos", "body_quat", "body_mass", "body_inertia", "geom_size", "geom_pos",
              "geom_quat", "geom_type", "jnt_type", "key_qpos", "numeric_data",
              "exclude_signature")  # fmt: skip
    for field in fields:
        np.testing.assert_array_equal(getattr(ours, field), getattr(theirs, field), err_msg=field)
    np.testing.assert_array_equal(ours.opt.gravity, theirs.opt.gravity)


@pytest.mark.parametrize("name", skeletons.BUILTINS)
def test_every_moving_joint_has_ranges_with_sources(name: str) -> None:
    sk = skeletons.get(name)
    text = mjcf.builtin_xml_path(name).read_text()
    ranges = mjcf.joint_ranges(sk)
    moving = {sk.joint_names[j] for j in range(1, sk.num_joints) if sk.dof[j]}
    lever = {sk.joint_names[sk.parents[k]]: 0.0 for k in range(1, sk.num_joints)}
    for k in range(1, sk.num_joints):
        p = sk.joint_names[sk.parents[k]]
        lever[p] = max(lever[p], float(np.linalg.norm(sk.offsets[k])))
    digits = {n for n, v in lever.items() if 0 < v < mjcf.DIGIT_FRACTION * sk.size}
    if name == "h36m":
        assert set(ranges) == moving & set(references.H36M_FROM_CMU)
    else:
        # Every moving joint but the digits (cmu: hands, fingers and thumbs).
        assert set(ranges) == moving - digits
        assert digits == ({"lhand", "lfingers", "lthumb", "rhand", "rfingers", "rthumb"}
                          if name == "cmu" else set())  # fmt: skip
    for joint, r in ranges.items():
        assert np.all(r.lower[list(r.checked)] < r.upper[list(r.checked)])
        # A comment per checked DoF, in front of the joint, naming its source.
        block = re.search(rf'((?:\s*<!-- [xyz] .*? -->)+)\s*<joint name="{joint}"/>', text)
        assert block is not None, joint
        assert block.group(1).count("<!--") == sum(r.checked)
    if name in ("fish", "mouse"):
        assert all(r.kind == "rotvec" and r.checked == (False, True, True) for r in ranges.values())
    else:
        assert all(r.kind == "euler_xyz" for r in ranges.values())
        assert ("H3.6M training subjects' marginals" if name == "h36m" else "CMU ASF") in text


def test_cmu_ranges_keep_the_asf_limits_where_the_data_stays_inside() -> None:
    ranges = mjcf.joint_ranges(skeletons.get("cmu"))
    femur = ranges["lfemur"]
    # y and z are the ASF's (-70, 70) and (-60, 70); x's upper end is widened by the data.
    assert np.allclose(np.degrees(femur.lower[1:]), [-70, -60])
    assert np.allclose(np.degrees(femur.upper[1:]), [70, 70])
    assert np.degrees(femur.lower[0]) == pytest.approx(-160)
    knee = ranges["ltibia"]  # a hinge in the ASF: y and z locked to +- the margin
    assert np.degrees(knee.upper[0]) == pytest.approx(170)
    assert np.all(np.abs(np.degrees(knee.lower[1:])) < 10)


def test_asf_coordinates_of_the_benchmark_knee_are_a_hinge(data_dir: Path) -> None:
    """The CMU exp-maps are the ASF rotations C M C^T: a knee's M turns about x only."""
    motion = references.builtin_reference("cmu", data_dir, "test").motions[0]
    rs = mjcf.RangeSet(mjcf.joint_ranges(motion.skeleton))
    R = poses.from_motion(motion).rotations[:, rs.joints]
    c = np.degrees(rs.best_coordinates(R))
    knee = rs.names.index("ltibia")
    assert np.abs(c[:, knee, 1:]).max() < 1e-3  # degrees: the files carry ~6 digits
    assert np.ptp(c[:, knee, 0]) > 20


def test_h36m_ranges_hold_real_h36m_rotations(data_dir: Path) -> None:
    """Each joint's false-alarm rate (share of real H3.6M samples outside its range) on the
    shared marginals is at most 0.5 %; ranges set on one half hold the other half too."""
    R = references.h36m_marginal_rotations(data_dir)
    assert R is not None and R.shape[1:] == (32, 3, 3)
    sk = skeletons.get("h36m")
    rs = mjcf.RangeSet(mjcf.joint_ranges(sk))
    assert len(rs) == 20
    false_alarm = np.mean(rs.excess(R[:, rs.joints]).max(axis=-1) > 0, axis=0)
    assert false_alarm.max() <= 0.005, dict(zip(rs.names, false_alarm, strict=True))
    half = np.random.default_rng(0).permutation(len(R))
    fit, held = R[half[: len(R) // 2]], R[half[len(R) // 2 :]]
    split = mjcf.RangeSet(mjcf.marginal_ranges(sk, fit, "half"))
    assert np.mean(split.excess(held[:, split.joints]).max(axis=-1) > 0, axis=0).max() <= 0.01
    # The ranges still bind: most uniformly random rotations of a typical joint are outside
    # (all of them for a knee, a hinge in the data).
    U = Rotation.random(2000 * len(rs), random_state=1).as_matrix().reshape(2000, len(rs), 3, 3)
    outside = np.mean(rs.excess(U).max(axis=-1) > 0, axis=0)
    assert np.median(outside) > 0.75 and outside[rs.names.index("LeftLeg")] > 0.99


def test_euler_branches_are_the_same_rotation() -> None:
    rs = mjcf.RangeSet(mjcf.joint_ranges(skeletons.get("cmu")))
    rng = np.random.default_rng(0)
    R = Rotation.random(20 * len(rs), random_state=rng).as_matrix().reshape(20, len(rs), 3, 3)
    c = rs.coordinates(R)
    for b in (0, 1):
        M = Rotation.from_euler("xyz", c[:, :, b].reshape(-1, 3)).as_matrix()
        M = M.reshape(20, len(rs), 3, 3)
        back = rs.P @ M @ np.swapaxes(rs.Q, -1, -2)
        np.testing.assert_allclose(back, R, atol=1e-9)
    inside = mjcf.RangeSet({n: r for n, r in rs.ranges.items()})
    zero = np.broadcast_to(np.eye(3), R.shape)
    mid = Rotation.from_euler("xyz", ((inside.lower + inside.upper) / 2)).as_matrix()
    R_mid = inside.P @ mid @ np.swapaxes(inside.Q, -1, -2)
    assert np.all(inside.excess(R_mid[None]) == 0)
    assert inside.excess(zero).shape == (20, len(rs), 3)


def _strip_exclusions(xml: str) -> str:
    return re.sub(r"\s*<contact>.*?</contact>", "", xml, flags=re.S)


def _neutral_pairs(model: mujoco.MjModel) -> set[tuple[str, str]]:
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    mujoco.mj_kinematics(model, data)
    mujoco.mj_collision(model, data)
    pairs = set()
    for c in data.contact[: data.ncon]:
        b = sorted((model.body(model.geom_bodyid[c.geom1]).name,
                    model.body(model.geom_bodyid[c.geom2]).name))  # fmt: skip
        if "world" not in b and c.dist <= 0:
            pairs.add(tuple(b))
    return pairs


@pytest.mark.parametrize("name", skeletons.BUILTINS)
def test_exclusions_are_exactly_the_pairs_overlapping_at_neutral(name: str) -> None:
    text = mjcf.builtin_xml_path(name).read_text()
    excluded = {tuple(sorted(p)) for p in re.findall(r'<exclude body1="(.*?)" body2="(.*?)"/>',
                                                      text)}  # fmt: skip
    bare = mujoco.MjModel.from_xml_string(_strip_exclusions(text))
    assert _neutral_pairs(bare) == excluded
    assert _neutral_pairs(mujoco.MjModel.from_xml_string(text)) == set()


def test_any_skeleton_gets_a_model_with_ranges_from_its_own_motion(tmp_path: Path) -> None:
    """A 7-point fish tail from an npz with its own parents list: built on the fly."""
    from forecast import datasets

    rng = np.random.default_rng(3)
    T, J = 300, 7
    t = np.arange(T) / 50.0
    bend = 0.3 * np.sin(2 * np.pi * 1.5 * t[:, None] - np.arange(J - 1)[None])
    heading = np.cumsum(bend, axis=1)
    steps = 10.0 * np.stack(
        [np.cos(heading), np.sin(heading), 0.01 * rng.normal(size=heading.shape)], -1
    )
    pos = np.concatenate([np.zeros((T, 1, 3)), np.cumsum(steps, axis=1)], axis=1)
    path = tmp_path / "tail.npz"
    np.savez(path, positions=pos, parents=np.arange(-1, J - 1), fps=50.0)
    motion = datasets.load_path(path)[0]
    sk = motion.skeleton
    xml = mjcf.build(sk, motion)
    model = mjcf.compile_xml(xml)
    assert model.njnt == 1 + sum(1 for d in sk.dof[1:] if d)
    ranges = mjcf.ranges_from_model(model, sk)
    assert set(ranges) == {sk.joint_names[j] for j in range(1, J) if sk.dof[j]}
    # The motion it was built from stays (almost) within its ranges.
    rs = mjcf.RangeSet(ranges)
    ex = rs.excess(poses.from_motion(motion).rotations[:, rs.joints])
    assert np.mean(ex.max(axis=(1, 2)) > 0) < 0.01
    # Without reference motion: a model without ranges.
    bare = mjcf.compile_xml(mjcf.build(sk))
    assert mjcf.ranges_from_model(bare, sk) == {}


def test_variant_of_a_builtin_keeps_its_ranges() -> None:
    fish = skeletons.get("fish")
    variant = skeletons.chain("fish", fish.lengths[1:] * 1.01, units="data", fps=50.0)
    assert not variant.is_builtin()
    a, b = mjcf.joint_ranges(variant), mjcf.joint_ranges(fish)
    assert set(a) == set(b)
    assert all(np.allclose(a[n].upper, b[n].upper) for n in a)


def test_model_of_a_lie_pose_is_exact_for_a_generic_tree() -> None:
    """The generator's exactness does not depend on a built-in: a random tree skeleton."""
    rng = np.random.default_rng(5)
    parents = (-1, 0, 1, 1, 3, 0, 5)
    offsets = rng.normal(size=(7, 3)) * 100
    offsets[0] = 0
    sk = skeletons.Skeleton("tree", tuple(f"j{i}" for i in range(7)), parents, offsets,
                            (6, 3, 3, 0, 3, 3, 0))  # fmt: skip
    model = mjcf.compile_xml(mjcf.build(sk))
    e = rng.normal(size=(20, 3 + 21)) * 0.7
    e[:, 3 + 3 * 3 : 6 + 3 * 3] = 0  # 0-DoF joints do not move
    e[:, 3 + 3 * 6 :] = 0
    lie = poses.expmap_to_lie(e, sk)
    from sim import drive

    traj = drive.trajectory(poses.from_lie(lie, sk), 25.0, model=model)
    np.testing.assert_allclose(drive.body_positions(traj), kinematics.lie_to_positions(lie, sk),
                               atol=1e-9 * sk.size)  # fmt: skip


def test_names_are_escaped_and_duplicate_names_fail_with_one_line() -> None:
    from forecast.errors import UserError

    sk = skeletons.chain("odd", np.array([1.0, 1.0]), joint_names=('a"b', "<c>", "d"))
    model = mjcf.compile_xml(mjcf.build(sk))
    assert model.body(1).name == 'a"b'
    dup = skeletons.chain("dup", np.array([1.0, 1.0]), joint_names=("a", "a", "b"))
    with pytest.raises(UserError, match="failed to compile") as info:
        mjcf.compile_xml(mjcf.build(dup), "dup")
    assert "\n" not in str(info.value)


def test_neutral_keyframe_stands_on_the_floor() -> None:
    for name in ("cmu", "h36m"):
        sk = skeletons.get(name)
        model = mjcf.load_model(sk)
        species = mjcf.species_for(sk)
        data = mujoco.MjData(model)
        mujoco.mj_resetDataKeyframe(model, data, 0)
        mujoco.mj_kinematics(model, data)
        from sim import drive

        positions = data.xpos[drive.layout(model, sk).bodies]
        low = mjcf.lowest_points(positions, species.capsules, species.up)
        floor = mjcf.custom_numeric(model, "floor")[0]
        assert low == pytest.approx(floor, abs=1e-6 * sk.size)


def test_motion_from_positions_ranges_for_animals(data_dir: Path) -> None:
    mouse = references.builtin_reference("mouse", data_dir, "test").motions[0]
    assert isinstance(mouse, Motion)
    rs = mjcf.RangeSet(mjcf.joint_ranges(mouse.skeleton))
    ex = rs.excess(poses.from_motion(mouse).rotations[:, rs.joints])
    assert np.mean(ex.max(axis=(1, 2)) > 0) < 0.05  # held-out tracks mostly inside
