"""Argument types shared by the benchmarks' command lines."""

from __future__ import annotations

import argparse


def positive_int(text: str) -> int:
    """An integer of at least 1; argparse reports anything else as a usage error (exit status 2)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value
