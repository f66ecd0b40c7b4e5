"""``hmrsim bench plausibility``: validity and speed of the plausibility score."""

from __future__ import annotations

import argparse
from pathlib import Path

from bench import plausibility
from bench.commands.output import report
from sim import reference as references
from sim.cli.arguments import Subparsers, positive_int
from sim.report import json_safe

NAME = "plausibility"
SUMMARY = "validity and speed of the plausibility score"


def register(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(
        NAME,
        description="Validity of the plausibility score on real motion and controlled "
        "corruptions, and its speed (needs the real data folder).",
    )
    p.add_argument(
        "--data-dir",
        type=Path,
        default=references.default_data_dir(),
        help="folder with cmu_mocap_expmap/, cmu_bvh/, cmu_asfamc/, animals/ and "
        "h36m_marginals/ (default $HMRSIM_DATA)",
    )
    p.add_argument("--json", type=Path, help="also write the results here (atomically)")
    p.add_argument(
        "--windows",
        type=positive_int,
        default=None,
        help="at most this many real windows per source, evenly spread (default all)",
    )
    p.add_argument(
        "--corruption-windows",
        type=positive_int,
        default=12,
        help="real windows each corruption is applied to (default 12)",
    )
    p.add_argument("--no-timing", action="store_true", help="skip the speed measurement")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    result = plausibility.run(
        args.data_dir,
        max_windows=args.windows,
        corruption_windows=args.corruption_windows,
        timing=not args.no_timing,
    )
    return report(plausibility.format_table(result), json_safe(result), args.json)
