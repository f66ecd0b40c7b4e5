"""Scale-out: rollouts scored per second on 1 and 2 worker processes and on Ray, and training
samples per second on 1 and 2 processes, measured in one run.

* Scoring: ``rollouts`` (96) forecasts of ``seconds`` (50) by the six shipped checkpoints (HMR
  and Res-GRU of each species) from windows spread over the shipped recordings, written to a
  temporary folder once and scored, spectra and timeline included as ``hmrsim score`` does, by
  :func:`sim.batch.score_many` with 1 and 2 local workers and on a local Ray instance of 2 CPUs
  that the benchmark starts. Each time includes starting the workers (for Ray, the instance,
  which starts them). ``identical``: Ray's JSON lines are the 1-worker ones byte for byte (the
  2-worker lines are compared too).
* Training: HMR at the mouse's paper size (hidden 100) on the seeded ``synthetic-mouse``, the
  paper's batch of 16, through ``hmrsim train --nproc 1`` and ``--nproc 2``, one thread per
  process. Each run trains ``equivalence_iterations`` (30) iterations, after which
  ``equivalent`` says whether the two runs' weights agree within
  :data:`forecast.distributed.EQUIVALENCE_RTOL`, and is resumed for ``iterations`` (150) more.
  Samples per second: windows trained on over the seconds of rank 0's resumed training loop
  (process start-up, data loading and warm-up excluded; the final validation, on 16 windows, and
  checkpoint included).

The load average (1, 5, 15 minutes) before and after is recorded: on a shared machine a second
worker waits for a core that another job holds, and the speed-ups shrink with the load.

Use: ``hmrsim bench scale [--rollouts N] [--seconds S] [--iterations N]
[--equivalence-iterations K] [--json OUT]``.
"""

from __future__ import annotations

import itertools
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from forecast import distributed, shipped, threads
from forecast.datasets import load_path
from forecast.errors import UserError
from forecast.forecaster import Forecaster
from forecast.train import train
from sim import batch

CHECKPOINTS = {
    "cmu_walking.npz": ("cmu_hmr", "cmu_res_gru"),
    "fish_s6.npz": ("fish_hmr", "fish_res_gru"),
    "mouse_s2.npz": ("mouse_hmr", "mouse_res_gru"),
}
TRAIN = {
    "dataset": "synthetic-mouse",
    "model": "hmr",
    "batch_size": 16,
    "val_windows": 16,
    "seed": 0,
}


def make_rollouts(folder: Path, count: int, seconds: float) -> list[Path]:
    """``count`` forecasts, taken in turn from each checkpoint, each from its own window."""
    pairs = [(load_path(shipped.data_path(recording))[0], Forecaster.load(name))
             for recording, names in CHECKPOINTS.items() for name in names]  # fmt: skip
    per_pair = -(-count // len(pairs))
    paths = []
    for k, (motion, fc) in zip(range(count), itertools.cycle(pairs)):
        starts = np.linspace(0, len(motion.free) - fc.observed, per_pair).astype(int)
        start = starts[k // len(pairs)]
        rollout = fc.predict(motion.free[start : start + fc.observed], seconds=seconds)
        paths.append(rollout.save(folder / f"{k:03d}_{fc.method}.npz"))
    return paths


def _timed_score(paths: list[Path], out: Path, **options) -> tuple[float, bytes]:
    started = time.perf_counter()
    batch.score_many(paths, out, **options)
    return time.perf_counter() - started, out.read_bytes()


def _score_ray(paths: list[Path], out: Path) -> tuple[float, bytes]:
    try:
        import ray
    except ImportError:
        raise UserError("bench scale measures Ray too: pip install 'hmrsim[ray]'") from None
    # Timed from the start of the local instance: Ray starts its worker processes with it, and
    # the local pool's time includes starting its workers too.
    started = time.perf_counter()
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             runtime_env={"env_vars": threads.ONE_THREAD_ENV})  # fmt: skip
    try:
        batch.score_many(paths, out, engine="ray", workers=2)
        return time.perf_counter() - started, out.read_bytes()
    finally:
        ray.shutdown()


def score(paths: list[Path], folder: Path) -> dict:
    """Rollouts per second on 1 and 2 local workers and on Ray, and whether the lines agree."""
    seconds, lines = {}, {}
    for workers in (1, 2):
        seconds[workers], lines[workers] = _timed_score(
            paths, folder / f"workers{workers}.jsonl", workers=workers
        )
    ray_seconds, ray_lines = _score_ray(paths, folder / "ray.jsonl")
    return {
        "rollouts": len(paths),
        "workers": {
            str(w): {"rollouts_per_s": len(paths) / seconds[w], "seconds": seconds[w]}
            for w in (1, 2)
        },
        "workers_identical": lines[2] == lines[1],
        "ray": {
            "rollouts_per_s": len(paths) / ray_seconds,
            "seconds": ray_seconds,
            "identical": ray_lines == lines[1],
        },
    }


def _weights(run_dir: Path) -> dict[str, torch.Tensor]:
    return torch.load(run_dir / "last.pt", weights_only=True)["model"]


def _same_weights(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    return a.keys() == b.keys() and all(
        torch.allclose(b[k], a[k], rtol=distributed.EQUIVALENCE_RTOL,
                       atol=distributed.EQUIVALENCE_ATOL)
        for k in a
    )  # fmt: skip


def training(folder: Path, iterations: int, equivalence_iterations: int) -> dict:
    """Samples per second on 1 and 2 processes of one thread, and whether they agree.

    Each run first trains ``equivalence_iterations`` iterations, whose weights are compared, and
    is then resumed for ``iterations`` more, which are timed: the weights of two float orders
    drift apart as training goes on (Adam's step has the size of the learning rate whatever the
    gradient's), so equivalence is a check of the first steps, and throughput one of many."""
    # Validated and saved at the end of each part only (a run's last iteration always is), so
    # that rank 0's serial work stays out of the timed part but for its end.
    total = equivalence_iterations + iterations
    settings = {**TRAIN, "iterations": equivalence_iterations, "val_every": total,
                "checkpoint_every": total}  # fmt: skip
    rates, weights = {}, {}
    for nproc in (1, 2):
        run_dir = folder / f"nproc{nproc}"
        train(settings, run_dir, progress=False, nproc=nproc)
        weights[nproc] = _weights(run_dir)
        result = train({"iterations": total}, run_dir, resume=True, progress=False, nproc=nproc)
        samples = result["trained_iterations"] * settings["batch_size"]
        rates[str(nproc)] = {"samples_per_s": samples / result["seconds"],
                             "seconds": result["seconds"]}  # fmt: skip
    return {
        "config": {
            **settings,
            "iterations": iterations,
            "equivalence_iterations": equivalence_iterations,
        },  # fmt: skip
        "nproc": rates,
        "equivalent": _same_weights(weights[1], weights[2]),
    }


def run(
    rollouts: int = 96,
    seconds: float = 50.0,
    iterations: int = 150,
    equivalence_iterations: int = 30,
) -> dict:
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="hmrsim-scale-") as tmp:
        folder = Path(tmp)
        paths = make_rollouts(folder / "rollouts", rollouts, seconds)
        scores = score(paths, folder)
        trained = training(folder, iterations, equivalence_iterations)
    return {
        "cores": threads.CORES,
        "forecast_seconds": seconds,
        "load_average_before": list(load_before),
        "load_average_after": list(os.getloadavg()),
        "score": scores,
        "train": trained,
    }


def format_table(result: dict) -> str:
    s, t = result["score"], result["train"]
    w1, w2 = s["workers"]["1"]["rollouts_per_s"], s["workers"]["2"]["rollouts_per_s"]
    n1, n2 = t["nproc"]["1"]["samples_per_s"], t["nproc"]["2"]["samples_per_s"]
    before, after = result["load_average_before"], result["load_average_after"]
    c = t["config"]
    return "\n".join([
        f"scale-out on {result['cores']} cores; load average (1/5/15 min) "
        f"{before[0]:.2f}/{before[1]:.2f}/{before[2]:.2f} before, "
        f"{after[0]:.2f}/{after[1]:.2f}/{after[2]:.2f} after",
        "",
        f"score {s['rollouts']} rollouts of {result['forecast_seconds']:g} s  rollouts/s  speed-up",
        f"  1 worker                          {w1:>10.2f}  {1:>8.2f}",
        f"  2 workers                         {w2:>10.2f}  {w2 / w1:>8.2f}",
        f"  ray, 2 CPUs                       {s['ray']['rollouts_per_s']:>10.2f}  "
        f"{s['ray']['rollouts_per_s'] / w1:>8.2f}",
        f"  identical lines: 2 workers {s['workers_identical']}, ray {s['ray']['identical']}",
        "",
        f"train {c['model']} on {c['dataset']}, batch {c['batch_size']}, "
        f"{c['iterations']} iterations   samples/s  speed-up",
        f"  1 process, 1 thread               {n1:>10.1f}  {1:>8.2f}",
        f"  2 processes, 1 thread each        {n2:>10.1f}  {n2 / n1:>8.2f}",
        f"  equivalent weights after {c['equivalence_iterations']} iterations: {t['equivalent']}",
    ])  # fmt: skip
