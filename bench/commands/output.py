"""What every benchmark command ends with: its table on stdout and, on request, its figures as
JSON."""

from __future__ import annotations

from pathlib import Path

from forecast.fileio import write_json


def report(
    table: str, result: dict, json_path: str | Path | None, *, announce: bool = False
) -> int:
    """Print ``table``; with ``json_path``, write ``result`` there (and say so when
    ``announce``). Returns the command's exit status."""
    print(table)
    if json_path:
        write_json(json_path, result)
        if announce:
            print(f"wrote {json_path}")
    return 0
