"""``hmrsim bench``: the benchmarks of ``bench/`` (each prints a table and can write JSON)."""

from __future__ import annotations

import argparse
import importlib

BENCHMARKS = {
    "speed": ("bench.speed", "training and forecasting speed of every model (paper Table 3)"),
    "plausibility": ("bench.plausibility", "validity and speed of the plausibility score"),
    "render": ("bench.render", "time to render a 50 s forecast video"),
    "api": ("bench.api", "latency of one 400 ms forecast through the Python API"),
    "stream": ("bench.stream", "latency of one StreamingForecaster.push (400 ms forecast)"),
    "threads": ("bench.threads", "each workload's default thread count against the best"),
    "scale": ("bench.scale", "scoring on 1, 2 workers and Ray; training on 1 and 2 processes"),
    "trajectory": ("bench.trajectory", "root trajectory forecasts against the recordings"),
}


def _handle(args: argparse.Namespace) -> int:
    module = importlib.import_module(BENCHMARKS[args.benchmark][0])
    return int(module.main(args.rest) or 0)


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "bench",
        help="run a benchmark (" + ", ".join(BENCHMARKS) + ")",
        description="Benchmarks; figures are for the machine they run on. "
        + "; ".join(f"{k}: {v[1]}" for k, v in BENCHMARKS.items()),
        epilog="examples:\n  hmrsim bench speed --quick\n  hmrsim bench speed --json "
        "bench/speed.json\n  hmrsim bench plausibility --json bench/plausibility.json\n"
        "Run 'hmrsim bench NAME --help' for a benchmark's options.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("benchmark", choices=sorted(BENCHMARKS))
    p.add_argument("rest", nargs=argparse.REMAINDER, help="the benchmark's own options")
    p.set_defaults(func=_handle)
