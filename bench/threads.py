"""Is each workload's default thread count (``forecast.threads.DEFAULTS``) within 1.2x of its best?

Every workload runs, in this process, at each torch thread count from 1 to the cores available
and at its default; the figure is the median of ``repeats`` timed runs after a warm-up. Data: the
recordings and checkpoints shipped with the package, and the seeded ``synthetic-human`` dataset
for training, so the benchmark needs no data folder.

* ``forecast``: a 50 s forecast of the shipped CMU walk, batch 1 (``hmrsim predict``, the API);
  HMR and Res-GRU.
* ``evaluate``: 48 windows of 50 frames forecast 25 frames ahead in one batch (``hmrsim
  evaluate``'s ``ltd8`` protocol on CMU).
* ``score``: the plausibility score of a 1,250-frame mouse forecast (``hmrsim score``).
* ``train``: 10 training iterations of HMR (hidden 128, the shipped CMU size) at batch 16, the
  chain loss, on ``synthetic-human``.

The load average before and after is recorded: on a shared machine a second thread waits for a
core that another process holds, and the best setting changes with the load.

Use: ``hmrsim bench threads [--repeats N] [--json OUT]``.
"""

from __future__ import annotations

import os
import platform
import statistics
import tempfile
import time
from collections.abc import Callable

import numpy as np
import torch

from forecast import shipped
from forecast import threads as torch_threads
from forecast.datasets import load_path
from forecast.forecaster import Forecaster

TOLERANCE = 1.2


def _forecast(name: str) -> Callable[[], object]:
    motion = load_path(shipped.data_path("cmu_walking.npz"))[0]
    fc = Forecaster.load(name)
    observed = motion.free[: fc.observed]
    return lambda: fc.forecast(observed, 3000, threads=torch.get_num_threads())


def _evaluate() -> Callable[[], object]:
    motion = load_path(shipped.data_path("cmu_walking.npz"))[0]
    fc = Forecaster.load("cmu_hmr")
    starts = np.linspace(0, len(motion.free) - 75, 48).astype(int)
    batch = np.stack([motion.free[s : s + 50] for s in starts])
    return lambda: fc.forecast(batch, 25, threads=torch.get_num_threads())


def _score() -> Callable[[], object]:
    from sim import plausibility

    motion = load_path(shipped.data_path("mouse_s2.npz"))[0]
    rollout = Forecaster.load("mouse_res_gru").predict(motion.free[:50], frames=1250)
    return lambda: plausibility.score(rollout)


def _train() -> Callable[[], object]:
    from forecast.train import Trainer
    from forecast.train_config import split_settings

    config, model = split_settings({"dataset": "synthetic-human", "model": "hmr", "hidden": 128})
    trainer = Trainer(config, model, tempfile.mkdtemp(prefix="hmrsim-bench-"))
    return lambda: [trainer.step() for _ in range(10)]


WORKLOADS: dict[str, tuple[str, Callable[[], Callable[[], object]]]] = {
    "forecast hmr": ("forecast", lambda: _forecast("cmu_hmr")),
    "forecast res_gru": ("forecast", lambda: _forecast("cmu_res_gru")),
    "evaluate": ("evaluate", _evaluate),
    "score": ("score", _score),
    "train": ("train", _train),
}


def _median_seconds(fn: Callable[[], object], threads: int, repeats: int) -> float:
    with torch_threads.using(threads, "forecast"):
        fn()  # warm-up: the thread pool, caches, lazily built models
        times = []
        for _ in range(repeats):
            started = time.perf_counter()
            fn()
            times.append(time.perf_counter() - started)
    return statistics.median(times)


def run(repeats: int = 3, workloads: list[str] | None = None) -> dict:
    load_before = os.getloadavg()[0]
    results = {}
    for name in workloads or list(WORKLOADS):
        kind, setup = WORKLOADS[name]
        fn = setup()
        # A command resolves its default on the machine as it finds it: without this run's load.
        default = torch_threads.default(kind, load=load_before)
        seconds = {n: _median_seconds(fn, n, repeats) for n in range(1, torch_threads.CORES + 1)}
        best = min(seconds, key=seconds.get)
        results[name] = {
            "workload": kind,
            "default_threads": default,
            "seconds": {str(n): s for n, s in seconds.items()},
            "best_threads": best,
            "default_over_best": seconds[default] / seconds[best],
        }
    return {
        "machine": platform.processor() or platform.machine(),
        "cores": torch_threads.CORES,
        "repeats": repeats,
        "load_average_before": load_before,
        "load_average_after": os.getloadavg()[0],
        "tolerance": TOLERANCE,
        "workloads": results,
    }


def format_table(result: dict) -> str:
    counts = [str(n) for n in range(1, result["cores"] + 1)]
    head = f"{'workload':<18}" + "".join(f"{n + ' thr s':>11}" for n in counts)
    head += f"{'default':>9}{'best':>6}{'default/best':>14}"
    lines = [
        f"torch threads per workload, {result['cores']} cores, median of {result['repeats']}; "
        f"load average {result['load_average_before']:.2f} before, "
        f"{result['load_average_after']:.2f} after",
        "",
        head,
    ]
    for name, r in result["workloads"].items():
        ratio = r["default_over_best"]
        flag = "" if ratio <= result["tolerance"] else f"  (> {result['tolerance']:g})"
        lines.append(
            f"{name:<18}" + "".join(f"{r['seconds'][n]:>11.3f}" for n in counts)
            + f"{r['default_threads']:>9}{r['best_threads']:>6}{ratio:>14.2f}{flag}"
        )  # fmt: skip
    return "\n".join(lines)
