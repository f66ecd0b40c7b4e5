"""Argument types shared by the benchmarks' command lines: the command line's own."""

from __future__ import annotations

from forecast.cli import positive_int

__all__ = ["positive_int"]
