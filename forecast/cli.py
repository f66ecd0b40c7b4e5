"""The forecasting half of the ``hmrsim`` command line: ``data``, ``train``, ``evaluate``,
``predict``. Each subcommand lives beside the code it drives and registers itself here; the full
command (with the simulator's subcommands) is assembled in :mod:`sim.cli`."""

from __future__ import annotations

import argparse
import importlib

from forecast import threads

# Modules with a ``register(subparsers)`` function, in the order ``--help`` lists them.
COMMAND_MODULES = (
    "forecast.datasets.commands",
    "forecast.train",
    "forecast.evaluate",
    "forecast.predict",
    "forecast.catalog",
)


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    for module in COMMAND_MODULES:
        importlib.import_module(module).register(subparsers)


def positive_int(text: str) -> int:
    """An integer of at least 1; argparse reports anything else as a usage error (exit status 2)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def add_threads_option(parser: argparse.ArgumentParser, workload: str, also: str = "") -> None:
    """``--threads N``: torch's intra-op threads for the whole command, ``workload``'s measured
    default otherwise; :func:`sim.cli.main` applies it before the command runs."""
    n = threads.DEFAULTS[workload]
    shown = "one per core" if n is None else str(n)
    parser.add_argument(
        "--threads", type=positive_int, default=None, metavar="N",
        help=f"torch intra-op threads{also} (default {shown}: the measured best for {workload} "
        "work, see docs/choices.md)",
    )  # fmt: skip
    parser.set_defaults(threads_workload=workload)
