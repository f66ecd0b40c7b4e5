"""Lie-algebra pose parameters of a skeleton: forward kinematics and the free vector, in torch.

The full Lie form of a pose is ``(..., J, 6)``: for each joint the twist ``xi_j = (omega_j, nu_j) =
log(E_j)`` of the transform from its bone frame to its parent's (the world for the root), see
:mod:`forecast.skeleton` for the frames and :mod:`forecast.lie` for the conventions. Forward
kinematics is the paper's eq. (2): ``G_j = G_parent(j) @ exp(xi_j)``, joint ``j`` at the origin of
``G_j``. Models see only the free numbers: :func:`pack` and :func:`unpack` convert between the
full form and the ``skeleton.num_free`` vector.

These are the maps training differentiates, so they are written for torch tensors (computed in
their dtype and on their device); each also takes numpy arrays (computed in float64, returned as
numpy). The maps into the Lie form from recordings (exp-maps, joint positions) and the poses the
simulator drives are :mod:`forecast.poses`, in numpy.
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


def check_shape(x: Array, tail: tuple[int, ...], what: str, skeleton: Skeleton) -> None:
    """Raise :class:`ShapeError` unless ``x`` (numpy or torch) has shape ``(..., *tail)``."""
    if tuple(x.shape[len(x.shape) - len(tail) :]) != tail or len(x.shape) < len(tail):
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
    check_shape(x, (skeleton.num_joints, 6), "Lie parameters", skeleton)
    E = lie.se3_exp_torch(x)
    _, positions = _global_frames(E[..., :3, :3], E[..., :3, 3], skeleton)
    return positions


def _expmap_parts(expmap: torch.Tensor, skeleton: Skeleton) -> tuple[torch.Tensor, torch.Tensor]:
    """Root position and the column-convention local rotations ``exp(-r_j)``."""
    check_shape(expmap, (3 + 3 * skeleton.num_joints,), "exp-map frames", skeleton)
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


# ------------------------------------------------------------------ exp-maps


@numpy_api
def lie_to_expmap(lie_params: Array, skeleton: Skeleton) -> Array:
    """Exp-map frames ``(..., 3 + 3 J)`` from the full Lie form; inverse of
    :func:`forecast.poses.expmap_to_lie`.

    Rotation vectors come back with angles in [0, pi]."""
    x = lie_params
    check_shape(x, (skeleton.num_joints, 6), "Lie parameters", skeleton)
    E = lie.se3_exp_torch(x)
    C = _const(skeleton, "align", x)
    parent_C = C[[max(p, 0) for p in skeleton.parents]]
    parent_C[0] = torch.eye(3, dtype=x.dtype, device=x.device)
    L = parent_C @ E[..., :3, :3] @ C.transpose(-1, -2)
    r = lie.so3_log_torch(L.transpose(-1, -2))
    root = E[..., 0, :3, 3] - _const(skeleton, "offsets", x)[0]
    out = torch.cat([root, r.reshape(*r.shape[:-2], -1)], dim=-1)
    return out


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
    check_shape(x, (skeleton.num_joints, 6), "Lie parameters", skeleton)
    idx = torch.as_tensor(_free_index(skeleton), device=x.device)
    return x.reshape(*x.shape[:-2], -1)[..., idx]


@numpy_api
def unpack(free: Array, skeleton: Skeleton) -> Array:
    """Full Lie form ``(..., J, 6)`` from free parameters; constants filled in.

    Constants: the rest rotation of 0-DoF joints, a zero twist for 2-DoF bones, and every
    non-root ``nu_j = V(omega_j)^-1 t_j`` so that each bone keeps its length whatever the free
    numbers are."""
    x = free
    check_shape(x, (skeleton.num_free,), "free Lie parameters", skeleton)
    J = skeleton.num_joints
    full = torch.zeros(*x.shape[:-1], J * 6, dtype=x.dtype, device=x.device)
    rest = torch.as_tensor(rest_omega(skeleton), dtype=x.dtype, device=x.device)
    base = torch.cat([rest, torch.zeros_like(rest)], dim=-1).reshape(-1)
    fixed = torch.as_tensor(~skeleton.dof_mask.reshape(-1), device=x.device)
    full = full + base * fixed.to(x.dtype)
    full = full.index_copy(-1, torch.as_tensor(_free_index(skeleton), device=x.device), x)
    full = full.reshape(*x.shape[:-1], J, 6)
    omega = full[..., 1:, :3]
    t = _const(skeleton, "bone_t", x)[1:]
    nu = (lie.so3_left_jacobian_inverse_torch(omega) @ t[..., None])[..., 0]
    full = torch.cat([full[..., :1, :], torch.cat([omega, nu], dim=-1)], dim=-2)
    return full


def free_to_positions(free: Array, skeleton: Skeleton) -> Array:
    """Joint positions from the free vector (the models' space): ``unpack`` then eq. (2)."""
    return lie_to_positions(unpack(free, skeleton), skeleton)
