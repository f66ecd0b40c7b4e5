"""The ``hmrsim`` command. It lives in ``sim`` because that is the one package that sees both
halves (``sim`` imports ``forecast``, never the other way round)."""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import warnings
from importlib.metadata import PackageNotFoundError, version

from forecast import cli as forecast_cli
from forecast import threads
from forecast.errors import UserError

COMMAND_MODULES = (
    "sim.commands",
    "sim.render_commands",
    "sim.demo",
    "sim.experiment_commands",
    "bench.commands",
)


def _version() -> str:
    try:
        return version("hmrsim")
    except PackageNotFoundError:
        return "unknown"


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="hmrsim",
        description=(
            "Forecast the motion of articulated bodies (humans, fish, mice) with the HMR network "
            "on a Lie-algebra skeleton, and score how physically plausible forecasts are in MuJoCo."
        ),
        epilog="Run 'hmrsim COMMAND --help' for the options of a command.",
    )
    parser.add_argument("--version", action="version", version=f"hmrsim {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    forecast_cli.add_commands(sub)
    for module in COMMAND_MODULES:
        importlib.import_module(module).register(sub)
    return parser


class _Parser(argparse.ArgumentParser):
    """Usage errors as one line naming the command, like every other user error."""

    def error(self, message: str) -> None:  # argparse's hook; it must not return
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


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


if __name__ == "__main__":
    sys.exit(main())
