"""``hmrsim bench trajectory``: the world-root forecast against constant velocity and a held
root."""

from __future__ import annotations

import argparse
from pathlib import Path

from bench import trajectory
from bench.commands.output import report
from sim.cli.arguments import Subparsers, first_paragraph

NAME = "trajectory"
SUMMARY = "root trajectory forecasts against the recordings"


def register(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(NAME, description=first_paragraph(trajectory.__doc__))
    p.add_argument("--data-dir", default="../shared/data", help="the shared data folder")
    p.add_argument("--decay", type=float, default=None,
                   help="body_frame decay time constant, seconds (0: none; default per "
                   "skeleton: 4 s for humans, 1 s for animals)")  # fmt: skip
    p.add_argument("--split", default="test", choices=["train", "test"])
    p.add_argument("--json", help="write the result as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    result = trajectory.run(Path(args.data_dir), args.decay, args.split)
    return report(trajectory.format_table(result), result, args.json)
