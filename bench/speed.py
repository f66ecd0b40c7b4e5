"""Speed and memory of the forecasting models on this machine's CPU.

Protocol (the HMR paper's Table 3 comparison, H3.6M sizes): D = 54 Lie/exp-map dimensions (xyz: 96 =
32 joints x 3 coordinates), t = 50 observed frames, 10 predicted, training batch 16; HMR at the
paper's configuration (hidden 300, 10 steps, window 3), every other model at its default.

Figures, per model:
- params: parameter count in TensorFlow's convention (one bias vector per recurrent layer).
- train_s_per_1000_iter: seconds per 1,000 training iterations (Adam lr 1e-3, L2 loss on the 10
  predicted frames, the model fed its own predictions); the median time of one iteration after
  warm-up iterations, times 1,000. The median rather than the mean because other processes on a
  shared machine only ever slow iterations down.
- fps_batch1 / fps_batch64: forecasts (10 frames from 50 observed) per second under
  `torch.inference_mode()`, at batch 1 and batch 64 (batch / median time of one call).
- rollout_50s_s: seconds to forecast 1,250 frames (50 s at 25 fps) from one 50-frame observation.
- train_gflop_per_iter / forecast_gflop_batch1: floating-point operations (multiply-add = 2) of
  one training iteration's forward and backward pass, and of one 10-frame forecast at batch 1,
  counted by `torch.utils.flop_counter.FlopCounterMode` over the matrix products that actually run
  (element-wise work and the optimiser step are not counted; they are a small share of every model
  but dct_mlp).
- peak_mem_mb: memory of training, measured as the growth of the process's peak resident set size
  (`resource.getrusage(...).ru_maxrss`) over its resident set just before the model is built, across
  model construction and the training iterations: weights, gradients, Adam state and the activations
  of a batch-16 iteration. `tracemalloc` cannot see torch's allocations, and ru_maxrss is a
  high-water mark for the whole process, so every model is measured in a fresh process (spawned)
  where no earlier model can have set the mark. Includes allocator slack, so it is an upper bound.

The machine's peak matrix-product rate (`machine.peak_gemm_gflops`: a square float32 product of
side 2,048, same threads, in its own process) turns the FLOP counts into bounds: no implementation
of a model's mathematics can train faster than `train_gflop_per_iter / peak_gemm_gflops` seconds
per iteration on this CPU. `speedup_bounds()` compares that floor with res_gru's measured times,
which says whether the paper's GPU ratios can be reached here at all.

Quick mode keeps every size and cuts repetitions (1 warm-up and 1 timed training iteration, 1 + 1
calls per throughput figure) and times a 250-frame rollout instead of 1,250 frames, extrapolating
linearly through the 10-frame forecast time (a rollout costs one encoding plus a constant cost per
frame), so its figures are noisier, not different in kind. It takes about 1.5 minutes on 2 idle
cores (much longer on a busy machine: the table then carries a warning with the load average).
On a shared machine `--threads 1` gives steadier figures: an OpenMP thread waiting for a descheduled
sibling can slow multi-threaded kernels down several-fold.

Use: `hmrsim bench speed [--quick] [--json OUT] [--models hmr,res_gru] [--threads N]`, or
`run()` and `format_table()` from Python.
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import os
import platform
import resource
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from forecast.errors import UserError

DEFAULT_MODELS = ["hmr", "res_gru", "erd", "lstm3lr", "xyz", "dct_mlp"]
METRICS = [
    "params",
    "train_s_per_1000_iter",
    "fps_batch1",
    "fps_batch64",
    "rollout_50s_s",
    "peak_mem_mb",
    "train_gflop_per_iter",
    "forecast_gflop_batch1",
]
PAPER_RATIOS = {"train": 2.0, "fps": 2.3}  # HMR over Res-GRU on a GPU, the paper's Table 3
PAPER_NOTE = (
    "The HMR paper (CVPR 2019, Table 3) reports, on a GPU, HMR at 0.66x Res-GRU's parameters, "
    "2.0x faster training and 2.3x the test FPS."
)


@dataclass(frozen=True)
class Spec:
    """Sizes and repetition counts of one benchmark run."""

    dim: int = 54
    position_dim: int = 96
    observed: int = 50
    predicted: int = 10
    batch: int = 16
    throughput_batch: int = 64
    rollout_frames: int = 1250
    overrides: dict[str, dict[str, Any]] = field(
        default_factory=lambda: {"hmr": {"hidden": 300, "steps": 10, "window": 3}}
    )
    train_warmup: int = 3
    train_min_iters: int = 20
    train_min_seconds: float = 10.0
    infer_warmup: int = 3
    infer_min_calls: int = 10
    infer_min_seconds: float = 3.0
    rollout_calls: int = 3
    # None: time the full rollout. A number n: time an n-frame rollout and extrapolate linearly
    # (see the module docstring).
    rollout_measure_frames: int | None = None
    max_calls: int = 500
    gemm_size: int = 2048
    gemm_seconds: float = 2.0

    def model_config(self, name: str) -> dict[str, Any]:
        """Config overrides of model `name`; dct_mlp's window always matches the protocol's."""
        config = dict(self.overrides.get(name, {}))
        if name == "dct_mlp":
            config.setdefault("in_frames", self.observed)
            config.setdefault("out_frames", min(self.predicted, self.observed))
        return config

    def model_dim(self, space: str) -> int:
        return self.position_dim if space == "positions" else self.dim


FULL = Spec()
QUICK = Spec(
    train_warmup=1,
    train_min_iters=1,
    train_min_seconds=0.0,
    infer_warmup=1,
    infer_min_calls=1,
    infer_min_seconds=0.0,
    rollout_calls=1,
    rollout_measure_frames=250,
    gemm_seconds=0.5,
)


def _rss_now_bytes() -> int | None:
    """Current resident set size (Linux), or None where /proc is unavailable."""
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return None


def _max_rss_bytes() -> int:
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    # Linux reports kilobytes, macOS bytes.
    return int(peak) if sys.platform == "darwin" else int(peak) * 1024


def _time_calls(
    fn: Callable[[], Any], warmup: int, min_calls: int, min_seconds: float, max_calls: int
) -> list[float]:
    for _ in range(warmup):
        fn()
    times: list[float] = []
    start = time.perf_counter()
    while len(times) < max(min_calls, 1) or time.perf_counter() - start < min_seconds:
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
        if len(times) >= max_calls:
            break
    return times


def _count_gflop(fn: Callable[[], Any]) -> float:
    from torch.utils.flop_counter import FlopCounterMode

    counter = FlopCounterMode(display=False)
    with counter:
        fn()
    return counter.get_total_flops() / 1e9


def peak_gemm_gflops(size: int, seconds: float, threads: int | None) -> float:
    """Best rate of a square float32 matrix product of side `size`, in GFLOP/s (2 per multiply-add).

    The best rather than the median of the timed calls: it estimates what the core can do, and
    other processes only ever slow a call down.
    """
    import torch

    if threads is not None:
        torch.set_num_threads(threads)
    generator = torch.Generator().manual_seed(0)
    a = torch.randn(size, size, generator=generator)
    b = torch.randn(size, size, generator=generator)
    times = _time_calls(lambda: a @ b, 1, 3, seconds, 1000)
    return 2.0 * size**3 / min(times) / 1e9


def measure_model(name: str, spec: Spec, threads: int | None) -> dict[str, Any]:
    """All figures of one model, in this process (run it in a fresh one; see the module doc)."""
    import torch

    from forecast import models

    if threads is not None:
        torch.set_num_threads(threads)
    torch.manual_seed(0)
    baseline = _rss_now_bytes()
    if baseline is None:
        baseline = _max_rss_bytes()

    dim = spec.model_dim(models.MODELS[name].space)
    model = models.build(name, dim, **spec.model_config(name))
    generator = torch.Generator().manual_seed(0)
    observed = torch.randn(spec.batch, spec.observed, dim, generator=generator)
    target = torch.randn(spec.batch, spec.predicted, dim, generator=generator)

    result: dict[str, Any] = {"params": model.count_parameters(tf_biases=True)}
    train_s = train_gflop = None
    if model.trainable:
        model.train()
        optimiser = torch.optim.Adam(model.parameters(), lr=1e-3)

        def train_step() -> None:
            optimiser.zero_grad(set_to_none=True)
            loss = torch.nn.functional.mse_loss(model(observed, spec.predicted), target)
            loss.backward()
            optimiser.step()

        times = _time_calls(
            train_step,
            spec.train_warmup,
            spec.train_min_iters,
            spec.train_min_seconds,
            spec.max_calls,
        )
        train_s = statistics.median(times) * 1000.0
        optimiser.zero_grad(set_to_none=True)
        # Counted on one sequence and scaled: every model's matrix products grow linearly with
        # the batch (tested), and the count runs at full price, which quick mode cannot afford.
        train_gflop = spec.batch * _count_gflop(
            lambda: torch.nn.functional.mse_loss(
                model(observed[:1], spec.predicted), target[:1]
            ).backward()
        )
        del optimiser
    result["train_s_per_1000_iter"] = train_s
    result["train_gflop_per_iter"] = train_gflop
    result["peak_mem_mb"] = max(_max_rss_bytes() - baseline, 0) / 2**20

    model.eval()
    with torch.inference_mode():
        for key, batch in (("fps_batch1", 1), ("fps_batch64", spec.throughput_batch)):
            obs = torch.randn(batch, spec.observed, dim, generator=generator)
            times = _time_calls(
                lambda obs=obs: model(obs, spec.predicted),
                spec.infer_warmup,
                spec.infer_min_calls,
                spec.infer_min_seconds,
                spec.max_calls,
            )
            result[key] = batch / statistics.median(times)
            if batch == 1:
                result["forecast_gflop_batch1"] = _count_gflop(
                    lambda obs=obs: model(obs, spec.predicted)
                )
        obs = torch.randn(1, spec.observed, dim, generator=generator)
        frames = spec.rollout_frames
        if spec.rollout_measure_frames is not None:
            frames = min(spec.rollout_measure_frames, spec.rollout_frames)
        times = _time_calls(lambda: model(obs, frames), 0, spec.rollout_calls, 0.0, spec.max_calls)
        rollout = statistics.median(times)
        if frames < spec.rollout_frames and frames > spec.predicted:
            # Cost = fixed encoding + a constant cost per forecast frame; the 10-frame forecast at
            # batch 1 timed above gives the second point of the line.
            short = 1.0 / result["fps_batch1"]
            per_frame = max(rollout - short, 0.0) / (frames - spec.predicted)
            rollout = short + per_frame * (spec.rollout_frames - spec.predicted)
        result["rollout_50s_s"] = rollout
    result["torch_threads"] = torch.get_num_threads()
    result["dim"] = dim
    result["config"] = dataclasses.asdict(model.config)
    return result


def machine_info() -> dict[str, Any]:
    """What the figures were measured on."""
    import numpy
    import torch

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()
    return {
        "cpu": cpu,
        "logical_cores": os.cpu_count(),
        "usable_cores": usable,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "numpy": numpy.__version__,
        "mkl": torch.backends.mkl.is_available(),
        "mkldnn": torch.backends.mkldnn.is_available(),
        "device": "cpu",
        "load_average_1min": _load_average(),
    }


def _load_average() -> float | None:
    try:
        return round(os.getloadavg()[0], 2)
    except (AttributeError, OSError):
        return None


def run(
    quick: bool = False,
    models: list[str] | None = None,
    threads: int | None = None,
    *,
    spec: Spec | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """Measure `models` (default: the paper's comparison set); see the module docstring.

    `spec` replaces the protocol (sizes, repetitions; `QUICK` or `FULL` by default); `progress`
    prints one line per model to stderr.
    """
    from forecast import models as registry

    names = list(models) if models else list(DEFAULT_MODELS)
    for name in names:
        if name not in registry.MODELS:
            raise UserError(f"unknown model {name!r}; known models: {registry.available()}")
    if threads is not None and threads < 1:
        raise UserError(f"threads must be >= 1, got {threads}")
    spec = spec or (QUICK if quick else FULL)

    load_before = _load_average()
    context = multiprocessing.get_context("spawn")
    per_model: dict[str, dict[str, Any]] = {}
    used_threads = None
    configs = {}
    wall = {}
    for index, name in enumerate(names, 1):
        if progress:
            print(f"[{index}/{len(names)}] {name} ...", end="", file=sys.stderr, flush=True)
        start = time.perf_counter()
        # A fresh process per model: ru_maxrss is a process-wide high-water mark, and allocator
        # and thread-pool state left by one model would otherwise colour the next one's timings.
        with context.Pool(1) as pool:
            figures = pool.apply(measure_model, (name, spec, threads))
        wall[name] = round(time.perf_counter() - start, 2)
        if progress:
            print(f" {wall[name]:.0f} s", file=sys.stderr, flush=True)
        used_threads = figures.pop("torch_threads")
        configs[name] = {"dim": figures.pop("dim"), **figures.pop("config")}
        per_model[name] = {key: figures[key] for key in METRICS}

    if progress:
        print("peak matrix-product rate ...", end="", file=sys.stderr, flush=True)
    with context.Pool(1) as pool:
        peak = pool.apply(peak_gemm_gflops, (spec.gemm_size, spec.gemm_seconds, threads))
    if progress:
        print(f" {peak:.1f} GFLOP/s", file=sys.stderr, flush=True)

    settings = dataclasses.asdict(spec)
    settings["quick"] = bool(quick)
    settings["configs"] = configs
    settings["wall_s"] = wall
    machine = machine_info()
    machine["load_average_1min_at_start"] = load_before
    machine["peak_gemm_gflops"] = peak
    return {
        "machine": machine,
        "torch_threads": used_threads,
        "settings": settings,
        "models": per_model,
    }


def speedup_bounds(
    result: dict[str, Any], model: str = "hmr", reference: str = "res_gru"
) -> dict[str, float] | None:
    """Largest speed-ups over `reference`'s measured figures that `model`'s arithmetic allows here.

    Running every FLOP at the machine's peak matrix-product rate is the fastest any implementation
    of `model` can go: training no faster than `train_gflop_per_iter / peak` seconds per
    iteration, forecasts no more than `peak / forecast_gflop_batch1` per second (at any batch, as
    the work grows linearly with it). None when a figure is missing.
    """
    models = result.get("models", {})
    peak = result.get("machine", {}).get("peak_gemm_gflops")
    ours, ref = models.get(model), models.get(reference)
    if not peak or ours is None or ref is None:
        return None
    needed = ("train_gflop_per_iter", "forecast_gflop_batch1")
    measured = ("train_s_per_1000_iter", "fps_batch1", "fps_batch64")
    if not all(ours.get(key) for key in needed) or not all(ref.get(key) for key in measured):
        return None
    floor_train_s = ours["train_gflop_per_iter"] / peak * 1000.0
    ceiling_fps = peak / ours["forecast_gflop_batch1"]
    return {
        "train": ref["train_s_per_1000_iter"] / floor_train_s,
        "fps_batch1": ceiling_fps / ref["fps_batch1"],
        "fps_batch64": ceiling_fps / ref["fps_batch64"],
    }


def _fmt(value: float | None, unit: str) -> str:
    if value is None:
        return "-"
    if unit == "params":
        return f"{value / 1e6:.2f}M"
    if unit == "gflop" and value < 1:
        return f"{value:.3f}"
    if value >= 100:
        return f"{value:.0f}"
    if value >= 10:
        return f"{value:.1f}"
    return f"{value:.3g}"


def format_table(result: dict[str, Any]) -> str:
    """Human-readable table: each figure and its ratio to res_gru."""
    columns = [
        # key, header, unit, whether larger is better (ratio = speed-up) or a size (ratio = size)
        ("params", "params", "params", False),
        ("train_s_per_1000_iter", "train s/1k it", "s", True),
        ("fps_batch1", "FPS b=1", "fps", False),
        ("fps_batch64", "FPS b=64", "fps", False),
        ("rollout_50s_s", "50 s rollout s", "s", True),
        ("peak_mem_mb", "train peak MB", "mb", False),
        ("train_gflop_per_iter", "GFLOP/it", "gflop", False),
    ]
    models = result["models"]
    ref = models.get("res_gru")

    def ratio(key: str, value: float | None, inverse: bool) -> str:
        if ref is None or value is None or not ref.get(key) or not value:
            return ""
        r = ref[key] / value if inverse else value / ref[key]
        return f" ({r:.2f}x)"

    rows = [["model"] + [header for _, header, _, _ in columns]]
    for name, figures in models.items():
        row = [name]
        for key, _, unit, inverse in columns:
            row.append(_fmt(figures.get(key), unit) + ratio(key, figures.get(key), inverse))
        row.append(_fmt(_train_rate(figures), "gflops"))
        rows.append(row)
    rows[0].append("train GFLOP/s")
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(cell.rjust(w) for cell, w in zip(row, widths, strict=True)) for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))

    machine = result.get("machine", {})
    settings = result.get("settings", {})
    notes = [
        "",
        f"Figures are for this CPU only: {machine.get('cpu', '?')}, "
        f"{result.get('torch_threads', '?')} torch threads, torch {machine.get('torch', '?')}"
        + (" (quick mode: few repetitions, noisy)." if settings.get("quick") else "."),
        (
            "Ratios in brackets are relative to res_gru: for params, FPS and memory model / "
            "res_gru; for times the speed-up res_gru / model (above 1 = faster than res_gru)."
        ),
        (
            f"Protocol: D={settings.get('dim', '?')} (xyz {settings.get('position_dim', '?')}), "
            f"{settings.get('observed', '?')} observed -> {settings.get('predicted', '?')} "
            f"predicted, training batch {settings.get('batch', '?')}, Adam + L2, FPS = 10-frame "
            f"forecasts per second, rollout {settings.get('rollout_frames', '?')} frames at "
            "batch 1."
        ),
        PAPER_NOTE,
    ]
    notes += _bound_notes(result)
    cores = machine.get("usable_cores") or machine.get("logical_cores") or 1
    others = _others_load(machine, result.get("torch_threads") or cores)
    if others is not None and others > 0.5:
        # Other processes competing for the cores make multi-threaded kernels wait on each other;
        # the figures then say more about the machine's load than about the models.
        notes.append(
            f"WARNING: the machine was busy (other processes kept about {others:.1f} of {cores} "
            "cores busy, from the 1-min load average); rerun on an idle machine before quoting "
            "these figures."
        )
    return "\n".join(lines + notes)


def _others_load(machine: dict[str, Any], threads: int) -> float | None:
    """Load average not due to the benchmark: all of it before the run, less its threads after."""
    start, end = machine.get("load_average_1min_at_start"), machine.get("load_average_1min")
    others = []
    if start is not None:
        others.append(start)
    if end is not None:
        others.append(end - threads)
    return max(others) if others else None


def _train_rate(figures: dict[str, Any]) -> float | None:
    gflop, seconds = figures.get("train_gflop_per_iter"), figures.get("train_s_per_1000_iter")
    return gflop / (seconds / 1000.0) if gflop and seconds else None


def _bound_notes(result: dict[str, Any]) -> list[str]:
    peak = result.get("machine", {}).get("peak_gemm_gflops")
    if peak:
        lines = [
            f"GFLOP/it: one training iteration (forward + backward), counted; train GFLOP/s: that "
            f"over the measured time. Peak matrix-product rate here: {peak:.1f} GFLOP/s."
        ]
    else:
        return []
    bounds = speedup_bounds(result)
    if bounds is None:
        return lines
    lines.append(
        f"Arithmetic bound: even at {peak:.1f} GFLOP/s for every FLOP, hmr could train at most "
        f"{bounds['train']:.2f}x as fast as res_gru runs here and forecast at most "
        f"{bounds['fps_batch1']:.2f}x (batch 1) / {bounds['fps_batch64']:.2f}x (batch 64) its FPS."
    )
    if (
        bounds["train"] < PAPER_RATIOS["train"]
        or min(bounds["fps_batch1"], bounds["fps_batch64"]) < PAPER_RATIOS["fps"]
    ):
        lines.append(
            "So the paper's GPU ratios cannot be reached on this CPU at these sizes by any "
            "implementation of the same mathematics: HMR buys parallelism with FLOPs."
        )
    return lines
