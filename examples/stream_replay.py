"""Replay a recording in real time through a StreamingForecaster and print each forecast.

A template for a robot's perception node: replace the replay loop with your sensor callback,
and keep one ``StreamingForecaster`` per tracked body::

    python examples/stream_replay.py                     # the shipped mouse recording
    python examples/stream_replay.py walk.npz --model cmu_hmr --speed 2 --frames 200

The recording is anything ``hmrsim`` reads (``forecast.datasets.load_path``: .npz, .bvh, ...);
its frames are pushed with their own timestamps (``--jitter`` adds sensor-like timing noise).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from forecast import StreamingForecaster, shipped
from forecast.datasets import load_path
from forecast.errors import UserError
from forecast.forecaster import model_arrays

DEFAULT_RECORDING = "mouse_s2.npz"


def default_model(skeleton_name: str) -> str:
    """The shipped HMR checkpoint for the recording's skeleton."""
    for name in shipped.checkpoint_names():
        if name.startswith(skeleton_name) and name.endswith("_hmr"):
            return name
    raise UserError(f"no shipped checkpoint for skeleton {skeleton_name!r}; give --model")


def replay(args: argparse.Namespace) -> int:
    source = args.recording or shipped.data_path(DEFAULT_RECORDING)
    motion = load_path(source)[0]
    if args.compile:
        print("compiling the network for this stream (once; seconds to a minute)", flush=True)
    stream = StreamingForecaster.load(args.model or default_model(motion.skeleton.name),
                                      seconds=args.seconds, compile=args.compile)  # fmt: skip
    frames = model_arrays(motion, stream.forecaster.space)[: args.frames]
    # The animals' tracks are in the trackers' own units: "data" says only that.
    unit = "data units" if motion.skeleton.units == "data" else motion.skeleton.units
    rng = np.random.default_rng(0)
    times = np.arange(len(frames)) / motion.skeleton.fps
    times += rng.uniform(-args.jitter, args.jitter, len(times)) / motion.skeleton.fps
    print(f"replaying {len(frames)} frames of {source} through {stream.forecaster.source}")
    started = time.perf_counter()
    for frame, t in zip(frames, np.maximum.accumulate(times), strict=True):
        if args.speed > 0:  # wait for the frame's moment, as a live sensor would deliver it
            time.sleep(max(0.0, started + t / args.speed - time.perf_counter()))
        pushed = time.perf_counter()
        result = stream.push(frame, t)
        latency = 1000 * (time.perf_counter() - pushed)
        if result is None:
            continue
        band = "" if result.bands is None else (
            f", 90 % band at {1000 * (result.times[-1] - t):.0f} ms: "
            f"{np.nanmax(result.bands[0.9][-1]):.1f} {unit} (worst joint)"
        )  # fmt: skip
        carried = f", carried: {', '.join(result.carried)}" if result.carried else ""
        print(f"t={t:7.3f} s  {len(result.frames)} frames to {result.times[-1]:.3f} s"
              f"{band}{carried}  ({latency:.1f} ms)")  # fmt: skip
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("recording", nargs="?", help=f"motion file (default: the shipped "
                        f"{DEFAULT_RECORDING})")  # fmt: skip
    parser.add_argument("--model", help="run folder or shipped checkpoint (default: the "
                        "recording's skeleton's HMR)")  # fmt: skip
    parser.add_argument("--seconds", type=float, default=0.4, help="forecast length (0.4)")
    parser.add_argument("--speed", type=float, default=1.0,
                        help="replay speed: 1 real time, 0 as fast as possible")  # fmt: skip
    parser.add_argument("--frames", type=int, default=None, help="replay only the first N frames")
    parser.add_argument("--jitter", type=float, default=0.2,
                        help="timestamp noise, in frames (0.2)")  # fmt: skip
    parser.add_argument(
        "--compile",
        action="store_true",
        help="compile the network first (faster pushes; needs a C++ compiler)",
    )
    args = parser.parse_args(argv)
    try:
        return replay(args)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
