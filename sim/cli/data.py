"""``hmrsim data``: inspect and convert motion data.

``hmrsim data list``                              the registered datasets and their protocols
``hmrsim data info NAME [--data-dir DIR]``        a summary per split of a dataset
``hmrsim data info PATH [--dataset NAME]``        frames, fps, joints, free DoF, bone lengths and
                                                  value ranges of every sequence in a file/folder
``hmrsim data convert IN -o OUT.npz``             any loader's sequences as one hmrsim ``.npz``

``--json`` prints the same as one JSON object.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from forecast import datasets
from forecast.datasets.npz import save_npz
from forecast.datasets.summaries import present_splits, sequence_info, split_info
from forecast.errors import UserError
from forecast.motion import Motion
from sim.cli.arguments import Subparsers

NAME = "data"


def register(subparsers: Subparsers) -> None:
    """Add ``hmrsim data`` and its subcommands."""
    parser = subparsers.add_parser(
        NAME,
        help="inspect and convert motion data",
        description="Inspect datasets and motion files, and convert them to hmrsim .npz.",
    )
    sub = parser.add_subparsers(dest="data_command", metavar="SUBCOMMAND")
    parser.set_defaults(func=lambda _args: parser.print_help() or 0)

    p = sub.add_parser("list", help="the registered datasets and their test protocols")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run_list)

    p = sub.add_parser(
        "info",
        help="frames, fps, joints, DoF, bone lengths and value ranges",
        description=(
            "With a dataset name: a summary per split (sequences, frames, skeleton, missing "
            "files). With a file or folder: frames, fps, joints, free DoF, bone lengths "
            "(min/median/max) and value ranges of every sequence."
        ),
    )
    p.add_argument("target", metavar="PATH-or-DATASET")
    p.add_argument("--data-dir", help="the dataset's folder (for a dataset name)")
    p.add_argument("--dataset", help="loader for PATH (default: from the file suffix)")
    p.add_argument("--scale", type=float, default=1.0, help="BVH length scale (e.g. 56.444)")
    p.add_argument("--units", default="", help="BVH: the unit lengths are in after --scale")
    p.add_argument("--per-sequence", action="store_true", help="also list every sequence")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run_info)

    p = sub.add_parser(
        "convert",
        help="write sequences as one hmrsim .npz",
        description=(
            "Read IN (a dataset name, a file or a folder) with its loader and write every "
            "sequence to OUT.npz (format: forecast.datasets.npz), atomically."
        ),
    )
    p.add_argument("input", metavar="IN")
    p.add_argument("-o", "--output", required=True, metavar="OUT.npz")
    p.add_argument("--dataset", help="loader for IN (default: from the file suffix)")
    p.add_argument("--data-dir", help="the dataset's folder (when IN is a dataset name)")
    p.add_argument("--split", choices=("train", "test", "all"), default="all",
                   help="which split of a dataset to convert (default all)")  # fmt: skip
    p.add_argument("--scale", type=float, default=1.0, help="BVH length scale (e.g. 56.444)")
    p.add_argument("--units", default="", help="BVH: the unit lengths are in after --scale")
    p.add_argument("--sequence", help="keep only the sequence of this name")
    p.add_argument("--frames", metavar="START:STOP", help="keep only these frames (0-based)")
    p.set_defaults(func=run_convert)


def _fmt_seq(s: dict) -> str:
    b = s["bone_length"]
    r = s["ranges"]
    if "root_position" in r:
        ranges = "root " + " ".join(f"[{lo:.4g}, {hi:.4g}]" for lo, hi in r["root_position"])
        ranges += (
            f"; rotation vectors [{r['rotation_vector'][0]:.3g}, {r['rotation_vector'][1]:.3g}]"
        )
    else:
        ranges = "xyz " + " ".join(f"[{lo:.4g}, {hi:.4g}]" for lo, hi in r["position"])
    return (
        f"{s['name']}: {s['frames']} frames at {s['fps']:g} fps ({s['seconds']:.1f} s), "
        f"{s['joints']} joints, {s['free_dof']} free DoF, bones {b['min']:.4g}/{b['median']:.4g}/"
        f"{b['max']:.4g} {s['units'] + ' ' if s['units'] else ''}(min/median/max"
        f"{'' if s['units'] else '; the file states no unit: --units names it'}); {ranges}"
    )


def run_info(args: argparse.Namespace) -> int:
    _check_dataset(args)
    target = args.target
    if target in datasets.available() and args.dataset is None:
        ds = datasets.get(target)
        report = {
            "dataset": ds.summary(),
            "splits": {
                split: split_info(ds, args.data_dir, split, args.per_sequence)
                for split in present_splits(ds, args.data_dir)
            },
        }
        if args.json:
            print(json.dumps(report, indent=2))
            return 0
        d = report["dataset"]
        print(f"{d['name']}: {d['description']}")
        print(f"  protocols: {', '.join(d['protocols'])} (default {d['default_protocol']})")
        for split, s in report["splits"].items():
            f = s["frames"]
            print(
                f"  {split}: {s['sequences']} sequence{'' if s['sequences'] == 1 else 's'}, "
                f"{f['total']} frames "
                f"(min/median/max {f['min']}/{f['median']:g}/{f['max']}); standard: {s['standard']}"
            )
            if "skeleton" in s:
                k = s["skeleton"]
                print(f"    skeleton {k['name']}: {k['joints']} joints, {k['free_dof']} free DoF")
            for line in s["missing"]:
                print(f"    missing: {line}")
            for seq in s.get("per_sequence", []):
                print(f"    {_fmt_seq(seq)}")
        return 0
    path = Path(target)
    if not path.exists():
        raise UserError(
            f"{target}: no such file or folder, and no dataset of that name "
            f"(datasets: {', '.join(datasets.available())})"
        )
    motions = _load(path, args)
    report = {"path": str(path), "sequences": [sequence_info(m) for m in motions]}
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(f"{path}: {len(motions)} sequence{'s' if len(motions) != 1 else ''}")
    for s in report["sequences"]:
        print(f"  {_fmt_seq(s)}")
    return 0


def _load(path: Path, args: argparse.Namespace) -> list[Motion]:
    options = {}
    if args.scale != 1.0 or args.units:
        if (args.dataset or datasets.format_of(path)) != "bvh":
            raise UserError("--scale and --units apply to BVH files only")
        options = {"scale": args.scale, "units": args.units}
    return datasets.load_path(path, args.dataset, **options)


def _check_dataset(args: argparse.Namespace) -> None:
    if args.dataset is not None:
        datasets.get(args.dataset)  # an unknown name is a UserError listing the known ones


def run_convert(args: argparse.Namespace) -> int:
    _check_dataset(args)
    out = Path(args.output)
    if out.suffix.lower() != ".npz":
        raise UserError(f"{out}: the output must be an .npz file")
    if args.input in datasets.available() and args.dataset is None:
        ds = datasets.get(args.input)
        splits = ("train", "test") if args.split == "all" else (args.split,)
        motions = [m for split in splits for m in ds.sequences(args.data_dir, split)]
    else:
        path = Path(args.input)
        if not path.exists():
            raise UserError(
                f"{args.input}: no such file or folder, and no dataset of that name "
                f"(datasets: {', '.join(datasets.available())})"
            )
        if args.dataset is not None and args.split != "all" and path.is_dir():
            ds = datasets.get(args.dataset)
            motions = ds.sequences(path, args.split)
        else:
            motions = _load(path, args)
    if not motions:
        raise UserError(f"{args.input}: no sequences to convert")
    if args.sequence is not None:
        chosen = [m for m in motions if m.name == args.sequence]
        if not chosen:
            names = ", ".join(m.name for m in motions)
            raise UserError(f"--sequence {args.sequence!r}: not one of {names}")
        motions = chosen
    if args.frames is not None:
        start, sep, stop = args.frames.partition(":")
        try:
            lo, hi = int(start or 0), (int(stop) if stop else None)
        except ValueError:
            raise UserError(f"--frames {args.frames!r}: expected START:STOP") from None
        motions = [m.slice(lo, hi if hi is not None else m.num_frames) for m in motions]
        if any(m.num_frames == 0 for m in motions):
            raise UserError(f"--frames {args.frames!r}: selects no frames")
    save_npz(out, motions)
    frames = sum(m.num_frames for m in motions)
    plural = "" if len(motions) == 1 else "s"
    print(f"wrote {out}: {len(motions)} sequence{plural}, {frames} frames")
    return 0


def run_list(args: argparse.Namespace) -> int:
    rows = [datasets.get(name).summary() for name in datasets.available()]
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    for r in rows:
        data = "" if r["needs_data"] else " (no data needed)"
        print(f"{r['name']}: {r['description']}{data}")
        for name, text in r["protocols"].items():
            mark = " [default]" if name == r["default_protocol"] else ""
            print(f"    {name}{mark}: {text}")
    return 0
