"""``sim.video`` and ``hmrsim render``: short videos of real rollouts (frame count, size, bodies
visible, the observed part marked), the GIF path, atomic writing, and the user errors."""

from __future__ import annotations

from pathlib import Path

import imageio_ffmpeg
import numpy as np
import pytest

from forecast import kinematics
from forecast import skeleton as skeletons
from forecast.datasets.animals import read_tracks
from forecast.errors import UserError
from forecast.rollout import Rollout
from sim import video as sim_video
from sim.cli import main

SIZE = (160, 120)
ORANGE = np.array(sim_video.PALETTE[0]) * 255  # the first forecast's colour


@pytest.fixture(scope="module")
def cmu_rollout(data_dir: Path) -> Rollout:
    """10 observed and 20 forecast frames of a real CMU walk (every 2nd frame: 30 fps)."""
    sk = skeletons.get("cmu")
    path = data_dir / "cmu_mocap_expmap" / "test" / "walking" / "walking_1.txt"
    data = np.loadtxt(path, delimiter=",")[::2][:30]
    data[:, :3] *= 70.0
    free = kinematics.pack(kinematics.expmap_to_lie(data, sk), sk)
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


def _read(path: Path) -> tuple[dict, np.ndarray]:
    """Every frame of a video, through imageio-ffmpeg's reader."""
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = reader.__next__()
    w, h = meta["size"]
    frames = [np.frombuffer(f, dtype=np.uint8).reshape(h, w, 3) for f in reader]
    return meta, np.stack(frames)


def _orange_pixels(frame: np.ndarray) -> int:
    """Pixels of the first forecast's colour, lit or shaded (the floor and sky are blue-grey)."""
    f = frame.astype(float)
    hue = (f[..., 0] > 1.4 * f[..., 2] + 20) & (f[..., 1] > 0.3 * f[..., 0])
    return int(hue.sum())


def _render_scene(rollout: Rollout, out: Path, hide_bodies: bool = False) -> Path:
    """``rollout`` rendered without text, so that only the scene is in the pixels; with
    ``hide_bodies``, the same shot with the bodies' geoms in a group the camera does not show."""
    scene_model = sim_video._scene_model

    def hidden(*args, **kwargs):
        model = scene_model(*args, **kwargs)
        model.geom_group[model.geom_bodyid > 0] = 5
        return model

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(sim_video, "_overlay", lambda *args, **kwargs: None)
        if hide_bodies:
            patch.setattr(sim_video, "_scene_model", hidden)
        return sim_video.render(rollout, out, size=SIZE, progress=False)


@pytest.fixture(scope="module")
def cmu_video(cmu_rollout, tmp_path_factory):
    return _render_scene(cmu_rollout, tmp_path_factory.mktemp("render") / "walk.mp4")


def test_mp4_has_the_frames_and_size(cmu_video):
    frames, secs = imageio_ffmpeg.count_frames_and_secs(str(cmu_video))
    assert frames == 30 and secs == pytest.approx(1.0, abs=0.05)
    meta, video = _read(cmu_video)
    assert tuple(meta["size"]) == SIZE and video.shape == (30, SIZE[1], SIZE[0], 3)
    assert meta["codec"].startswith("h264")


def test_bodies_are_visible_and_coloured_after_the_observed_part(cmu_video, cmu_rollout,
                                                                 tmp_path):  # fmt: skip
    _, video = _read(cmu_video)
    _, empty = _read(_render_scene(cmu_rollout, tmp_path / "empty.mp4", hide_bodies=True))
    assert all(f.std() > 5 for f in empty)  # not blank: the floor and the sky
    # The same shot without the bodies: every frame shows two bodies' worth of changed pixels.
    changed = (np.abs(video.astype(int) - empty).max(axis=-1) > 40).sum(axis=(1, 2))
    assert changed.min() > 150
    assert all(v.std() > e.std() for v, e in zip(video, empty, strict=True))
    # Observed frames: every body in the neutral colour; forecast frames: the method's colour.
    assert max(_orange_pixels(f) for f in video[:9]) < 5
    assert min(_orange_pixels(f) for f in video[11:]) > 100
    bright = (video[11:].min(axis=-1) > 170).sum(axis=(1, 2))  # the near-white ground truth
    assert bright.min() > 60


def test_observed_frames_have_a_border_and_text(cmu_rollout, tmp_path):
    out = sim_video.render([cmu_rollout], tmp_path / "walk.mp4", size=SIZE, progress=False,
                        seconds=0.5)  # fmt: skip
    _, video = _read(out)
    assert len(video) == 15  # 0.5 s at the rollout's 30 fps
    edge = video[:, 0, SIZE[0] // 2].astype(float)  # the top row, mid-width
    target = np.array(sim_video.BORDER_RGB) * 255
    assert np.abs(edge[:9] - target).max() < 30  # observed: the border
    assert np.abs(edge[11:] - target).max(axis=-1).min() > 30  # forecast: none
    assert sorted(p.name for p in tmp_path.iterdir()) == ["walk.mp4"]  # no temporary file left


def test_positions_rollout_as_gif(mouse_rollout, tmp_path):
    bodies, notes, has_truth = sim_video._bodies([mouse_rollout])
    assert has_truth and [b.label for b in bodies] == ["ground truth", "tracks (fitted)"]
    assert len(notes) == 1 and "fitted to the skeleton" in notes[0]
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


def test_two_rollouts_share_the_scene_and_the_ground_truth_once(cmu_rollout, tmp_path, capsys):
    other = Rollout(cmu_rollout.skeleton, cmu_rollout.fps, cmu_rollout.observed,
                    np.repeat(cmu_rollout.observed[-1:], 25, axis=0), "zero_velocity")  # fmt: skip
    bodies, _, _ = sim_video._bodies([cmu_rollout, other])
    assert [b.label for b in bodies] == ["ground truth", "noisy", "zero_velocity"]
    a, b = _save(cmu_rollout, tmp_path / "a.npz"), _save(other, tmp_path / "b.npz")
    out = tmp_path / "both.mp4"
    code = main(["render", str(a), str(b), "-o", str(out), "--size", "160x120", "--fps", "15",
                 "--quiet"])  # fmt: skip
    assert code == 0
    # The longer forecast sets the length: 10 observed + 25 forecast frames at 30 fps, at 15 fps.
    assert imageio_ffmpeg.count_frames_and_secs(str(out))[0] == round(35 / 30 * 15)


def test_a_failed_render_leaves_no_file_and_keeps_the_old_one(cmu_rollout, tmp_path, monkeypatch):
    out = tmp_path / "walk.mp4"
    out.write_bytes(b"the previous video")
    calls = []

    def crash(*args, **kwargs):
        calls.append(1)
        if len(calls) == 5:
            raise RuntimeError("boom")

    monkeypatch.setattr(sim_video, "_overlay", crash)
    with pytest.raises(RuntimeError, match="boom"):
        sim_video.render(cmu_rollout, out, size=SIZE, progress=False)
    assert out.read_bytes() == b"the previous video"
    assert [p.name for p in tmp_path.iterdir()] == ["walk.mp4"]


def test_no_opengl_is_one_user_error_naming_the_packages(cmu_rollout, tmp_path, monkeypatch):
    def missing(backend):
        raise ImportError(f"no {backend} here")

    monkeypatch.setattr(sim_video, "_gl_class", missing)
    monkeypatch.setattr(sim_video, "_forget_pyopengl", lambda: None)
    monkeypatch.setattr(sim_video, "_working_backend", None)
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


def test_bench_runs_small(monkeypatch):
    from bench import render as bench

    result = bench.run(frames=12, size=(160, 120), bodies=2, cores=1)
    assert result["frames"] == 12 + bench.OBSERVED and result["cores"] == 1
    assert result["seconds"] > 0 and result["target_s"] is None
    assert "frames" in bench.format_table(result)
