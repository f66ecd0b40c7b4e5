"""The whole pipeline (``hmrsim demo``) on data and checkpoints shipped inside the package.

For each species (a CMU walk for the human, the paper's fish and mouse test subjects): observe
the first 50 frames of a real recording, forecast 50 s with HMR, Res-GRU and zero-velocity, write
each Rollout file, score every rollout for plausibility, render one video (a panel each for the
ground truth and the forecasts, with their scores) and plot the score timelines; then
``report.json`` and ``summary.md``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from forecast import kinematics, metrics, shipped
from forecast.datasets import load_path
from forecast.errors import UserError
from forecast.fileio import write_atomic, write_json
from forecast.forecaster import Forecaster
from forecast.limits import MAX_SECONDS
from sim import plausibility, projection
from sim.report import PLAUSIBLE_SCORE
from sim.video import DEFAULT_SIZE, render

# species -> (recording, checkpoint prefix, models run with the projection in the loop). The
# human forecasts 50 s of a walk, so it gets the long-term walking models (T = 100), and its HMR
# the projection (README, "Long-term forecasts"); the animals' projection changes nothing.
SPECIES = {
    "human": ("cmu_walking.npz", "cmu_walking", ("hmr",)),
    "fish": ("fish_s6.npz", "fish", ()),
    "mouse": ("mouse_s2.npz", "mouse", ()),
}
METHODS = ("hmr", "res_gru", "zero_velocity")


def _forecaster(prefix: str, method: str, motion) -> Forecaster:
    if method == "zero_velocity":
        return Forecaster.zero_velocity(motion.skeleton, motion.fps)
    name = f"{prefix}_{method}"
    if shipped.checkpoint_path(name) is None:
        raise UserError(f"the package ships no checkpoint {name!r}")
    return Forecaster.load(name)


def _joint_error_1s(rollout) -> float | None:
    """Mean joint error over the first second of the forecast, root frame fixed."""
    if rollout.ground_truth is None:
        return None
    n = min(len(rollout.ground_truth), int(round(rollout.fps)))
    sk = rollout.skeleton
    pred = kinematics.unpack(rollout.predicted[:n], sk)
    truth = kinematics.unpack(rollout.ground_truth[:n], sk)
    pred[..., 0, :] = 0.0
    truth[..., 0, :] = 0.0
    err = metrics.joint_error(
        kinematics.lie_to_positions(pred, sk)[None], kinematics.lie_to_positions(truth, sk)[None]
    )
    return float(np.mean(err))


def run_species(
    species: str,
    out: Path,
    seconds: float,
    video_seconds: float | None,
    size,
    progress: bool,
    threads: int | None = None,
    log: Callable[[str], None] | None = None,
) -> dict:
    from sim.plots import plot_timeline  # matplotlib, loaded only by a run (not by --help)

    asset, prefix, projected = SPECIES[species]
    motion = load_path(shipped.data_path(asset))[0]
    result = {"recording": asset, "fps": motion.fps, "methods": {}}
    rollouts, reports = [], []
    for method in METHODS:
        fc = _forecaster(prefix, method, motion)
        observed = motion.free[: fc.observed]
        started = time.perf_counter()
        truth = motion.free[fc.observed :]
        project = projection.calibrated(fc.skeleton, fc.fps) if method in projected else None
        rollout = fc.predict(observed, seconds=seconds, ground_truth=truth, threads=threads,
                             project=project)  # fmt: skip
        forecast_s = time.perf_counter() - started
        path = rollout.save(out / f"{species}_{method}.npz")
        report = plausibility.score(rollout)
        report.save(out / f"{species}_{method}_score.json")
        plot = plot_timeline(report, out / f"{species}_{method}_score.png")
        result["methods"][method] = {
            "checkpoint": None if method == "zero_velocity" else f"{prefix}_{method}",
            "projected": project is not None,
            "rollout": path.name,
            "forecast_seconds": forecast_s,
            "naturalness": report.score,
            "plausible_seconds": report.plausible_seconds,
            "timeline_mean": report.timeline_mean,
            "joint_error_first_second": _joint_error_1s(rollout),
            "score_report": f"{species}_{method}_score.json",
            "score_plot": plot.name,
        }
        rollouts.append(rollout)
        reports.append(report)
        if log is not None:
            log(f"{species} {method}: {seconds:g} s forecast in {forecast_s:.1f} s, "
                f"naturalness {report.score:.1f}")  # fmt: skip
    if log is not None:
        log(f"{species}: rendering {species}.mp4")
    video = render(rollouts, out / f"{species}.mp4", size=size, seconds=video_seconds,
                   progress=progress, reports=reports)  # fmt: skip
    result["video"] = video.name
    return result


def summary_markdown(report: dict) -> str:
    lines = [
        "# hmrsim demo",
        "",
        f"Each forecast observes the first 50 frames of a real recording and runs "
        f"{report['seconds']:g} s. Naturalness: the plausibility score (0-100, "
        "docs/plausibility.md) against the shipped statistics of real motion. It scores the "
        "whole forecast at once, so a fault anywhere in it counts against all of it; the "
        "timeline scores each second on its own (freezing aside: a frozen second is one that "
        "never moves again), and its mean is higher wherever faults are "
        "confined to some seconds. Plausible for: seconds until the timeline first falls below "
        f"{PLAUSIBLE_SCORE:g}. Joint error: mean over the first second against the recording "
        "(root frame fixed; the recording's unit). Checkpoint: the shipped one each forecast "
        "comes from; '+ projection': run with the plausibility projection in the loop.",
        "",
        "| species | method | checkpoint | naturalness | plausible for | timeline mean | joint "
        "error, first second | video |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for species, r in report["species"].items():
        for method, m in r["methods"].items():
            err = m["joint_error_first_second"]
            err_text = "n/a" if err is None else f"{err:.1f}"
            checkpoint = m.get("checkpoint") or "-"
            if m.get("projected"):
                checkpoint += " + projection"
            lines.append(
                f"| {species} | {method} | {checkpoint} | {m['naturalness']:.1f} | "
                f"{_seconds(m['plausible_seconds'])} | {_value(m['timeline_mean'])} | "
                f"{err_text} | {r['video']} |"
            )
    lines.append("")
    for species, r in report["species"].items():
        lines += [f"- {line}" for line in _below_zero_velocity(species, r["methods"])]
    lines += ["", f"Total time: {report['elapsed_seconds']:.0f} s."]
    return "\n".join(lines) + "\n"


def _below_zero_velocity(species: str, methods: dict) -> list[str]:
    """A plain sentence for every learned model that is less natural than a frozen pose."""
    frozen = methods.get("zero_velocity", {}).get("naturalness")
    if frozen is None:
        return []
    return [
        f"{species}: {method} scores below zero-velocity ({m['naturalness']:.1f} against "
        f"{frozen:.1f}): over the whole forecast it is less natural than holding the last "
        "observed pose."
        for method, m in methods.items()
        if method != "zero_velocity" and m["naturalness"] < frozen
    ]


def _seconds(x: float | None) -> str:
    return "n/a" if x is None else f"{x:g} s"


def _value(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.1f}"


def run(
    out: str | Path = "demo_out",
    species: tuple[str, ...] = tuple(SPECIES),
    seconds: float = 50.0,
    video_seconds: float | None = 20.0,
    size: tuple[int, int] = DEFAULT_SIZE,
    progress: bool = True,
    threads: int | None = None,
    log: Callable[[str], None] | None = None,
) -> dict:
    """Forecast, score and render each species' demo into ``out``; ``log`` receives a line as
    each forecast is scored and each video starts."""
    for sp in species:
        if sp not in SPECIES:
            raise UserError(f"unknown species {sp!r}; choose {', '.join(SPECIES)} or all")
    if not (0 < seconds <= MAX_SECONDS):
        raise UserError(f"seconds={seconds}: must be above 0 and at most {MAX_SECONDS:g}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    report = {"seconds": seconds, "species": {}}
    for sp in species:
        report["species"][sp] = run_species(
            sp, out, seconds, video_seconds, size, progress, threads, log
        )
    report["elapsed_seconds"] = time.perf_counter() - started
    write_json(out / "report.json", report)
    write_atomic(out / "summary.md", summary_markdown(report).encode())
    return report
