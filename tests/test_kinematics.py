"""Skeletons and the Lie-algebra kinematics: exact round trips, fixed bone lengths, and agreement
with the exp-map literature's forward kinematics; on random poses and on the real recordings."""

import glob

import numpy as np
import pytest
import torch

from forecast import kinematics as K
from forecast import poses
from forecast import skeleton as S
from forecast import skeleton as skeletons

REL = 1e-9


def random_free(sk, rng, shape=(3, 4), scale=0.6):
    return rng.normal(size=(*shape, sk.num_free)) * scale


def random_expmap(sk, rng, n=20, scale=0.8):
    r = rng.normal(size=(n, sk.num_joints, 3)) * scale
    norms = np.linalg.norm(r, axis=-1, keepdims=True)
    r = np.where(norms > 3.0, r * 3.0 / norms, r)  # stay below pi, where exp-maps are unique
    return np.concatenate([rng.normal(size=(n, 3)) * 500, r.reshape(n, -1)], axis=1)


def bone_lengths(P, sk):
    return np.linalg.norm(P[..., 1:, :] - P[..., list(sk.parents[1:]), :], axis=-1)


def literature_fk(expmap, offsets, parents):
    """The exp-map literature's FK, written plainly with row vectors (x @ R) and Rodrigues."""

    def rodrigues(r):
        theta = np.linalg.norm(r)
        if theta < 1e-300:
            return np.eye(3)
        k = r / theta
        K_ = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        return np.eye(3) + np.sin(theta) * K_ + (1 - np.cos(theta)) * K_ @ K_

    out = []
    for frame in expmap:
        xyz, rot = [], []
        for j, p in enumerate(parents):
            R = rodrigues(frame[3 + 3 * j : 6 + 3 * j])
            if p == -1:
                xyz.append(offsets[j] + frame[:3])
                rot.append(R)
            else:
                xyz.append(offsets[j] @ rot[p] + xyz[p])
                rot.append(R @ rot[p])
        out.append(xyz)
    return np.array(out)


@pytest.mark.parametrize("name", S.BUILTINS)
def test_builtin_skeletons_are_consistent(name):
    sk = S.get(name)
    assert S.get(name) is sk
    assert sk.offsets.flags.writeable is False
    assert sk.dof_mask.shape == (sk.num_joints, 6)
    for j in range(1, sk.num_joints):
        # Bone frames: joint j sits at bone_t[j] in its parent's frame; same length as the offset.
        assert np.isclose(np.linalg.norm(sk.bone_t[j]), sk.lengths[j])
        k = sk.axis_child[j]
        if k >= 0:
            assert np.allclose(sk.bone_t[k], [sk.lengths[k], 0, 0])
    for chain in sk.chains:
        assert chain[0] == 0 and not sk.children[chain[-1]]
    assert S.from_dict(sk.to_dict()).to_dict() == sk.to_dict()


def test_paper_dof_counts():
    assert S.get("fish").num_free == 44  # paper: first bone 6, 19 bones x 2
    assert S.get("mouse").num_free == 12  # paper: 6 + 3 x 2
    assert S.get("fish").num_joints == 21 and S.get("mouse").num_joints == 5
    assert S.get("h36m").num_joints == 32 and S.get("cmu").num_joints == 38


def test_unknown_skeleton_and_bad_definitions():
    with pytest.raises(S.SkeletonError, match="unknown skeleton 'horse'"):
        S.get("horse")
    with pytest.raises(S.SkeletonError, match="must come before"):
        S.Skeleton("bad", ("a", "b", "c"), (-1, 2, 0), np.zeros((3, 3)), (6, 3, 3))
    with pytest.raises(S.SkeletonError, match="offsets have shape"):
        S.Skeleton("bad", ("a", "b"), (-1, 0), np.zeros((3, 3)), (6, 3))
    with pytest.raises(S.SkeletonError, match="positive"):
        S.chain("bad", [1.0, -2.0])


@pytest.mark.parametrize("name", S.BUILTINS)
def test_positions_lie_positions_is_identity(name):
    sk = S.get(name)
    rng = np.random.default_rng(10)
    P = K.free_to_positions(random_free(sk, rng), sk)
    lie_params = poses.positions_to_lie(P, sk)
    assert np.abs(K.lie_to_positions(lie_params, sk) - P).max() <= REL * sk.size
    # Joints that cannot move stay at rest: the free vector alone reproduces the pose.
    through_free = K.free_to_positions(K.pack(lie_params, sk), sk)
    assert np.abs(through_free - P).max() <= REL * sk.size


@pytest.mark.parametrize("name", S.BUILTINS)
def test_expmap_lie_expmap_is_identity(name):
    sk = S.get(name)
    em = random_expmap(sk, np.random.default_rng(11))
    lie_params = poses.expmap_to_lie(em, sk)
    back = K.lie_to_expmap(lie_params, sk)
    assert np.abs(back[:, 3:] - em[:, 3:]).max() <= REL
    assert np.abs(back[:, :3] - em[:, :3]).max() <= REL * sk.size


@pytest.mark.parametrize("name", S.BUILTINS)
def test_bone_lengths_invariant_under_any_free_parameters(name):
    sk = S.get(name)
    rng = np.random.default_rng(12)
    for scale in (0.1, 1.0, 5.0):
        P = K.free_to_positions(random_free(sk, rng, scale=scale), sk)
        L = bone_lengths(P, sk)
        assert np.abs(L - sk.lengths[1:]).max() <= REL * max(sk.lengths.max(), 1.0)


@pytest.mark.parametrize("name", ["h36m", "cmu"])
def test_fk_matches_the_literature_row_vector_fk(name):
    sk = S.get(name)
    em = random_expmap(sk, np.random.default_rng(13), n=5)
    expected = literature_fk(em, sk.offsets, sk.parents)
    assert np.abs(K.expmap_to_positions(em, sk) - expected).max() <= REL * sk.size
    via_lie = K.lie_to_positions(poses.expmap_to_lie(em, sk), sk)
    assert np.abs(via_lie - expected).max() <= REL * sk.size


def test_pack_unpack_and_free_vector():
    sk = S.get("h36m")
    rng = np.random.default_rng(14)
    free = random_free(sk, rng)
    full = K.unpack(free, sk)
    assert full.shape == (3, 4, sk.num_joints, 6)
    assert np.array_equal(K.pack(full, sk), free)
    # Constant numbers: 0-DoF joints keep their rest rotation, so the free vector of the rest
    # pose (all exp-maps zero) unpacks to the skeleton's own rest offsets.
    rest_em = np.zeros(3 + 3 * sk.num_joints)
    rest_free = K.pack(poses.expmap_to_lie(rest_em, sk), sk)
    rest = K.free_to_positions(rest_free, sk)
    assert np.abs(rest - K.expmap_to_positions(rest_em, sk)).max() <= 1e-9


def test_two_dof_bones_have_no_twist():
    sk = S.get("fish")
    rng = np.random.default_rng(15)
    P = K.free_to_positions(random_free(sk, rng), sk)
    lie_params = poses.positions_to_lie(P, sk)
    assert np.abs(lie_params[..., 1:, 0]).max() <= 1e-12


def test_torch_path_is_differentiable_and_matches_numpy():
    sk = S.get("cmu")
    rng = np.random.default_rng(16)
    free = random_free(sk, rng, shape=(2,))
    x = torch.from_numpy(free).requires_grad_(True)
    P = K.free_to_positions(x, sk)
    assert isinstance(P, torch.Tensor)
    assert np.abs(P.detach().numpy() - K.free_to_positions(free, sk)).max() <= 1e-12
    P.square().sum().backward()
    assert torch.isfinite(x.grad).all() and x.grad.abs().sum() > 0
    zero = torch.zeros(sk.num_free, dtype=torch.float64, requires_grad=True)
    K.free_to_positions(zero, sk).sum().backward()
    assert torch.isfinite(zero.grad).all()
    P32 = K.free_to_positions(torch.from_numpy(free).float(), sk)
    assert P32.dtype == torch.float32


def test_shape_errors_name_the_problem():
    sk = S.get("mouse")
    with pytest.raises(K.ShapeError, match=r"expected shape \(\.\.\., 5, 3\) for skeleton 'mouse'"):
        poses.positions_to_lie(np.zeros((4, 6, 3)), sk)
    with pytest.raises(K.ShapeError, match="free Lie parameters"):
        K.unpack(np.zeros(11), sk)


# ---------------------------------------------------------------------- real recordings


def load_tracks(root, species, subjects):
    out = {}
    for s in subjects:
        X = np.loadtxt(root / "animals" / species / f"{s}.txt")
        out[s] = X.reshape(len(X), -1, 3)
    return out


@pytest.mark.parametrize(
    "species,train,test", [("Mouse", ["S1", "S3", "S4"], "S2"), ("Fish", ["S1", "S2"], "S6")]
)
def test_real_animal_tracks_round_trip(data_dir, species, train, test):
    tracks = load_tracks(data_dir, species, [*train, test])
    # The skeleton's fixed lengths: the median over all frames of the training subjects.
    sk = S.chain_from_positions(
        species.lower(), np.concatenate([tracks[s] for s in train]), units="data"
    )
    raw = tracks[test]
    lie_params = poses.positions_to_lie(raw, sk)
    fitted = K.lie_to_positions(lie_params, sk)
    # Exactness: the fixed-length poses are reproduced through the Lie form.
    again = K.lie_to_positions(poses.positions_to_lie(fitted, sk), sk)
    median_bone = float(np.median(sk.lengths[1:]))
    assert np.abs(again - fitted).max() <= 1e-6 * median_bone
    # Bone directions are those of the recording.
    d_raw = raw[:, 1:] - raw[:, :-1]
    d_fit = fitted[:, 1:] - fitted[:, :-1]
    norms = np.linalg.norm(d_raw, axis=-1) * np.linalg.norm(d_fit, axis=-1)
    cos = np.sum(d_raw * d_fit, -1) / norms
    assert cos.min() > 1 - 1e-12
    # Not an identity: the recording's lengths vary. Report how far fixed lengths move joints.
    err = np.linalg.norm(fitted - raw, axis=-1)
    print(
        f"\n{species} {test}: reconstruction of the raw tracks with fixed median lengths: "
        f"mean {err.mean():.3f}, max {err.max():.3f} (data units; median bone {median_bone:.2f})"
    )


def test_real_cmu_expmap_round_trip(data_dir):
    sk = S.get("cmu")
    files = sorted(glob.glob(str(data_dir / "cmu_mocap_expmap" / "test" / "*" / "*.txt")))
    assert files
    worst_joint, worst_angle = 0.0, 0.0
    for f in files:
        em = np.loadtxt(f, delimiter=",")[::2]
        em[:, :3] *= 70.0  # ASF units -> the skeleton's units
        lie_params = poses.expmap_to_lie(em, sk)
        P = K.expmap_to_positions(em, sk)
        P_lie = K.lie_to_positions(lie_params, sk)
        worst_joint = max(worst_joint, np.abs(P_lie - P).max())
        back = K.lie_to_expmap(lie_params, sk)
        # Compare as rotations: files may hold vectors of angle > pi's equivalents.
        R1 = K.lie.so3_exp(em[:, 3:].reshape(len(em), -1, 3))
        R2 = K.lie.so3_exp(back[:, 3:].reshape(len(em), -1, 3))
        worst_angle = max(worst_angle, np.abs(R1 - R2).max())
    assert worst_joint <= 1e-6 * float(np.median(sk.lengths[sk.lengths > 0]))
    assert worst_angle <= 1e-9


def test_skeleton_identity() -> None:
    cmu = skeletons.get("cmu")
    assert cmu.is_builtin() and cmu.variant_of() == "cmu"
    longer = skeletons.from_dict({**cmu.to_dict(), "offsets": (cmu.offsets * 1.01).tolist()})
    assert longer.variant_of() == "cmu" and not longer.is_builtin()
    assert not longer.same_bones(cmu) and longer.fingerprint() != cmu.fingerprint()
    faster = skeletons.from_dict({**cmu.to_dict(), "fps": 120.0})
    assert faster.is_builtin() and faster.fingerprint() == cmu.fingerprint()
    renamed = skeletons.from_dict({**cmu.to_dict(), "name": "subject_11"})
    assert renamed.variant_of() is None and renamed.same_bones(cmu)


@pytest.mark.parametrize("name", S.BUILTINS)
def test_torch_maps_stay_on_the_input_device(name: str) -> None:
    """On the meta device (shapes, no data) any constant made on the CPU would fail to mix in,
    as it would on a GPU."""
    sk = S.get(name)
    free = torch.zeros(2, sk.num_free, dtype=torch.float64, device="meta")
    full = K.unpack(free, sk)
    expmap = torch.zeros(2, 3 + 3 * sk.num_joints, dtype=torch.float64, device="meta")
    outputs = [full, K.free_to_positions(free, sk), K.lie_to_expmap(full, sk), K.pack(full, sk),
               K.expmap_to_positions(expmap, sk)]  # fmt: skip
    assert all(x.device.type == "meta" for x in outputs)
    assert K.free_to_positions(free, sk).shape == (2, sk.num_joints, 3)
