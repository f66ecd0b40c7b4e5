"""``hmrsim sim build-models`` and ``hmrsim sim build-references``: the MuJoCo models and the
reference statistics the package ships, regenerated from the real data."""

from __future__ import annotations

import argparse
from pathlib import Path

from forecast import skeleton as skeletons
from forecast.errors import UserError
from sim.cli.arguments import Subparsers

NAME = "sim"


def register(subparsers: Subparsers) -> None:
    parser = subparsers.add_parser(
        NAME,
        help="MuJoCo models of the skeletons",
        description="The MuJoCo side: models generated from the skeletons.",
    )
    parser.set_defaults(func=lambda _args: parser.print_help() or 0)
    sim = parser.add_subparsers(dest="sim_command", metavar="SUBCOMMAND")
    p = sim.add_parser(
        "build-models",
        help="write models_xml/<skeleton>.xml for the built-in skeletons",
        description=(
            "Generate the MJCF models of the built-in skeletons (h36m, cmu, fish, mouse) from "
            "their definitions; joint ranges come from the training split of each dataset "
            "(h36m: CMU motion re-targeted, as there are no H3.6M recordings here). The "
            "committed files are exactly what this writes."
        ),
    )
    p.add_argument("--out", type=Path, default=None,
                   help="output folder (default: the models_xml package folder)")  # fmt: skip
    p.add_argument("--data-dir", type=Path, default=None,
                   help="real data folder (default $HMRSIM_DATA)")  # fmt: skip
    p.add_argument("--skeleton", action="append", choices=skeletons.BUILTINS,
                   help="only this skeleton (repeatable; default all)")  # fmt: skip
    p.set_defaults(func=run_build_models)

    r = sim.add_parser(
        "build-references",
        help="write the reference statistics shipped for scoring without data",
        description=(
            "Compute the real-motion statistics the score is calibrated on from the training "
            "split of the CMU, fish and mouse datasets and write them where the package ships "
            "them (sim/assets/reference), so built-in skeletons can be scored with no data."
        ),
    )
    r.add_argument("--out", type=Path, default=None, help="output folder (default: the package's)")
    r.add_argument("--data-dir", type=Path, default=None,
                   help="real data folder (default $HMRSIM_DATA)")  # fmt: skip
    r.set_defaults(func=run_build_references)


def _data_dir(value: Path | None) -> Path:
    from sim import reference as references

    data_dir = value or references.default_data_dir()
    if data_dir is None:
        raise UserError("real motion data needed: pass --data-dir DIR (or set HMRSIM_DATA)")
    if not Path(data_dir).is_dir():
        raise UserError(f"{data_dir}: no such data folder")
    return Path(data_dir)


def run_build_models(args: argparse.Namespace) -> int:
    from sim import mjcf

    out = args.out if args.out is not None else Path(str(mjcf.builtin_xml_path("h36m"))).parent
    names = tuple(args.skeleton) if args.skeleton else skeletons.BUILTINS
    for path in mjcf.build_models(out, _data_dir(args.data_dir), names):
        print(path)
    return 0


def run_build_references(args: argparse.Namespace) -> int:
    from sim import plausibility

    out = args.out or Path(__file__).resolve().parents[1] / "assets" / "reference"
    for path in plausibility.build_shipped_references(_data_dir(args.data_dir), out):
        print(path)
    return 0
