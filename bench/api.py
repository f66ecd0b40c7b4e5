"""Latency of the embedding API: one 400 ms forecast, batch 1, one thread.

``Forecaster.predict`` on 50 observed frames of a shipped recording with each shipped checkpoint,
timed end to end (normalisation, the network, the Rollout), median of repeated calls after a
warm-up. Run: ``hmrsim bench api [--json OUT] [--repeats N]``.
"""

from __future__ import annotations

import platform
import statistics
import time

import torch

from forecast import shipped
from forecast.datasets import load_path
from forecast.forecaster import Forecaster

RECORDINGS = {"cmu": "cmu_walking.npz", "fish": "fish_s6.npz", "mouse": "mouse_s2.npz"}


def run(repeats: int = 50, threads: int = 1) -> dict:
    torch.set_num_threads(threads)
    results = {}
    for name in shipped.checkpoint_names():
        species = name.split("_")[0]
        motion = load_path(shipped.data_path(RECORDINGS[species]))[0]
        fc = Forecaster.load(name)
        observed = motion.free[: fc.observed]
        fc.predict(observed, seconds=0.4, threads=threads)  # warm-up
        times = []
        for _ in range(repeats):
            started = time.perf_counter()
            rollout = fc.predict(observed, seconds=0.4, threads=threads)
            times.append(time.perf_counter() - started)
        results[name] = {
            "frames": len(rollout.predicted),
            "fps": fc.fps,
            "median_ms": 1000 * statistics.median(times),
            "min_ms": 1000 * min(times),
        }
    return {"machine": platform.processor() or platform.machine(), "torch_threads": threads,
            "repeats": repeats, "checkpoints": results}  # fmt: skip


def format_table(result: dict) -> str:
    lines = [f"one 400 ms forecast, batch 1, {result['torch_threads']} thread(s) (this CPU)", "",
             f"{'checkpoint':<16}{'frames':>8}{'median ms':>12}{'min ms':>10}"]  # fmt: skip
    for name, r in result["checkpoints"].items():
        lines.append(f"{name:<16}{r['frames']:>8}{r['median_ms']:>12.2f}{r['min_ms']:>10.2f}")
    return "\n".join(lines)
