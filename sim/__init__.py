"""hmrsim's MuJoCo side: models of the skeletons, driving them with forecasts, plausibility
scores and videos. ``from sim import score, score_many, render`` is the embedding API."""

from __future__ import annotations

__all__ = ["render", "score", "score_many"]


def __getattr__(name: str):
    # Lazy, so that importing one module (say sim.mjcf) does not open a GL context.
    if name == "score":
        from sim.plausibility import score

        return score
    if name == "score_many":
        from sim.batch import score_many

        return score_many
    if name == "render":
        from sim.video import render

        return render
    raise AttributeError(f"module 'sim' has no attribute {name!r}")
