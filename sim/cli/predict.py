"""``hmrsim predict``: one long forecast (50 s by default) written as a Rollout file."""

from __future__ import annotations

import argparse
import time

from forecast.forecaster import Forecaster
from forecast.limits import MAX_SECONDS
from forecast.predict import forecast_motion, resolve_input
from sim.cli.arguments import Subparsers, add_threads_option, positive_int, seconds_arg

NAME = "predict"


def register(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(
        NAME,
        help="forecast a recording and write a Rollout file",
        description="Forecast the frames after an observed stretch of a recording (default 50 s).",
        epilog=(
            "examples:\n"
            "  hmrsim predict --model runs/mouse_hmr --input mouse --data-dir "
            "../shared/data/animals -o mouse.npz\n"
            "  hmrsim predict --model zero_velocity --input walk.bvh --start 200 --seconds 10 "
            "-o walk.npz\n"
            "  hmrsim predict --model cmu_hmr --input walking_1.txt --dataset cmu -o walk.npz"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--model", required=True, help="run folder, shipped name, or zero_velocity")
    p.add_argument("--input", required=True, help="a motion file, or a dataset name")
    p.add_argument(
        "--dataset",
        metavar="NAME",
        help="loader of an --input file (default: from its suffix; needed for .txt: h36m, cmu, "
        "fish, mouse)",
    )
    p.add_argument("--data-dir", help="the dataset's folder (when --input is a dataset)")
    p.add_argument("--split", default="test", choices=["train", "test"],
                   help="which split of the dataset (default test)")  # fmt: skip
    p.add_argument("--sequence", help="which sequence of the dataset (name or index)")
    p.add_argument("--start", type=positive_int,
                   help="first forecast frame (default: after the observed frames)")  # fmt: skip
    p.add_argument("--seconds", type=seconds_arg, default=50.0,
                   help=f"forecast length (default 50, at most {MAX_SECONDS:g})")  # fmt: skip
    p.add_argument("-o", "--output", required=True, help="Rollout file to write (.npz)")
    add_threads_option(p, "forecast")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    motion = resolve_input(args.input, args.data_dir, args.split, args.sequence, args.dataset)
    if args.model == "zero_velocity":
        fc = Forecaster.zero_velocity(motion.skeleton, motion.fps)
    else:
        fc = Forecaster.load(args.model)
    started = time.perf_counter()
    rollout = forecast_motion(fc, motion, args.start, args.seconds, args.threads)
    elapsed = time.perf_counter() - started
    rollout.save(args.output)
    gt = 0 if rollout.ground_truth is None else len(rollout.ground_truth)
    print(
        f"{fc.method}: {len(rollout.predicted)} frames ({args.seconds:g} s at {fc.fps:g} fps) "
        f"after {len(rollout.observed)} observed of {motion.name or motion.source} in "
        f"{elapsed:.2f} s; ground truth for {gt} frames; wrote {args.output}"
    )
    return 0
