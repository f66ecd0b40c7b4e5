"""Pictures of plausibility reports (matplotlib, drawn off-screen)."""

from __future__ import annotations

from pathlib import Path

from matplotlib.figure import Figure

from forecast.plots import save_png
from sim.report import Report


def plot_timeline(report: Report, path: str | Path) -> Path:
    """Per-second score and metric timelines of a rollout, each metric against the band real
    motion stays in (below its 99th percentile over one-second blocks of the reference)."""
    data = report.data
    timeline = data.get("timeline")
    if not timeline or not timeline["second"]:
        raise ValueError("the report has no timeline (score it with timeline=True)")
    seconds = timeline["second"]
    terms = [t for t in timeline if t not in ("second", "score", "ok")]
    # A bare Figure (no pyplot): nothing global changes, so notebooks keep their own backend.
    fig = Figure(figsize=(8, 1.6 * (len(terms) + 1)))
    axes = fig.subplots(len(terms) + 1, 1, sharex=True, squeeze=False)
    axes = axes[:, 0]
    axes[0].plot(seconds, timeline["score"], color="black")
    axes[0].set_ylim(0, 102)
    axes[0].set_ylabel("score")
    axes[0].set_title(
        f"{data['method']} on {data['skeleton']}: naturalness {data['score']:.0f}/100", fontsize=10
    )
    for ax, term in zip(axes[1:], terms, strict=True):
        values = [float("nan") if v is None else v for v in timeline[term]]
        ok = timeline.get("ok", {}).get(term)
        if ok is not None:
            ax.axhspan(0, ok, color="tab:green", alpha=0.15, lw=0, label="real motion")
        ax.plot(seconds, values, color="tab:blue")
        ax.set_ylabel(term.replace("_", " "), fontsize=8)
        ax.grid(alpha=0.3)
    axes[1 if terms else 0].legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("second of the forecast")
    return save_png(fig, path, dpi=100)
