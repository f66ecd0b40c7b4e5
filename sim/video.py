"""Videos of rollouts: the ground truth and one or more forecasts side by side in one MuJoCo scene.

:func:`render` turns Rollout files into an ``.mp4`` (H.264, yuv420p) or an animated ``.gif``
(docs/design.md section 6):

* one offscreen :class:`mujoco.Renderer`, ``MUJOCO_GL=egl`` unless the user chose a backend
  (Mesa's llvmpipe on a machine without a GPU), OSMesa as the fallback; neither working is one
  :class:`~forecast.errors.UserError` naming the system packages to install;
* every body is a copy of the skeleton's model (:func:`sim.mjcf.load_model`) driven by
  :func:`sim.drive.drive_rollout`: the ground truth once (from the first rollout that has it),
  then each rollout's forecast, in lanes side by side and coloured per method, with the method's
  name over each body. Before the first forecast frame every body shows its rollout's observed
  frames in one neutral colour, the frame has a border and the caption says ``observed``;
  rollouts are aligned on their first forecast frame. Position-space rollouts (raw joint
  coordinates whose bones may stretch) are shown fitted to the skeleton, and the caption says so;
* a camera that follows the bodies smoothly (a centred Gaussian over the whole path, which is
  known in advance, so it never lags) and keeps all of them in view;
* frames streamed to ffmpeg (imageio-ffmpeg's binary) one at a time, never all held in memory,
  into a temporary file that replaces the output only when the video is complete.

Speed (``bench/render.py``): only ``mj_kinematics`` per body and frame (no dynamics), one
Renderer, one scene, option and camera for the whole video, and a render model tuned for a
software rasteriser: a floor drawn as a few large quads rather than MuJoCo's fine grid (its
lighting is directional, so the fine grid buys nothing), a low-resolution sky and capsule
tessellation matched to the frame size.
"""

from __future__ import annotations

import math
import os
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from tqdm import tqdm

from forecast.errors import UserError
from forecast.rollout import Rollout
from forecast.skeleton import Skeleton
from sim import drive, mjcf, poses

FORMATS = (".mp4", ".gif")
MAX_SIDE = 4096

# Observed frames: every body in one neutral colour; forecasts: one colour per method (a
# colour-blind-safe palette, Okabe & Ito 2008); the ground truth in near-white.
OBSERVED_RGB = (0.55, 0.60, 0.68)
TRUTH_RGB = (0.92, 0.92, 0.90)
PALETTE = (
    (0.90, 0.62, 0.00),  # orange
    (0.34, 0.71, 0.91),  # sky blue
    (0.00, 0.62, 0.45),  # bluish green
    (0.94, 0.89, 0.26),  # yellow
    (0.80, 0.47, 0.65),  # reddish purple
    (0.84, 0.37, 0.00),  # vermillion
    (0.00, 0.45, 0.70),  # blue
)
BORDER_RGB = (0.55, 0.60, 0.68)

_FLOOR_TILE = 1.0 / 6.0  # checker square, as a fraction of the skeleton size
_FOVY_DEG = 40.0
# Camera elevation and azimuth (from straight ahead of the walking direction), by species.
_VIEW = {"human": (12.0, 20.0)}
_VIEW_OTHER = (55.0, 0.0)

# ---------------------------------------------------------------------- OpenGL context

_GL_PACKAGES = {
    "egl": "Mesa's EGL (Debian/Ubuntu: apt-get install libegl1 libegl-mesa0; "
    "Fedora: dnf install mesa-libEGL)",
    "osmesa": "OSMesa (Debian/Ubuntu: apt-get install libosmesa6; Fedora: dnf install "
    "mesa-libOSMesa)",
    "glfw": "a display for GLFW (for offscreen rendering leave MUJOCO_GL unset or set it to egl)",
}
_working_backend: str | None = None


def _gl_class(backend: str) -> type:
    if backend == "egl":
        from mujoco.egl import GLContext
    elif backend == "osmesa":
        from mujoco.osmesa import GLContext
    elif backend == "glfw":
        from mujoco.glfw import GLContext
    else:
        raise UserError(f"MUJOCO_GL={backend!r}: rendering supports egl, osmesa or glfw")
    return GLContext


def _forget_pyopengl() -> None:
    """Let PyOpenGL choose its platform again: it fixes one (from PYOPENGL_PLATFORM, which
    MuJoCo's EGL module sets) on first import, and an OSMesa context cannot be made on it."""
    for name in list(sys.modules):
        if name == "OpenGL" or name.startswith(("OpenGL.", "mujoco.egl", "mujoco.osmesa")):
            del sys.modules[name]


def _open_renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    """An offscreen Renderer on the first backend that works: ``$MUJOCO_GL`` when the user set
    it, else EGL and then OSMesa."""
    global _working_backend
    user_gl = os.environ.get("MUJOCO_GL", "").strip().lower()
    if _working_backend:
        backends = [_working_backend]
    elif user_gl:
        backends = [user_gl]
    else:
        backends = ["egl", "osmesa"]
        os.environ["MUJOCO_GL"] = "egl"  # so that child processes and later imports agree
    user_platform = "PYOPENGL_PLATFORM" in os.environ
    # The Renderer takes its context class from this module at construction time; MuJoCo
    # picks it when it is first imported, from MUJOCO_GL, which may have been unset then.
    gl_module = sys.modules[mujoco.Renderer.__module__].gl_context
    failures = []
    for backend in backends:
        try:
            cls = _gl_class(backend)
            if getattr(gl_module, "GLContext", None) is not cls:
                gl_module.GLContext = cls
            renderer = mujoco.Renderer(model, height, width)
        except UserError:
            raise
        except Exception as exc:  # each backend fails in its own way (ImportError, FatalError...)
            reason = str(exc).strip().splitlines()[0] if str(exc).strip() else repr(exc)
            failures.append(f"{backend}: {reason}")
            if not user_platform and backend == "egl" and "osmesa" in backends:
                _forget_pyopengl()
                os.environ["PYOPENGL_PLATFORM"] = "osmesa"
                os.environ["MUJOCO_GL"] = "osmesa"
            continue
        _working_backend = backend
        return renderer
    needs = "; or ".join(_GL_PACKAGES.get(b, b) for b in backends)
    raise UserError(
        f"cannot open an offscreen OpenGL context ({'; '.join(failures)}); install {needs}"
    )


# ---------------------------------------------------------------------- text


class _Font:
    """Text bitmaps from matplotlib's FreeType wrapper: glyphs rasterised once and cached, a
    string composed from them (no kerning: captions do not need it); alpha in [0, 1]."""

    def __init__(self, px: int):
        from matplotlib import font_manager, ft2font

        path = font_manager.findfont(
            font_manager.FontProperties(family="DejaVu Sans", weight="bold")
        )
        self._face = ft2font.FT2Font(path)
        self._face.set_size(px, 72)  # at 72 dpi one point is one pixel
        upem = self._face.units_per_EM
        self.ascent = math.ceil(self._face.ascender * px / upem)
        self.height = self.ascent + math.ceil(-self._face.descender * px / upem)
        self._glyphs: dict[str, tuple[np.ndarray, int, int, int]] = {}
        self._strings: dict[str, np.ndarray] = {}

    def _glyph(self, ch: str) -> tuple[np.ndarray, int, int, int]:
        if ch not in self._glyphs:
            face = self._face
            face.set_text(ch, 0.0)
            face.draw_glyphs_to_bitmap(antialiased=True)
            img = np.asarray(face.get_image(), dtype=np.float32) / 255.0
            top = self.ascent - (img.shape[0] - round(face.get_descent() / 64))
            glyph = face.load_char(ord(ch))
            left = round(glyph.horiBearingX / 64)
            self._glyphs[ch] = (img, top, left, round(glyph.horiAdvance / 64))
        return self._glyphs[ch]

    def width(self, text: str) -> int:
        return sum(self._glyph(ch)[3] for ch in text)

    def bitmap(self, text: str, cache: bool = False) -> np.ndarray:
        if text in self._strings:
            return self._strings[text]
        out = np.zeros((self.height, max(self.width(text), 1) + 2), dtype=np.float32)
        x = 1
        for ch in text:
            img, top, left, advance = self._glyph(ch)
            h, w = img.shape
            y0, x0 = max(top, 0), max(x + left, 0)
            y1, x1 = min(top + h, out.shape[0]), min(x + left + w, out.shape[1])
            if y1 > y0 and x1 > x0:
                sub = img[y0 - top : y1 - top, x0 - x - left : x1 - x - left]
                np.maximum(out[y0:y1, x0:x1], sub, out=out[y0:y1, x0:x1])
            x += advance
        if cache:
            self._strings[text] = out
        return out


def _blit(frame: np.ndarray, alpha: np.ndarray, x: int, y: int, rgb, box: bool = True) -> None:
    """Draw text ``alpha`` in colour ``rgb`` (0-1) with its top-left corner at ``(x, y)``,
    over a darkened box so that it reads on any background; clipped to the frame."""
    H, W = frame.shape[:2]
    pad = 2 if box else 0
    y0, x0 = max(y - pad, 0), max(x - pad, 0)
    y1, x1 = min(y + alpha.shape[0] + pad, H), min(x + alpha.shape[1] + pad, W)
    if y1 <= y0 or x1 <= x0:
        return
    region = frame[y0:y1, x0:x1].astype(np.float32)
    if box:
        region *= 0.45
    ay0, ax0 = y0 - y, x0 - x
    a = np.zeros(region.shape[:2], dtype=np.float32)
    sub = alpha[max(ay0, 0) : ay0 + (y1 - y0), max(ax0, 0) : ax0 + (x1 - x0)]
    a[max(-ay0, 0) : max(-ay0, 0) + sub.shape[0], max(-ax0, 0) : max(-ax0, 0) + sub.shape[1]] = sub
    colour = np.asarray(rgb, dtype=np.float32) * 255.0
    region += (colour - region) * a[..., None]
    frame[y0:y1, x0:x1] = region.astype(np.uint8)


def _wrap(font: _Font, text: str, width: int, lines: int = 2) -> list[str]:
    """Greedy word wrap into at most ``lines`` lines (the last one is clipped at the frame)."""
    out: list[str] = []
    for word in text.split(" "):
        if out and font.width(out[-1] + " " + word) <= width:
            out[-1] += " " + word
        elif len(out) < lines:
            out.append(word)
        else:
            out[-1] += " " + word
    return out


# ---------------------------------------------------------------------- bodies


@dataclass
class _Body:
    label: str
    rgb: tuple[float, float, float]
    qpos: np.ndarray  # (T, nq)
    positions: np.ndarray  # (T, J, 3) joint positions, as MuJoCo's body origins
    fps: float
    observed: int


def _same_skeleton(a: Skeleton, b: Skeleton) -> bool:
    return (
        a.parents == b.parents
        and a.dof == b.dof
        and a.offsets.shape == b.offsets.shape
        and np.array_equal(a.offsets, b.offsets)
    )


def _check_rollouts(rollouts: Rollout | Sequence[Rollout]) -> list[Rollout]:
    items = [rollouts] if isinstance(rollouts, Rollout) else list(rollouts)
    if not items:
        raise UserError("render: no rollout given")
    for i, r in enumerate(items):
        if not isinstance(r, Rollout):
            raise UserError(f"render: item {i + 1} is a {type(r).__name__}, not a Rollout")
        if not _same_skeleton(r.skeleton, items[0].skeleton):
            raise UserError(
                f"rollout {i + 1} ({r.method!r}) is on skeleton {r.skeleton.name!r}, rollout 1 "
                f"({items[0].method!r}) on {items[0].skeleton.name!r}: the rollouts of one video "
                "must share their skeleton"
            )
    return items


def _bodies(rollouts: list[Rollout]) -> tuple[list[_Body], list[str], bool]:
    """The ground truth (once), then every forecast; the caption's notes; whether there is a
    ground truth."""
    bodies, notes = [], []
    truth = next((r for r in rollouts if r.ground_truth is not None), None)
    if truth is not None:
        # The truth frames carry their own root; a rollout's ``root`` belongs to its forecast.
        gt = Rollout(truth.skeleton, truth.fps, truth.observed, truth.ground_truth,
                     "ground truth", space=truth.space)  # fmt: skip
        traj = drive.drive_rollout(gt)
        bodies.append(_Body("ground truth", TRUTH_RGB, traj.qpos, poses.positions(traj.pose),
                            gt.fps, traj.observed))  # fmt: skip
    colours: dict[str, tuple[float, float, float]] = {}
    seen: dict[str, int] = {}
    for r in rollouts:
        traj = drive.drive_rollout(r)
        colours.setdefault(r.method, PALETTE[len(colours) % len(PALETTE)])
        seen[r.method] = seen.get(r.method, 0) + 1
        label = r.method if seen[r.method] == 1 else f"{r.method} #{seen[r.method]}"
        if r.space == "positions":
            label += " (fitted)"
            if traj.fit is not None:
                drift = 100 * float(np.mean(traj.fit.bone_drift))
                notes.append(f"{r.method}: joint positions fitted to the skeleton "
                             f"(bones {drift:.1f} % off)")  # fmt: skip
        bodies.append(_Body(label, colours[r.method], traj.qpos, poses.positions(traj.pose),
                            r.fps, traj.observed))  # fmt: skip
    return bodies, list(dict.fromkeys(notes)), truth is not None


# ---------------------------------------------------------------------- scene and camera


def _scene_model(skeleton: Skeleton, width: int, height: int, extent: float):
    """The skeleton's model with what rendering needs: a camera we place ourselves, one
    material for the bodies (recoloured per body), a floor made of few large quads with a
    checker sized to the body, a small sky texture."""
    spec = mujoco.MjSpec.from_string(mjcf.model_xml(skeleton))
    S = skeleton.size
    for tex in spec.textures:
        if tex.name == "skybox":
            tex.width, tex.height = 64, 64  # a smooth gradient needs no resolution
    spec.add_material(name="hmrsim_body", rgba=[*OBSERVED_RGB, 1.0], specular=0.3, shininess=0.3)
    spec.worldbody.add_camera(name="hmrsim_view", fovy=_FOVY_DEG)
    model = spec.compile()
    body_geoms = np.flatnonzero(model.geom_bodyid > 0)
    model.geom_matid[body_geoms] = model.material("hmrsim_body").id
    model.geom_rgba[body_geoms] = (0.5, 0.5, 0.5, 1.0)  # MuJoCo's "unset": the material's shows
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    half = 20.0 * S + extent
    if floor >= 0:
        # The third size is the spacing of the quads the plane is drawn with: two per side.
        model.geom_size[floor] = (half, half, half)
        mat = model.geom_matid[floor]
        if mat >= 0:
            model.mat_texrepeat[mat] = (1.0 / (2 * _FLOOR_TILE * S),) * 2  # 2x2 squares each
            model.mat_reflectance[mat] = 0.2
    q = model.vis.quality
    q.offsamples = 0 if height <= 480 else 4  # multisampling doubles llvmpipe's time
    q.numslices, q.numstacks = (12, 6) if height <= 480 else (24, 12)
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, height)
    # Clipping distances are in units of the model's extent; the floor's far edge must show.
    model.vis.map.zfar = max(model.vis.map.zfar, 4.0 * half / model.stat.extent)
    return model


def _smooth(x: np.ndarray, sigma: float) -> np.ndarray:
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


def _running_max(x: np.ndarray, radius: int) -> np.ndarray:
    if radius < 1 or len(x) < 2:
        return x.copy()
    pad = np.concatenate([np.repeat(x[:1], radius), x, np.repeat(x[-1:], radius)])
    return np.lib.stride_tricks.sliding_window_view(pad, 2 * radius + 1).max(-1)


def _numeric(model: mujoco.MjModel, name: str, default):
    value = mjcf.custom_numeric(model, name)
    return default if value is None or value.size == 0 else value


def _headings(bodies: list[_Body], up: np.ndarray, species: str, size: float) -> np.ndarray:
    """The direction the bodies travel (horizontal unit vector): the principal axis of their
    root paths, pointing along the net displacement; for a body that stays put, a human's
    facing (+z in these data) or an animal's long axis."""
    roots = np.concatenate([b.positions[:, 0] for b in bodies])
    flat = roots - np.outer(roots @ up, up)
    centred = flat - flat.mean(0)
    _, s, vt = np.linalg.svd(centred, full_matrices=False)
    w = vt[0] - (vt[0] @ up) * up
    if s[0] / math.sqrt(len(flat)) > 0.15 * size and np.linalg.norm(w) > 1e-9:
        net = sum(b.positions[-1, 0] - b.positions[0, 0] for b in bodies)
        return (w if w @ net >= 0 else -w) / np.linalg.norm(w)
    if species == "human":
        w = np.array([0.0, 0.0, 1.0]) - up[2] * up
    else:
        axis = np.concatenate([b.positions[:, -1] - b.positions[:, 0] for b in bodies]).mean(0)
        w = axis - (axis @ up) * up
    if np.linalg.norm(w) < 1e-9:
        w = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 1.0, 0.0])
    return w / np.linalg.norm(w)


@dataclass
class _Shot:
    pos: np.ndarray  # (N, 3) camera positions
    mat: np.ndarray  # (N, 9) camera frames, row-major: columns right, up, back
    labels: np.ndarray  # (N, F, 2) label anchors in pixels
    focal: float


def _camera_path(
    points: list[np.ndarray], up: np.ndarray, heading: np.ndarray, size: float,
    elevation: float, azimuth: float, fps: float, width: int, height: int,
) -> _Shot:  # fmt: skip
    """Per frame, a camera that frames every body: ``points[i] (N, J, 3)`` are body i's joint
    positions at each video frame."""
    el, az = math.radians(elevation), math.radians(azimuth)
    side = np.cross(heading, up)
    # Look against the heading (the bodies come towards the camera), turned by the azimuth.
    f = -(math.cos(az) * heading + math.sin(az) * side)
    right = np.cross(f, up)
    allp = np.concatenate(points, axis=1)  # (N, F J, 3)
    a, b, c = allp @ right, allp @ up, allp @ f
    pad = 0.06 * size  # capsules around the joints
    lo = np.stack([a.min(1), b.min(1), c.min(1)], -1) - pad
    hi = np.stack([a.max(1), b.max(1), c.max(1)], -1) + pad
    mid = (lo + hi) / 2
    ext = hi - lo
    tan_y = math.tan(math.radians(_FOVY_DEG) / 2)
    tan_x = tan_y * width / height
    seen_height = ext[:, 1] * math.cos(el) + ext[:, 2] * math.sin(el)
    seen_width = ext[:, 0]
    dist = 1.12 * np.maximum(seen_width / (2 * tan_x), seen_height / (2 * tan_y))
    dist = np.maximum(dist + ext[:, 2] / 2, 0.6 * size)
    # Widen early, narrow late: the running max over +-0.75 s keeps every body in view while
    # the smoothing keeps the zoom calm.
    dist = _smooth(_running_max(dist, int(0.75 * fps)), 0.5 * fps)
    mid = _smooth(mid, 0.4 * fps)
    centre = mid[:, :1] * right + mid[:, 1:2] * up + mid[:, 2:3] * f
    view = math.cos(el) * f - math.sin(el) * up  # the camera's looking direction
    pos = centre - dist[:, None] * view
    x = np.cross(view, up)
    x /= np.linalg.norm(x)
    z = -view
    y = np.cross(z, x)
    mat = np.broadcast_to(np.stack([x, y, z], axis=1).reshape(9), (len(pos), 9)).copy()
    focal = (height / 2) / tan_y
    # Labels: centred over each body's image, smoothed so that waving limbs do not shake them.
    labels = []
    for p in points:
        v = p - pos[:, None, :]
        depth = np.maximum(-(v @ z), 1e-6)
        u = width / 2 + focal * (v @ x) / depth
        w = height / 2 - focal * (v @ y) / depth
        top = w.min(1) - focal * pad / depth.mean(1)
        anchor = np.stack([(u.min(1) + u.max(1)) / 2, top], -1)
        labels.append(_smooth(anchor, 0.25 * fps))
    return _Shot(pos, mat, np.stack(labels, 1), focal)


# ---------------------------------------------------------------------- output


def _check_output(out: str | Path, size: tuple[int, int]) -> tuple[Path, str, int, int]:
    path = Path(out)
    ext = path.suffix.lower()
    if ext not in FORMATS:
        raise UserError(
            f"{path}: unknown video format {path.suffix or '(none)'!r}; use .mp4 or .gif"
        )
    try:
        width, height = (int(v) for v in size)
    except (TypeError, ValueError):
        raise UserError(f"size {size!r}: expected (width, height)") from None
    if not (16 <= width <= MAX_SIDE and 16 <= height <= MAX_SIDE):
        raise UserError(f"size {width}x{height}: each side must be 16 to {MAX_SIDE} pixels")
    if ext == ".mp4" and (width % 2 or height % 2):
        raise UserError(f"size {width}x{height}: H.264 (yuv420p) needs an even width and height")
    return path, ext, width, height


def _writer(path: Path, ext: str, width: int, height: int, fps: float):
    import imageio_ffmpeg

    if ext == ".mp4":
        kwargs = dict(
            codec="libx264", pix_fmt_out="yuv420p", quality=None,
            # veryfast: at these sizes x264 keeps up with the renderer on one core.
            output_params=["-preset", "veryfast", "-crf", "23", "-movflags", "+faststart"],
        )  # fmt: skip
    else:
        # A palette per frame: streams (a global palette would need every frame first).
        graph = "split[a][b];[a]palettegen=stats_mode=single[p];[b][p]paletteuse=new=1"
        kwargs = dict(codec="gif", pix_fmt_out="pal8", quality=None,
                      output_params=["-filter_complex", graph, "-loop", "0"])  # fmt: skip
    gen = imageio_ffmpeg.write_frames(
        str(path), (width, height), fps=fps, macro_block_size=1, ffmpeg_log_level="error",
        **kwargs,
    )  # fmt: skip
    gen.send(None)  # start ffmpeg
    return gen


# ---------------------------------------------------------------------- render


@dataclass
class _Timeline:
    """Which frame of each body every video frame shows, aligned on the first forecast frame
    (video time ``t_f``): ``index (N, F)``; frames before ``first_forecast`` are observed."""

    index: np.ndarray
    first_forecast: int
    t_f: float

    @property
    def frames(self) -> int:
        return len(self.index)


def _timeline(bodies: list[_Body], fps: float, seconds: float | None) -> _Timeline:
    t_f = max(b.observed / b.fps for b in bodies)
    total = t_f + max((len(b.qpos) - b.observed) / b.fps for b in bodies)
    N = max(1, int(round(total * fps)))
    if seconds is not None:
        N = min(N, max(1, int(round(seconds * fps))))
    t = np.arange(N) / fps
    # Nearest frame: rollouts at other frame rates than the video's are sampled, not blended.
    index = np.stack([
        np.clip(np.rint((t - t_f) * b.fps).astype(int) + b.observed, 0, len(b.qpos) - 1)
        for b in bodies
    ], 1)  # fmt: skip
    return _Timeline(index, int(math.ceil(t_f * fps - 1e-9)), t_f)


def _lanes(bodies: list[_Body], probe: mujoco.MjModel, skeleton: Skeleton):
    """Put the bodies side by side across their direction of travel (shifting their root
    qpos); returns the vertical axis, the heading, the species and the lanes' width."""
    up = np.asarray(_numeric(probe, "up", np.array([0.0, 1.0, 0.0])), dtype=np.float64)
    up /= np.linalg.norm(up)
    species = mjcf.custom_text(probe, "species") or "generic"
    S = skeleton.size
    heading = _headings(bodies, up, species, S)
    lane = np.cross(up, heading)  # left to right as the camera, facing the bodies, sees them
    widths = np.concatenate([np.ptp(b.positions @ lane, axis=1) for b in bodies])
    spacing = max(float(np.percentile(widths, 95)) + 0.25 * S, 0.4 * S)
    root = drive.layout(probe, skeleton).root
    for i, b in enumerate(bodies):
        shift = (i - (len(bodies) - 1) / 2) * spacing * lane
        b.qpos = b.qpos.copy()
        b.qpos[:, root : root + 3] += shift
        b.positions = b.positions + shift
    return up, heading, species, spacing


def render(
    rollouts: Rollout | Sequence[Rollout],
    out: str | Path,
    size: tuple[int, int] = (640, 480),
    fps: float | None = None,
    seconds: float | None = None,
    progress: bool = True,
    *,
    shadows: bool = False,
    reflections: bool = False,
    timings: dict | None = None,
) -> Path:
    """Render ``rollouts`` (one skeleton) into the video ``out`` (``.mp4`` or ``.gif``).

    ``size``: (width, height) in pixels; ``fps``: the video's frame rate (default: the first
    rollout's; every rollout is sampled at the nearest frame); ``seconds``: keep at most the
    first ``seconds`` of the video (observed part included); ``shadows``, ``reflections``: off
    by default (each costs a render pass). ``timings``, if given, receives the seconds spent
    setting up, rendering the frames and finishing the file, and the number of frames."""
    started = time.perf_counter()
    path, ext, width, height = _check_output(out, size)
    items = _check_rollouts(rollouts)
    fps = float(fps) if fps is not None else float(items[0].fps)
    if not (fps > 0 and math.isfinite(fps)):
        raise UserError(f"fps {fps}: must be positive")
    if seconds is not None and not seconds > 0:
        raise UserError(f"seconds {seconds}: must be positive")
    skeleton = items[0].skeleton
    bodies, notes, has_truth = _bodies(items)
    timeline = _timeline(bodies, fps, seconds)
    probe = mjcf.load_model(skeleton)
    up, heading, species, spacing = _lanes(bodies, probe, skeleton)
    travel = np.ptp(np.concatenate([b.positions[:, 0] for b in bodies]), axis=0).max()
    model = _scene_model(skeleton, width, height, float(travel) + len(bodies) * spacing)
    if drive.layout(model, skeleton).root != drive.layout(probe, skeleton).root:
        raise UserError(f"render model of {skeleton.name!r} does not match its simulation model")
    elevation, azimuth = _VIEW.get(species, _VIEW_OTHER)
    points = [b.positions[timeline.index[:, i]] for i, b in enumerate(bodies)]
    cam = _camera_path(points, up, heading, skeleton.size, elevation, azimuth, fps, width,
                       height)  # fmt: skip

    font = _Font(max(9, round(height / 22)))
    methods = ", ".join(dict.fromkeys(r.method for r in items))
    caption = " · ".join([f"{skeleton.name}: {methods}" + (" vs ground truth" * has_truth),
                          *notes])  # fmt: skip
    lines = 1 if height < 200 else 2 if height < 400 else 3  # of caption, at most
    text = _Text(
        font, [font.bitmap(b.label, cache=True) for b in bodies],
        [font.bitmap(s, cache=True) for s in _wrap(font, caption, width - 8, lines)],
        max(2, round(height / 120)),
    )  # fmt: skip

    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=ext)
    os.close(fd)
    tmp = Path(tmp_name)
    renderer = writer = None
    try:
        renderer = _open_renderer(model, height, width)
        scene = renderer.scene
        scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = bool(shadows)
        scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = bool(reflections)
        writer = _writer(tmp, ext, width, height, fps)
        set_up = time.perf_counter()
        _frames(renderer, model, bodies, timeline, cam, text, writer, fps, progress)
        rendered = time.perf_counter()
        writer.close()
        writer = None
        mask = os.umask(0)  # mkstemp made the file private; give it the usual permissions
        os.umask(mask)
        tmp.chmod(0o666 & ~mask)
        os.replace(tmp, path)
    except OSError as exc:  # ffmpeg gone (disk full, killed) or the folder not writable
        raise UserError(f"{path}: cannot write the video ({exc})") from None
    finally:
        if writer is not None:
            try:
                writer.close()
            except Exception:  # the error that stopped the render matters more than ffmpeg's
                pass
        if renderer is not None:
            renderer.close()
        tmp.unlink(missing_ok=True)
    if timings is not None:
        timings.update(setup_s=set_up - started, frames_s=rendered - set_up,
                       finish_s=time.perf_counter() - rendered, frames=timeline.frames)  # fmt: skip
    return path


def _frames(
    renderer: mujoco.Renderer, model: mujoco.MjModel, bodies: list[_Body], timeline: _Timeline,
    cam: _Shot, text: _Text, writer, fps: float, progress: bool,
) -> None:  # fmt: skip
    """The frame loop: per body only ``mj_kinematics``; one scene, option, camera and frame
    buffer for the whole video."""
    mat = model.material("hmrsim_body").id
    cam_id = model.camera("hmrsim_view").id
    datas = [mujoco.MjData(model) for _ in bodies]
    # Lights hang in the world body: placed once (mj_camlight), they never move.
    mujoco.mj_kinematics(model, datas[0])
    mujoco.mj_camlight(model, datas[0])
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
    camera.fixedcamid = cam_id
    option = mujoco.MjvOption()
    perturb = mujoco.MjvPerturb()
    dynamic = int(mujoco.mjtCatBit.mjCAT_DYNAMIC)
    scene = renderer.scene
    frame = np.empty((renderer.height, renderer.width, 3), dtype=np.uint8)
    with tqdm(total=timeline.frames, desc="render", unit="frame", disable=not progress,
              leave=False) as bar:  # fmt: skip
        for n in range(timeline.frames):
            observed = n < timeline.first_forecast
            for i, b in enumerate(bodies):
                d = datas[i]
                d.qpos[:] = b.qpos[timeline.index[n, i]]
                mujoco.mj_kinematics(model, d)
                # Every body is the same model: its colour is set just before its geoms are
                # copied into the scene.
                model.mat_rgba[mat, :3] = OBSERVED_RGB if observed else b.rgb
                if i == 0:
                    # The camera is ours: written where mj_camlight would put a model camera.
                    d.cam_xpos[cam_id] = cam.pos[n]
                    d.cam_xmat[cam_id] = cam.mat[n]
                    renderer.update_scene(d, camera, option)  # the floor, lights and body 0
                else:
                    mujoco.mjv_addGeoms(model, d, option, perturb, dynamic, scene)
            renderer.render(out=frame)
            _overlay(frame, text, n / fps - timeline.t_f, observed, bodies, cam.labels[n])
            writer.send(frame)
            bar.update()


@dataclass
class _Text:
    font: _Font
    labels: list[np.ndarray]  # one bitmap per body
    caption: list[np.ndarray]  # the lines of the bottom caption
    border: int  # pixels


def _overlay(
    frame: np.ndarray, text: _Text, clock: float, observed: bool, bodies: list[_Body],
    anchors: np.ndarray,
) -> None:  # fmt: skip
    """Border (observed frames), phase and time, body labels, caption."""
    H, W = frame.shape[:2]
    font, border = text.font, text.border
    if observed:
        rgb = (np.asarray(BORDER_RGB) * 255).astype(np.uint8)
        frame[:border], frame[-border:] = rgb, rgb
        frame[:, :border], frame[:, -border:] = rgb, rgb
    margin = border + 3
    phase = "observed" if observed else "forecast"
    _blit(frame, font.bitmap(phase, cache=True), margin, margin,
          OBSERVED_RGB if observed else (1.0, 1.0, 1.0))  # fmt: skip
    x = margin + font.width(phase) + font.height // 2
    _blit(frame, font.bitmap(f"{clock:+.2f} s"), x, margin, (1.0, 1.0, 1.0))
    placed: list[tuple[int, int, int]] = []  # x0, x1, y of the labels drawn so far
    top, bottom = margin + font.height + 4, H - margin - font.height * len(text.caption)
    for i in np.argsort(anchors[:, 0]):
        bitmap = text.labels[i]
        h, w = bitmap.shape
        x = int(np.clip(anchors[i, 0] - w / 2, margin, W - margin - w))
        y0 = int(np.clip(anchors[i, 1] - h, top, max(bottom - h, top)))
        # Bodies close together on screen: stack their labels (above, else below) rather than
        # overprint them.
        for k in (0, -1, 1, -2, 2, -3, 3):
            y = y0 + k * (h + 3)
            if top <= y <= max(bottom - h, top) and not any(
                x < x1 + 4 and px0 < x + w + 4 and abs(y - py) < h + 2 for px0, x1, py in placed
            ):
                break
        else:
            y = y0
        placed.append((x, x + w, y))
        _blit(frame, bitmap, x, y, bodies[i].rgb)
    y = bottom
    for line in text.caption:
        _blit(frame, line, margin, y, (0.9, 0.9, 0.9))
        y += font.height
