"""Exp-maps to rotation matrices and to the Euler angles of the SRNN protocol (Martinez et al.'s
numpy port of Jain et al.'s MATLAB code)."""

from __future__ import annotations

import math

import numpy as np

from forecast.metrics.checks import (
    check_array,
)

#: The ``np.finfo(np.float32).eps`` that Martinez et al.'s ``expmap2rotmat`` adds to the angle
#: before dividing the exp-map by it (``r / (theta + eps)``).
MARTINEZ_EPS: float = float(np.finfo(np.float32).eps)


def expmap_to_rotmat(r: np.ndarray, *, eps: float = 0.0) -> np.ndarray:
    """Rotation matrices of exponential-map (rotation-vector) rotations, batched.

    Definition (Rodrigues' formula, Martinez et al. 2017 ``data_utils.expmap2rotmat``)::

        theta = |r|,  k = r / (theta + eps)
        K = hat(k) = [[0, -k3, k2], [k3, 0, -k1], [-k2, k1, 0]]
        R = I + sin(theta) K + (1 - cos(theta)) K @ K

    With the default ``eps = 0`` the axis is exactly unit and ``R`` is the exact rotation
    (``scipy.spatial.transform.Rotation.from_rotvec``); ``r = 0`` gives ``I``. The reference code
    uses ``eps = np.finfo(np.float32).eps`` (:data:`MARTINEZ_EPS`), which changes ``R`` by at most
    about 1.2e-7 (absolute); pass ``eps=MARTINEZ_EPS`` to reproduce it bit for bit.

    Args:
        r: exp-maps, shape ``(..., 3)``, radians.
        eps: added to ``theta`` before normalising the axis (``>= 0``).

    Returns:
        ``(..., 3, 3)`` matrices acting on column vectors.
    """
    r = check_array("r", r, last=(3,), min_ndim=1)
    if not (math.isfinite(eps) and eps >= 0.0):
        raise ValueError(f"eps: must be a finite number >= 0, got {eps}")
    theta = np.linalg.norm(r, axis=-1)
    denom = theta + eps
    safe = np.where(denom > 0.0, denom, 1.0)
    k = np.where((denom > 0.0)[..., None], r / safe[..., None], 0.0)
    zero = np.zeros_like(theta)
    K = np.stack(
        [
            np.stack([zero, -k[..., 2], k[..., 1]], axis=-1),
            np.stack([k[..., 2], zero, -k[..., 0]], axis=-1),
            np.stack([-k[..., 1], k[..., 0], zero], axis=-1),
        ],
        axis=-2,
    )
    s = np.sin(theta)[..., None, None]
    c = (1.0 - np.cos(theta))[..., None, None]
    return np.eye(3) + s * K + c * (K @ K)


def rotmat_to_euler_srnn(R: np.ndarray) -> np.ndarray:
    """Euler angles ``[E1, E2, E3]`` of rotation matrices in the SRNN convention, batched.

    Definition (Martinez et al. 2017 ``data_utils.rotmat2euler``, from the S-RNN MATLAB code)::

        if R[0,2] == 1 or R[0,2] == -1:            # gimbal lock
            E3 = 0;  dlta = atan2(R[0,1], R[0,2])
            R[0,2] == -1:  E2 = +pi/2, E1 = E3 + dlta
            R[0,2] == +1:  E2 = -pi/2, E1 = -E3 + dlta
        else:
            E2 = -asin(R[0,2])
            E1 = atan2(R[1,2] / cos E2, R[2,2] / cos E2)
            E3 = atan2(R[0,1] / cos E2, R[0,0] / cos E2)

    Away from gimbal lock this inverts ``R = Rx(-E1) @ Ry(-E2) @ Rz(-E3)``, i.e.
    ``R.T = Rz(E3) @ Ry(E2) @ Rx(E1)`` (``Rotation.from_euler("XYZ", [-E1, -E2, -E3])``), with
    ``E2`` in ``(-pi/2, pi/2)`` and ``E1, E3`` in ``(-pi, pi]``.

    Copied as published, including two properties worth knowing: the gimbal branch is taken only
    on exact equality, and there ``dlta`` reads ``R[0,1]``, which is 0 for every rotation with
    ``R[0,2] = +-1``, so ``E1`` is 0 or +-pi whatever the rotation (the angles then do not rebuild
    ``R``). One deliberate deviation: ``R[0,2]`` is clipped to ``[-1, 1]`` first, so a value
    that rounding pushed past +-1 (where the reference returns NaN from ``asin``) takes the gimbal
    branch.

    Args:
        R: rotation matrices, shape ``(..., 3, 3)``.

    Returns:
        ``(..., 3)`` angles ``[E1, E2, E3]`` in radians.
    """
    R = check_array("R", R, last=(3, 3), min_ndim=2)
    r02 = np.clip(R[..., 0, 2], -1.0, 1.0)
    lock_neg = r02 == -1.0
    lock_pos = r02 == 1.0
    lock = lock_neg | lock_pos

    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        e2 = -np.arcsin(r02)
        c2 = np.cos(e2)
        e1 = np.arctan2(R[..., 1, 2] / c2, R[..., 2, 2] / c2)
        e3 = np.arctan2(R[..., 0, 1] / c2, R[..., 0, 0] / c2)

    dlta = np.arctan2(R[..., 0, 1], r02)
    e3 = np.where(lock, 0.0, e3)
    e2 = np.where(lock_neg, np.pi / 2, np.where(lock_pos, -np.pi / 2, e2))
    e1 = np.where(lock, 0.0 + dlta, e1)  # E3 + dlta and -E3 + dlta with E3 = 0
    return np.stack([e1, e2, e3], axis=-1)


def expmap_frames_to_euler(frames: np.ndarray, *, eps: float = MARTINEZ_EPS) -> np.ndarray:
    """Convert exp-map frames ``(..., 3 + 3J)`` to SRNN Euler channels, root channels zeroed.

    Every joint's exp-map triplet (channels ``3 + 3j .. 5 + 3j``) goes through
    :func:`expmap_to_rotmat` (with the reference's ``eps`` by default) and
    :func:`rotmat_to_euler_srnn`; then the global translation and root rotation (the first 6
    channels) are set to 0, as in Martinez et al. 2017 ``translate.py`` and Gopalakrishnan et al.
    2019 ``metrics.py`` (S-RNN issue #6: the global translation and rotation are not evaluated).

    Args:
        frames: unnormalised frames, shape ``(..., 3 + 3J)`` with ``J >= 1`` (H3.6M: 99, CMU: 117).
        eps: passed to :func:`expmap_to_rotmat`.

    Returns:
        Array of the same shape: zeros in channels 0..5, Euler angles ``[E1, E2, E3]`` per joint.
    """
    frames = check_array("frames", frames, min_ndim=1)
    d = frames.shape[-1]
    if d < 6 or (d - 3) % 3 != 0:
        raise ValueError(
            f"frames: last dimension must be 3 + 3*J with J >= 1 (root position then exp-maps), "
            f"got {d}"
        )
    joints = frames[..., 3:].reshape(*frames.shape[:-1], (d - 3) // 3, 3)
    euler = rotmat_to_euler_srnn(expmap_to_rotmat(joints, eps=eps))
    out = np.empty_like(frames)
    out[..., :3] = 0.0
    out[..., 3:] = euler.reshape(*frames.shape[:-1], d - 3)
    out[..., 3:6] = 0.0
    return out
