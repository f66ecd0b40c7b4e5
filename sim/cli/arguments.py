"""Argument types and options shared by the commands: each refuses a bad value as a usage error
(exit status 2) naming the option, before any work starts."""

from __future__ import annotations

import argparse
import re
from typing import Any, Protocol

from forecast import threads
from forecast.errors import UserError
from forecast.limits import MAX_FPS, MAX_SECONDS


class Subparsers(Protocol):
    """What a command's ``register`` is given: the object ``add_subparsers`` returns."""

    def add_parser(self, name: str, **kwargs: Any) -> argparse.ArgumentParser: ...


class Parser(argparse.ArgumentParser):
    """Usage errors as one line naming the command, like every other user error."""

    def error(self, message: str) -> None:  # argparse's hook; it must not return
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def positive_int(text: str) -> int:
    """An integer of at least 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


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
    """A duration in seconds, above 0 and at most :data:`~forecast.limits.MAX_SECONDS`."""
    return _bounded(text, "seconds", MAX_SECONDS)


def seconds_or_zero_arg(text: str) -> float:
    """A duration in seconds from 0 (meaning: all of it) to :data:`~forecast.limits.MAX_SECONDS`."""
    return _bounded(text, "seconds", MAX_SECONDS, allow_zero=True)


def fps_arg(text: str) -> float:
    """Frames per second, above 0 and at most :data:`~forecast.limits.MAX_FPS`."""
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


def parse_sets(items: list[str]) -> dict[str, str]:
    """``--set KEY=VALUE`` items as settings (values stay strings; the settings coerce them)."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise UserError(f"--set {item!r}: expected key=value")
        out[key.strip()] = value.strip()
    return out


def first_paragraph(doc: str | None) -> str:
    """A module docstring's first paragraph as one line of plain text for ``--help`` (the
    reST roles and literals a docstring uses, as their text)."""
    text = " ".join((doc or "").strip().split("\n\n")[0].split())
    text = re.sub(r":\w+:`~?([^`]+)`", r"\1", text)
    return text.replace("``", "")
