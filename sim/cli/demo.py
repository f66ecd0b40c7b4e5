"""``hmrsim demo``: forecast, score and render 50 s for a human, a fish and a mouse from data
and checkpoints shipped inside the package."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from forecast.errors import UserError
from sim import demo
from sim.cli.arguments import Subparsers, add_threads_option, seconds_arg, seconds_or_zero_arg
from sim.video import DEFAULT_SIZE

NAME = "demo"


def register(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(
        NAME,
        help="forecast, score and render 50 s for a human, a fish and a mouse",
        description=(
            "Run the whole pipeline on recordings and pretrained checkpoints shipped inside the "
            "package: forecast 50 s with HMR, Res-GRU and zero-velocity, score every rollout, "
            "render one video per species (a panel per body, with its per-second naturalness), "
            "and write report.json and summary.md."
        ),
    )
    p.add_argument("--out", default="demo_out", help="output folder (default demo_out)")
    p.add_argument("--species", default="all", choices=[*demo.SPECIES, "all"])
    p.add_argument("--seconds", type=seconds_arg, default=50.0, help="forecast length (default 50)")
    p.add_argument("--video-seconds", type=seconds_or_zero_arg, default=20.0,
                   help="length of each video (default 20; 0: the whole forecast)")  # fmt: skip
    size = "x".join(map(str, DEFAULT_SIZE))
    p.add_argument("--size", default=size, help=f"video size (default {size})")
    p.add_argument("--quiet", action="store_true", help="no progress lines or bars")
    add_threads_option(p, "forecast")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    species = tuple(demo.SPECIES) if args.species == "all" else (args.species,)
    width, _, height = args.size.partition("x")
    try:
        size = (int(width), int(height))
    except ValueError:
        raise UserError(f"--size {args.size!r}: expected WIDTHxHEIGHT") from None
    video_seconds = None if args.video_seconds <= 0 else args.video_seconds
    progress = not args.quiet and sys.stderr.isatty()  # no bar noise in logs
    log = None if args.quiet else (lambda line: print(line, file=sys.stderr, flush=True))
    report = demo.run(args.out, species, args.seconds, video_seconds, size, progress, args.threads,
                      log)  # fmt: skip
    print(demo.summary_markdown(report))
    print(f"wrote {Path(args.out).resolve()}: report.json, summary.md, rollouts, scores, videos")
    return 0
