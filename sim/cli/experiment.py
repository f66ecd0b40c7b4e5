"""``hmrsim experiment long-term``: the paper's long-term protocol (:mod:`sim.longterm`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from forecast import trajectory
from forecast.errors import UserError
from sim import longterm
from sim.cli.arguments import Subparsers, parse_sets, positive_int, seconds_arg

NAME = "experiment"


def register(subparsers: Subparsers) -> None:
    group = subparsers.add_parser(
        NAME,
        help="run a whole experiment of the paper (long-term)",
        description="Experiments that train, forecast and score end to end.",
    )
    group.set_defaults(func=lambda args: group.print_help() or 0)
    sub = group.add_subparsers(dest="experiment", metavar="EXPERIMENT")
    p = sub.add_parser(
        "long-term",
        help="train on one activity with T = 100, roll out 50 s, score every rollout",
        description=(
            "The paper's long-term protocol (section 4.2, Fig. 4): each model trained on one "
            "activity (CMU: --action; fish and mouse: the whole training split) with a "
            "100-frame training output window, rolled out from every test window and scored. "
            "Runs are kept in OUT/runs/MODEL and resumed where they stopped; rollouts and "
            "scores are kept too, so a rerun only does what is missing. Writes table.md, "
            "result.json, timeline.png and video.mp4 into OUT."
        ),
        epilog=(
            "examples:\n"
            "  hmrsim experiment long-term --dataset cmu --action walking "
            "--data-dir ../shared/data/cmu_mocap_expmap --out runs/long_term_cmu\n"
            "  hmrsim experiment long-term --dataset cmu --action walking --runs "
            "hmr=cmu_walking_hmr res_gru=cmu_walking_res_gru --models hmr res_gru --out lt"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--dataset", required=True, choices=("cmu", "mouse", "fish"))
    p.add_argument("--action", help="CMU: the activity (comma-separated for several)")
    p.add_argument("--data-dir", help="folder with the dataset's files")
    p.add_argument("--models", nargs="+", choices=longterm.MODELS, metavar="MODEL",
                   help=f"models to run (default all: {', '.join(longterm.MODELS)})")  # fmt: skip
    p.add_argument("--runs", nargs="+", metavar="LABEL=RUN",
                   help="a run folder or shipped checkpoint to use, not training (LABEL: a "
                   "model, or a variant's name for an extra row)")  # fmt: skip
    p.add_argument("--project", nargs="+", metavar="LABEL",
                   help="add a row LABEL+project: that model with the projection in the loop "
                   "(out of self-contact, into the joint ranges; sim/projection.py)")  # fmt: skip
    p.add_argument("--iterations", type=positive_int, default=1500,
                   help="training iterations per model (default 1500)")  # fmt: skip
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="another train setting for every run (e.g. input_noise=0.1)")  # fmt: skip
    p.add_argument("--seconds", type=seconds_arg, default=50.0,
                   help="length of each rollout (default 50)")  # fmt: skip
    p.add_argument("--trajectory", choices=trajectory.METHODS, default=None,
                   help="forecast a world root this way and score the ground terms too "
                   "(default: none, poses only, as the paper compares them)")  # fmt: skip
    p.add_argument("--workers", type=positive_int, default=None,
                   help="scoring processes (default: one per core)")  # fmt: skip
    p.add_argument("--no-video", action="store_true", help="skip the side-by-side video")
    p.add_argument("--out", required=True, help="experiment folder to write")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=run_long_term)


def run_long_term(args: argparse.Namespace) -> int:
    runs = {}
    for item in args.runs or []:
        name, sep, source = item.partition("=")
        if not sep or not name or not source or "/" in name or name == "zero_velocity":
            raise UserError(f"--runs {item!r}: expected LABEL=RUN_OR_CHECKPOINT (LABEL: a model "
                            f"such as {longterm.MODELS[0]}, or a variant's name)")  # fmt: skip
        runs[name] = source
    actions = tuple(a for a in (args.action or "").split(",") if a)
    setup = longterm.Setup(args.dataset, args.data_dir, actions, args.seconds, args.iterations,
                           parse_sets(args.set or []), args.trajectory)  # fmt: skip
    models = args.models or list(longterm.MODELS)
    result = longterm.run(setup, Path(args.out), models, runs, project=args.project or (),
                          workers=args.workers,
                          video=not args.no_video, progress=not args.quiet)  # fmt: skip
    print(longterm.format_table(result), end="")
    print(f"wrote {args.out}/table.md, result.json, timeline.png"
          + ("" if args.no_video else ", video.mp4"))  # fmt: skip
    return 0
