"""Render-only bodies for the animals: a fish and a mouse built around their spine points.

The calibrated models (``models_xml``) give the fish and the mouse a chain of spheres sized for
the plausibility terms; a video needs bodies a person recognises. :func:`add_parts` adds to a
render model (an :class:`mujoco.MjSpec`) one mocap body per part (ellipsoids, spheres,
capsules that collide with nothing), and :meth:`Shape.poses` places every part at every frame
from the joint positions and the vertical alone, so the skeleton's bone frames (whose twist
about the bone the tracks do not define) never turn a fin or an ear.

Joint order, from the data (``../shared/data/animals``): the fish chain runs from the snout
(joint 0, which leads when it swims) to the tail tip; the mouse chain from the tail base to the
nose (the last joint: the highest point, and the one that moves most).

Sizes are fractions of the chain's length ``L``: a fish a tenth as wide as long at its widest,
a fifth as tall, tapering to a narrow peduncle and a forked tail fin; a mouse about a third as
wide as long, a head that narrows to the nose, round ears, and a tail of four fifths of its
body lying on the floor.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from forecast import poses

# Materials: the body takes the panel's colour, accents (fins) a lighter tint of it; eyes
# and the mouse's pink skin keep theirs.
BODY, ACCENT, EYE, SKIN = "hmrsim_body", "hmrsim_accent", "hmrsim_eye", "hmrsim_skin"
MATERIALS = {
    BODY: (0.5, 0.5, 0.5),
    ACCENT: (0.8, 0.8, 0.8),
    EYE: (0.04, 0.04, 0.05),
    SKIN: (0.96, 0.68, 0.72),
}
PREFIX = "hmrsim_part_"

_ELLIPSOID = mujoco.mjtGeom.mjGEOM_ELLIPSOID
_CAPSULE = mujoco.mjtGeom.mjGEOM_CAPSULE


@dataclass(frozen=True)
class Part:
    kind: mujoco.mjtGeom
    size: tuple[float, ...]  # ellipsoid semi-axes (x, y, z); capsule (radius, half-length)
    material: str


@dataclass(frozen=True)
class Placed:
    """Every part's pose at every frame, and the points the camera must keep in view."""

    pos: np.ndarray  # (T, K, 3)
    quat: np.ndarray  # (T, K, 4)
    outline: np.ndarray  # (T, 8 K, 3): the corners of every part's box


@dataclass(frozen=True)
class Shape:
    parts: list[Part]
    place: Callable[[np.ndarray, np.ndarray, float], Placed]

    def poses(self, positions: np.ndarray, up: np.ndarray, floor: float) -> Placed:
        """Parts placed for joint positions ``(T, J, 3)``, ``up`` the unit vertical and
        ``floor`` the floor's height along it."""
        return self.place(np.asarray(positions, dtype=np.float64), up, floor)


def add_parts(spec: mujoco.MjSpec, shape: Shape) -> None:
    """The shape's parts as mocap bodies of ``spec``, and its materials."""
    for name, rgb in MATERIALS.items():
        spec.add_material(name=name, rgba=[*rgb, 1.0], specular=0.12, shininess=0.3)
    for k, part in enumerate(shape.parts):
        body = spec.worldbody.add_body(name=f"{PREFIX}{k}", mocap=True)
        body.add_geom(type=part.kind, size=[*part.size, 0.0][:3], material=part.material,
                      contype=0, conaffinity=0, group=0)  # fmt: skip


# ---------------------------------------------------------------------- geometry


def _unit(v: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(n > 1e-9, v / np.maximum(n, 1e-12), fallback)


def _frames(points: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Per bone of a chain ``(T, J, 3)``: axes ``(T, J-1, 3, 3)`` as columns, x along the bone,
    y level and across it, z the side of the bone towards ``up``."""
    x = _unit(np.diff(points, axis=1), up)
    side = np.cross(up, x)
    any_side = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 1.0, 0.0])
    y = _unit(side, any_side / np.linalg.norm(any_side))
    z = np.cross(x, y)
    return np.stack([x, y, z], axis=-1)


def _along(points: np.ndarray, s: float) -> tuple[np.ndarray, int]:
    """The point at fraction ``s`` of the chain's joints (equal bones: of its length), and the
    bone it lies on."""
    f = s * (points.shape[1] - 1)
    k = min(int(f), points.shape[1] - 2)
    return points[:, k] + (f - k) * (points[:, k + 1] - points[:, k]), k


def _turn(frames: np.ndarray, axis: int, degrees: float) -> np.ndarray:
    """``frames (..., 3, 3)`` (axes as columns) rotated about their own axis ``axis``."""
    c, s = np.cos(np.radians(degrees)), np.sin(np.radians(degrees))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return frames @ R


_CORNERS = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)


def _pack(parts: list[Part], items: list[tuple[np.ndarray, np.ndarray]]) -> Placed:
    """Poses ``items`` (a position and axes per part) as mocap arrays, and the outline: the
    corners of each part's box. A view (a convex frustum) that holds them holds the body."""
    pos = np.stack([p for p, _ in items], axis=1)
    axes = np.stack([f for _, f in items], axis=1)  # (T, K, 3, 3), axes as columns
    half = np.array([p.size if p.kind == _ELLIPSOID else
                     (p.size[0], p.size[0], p.size[1] + p.size[0]) for p in parts])  # fmt: skip
    corners = np.einsum("tkij,kcj->tkci", axes, _CORNERS[None] * half[:, None])
    outline = (pos[:, :, None] + corners).reshape(len(pos), -1, 3)
    return Placed(pos, poses.rotmat_to_quat(axes), outline)


# ---------------------------------------------------------------------- fish

# Width (and height) along the fish, as a fraction of the widest, at fractions of its length.
_FISH_S = (0.0, 0.08, 0.22, 0.40, 0.60, 0.80, 0.90, 1.0)
_FISH_G = (0.55, 0.88, 1.0, 0.93, 0.66, 0.36, 0.26, 0.20)
_FISH_WIDTH, _FISH_HEIGHT = 0.10, 0.19  # at the widest, of the length


def fish(lengths: np.ndarray) -> Shape:
    """A fish on a chain of bones ``lengths`` (joint 0 the snout)."""
    L = float(np.sum(lengths))
    bones = len(lengths)
    parts = []
    for k in range(bones):
        g = float(np.interp((k + 0.5) / bones, _FISH_S, _FISH_G))
        # Each spans three bones: neighbours overlap enough to read as one smooth body.
        parts.append(Part(_ELLIPSOID, (1.5 * lengths[k], _FISH_WIDTH * L * g / 2,
                                       _FISH_HEIGHT * L * g / 2), BODY))  # fmt: skip
    g0 = _FISH_G[1]
    head = (0.08 * L, _FISH_WIDTH * L * g0 / 2, _FISH_HEIGHT * L * g0 / 2)
    parts += [
        Part(_ELLIPSOID, head, BODY),
        Part(_ELLIPSOID, (0.034 * L,) * 3, EYE),
        Part(_ELLIPSOID, (0.034 * L,) * 3, EYE),
        Part(_ELLIPSOID, (0.06 * L, 0.025 * L, 0.005 * L), ACCENT),  # pectoral fins
        Part(_ELLIPSOID, (0.06 * L, 0.025 * L, 0.005 * L), ACCENT),
        Part(_ELLIPSOID, (0.12 * L, 0.008 * L, 0.05 * L), ACCENT),  # dorsal fin
        Part(_ELLIPSOID, (0.13 * L, 0.01 * L, 0.04 * L), ACCENT),  # tail fin, two lobes
        Part(_ELLIPSOID, (0.13 * L, 0.01 * L, 0.04 * L), ACCENT),
    ]

    def place(points: np.ndarray, up: np.ndarray, floor: float) -> Placed:
        F = _frames(points, up)
        mids = (points[:, 1:] + points[:, :-1]) / 2
        items = [(mids[:, k], F[:, k]) for k in range(bones)]
        x0, y0, z0 = F[:, 0, :, 0], F[:, 0, :, 1], F[:, 0, :, 2]  # x0 points tailwards
        snout = points[:, 0]
        items.append((snout + head[0] * x0, F[:, 0]))
        half = _FISH_WIDTH * L * g0 / 2
        for side in (1.0, -1.0):
            eye = snout + 0.065 * L * x0 + side * 0.95 * half * y0 + 0.02 * L * z0
            items.append((eye, F[:, 0]))
        fin_at, k = _along(points, 0.22)
        g = float(np.interp(0.22, _FISH_S, _FISH_G))
        for side in (1.0, -1.0):
            fin = _turn(F[:, k], 2, side * 50.0)  # swept back, out to the side
            pos = fin_at + side * (_FISH_WIDTH * L * g / 2 + 0.05 * L) * F[:, k, :, 1]
            items.append((pos - 0.04 * L * F[:, k, :, 2], fin))
        back, k = _along(points, 0.45)
        g = float(np.interp(0.45, _FISH_S, _FISH_G))
        items.append((back + (_FISH_HEIGHT * L * g / 2 + 0.01 * L) * F[:, k, :, 2], F[:, k]))
        tip, last = points[:, -1], F[:, -1]
        for side in (1.0, -1.0):
            lobe = _turn(last, 1, -side * 30.0)  # a forked fin in the fish's vertical plane
            centre = tip + 0.09 * L * lobe[..., 0]
            items.append((centre, lobe))
        return _pack(parts, items)

    return Shape(parts, place)


# ---------------------------------------------------------------------- mouse

_TAIL_SEGMENTS = 6
_TAIL_LENGTH = 0.8  # of the body
_TAIL_DROOP_DEG = 30.0
_TAIL_BEND_DEG = 14.0  # per segment, to one side: a tail lying in a gentle curve


def mouse(lengths: np.ndarray) -> Shape:
    """A mouse on a chain of bones ``lengths`` (joint 0 the tail base, the last the nose, the
    trunk from the first to the last but one)."""
    L = float(np.sum(lengths))
    head_len = float(lengths[-1])
    rear = float(np.sum(lengths[:-1])) * 2 / 3
    parts = [
        # Two long ellipsoids overlapping along the trunk: it bends, and stays one body.
        Part(_ELLIPSOID, (0.62 * rear, 0.19 * L, 0.155 * L), BODY),  # hips and belly
        Part(_ELLIPSOID, (0.62 * rear, 0.16 * L, 0.14 * L), BODY),  # chest and shoulders
        Part(_ELLIPSOID, (0.45 * head_len, 0.13 * L, 0.105 * L), BODY),  # skull
        Part(_ELLIPSOID, (0.32 * head_len, 0.075 * L, 0.065 * L), BODY),  # snout
        Part(_ELLIPSOID, (0.032 * L,) * 3, SKIN),  # nose
        Part(_ELLIPSOID, (0.018 * L, 0.085 * L, 0.08 * L), SKIN),  # ears
        Part(_ELLIPSOID, (0.018 * L, 0.085 * L, 0.08 * L), SKIN),
        Part(_ELLIPSOID, (0.026 * L,) * 3, EYE),
        Part(_ELLIPSOID, (0.026 * L,) * 3, EYE),
    ]
    seg = _TAIL_LENGTH * L / _TAIL_SEGMENTS
    radii = np.linspace(0.028, 0.012, _TAIL_SEGMENTS) * L
    parts += [Part(_CAPSULE, (float(r), seg / 2), SKIN) for r in radii]

    def place(points: np.ndarray, up: np.ndarray, floor: float) -> Placed:
        F = _frames(points, up)
        n = points.shape[1]
        items = []
        for a, b in ((0, n - 3), (1, n - 2)):  # the trunk (joints 0 .. n-2), overlapping
            ends = np.stack([points[:, a], points[:, b]], 1)
            items.append((ends.mean(1), _frames(ends, up)[:, 0]))
        neck, H = points[:, -2], F[:, -1]
        x, y, z = H[..., 0], H[..., 1], H[..., 2]
        items += [
            (neck + 0.42 * head_len * x, H),
            (neck + 0.78 * head_len * x - 0.01 * L * z, H),
            (points[:, -1], H),
        ]
        for side in (1.0, -1.0):
            pos = neck + 0.3 * head_len * x + side * 0.11 * L * y + 0.13 * L * z
            items.append((pos, _turn(H, 0, side * 25.0)))
        for side in (1.0, -1.0):
            items.append((neck + 0.62 * head_len * x + side * 0.09 * L * y + 0.05 * L * z, H))
        tail = _tail(points[:, 0], -F[:, 0, :, 0], up, floor + radii[0], seg)
        for k in range(_TAIL_SEGMENTS):
            a, b = tail[:, k], tail[:, k + 1]
            axis = _unit(b - a, up)
            across = _unit(np.cross(up, axis), F[:, 0, :, 1])
            items.append(((a + b) / 2, np.stack([across, np.cross(axis, across), axis], -1)))
        return _pack(parts, items)

    return Shape(parts, place)


def _tail(base: np.ndarray, back: np.ndarray, up: np.ndarray, lowest: float, seg: float):
    """Tail points ``(T, n + 1, 3)`` from the tail base: backwards and level, falling at
    ``_TAIL_DROOP_DEG`` to the floor (``lowest``, along ``up``), curving to one side."""
    level = back - np.outer(back @ up, up)
    direction = _unit(level, np.cross(up, [1.0, 0.0, 0.0]))
    side = np.cross(up, direction)
    bend = np.radians(_TAIL_BEND_DEG)
    out = [base]
    point = base
    for k in range(_TAIL_SEGMENTS):
        heading = np.cos(bend * k) * direction + np.sin(bend * k) * side
        drop = np.minimum(seg * np.sin(np.radians(_TAIL_DROOP_DEG)),
                          np.maximum(point @ up - lowest, 0.0))  # fmt: skip
        run = np.sqrt(seg**2 - drop**2)
        point = point + run[:, None] * heading - drop[:, None] * up
        out.append(point)
    return np.stack(out, 1)


def for_species(species: str, lengths: np.ndarray) -> Shape | None:
    """The render-only body of ``species`` (None: the model's own geoms are the body)."""
    chain = np.asarray(lengths, dtype=np.float64)
    if species == "fish":
        return fish(chain)
    if species == "mouse":
        return mouse(chain)
    return None
