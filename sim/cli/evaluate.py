"""``hmrsim evaluate``: forecasters side by side on a dataset's standard test windows."""

from __future__ import annotations

import argparse
from pathlib import Path

from forecast.evaluate import METRICS, format_table
from forecast.evaluate import run as evaluate
from forecast.fileio import write_atomic, write_json
from sim.cli.arguments import Subparsers, add_threads_option

NAME = "evaluate"


def register(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(
        NAME,
        help="compare forecasters on a dataset's test windows",
        description=(
            "Forecast every test window of a protocol with each method and print the error at "
            "80-1000 ms per action and on average (MAE: Euler angles for exp-map data, bone "
            "rotations for fish and mouse; MJE: mean joint error in the root frame)."
        ),
        epilog=(
            "examples:\n"
            "  hmrsim evaluate --dataset cmu --data-dir ../shared/data/cmu_mocap_expmap "
            "--methods zero_velocity --json out.json\n"
            "  hmrsim evaluate --dataset mouse --data-dir ../shared/data/animals --methods "
            "zero_velocity hmr=runs/mouse_hmr res_gru=runs/mouse_gru --metric all"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--dataset", required=True, help="dataset name (h36m, cmu, fish, mouse, ...)")
    p.add_argument("--data-dir", help="folder with the dataset's files")
    p.add_argument("--protocol", help="test protocol (default: the dataset's standard one)")
    p.add_argument(
        "--methods", nargs="+", required=True, metavar="METHOD",
        help="zero_velocity, NAME=RUN_DIR, or a run folder / shipped checkpoint name",
    )  # fmt: skip
    p.add_argument("--metric", default="mae", choices=[*METRICS, "all"],
                   help="angle error, joint error or both (default mae)")  # fmt: skip
    p.add_argument("--observed", type=int, default=50, help="observed frames (default 50)")
    p.add_argument("--json", help="write the results as JSON")
    p.add_argument("--markdown", help="write the tables as Markdown")
    p.add_argument("--plot", help="write error-vs-horizon curves (PNG)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_threads_option(p, "evaluate")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    reports = evaluate(
        args.dataset, args.methods, data_dir=args.data_dir, protocol=args.protocol,
        metric=args.metric, observed=args.observed, progress=not args.quiet, threads=args.threads,
    )  # fmt: skip
    for report in reports.values():
        print(format_table(report))
    single = next(iter(reports.values())) if len(reports) == 1 else None
    if args.json:
        data = single if single is not None else {"metric": "all", "reports": reports}
        write_json(args.json, data)
        print(f"wrote {args.json}")
    if args.markdown:
        text = "\n\n".join(format_table(r, markdown=True) for r in reports.values())
        write_atomic(args.markdown, (text + "\n").encode())
        print(f"wrote {args.markdown}")
    if args.plot:
        from forecast.plots import plot_errors

        plot_errors(list(reports.values()), Path(args.plot))
        print(f"wrote {args.plot}")
    return 0
