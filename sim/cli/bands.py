"""``hmrsim bands --run DIR``: compute a run's error bands (:mod:`forecast.bands`) from its
validation windows and write them beside its weights as ``bands.json``."""

from __future__ import annotations

import argparse
from pathlib import Path

from forecast import bands, shipped
from forecast.errors import UserError
from sim.cli.arguments import Subparsers, first_paragraph, seconds_arg

NAME = "bands"


def register(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(
        NAME,
        help="compute a run's per-joint forecast error bands from its validation windows",
        description=first_paragraph(__doc__),
    )
    p.add_argument("--run", required=True, help="run folder (as written by hmrsim train)")
    p.add_argument("--data-dir", help="the run's training data (default: the one it recorded)")
    p.add_argument(
        "--seconds",
        type=seconds_arg,
        default=bands.SECONDS,
        help=f"forecast length the bands cover (default {bands.SECONDS:g})",
    )
    p.add_argument("--replace-shipped", action="store_true",
                   help="allow replacing a shipped checkpoint's bands")  # fmt: skip
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if _is_shipped(Path(args.run)) and not args.replace_shipped:
        raise UserError(
            f"--run {args.run}: a checkpoint shipped in the package, whose bands every user of "
            f"it reads; copy the folder and compute the copy's bands (or pass --replace-shipped)"
        )
    document = bands.compute(args.run, args.data_dir, args.seconds)
    path = bands.write(args.run, document)
    info = document["validation"]
    print(
        f"wrote {path}: {', '.join(f'{float(q):.0%}' for q in document['quantiles'])} bands over "
        f"{document['frames']} frames from {info['windows']} validation windows (held out by "
        f"{info['by']}: {', '.join(info['held_out'])})"
    )
    return 0


def _is_shipped(run: Path) -> bool:
    names = shipped.checkpoint_names()
    return any(run.resolve() == Path(shipped.checkpoint_path(n)).resolve() for n in names)
