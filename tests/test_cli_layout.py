"""The command line's layering: ``forecast`` never imports ``sim``, ``sim`` never imports
``bench``, and ``hmrsim bench`` arrives through the ``hmrsim.commands`` entry point."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from sim import cli

ROOT = Path(__file__).resolve().parents[1]


def _imported(package: str) -> set[tuple[str, str]]:
    """(file, top-level package) of every import in ``package``'s modules."""
    found = set()
    for path in (ROOT / package).rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            found |= {(str(path.relative_to(ROOT)), name.split(".")[0]) for name in names}
    return found


@pytest.mark.parametrize(("package", "forbidden"), [("forecast", "sim"), ("forecast", "bench"),
                                                    ("sim", "bench")])  # fmt: skip
def test_packages_import_only_downwards(package, forbidden):
    bad = sorted(f for f, name in _imported(package) if name == forbidden)
    assert not bad, f"{package} imports {forbidden} in {bad}"


def test_bench_is_a_plugin_command():
    assert [module.NAME for module in cli.plugins()] == ["bench"]
    assert cli.command_names()[-1] == "bench"
    assert "bench" not in {module.NAME for module in cli.COMMANDS}
