"""``hmrsim curves``: training runs' validation loss beside zero-velocity's, as a PNG."""

from __future__ import annotations

import argparse
from pathlib import Path

from forecast.checkpoint import validation_curves
from sim.cli.arguments import Subparsers

NAME = "curves"


def register(subparsers: Subparsers) -> None:
    c = subparsers.add_parser(
        NAME,
        help="plot training runs' validation loss beside zero-velocity's",
        description="Validation loss (+- standard error) against iterations for runs validated "
        "on the same windows, with zero-velocity's loss on them as a band (PNG).",
    )
    c.add_argument("--runs", nargs="+", required=True, metavar="RUN",
                   help="run folders, or NAME=RUN_DIR")  # fmt: skip
    c.add_argument("--out", required=True, help="PNG to write")
    c.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    # matplotlib is imported only when a plot is drawn, so every other command starts faster.
    from forecast.plots import plot_validation

    runs = []
    for item in args.runs:
        label, sep, folder = item.partition("=")
        runs.append((label, Path(folder)) if sep else (None, Path(item)))
    curves, held = validation_curves(runs)
    plot_validation(curves, held, Path(args.out))
    print(f"wrote {args.out}")
    return 0
