"""Lie-algebra pose parameters of a skeleton, and the maps to and from joint positions and exp-maps.

The full Lie form of a pose is ``(..., J, 6)``: for each joint the twist ``xi_j = (omega_j, nu_j) =
log(E_j)`` of the transform from its bone frame to its parent's (the world for the root), see
:mod:`forecast.skeleton` for the frames and :mod:`forecast.lie` for the conventions. Forward
kinematics is the paper's eq. (2): ``G_j = G_parent(j) @ exp(xi_j)``, joint ``j`` at the origin of
``G_j``.

Two entry points, one representation:

* exp-maps (H3.6M / CMU layout ``(..., 3 + 3 J)``: root position, then each joint's rotation
  relative to its parent, first the root's), re-expressed in bone frames by the skeleton's constant
  ``align`` rotations: ``R_j = C_parent^T exp(-r_j) C_j``. The minus sign is the literature's
  row-vector convention (its forward kinematics computes ``x @ R``). Exact both ways.
* joint positions ``(..., J, 3)`` (fish, mouse, any keypoints): bone frames built from the bone
  directions with the least rotation away from the rest pose relative to the parent frame (the
  paper's minimal rotation; no twist), or the best-fitting rotation (Kabsch) at a joint whose
  children span more than one direction. Bone lengths come from the skeleton, so positions that
  stretch bones are projected onto the skeleton.

Every function takes numpy arrays (computed in float64, returned as numpy) or torch tensors
(computed in their dtype, differentiable). Models see only the free numbers: :func:`pack` and
:func:`unpack` convert between the full form and the ``skeleton.num_free`` vector.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from functools import lru_cache

import numpy as np
import torch

from forecast import lie
from forecast.errors import UserError
from forecast.skeleton import Skeleton

Array = np.ndarray | torch.Tensor


class ShapeError(UserError):
    """An array does not have the shape a skeleton needs."""


def numpy_api(fn: Callable) -> Callable:
    """Let ``fn`` (written for torch tensors) take a numpy array as its first argument: it is
    computed in float64 and returned as numpy. That path runs on one thread: its tensors are
    small enough that torch's thread pool costs more than it gives, and on a busy machine its
    spinning workers made it 15x slower."""

    @functools.wraps(fn)
    def wrapper(x, *args, **kwargs):
        if isinstance(x, torch.Tensor):
            return fn(x, *args, **kwargs)
        arr = np.array(x, dtype=np.float64)  # a copy: torch cannot wrap read-only buffers
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            with torch.no_grad():
                return fn(torch.from_numpy(arr), *args, **kwargs).numpy()
        finally:
            torch.set_num_threads(threads)

    return wrapper


def _const(skeleton: Skeleton, name: str, like: torch.Tensor) -> torch.Tensor:
    return torch.as_tensor(np.array(getattr(skeleton, name)), dtype=like.dtype, device=like.device)


def _check(x: torch.Tensor, tail: tuple[int, ...], what: str, skeleton: Skeleton) -> None:
    if tuple(x.shape[len(x.shape) - len(tail) :]) != tail or x.dim() < len(tail):
        raise ShapeError(
            f"{what}: expected shape (..., {', '.join(map(str, tail))}) for skeleton "
            f"{skeleton.name!r}, got {tuple(x.shape)}"
        )


# ------------------------------------------------------------------ forward kinematics


def _global_frames(
    R: torch.Tensor, t: torch.Tensor, skeleton: Skeleton
) -> tuple[torch.Tensor, torch.Tensor]:
    """Compose relative frames ``(R (..., J, 3, 3), t (..., J, 3))`` down the tree."""
    Rg, pg = [R[..., 0, :, :]], [t[..., 0, :]]
    for j in range(1, skeleton.num_joints):
        p = skeleton.parents[j]
        pg.append(pg[p] + (Rg[p] @ t[..., j, :, None])[..., 0])
        Rg.append(Rg[p] @ R[..., j, :, :])
    return torch.stack(Rg, dim=-3), torch.stack(pg, dim=-2)


@numpy_api
def lie_to_positions(lie_params: Array, skeleton: Skeleton) -> Array:
    """Joint positions ``(..., J, 3)`` from the full Lie form ``(..., J, 6)`` (eq. 2)."""
    x = lie_params
    _check(x, (skeleton.num_joints, 6), "Lie parameters", skeleton)
    E = lie.se3_exp_torch(x)
    _, positions = _global_frames(E[..., :3, :3], E[..., :3, 3], skeleton)
    return positions


def _expmap_parts(expmap: torch.Tensor, skeleton: Skeleton) -> tuple[torch.Tensor, torch.Tensor]:
    """Root position and the column-convention local rotations ``exp(-r_j)``."""
    _check(expmap, (3 + 3 * skeleton.num_joints,), "exp-map frames", skeleton)
    r = expmap[..., 3:].reshape(*expmap.shape[:-1], skeleton.num_joints, 3)
    return expmap[..., :3], lie.so3_exp_torch(-r)


@numpy_api
def expmap_to_positions(expmap: Array, skeleton: Skeleton) -> Array:
    """Joint positions ``(..., J, 3)`` straight from exp-map frames (the literature's FK)."""
    x = expmap
    root, L = _expmap_parts(x, skeleton)
    t = _const(skeleton, "offsets", x).expand(*L.shape[:-2], 3).clone()
    t[..., 0, :] = t[..., 0, :] + root
    _, positions = _global_frames(L, t, skeleton)
    return positions


# ------------------------------------------------------------------ exp-map entry point


@numpy_api
def expmap_to_lie(expmap: Array, skeleton: Skeleton) -> Array:
    """Full Lie form ``(..., J, 6)`` from exp-map frames ``(..., 3 + 3 J)``; exact."""
    x = expmap
    root, L = _expmap_parts(x, skeleton)
    C = _const(skeleton, "align", x)
    parent_C = C[[max(p, 0) for p in skeleton.parents]]
    parent_C[0] = torch.eye(3, dtype=x.dtype)
    R = parent_C.transpose(-1, -2) @ L @ C
    t = _const(skeleton, "bone_t", x).expand(*L.shape[:-2], 3).clone()
    t[..., 0, :] = t[..., 0, :] + root
    return _log_frames(R, t)


@numpy_api
def lie_to_expmap(lie_params: Array, skeleton: Skeleton) -> Array:
    """Exp-map frames ``(..., 3 + 3 J)`` from the full Lie form; inverse of :func:`expmap_to_lie`.

    Rotation vectors come back with angles in [0, pi]."""
    x = lie_params
    _check(x, (skeleton.num_joints, 6), "Lie parameters", skeleton)
    E = lie.se3_exp_torch(x)
    C = _const(skeleton, "align", x)
    parent_C = C[[max(p, 0) for p in skeleton.parents]]
    parent_C[0] = torch.eye(3, dtype=x.dtype)
    L = parent_C @ E[..., :3, :3] @ C.transpose(-1, -2)
    r = lie.so3_log_torch(L.transpose(-1, -2))
    root = E[..., 0, :3, 3] - _const(skeleton, "offsets", x)[0]
    out = torch.cat([root, r.reshape(*r.shape[:-2], -1)], dim=-1)
    return out


def _log_frames(R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    omega = lie.so3_log_torch(R)
    nu = (lie.so3_left_jacobian_inverse_torch(omega) @ t[..., None])[..., 0]
    return torch.cat([omega, nu], dim=-1)


# ------------------------------------------------------------------ positions entry point


def _minimal_rotation_torch(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Least rotation taking unit vectors ``a`` onto ``b`` (``(..., 3)`` each), as matrices."""
    axis = torch.linalg.cross(a.expand_as(b), b)
    s_sq = (axis * axis).sum(-1)
    c = (a * b).sum(-1)
    # omega = axis * angle / |axis| with angle = atan2(|axis|, c); series where |axis| -> 0.
    factor = torch.where(
        s_sq < 1e-18,
        1 / c.clamp_min(1e-12),
        torch.atan2(torch.sqrt(s_sq.clamp_min(1e-36)), c) / torch.sqrt(s_sq.clamp_min(1e-36)),
    )
    omega = axis * factor[..., None]
    # Opposite vectors: half a turn about an axis perpendicular to a.
    opposite = (s_sq < 1e-18) & (c < 0)
    if bool(opposite.any()):
        ref = torch.tensor([0.0, 0.0, 1.0], dtype=a.dtype)
        if abs(float(a.reshape(-1, 3)[0, 2])) > 0.9:
            ref = torch.tensor([0.0, 1.0, 0.0], dtype=a.dtype)
        perp = ref - (ref * a).sum(-1, keepdim=True) * a
        perp = perp / torch.linalg.vector_norm(perp, dim=-1, keepdim=True)
        omega = torch.where(opposite[..., None], perp.expand_as(omega) * torch.pi, omega)
    return lie.so3_exp_torch(omega)


@lru_cache(maxsize=64)
def _frame_plan(skeleton: Skeleton) -> tuple[tuple[str, tuple[int, ...], np.ndarray], ...]:
    """How each joint's frame is found from positions.

    A joint that can move is fitted to the joints rigidly attached to it: its children, and the
    descendants reached through joints that cannot move (0 DoF), whose rest rotations carry
    them. ``kabsch`` when those span more than one direction, ``minimal`` (least rotation from
    the rest direction) when they lie on one line, ``rest`` when there are none or the joint
    cannot move. Returns ``(how, targets, vectors)`` with the targets' rest positions in the
    joint's frame."""
    bone_t = skeleton.bone_t
    plan = []
    for j in range(skeleton.num_joints):
        if j > 0 and skeleton.dof[j] == 0:
            plan.append(("rest", (), np.zeros((0, 3))))
            continue
        targets, vectors = [], []
        stack = [(c, bone_t[c].copy()) for c in skeleton.children[j]]
        while stack:
            k, offset = stack.pop(0)
            if np.linalg.norm(offset) > 1e-9:
                targets.append(k)
                vectors.append(offset)
            if skeleton.dof[k] == 0:
                # k is welded at its rest rotation: its children hang rigidly from j too.
                frame = rest_frame(skeleton, j, k)
                stack.extend((c, offset + frame @ bone_t[c]) for c in skeleton.children[k])
        if not targets:
            plan.append(("rest", (), np.zeros((0, 3))))
            continue
        vectors = np.array(vectors)
        dirs = vectors / np.linalg.norm(vectors, axis=1, keepdims=True)
        if len(targets) > 1 and np.linalg.svd(dirs, compute_uv=False)[1] > 1e-6:
            plan.append(("kabsch", tuple(targets), vectors))
        else:
            axis = skeleton.axis_child[j]
            first = targets.index(axis) if axis in targets else 0
            plan.append(("minimal", (targets[first],), vectors[first : first + 1]))
    return tuple(plan)


def rest_frame(skeleton: Skeleton, ancestor: int, joint: int) -> np.ndarray:
    """Rotation of ``joint``'s frame in ``ancestor``'s when every joint between them (``joint``
    included) is at its rest rotation."""
    R = np.eye(3)
    k = joint
    while k != ancestor:
        R = skeleton.rest_rotation[k] @ R
        k = skeleton.parents[k]
    return R


def _kabsch(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Rotation ``R`` minimising ``sum_k |R a_k - b_k|^2``; ``a (K, 3)``, ``b (..., K, 3)``."""
    H = a.transpose(-1, -2) @ b  # sum_k a_k b_k^T
    U, _, Vh = torch.linalg.svd(H)
    V = Vh.transpose(-1, -2)
    d = torch.sign(torch.linalg.det(V @ U.transpose(-1, -2)))
    D = torch.ones(*d.shape, 3, dtype=a.dtype)
    D[..., 2] = d
    return (V * D[..., None, :]) @ U.transpose(-1, -2)


def _upright_frame_torch(v: torch.Tensor, up: torch.Tensor) -> torch.Tensor:
    """Columns ``v``, ``w``, ``v x w`` with ``w`` the unit vector along ``up x v``: the frame
    of unit vectors ``v`` with no roll about them relative to ``up``."""
    w = torch.linalg.cross(up.expand_as(v), v)
    w = w / torch.linalg.vector_norm(w, dim=-1, keepdim=True).clamp_min(1e-12)
    return torch.stack([v, w, torch.linalg.cross(v, w)], dim=-1)


def _upright_rotation_torch(a: torch.Tensor, b: torch.Tensor, up: torch.Tensor) -> torch.Tensor:
    """The rotation taking unit vector ``a`` onto unit vectors ``b`` (``(..., 3)``) and the
    world's z axis, as seen across ``a``, onto ``up`` as seen across ``b`` (yaw and pitch about
    ``up``, no roll)."""
    z = torch.zeros_like(up)
    z[2] = 1.0
    rest = _upright_frame_torch(a.expand_as(b), z)
    return _upright_frame_torch(b, up) @ rest.transpose(-1, -2)


def floor_normal(positions: np.ndarray, skeleton: Skeleton) -> np.ndarray | None:
    """The unit normal (towards +z) of the plane the root's bone keeps closest to over a
    sequence ``(T, J, 3)``, for a root whose frame one bone sets; ``None`` otherwise. A camera
    tilted against the floor tilts that plane: measured over a whole recording, it gives the
    root's roll the floor as its reference whatever the camera's pose."""
    how, kids, _ = _frame_plan(skeleton)[0]
    x = np.asarray(positions, dtype=np.float64)
    if how != "minimal" or x.ndim != 3 or len(x) < 3:
        return None
    d = x[:, kids[0]] - x[:, 0]
    d = d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-300)
    normal = np.linalg.svd(d, full_matrices=False)[2][-1]
    return normal if normal[2] >= 0 else -normal


@numpy_api
def positions_to_lie(positions: Array, skeleton: Skeleton, up: np.ndarray | None = None) -> Array:
    """Full Lie form ``(..., J, 6)`` from joint positions ``(..., J, 3)``.

    Exact inverse of :func:`lie_to_positions` for positions that fit the skeleton (twists that
    positions cannot show are set to their rest value); bone lengths are the skeleton's.

    A root whose frame one bone sets (the fish and mouse chains) cannot show its roll about
    that bone either. The least rotation from the rest direction leaves the roll at rest, but
    it flips by up to pi in one frame whenever the bone passes the direction opposite its rest
    one (every time an animal's heading passes pi), turning every bone's parameters with it.
    Given ``up`` (e.g. :func:`floor_normal`; what :attr:`Motion.lie` passes), the roll is held
    level with it instead (yaw and pitch about ``up``, no roll), which is continuous unless the
    bone points along ``up``: the tracks' cameras look down at animals moving across the image
    (the mouse's first bone comes within 23 deg of the world's z axis when rearing, the fish's
    within 57 deg)."""
    x = positions
    _check(x, (skeleton.num_joints, 3), "joint positions", skeleton)
    bone_t = _const(skeleton, "bone_t", x)
    rest = _const(skeleton, "rest_rotation", x)
    world = torch.eye(3, dtype=x.dtype).expand(*x.shape[:-2], 3, 3)
    upward = None if up is None else torch.as_tensor(np.asarray(up), dtype=x.dtype)
    frames: list[torch.Tensor] = []
    relative: list[torch.Tensor] = []
    for j, (how, kids, vectors) in enumerate(_frame_plan(skeleton)):
        parent = frames[skeleton.parents[j]] if j > 0 else world
        if how == "rest":
            R = rest[j].expand_as(parent)
        else:
            d = x[..., list(kids), :] - x[..., j : j + 1, :]
            d = d / torch.linalg.vector_norm(d, dim=-1, keepdim=True).clamp_min(1e-300)
            d = (parent.transpose(-1, -2)[..., None, :, :] @ d[..., None])[..., 0]
            a = torch.as_tensor(vectors, dtype=x.dtype)
            a = a / torch.linalg.vector_norm(a, dim=-1, keepdim=True)
            if how == "kabsch":
                R = _kabsch(a, d)
            elif j == 0 and upward is not None:
                R = _upright_rotation_torch(rest[j] @ a[0], d[..., 0, :], upward) @ rest[j]
            else:
                u = rest[j] @ a[0]
                R = _minimal_rotation_torch(u, d[..., 0, :]) @ rest[j]
        relative.append(R)
        frames.append(parent @ R)
    R = torch.stack(relative, dim=-3)
    t = bone_t.expand(*x.shape[:-2], skeleton.num_joints, 3).clone()
    t[..., 0, :] = x[..., 0, :]
    return _log_frames(R, t)


# ------------------------------------------------------------------ free parameters


@lru_cache(maxsize=64)
def _free_index(skeleton: Skeleton) -> np.ndarray:
    return np.flatnonzero(skeleton.dof_mask.reshape(-1))


@lru_cache(maxsize=64)
def rest_omega(skeleton: Skeleton) -> np.ndarray:
    """``(J, 3)`` each joint's rest rotation vector (the root's: zero), the constant of the
    rotations a joint does not free."""
    omega = lie.so3_log(np.asarray(skeleton.rest_rotation))
    omega[0] = 0.0
    return omega


def rotation_channels(skeleton: Skeleton) -> np.ndarray:
    """Indices, in the free vector, of the joint rotations: every free number but the root's six."""
    joint = np.nonzero(skeleton.dof_mask)[0]  # the joint of each free number, in vector order
    return np.flatnonzero(joint > 0)


def dof_mask(skeleton: Skeleton) -> np.ndarray:
    """``(J, 6)`` booleans: the free numbers of the full Lie form (see ``Skeleton.dof_mask``)."""
    return skeleton.dof_mask


@numpy_api
def pack(lie_params: Array, skeleton: Skeleton) -> Array:
    """The free vector ``(..., num_free)`` the models see, from the full form ``(..., J, 6)``."""
    x = lie_params
    _check(x, (skeleton.num_joints, 6), "Lie parameters", skeleton)
    idx = torch.as_tensor(_free_index(skeleton))
    return x.reshape(*x.shape[:-2], -1)[..., idx]


@numpy_api
def unpack(free: Array, skeleton: Skeleton) -> Array:
    """Full Lie form ``(..., J, 6)`` from free parameters; constants filled in.

    Constants: the rest rotation of 0-DoF joints, a zero twist for 2-DoF bones, and every
    non-root ``nu_j = V(omega_j)^-1 t_j`` so that each bone keeps its length whatever the free
    numbers are."""
    x = free
    _check(x, (skeleton.num_free,), "free Lie parameters", skeleton)
    J = skeleton.num_joints
    full = torch.zeros(*x.shape[:-1], J * 6, dtype=x.dtype, device=x.device)
    rest = torch.as_tensor(rest_omega(skeleton), dtype=x.dtype)
    base = torch.cat([rest, torch.zeros_like(rest)], dim=-1).reshape(-1)
    fixed = torch.as_tensor(~skeleton.dof_mask.reshape(-1))
    full = full + base * fixed.to(x.dtype)
    full = full.index_copy(-1, torch.as_tensor(_free_index(skeleton)), x)
    full = full.reshape(*x.shape[:-1], J, 6)
    omega = full[..., 1:, :3]
    t = _const(skeleton, "bone_t", x)[1:]
    nu = (lie.so3_left_jacobian_inverse_torch(omega) @ t[..., None])[..., 0]
    full = torch.cat([full[..., :1, :], torch.cat([omega, nu], dim=-1)], dim=-2)
    return full


def free_to_positions(free: Array, skeleton: Skeleton) -> Array:
    """Joint positions from the free vector (the models' space): ``unpack`` then eq. (2)."""
    return lie_to_positions(unpack(free, skeleton), skeleton)
