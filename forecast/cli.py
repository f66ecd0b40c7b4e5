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
    "forecast.band_commands",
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


MAX_SECONDS = 3600.0
"""The longest forecast or video a command makes (an hour; the paper's long horizon is 50 s)."""

MAX_FPS = 1000.0


def _bounded(text: str, what: str, upper: float, allow_zero: bool = False) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    low_ok = value >= 0 if allow_zero else value > 0
    if not (low_ok and value <= upper):  # also refuses NaN and inf
        low = "from 0" if allow_zero else "above 0 and"
        raise argparse.ArgumentTypeError(f"{what} must be {low} at most {upper:g}, got {text}")
    return value


def seconds_arg(text: str) -> float:
    """A duration in seconds, above 0 and at most :data:`MAX_SECONDS`."""
    return _bounded(text, "seconds", MAX_SECONDS)


def seconds_or_zero_arg(text: str) -> float:
    """A duration in seconds from 0 (meaning: all of it) to :data:`MAX_SECONDS`."""
    return _bounded(text, "seconds", MAX_SECONDS, allow_zero=True)


def fps_arg(text: str) -> float:
    """Frames per second, above 0 and at most :data:`MAX_FPS`."""
    return _bounded(text, "a frame rate", MAX_FPS)


def add_threads_option(parser: argparse.ArgumentParser, workload: str, also: str = "") -> None:
    """``--threads N``: torch's intra-op threads for the whole command, ``workload``'s measured
    default otherwise; :func:`sim.cli.main` applies it before the command runs."""
    n = threads.DEFAULTS[workload]
    shown = {None: "one per core", threads.IDLE: "one per idle core"}.get(n, str(n))
    parser.add_argument(
        "--threads", type=positive_int, default=None, metavar="N",
        help=f"torch intra-op threads{also} (default {shown}: the measured best for {workload} "
        "work, see docs/choices.md)",
    )  # fmt: skip
    parser.set_defaults(threads_workload=workload)
