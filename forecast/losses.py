"""Training losses: the paper's kinematic-chain loss (eq. 3) generalised to trees, and plain L2.

Eq. (3) weights the error of bone ``i`` of a chain of ``m`` joints by ``(m - i) l_i``: its length
times the number of joints its rotation moves. On a tree the same lever-arm reading gives the
weight of joint ``j``'s parameters as ``w_j = sum over c of l_c * (1 + descendants(c))`` over the
bones ``c`` that ``j``'s rotation moves: its children's bones, except that a zero-length bone
(CMU's hip and clavicle joints, the h36m root's 0.1 mm spine offset) has no lever arm of its own
and passes the rotation on to the bones below it, so the nearest positive-length descendants
count instead. On a chain this is exactly eq. (3).

The losses compare normalised free parameters (what the models output). Grouping the normalised
numbers by joint keeps eq. (3)'s per-joint L2 norm; normalising first keeps the root's position (in
millimetres) from drowning the rotations (in radians), which the paper's fish and mouse data, with
their 6-DoF first bone, do not run into but human data do. This is a documented deviation.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from torch import Tensor, nn

from forecast.errors import UserError
from forecast.skeleton import Skeleton

LOSSES = ("chain", "l2")


# A bone shorter than this fraction of the skeleton's size is a placeholder offset, not a lever.
ZERO_LENGTH = 1e-3


def moved_bones(skeleton: Skeleton, joint: int) -> list[int]:
    """The positive-length bones (named by their end joint) that ``joint``'s rotation moves
    directly: its children, looking through zero-length bones to the bones below them."""
    short = ZERO_LENGTH * skeleton.size
    out, stack = [], list(skeleton.children[joint])
    while stack:
        c = stack.pop()
        if skeleton.lengths[c] > short:
            out.append(c)
        else:
            stack.extend(skeleton.children[c])
    return sorted(out)


def bone_weights(skeleton: Skeleton) -> np.ndarray:
    """``(J,)`` eq. (3) weights on a tree: ``sum_c l_c (1 + descendants(c))`` over the bones
    ``c`` that joint ``j`` moves (:func:`moved_bones`)."""
    lengths, below = skeleton.lengths, skeleton.descendants
    return np.array(
        [sum(lengths[c] * (1 + below[c]) for c in moved_bones(skeleton, j))
         for j in range(skeleton.num_joints)],
        dtype=np.float64,
    )  # fmt: skip


def free_joint_index(skeleton: Skeleton) -> np.ndarray:
    """``(num_free,)``: the joint each free parameter belongs to."""
    return np.nonzero(skeleton.dof_mask)[0]


class MotionLoss(nn.Module):
    """``loss(pred, target)`` on ``(B, T, D)`` normalised frames.

    ``kind='chain'``: ``mean_{b,t} sum_j w_j ||x_j - x_hat_j||_2 / sum_j w_j`` with ``x_j`` the
    normalised numbers of joint ``j`` (``joint_index`` maps each of the ``D`` numbers to a joint);
    ``kind='l2'``: the mean squared error. ``to_positions`` (normalised frames -> joint positions,
    differentiable) adds ``position_weight`` times the mean joint distance."""

    def __init__(
        self,
        kind: str,
        joint_index: np.ndarray | None = None,
        weights: np.ndarray | None = None,
        position_weight: float = 0.0,
        to_positions: Callable[[Tensor], Tensor] | None = None,
    ) -> None:
        super().__init__()
        if kind not in LOSSES:
            raise UserError(f"unknown loss {kind!r}; choose one of {', '.join(LOSSES)}")
        if kind == "chain" and (joint_index is None or weights is None):
            raise UserError("the chain loss needs the skeleton's joints (Lie-space models only)")
        if position_weight and to_positions is None:
            raise UserError("a joint-position loss needs forward kinematics")
        self.kind = kind
        self.position_weight = float(position_weight)
        self.to_positions = to_positions
        if kind == "chain":
            joints, group = np.unique(np.asarray(joint_index), return_inverse=True)
            w = np.asarray(weights, dtype=np.float64)[joints]
            if not np.all(w > 0):
                # A joint whose parameters move nothing (an end site) still has to be learned.
                w = np.where(w > 0, w, w[w > 0].min() if np.any(w > 0) else 1.0)
            self.register_buffer("group", torch.as_tensor(group, dtype=torch.long))
            self.register_buffer("weights", torch.as_tensor(w / w.sum(), dtype=torch.float32))

    def per_window(self, pred: Tensor, target: Tensor) -> Tensor:
        """``(B,)``: the loss of each window (its mean over windows is :meth:`forward`)."""
        diff = pred - target
        if self.kind == "l2":
            loss = diff.square().flatten(1).mean(-1)
        else:
            sq = diff.new_zeros(*diff.shape[:-1], len(self.weights))
            sq = sq.index_add(-1, self.group, diff.square())
            # The epsilon keeps the gradient of the norm finite when a joint is exactly right.
            norms = torch.sqrt(sq + 1e-12)
            loss = (norms * self.weights.to(diff.dtype)).sum(-1).flatten(1).mean(-1)
        if self.position_weight:
            gap = self.to_positions(pred) - self.to_positions(target)
            distance = torch.linalg.vector_norm(gap, dim=-1).flatten(1).mean(-1)
            loss = loss + self.position_weight * distance
        return loss

    def forward(self, pred: Tensor, target: Tensor) -> Tensor:
        return self.per_window(pred, target).mean()
