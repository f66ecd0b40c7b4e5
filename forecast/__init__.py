"""hmrsim's learning side: skeletons, Lie-algebra kinematics, datasets, models, training,
evaluation and forecasts. ``from forecast import Forecaster`` is the embedding API."""

from __future__ import annotations

__all__ = ["Forecaster", "Rollout", "StreamForecast", "StreamingForecaster"]


def __getattr__(name: str):
    # Lazy, so that importing a light module (say forecast.lie) does not load every model.
    if name == "Forecaster":
        from forecast.forecaster import Forecaster

        return Forecaster
    if name == "Rollout":
        from forecast.rollout import Rollout

        return Rollout
    if name in ("StreamingForecaster", "StreamForecast"):
        from forecast import streaming

        return getattr(streaming, name)
    raise AttributeError(f"module 'forecast' has no attribute {name!r}")
