"""``hmrsim models list``: the pretrained checkpoints shipped inside the package."""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict

from forecast import models
from forecast.catalog import catalog, format_table
from sim.cli.arguments import Subparsers

NAME = "models"


def register(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(
        NAME,
        help="the pretrained checkpoints shipped with hmrsim",
        description="Pretrained checkpoints shipped inside the package: what each was trained "
        "on, its size, and its validation loss beside zero-velocity's on the same windows "
        "(ratio below 1: better than holding the last observed pose).",
    )
    sub = p.add_subparsers(dest="models_command", metavar="SUBCOMMAND")
    p.set_defaults(func=lambda args: p.print_help() or 0)
    ls = sub.add_parser("list", help="list the shipped checkpoints",
                        description="List the shipped checkpoints.")  # fmt: skip
    ls.add_argument("--markdown", action="store_true", help="as a Markdown table")
    ls.add_argument("--json", action="store_true", help="as JSON")
    ls.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    entries = catalog()
    if args.json:
        data = [{**asdict(e), "versus_zero_velocity": e.versus_zero_velocity} for e in entries]
        print(json.dumps(data, indent=2))
        return 0
    print(format_table(entries, markdown=args.markdown))
    if not args.markdown:
        names = ", ".join(sorted(models.MODELS))
        print(
            "\nratio: the validation loss over zero-velocity's on the same held-out windows "
            "(below 1 beats it there); the README's Accuracy section gives the test-set "
            "figures, where a model above 1 on validation may still beat zero-velocity."
        )
        print("\nUse a name with 'hmrsim predict --model NAME' or 'hmrsim evaluate --methods "
              f"NAME'; architectures for 'hmrsim train --model': {names}")  # fmt: skip
    return 0
