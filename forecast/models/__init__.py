"""Registry of forecasting models.

Each model lives in its own module, defines a `Config` dataclass (with an optional
`skeleton_defaults(skeleton)` class method for defaults that depend on the species) and
registers itself with `@register("name", Config)`; the imports at the bottom of this file make
registration happen. Adding a model is one new file plus one import line here.

`build(name, dim, **overrides)` accepts overrides as Python values or as strings (the CLI's
`--set key=value` delivers strings) and coerces strings to the field's declared type.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Callable
from typing import Any

from .base import ForecastModel

MODELS: dict[str, type[ForecastModel]] = {}

_TRUE = {"1", "true", "yes", "on", "y", "t"}
_FALSE = {"0", "false", "no", "off", "n", "f"}


def register(
    name: str, config: type | None = None
) -> Callable[[type[ForecastModel]], type[ForecastModel]]:
    """Class decorator adding a `ForecastModel` subclass to `MODELS` under `name`, with
    `config` (a dataclass) as its `Config`; without one the class must already define it."""

    def decorator(cls: type[ForecastModel]) -> type[ForecastModel]:
        if name in MODELS and MODELS[name] is not cls:
            raise ValueError(f"model name {name!r} is already registered by {MODELS[name]!r}")
        if not (isinstance(cls, type) and issubclass(cls, ForecastModel)):
            raise TypeError(f"{cls!r} is not a ForecastModel subclass")
        config_cls = config if config is not None else getattr(cls, "Config", None)
        if config_cls is None or not dataclasses.is_dataclass(config_cls):
            raise TypeError(f"{cls.__name__} must have a dataclass `Config`")
        cls.Config = config_cls
        cls.name = name
        MODELS[name] = cls
        return cls

    return decorator


def available() -> list[str]:
    """Registered model names, sorted."""
    return sorted(MODELS)


def _lookup(name: str) -> type[ForecastModel]:
    try:
        return MODELS[name]
    except KeyError:
        raise ValueError(
            f"unknown model {name!r}; known models: {', '.join(available())}"
        ) from None


def config_class(name: str) -> type:
    """The `Config` dataclass of model `name`."""
    return _lookup(name).Config


def skeleton_defaults(name: str, skeleton: str) -> dict[str, Any]:
    """Settings of model `name` whose default depends on the skeleton it is trained on: its
    `Config.skeleton_defaults(skeleton)`, where the config defines one."""
    hook = getattr(config_class(name), "skeleton_defaults", None)
    return dict(hook(skeleton)) if hook is not None else {}


def _coerce(key: str, value: Any, annotation: Any) -> Any:
    """Convert `value` to `annotation` where that is unambiguous (mostly strings from the CLI)."""
    origin = typing.get_origin(annotation)
    if origin is typing.Union or origin is types.UnionType:
        options = typing.get_args(annotation)
        if type(None) in options and (
            value is None or (isinstance(value, str) and value.lower() in {"none", "null"})
        ):
            return None
        errors = []
        for option in options:
            if option is type(None):
                continue
            try:
                return _coerce(key, value, option)
            except ValueError as exc:
                errors.append(str(exc))
        raise ValueError("; ".join(errors))
    if annotation is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.strip().lower() in _TRUE | _FALSE:
            return value.strip().lower() in _TRUE
        if isinstance(value, int) and value in (0, 1):
            return bool(value)
    elif annotation is int:
        # bool is an int subclass; accepting True as 1 would hide typos like `--set hidden=true`.
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        if isinstance(value, float) and value.is_integer():
            return int(value)
        if isinstance(value, str):
            try:
                return int(value.strip())
            except ValueError:
                try:
                    as_float = float(value)
                except ValueError:
                    pass
                else:
                    if as_float.is_integer():
                        return int(as_float)
    elif annotation is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
        if isinstance(value, str):
            try:
                return float(value.strip())
            except ValueError:
                pass
    elif annotation is str:
        if isinstance(value, str):
            return value
    elif isinstance(annotation, type) and isinstance(value, annotation):
        return value
    name = getattr(annotation, "__name__", str(annotation))
    raise ValueError(f"config key {key!r} expects {name}, got {value!r}")


def build(name: str, dim: int, **overrides: Any) -> ForecastModel:
    """Construct model `name` for `dim`-dimensional frames: default `Config` plus overrides."""
    cls = _lookup(name)
    config_cls = cls.Config
    hints = typing.get_type_hints(config_cls)
    valid = [f.name for f in dataclasses.fields(config_cls) if f.init]
    kwargs = {}
    for key, value in overrides.items():
        if key not in valid:
            raise ValueError(
                f"unknown config key {key!r} for model {name!r}; valid keys: "
                f"{', '.join(valid) if valid else '(none)'}"
            )
        kwargs[key] = _coerce(key, value, hints[key])
    return cls(dim, config_cls(**kwargs))


# Imported for their side effect: each module registers its model.
from . import (  # noqa: E402
    dct_mlp,  # noqa: F401
    erd,  # noqa: F401
    hmr,  # noqa: F401
    lstm3lr,  # noqa: F401
    res_gru,  # noqa: F401
    xyz,  # noqa: F401
    zero_velocity,  # noqa: F401
)

__all__ = [
    "MODELS",
    "ForecastModel",
    "available",
    "build",
    "config_class",
    "register",
    "skeleton_defaults",
]
