"""Pictures of evaluation results (matplotlib, drawn off-screen)."""

from __future__ import annotations

import io
from pathlib import Path

from matplotlib.figure import Figure

from forecast.fileio import write_atomic


def plot_errors(reports: list[dict], path: Path) -> Path:
    """Average error against horizon, one panel per metric, one line per method."""
    # A bare Figure (no pyplot): nothing global changes, so notebooks keep their own backend.
    fig = Figure(figsize=(5.2 * len(reports), 3.8))
    axes = fig.subplots(1, len(reports), squeeze=False)
    for ax, report in zip(axes[0], reports, strict=True):
        for method, table in report["results"].items():
            ax.plot(report["horizons_ms"], table["average"], marker="o", label=method)
        ax.set_xlabel("horizon (ms)")
        ax.set_ylabel(f"{report['metric'].upper()} ({report['unit']})")
        ax.set_title(
            f"{report['dataset']} {report['protocol']}: {report['observed_frames']} -> "
            f"{report['predicted_frames']} frames",
            fontsize=9,
        )
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return save_png(fig, path)


def plot_validation(curves: dict[str, tuple[list[dict], dict]], title: str, path: Path) -> Path:
    """Validation loss (with its standard error) against iterations, one line per run, and
    zero-velocity's loss on the same windows as a band. ``curves``: label -> (the run's
    ``log.jsonl`` records, its ``config.json`` ``validation`` entry)."""
    fig = Figure(figsize=(6.0, 3.8))
    ax = fig.subplots()
    zero = None
    for label, (records, validation) in curves.items():
        points = [r for r in records if "val_loss" in r]
        its = [r["iteration"] for r in points]
        val = [r["val_loss"] for r in points]
        se = [r.get("val_se", 0.0) for r in points]
        line = ax.plot(its, val, marker=".", label=label)[0]
        low = [v - e for v, e in zip(val, se, strict=True)]
        high = [v + e for v, e in zip(val, se, strict=True)]
        ax.fill_between(its, low, high, color=line.get_color(), alpha=0.2, linewidth=0)
        zero = validation
    if zero is not None:
        z, e = zero["zero_velocity_val_loss"], zero["zero_velocity_val_se"]
        ax.axhline(z, color="black", linestyle="--", label="zero-velocity")
        ax.axhspan(z - e, z + e, color="black", alpha=0.1, linewidth=0)
    ax.set_xlabel("iteration")
    ax.set_ylabel("validation loss (chain loss, normalised)")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save_png(fig, path)


def save_png(fig: Figure, path: Path, dpi: int = 110) -> Path:
    """Lay ``fig`` out and write it as a PNG, atomically."""
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi)
    return write_atomic(path, buffer.getvalue())
