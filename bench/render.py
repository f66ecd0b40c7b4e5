"""Time to render a 50 s forecast video (``hmrsim render``) on a small CPU-only machine.

Protocol: the ground truth and three forecasts of a walking human (4 panels, as in the demo's
videos), 50 s at 25 fps (1,250 frames) after 50 observed frames, at the default size (640x480),
H.264 mp4, no shadows or reflections (the defaults). The motion is the seeded
``synthetic-human`` walk on the ``h36m`` skeleton, so the benchmark needs no data: the truth is
one walk, the forecasts are that walk with a growing random drift on every joint angle (a
forecast that goes wrong slowly; again with the drift shifted across the joints) and the last
observed pose held (zero velocity). There are no reference statistics for ``h36m``, so no
scoring is timed.

Measured end to end, from Rollout objects to the finished file (:func:`sim.video.render`:
driving the model, the OpenGL context, every frame, encoding, the rename), in a fresh process
(spawned) pinned to ``cores`` CPUs (``sched_setaffinity``) with Mesa's llvmpipe told to use as
many threads (``LP_NUM_THREADS``), so that the figure is that of a machine with that many cores
even on a bigger one. The Python start-up and imports of the ``hmrsim`` command are not counted.
Reported: the seconds, and the seconds per 50 s of video. Target: 45 s per 50 s of video on 2
cores (the demo renders its three 20 s videos, about 62 s of video, in at most 60 s). The median
of ``repeats`` runs (other processes only ever slow a run).

Use: ``hmrsim bench render [--frames N] [--size 640x480] [--bodies 4] [--cores 2]
[--repeats 1] [--json OUT]``, or :func:`run` from Python.
"""

from __future__ import annotations

import multiprocessing
import os
import platform
import statistics
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from forecast import poses

TARGET_PER_50S = 45.0
OBSERVED = 50
FPS = 25.0
DEFAULT_SIZE = (640, 480)  # sim.video.DEFAULT_SIZE, without importing MuJoCo to parse arguments


def _rollouts(frames: int, bodies: int) -> list:
    """Ground truth plus ``bodies - 1`` forecasts (see the module docstring)."""
    import numpy as np

    from forecast import kinematics
    from forecast import skeleton as skeletons
    from forecast.datasets import synthetic
    from forecast.rollout import Rollout

    sk = skeletons.get("h36m")
    expmap = synthetic.human_walk(seed=0, frames=OBSERVED + frames, fps=FPS)
    free = kinematics.pack(poses.expmap_to_lie(expmap, sk), sk)
    observed, truth = free[:OBSERVED], free[OBSERVED:]
    rng = np.random.default_rng(0)
    drift = np.cumsum(rng.normal(0.0, 0.004, truth.shape), axis=0)
    drift[:, 3:6] = 0.0  # the root keeps walking: only the joint angles drift
    forecasts = [
        ("drifting", truth + drift),
        ("zero_velocity", np.repeat(observed[-1:], frames, axis=0)),
    ]
    while len(forecasts) < bodies - 1:
        k = len(forecasts)
        forecasts.append((f"drifting_{k}", truth + np.roll(drift, k, axis=1)))
    return [
        Rollout(sk, FPS, observed, pred, name, ground_truth=truth)
        for name, pred in forecasts[: max(bodies - 1, 1)]
    ]


def _pin(cores: int) -> int:
    available = sorted(os.sched_getaffinity(0))
    chosen = available[: max(1, min(cores, len(available)))]
    os.sched_setaffinity(0, chosen)
    return len(chosen)


def _measure(frames: int, size: tuple[int, int], bodies: int, cores: int) -> dict[str, Any]:
    """One run, in the spawned process."""
    # Before any OpenGL library is loaded: llvmpipe sizes its thread pool once.
    os.environ["LP_NUM_THREADS"] = str(cores)
    used = _pin(cores)
    from sim import video

    items = _rollouts(frames, bodies)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "bench.mp4"
        timings: dict[str, Any] = {}
        started = time.perf_counter()
        video.render(items, out, size=size, progress=False, timings=timings)
        total = time.perf_counter() - started
        size_bytes = out.stat().st_size
    return {
        "seconds": total,
        "setup_s": timings["setup_s"],
        "frames_s": timings["frames_s"],
        "finish_s": timings["finish_s"],
        "frames": timings["frames"],
        "cores_used": used,
        "file_bytes": size_bytes,
    }


def run(
    frames: int = 1250,
    size: tuple[int, int] = DEFAULT_SIZE,
    bodies: int = 4,
    cores: int = 2,
    repeats: int = 1,
) -> dict[str, Any]:
    """Render the benchmark video ``repeats`` times, each in a fresh process; the figures."""
    ctx = multiprocessing.get_context("spawn")
    runs = []
    for _ in range(max(1, repeats)):
        with ProcessPoolExecutor(max_workers=1, mp_context=ctx) as pool:
            runs.append(pool.submit(_measure, frames, tuple(size), bodies, cores).result())
    best = sorted(runs, key=lambda r: r["seconds"])[len(runs) // 2]  # the median run
    seconds = statistics.median(r["seconds"] for r in runs)
    video_seconds = best["frames"] / FPS
    return {
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
            "cpus": os.cpu_count(),
            "load_average": list(os.getloadavg()),
        },
        "frames": best["frames"],
        "video_seconds": video_seconds,
        "size": f"{size[0]}x{size[1]}",
        "bodies": bodies,
        "cores": best["cores_used"],
        "repeats": len(runs),
        "seconds": seconds,
        "seconds_per_50s": seconds * 50.0 / video_seconds,
        "setup_s": best["setup_s"],
        "frames_s": best["frames_s"],
        "finish_s": best["finish_s"],
        "ms_per_frame": 1e3 * best["frames_s"] / best["frames"],
        "file_bytes": best["file_bytes"],
        "target_per_50s": TARGET_PER_50S if tuple(size) == DEFAULT_SIZE and bodies == 4 else None,
        "all_seconds": [r["seconds"] for r in runs],
    }


def format_table(result: dict[str, Any]) -> str:
    rows = [
        ("video", f"{result['frames']} frames ({result['video_seconds']:g} s), {result['size']}, "
                  f"{result['bodies']} bodies"),
        ("cores", str(result["cores"])),
        ("total", f"{result['seconds']:.2f} s (median of {result['repeats']})"),
        ("per 50 s", f"{result['seconds_per_50s']:.2f} s per 50 s of video"),
        ("set-up", f"{result['setup_s']:.2f} s (driving the model, OpenGL context, ffmpeg)"),
        ("frames", f"{result['frames_s']:.2f} s ({result['ms_per_frame']:.1f} ms a frame)"),
        ("finish", f"{result['finish_s']:.2f} s"),
        ("file", f"{result['file_bytes'] / 1e6:.2f} MB"),
        ("load", " ".join(f"{x:.1f}" for x in result["machine"]["load_average"])),
    ]  # fmt: skip
    if result["target_per_50s"] is not None:
        ok = "met" if result["seconds_per_50s"] <= result["target_per_50s"] else "MISSED"
        rows.append(("target", f"{result['target_per_50s']:g} s per 50 s of video: {ok}"))
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)
