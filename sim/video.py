"""Videos of rollouts: the ground truth and each forecast in its own panel, the per-second
naturalness under them.

:func:`render` turns Rollout files into an ``.mp4`` (H.264, yuv420p) or an animated ``.gif``
(docs/design.md section 6):

* panels in a grid (:mod:`sim.framing`), one body each: the ground truth (once, from the first
  rollout that has it, marked as such) and every forecast, coloured per method; a title bar
  over each (method, skeleton, the naturalness of the second on screen) and a strip under all
  of them with every panel's per-second naturalness so far (:mod:`sim.overlay`), from the
  reports of :func:`sim.plausibility.score` (passed in, or scored here);
* each panel's camera follows its own body at one distance for all panels, fitted so that the
  body stays in view for the whole video; the floor (or the tank's) behind it;
* fish and mice get render-only bodies (:mod:`sim.shapes`) built on the calibrated model with
  MjSpec; the calibrated geoms are hidden, never changed;
* before the first forecast frame every body shows its rollout's observed frames in one neutral
  colour and the title bars say ``observed``; rollouts are aligned on their first forecast
  frame. A recording that opens on a rest pose (CMU's first frame is a T-pose) starts the video
  after it. Position-space rollouts are shown fitted to the skeleton (``(fitted)``);
* one offscreen :class:`mujoco.Renderer` the size of a panel (:mod:`sim.offscreen`), one model
  for all panels (:mod:`sim.scene`);
* frames streamed to ffmpeg (imageio-ffmpeg's binary) one at a time into a temporary file that
  replaces the output only when the video is complete.

Speed (``bench/render.py``): only ``mj_kinematics`` per panel and frame, the video at most
30 fps (rollouts at 50 or 60 fps are shown at every 2nd frame), a render model tuned for a
software rasteriser, and text and the strip's plot drawn once and blended.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from tqdm import tqdm

from forecast import limits, poses
from forecast.errors import UserError
from forecast.fileio import temporary_beside
from forecast.rollout import Rollout
from sim import drive, framing, overlay, shapes
from sim import scene as scene_module
from sim.offscreen import open_renderer
from sim.scene import Scene, build, trail_points

FORMATS = (".mp4", ".gif")
MAX_SIDE = 4096
DEFAULT_SIZE = (640, 480)
MAX_FPS = 30.0

# Observed frames: every body in one neutral colour; forecasts: one colour per method (a
# colour-blind-safe palette, Okabe & Ito 2008); the ground truth in near-white.
OBSERVED_RGB = (0.74, 0.76, 0.80)
TRUTH_RGB = (0.95, 0.95, 0.93)
PALETTE = (
    (0.90, 0.62, 0.00),  # orange
    (0.34, 0.71, 0.91),  # sky blue
    (0.00, 0.62, 0.45),  # bluish green
    (0.94, 0.89, 0.26),  # yellow
    (0.80, 0.47, 0.65),  # reddish purple
    (0.84, 0.37, 0.00),  # vermillion
    (0.00, 0.45, 0.70),  # blue
)

# ---------------------------------------------------------------------- bodies


@dataclass
class _Body:
    title: overlay.Title
    qpos: np.ndarray  # (T, nq)
    positions: np.ndarray  # (T, J, 3) joint positions, as MuJoCo's body origins
    fps: float
    observed: int
    scores: list[float]  # per second of the forecast; empty: no score
    truth: bool = False

    @property
    def rgb(self) -> tuple[float, float, float]:
        return self.title.rgb


def _check_rollouts(rollouts: Rollout | Sequence[Rollout]) -> list[Rollout]:
    items = [rollouts] if isinstance(rollouts, Rollout) else list(rollouts)
    if not items:
        raise UserError("render: no rollout given")
    for i, r in enumerate(items):
        if not isinstance(r, Rollout):
            raise UserError(f"render: item {i + 1} is a {type(r).__name__}, not a Rollout")
        if not r.skeleton.same_bones(items[0].skeleton):
            raise UserError(
                f"rollout {i + 1} ({r.method!r}) is on skeleton {r.skeleton.name!r}, rollout 1 "
                f"({items[0].method!r}) on {items[0].skeleton.name!r}: the rollouts of one video "
                "must share their skeleton"
            )
    return items


def _timeline_scores(rollout: Rollout, report) -> tuple[list[float], str | None]:
    """The per-second naturalness of ``rollout`` from its report (scored here when not given),
    or why there is none."""
    if report is None:
        from sim.plausibility import score

        try:
            report = score(rollout)
        except UserError as exc:
            return [], str(exc).split(":")[0]
    return [float(v) for v in report.data.get("timeline", {}).get("score", [])], None


def _bodies(rollouts: list[Rollout], reports: Sequence | None) -> tuple[list[_Body], str | None]:
    """The ground truth (once), then every forecast; why scores are missing, if they are."""
    if reports is not None and len(reports) != len(rollouts):
        raise UserError(f"render: {len(reports)} reports for {len(rollouts)} rollouts")
    bodies, missing = [], None
    skeleton = rollouts[0].skeleton.name
    truth = next((r for r in rollouts if r.ground_truth is not None), None)
    if truth is not None:
        # The truth frames carry their own root; a rollout's ``root`` belongs to its forecast.
        gt = Rollout(truth.skeleton, truth.fps, truth.observed, truth.ground_truth,
                     "ground truth", space=truth.space)  # fmt: skip
        traj = drive.drive_rollout(gt)
        scores, missing = _timeline_scores(gt, None)
        title = overlay.Title("ground truth", skeleton, TRUTH_RGB)
        bodies.append(_Body(title, traj.qpos, poses.positions(traj.pose), gt.fps,
                            traj.observed, scores, truth=True))  # fmt: skip
    colours: dict[str, tuple[float, float, float]] = {}
    seen: dict[str, int] = {}
    for i, r in enumerate(rollouts):
        traj = drive.drive_rollout(r)
        colours.setdefault(r.method, PALETTE[len(colours) % len(PALETTE)])
        seen[r.method] = seen.get(r.method, 0) + 1
        label = r.method if seen[r.method] == 1 else f"{r.method} #{seen[r.method]}"
        if r.space == "positions":
            label += " (fitted)"
        scores, why = _timeline_scores(r, None if reports is None else reports[i])
        missing = missing or why
        bodies.append(_Body(overlay.Title(label, skeleton, colours[r.method]), traj.qpos,
                            poses.positions(traj.pose), r.fps, traj.observed, scores))  # fmt: skip
    return bodies, missing


def _rest_frames(body: _Body) -> int:
    """How many leading observed frames are a rest pose the recording opens on: frames cut
    off from the rest of the observed motion by a jump (joints moving over 6 times their
    median step at once), within its first fifth."""
    p = body.positions[: body.observed]
    if len(p) < 10:
        return 0
    step = np.linalg.norm(np.diff(p, axis=0), axis=-1).mean(-1)  # step[t]: frame t to t+1
    typical = float(np.median(step))
    jumps = np.flatnonzero(step[: len(p) // 5] > 6 * typical + 1e-9)
    return int(jumps[-1]) + 1 if len(jumps) else 0


# ---------------------------------------------------------------------- timeline


@dataclass
class _Timeline:
    """Which frame of each body every video frame shows, aligned on the first forecast frame:
    ``index (N, F)``; ``clock[n]``: seconds from the first forecast frame."""

    index: np.ndarray
    clock: np.ndarray

    @property
    def frames(self) -> int:
        return len(self.index)


def _timeline(bodies: list[_Body], fps: float, seconds: float | None) -> _Timeline:
    start = max(_rest_frames(b) / b.fps - b.observed / b.fps for b in bodies)
    end = max((len(b.qpos) - b.observed) / b.fps for b in bodies)
    N = max(1, int(round((end - start) * fps)))
    if seconds is not None:
        N = min(N, max(1, int(round(seconds * fps))))
    # Video frames at whole steps of 1/fps from the first forecast frame (clock 0).
    first = math.ceil(start * fps - 1e-9)
    clock = (first + np.arange(N)) / fps
    # Nearest frame: rollouts at other frame rates than the video's are sampled, not blended.
    index = np.stack([
        np.clip(np.rint(clock * b.fps).astype(int) + b.observed, 0, len(b.qpos) - 1)
        for b in bodies
    ], 1)  # fmt: skip
    return _Timeline(index, clock)


def _video_fps(rollout_fps: float) -> float:
    """The rollout's rate, or an integer fraction of it at most :data:`MAX_FPS`, so that every
    video frame is a rollout frame, evenly spaced."""
    return rollout_fps / max(1, math.ceil(rollout_fps / MAX_FPS - 1e-9))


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
class Plan:
    """A video worked out before any frame is drawn: the bodies, which of their frames each
    video frame shows, the panels' model, cameras and layout, and the text."""

    fps: float
    bodies: list[_Body]
    timeline: _Timeline
    scene: Scene
    font: overlay.Font
    strip: overlay.Strip


def layout(panels: int, width: int, height: int) -> tuple[overlay.Font, framing.Grid]:
    """The font and the panel grid of a ``width x height`` video of ``panels`` panels."""
    font = overlay.Font(max(8, round(height / 30)))
    title_h = font.height + max(4, height // 80) + 2
    strip_h = max(40, round(height * 0.17))
    try:
        return font, framing.grid(panels, width, height, title_h, strip_h)
    except ValueError as exc:
        raise UserError(f"size {width}x{height}: {exc}") from None


def prepare(
    rollouts: Rollout | Sequence[Rollout], size: tuple[int, int], fps: float | None = None,
    seconds: float | None = None, reports: Sequence | None = None,
) -> Plan:  # fmt: skip
    """Everything :func:`render` needs but the OpenGL context (arguments as there)."""
    width, height = size
    items = _check_rollouts(rollouts)
    fps = float(fps) if fps is not None else _video_fps(float(items[0].fps))
    if not (0 < fps <= limits.MAX_FPS):
        raise UserError(f"fps {fps}: must be above 0 and at most {limits.MAX_FPS:g}")
    if seconds is not None and not (0 < seconds <= limits.MAX_SECONDS):
        raise UserError(f"seconds {seconds}: must be above 0 and at most {limits.MAX_SECONDS:g}")
    bodies, missing = _bodies(items, reports)
    timeline = _timeline(bodies, fps, seconds)
    font, grid = layout(len(bodies), width, height)
    frames = [b.positions[timeline.index[:, i]] for i, b in enumerate(bodies)]
    scene = build(items[0].skeleton, frames, [b.positions for b in bodies], fps, grid)
    forecast_s = max(float(timeline.clock[-1]), 1.0 / fps)
    lines = [overlay.Line(b.scores, b.rgb, b.truth) for b in bodies]
    strip = overlay.Strip(width, grid.strip, forecast_s, lines, font,
                          None if not missing else f"no score: {missing}")  # fmt: skip
    return Plan(fps, bodies, timeline, scene, font, strip)


def render(
    rollouts: Rollout | Sequence[Rollout],
    out: str | Path,
    size: tuple[int, int] = DEFAULT_SIZE,
    fps: float | None = None,
    seconds: float | None = None,
    progress: bool = True,
    *,
    reports: Sequence | None = None,
    shadows: bool = False,
    reflections: bool = False,
    timings: dict | None = None,
) -> Path:
    """Render ``rollouts`` (one skeleton) into the video ``out`` (``.mp4`` or ``.gif``).

    ``size``: (width, height) in pixels; ``fps``: the video's frame rate (default: the first
    rollout's, or a whole fraction of it at most 30; every rollout is sampled at the nearest
    frame); ``seconds``: keep at most the first ``seconds`` of the video (observed part
    included); ``reports``: the rollouts' :func:`sim.plausibility.score` reports, one per
    rollout (default: scored here; without reference statistics the strip says so);
    ``shadows``, ``reflections``: off by default (each costs a render pass). ``timings``, if
    given, receives the seconds spent setting up, rendering the frames and finishing the file,
    and the number of frames."""
    started = time.perf_counter()
    path, ext, width, height = _check_output(out, size)
    plan = prepare(rollouts, (width, height), fps, seconds, reports)
    fps = plan.fps

    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = temporary_beside(path, ext)
    os.close(fd)
    tmp = Path(tmp_name)
    renderer = writer = None
    try:
        renderer = open_renderer(plan.scene.model, *reversed(plan.scene.grid.viewport))
        flags = renderer.scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = bool(shadows)
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = bool(reflections)
        writer = _writer(tmp, ext, width, height, fps)
        set_up = time.perf_counter()
        _frames(renderer, plan, height, writer, progress)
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
                       finish_s=time.perf_counter() - rendered,
                       frames=plan.timeline.frames, fps=plan.fps)  # fmt: skip
    return path


def _right_text(body: _Body, clock: float, frame_index: int) -> str:
    """The title bar's value: the naturalness of the second on screen."""
    if clock < 0:
        return "observed"
    if body.truth and frame_index >= len(body.qpos) - 1:
        return "ended"
    k = int(clock)
    if not body.scores:
        return "no score"
    return f"score {body.scores[min(k, len(body.scores) - 1)]:.0f}"


def _frames(renderer: mujoco.Renderer, plan: Plan, height: int, writer,
            progress: bool) -> None:  # fmt: skip
    """The frame loop: per panel only ``mj_kinematics`` and one render of the panel's
    viewport; one scene, option and camera for the whole video."""
    scene, timeline, strip = plan.scene, plan.timeline, plan.strip
    model, grid, shots = scene.model, scene.grid, scene.shots
    mats = {name: model.material(name).id for name in shapes.MATERIALS if _has(model, name)}
    cam_id = model.camera("hmrsim_view").id
    data = mujoco.MjData(model)
    # Lights hang in the world body: placed once (mj_camlight), they never move.
    mujoco.mj_kinematics(model, data)
    mujoco.mj_camlight(model, data)
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
    camera.fixedcamid = cam_id
    option = mujoco.MjvOption()
    H, W = renderer.height, renderer.width
    frame = np.empty((height, strip.width, 3), dtype=np.uint8)
    frame[:] = overlay.to_u8(overlay.BACKGROUND)  # gaps between panels keep it
    view = np.empty((H, W, 3), dtype=np.uint8)
    strip_y = height - strip.height
    with tqdm(total=timeline.frames, desc="render", unit="frame", disable=not progress,
              leave=False) as bar:  # fmt: skip
        for n in range(timeline.frames):
            clock = float(timeline.clock[n])
            for i, b in enumerate(plan.bodies):
                t = timeline.index[n, i]
                data.qpos[:] = b.qpos[t]
                placed = scene.placed[i]
                if placed is not None:
                    data.mocap_pos[:] = placed.pos[n]
                    data.mocap_quat[:] = placed.quat[n]
                mujoco.mj_kinematics(model, data)
                _colour(model, mats, OBSERVED_RGB if clock < 0 else b.rgb)
                # The camera is ours: written where mj_camlight would put a model camera.
                data.cam_xpos[cam_id] = shots.pos[n, i]
                data.cam_xmat[cam_id] = shots.mat
                renderer.update_scene(data, camera, option)
                _draw_trail(renderer.scene, scene, b, t)
                renderer.render(out=view)
                x, y = grid.origin(i)
                frame[y + grid.title : y + grid.title + H, x : x + W] = view
                overlay.draw_title(frame, plan.font, b.title, _right_text(b, clock, t), x, y,
                                   grid.width, grid.title, clock >= 0)  # fmt: skip
            strip.draw(frame, strip_y, clock)
            writer.send(frame)
            bar.update()


def _draw_trail(mjv: mujoco.MjvScene, scene, body: _Body, t: int) -> None:
    """The body's recent ground track as flat discs on the floor, added to the panel's scene
    after its own geoms: where observed grey, where forecast the panel's colour, both muted
    toward the floor's so that the trail never outshines (or is taken for) the body."""
    points, seen = trail_points(body.positions[:, 0], t, body.fps, scene.up, scene.floor,
                                body.observed)  # fmt: skip
    radius = 0.02 * scene.size
    mat = _level_mat(scene.up)
    for p, obs in zip(points, seen, strict=True):
        if mjv.ngeom >= mjv.maxgeom:
            return
        rgb = TRAIL_MIX * np.asarray(OBSERVED_RGB if obs else body.rgb) + (1 - TRAIL_MIX) * FLOOR
        mujoco.mjv_initGeom(mjv.geoms[mjv.ngeom], mujoco.mjtGeom.mjGEOM_CYLINDER,
                            np.array([radius, radius, radius * 0.05]),
                            p + scene.up * radius * 0.1, mat, np.array([*rgb, 1.0]))  # fmt: skip
        mjv.ngeom += 1


TRAIL_MIX = 0.3
FLOOR = np.asarray(scene_module.FLOOR_RGB[1])


def _level_mat(up: np.ndarray) -> np.ndarray:
    """A row-major 3x3 rotation whose z axis is ``up`` (a disc lying on the floor)."""
    x = np.cross([0.0, 1.0, 0.0] if abs(up[1]) < 0.9 else [1.0, 0.0, 0.0], up)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(up, x), up], axis=-1).reshape(9)


def _has(model: mujoco.MjModel, material: str) -> bool:
    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_MATERIAL, material) >= 0


def _colour(model: mujoco.MjModel, mats: dict[str, int], rgb) -> None:
    """The panel's colour on the body, a lighter tint on its accents (fins); set just before
    the panel's geoms are copied into the scene."""
    model.mat_rgba[mats[shapes.BODY], :3] = rgb
    if shapes.ACCENT in mats:
        model.mat_rgba[mats[shapes.ACCENT], :3] = 0.55 * np.asarray(rgb) + 0.45
