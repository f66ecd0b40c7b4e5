"""Exponential and logarithm maps of SO(3) and SE(3), in numpy (float64) and torch.

Conventions (the same everywhere in hmrsim):

* A rotation is a rotation vector ``omega`` (axis times angle, radians), its matrix acts on column
  vectors: ``x' = R @ x``; ``R = exp(hat(omega))``.
* A rigid transform ``E = [[R, t], [0, 1]]`` maps points of a child frame into its parent frame:
  ``x_parent = R @ x_child + t``. Chains compose left to right from the root:
  ``G_child = G_parent @ E_child``.
* An se(3) vector is ``xi = (omega, nu)`` (rotation first), with ``exp(xi) = [[exp(omega),
  V(omega) @ nu], [0, 1]]`` and ``V(omega) = I + (1 - cos th)/th^2 W + (th - sin th)/th^3 W^2``,
  ``W = hat(omega)``, ``th = |omega|``. The log is the paper's eq. (1): ``omega = log(R)``,
  ``nu = V(omega)^-1 t``.
* Every function is batched over leading dimensions: ``(..., 3)`` vectors, ``(..., 3, 3)``
  matrices, ``(..., 6)`` twists, ``(..., 4, 4)`` transforms.

numpy SO(3) maps build on ``scipy.spatial.transform.Rotation`` (exact at tiny angles and at pi).
The torch versions are written here because they must be differentiable with finite gradients at
``omega = 0``, where every formula in terms of ``|omega|`` has a 0/0: the coefficients are
evaluated as Taylor series in ``th^2`` below a threshold, with the other branch fed a safe value so
that ``torch.where`` never back-propagates a NaN.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial.transform import Rotation

# Below this th^2 the series (accurate to ~1e-17 relative there) replace the closed forms, whose
# cancellation error grows like eps/th^2.
_SMALL_SQ = 1e-6


# hat(omega) flattened row-major is omega @ _HAT: each entry is +-1 times one component, exact.
_HAT = np.zeros((3, 9))
_HAT[[2, 1, 2, 0, 1, 0], [1, 2, 3, 5, 6, 7]] = [-1, 1, 1, -1, -1, 1]


def hat(omega: np.ndarray | torch.Tensor) -> np.ndarray | torch.Tensor:
    """Skew-symmetric matrix ``W`` with ``W @ x = omega x x``; numpy or torch, ``(..., 3, 3)``."""
    if isinstance(omega, torch.Tensor):
        x, y, z = omega[..., 0], omega[..., 1], omega[..., 2]
        zero = x * 0
        rows = [[zero, -z, y], [z, zero, -x], [-y, x, zero]]
        return torch.stack([torch.stack(r, dim=-1) for r in rows], dim=-2)
    omega = np.asarray(omega)
    return (omega @ _HAT).reshape(*omega.shape[:-1], 3, 3)


def so3_exp(omega: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` from rotation vectors ``(..., 3)`` (float64)."""
    omega = np.asarray(omega, dtype=np.float64)
    flat = omega.reshape(-1, 3)
    return Rotation.from_rotvec(flat).as_matrix().reshape(*omega.shape[:-1], 3, 3)


def so3_log(R: np.ndarray) -> np.ndarray:
    """Rotation vectors ``(..., 3)`` with angle in [0, pi] from rotation matrices ``(..., 3, 3)``.

    At exactly pi the axis sign is arbitrary (both vectors are the same rotation)."""
    R = np.asarray(R, dtype=np.float64)
    flat = R.reshape(-1, 3, 3)
    return Rotation.from_matrix(flat).as_rotvec().reshape(*R.shape[:-2], 3)


def _v_coefficients(theta_sq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``b = (1 - cos th)/th^2`` and ``c = (th - sin th)/th^3`` of ``V``."""
    small = theta_sq < _SMALL_SQ
    th = np.sqrt(np.where(small, 1.0, theta_sq))
    b = np.where(small, 0.5 - theta_sq / 24 + theta_sq**2 / 720, (1 - np.cos(th)) / th**2)
    c = np.where(small, 1 / 6 - theta_sq / 120 + theta_sq**2 / 5040, (th - np.sin(th)) / th**3)
    return b, c


def _v_inverse_coefficient(theta_sq: np.ndarray) -> np.ndarray:
    """``d`` in ``V^-1 = I - W/2 + d W^2``: ``d = 1/th^2 - cot(th/2)/(2 th)``.

    Written with ``cot(th/2)`` because ``(1 + cos th)/sin th`` is 0/0 at pi; finite on [0, 2 pi)."""
    small = theta_sq < _SMALL_SQ
    th = np.sqrt(np.where(small, 1.0, theta_sq))
    return np.where(
        small,
        1 / 12 + theta_sq / 720 + theta_sq**2 / 30240,
        1 / th**2 - 1 / (2 * th * np.tan(th / 2)),
    )


def so3_left_jacobian(omega: np.ndarray) -> np.ndarray:
    """``V(omega)``, the matrix that maps ``nu`` to the translation of ``exp(xi)``."""
    omega = np.asarray(omega, dtype=np.float64)
    W = hat(omega)
    b, c = _v_coefficients(np.sum(omega**2, axis=-1))
    return np.eye(3) + b[..., None, None] * W + c[..., None, None] * (W @ W)


def so3_left_jacobian_inverse(omega: np.ndarray) -> np.ndarray:
    """``V(omega)^-1`` in closed form (no matrix inversion)."""
    omega = np.asarray(omega, dtype=np.float64)
    W = hat(omega)
    d = _v_inverse_coefficient(np.sum(omega**2, axis=-1))
    return np.eye(3) - 0.5 * W + d[..., None, None] * (W @ W)


def se3_exp(xi: np.ndarray) -> np.ndarray:
    """Homogeneous transforms ``(..., 4, 4)`` from twists ``(..., 6) = (omega, nu)``."""
    xi = np.asarray(xi, dtype=np.float64)
    omega, nu = xi[..., :3], xi[..., 3:]
    E = np.zeros((*xi.shape[:-1], 4, 4))
    E[..., :3, :3] = so3_exp(omega)
    E[..., :3, 3] = np.einsum("...ij,...j->...i", so3_left_jacobian(omega), nu)
    E[..., 3, 3] = 1.0
    return E


def se3_log(E: np.ndarray) -> np.ndarray:
    """Twists ``(..., 6)`` from transforms ``(..., 4, 4)``: the paper's eq. (1)."""
    E = np.asarray(E, dtype=np.float64)
    omega = so3_log(E[..., :3, :3])
    nu = np.einsum("...ij,...j->...i", so3_left_jacobian_inverse(omega), E[..., :3, 3])
    return np.concatenate([omega, nu], axis=-1)


def minimal_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The rotation of least angle taking unit vector ``a`` onto unit vector ``b`` (``(..., 3)``).

    Its axis is ``a x b`` (perpendicular to ``a``: no twist about ``a``). For opposite vectors the
    axis is the one perpendicular to ``a`` closest to a fixed reference, so the result is defined
    everywhere."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    axis = np.cross(a, b)
    sin = np.linalg.norm(axis, axis=-1)
    cos = np.sum(a * b, axis=-1)
    angle = np.arctan2(sin, cos)
    # Opposite vectors: any axis perpendicular to a; take the component of e_z (or e_y) orthogonal
    # to a so the choice is deterministic.
    ref = np.where(np.abs(a[..., 2:3]) < 0.9, [0.0, 0.0, 1.0], [0.0, 1.0, 0.0])
    fallback = ref - np.sum(ref * a, axis=-1, keepdims=True) * a
    degenerate = (sin < 1e-12)[..., None]
    unit = np.where(degenerate, fallback, axis)
    unit = unit / np.linalg.norm(unit, axis=-1, keepdims=True)
    return so3_exp(unit * angle[..., None])


# --------------------------------------------------------------------------- torch


def _series_or_closed(theta_sq: torch.Tensor, series, closed) -> torch.Tensor:
    """``series(th^2)`` below the threshold, ``closed(th)`` above, NaN-free in both passes."""
    small = theta_sq < _SMALL_SQ
    safe = torch.where(small, torch.ones_like(theta_sq), theta_sq)
    return torch.where(small, series(theta_sq), closed(torch.sqrt(safe)))


def so3_exp_torch(omega: torch.Tensor) -> torch.Tensor:
    """Differentiable Rodrigues formula; finite gradients everywhere, including ``omega = 0``."""
    theta_sq = (omega * omega).sum(-1)
    a = _series_or_closed(
        theta_sq, lambda s: 1 - s / 6 + s * s / 120, lambda th: torch.sin(th) / th
    )
    b = _series_or_closed(
        theta_sq, lambda s: 0.5 - s / 24 + s * s / 720, lambda th: (1 - torch.cos(th)) / th**2
    )
    W = hat(omega)
    eye = torch.eye(3, dtype=omega.dtype, device=omega.device)
    return eye + a[..., None, None] * W + b[..., None, None] * (W @ W)


def so3_log_torch(R: torch.Tensor) -> torch.Tensor:
    """Rotation vectors from matrices via a unit quaternion (robust at 0 and at pi).

    The quaternion is read from the largest of its four squared components (Shepperd's method),
    so no branch divides by a small number; the angle is ``2 atan2(|v|, w)`` with ``w >= 0``."""
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    trace = m00 + m11 + m22
    # 4 q_k^2 for k = w, x, y, z.
    candidates = torch.stack(
        [1 + trace, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], dim=-1
    )
    best = candidates.argmax(-1, keepdim=True)
    s = torch.sqrt(candidates.gather(-1, best).clamp_min(1e-300)).squeeze(-1)  # 2 |q_best|
    d21, d02, d10 = (
        R[..., 2, 1] - R[..., 1, 2],
        R[..., 0, 2] - R[..., 2, 0],
        R[..., 1, 0] - R[..., 0, 1],
    )
    s01, s02, s12 = (
        R[..., 0, 1] + R[..., 1, 0],
        R[..., 0, 2] + R[..., 2, 0],
        R[..., 1, 2] + R[..., 2, 1],
    )
    # Each row: (w, x, y, z) * 2 s, computed from the branch's own largest component.
    quats = torch.stack(
        [
            torch.stack([s * s, d21, d02, d10], -1),
            torch.stack([d21, s * s, s01, s02], -1),
            torch.stack([d02, s01, s * s, s12], -1),
            torch.stack([d10, s02, s12, s * s], -1),
        ],
        dim=-2,
    )
    q = quats.gather(-2, best[..., None].expand(*best.shape[:-1], 1, 4)).squeeze(-2)
    q = q / torch.linalg.vector_norm(q, dim=-1, keepdim=True)
    q = torch.where(q[..., :1] < 0, -q, q)
    w, v = q[..., 0], q[..., 1:]
    sin_half_sq = (v * v).sum(-1)
    # omega = v * (2 atan2(|v|, w) / |v|); the factor tends to 2/w as |v| -> 0.
    factor = _series_or_closed(
        sin_half_sq,
        lambda s: 2 / w * (1 - s / (3 * w * w)),
        lambda sv: 2 * torch.atan2(sv, w) / sv,
    )
    return v * factor[..., None]


def so3_left_jacobian_torch(omega: torch.Tensor) -> torch.Tensor:
    """``V(omega)`` in torch, differentiable at 0."""
    theta_sq = (omega * omega).sum(-1)
    b = _series_or_closed(
        theta_sq, lambda s: 0.5 - s / 24 + s * s / 720, lambda th: (1 - torch.cos(th)) / th**2
    )
    c = _series_or_closed(
        theta_sq,
        lambda s: 1 / 6 - s / 120 + s * s / 5040,
        lambda th: (th - torch.sin(th)) / th**3,
    )
    W = hat(omega)
    eye = torch.eye(3, dtype=omega.dtype, device=omega.device)
    return eye + b[..., None, None] * W + c[..., None, None] * (W @ W)


def so3_left_jacobian_inverse_torch(omega: torch.Tensor) -> torch.Tensor:
    """``V(omega)^-1`` in torch, differentiable at 0."""
    theta_sq = (omega * omega).sum(-1)
    d = _series_or_closed(
        theta_sq,
        lambda s: 1 / 12 + s / 720 + s * s / 30240,
        lambda th: 1 / th**2 - 1 / (2 * th * torch.tan(th / 2)),
    )
    W = hat(omega)
    eye = torch.eye(3, dtype=omega.dtype, device=omega.device)
    return eye - 0.5 * W + d[..., None, None] * (W @ W)


def se3_exp_torch(xi: torch.Tensor) -> torch.Tensor:
    """Transforms ``(..., 4, 4)`` from twists ``(..., 6)``; differentiable."""
    omega, nu = xi[..., :3], xi[..., 3:]
    R = so3_exp_torch(omega)
    t = (so3_left_jacobian_torch(omega) @ nu[..., None])[..., 0]
    top = torch.cat([R, t[..., None]], dim=-1)
    bottom = torch.zeros(*xi.shape[:-1], 1, 4, dtype=xi.dtype, device=xi.device)
    bottom[..., 0, 3] = 1
    return torch.cat([top, bottom], dim=-2)


def se3_log_torch(E: torch.Tensor) -> torch.Tensor:
    """Twists ``(..., 6)`` from transforms ``(..., 4, 4)``."""
    omega = so3_log_torch(E[..., :3, :3])
    nu = (so3_left_jacobian_inverse_torch(omega) @ E[..., :3, 3:4])[..., 0]
    return torch.cat([omega, nu], dim=-1)
