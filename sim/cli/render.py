"""``hmrsim render``: a video of one or more Rollout files (the ground truth and each forecast in
its own panel, the per-second naturalness under them); the work is :func:`sim.video.render`,
imported only when the command runs (so that ``hmrsim --help`` opens no OpenGL library)."""

from __future__ import annotations

import argparse
import os
import re
import time
from pathlib import Path

from forecast.errors import UserError
from sim.cli.arguments import Subparsers, add_threads_option, fps_arg, seconds_arg

NAME = "render"


def parse_size(text: str) -> tuple[int, int]:
    """``640x480`` -> ``(640, 480)``."""
    match = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not match:
        raise UserError(f"--size {text!r}: expected WIDTHxHEIGHT, e.g. 640x480")
    return int(match.group(1)), int(match.group(2))


def register(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(
        NAME,
        help="render Rollout files into a video (.mp4 or .gif)",
        description=(
            "Render the ground truth and the forecasts of one or more Rollout files, each in its "
            "own panel with a camera that follows it, with the per-second naturalness score (that "
            "of `hmrsim score` with its default reference) in the title bars and in a strip "
            "under the panels (offscreen: MUJOCO_GL=egl unless set, OSMesa as fallback). All "
            "rollouts must share their skeleton; the ground truth is shown once, from the first "
            "rollout that has it; rollouts are aligned on their first forecast frame."
        ),
        epilog=(
            "examples:\n"
            "  hmrsim render walk_hmr.npz -o walk.mp4\n"
            "  hmrsim render walk_hmr.npz walk_res_gru.npz -o walk.gif --size 480x360 "
            "--seconds 10"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("rollouts", nargs="+", metavar="ROLLOUT.npz", help="Rollout files")
    p.add_argument("-o", "--output", required=True, help="video to write: .mp4 (H.264) or .gif")
    p.add_argument("--size", default="640x480", help="WIDTHxHEIGHT in pixels (default 640x480)")
    p.add_argument("--fps", type=fps_arg,
                   help="frame rate of the video (default: the rollout's, or a whole "
                        "fraction of it at most 30)")  # fmt: skip
    p.add_argument("--seconds", type=seconds_arg, help="keep only the first S seconds of the video")
    p.add_argument("--shadows", action="store_true", help="cast shadows (slower)")
    p.add_argument("--reflections", action="store_true", help="reflect the bodies in the floor")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar or summary line")
    add_threads_option(p, "render", also=", and Mesa's software rasterizer's (LP_NUM_THREADS)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from forecast import rollout as rollouts
    from sim import video

    size = parse_size(args.size)
    out = Path(args.output)
    if out.suffix.lower() not in video.FORMATS:
        # Checked before the rollouts are read, so that a typo costs nothing.
        raise UserError(
            f"-o {out}: unknown video format {out.suffix or '(none)'!r}; use .mp4 or .gif"
        )
    items = [rollouts.load(p) for p in args.rollouts]
    if args.threads is not None:
        os.environ["LP_NUM_THREADS"] = str(args.threads)  # read when the GL context opens
    started = time.perf_counter()
    timings: dict = {}
    path = video.render(
        items, out, size=size, fps=args.fps, seconds=args.seconds, progress=not args.quiet,
        shadows=args.shadows, reflections=args.reflections, timings=timings,
    )  # fmt: skip
    if not args.quiet:
        frames, fps = timings.get("frames", 0), timings.get("fps", 0.0)
        length = f", {frames / fps:.1f} s at {fps:g} fps" if fps else ""
        print(
            f"wrote {path} ({frames} frames{length}, {size[0]}x{size[1]}; rendered in "
            f"{time.perf_counter() - started:.1f} s)"
        )
    return 0
