"""``hmrsim score``: the physical plausibility and naturalness of rollouts (0-100)."""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from forecast import rollout as rollouts
from forecast import threads
from forecast.errors import UserError
from forecast.fileio import write_atomic
from sim.cli.arguments import Subparsers, add_threads_option, positive_int

NAME = "score"


def register(subparsers: Subparsers) -> None:
    s = subparsers.add_parser(
        NAME,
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
    s.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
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
    failure = None
    with tempfile.TemporaryDirectory(prefix="hmrsim-score-") as tmp:
        lines = args.jsonl if args.jsonl is not None else Path(tmp) / "scores.jsonl"
        try:
            batch.score_many(
                paths, lines, workers=args.workers, engine=args.engine, address=args.address,
                reference=args.reference, data_dir=args.data_dir, spectra=not args.no_spectra,
                resume=args.resume, progress=sys.stderr.isatty(),
            )  # fmt: skip
        except batch.PartialFailure as exc:
            failure = exc  # the others are scored: shown first, then the error
        records = {r["rollout"]: r["report"] for r in batch.read_lines(Path(lines))}
    scored = [str(p) for p in paths if failure is None or str(p) not in failure.failed]
    if scored:
        _print_many(scored, records, args)
    if failure is not None:
        if args.jsonl is None:  # the temporary file is gone: name none
            raise batch.PartialFailure(None, failure.scored, failure.failed)
        raise failure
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
        write_atomic(args.json, report_io.reports_json(names, reports).encode())
        print(f"report: {args.json}")
    if args.jsonl is not None:
        print(f"one line per rollout: {args.jsonl}")
