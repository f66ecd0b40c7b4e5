"""``hmrsim bench stream``: latency of one StreamingForecaster.push per shipped checkpoint."""

from __future__ import annotations

import argparse
import sys

from bench import stream
from bench.commands.output import report
from sim.cli.arguments import Subparsers, first_paragraph, positive_int

NAME = "stream"
SUMMARY = "latency of one StreamingForecaster.push (400 ms forecast)"


def register(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(NAME, description=first_paragraph(stream.__doc__))
    p.add_argument("--pushes", type=positive_int, default=1000,
                   help="timed pushes per checkpoint, after the warm-up (1000)")  # fmt: skip
    p.add_argument("--threads", type=positive_int, default=1,
                   help="torch intra-op threads (default 1)")  # fmt: skip
    p.add_argument("--compile", action="store_true",
                   help="time streams made with compile=True (needs a C++ compiler)")  # fmt: skip
    p.add_argument("--json", help="write the result as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    result = stream.run(args.pushes, args.threads, args.compile, progress=sys.stderr.isatty())
    return report(stream.format_table(result), result, args.json)
