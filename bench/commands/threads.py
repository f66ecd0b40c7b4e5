"""``hmrsim bench threads``: each workload's default thread count against the best."""

from __future__ import annotations

import argparse

from bench import threads
from bench.commands.output import report
from sim.cli.arguments import Subparsers, first_paragraph, positive_int

NAME = "threads"
SUMMARY = "each workload's default thread count against the best"


def register(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(NAME, description=first_paragraph(threads.__doc__))
    p.add_argument("--repeats", type=positive_int, default=3,
                   help="timed runs per setting (default 3)")  # fmt: skip
    p.add_argument("--workloads", nargs="+", choices=list(threads.WORKLOADS), metavar="NAME",
                   help=f"only these ({', '.join(threads.WORKLOADS)})")  # fmt: skip
    p.add_argument("--json", help="write the result as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    result = threads.run(args.repeats, args.workloads)
    return report(threads.format_table(result), result, args.json)
