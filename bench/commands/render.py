"""``hmrsim bench render``: time to render a 50 s forecast video."""

from __future__ import annotations

import argparse

from bench import render
from bench.commands.output import report
from sim.cli.arguments import Subparsers, first_paragraph, positive_int

NAME = "render"
SUMMARY = "time to render a 50 s forecast video"


def _size(text: str) -> tuple[int, int]:
    w, _, h = text.lower().partition("x")
    try:
        return positive_int(w), positive_int(h)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected WIDTHxHEIGHT, two positive integers"
        ) from None


def register(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(NAME, description=first_paragraph(render.__doc__))
    p.add_argument(
        "--frames", type=positive_int, default=1250, help="forecast frames (default 1250)"
    )
    size = "x".join(map(str, render.DEFAULT_SIZE))
    p.add_argument("--size", type=_size, default=render.DEFAULT_SIZE, help=f"WIDTHxHEIGHT ({size})")
    p.add_argument("--bodies", type=positive_int, default=4, help="panels (default 4)")
    p.add_argument(
        "--cores", type=positive_int, default=2, help="CPUs to pin the run to (default 2)"
    )
    p.add_argument("--repeats", type=positive_int, default=1, help="runs; the median is reported")
    p.add_argument("--json", help="also write the figures to this JSON file")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    result = render.run(args.frames, args.size, args.bodies, args.cores, args.repeats)
    return report(render.format_table(result), result, args.json, announce=True)
