"""The chain loss: eq. (3) on a chain by hand, the tree generalisation, L2, position term."""

import numpy as np
import pytest
import torch

from forecast import skeleton as S
from forecast.errors import UserError
from forecast.kinematics import free_to_positions
from forecast.losses import MotionLoss, bone_weights, free_joint_index


def test_bone_weights_are_eq3_on_a_chain():
    lengths = [2.0, 3.0, 5.0, 7.0]
    sk = S.chain("c", lengths)  # m = 5 joints
    m = 5
    # eq. (3): bone i (1-based, i = 1..m-1) gets (m - i) l_i; joint i-1 carries bone i's rotation.
    expected = [(m - i) * lengths[i - 1] for i in range(1, m)] + [0.0]
    assert np.allclose(bone_weights(sk), expected)


def test_bone_weights_on_a_tree_sum_child_subtrees():
    # root -> a (len 1) -> b (len 2); root -> c (len 4)
    sk = S.Skeleton(
        "t", ("r", "a", "b", "c"), (-1, 0, 1, 0),
        np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 4, 0]], float), (6, 3, 0, 0),
    )  # fmt: skip
    w = bone_weights(sk)
    assert np.allclose(w, [1 * 2 + 4 * 1, 2 * 1, 0, 0])


def test_chain_loss_equals_hand_computation():
    lengths = [2.0, 3.0, 5.0, 7.0]
    sk = S.chain("c", lengths)
    joint = free_joint_index(sk)
    assert joint.tolist() == [0] * 6 + [1, 1, 2, 2, 3, 3]
    loss = MotionLoss("chain", joint, bone_weights(sk))
    rng = np.random.default_rng(0)
    pred = rng.normal(size=(2, 3, sk.num_free))
    target = rng.normal(size=(2, 3, sk.num_free))
    got = float(loss(torch.tensor(pred), torch.tensor(target)))
    w = np.array([(5 - i) * lengths[i - 1] for i in range(1, 5)])
    hand = 0.0
    for b in range(2):
        for t in range(3):
            d = pred[b, t] - target[b, t]
            norms = [np.linalg.norm(d[:6]), np.linalg.norm(d[6:8]), np.linalg.norm(d[8:10])]
            norms.append(np.linalg.norm(d[10:12]))
            hand += float(np.dot(w, norms)) / w.sum()
    assert got == pytest.approx(hand / 6, rel=1e-6)


def test_l2_and_position_terms():
    sk = S.get("mouse")
    rng = np.random.default_rng(1)
    pred = torch.tensor(rng.normal(size=(2, 4, sk.num_free)))
    target = torch.tensor(rng.normal(size=(2, 4, sk.num_free)))
    assert float(MotionLoss("l2")(pred, target)) == pytest.approx(
        float(((pred - target) ** 2).mean())
    )
    fk = lambda x: free_to_positions(x, sk)  # noqa: E731
    with_pos = MotionLoss("l2", position_weight=0.5, to_positions=fk)
    gap = free_to_positions(pred, sk) - free_to_positions(target, sk)
    expected = ((pred - target) ** 2).mean() + 0.5 * gap.norm(dim=-1).mean()
    assert float(with_pos(pred, target)) == pytest.approx(float(expected))


def test_chain_loss_gradient_finite_at_exact_prediction():
    sk = S.get("fish")
    loss = MotionLoss("chain", free_joint_index(sk), bone_weights(sk))
    x = torch.zeros(1, 2, sk.num_free, requires_grad=True)
    loss(x, torch.zeros_like(x)).backward()
    assert torch.isfinite(x.grad).all()


def test_bad_loss_settings():
    with pytest.raises(UserError, match="unknown loss"):
        MotionLoss("l3")
    with pytest.raises(UserError, match="forward kinematics"):
        MotionLoss("l2", position_weight=1.0)


def test_zero_length_bones_pass_their_weight_to_the_bones_below():
    # root -> a (zero length) -> b (len 2) -> c (len 3); root -> d (len 1)
    sk = S.Skeleton(
        "z", ("r", "a", "b", "c", "d"), (-1, 0, 1, 2, 0),
        np.array([[0, 0, 0], [0, 0, 0], [2, 0, 0], [3, 0, 0], [0, 1, 0]], float),
        (6, 3, 3, 0, 0),
    )  # fmt: skip
    assert np.allclose(bone_weights(sk), [2 * 2 + 1 * 1, 2 * 2, 3 * 1, 0, 0])


@pytest.mark.parametrize("name", ["cmu", "h36m"])
def test_human_root_outweighs_every_limb_joint(name):
    sk = S.get(name)
    w = bone_weights(sk)
    moving = [j for j in range(sk.num_joints) if sk.dof[j] > 0]
    hips = [sk.joint_index(n) for n in sk.joint_names if "femur" in n or n.endswith("UpLeg")]
    assert hips and all(w[0] > w[h] for h in hips)
    assert w[0] == max(w[j] for j in moving)
    # Every joint with a positive-length bone below it (through zero-length ones) has weight.
    short = 1e-3 * sk.size
    for j in moving:
        below, stack = False, list(sk.children[j])
        while stack:
            c = stack.pop()
            below |= sk.lengths[c] > short
            stack.extend(sk.children[c])
        assert (w[j] > 0) == below, sk.joint_names[j]


def test_cmu_thorax_and_wrists_weigh_what_hangs_from_them():
    sk = S.get("cmu")
    w = bone_weights(sk)
    index = sk.joint_index
    for name in ("thorax", "lwrist", "rwrist"):
        assert max(sk.lengths[c] for c in sk.children[index(name)]) < 1e-6  # zero-length bones
    # The thorax moves the neck and both arms, a wrist its hand: more than the next joint down.
    assert w[index("thorax")] > max(w[index("lhumerus")], w[index("rhumerus")])
    assert w[index("lwrist")] > w[index("lhand")] and w[index("rwrist")] > w[index("rhand")]
