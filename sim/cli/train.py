"""``hmrsim train``: fit a forecaster on a dataset's training split."""

from __future__ import annotations

import argparse

from forecast import models
from forecast.train import train as train_run
from forecast.train_config import TRAIN_KEYS, read_config_file
from sim.cli.arguments import Subparsers, parse_sets, positive_int

NAME = "train"


def register(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(
        NAME,
        help="train a forecaster on a dataset's training split",
        description=(
            "Train a forecasting model. Paper defaults: Adam 1e-3 x0.9 every 10k iterations, "
            "batch 16, gradient clip 5, 50 observed -> 10 predicted frames, chain loss. "
            "Validation windows (val_windows, 256) come from held-out training sequences "
            "(val_by: subject, action or tail; default per dataset), reported beside "
            "zero-velocity's; best.pt keeps the best. root=relative (default) shows Lie-space "
            "models the root relative to the last observed frame."
        ),
        epilog=(
            "examples:\n"
            "  hmrsim train --dataset mouse --data-dir ../shared/data/animals --model hmr "
            "--out runs/mouse_hmr\n"
            "  hmrsim train --dataset cmu --model res_gru --set iterations=5000 "
            "--out runs/cmu_gru\n"
            "  hmrsim train --dataset cmu --model hmr --out runs/cmu_hmr --resume "
            "--set iterations=20000\n"
            f"settings for --set / --config: {', '.join(sorted(TRAIN_KEYS - {'dataset', 'model'}))}"
            ", plus the model's own (e.g. hidden, steps, window for hmr)"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--dataset", required=True, help="dataset name (see 'hmrsim data list')")
    p.add_argument("--data-dir", help="folder with the dataset's files")
    p.add_argument("--model", required=True, help=f"one of: {', '.join(models.available())}")
    p.add_argument("--config", help="TOML file of settings")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a setting")
    p.add_argument("--out", required=True, help="run folder to write")
    p.add_argument("--resume", action="store_true", help="continue the run in --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "--nproc", type=positive_int, metavar="N",
        help="train data-parallel on N processes of one thread each (torch.distributed, gloo), "
        "each on its share of the batch: the same steps as one process",
    )  # fmt: skip
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    settings = read_config_file(args.config) if args.config else {}
    settings.update(parse_sets(args.set or []))
    settings["dataset"] = args.dataset
    settings["model"] = args.model
    if args.data_dir:
        settings["data_dir"] = args.data_dir
    result = train_run(
        settings, args.out, resume=args.resume, progress=not args.quiet, nproc=args.nproc
    )
    best, v = result["best"], result["validation"]
    print(
        f"trained {args.model} on {args.dataset}: {result['iterations']} iterations "
        f"({result['trained_iterations']} in this run, {result['seconds']:.1f} s); best "
        f"validation loss {best['val_loss']:.5f} +- {best.get('val_se', float('nan')):.5f} at "
        f"iteration {best['iteration']}; zero-velocity {v['zero_velocity_val_loss']:.5f} +- "
        f"{v['zero_velocity_val_se']:.5f} on the {v['windows']} validation windows (held out "
        f"by {v['by']}: {', '.join(v['held_out'])}), {v['zero_velocity_train_loss']:.5f} on "
        f"training windows (ratio {v['zero_velocity_ratio']:.2f}); run in {args.out}"
    )
    return 0
