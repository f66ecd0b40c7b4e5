"""Latency of one ``StreamingForecaster.push``: batch 1, one thread, a 400 ms forecast.

Each shipped checkpoint is fed its shipped recording frame by frame at the model's rate (so
every push completes a grid frame and makes a new forecast); after a warm-up that fills the
observed window, ``--pushes`` pushes are timed one by one. After every tenth, the batch path
(``Forecaster.forecast`` on the same window, what each push would cost without a stream) is
timed too, in alternation so that both see the same machine load. ``--compile`` times streams
made with ``compile=True`` (the network compiled for the stream's shape; the compile time is
reported, not timed as a push). Run: ``hmrsim bench stream [--json OUT] [--pushes N]
[--compile]``.
"""

from __future__ import annotations

import os
import platform
import sys
import time

import numpy as np
import torch

from forecast import shipped
from forecast.datasets import load_path
from forecast.streaming import StreamingForecaster

RECORDINGS = {"cmu": "cmu_walking.npz", "fish": "fish_s6.npz", "mouse": "mouse_s2.npz"}


def run(
    pushes: int = 1000, threads: int = 1, compile: bool = False, progress: bool = False
) -> dict:
    """``progress``: a line on stderr as each checkpoint starts and ends."""
    torch.set_num_threads(threads)
    load = list(os.getloadavg())
    results = {}
    names = shipped.checkpoint_names()
    for index, name in enumerate(names, 1):
        if progress:
            doing = "compiling, then pushing" if compile else "pushing"
            print(f"[{index}/{len(names)}] {name}: {doing} ...", end="", file=sys.stderr,
                  flush=True)  # fmt: skip
        frames = load_path(shipped.data_path(RECORDINGS[name.split("_")[0]]))[0].free
        started = time.perf_counter()
        stream = StreamingForecaster.load(name, seconds=0.4, threads=threads, compile=compile)
        made = time.perf_counter() - started
        warm = stream.forecaster.observed + 20
        n = warm + pushes
        times, batch = [], []
        for i in range(n):
            # Past the recording's end it plays again, later in time (a jump the window absorbs).
            frame, t = frames[i % len(frames)], i / stream.forecaster.fps
            started = time.perf_counter()
            result = stream.push(frame, t)
            if i >= warm:
                times.append(time.perf_counter() - started)
                if i % 10 == 0:
                    window = stream.window
                    started = time.perf_counter()
                    stream.forecaster.forecast(window, stream.horizon, threads=threads)
                    batch.append(time.perf_counter() - started)
        ms = 1000 * np.asarray(times)
        results[name] = {"p50_ms": float(np.percentile(ms, 50)),
                         "p99_ms": float(np.percentile(ms, 99)),
                         "frames": len(result.frames), "pushes": pushes,
                         "batch_p50_ms": float(1000 * np.median(batch)),
                         "construct_s": made}  # fmt: skip
        if progress:
            print(f" p99 {results[name]['p99_ms']:.1f} ms", file=sys.stderr, flush=True)
    return {"machine": platform.processor() or platform.machine(), "torch_threads": threads,
            "compiled": compile, "load_average": load, "models": results}  # fmt: skip


def format_table(result: dict) -> str:
    load = ", ".join(f"{v:.2f}" for v in result["load_average"])
    compiled = ", compiled" if result.get("compiled") else ""
    lines = [f"one push (400 ms forecast), batch 1, {result['torch_threads']} thread(s)"
             f"{compiled}, load average before {load}", "",
             f"{'checkpoint':<20}{'frames':>8}{'p50 ms':>10}{'p99 ms':>10}"
             f"{'batch p50 ms':>14}"]  # fmt: skip
    for name, r in result["models"].items():
        lines.append(f"{name:<20}{r['frames']:>8}{r['p50_ms']:>10.2f}{r['p99_ms']:>10.2f}"
                     f"{r['batch_p50_ms']:>14.2f}")  # fmt: skip
    lines.append(
        "batch path: Forecaster.forecast on the same window, timed after every tenth "
        "push, in alternation with the stream"
    )
    return "\n".join(lines)
