"""How many intra-op threads torch uses, chosen per workload.

torch's own default is one thread per core. That suits large batched products, but a batch-1
forecast is a chain of small matrix products, one per frame, where a second thread only adds a
hand-over per product and, when another process holds the other core, waits for it: a 50 s HMR
forecast took 0.6 s on one thread and 5.4 s on torch's default two on a shared 2-core machine.
The defaults below are the measured best per workload (``hmrsim bench threads``; README); every
command takes ``--threads`` and the Python API ``threads=``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator
from contextlib import contextmanager

import torch

from forecast.errors import UserError

# For worker processes, which inherit the environment: one thread in the libraries below torch
# (OpenMP, OpenBLAS, MKL) too.
ONE_THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}

CORES = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1

# None: one thread per available core; IDLE: one per core that other work leaves idle.
IDLE = "idle"
DEFAULTS: dict[str, int | str | None] = {
    "forecast": 1,  # batch-1 recurrent inference (predict, the API, demo, render's forecasts)
    "score": 1,  # MuJoCo and small numpy arrays; torch only in the kinematics (one thread anyway)
    "render": 1,  # driving the model; Mesa's rasterizer has its own threads (LP_NUM_THREADS)
    # Every test window of a protocol in one batch: products large enough to share (two threads
    # 1.6x faster than one at a load average of 1.6; on a machine whose cores are all busy one
    # thread is faster, so pass --threads 1 there).
    "evaluate": None,
    # Batches of 16 windows, forward and backward: at the shipped CMU HMR size two threads
    # trained 1.55x faster than one on an idle machine and 6.5x slower at a load average of 1.6
    # to 3.5, when a second thread waits for a core another process holds.
    "train": IDLE,
}


def idle_cores(load: float | None = None) -> int:
    """Cores that other work leaves idle: the cores less the whole part of the 1-minute load
    average (``load``, default: now), at least one."""
    if load is None:
        try:
            load = os.getloadavg()[0]
        except OSError:  # no load average on this system
            return CORES
    return max(1, min(CORES, CORES - math.floor(load)))


def default(workload: str, load: float | None = None) -> int:
    """The default thread count of ``workload`` on this machine (``load``: see idle_cores)."""
    if workload not in DEFAULTS:
        raise ValueError(f"unknown workload {workload!r} (known: {', '.join(DEFAULTS)})")
    n = DEFAULTS[workload]
    if n == IDLE:
        return idle_cores(load)
    return CORES if n is None else int(n)


def resolve(threads: int | None, workload: str) -> int:
    """``threads`` if given (validated), else the workload's default."""
    if threads is None:
        return default(workload)
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise UserError(f"threads={threads!r}: must be a whole number of at least 1")
    return threads


@contextmanager
def using(threads: int | None, workload: str) -> Iterator[int]:
    """Run the block with ``threads`` torch threads (default: the workload's), then restore."""
    n = resolve(threads, workload)
    before = torch.get_num_threads()
    if n != before:
        torch.set_num_threads(n)
    try:
        yield n
    finally:
        if torch.get_num_threads() != before:
            torch.set_num_threads(before)


def set_for_process(threads: int | None, workload: str) -> int:
    """Set torch's threads for the rest of this process (a command's whole run)."""
    n = resolve(threads, workload)
    torch.set_num_threads(n)
    return n


@contextmanager
def environment(values: dict[str, str]) -> Iterator[None]:
    """``values`` in ``os.environ`` while worker processes start (they inherit it), then as
    before."""
    before = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in before.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
