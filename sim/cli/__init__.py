"""The ``hmrsim`` command. It lives in ``sim`` because that is the one package that sees both
halves (``sim`` imports ``forecast``, never the other way round).

Each command is a module of this package with ``NAME`` and ``register(subparsers)``, which adds
the command's parser and sets ``func`` to the module's ``run(args)`` (a group's subcommands:
``run_<name>``); the work is done by library functions that take typed parameters. Commands
from other packages (``hmrsim bench``) are plugins: modules named by the ``hmrsim.commands``
entry points of the installed distributions, with the same ``NAME`` and ``register``."""

from __future__ import annotations

import argparse
import os
import sys
import warnings
from importlib.metadata import entry_points
from types import ModuleType

from forecast import threads
from forecast.checkpoint import code_version
from forecast.errors import UserError
from sim.cli import (
    bands,
    curves,
    data,
    demo,
    evaluate,
    experiment,
    models,
    predict,
    render,
    score,
    simulator,
    train,
)
from sim.cli.arguments import Parser

# In the order ``--help`` lists them.
COMMANDS = (
    data, curves, train, evaluate, predict, bands, models, simulator, score, render, demo,
    experiment,
)  # fmt: skip

PLUGIN_GROUP = "hmrsim.commands"


def plugins() -> list[ModuleType]:
    """The command modules other installed packages declare, by entry-point name (a package
    installed twice, e.g. editable and from a stale build folder, counts once)."""
    found = {ep.name: ep for ep in entry_points(group=PLUGIN_GROUP)}
    return [found[name].load() for name in sorted(found)]


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="hmrsim",
        description=(
            "Forecast the motion of articulated bodies (humans, fish, mice) with the HMR network "
            "on a Lie-algebra skeleton, and score how physically plausible forecasts are in MuJoCo."
        ),
        epilog="Run 'hmrsim COMMAND --help' for the options of a command.",
    )
    parser.add_argument("--version", action="version", version=f"hmrsim {code_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    for module in (*COMMANDS, *plugins()):
        module.register(sub)
    return parser


def command_names() -> list[str]:
    """Every top-level command, in the order ``hmrsim --help`` lists them."""
    return [module.NAME for module in (*COMMANDS, *plugins())]


def _one_line_warning(message, category, filename, lineno, line=None) -> str:
    return f"hmrsim: warning: {message}\n"


def main(argv: list[str] | None = None) -> int:
    warnings.formatwarning = _one_line_warning
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        if getattr(args, "threads_workload", None):
            threads.set_for_process(args.threads, args.threads_workload)
        result = args.func(args)
    except UserError as exc:
        print(f"hmrsim: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("hmrsim: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader went away (e.g. `| head`): stop quietly, as command-line tools do.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except OSError as exc:
        # A path the system refuses (no such folder, not writable, a folder where a file should
        # go): the user's input. A rename names the destination second.
        where = exc.filename2 if exc.filename2 is not None else exc.filename
        print(f"hmrsim: error: {where}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    return int(result or 0)
