"""The report's derived figures: seconds until the timeline first falls below 50, the timeline's
mean, and the plain sentence the demo writes when a learned model is below zero-velocity."""

from __future__ import annotations

import pytest

from sim import demo
from sim.report import PLAUSIBLE_SCORE, Report, plausible_seconds


@pytest.mark.parametrize("timeline, seconds", [
    ([100, 90, 60, 49.9, 100], 3.0), ([10, 100], 0.0), ([100, 50, 50], 3.0), ([], 0.0),
])  # fmt: skip
def test_plausible_seconds(timeline, seconds) -> None:
    assert PLAUSIBLE_SCORE == 50
    assert plausible_seconds(timeline) == seconds


def test_report_carries_them() -> None:
    report = Report({"score": 22.0, "timeline": {"second": [1, 2, 3], "score": [100, 70, 10]}})
    assert report.plausible_seconds == 2.0 and report.data["plausible_seconds"] == 2.0
    assert report.timeline_mean == pytest.approx(60.0)
    assert Report({"score": 1.0}).plausible_seconds is None


def test_demo_says_when_a_model_is_below_zero_velocity() -> None:
    methods = {
        "hmr": {"naturalness": 3.5},
        "res_gru": {"naturalness": 22.3},
        "zero_velocity": {"naturalness": 16.7},
    }
    lines = demo._below_zero_velocity("mouse", methods)
    assert len(lines) == 1 and lines[0].startswith("mouse: hmr scores below zero-velocity")
