"""BVH, ASF/AMC and hmrsim .npz: each loader's exp-maps must reproduce the file's own forward
kinematics (checked against plain FK written here), and the BVH and ASF/AMC of CMU trial 01_01
(one recording) must agree."""

from __future__ import annotations

import json

import numpy as np
import pytest

from forecast import datasets, kinematics, poses, retarget
from forecast import skeleton as skeletons
from forecast.datasets import asfamc, bvh, npz
from forecast.errors import DataError
from forecast.motion import Motion

MM_PER_ASF_UNIT = 25.4 / 0.45  # CMU: lengths x (1 / 0.45) x 2.54 cm


def _axis_matrix(axis: str, degrees: np.ndarray) -> np.ndarray:
    """``(F, 3, 3)`` rotation about x, y or z (column vectors), written out."""
    a = np.deg2rad(degrees)
    c, s = np.cos(a), np.sin(a)
    one, zero = np.ones_like(a), np.zeros_like(a)
    rows = {
        "x": [[one, zero, zero], [zero, c, -s], [zero, s, c]],
        "y": [[c, zero, s], [zero, one, zero], [-s, zero, c]],
        "z": [[c, -s, zero], [s, c, zero], [zero, zero, one]],
    }[axis]
    return np.moveaxis(np.array(rows), (0, 1), (-2, -1))


# ---------------------------------------------------------------------- BVH


def _plain_bvh_fk(nodes, data, scale=1.0):
    """BVH forward kinematics straight from the spec: G_j = G_p T(offset + pos) R(c1) R(c2) ..."""
    F = len(data)
    P = np.zeros((F, len(nodes), 3))
    G = [None] * len(nodes)
    col = 0
    for j, n in enumerate(nodes):
        R = np.broadcast_to(np.eye(3), (F, 3, 3)).copy()
        t = np.broadcast_to(n.offset * scale, (F, 3)).copy()
        for ch in n.channels:
            v = data[:, col]
            col += 1
            if ch.endswith("position"):
                t[:, "xyz".index(ch[0])] += v * scale
            else:
                R = R @ _axis_matrix(ch[0], v)
        if n.parent < 0:
            P[:, j], G[j] = t, R
        else:
            P[:, j] = P[:, n.parent] + np.einsum("fij,fj->fi", G[n.parent], t)
            G[j] = G[n.parent] @ R
    return P


@pytest.mark.parametrize(("stem", "frames"), [("01_01", 2752), ("131_01", 994), ("131_02", 1247)])
def test_bvh_real_files_reproduce_their_forward_kinematics(data_dir, stem, frames):
    path = data_dir / "cmu_bvh" / f"{stem}.bvh"
    m = datasets.load_bvh(path)
    sk = m.skeleton
    assert m.num_frames == frames and m.fps == 120.0 and sk.fps == 120.0 and sk.name == stem
    assert sk.num_joints == 38 and sk.dof[0] == 6
    ends = [j for j, n in enumerate(sk.joint_names) if n.endswith("_end")]
    assert len(ends) == 7 and all(sk.dof[j] == 0 and not sk.children[j] for j in ends)
    assert all(sk.dof[j] == 3 for j in range(1, sk.num_joints) if j not in ends)
    nodes, _, data = bvh.read_bvh(path)
    pick = slice(0, None, 25)
    expected = _plain_bvh_fk(nodes, data[pick])
    np.testing.assert_allclose(kinematics.expmap_to_positions(m.expmap[pick], sk), expected,
                               atol=1e-9)  # fmt: skip
    lie = poses.expmap_to_lie(m.expmap[pick], sk)
    np.testing.assert_allclose(kinematics.lie_to_positions(lie, sk), expected, atol=1e-9)


def _write_bvh(path, frames, rng):
    """A small BVH with unusual channel orders, a partial rotation set, constant position
    channels on a non-root joint and two End Sites."""
    text = """HIERARCHY
ROOT pelvis
{
  OFFSET 1.0 2.0 3.0
  CHANNELS 6 Zposition Xposition Yposition Yrotation Xrotation Zrotation
  JOINT spine
  {
    OFFSET 0.0 10.0 0.5
    CHANNELS 3 Xrotation Yrotation Zrotation
    JOINT head
    {
      OFFSET 0.5 8.0 0.0
      CHANNELS 2 Zrotation Xrotation
      End Site
      {
        OFFSET 0 4 0
      }
    }
  }
  JOINT leg
  {
    OFFSET 3.0 -1.0 0.0
    CHANNELS 6 Xposition Yposition Zposition Xrotation Zrotation Yrotation
    JOINT shin
    {
      OFFSET 0.0 -9.0 1.0
      CHANNELS 3 Yrotation Zrotation Xrotation
      End Site
      {
        OFFSET 0 -8 2
      }
    }
  }
}
MOTION
"""
    F = frames
    cols = [rng.normal(scale=20, size=(F, 3)), rng.uniform(-180, 180, size=(F, 3)),
            rng.uniform(-90, 90, size=(F, 3)), rng.uniform(-60, 60, size=(F, 2)),
            np.tile([0.25, -0.5, 0.0], (F, 1)), rng.uniform(-120, 120, size=(F, 3)),
            rng.uniform(-100, 100, size=(F, 3))]  # fmt: skip
    data = np.concatenate(cols, axis=1)
    body = "\n".join(" ".join(f"{v:.6f}" for v in row) for row in data)
    path.write_text(text + f"Frames: {F}\nFrame Time: 0.0333333\n" + body + "\n")


def test_bvh_any_channel_order_matches_plain_fk(tmp_path):
    path = tmp_path / "odd.bvh"
    _write_bvh(path, 40, np.random.default_rng(3))
    m = datasets.load_bvh(path, scale=10.0, units="mm")
    sk = m.skeleton
    assert sk.joint_names == ("pelvis", "spine", "head", "head_end", "leg", "shin", "shin_end")
    assert sk.parents == (-1, 0, 1, 2, 0, 4, 5) and sk.dof == (6, 3, 3, 0, 3, 3, 0)
    assert m.fps == 30.0 and sk.units == "mm"
    # the constant position channels of 'leg' are folded into its offset
    np.testing.assert_allclose(sk.offsets[4], (np.array([3.0, -1.0, 0.0]) + [0.25, -0.5, 0]) * 10)
    nodes, _, data = bvh.read_bvh(path)
    expected = _plain_bvh_fk(nodes, data, scale=10.0)
    np.testing.assert_allclose(kinematics.expmap_to_positions(m.expmap, sk), expected, atol=1e-9)


def test_bvh_moving_joint_translation_is_an_error(tmp_path):
    path = tmp_path / "odd.bvh"
    _write_bvh(path, 5, np.random.default_rng(4))
    lines = path.read_text().splitlines()
    lines[-1] = lines[-1].replace("0.250000 -0.500000", "7.250000 -0.500000")
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match="odd.bvh:20: joint 'leg' has moving position channels"):
        datasets.load_bvh(path)


# ---------------------------------------------------------------------- ASF / AMC


@pytest.fixture(scope="module")
def cmu_trial(data_dir):
    a = datasets.load_asfamc(
        data_dir / "cmu_asfamc" / "01.asf", data_dir / "cmu_asfamc" / "01_01.amc"
    )
    b = datasets.load_bvh(data_dir / "cmu_bvh" / "01_01.bvh", scale=MM_PER_ASF_UNIT, units="mm")
    return a, b


def _plain_asf_fk(asf, values, scale):
    """ASF/AMC forward kinematics from the Acclaim definition: G_b = G_parent C M C^-1, a bone
    starts at its parent's end and ends at start + G_b length direction."""
    F = len(values["root"])

    def euler(order, angles):  # applied in the listed order: R = R_n ... R_1
        R = np.broadcast_to(np.eye(3), (len(angles), 3, 3)).copy()
        for k, axis in enumerate(order):
            R = _axis_matrix(axis, angles[:, k]) @ R
        return R

    root_rot = [c for c in asf.root_order if c.startswith("r")]
    idx = [asf.root_order.index(c) for c in root_rot]
    G = {"root": euler([c[1] for c in root_rot], values["root"][:, idx])}
    t_idx = [asf.root_order.index(f"t{a}") for a in "xyz"]
    end = {"root": values["root"][:, t_idx] * scale}
    start = {}
    for name in asf.order():
        bone = asf.bones[name]
        C = euler(bone.axis_order, np.tile(bone.axis, (F, 1)))
        if bone.dof:
            M = euler([d[1] for d in bone.dof], values[name])
        else:
            M = np.broadcast_to(np.eye(3), (F, 3, 3))
        G[name] = G[bone.parent] @ C @ M @ np.swapaxes(C, -1, -2)
        start[name] = end[bone.parent]
        end[name] = start[name] + np.einsum(
            "fij,j->fi", G[name], bone.direction * bone.length * scale
        )
    return start, end, G


def test_asfamc_reproduces_the_acclaim_forward_kinematics(data_dir, cmu_trial):
    a, _ = cmu_trial
    asf = asfamc.read_asf(data_dir / "cmu_asfamc" / "01.asf")
    values, unit, numbers = asfamc.read_amc(data_dir / "cmu_asfamc" / "01_01.amc", asf)
    assert unit == "deg" and numbers[:3] == [1, 2, 3] and len(numbers) == 2751
    sk = a.skeleton
    assert a.num_frames == 2751 and a.fps == 120.0 and sk.name == "01" and sk.units == "mm"
    assert sk.num_joints == 1 + 30 + 7  # root, one joint per bone, an end per leaf bone
    assert sk.dof[sk.joint_index("lhipjoint")] == 0 and sk.dof[sk.joint_index("ltibia")] == 3
    # the root's three bones start at the root: zero offsets
    for name in ("lhipjoint", "rhipjoint", "lowerback"):
        np.testing.assert_array_equal(sk.offsets[sk.joint_index(name)], 0.0)
    femur = sk.offsets[sk.joint_index("lfemur")]
    assert np.linalg.norm(femur) == pytest.approx(2.40479 * MM_PER_ASF_UNIT)
    pick = slice(0, None, 20)
    sub = {k: v[pick] for k, v in values.items()}
    start, end, _ = _plain_asf_fk(asf, sub, MM_PER_ASF_UNIT)
    P = kinematics.expmap_to_positions(a.expmap[pick], sk)
    for j, name in enumerate(sk.joint_names):
        if name == "root":
            want = end["root"]
        elif name.endswith("_end"):
            want = end[name[:-4]]
        else:
            want = start[name]
        np.testing.assert_allclose(P[:, j], want, atol=1e-8, err_msg=name)


# The ASF joints below the bones the CMU BVH conversion drops: root, legs, spine to the thorax.
LOWER_BODY = {"root", "lowerback", "upperback", "thorax"} | {
    side + bone
    for side in "lr"
    for bone in ("hipjoint", "femur", "tibia", "foot", "toes", "toes_end")
}


def _global_rotations(m: Motion) -> np.ndarray:
    """``(F, J, 3, 3)`` global joint rotations, composing ``L = exp(-r)`` (Rodrigues) down the
    tree."""
    sk = m.skeleton
    r = -m.expmap[:, 3:].reshape(m.num_frames, -1, 3)
    theta = np.linalg.norm(r, axis=-1, keepdims=True)
    k = r / np.where(theta < 1e-12, 1.0, theta)
    K = np.zeros((*r.shape[:2], 3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -k[..., 2], k[..., 1], -k[..., 0]
    K = K - np.swapaxes(K, -1, -2)
    s, c = np.sin(theta)[..., None], np.cos(theta)[..., None]
    L = np.eye(3) + s * K + (1 - c) * K @ K
    G = np.empty_like(L)
    for j, p in enumerate(sk.parents):
        G[:, j] = L[:, j] if p < 0 else G[:, p] @ L[:, j]
    return G


def test_bvh_and_asfamc_of_one_trial_agree(data_dir, cmu_trial):
    a, b = cmu_trial
    assert (a.num_frames, b.num_frames) == (2751, 2752)
    # ASF joint -> the BVH joint carrying that bone's rotation, by the retargeting's names.
    scheme, match = retarget.correspondence(b.skeleton, a.skeleton)
    assert scheme == "fairmotion" and len(match) == 38
    ia, ib = list(match), list(match.values())
    names = [a.skeleton.joint_names[j] for j in ia]
    PA = kinematics.expmap_to_positions(a.expmap, a.skeleton)[:, ia]
    PB = kinematics.expmap_to_positions(b.expmap, b.skeleton)[:, ib]
    lower = [i for i, name in enumerate(names) if name in LOWER_BODY]
    assert len(lower) == 16
    # Alignment: BVH frame 0 is an extra rest pose; BVH frame i + 1 is AMC frame i.
    errors = {}
    for shift in range(-2, 3):  # BVH frame = AMC frame + shift
        lo, hi = max(0, -shift), min(len(PA), len(PB) - shift)
        diff = PA[lo:hi, lower] - PB[lo + shift : hi + shift, lower]
        errors[shift] = np.linalg.norm(diff, axis=-1).mean()
    assert min(errors, key=errors.get) == 1 and errors[1] < 0.01
    PB = PB[1:]
    # Global orientation of every one of the 38 matched joints: same to 0.001 deg (the BVH
    # stores its angles to 4 decimals of a degree).
    GA_all = _global_rotations(a)
    GA = GA_all[:, ia]
    GB = _global_rotations(b.slice(1, 2752))[:, ib]
    cos = (np.einsum("fjik,fjik->fj", GA, GB) - 1) / 2
    assert np.rad2deg(np.arccos(np.clip(cos, -1, 1))).max() < 1e-3
    # Root, legs and spine up to the thorax: positions agree to 0.01 mm.
    assert np.linalg.norm(PA[:, lower] - PB[:, lower], axis=-1).max() < 0.01
    # The CMU BVH conversion drops two ASF bones (thorax, 2.06 units, and the wrists): every
    # joint above them is off by exactly those posed bone vectors, to 0.01 mm.
    asf = asfamc.read_asf(data_dir / "cmu_asfamc" / "01.asf")
    for jb, ka in enumerate(names):
        if ka in LOWER_BODY:
            continue
        shift = _posed(asf, GA_all, a, "thorax")
        for side in "lr":
            hand = {f"{side}hand", f"{side}fingers", f"{side}fingers_end", f"{side}thumb",
                    f"{side}thumb_end"}  # fmt: skip
            if ka in hand:
                shift = shift + _posed(asf, GA_all, a, f"{side}wrist")
        gap = np.linalg.norm(PA[:, jb] - PB[:, jb] - shift, axis=-1).max()
        assert gap < 0.01, (ka, gap)


def _posed(asf, G, motion, bone):
    vec = asf.bones[bone].direction * asf.bones[bone].length * MM_PER_ASF_UNIT
    return np.einsum("fij,j->fi", G[:, motion.skeleton.joint_index(bone)], vec)


# ---------------------------------------------------------------------- npz


def test_npz_round_trip_keeps_every_sequence(tmp_path, data_dir):
    fish = datasets.SyntheticFish(train_sequences=2, train_frames=120).sequences(None, "train")
    human = datasets.SyntheticHuman(train_sequences=1, train_frames=80).sequences(None, "train")
    b1 = datasets.load_bvh(data_dir / "cmu_bvh" / "01_01.bvh").slice(0, 30)
    b2 = datasets.load_bvh(data_dir / "cmu_bvh" / "131_01.bvh").slice(0, 20)
    for group, name in ((fish, "f.npz"), (human, "h.npz"), ([b1, b2], "b.npz")):
        path = datasets.save_npz(tmp_path / name, group)
        back = datasets.load_npz(path)
        assert [m.name for m in back] == [m.name for m in group]
        for m0, m1 in zip(group, back, strict=True):
            assert m1.kind == m0.kind and m1.fps == m0.fps
            assert m1.skeleton.joint_names == m0.skeleton.joint_names
            np.testing.assert_array_equal(m1.skeleton.offsets, m0.skeleton.offsets)
            raw0 = m0.expmap if m0.expmap is not None else m0.positions
            raw1 = m1.expmap if m1.expmap is not None else m1.positions
            np.testing.assert_array_equal(raw0, raw1)
    with np.load(tmp_path / "f.npz") as f:
        assert str(f["skeleton"]) == "fish" and "skeleton_1" not in f.files
    with np.load(tmp_path / "b.npz") as f:
        assert "skeleton_1" in f.files  # two BVH skeletons: the second is stored on its own


def test_npz_positions_with_parents_build_median_skeletons(tmp_path):
    rng = np.random.default_rng(5)
    chain_pos = datasets.SyntheticMouse(train_sequences=1, train_frames=60).sequences(
        None, "train")[0].positions  # fmt: skip
    noisy = chain_pos + rng.normal(scale=0.01, size=chain_pos.shape)
    np.savez(tmp_path / "chain.npz", positions=noisy, parents=np.arange(-1, 4), fps=25.0)
    (m,) = datasets.load_npz(tmp_path / "chain.npz")
    assert m.skeleton.dof == (6, 2, 2, 2, 0) and m.name == "chain"
    np.testing.assert_allclose(m.skeleton.lengths[1:], skeletons.get("mouse").lengths[1:],
                               atol=0.01)  # fmt: skip
    # a tree: a root with two branches
    T = 30
    tree = np.zeros((T, 5, 3))
    tree[:, 1] = [10, 0, 0]
    tree[:, 2] = [20, 0, 0]
    tree[:, 3] = [0, 10, 0]
    tree[:, 4] = [0, 20, 0]
    tree += rng.normal(scale=0.01, size=tree.shape)
    np.savez(tmp_path / "tree.npz", positions=tree, parents=[-1, 0, 1, 0, 3], fps=30.0,
             joint_names=["r", "a1", "a2", "b1", "b2"])  # fmt: skip
    (t,) = datasets.load_npz(tmp_path / "tree.npz")
    assert t.skeleton.dof == (6, 3, 0, 3, 0) and t.skeleton.joint_names[3] == "b1"
    np.testing.assert_allclose(t.skeleton.lengths[1:], 10.0, atol=0.05)
    assert t.free.shape == (T, t.skeleton.num_free)
    np.testing.assert_allclose(t.joint_positions, tree, atol=0.1)


def test_npz_inline_json_skeleton(tmp_path):
    sk = skeletons.chain("eel", np.array([1.0, 2.0, 3.0]), units="cm", fps=10.0)
    pos = np.cumsum(np.tile([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]], (4, 1, 1)), axis=1)
    np.savez(tmp_path / "eel.npz", positions=pos, skeleton=json.dumps(sk.to_dict()), fps=10.0,
             name="eel1", action="swim")  # fmt: skip
    (m,) = npz.load_npz(tmp_path / "eel.npz")
    assert m.skeleton.name == "eel" and m.name == "eel1" and m.meta["action"] == "swim"


def test_format_datasets_read_folders(tmp_path, data_dir):
    ds = datasets.get("bvh")
    motions = ds.sequences(data_dir / "cmu_bvh", "train")
    assert [m.name for m in motions] == ["01_01", "131_01", "131_02"]
    amc = datasets.get("asfamc").sequences(data_dir / "cmu_asfamc", "train")
    assert [m.name for m in amc] == ["01_01"]
    (tmp_path / "train").mkdir()
    (tmp_path / "test").mkdir()
    src = data_dir / "cmu_bvh" / "131_01.bvh"
    (tmp_path / "train" / "a.bvh").write_text(src.read_text())
    (tmp_path / "test" / "b.bvh").write_text(src.read_text())
    windows = ds.test_windows(tmp_path, observed=50, predicted=25, stride=100)
    assert len(windows) == len(range(50, 994 - 25 + 1, 100)) and windows.protocol == "all"
    assert [m.name for m in datasets.load_path(tmp_path)] == ["a", "b"]
