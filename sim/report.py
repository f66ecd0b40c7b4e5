"""A plausibility report: the JSON-ready data of one scored rollout, its text summary, and the
table and JSON document of several (``hmrsim score``). Definitions: docs/plausibility.md."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from forecast.fileio import write_atomic

PLAUSIBLE_SCORE = 50.0
"""A second of forecast is plausible while its own score (the timeline's) is at least this."""

OVERALL_VS_TIMELINE = (
    "the overall score rates the whole forecast at once, so a fault anywhere counts against all "
    "of it; the timeline rates each second on its own (freezing aside: a frozen second is one "
    "that never moves again), so its mean is higher where faults are confined to some seconds"
)


@dataclass
class Report:
    """A rollout's plausibility: metric values, score terms, timeline, as JSON-ready data."""

    data: dict

    def __post_init__(self) -> None:
        per_second = self.data.get("timeline", {}).get("score")
        if per_second is not None:
            self.data["plausible_seconds"] = plausible_seconds(per_second)

    @property
    def score(self) -> float:
        return float(self.data["score"])

    @property
    def plausible_seconds(self) -> float | None:
        """Seconds of forecast until the timeline first falls below :data:`PLAUSIBLE_SCORE`."""
        return self.data.get("plausible_seconds")

    @property
    def timeline_mean(self) -> float | None:
        sc = self.data.get("timeline", {}).get("score")
        return float(np.mean(sc)) if sc else None

    def to_json(self) -> str:
        return json.dumps(json_safe(self.data), indent=2, allow_nan=False) + "\n"

    def save(self, path: str | Path) -> Path:
        return write_atomic(path, self.to_json().encode())

    def summary(self) -> str:
        d = self.data
        lines = [
            f"{d['method']} on {d['skeleton']}: naturalness {d['score']:.1f} / 100 "
            f"({d['frames']['predicted']} predicted frames at {d['fps']:g} fps, "
            f"{d['space']} space; definitions {d['definitions_version']})",
            f"reference: {d['reference']['source']} ({d['reference']['frames']} frames)",
        ]
        for term, t in d["terms"].items():
            lines.append(
                f"  {term:<19} {t['input']:<17} {_fmt(t['value']):>10}  ok <= {_fmt(t['ok']):>9}"
                f"  factor {t['factor']:.3f}"
            )
        if "joint_limits" in d.get("assessed", {}):
            lines.append(f"  joint_limits {d['assessed']['joint_limits']}")
        for note in d["notes"]:
            lines.append(f"  note: {note}")
        if d.get("timeline", {}).get("score"):
            sc = d["timeline"]["score"]
            lines.append(
                f"  per-second score: first {sc[0]:.1f}, last {sc[-1]:.1f}, min {min(sc):.1f}, "
                f"mean {self.timeline_mean:.1f} ({len(sc)} s); plausible (>= "
                f"{PLAUSIBLE_SCORE:g}) for {self.plausible_seconds:g} s"
            )
            lines.append(f"  ({OVERALL_VS_TIMELINE})")
        if "versus_ground_truth" in d:
            v = d["versus_ground_truth"]
            w = v["mean"]
            lines.append(
                f"versus ground truth, mean of {v['seconds']} s ({v['features']} moving "
                f"{v['quantity']}): NPSS {_fmt(w['npss'])}, PS-KL pred->gt "
                f"{_fmt(w['ps_kl_pred_gt'])} / gt->pred {_fmt(w['ps_kl_gt_pred'])}, PS entropy "
                f"pred {_fmt(w['ps_entropy_pred'])} / gt {_fmt(w['ps_entropy_gt'])} (per second "
                "in the JSON report)"
            )
        return "\n".join(lines)


def mean_scores(reports: list[Report]) -> dict[str, dict[str, float]]:
    """Mean naturalness per skeleton and method (the rollouts' `method`), in order of appearance."""
    groups: dict[str, dict[str, list[float]]] = {}
    for r in reports:
        groups.setdefault(r.data["skeleton"], {}).setdefault(r.data["method"], []).append(r.score)
    return {
        sk: {m: float(np.mean(v)) for m, v in methods.items()} for sk, methods in groups.items()
    }


def summary_table(names: list[str], reports: list[Report]) -> str:
    """One line per rollout (naturalness, worst second, NPSS against ground truth where there is
    one), then the mean score per method."""
    rows = [("rollout", "method", "skeleton", "naturalness", "plausible for", "worst second",
             "NPSS (mean/s)")]  # fmt: skip
    for name, r in zip(names, reports, strict=True):
        d = r.data
        worst = d.get("timeline", {}).get("score")
        npss = d.get("versus_ground_truth", {}).get("mean", {}).get("npss")
        good = r.plausible_seconds
        rows.append((name, d["method"], d["skeleton"], f"{r.score:.1f}",
                     "-" if good is None else f"{good:g} s",
                     f"{min(worst):.1f}" if worst else "-", _fmt(npss)))  # fmt: skip
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(w) if i < 3 else c.rjust(w) for i, (c, w) in
                       enumerate(zip(row, widths, strict=True))) for row in rows]  # fmt: skip
    lines.insert(1, "  ".join("-" * w for w in widths))
    lines.append("")
    for skeleton, methods in mean_scores(reports).items():
        for method, mean in methods.items():
            count = sum(
                (r.data["skeleton"], r.data["method"]) == (skeleton, method) for r in reports
            )
            lines.append(
                f"mean naturalness, {method} on {skeleton}: {mean:.1f} / 100 over {count} "
                "rollout(s)"
            )
    return "\n".join(lines)


def reports_json(names: list[str], reports: list[Report]) -> str:
    """Several rollouts' reports as one JSON document, with the mean score per skeleton and
    method."""
    data = {
        "reports": {name: r.data for name, r in zip(names, reports, strict=True)},
        "mean_score": mean_scores(reports),
    }
    return json.dumps(json_safe(data), indent=2, allow_nan=False) + "\n"


def plausible_seconds(per_second: list[float]) -> float:
    """Whole seconds before the first one scored below :data:`PLAUSIBLE_SCORE` (all of them if
    none is)."""
    for k, value in enumerate(per_second):
        if value < PLAUSIBLE_SCORE:
            return float(k)
    return float(len(per_second))


def _fmt(x) -> str:
    if x is None:
        return "-"
    return f"{x:.4g}"


def json_safe(x):
    """JSON-safe: NaN and inf become None, numpy scalars become floats."""
    if isinstance(x, dict):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [json_safe(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x
