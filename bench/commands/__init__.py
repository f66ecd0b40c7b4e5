"""``hmrsim bench``: the benchmarks of ``bench/`` (each prints a table and can write JSON).

The ``hmrsim`` command finds this group through the ``hmrsim.commands`` entry point that
pyproject.toml declares, so that ``sim`` never imports ``bench``. Each benchmark's command is a
module here with ``register(subparsers)`` and ``run(args)``; the measuring is the benchmark
module's ``run()`` and ``format_table()``."""

from __future__ import annotations

import argparse

from bench.commands import api, plausibility, render, scale, speed, stream, threads, trajectory
from sim.cli.arguments import Parser, Subparsers

# In the order the group's description lists them.
BENCHMARKS = (speed, plausibility, render, api, threads, scale, stream, trajectory)

NAME = "bench"


def register(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(
        NAME,
        help="run a benchmark (" + ", ".join(b.NAME for b in BENCHMARKS) + ")",
        description="Benchmarks; figures are for the machine they run on. "
        + "; ".join(f"{b.NAME}: {b.SUMMARY}" for b in BENCHMARKS),
        epilog="examples:\n  hmrsim bench speed --quick\n  hmrsim bench speed --json "
        "bench/speed.json\n  hmrsim bench plausibility --json bench/plausibility.json\n"
        "Run 'hmrsim bench NAME --help' for a benchmark's options.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    # The command line's own parser class: a usage error is one line, as for every command.
    sub = p.add_subparsers(dest="benchmark", required=True, parser_class=Parser)
    for benchmark in sorted(BENCHMARKS, key=lambda b: b.NAME):
        benchmark.register(sub)
