"""The render model and the cameras of a video's panels.

:func:`build` makes one MuJoCo model for every panel (panels are rendered one after the other):
the skeleton's calibrated model (:func:`sim.mjcf.model_xml`) edited with MjSpec, never changed on
disk: a camera we place ourselves, materials recoloured per panel, the render-only fish and
mouse bodies of :mod:`sim.shapes` (the calibrated geoms then hidden), and a floor of a few large
quads (its lighting is directional, so MuJoCo's fine grid buys nothing) under everything the
bodies reach; the sky and round geoms at the resolution a software rasteriser affords. The
panels' cameras come from :func:`sim.framing.follow`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from forecast import poses
from forecast.errors import UserError
from forecast.skeleton import Skeleton
from sim import drive, framing, mjcf, shapes

# A neutral slate floor: every body colour stands out on it, the near-white most.
FLOOR_RGB = ((0.17, 0.19, 0.22), (0.25, 0.27, 0.31))
FLOOR_TILE = 1.0 / 6.0  # checker square, as a fraction of the skeleton size
# Camera elevation and azimuth (from straight ahead of the heading), by species: a human from
# near eye level, coming towards the camera; animals from above, where their outline shows, a
# mouse from its side (head-on, a mouse is a ball with ears).
VIEW = {"human": (12.0, 25.0), "fish": (45.0, 0.0), "mouse": (45.0, 90.0)}
VIEW_OTHER = (45.0, 0.0)


def scene_model(skeleton: Skeleton, shape: shapes.Shape | None, viewport: tuple[int, int],
                 half: float, centre: np.ndarray, floor: float) -> mujoco.MjModel:  # fmt: skip
    """The skeleton's model with what rendering needs: a camera we place ourselves, one
    material for the bodies (recoloured per panel), the render-only body parts, a floor of few
    large quads under everything the bodies reach (``half`` around ``centre``), a small sky."""
    spec = mujoco.MjSpec.from_string(mjcf.model_xml(skeleton))
    for tex in spec.textures:
        if tex.name == "skybox":
            tex.width, tex.height = 64, 64  # a smooth gradient needs no resolution
        elif tex.name == "grid":
            tex.rgb1, tex.rgb2 = FLOOR_RGB
            tex.markrgb = FLOOR_RGB[1]
    if shape is not None:
        shapes.add_parts(spec, shape)
    else:
        spec.add_material(name=shapes.BODY, rgba=[0.5, 0.5, 0.5, 1.0], specular=0.3,
                          shininess=0.3)  # fmt: skip
    spec.worldbody.add_camera(name="hmrsim_view", fovy=framing.FOVY_DEG)
    model = spec.compile()
    parts = np.array([model.body(i).name.startswith(shapes.PREFIX) for i in range(model.nbody)])
    calibrated = np.flatnonzero((model.geom_bodyid > 0) & ~parts[model.geom_bodyid])
    if shape is not None:
        model.geom_group[calibrated] = 4  # a group the scene does not draw: the parts show
    else:
        model.geom_matid[calibrated] = model.material(shapes.BODY).id
        model.geom_rgba[calibrated] = (0.5, 0.5, 0.5, 1.0)  # "unset": the material's shows
    _floor(model, skeleton.size, half, centre, floor)
    width, height = viewport
    q = model.vis.quality
    q.offsamples = 0 if height <= 480 else 4  # multisampling doubles llvmpipe's time
    q.numslices, q.numstacks = (16, 8) if height <= 480 else (24, 12)
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, height)
    # Clipping distances are in units of the model's extent (which the parts, compiled at the
    # origin, can make large): the floor's far edge must show, a body's near side too.
    model.vis.map.zfar = max(model.vis.map.zfar, 4.0 * half / model.stat.extent)
    model.vis.map.znear = min(model.vis.map.znear, 0.05 * skeleton.size / model.stat.extent)
    return model


def _floor(model: mujoco.MjModel, size: float, half: float, centre: np.ndarray,
           height: float) -> None:  # fmt: skip
    """The floor under the bodies: level, at ``height`` along the vertical, moved in its plane
    under ``centre`` and ``half`` wide; checker squares a sixth of the skeleton."""
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    if floor < 0:
        return
    up = _up(model)
    model.geom_pos[floor] = centre - (centre @ up - height) * up
    model.geom_quat[floor] = poses.rotmat_to_quat(_level_frame(up))
    # The third size is the spacing of the quads the plane is drawn with: two a side.
    model.geom_size[floor] = (half, half, half)
    mat = model.geom_matid[floor]
    if mat >= 0:
        model.mat_texrepeat[mat] = (1.0 / (2 * FLOOR_TILE * size),) * 2  # 2x2 squares each
        model.mat_reflectance[mat] = 0.0


def _level_frame(up: np.ndarray) -> np.ndarray:
    """A rotation whose z axis is ``up`` (columns x, y, z)."""
    x = np.cross([0.0, 1.0, 0.0] if abs(up[1]) < 0.9 else [1.0, 0.0, 0.0], up)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(up, x), up], axis=-1)


def _up(model: mujoco.MjModel) -> np.ndarray:
    up = _numeric(model, "up", np.array([0.0, 1.0, 0.0]))
    return up / np.linalg.norm(up)


def _numeric(model: mujoco.MjModel, name: str, default):
    value = mjcf.custom_numeric(model, name)
    return default if value is None or value.size == 0 else np.asarray(value, dtype=np.float64)


def _heading(paths: list[np.ndarray], up: np.ndarray, species: str, size: float) -> np.ndarray:
    """The direction the bodies travel (horizontal unit vector): the principal axis of their
    root paths, pointing along the net displacement; for bodies that stay put, a human's
    facing (+z in these data) or an animal's long axis."""
    roots = np.concatenate([p[:, 0] for p in paths])
    flat = roots - np.outer(roots @ up, up)
    centred = flat - flat.mean(0)
    _, s, vt = np.linalg.svd(centred, full_matrices=False)
    w = vt[0] - (vt[0] @ up) * up
    if s[0] / math.sqrt(len(flat)) > 0.15 * size and np.linalg.norm(w) > 1e-9:
        net = sum(p[-1, 0] - p[0, 0] for p in paths)
        return (w if w @ net >= 0 else -w) / np.linalg.norm(w)
    if species == "human":
        w = np.array([0.0, 0.0, 1.0]) - up[2] * up
    else:
        axis = np.concatenate([p[:, -1] - p[:, 0] for p in paths]).mean(0)
        w = axis - (axis @ up) * up
    if np.linalg.norm(w) < 1e-9:
        w = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 1.0, 0.0])
    return w / np.linalg.norm(w)


@dataclass
class Scene:
    """The panels' model, each panel's placed parts (None: the model's own geoms), the points
    its camera keeps in view, the cameras and the layout."""

    model: mujoco.MjModel
    placed: list[shapes.Placed | None]
    outlines: list[np.ndarray]  # (F, P, 3) per panel: the points its camera keeps in view
    shots: framing.Shots
    grid: framing.Grid
    up: np.ndarray
    floor: float
    size: float  # the skeleton's


def build(skeleton: Skeleton, frames: list[np.ndarray], paths: list[np.ndarray], fps: float,
          grid: framing.Grid) -> Scene:  # fmt: skip
    """The scene of panels whose bodies' joint positions are ``frames[i] (F, J, 3)`` at the
    video's frames (``paths[i]``: at all of the rollout's)."""
    probe = mjcf.load_model(skeleton)
    up = _up(probe)
    species = mjcf.custom_text(probe, "species") or "generic"
    shape = shapes.for_species(species, skeleton.lengths[1:])
    # The model's floor, or lower where a body goes lower: seen from above, a floor over a body
    # would hide it (and a model built for a skeleton other than the built-in one puts its
    # floor under its neutral pose, not under the data).
    lowest = min(float((f @ up).min()) for f in frames) - 0.05 * skeleton.size
    floor = min(float(_numeric(probe, "floor", np.array([np.inf]))[0]), lowest)
    placed = [None if shape is None else shape.poses(f, up, floor) for f in frames]
    outlines = [f if p is None else p.outline for f, p in zip(frames, placed, strict=True)]
    allp = np.concatenate([o.reshape(-1, 3) for o in outlines])
    centre = (allp.min(0) + allp.max(0)) / 2
    # The floor reaches past every body by more than the view from its camera spans, however
    # high a forecast takes it (fish forecasts can leave the tank by many lengths).
    across = allp - centre
    across -= np.outer(across @ up, up)
    height_max = float((allp @ up).max()) - floor
    half = float(np.linalg.norm(across, axis=1).max()) + 4.0 * height_max + 20.0 * skeleton.size
    model = scene_model(skeleton, shape, grid.viewport, half, centre, floor)
    if drive.layout(model, skeleton).root != drive.layout(probe, skeleton).root:
        raise UserError(f"render model of {skeleton.name!r} does not match its simulation model")
    elevation, azimuth = VIEW.get(species, VIEW_OTHER)
    R = framing.axes(up, _heading(paths, up, species, skeleton.size), elevation, azimuth)
    # A shape's outline holds its surface; a human's capsules reach past its joints.
    reach = 0.0 if shape is not None else 0.06 * skeleton.size
    vw, vh = grid.viewport
    shots = framing.follow(outlines, R, fps, vw, vh, reach, 0.5 * skeleton.size)
    return Scene(model, placed, outlines, shots, grid, up, floor, skeleton.size)


TRAIL_SECONDS = 6.0
TRAIL_STEP_S = 0.2


def trail_points(root: np.ndarray, t: int, fps: float, up: np.ndarray, floor: float,
                 observed: int) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """The root's ground track over the :data:`TRAIL_SECONDS` before frame ``t``: points on the
    floor every :data:`TRAIL_STEP_S` (``(K, 3)``), and whether each was observed (``(K,)``).
    On a floor of uniform squares the camera that follows a body hides its travel; the trail
    shows where it went."""
    step = max(1, int(round(TRAIL_STEP_S * fps)))
    first = max(0, t - int(round(TRAIL_SECONDS * fps)))
    idx = np.arange(t - (t - first) // step * step, t + 1, step)
    p = root[idx]
    p = p - np.outer(p @ up - floor, up)
    return p, idx < observed
