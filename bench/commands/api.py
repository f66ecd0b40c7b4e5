"""``hmrsim bench api``: latency of one 400 ms forecast through the Python API."""

from __future__ import annotations

import argparse

from bench import api
from bench.commands.output import report
from sim.cli.arguments import Subparsers, first_paragraph, positive_int

NAME = "api"
SUMMARY = "latency of one 400 ms forecast through the Python API"


def register(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(NAME, description=first_paragraph(api.__doc__))
    p.add_argument(
        "--repeats", type=positive_int, default=50, help="timed forecasts per checkpoint (50)"
    )
    p.add_argument("--threads", type=positive_int, default=1,
                   help="torch intra-op threads (default 1, as a forecast uses)")  # fmt: skip
    p.add_argument("--json", help="write the result as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    result = api.run(args.repeats, args.threads)
    return report(api.format_table(result), result, args.json)
