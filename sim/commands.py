"""The simulator's subcommands: ``hmrsim sim build-models``, ``hmrsim sim build-references``
and ``hmrsim score``."""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from forecast import rollout as rollouts
from forecast import skeleton as skeletons
from forecast import threads
from forecast.cli import add_threads_option, positive_int
from forecast.errors import UserError


def _sim_group(subparsers: argparse._SubParsersAction) -> argparse._SubParsersAction:
    """The ``sim`` command's own subcommands."""
    parser = subparsers.add_parser(
        "sim",
        help="MuJoCo models of the skeletons",
        description="The MuJoCo side: models generated from the skeletons.",
    )
    parser.set_defaults(func=lambda args: parser.print_help() or 0)
    return parser.add_subparsers(dest="sim_command", metavar="SUBCOMMAND")


def register(subparsers: argparse._SubParsersAction) -> None:
    sim = _sim_group(subparsers)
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
    p.set_defaults(func=_build_models)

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
    r.set_defaults(func=_build_references)

    s = subparsers.add_parser(
        "score",
        help="physical plausibility and naturalness of rollouts (0-100)",
        description=(
            "Drive the skeleton's MuJoCo model with a rollout's forecast and score it against "
            "real motion of the same skeleton: joint limits, self-penetration, smoothness, "
            "discontinuity, freezing, bone-length drift, spectrum, and with a root trajectory "
            "ground contact and root force; with ground truth, also per-second NPSS and "
            "power-spectrum KL and entropy against it. Definitions: docs/plausibility.md. "
            "Several rollouts: each report, then a table and the mean score per method."
        ),
        epilog=(
            "examples:\n  hmrsim score mouse_hmr.npz --json score.json --plot score.png\n"
            "  hmrsim score demo_out/*.npz --json scores.json"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    s.add_argument("rollout", nargs="+", metavar="ROLLOUT",
                   help="Rollout files (.npz), folders, or patterns like 'runs/*.npz'")  # fmt: skip
    s.add_argument("--reference", type=Path, default=None,
                   help="real motion to calibrate against: a file (.txt, .bvh, .amc, .npz, or a "
                        "rollout's ground truth) or a data folder (default: the training split "
                        "of the skeleton's dataset in --data-dir)")  # fmt: skip
    s.add_argument("--data-dir", type=Path, default=None,
                   help="real data folder (default $HMRSIM_DATA)")  # fmt: skip
    s.add_argument("--json", type=Path, default=None,
                   help="write the full report here (several rollouts: one document with "
                        "every report and the mean score per skeleton and method)")  # fmt: skip
    s.add_argument("--plot", type=Path, default=None,
                   help="write the per-second timelines (PNG; one rollout only)")  # fmt: skip
    s.add_argument("--no-spectra", action="store_true",
                   help="skip the spectrum metric (the slowest part)")  # fmt: skip
    s.add_argument("--workers", type=positive_int, default=None, metavar="N",
                   help="processes scoring at once, for several rollouts (default: one per "
                        f"core, {threads.CORES} here)")  # fmt: skip
    s.add_argument("--jsonl", type=Path, default=None, metavar="FILE",
                   help="append one JSON line per rollout as it is scored (for thousands: "
                        "nothing is held in memory)")  # fmt: skip
    s.add_argument("--resume", action="store_true",
                   help="skip the rollouts --jsonl FILE already holds")  # fmt: skip
    s.add_argument("--engine", choices=("local", "ray"), default="local",
                   help="local: a process pool on this machine; ray: a Ray cluster "
                        "(pip install 'hmrsim[ray]')")  # fmt: skip
    s.add_argument("--address", default=None,
                   help="the Ray cluster to join (default: start a local one; 'auto': the "
                        "cluster this machine belongs to)")  # fmt: skip
    add_threads_option(s, "score")
    s.set_defaults(func=_score)


def _data_dir(value: Path | None) -> Path:
    from sim import reference as references

    data_dir = value or references.default_data_dir()
    if data_dir is None:
        raise UserError("real motion data needed: pass --data-dir DIR (or set HMRSIM_DATA)")
    if not Path(data_dir).is_dir():
        raise UserError(f"{data_dir}: no such data folder")
    return Path(data_dir)


def _build_models(args: argparse.Namespace) -> int:
    from sim import mjcf

    out = args.out if args.out is not None else Path(str(mjcf.builtin_xml_path("h36m"))).parent
    names = tuple(args.skeleton) if args.skeleton else skeletons.BUILTINS
    for path in mjcf.build_models(out, _data_dir(args.data_dir), names):
        print(path)
    return 0


def _build_references(args: argparse.Namespace) -> int:
    from sim import plausibility

    out = args.out or Path(__file__).resolve().parent / "assets" / "reference"
    for path in plausibility.build_shipped_references(_data_dir(args.data_dir), out):
        print(path)
    return 0


def _score(args: argparse.Namespace) -> int:
    from sim import batch

    if args.plot is not None and len(args.rollout) > 1:
        raise UserError("--plot draws one rollout's timelines; pass a single rollout with it")
    paths = batch.expand(args.rollout)
    if len(paths) == 1 and args.jsonl is None:
        return _score_one(paths[0], args)
    if args.plot is not None:
        raise UserError("--plot draws one rollout's timelines; pass a single rollout with it")
    if args.resume and args.jsonl is None:
        raise UserError("--resume continues a --jsonl file; name it")
    with tempfile.TemporaryDirectory(prefix="hmrsim-score-") as tmp:
        lines = args.jsonl if args.jsonl is not None else Path(tmp) / "scores.jsonl"
        batch.score_many(
            paths, lines, workers=args.workers, engine=args.engine, address=args.address,
            reference=args.reference, data_dir=args.data_dir, spectra=not args.no_spectra,
            resume=args.resume, progress=sys.stderr.isatty(),
        )  # fmt: skip
        records = {r["rollout"]: r["report"] for r in batch.read_lines(Path(lines))}
    _print_many([str(p) for p in paths], records, args)
    return 0


def _score_one(path: Path, args: argparse.Namespace) -> int:
    from sim import plausibility

    rollout = rollouts.load(path)
    reference = None
    if args.reference is not None or args.data_dir is not None:
        reference = plausibility.resolve_reference(rollout.skeleton, args.reference, args.data_dir)
    report = plausibility.score(rollout, reference, spectra=not args.no_spectra)
    print(report.summary())
    if args.json is not None:
        report.save(args.json)
        print(f"report: {args.json}")
    if args.plot is not None:
        from sim.plots import plot_timeline

        plot_timeline(report, args.plot)
        print(f"plot: {args.plot}")
    return 0


SUMMARIES_UP_TO = 10


def _print_many(names: list[str], records: dict[str, dict], args: argparse.Namespace) -> None:
    """The table of several rollouts (and each one's summary when there are few)."""
    from sim import report as report_io

    reports = [report_io.Report(records[name]) for name in names]
    if len(reports) <= SUMMARIES_UP_TO:
        for report in reports:
            print(report.summary(), end="\n\n")
    print(report_io.summary_table(names, reports))
    if args.json is not None:
        rollouts.write_atomic(args.json, report_io.reports_json(names, reports).encode())
        print(f"report: {args.json}")
    if args.jsonl is not None:
        print(f"one line per rollout: {args.jsonl}")
