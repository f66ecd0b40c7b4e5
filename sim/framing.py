"""Where a video's panels go and how each panel's camera frames its own body.

:func:`grid` splits the frame into equal panels (each a title bar over a viewport) above the
score strip. :func:`follow` gives every panel a camera that follows its body: one viewing
direction and one distance for all panels (so bodies of one species share their scale), fitted
to the whole rollout; the target a smoothed centre of the body, held as close to the body's own
centre as it must be for every outline point to stay in view, so that they do by
construction. :func:`project` is the same pinhole the renderer uses, for checks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

FOVY_DEG = 40.0
# Fraction of the half-view the body may use: a margin so that round geoms around the outline
# points stay inside too.
FILL = 0.93
SLACK = 1.08  # the distance, over the least that frames every body about its own centre


@dataclass(frozen=True)
class Grid:
    """``cols x rows`` panels of ``width x height`` pixels (a title bar of ``title`` pixels over
    a viewport of ``width x (height - title)``), the first at ``(x0, y0)`` with ``gap`` pixels
    between panels; the score strip is the ``strip`` pixels at the bottom of the frame."""

    cols: int
    rows: int
    width: int
    height: int
    title: int
    gap: int
    x0: int
    y0: int
    strip: int

    @property
    def viewport(self) -> tuple[int, int]:
        return self.width, self.height - self.title

    def origin(self, i: int) -> tuple[int, int]:
        """Top-left pixel of panel ``i`` (row-major)."""
        r, c = divmod(i, self.cols)
        return self.x0 + c * (self.width + self.gap), self.y0 + r * (self.height + self.gap)


def grid(n: int, width: int, height: int, title: int, strip: int) -> Grid:
    """The layout of ``n`` panels that gives each viewport the largest 4:3 picture."""
    gap = 2 if min(width, height) >= 200 else 1
    avail = height - strip
    best = None
    for cols in range(1, n + 1):
        rows = math.ceil(n / cols)
        w = (width - gap * (cols - 1)) // cols
        h = (avail - gap * (rows - 1)) // rows
        if w < 8 or h - title < 8:
            continue
        picture = min(w / 4, (h - title) / 3)  # the 4:3 rectangle that fits the viewport
        if best is None or picture > best[0] + 1e-9:
            best = (picture, cols, rows, w, h)
    if best is None:
        raise ValueError(f"too small for {n} panel{'s' * (n != 1)}")
    _, cols, rows, w, h = best
    used_w = cols * w + gap * (cols - 1)
    used_h = rows * h + gap * (rows - 1)
    return Grid(cols, rows, w, h, title, gap, (width - used_w) // 2, (avail - used_h) // 2, strip)


@dataclass(frozen=True)
class Shots:
    """Per panel ``i`` and video frame ``n``: the camera position ``pos[i, n]`` and frame
    ``mat`` (row-major 3x3, columns right, up, back; the same for all), for a viewport of
    ``width x height`` pixels with focal length ``focal`` pixels."""

    pos: np.ndarray  # (F, N, 3)
    mat: np.ndarray  # (9,)
    width: int
    height: int

    @property
    def focal(self) -> float:
        return (self.height / 2) / math.tan(math.radians(FOVY_DEG) / 2)


def axes(up: np.ndarray, heading: np.ndarray, elevation: float, azimuth: float) -> np.ndarray:
    """Camera axes ``(3, 3)``, rows right, up, back: looking against ``heading`` (the bodies
    come towards the camera) turned by ``azimuth`` and tilted down by ``elevation`` degrees."""
    el, az = math.radians(elevation), math.radians(azimuth)
    side = np.cross(heading, up)
    f = -(math.cos(az) * heading + math.sin(az) * side)
    view = math.cos(el) * f - math.sin(el) * up
    x = np.cross(view, up)
    x /= np.linalg.norm(x)
    z = -view / np.linalg.norm(view)
    return np.stack([x, np.cross(z, x), z])


def smooth(x: np.ndarray, sigma: float) -> np.ndarray:
    """Centred Gaussian smoothing along axis 0 (``sigma`` in frames), ends held."""
    if sigma < 0.5 or len(x) < 2:
        return x.copy()
    r = int(math.ceil(3 * sigma))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    k /= k.sum()
    pad = np.concatenate([np.repeat(x[:1], r, 0), x, np.repeat(x[-1:], r, 0)])
    flat = pad.reshape(len(pad), -1)
    out = np.stack([np.convolve(flat[:, c], k, mode="valid") for c in range(flat.shape[1])], -1)
    return out.reshape(x.shape)


def _needed(points: np.ndarray, centre: np.ndarray, R: np.ndarray, tans, pad: float) -> np.ndarray:
    """Per frame, the camera distance from ``centre`` at which every point of ``points
    (T, P, 3)``, grown by ``pad``, is inside the view: a point at ``(a, b)`` across and ``e``
    towards the camera needs ``(|a| + pad) / tan_x + e``."""
    rel = points - centre[:, None]
    a, b, e = rel @ R[0], rel @ R[1], rel @ R[2]
    across = np.maximum((np.abs(a) + pad) / tans[0], (np.abs(b) + pad) / tans[1])
    return (across + e + pad).max(1)


def follow(
    outlines: list[np.ndarray], R: np.ndarray, fps: float, width: int, height: int,
    pad: float, min_distance: float,
) -> Shots:  # fmt: skip
    """Cameras for bodies whose outline points are ``outlines[i] (F, P, 3)`` at each video
    frame (the body's surface at most ``pad`` outside them), looking along ``-R[2]`` (see
    :func:`axes`)."""
    tan_y = math.tan(math.radians(FOVY_DEG) / 2) * FILL
    tans = (tan_y * width / height, tan_y)
    raw = [(p.min(1) + p.max(1)) / 2 for p in outlines]
    need = [_needed(p, c, R, tans, pad) for p, c in zip(outlines, raw, strict=True)]
    # One distance for all: the closest that shows every body about its own centre, and a
    # little more, the room the camera has to move smoothly.
    distance = max(min_distance, SLACK * max(float(n.max()) for n in need))
    pos = []
    for c_raw, n_raw in zip(raw, need, strict=True):
        delta = smooth(c_raw, 0.35 * fps) - c_raw
        # Moving the target by delta raises the needed distance by at most this (the bound of
        # _needed's terms), so scaling delta down to the slack keeps every point in view.
        cost = np.maximum(np.abs(delta @ R[0]) / tans[0], np.abs(delta @ R[1]) / tans[1])
        cost += np.abs(delta @ R[2])
        k = np.clip((distance - n_raw) / np.maximum(cost, 1e-12), 0.0, 1.0)
        pos.append(c_raw + k[:, None] * delta + distance * R[2])
    return Shots(np.stack(pos, 1), R.T.reshape(9).copy(), width, height)


def project(points: np.ndarray, pos: np.ndarray, mat: np.ndarray, focal: float,
            width: int, height: int) -> np.ndarray:  # fmt: skip
    """Pixel coordinates ``(..., 2)`` (x right, y down, origin top-left) of world ``points
    (T, P, 3)`` seen from cameras at ``pos (T, 3)`` with frame ``mat``; points behind the
    camera get NaN."""
    R = mat.reshape(3, 3).T
    rel = points - pos[:, None]
    depth = -(rel @ R[2])
    with np.errstate(divide="ignore", invalid="ignore"):
        u = width / 2 + focal * (rel @ R[0]) / depth
        v = height / 2 - focal * (rel @ R[1]) / depth
    uv = np.stack([u, v], -1)
    uv[depth <= 0] = np.nan
    return uv
