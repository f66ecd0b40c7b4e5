"""A forecast's world root: where the body goes and which way it faces over the horizon.

The pose models see the root relative to the last observed frame (:mod:`forecast.rootframe`);
what they predict of its travel is not trained to hold over long horizons, and without a world
root the simulator cannot score ground contact, floating or foot skating. So the root's ground
track and heading are forecast separately, by a kinematic extrapolation:

``body_frame`` (the default)
    The root's mean horizontal velocity and yaw rate (about the vertical) over the last
    :data:`FIT_SECONDS` of the observation. The velocity is held in the *body's* frame: it turns
    with the heading, which turns at the yaw rate, so a body walking a curve keeps walking it.
    Both decay as ``exp(-t / tau)`` (:func:`decay_for`: 4 s for skeletons that stand, the
    humans, 1 s for the animals): a forecast cannot know how long a walk lasts, and an undamped
    velocity carries a 50 s forecast a long way off when the walk had ended (the comparison in
    the README picked ``tau``). A mean speed below :data:`MIN_SPEED` skeleton sizes per second
    is taken for sway and the root is held.
``constant_velocity``
    The same mean velocity held in the world frame, heading held (a straight line for ever).
``hold``
    The root stays where it was last seen, heading held.
``model``
    The forecaster's own predicted root (its relative root composed with the last observed
    frame), unchanged.

Only the horizontal travel and the heading are extrapolated: the root's tilt and roll come from the
pose forecast, which knows whether the body crouches or leans. So does the height of an animal's
root (a fish swims in three dimensions, a mouse rears). A body that stands (the humans,
:func:`stands`) is instead kept on the floor of its observation (:func:`grounded`): a pose
forecast's own height is its root-relative vertical travel, and composed over the re-anchored chunks
of a long forecast it drifts (the long-term walking HMR's lowest point sank up to a body size below
the floor within 50 s of the shipped walk, with the projection in the loop). So where a forecast
frame's lowest joint, averaged over about a stride (:data:`GROUND_SECONDS`), leaves the heights the
observed frames' lowest joint took, the frame is raised or lowered back to their edge; elsewhere,
and within a stride, the height is the forecast's own (a held pose and the real future are left as
they are). A grounded forecast cannot jump or climb, and its floating and ground penetration judge
only its strides; foot skating stays a test of the root's travel against the feet. The vertical is
``up`` (:func:`up_axis`): +y for human skeletons (their data are y-up), +z for the animal tracks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import uniform_filter1d

from forecast import kinematics, lie
from forecast.errors import UserError
from forecast.skeleton import Skeleton

METHODS = ("body_frame", "constant_velocity", "hold", "model")
DEFAULT = "body_frame"
# Chosen on the training recordings (README, "Anticipation"): a window most of a gait
# cycle long (shorter follows the sway of each step), a speed below which the mean velocity is
# sway on the spot, not travel, and the decay: people walk on steadily (4 s did as well as no
# decay on the CMU training files up to 10 s), mice and fish dart and stop (1 s was best).
FIT_SECONDS = 0.8
MIN_SPEED = 0.2  # skeleton sizes per second
DECAY_SECONDS = 1.0
DECAY_SECONDS_STANDING = 4.0
# A standing body's lowest joint, averaged over this long (about a stride), stays within the
# heights it took over the observation (grounded).
GROUND_SECONDS = 1.0


@dataclass(frozen=True)
class RootTrack:
    """A root trajectory ``positions (T, 3)`` with the heading change ``yaw (T,)`` (radians,
    about ``up``) of each frame from the last observed one."""

    positions: np.ndarray
    yaw: np.ndarray
    up: np.ndarray


def check_method(method: str) -> str:
    """``method`` if it is one of :data:`METHODS`, else a :class:`UserError` listing them."""
    if method not in METHODS:
        raise UserError(f"trajectory {method!r}: unknown; choose one of {', '.join(METHODS)}")
    return method


def up_axis(skeleton: Skeleton) -> np.ndarray:
    """The vertical: +y where the rest pose stands along y (the human skeletons, whose data are
    y-up), else +z (the animal tracks' cameras look down on the floor or tank: the simulator's
    vertical for them, fitted to their reference tracks, is 1.3 degrees from +z for the mouse,
    8.5 for the fish). A floor fitted to a two-second observation is worse: a mouse's spine
    leaves its plane (40 degrees off on the shipped extract)."""
    rest = kinematics.expmap_to_positions(np.zeros(3 + 3 * skeleton.num_joints), skeleton)
    if np.ptp(rest[:, 1]) >= 0.5 * skeleton.size:
        return np.array([0.0, 1.0, 0.0])
    return np.array([0.0, 0.0, 1.0])


def stands(skeleton: Skeleton) -> bool:
    """Whether the skeleton's rest pose stands along +y (the humans)."""
    return bool(up_axis(skeleton)[1] == 1.0)


def decay_for(skeleton: Skeleton) -> float:
    """The ``body_frame`` decay time constant (seconds) for a skeleton (module docstring)."""
    return DECAY_SECONDS_STANDING if stands(skeleton) else DECAY_SECONDS


def root_transforms(frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World rotations ``(T, 3, 3)`` and positions ``(T, 3)`` of the root in free vectors."""
    E = lie.se3_exp(np.asarray(frames, dtype=np.float64)[:, :6])
    return E[:, :3, :3], E[:, :3, 3]


def _about(up: np.ndarray, angle: np.ndarray) -> np.ndarray:
    return lie.so3_exp(np.asarray(angle, dtype=np.float64)[..., None] * up)


def yaw_steps(R: np.ndarray, up: np.ndarray) -> np.ndarray:
    """``(T - 1,)`` heading change of each frame from the one before (the world-frame
    increment's rotation about ``up``)."""
    inc = R[1:] @ np.swapaxes(R[:-1], -1, -2)
    return lie.so3_log(inc) @ up


def extrapolate(
    observed: np.ndarray,
    horizon: int,
    fps: float,
    up: np.ndarray,
    method: str = DEFAULT,
    *,
    fit_seconds: float = FIT_SECONDS,
    decay_seconds: float = DECAY_SECONDS,
    min_speed: float = MIN_SPEED,
    size: float | None = None,
) -> RootTrack:
    """The root over ``horizon`` frames after ``observed`` free vectors ``(T_obs, D)`` (the
    root's twist first), by ``method`` (module docstring; not ``model``); ``size``: the
    skeleton's, for the speed below which the root is held (none without it)."""
    check_method(method)
    if method == "model":
        raise UserError("trajectory 'model' is the forecaster's own root; nothing to extrapolate")
    R, p = root_transforms(observed)
    up = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    k = int(min(len(p) - 1, max(1, round(fit_seconds * fps))))
    steps = np.arange(1, horizon + 1)
    if method == "hold" or k < 1:
        return RootTrack(np.repeat(p[-1:], horizon, 0), np.zeros(horizon), up)
    velocity = (p[-1] - p[-1 - k]) / k  # per frame
    velocity = velocity - (velocity @ up) * up
    if method == "constant_velocity":
        return RootTrack(p[-1] + steps[:, None] * velocity, np.zeros(horizon), up)
    if size is not None and np.linalg.norm(velocity) * fps < min_speed * size:
        # Below this the mean velocity is a body's sway on the spot, not travel.
        return RootTrack(np.repeat(p[-1:], horizon, 0), np.zeros(horizon), up)
    rate = float(yaw_steps(R[-1 - k :], up).mean())
    # The mean velocity is the chord's, which points the way the body faced mid-window: turned
    # on by half the window's turn, it is the velocity at the last observed heading.
    velocity = _about(up, np.array(rate * k / 2)) @ velocity
    # Frame n's decay and the integrals of the decayed rate: sum_{i<=n} exp(-i / (tau fps)).
    weight = np.exp(-steps / (decay_seconds * fps)) if decay_seconds > 0 else np.ones(horizon)
    yaw = rate * np.cumsum(weight)
    turned = np.einsum("tij,j->ti", _about(up, yaw), velocity)
    return RootTrack(p[-1] + np.cumsum(weight[:, None] * turned, 0), yaw, up)


def observed_speed(observed: np.ndarray, fps: float, up: np.ndarray,
                   fit_seconds: float = FIT_SECONDS) -> float:  # fmt: skip
    """The root's mean horizontal speed (units per second) over the end of ``observed``, as
    :func:`extrapolate` measures it."""
    _, p = root_transforms(observed)
    k = int(min(len(p) - 1, max(1, round(fit_seconds * fps))))
    if k < 1:
        return 0.0
    v = (p[-1] - p[-1 - k]) / k
    return float(np.linalg.norm(v - (v @ up) * up) * fps)


def apply(predicted: np.ndarray, observed: np.ndarray, track: RootTrack) -> np.ndarray:
    """``predicted`` free vectors with their root moved onto ``track``: its horizontal position
    the track's, its height the forecast's own; its heading turned to the last observed
    heading plus the track's change, the forecast's tilt and roll kept."""
    R_obs, _ = root_transforms(observed[-1:])
    R, p = root_transforms(predicted)
    up = track.up
    # The forecast's own heading change, read off its increments, is replaced by the track's.
    own = np.concatenate([[0.0], np.cumsum(yaw_steps(np.concatenate([R_obs, R]), up))])[1:]
    R_new = _about(up, track.yaw - own) @ R
    p_new = track.positions - np.outer(track.positions @ up, up) + np.outer(p @ up, up)
    return _with_root(predicted, R_new, p_new)


def lowest_heights(free: np.ndarray, skeleton: Skeleton, up: np.ndarray) -> np.ndarray:
    """``(T,)`` the height along ``up`` of each frame's lowest joint."""
    return (kinematics.free_to_positions(np.asarray(free, np.float64), skeleton) @ up).min(axis=1)


def ground_offsets(observed_lowest: np.ndarray, lowest: np.ndarray, fps: float) -> np.ndarray:
    """``(T,)`` what to add to each forecast frame's height so that its lowest joint's height,
    averaged over :data:`GROUND_SECONDS` about the frame, stays within the heights the observed
    frames' lowest joint took: zero while it does (a held pose, real motion), the drift beyond
    them otherwise; the forecast's own rise and fall within a stride stays."""
    size = max(1, int(round(GROUND_SECONDS * fps)))
    stride = uniform_filter1d(lowest, size, mode="nearest")
    return np.clip(stride, observed_lowest.min(), observed_lowest.max()) - stride


def grounded(
    predicted: np.ndarray, observed: np.ndarray, skeleton: Skeleton, up: np.ndarray, fps: float
) -> np.ndarray:
    """``predicted`` free vectors with each frame's root moved along ``up`` by
    :func:`ground_offsets` (module docstring)."""
    offsets = ground_offsets(
        lowest_heights(observed, skeleton, up), lowest_heights(predicted, skeleton, up), fps
    )
    R, p = root_transforms(predicted)
    p = p + np.outer(offsets, up)
    return _with_root(predicted, R, p)


def _with_root(frames: np.ndarray, R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``frames`` with their root twists replaced by rotations ``R (T, 3, 3)`` and positions
    ``p (T, 3)`` (the inverse of :func:`root_transforms`)."""
    E = np.zeros((len(p), 4, 4))
    E[:, :3, :3], E[:, :3, 3], E[:, 3, 3] = R, p, 1.0
    out = np.array(frames, dtype=np.float64)
    out[:, :6] = lie.se3_log(E)
    return out


def world_root(observed: np.ndarray, predicted: np.ndarray) -> np.ndarray:
    """``(T_obs + T, 3)`` the root positions of observed and predicted free vectors, the
    Rollout's ``root``."""
    return root_transforms(np.concatenate([observed, predicted]))[1]


def position_error(track: np.ndarray, truth: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Per frame, the horizontal distance ``(T,)`` between two root paths ``(T, 3)``."""
    d = np.asarray(track) - np.asarray(truth)
    return np.linalg.norm(d - np.outer(d @ up, up), axis=-1)
