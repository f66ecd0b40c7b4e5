"""``hmrsim bench speed``: training and forecasting speed of every model (paper Table 3)."""

from __future__ import annotations

import argparse

from bench import speed
from bench.commands.output import report
from sim.cli.arguments import Subparsers, positive_int

NAME = "speed"
SUMMARY = "training and forecasting speed of every model (paper Table 3)"


def register(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(
        NAME, description="Speed and memory of the forecasting models on this CPU."
    )
    p.add_argument("--quick", action="store_true", help="few repetitions (< 2 min on 2 idle cores)")
    p.add_argument("--json", metavar="OUT", help="also write the result as JSON to OUT")
    p.add_argument(
        "--models",
        nargs="+",
        metavar="NAME",
        help="models to measure, space or comma separated (default: "
        f"{','.join(speed.DEFAULT_MODELS)})",
    )
    p.add_argument("--threads", type=positive_int, help="torch intra-op threads (default: torch's)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    models = None
    if args.models:
        models = [name for item in args.models for name in item.split(",") if name]
    result = speed.run(quick=args.quick, models=models, threads=args.threads, progress=True)
    return report(speed.format_table(result), result, args.json, announce=True)
