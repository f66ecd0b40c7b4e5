"""``sim.video`` and ``hmrsim render``: panels that keep their bodies in view (50 s fish and mouse
forecasts at the default size, checked from the cameras and from the pixels), the observed part
marked, the score strip, the rest frame skipped, the GIF path, atomic writing, user errors."""

from __future__ import annotations

from pathlib import Path

import imageio_ffmpeg
import numpy as np
import pytest

from forecast import kinematics, poses, shipped
from forecast import skeleton as skeletons
from forecast.datasets import load_path
from forecast.datasets.animals import read_tracks
from forecast.errors import UserError
from forecast.forecaster import Forecaster
from forecast.rollout import Rollout
from sim import framing, offscreen, scene, shapes
from sim import video as sim_video
from sim.cli import main
from sim.report import Report

SIZE = (320, 240)
ORANGE = sim_video.PALETTE[0]  # the first forecast's colour


@pytest.fixture(scope="module")
def cmu_rollout(data_dir: Path) -> Rollout:
    """10 observed and 20 forecast frames of a real CMU walk (every 2nd frame: 30 fps); its
    first frame is the recording's T-pose."""
    sk = skeletons.get("cmu")
    path = data_dir / "cmu_mocap_expmap" / "test" / "walking" / "walking_1.txt"
    data = np.loadtxt(path, delimiter=",")[::2][:30]
    data[:, :3] *= 70.0
    free = kinematics.pack(poses.expmap_to_lie(data, sk), sk)
    rng = np.random.default_rng(0)
    forecast = free[10:] + np.cumsum(rng.normal(0.0, 0.02, free[10:].shape), axis=0)
    return Rollout(sk, 30.0, free[:10], forecast, "noisy", ground_truth=free[10:])


@pytest.fixture(scope="module")
def mouse_rollout(data_dir: Path) -> Rollout:
    """A position-space rollout of raw mouse tracks (bones stretch): 8 observed, 12 forecast."""
    tracks = read_tracks(data_dir / "animals" / "Mouse" / "S2.txt", 5)[:20]
    flat = tracks.reshape(len(tracks), -1)
    return Rollout(skeletons.get("mouse"), 25.0, flat[:8], flat[8:], "tracks",
                   ground_truth=flat[8:], space="positions")  # fmt: skip


def _frames(path: Path):
    """The frames of a video, one at a time, through imageio-ffmpeg's reader."""
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = reader.__next__()
    w, h = meta["size"]
    for f in reader:
        yield np.frombuffer(f, dtype=np.uint8).reshape(h, w, 3)


def _body_pixels(frame: np.ndarray) -> np.ndarray:
    """Pixels of a body: bright or saturated (the slate floor and the dark sky are neither)."""
    r, g, b = frame[..., 0], frame[..., 1], frame[..., 2]
    top = np.maximum(np.maximum(r, g), b)  # channel by channel: faster than max(axis=-1)
    low = np.minimum(np.minimum(r, g), b)
    return (top >= 150) | (top - low >= 70)  # uint8: top >= low, so no wrap


def _colour_pixels(frame: np.ndarray, rgb) -> int:
    """Pixels of hue ``rgb``, lit or shaded: each channel in proportion to the colour's."""
    f = frame.astype(float)
    target = np.asarray(rgb) / max(rgb)
    scale = f.max(axis=-1, keepdims=True)
    close = np.abs(f / np.maximum(scale, 1) - target).max(axis=-1) < 0.18
    return int((close & (scale[..., 0] > 60)).sum())


def _viewports(plan: sim_video.Plan) -> list[tuple[slice, slice]]:
    grid = plan.scene.grid
    w, h = grid.viewport
    out = []
    for i in range(len(plan.bodies)):
        x, y = grid.origin(i)
        out.append((slice(y + grid.title, y + grid.title + h), slice(x, x + w)))
    return out


def _panel_counts(path: Path, plan: sim_video.Plan) -> np.ndarray:
    """Body pixels per frame and panel, ``(frames, panels)``."""
    ports = _viewports(plan)
    counts = []
    for f in _frames(path):
        body = _body_pixels(f)
        counts.append([int(np.count_nonzero(body[r, c])) for r, c in ports])
    return np.array(counts)


def _hidden_bodies(monkeypatch) -> None:
    """Render the same shots with every body's geoms in a group the scene does not draw."""
    scene_model = scene.scene_model

    def hidden(*args, **kwargs):
        model = scene_model(*args, **kwargs)
        model.geom_group[model.geom_bodyid > 0] = 5
        return model

    monkeypatch.setattr(scene, "scene_model", hidden)


@pytest.fixture(scope="module")
def cmu_video(cmu_rollout, tmp_path_factory):
    return sim_video.render(cmu_rollout, tmp_path_factory.mktemp("render") / "walk.mp4",
                            size=SIZE, progress=False)  # fmt: skip


def test_mp4_has_the_frames_and_size(cmu_video):
    # 10 observed + 20 forecast frames at 30 fps, less the T-pose the recording opens on.
    frames, secs = imageio_ffmpeg.count_frames_and_secs(str(cmu_video))
    assert frames == 29 and secs == pytest.approx(29 / 30, abs=0.05)
    meta = imageio_ffmpeg.read_frames(str(cmu_video)).__next__()
    assert tuple(meta["size"]) == SIZE and meta["codec"].startswith("h264")


def test_the_rest_pose_the_recording_opens_on_is_not_shown(cmu_rollout):
    plan = sim_video.prepare(cmu_rollout, SIZE)
    assert [sim_video._rest_frames(b) for b in plan.bodies] == [1, 1]
    assert plan.timeline.index[0].tolist() == [1, 1]  # the first frame after the T-pose
    assert plan.timeline.clock[0] == pytest.approx(-9 / 30)


def test_each_panel_shows_its_body_in_its_colour(cmu_video, cmu_rollout, tmp_path, monkeypatch):
    plan = sim_video.prepare(cmu_rollout, SIZE)
    assert [b.title.name for b in plan.bodies] == ["ground truth", "noisy"]
    counts = _panel_counts(cmu_video, plan)
    _hidden_bodies(monkeypatch)
    empty = _panel_counts(sim_video.render(cmu_rollout, tmp_path / "empty.mp4", size=SIZE,
                                           progress=False), plan)  # fmt: skip
    # The floor and sky alone have (almost) no body pixels; every panel, every frame, has a body.
    assert empty.max() < 10
    assert counts.min() > 150
    # Observed frames: both bodies in the neutral colour; forecast frames: the method's colour in
    # its own panel only, the ground truth near-white.
    (truth_rows, truth_cols), (noisy_rows, noisy_cols) = _viewports(plan)
    frames = list(_frames(cmu_video))
    first_forecast = int(np.flatnonzero(plan.timeline.clock >= 0)[0])
    assert max(_colour_pixels(f[noisy_rows, noisy_cols], ORANGE) for f in
               frames[: first_forecast - 1]) < 5  # fmt: skip
    assert min(_colour_pixels(f[noisy_rows, noisy_cols], ORANGE) for f in
               frames[first_forecast + 1 :]) > 100  # fmt: skip
    assert max(_colour_pixels(f[truth_rows, truth_cols], ORANGE) for f in frames) < 5
    bright = [(f[truth_rows, truth_cols].min(axis=-1) > 170).sum() for f in frames]
    assert min(bright[first_forecast + 1 :]) > 60


def test_the_strip_draws_the_timeline_so_far(cmu_rollout, tmp_path):
    # A report of the rollout's own: the strip and the title bars take its per-second scores.
    report = Report({"timeline": {"second": [1], "score": [40.0]}})
    plan = sim_video.prepare(cmu_rollout, SIZE, reports=[report])
    assert plan.bodies[1].scores == [40.0]
    out = sim_video.render(cmu_rollout, tmp_path / "walk.mp4", size=SIZE, progress=False,
                           reports=[report])  # fmt: skip
    frames = list(_frames(out))
    strip = [f[-plan.strip.height :, plan.strip.clock_w :] for f in frames]
    orange = [_colour_pixels(s, ORANGE) for s in strip]
    first_forecast = int(np.flatnonzero(plan.timeline.clock >= 0)[0])
    assert max(orange[:first_forecast]) < 3  # nothing drawn before the forecast
    assert orange[-1] > orange[first_forecast + 3] > 0  # the line grows with the clock
    with pytest.raises(UserError, match="2 reports for 1 rollouts"):
        sim_video.prepare(cmu_rollout, SIZE, reports=[report, report])


def _shipped_rollouts(species: str, seconds: float = 50.0) -> list[Rollout]:
    """50 s forecasts by the shipped HMR checkpoint and by zero velocity on the shipped
    recording, with its continuation as the ground truth."""
    asset = {"fish": "fish_s6.npz", "mouse": "mouse_s2.npz"}[species]
    motion = load_path(shipped.data_path(asset))[0]
    out = []
    for fc in (Forecaster.load(f"{species}_hmr"),
               Forecaster.zero_velocity(motion.skeleton, motion.fps)):  # fmt: skip
        observed = motion.free[: fc.observed]
        out.append(fc.predict(observed, seconds=seconds, ground_truth=motion.free[fc.observed :]))
    return out


@pytest.mark.parametrize("species", ["fish", "mouse"])
def test_50_s_forecasts_keep_every_body_in_view(species, tmp_path):
    rollouts = _shipped_rollouts(species)
    plan = sim_video.prepare(rollouts, sim_video.DEFAULT_SIZE)
    assert plan.timeline.clock[-1] >= 49.9
    # From the cameras: every outline point of every panel projects inside its viewport.
    shots = plan.scene.shots
    for i, outline in enumerate(plan.scene.outlines):
        uv = framing.project(outline, shots.pos[:, i], shots.mat, shots.focal, shots.width,
                             shots.height)  # fmt: skip
        assert np.isfinite(uv).all()
        assert (uv >= 0).all() and (uv[..., 0] <= shots.width).all()
        assert (uv[..., 1] <= shots.height).all()
    # One scale: every panel's camera as far from its body (along the view) as the others'.
    back = shots.mat.reshape(3, 3)[:, 2]
    depths = [np.median((shots.pos[:, i] - o.mean(1)) @ back)
              for i, o in enumerate(plan.scene.outlines)]  # fmt: skip
    assert max(depths) < 1.15 * min(depths)
    # From the pixels of the video rendered with the defaults: a body in every panel, every frame.
    out = sim_video.render(rollouts, tmp_path / f"{species}.mp4", progress=False)
    counts = _panel_counts(out, plan)
    assert counts.shape == (plan.timeline.frames, 3)
    assert counts.min() > 100, np.unravel_index(counts.argmin(), counts.shape)


def test_cameras_follow_a_body_that_jumps():
    # A body that walks, then teleports 20 sizes away: the camera may not lose it at the jump.
    t = np.arange(200)[:, None, None]
    points = np.concatenate([np.zeros((200, 1, 3)), np.ones((200, 1, 3))], axis=1) + 0.01 * t
    points[100:, :, 0] += 20.0
    R = framing.axes(np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]), 45.0, 0.0)
    shots = framing.follow([points, points * 0.5], R, 25.0, 200, 150, 0.1, 0.5)
    for i, p in enumerate([points, points * 0.5]):
        uv = framing.project(p, shots.pos[:, i], shots.mat, shots.focal, 200, 150)
        assert (uv >= 0).all() and (uv[..., 0] <= 200).all() and (uv[..., 1] <= 150).all()
    # Far from the jump the camera moves smoothly: no step bigger than the body's.
    steps = np.linalg.norm(np.diff(shots.pos[:60, 0], axis=0), axis=-1)
    assert steps.max() < 0.05


def test_grid_fits_the_frame():
    for n in range(1, 7):
        g = framing.grid(n, 640, 480, 20, 80)
        assert g.cols * g.rows >= n
        x, y = g.origin(n - 1)
        assert x + g.width <= 640 and y + g.height <= 480 - 80
    assert (framing.grid(4, 640, 480, 20, 80).cols, framing.grid(3, 640, 480, 20, 80).rows) == (
        2,
        2,
    )
    with pytest.raises(UserError, match="too small"):
        sim_video.layout(6, 16, 16)


def test_animal_shapes_have_head_and_tail_where_the_data_put_them():
    up = np.array([0.0, 0.0, 1.0])
    fish = skeletons.get("fish")
    chain = np.zeros((1, fish.num_joints, 3))
    chain[0, :, 0] = np.cumsum(fish.lengths)  # snout at x = 0, the tail towards +x
    placed = shapes.for_species("fish", fish.lengths[1:]).poses(chain, up, -1e3)
    eyes = [
        k for k, p in enumerate(shapes.fish(fish.lengths[1:]).parts) if p.material == "hmrsim_eye"
    ]
    assert all(placed.pos[0, k, 0] < 0.1 * fish.size for k in eyes)  # eyes at the snout
    assert placed.outline[0, :, 0].max() > chain[0, -1, 0] + 0.1 * fish.size  # a tail fin
    mouse = skeletons.get("mouse")
    spine = np.zeros((1, mouse.num_joints, 3))
    spine[0, :, 0] = np.cumsum(mouse.lengths)  # tail base at 0, the nose towards +x
    shape = shapes.for_species("mouse", mouse.lengths[1:])
    placed = shape.poses(spine, up, -0.1 * mouse.size)
    ears = [k for k, p in enumerate(shape.parts) if p.material == "hmrsim_skin"
            and p.kind == shapes._ELLIPSOID and p.size[0] < p.size[1]]  # fmt: skip
    assert len(ears) == 2 and all(placed.pos[0, k, 2] > 0.05 * mouse.size for k in ears)
    assert all(placed.pos[0, k, 0] > spine[0, -2, 0] for k in ears)  # on the head
    tail_end = placed.pos[0, -1]  # the last of the tail's capsules
    assert tail_end[0] < -0.5 * mouse.size and tail_end[2] < 0  # behind, down on the floor
    # The outline is every part's box: it holds each part's centre and reaches past it.
    assert placed.outline.shape == (1, 8 * len(shape.parts), 3)
    assert placed.outline[0, :, 0].min() < tail_end[0] < placed.outline[0, :, 0].max()
    assert shapes.for_species("human", np.ones(3)) is None


def test_positions_rollout_as_gif(mouse_rollout, tmp_path):
    plan = sim_video.prepare(mouse_rollout, (160, 120))
    assert [b.title.name for b in plan.bodies] == ["ground truth", "tracks (fitted)"]
    out = tmp_path / "mouse.gif"
    assert main(["render", str(_save(mouse_rollout, tmp_path / "m.npz")), "-o", str(out),
                 "--size", "160x120", "--quiet"]) == 0  # fmt: skip
    import imageio.v3 as iio

    video = iio.imread(out, index=None)
    assert video.shape[:3] == (20, 120, 160)
    assert all(f[..., :3].std() > 5 for f in video)
    assert oct(out.stat().st_mode & 0o777) != oct(0o600)  # not the temporary file's mode


def _save(rollout: Rollout, path: Path) -> Path:
    rollout.save(path)
    return path


def test_two_rollouts_share_the_video_and_the_ground_truth_once(cmu_rollout, tmp_path):
    other = Rollout(cmu_rollout.skeleton, cmu_rollout.fps, cmu_rollout.observed,
                    np.repeat(cmu_rollout.observed[-1:], 25, axis=0), "zero_velocity")  # fmt: skip
    plan = sim_video.prepare([cmu_rollout, other], SIZE)
    assert [b.title.name for b in plan.bodies] == ["ground truth", "noisy", "zero_velocity"]
    a, b = _save(cmu_rollout, tmp_path / "a.npz"), _save(other, tmp_path / "b.npz")
    out = tmp_path / "both.mp4"
    code = main(["render", str(a), str(b), "-o", str(out), "--size", "160x120", "--fps", "15",
                 "--quiet"])  # fmt: skip
    assert code == 0
    # The longer forecast sets the length: 9 observed (after the T-pose) + 25 forecast frames at
    # 30 fps, shown at 15 fps.
    assert imageio_ffmpeg.count_frames_and_secs(str(out))[0] == round(34 / 30 * 15)


def test_video_fps_is_a_whole_fraction_of_the_rollout_at_most_30():
    assert [sim_video._video_fps(f) for f in (25.0, 30.0, 50.0, 60.0, 120.0)] == [
        25.0, 30.0, 25.0, 30.0, 30.0,
    ]  # fmt: skip


def test_a_failed_render_leaves_no_file_and_keeps_the_old_one(cmu_rollout, tmp_path, monkeypatch):
    out = tmp_path / "walk.mp4"
    out.write_bytes(b"the previous video")
    calls = []
    draw = sim_video.overlay.Strip.draw

    def crash(*args, **kwargs):
        calls.append(1)
        if len(calls) == 5:
            raise RuntimeError("boom")
        return draw(*args, **kwargs)

    monkeypatch.setattr(sim_video.overlay.Strip, "draw", crash)
    with pytest.raises(RuntimeError, match="boom"):
        sim_video.render(cmu_rollout, out, size=SIZE, progress=False)
    assert out.read_bytes() == b"the previous video"
    assert [p.name for p in tmp_path.iterdir()] == ["walk.mp4"]


def test_no_opengl_is_one_user_error_naming_the_packages(cmu_rollout, tmp_path, monkeypatch):
    def missing(backend):
        raise ImportError(f"no {backend} here")

    monkeypatch.setattr(offscreen, "_gl_class", missing)
    monkeypatch.setattr(offscreen, "_forget_pyopengl", lambda: None)
    monkeypatch.setattr(offscreen, "_working_backend", None)
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.setenv("PYOPENGL_PLATFORM", "egl")  # restored afterwards, like MUJOCO_GL
    with pytest.raises(UserError) as info:
        sim_video.render(cmu_rollout, tmp_path / "x.mp4", size=SIZE, progress=False)
    message = str(info.value)
    assert "libegl1" in message and "libosmesa6" in message and "egl: no egl here" in message
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "extra, message",
    [
        (["-o", "{tmp}/x.avi"], "unknown video format '.avi'"),
        (["-o", "{tmp}/x"], "unknown video format '(none)'"),
        (["-o", "{tmp}/x.mp4", "--size", "640by480"], "expected WIDTHxHEIGHT"),
        (["-o", "{tmp}/x.mp4", "--size", "161x120"], "even width and height"),
        (["-o", "{tmp}/x.mp4", "--size", "8x8"], "16 to 4096"),
        (["-o", "{tmp}/x.mp4", "--size", "16x16"], "too small"),
        (["-o", "{tmp}/x.mp4", "--fps", "0"], "a frame rate must be above 0"),
        (["-o", "{tmp}/x.mp4", "--seconds", "inf"], "seconds must be above 0"),
    ],
)
def test_cli_errors_exit_2(cmu_rollout, tmp_path, capsys, extra, message):
    path = _save(cmu_rollout, tmp_path / "a.npz")
    try:
        code = main(["render", str(path), *[e.format(tmp=tmp_path) for e in extra]])
    except SystemExit as exc:  # usage errors, as argparse reports them
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2 and message in err and err.count("\n") == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.npz"]


def test_cli_rejects_rollouts_of_different_skeletons(cmu_rollout, mouse_rollout, tmp_path, capsys):
    a, b = _save(cmu_rollout, tmp_path / "a.npz"), _save(mouse_rollout, tmp_path / "b.npz")
    code = main(["render", str(a), str(b), "-o", str(tmp_path / "x.mp4")])
    err = capsys.readouterr().err
    assert code == 2 and "must share their skeleton" in err and "'mouse'" in err


def test_bench_runs_small():
    from bench import render as bench

    result = bench.run(frames=12, size=(160, 120), bodies=2, cores=1)
    assert result["frames"] == 12 + bench.OBSERVED and result["cores"] == 1
    assert result["seconds"] > 0 and result["target_per_50s"] is None
    assert result["seconds_per_50s"] == pytest.approx(
        result["seconds"] * 50 / result["video_seconds"]
    )
    table = bench.format_table(result)
    assert "per 50 s of video" in table and "frames" in table
