"""``hmrsim bench scale``: scoring on 1, 2 workers and Ray; training on 1 and 2 processes."""

from __future__ import annotations

import argparse

from bench import scale
from bench.commands.output import report
from sim.cli.arguments import Subparsers, first_paragraph, positive_int, seconds_arg

NAME = "scale"
SUMMARY = "scoring on 1, 2 workers and Ray; training on 1 and 2 processes"


def register(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(NAME, description=first_paragraph(scale.__doc__))
    p.add_argument("--rollouts", type=positive_int, default=96,
                   help="rollouts to score (default 96)")  # fmt: skip
    p.add_argument("--seconds", type=seconds_arg, default=50.0,
                   help="length of each forecast (default 50)")  # fmt: skip
    p.add_argument(
        "--iterations",
        type=positive_int,
        default=150,
        help="timed training iterations per process count (default 150)",
    )
    p.add_argument("--equivalence-iterations", type=positive_int, default=30, metavar="K",
                   help="iterations after which the weights are compared (default 30)")  # fmt: skip
    p.add_argument("--json", help="write the result as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    result = scale.run(args.rollouts, args.seconds, args.iterations, args.equivalence_iterations)
    return report(scale.format_table(result), result, args.json)
