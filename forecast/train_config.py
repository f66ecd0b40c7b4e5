"""A training run's settings: :class:`TrainConfig`, each setting checked when it is made, and
how flat settings (from ``--set`` or a TOML file, train and model keys mixed) become one."""

from __future__ import annotations

import dataclasses
import difflib
import math
import tomllib
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path

from forecast.datasets.windows import SAMPLERS, VALIDATION_SPLITS
from forecast.errors import UserError


class RootFrame(StrEnum):
    """How a Lie-space model sees each window's root: relative to its last observed frame (no
    heading wrap at pi, no global position to predict), or as recorded."""

    RELATIVE = "relative"
    ABSOLUTE = "absolute"


@dataclass
class TrainConfig:
    dataset: str = "synthetic-mouse"
    model: str = "hmr"
    data_dir: str | None = None
    actions: str = ""  # comma-separated: train on these actions only (CMU, H3.6M); "": all
    iterations: int = 20000
    batch_size: int = 16
    lr: float = 1e-3
    lr_decay: float = 0.9
    lr_decay_every: int = 10000
    clip: float = 5.0
    observed: int = 50
    horizon: int = 10
    loss: str = "chain"
    position_weight: float = 0.0
    # Gaussian noise (std, in normalised units) on the observed frames of each training window:
    # a model fed its own slightly-off forecasts for minutes must have seen off inputs.
    input_noise: float = 0.0
    # Forecasts longer than this many frames are made of chunks this long, each from the last
    # `observed` frames (re-anchored, so the root-relative inputs stay in the trained range); 0:
    # one pass. Recorded with the run; used by the Forecaster.
    anchor_every: int = 0
    seed: int = 0
    sample_by: str = ""  # "": the dataset's default (Dataset.sample_by)
    val_by: str = ""  # "": the dataset's default (Dataset.validation_by)
    val_fraction: float = 0.1  # for val_by=tail only
    val_every: int = 250
    val_windows: int = 256
    root: str = RootFrame.RELATIVE
    checkpoint_every: int = 1000
    threads: int = 0  # 0: the measured default for training (forecast.threads)

    def __post_init__(self) -> None:
        at_least_one = ("iterations", "batch_size", "lr_decay_every", "observed", "horizon",
                        "val_every", "val_windows", "checkpoint_every")  # fmt: skip
        for key in at_least_one:
            if getattr(self, key) < 1:
                raise UserError(f"setting {key}={getattr(self, key)}: must be at least 1")
        positive = {"lr": self.lr, "clip": self.clip}
        for key, value in positive.items():
            if not (value > 0 and math.isfinite(value)):  # also catches NaN
                raise UserError(f"setting {key}={value}: must be a positive number")
        if self.seed < 0:
            raise UserError(f"setting seed={self.seed}: must be >= 0")
        if not 0 < self.lr_decay <= 1:
            raise UserError(f"setting lr_decay={self.lr_decay}: must be in (0, 1]")
        if not self.position_weight >= 0:
            raise UserError(f"setting position_weight={self.position_weight}: must be >= 0")
        if not (self.input_noise >= 0 and math.isfinite(self.input_noise)):
            raise UserError(f"setting input_noise={self.input_noise}: must be >= 0")
        if self.anchor_every < 0:
            raise UserError(f"setting anchor_every={self.anchor_every}: must be >= 0 (0: never)")
        if self.threads < 0:
            raise UserError(f"setting threads={self.threads}: must be >= 0 (0: the default)")
        if self.val_by and self.val_by not in VALIDATION_SPLITS:
            raise UserError(
                f"setting val_by={self.val_by}: choose one of {', '.join(VALIDATION_SPLITS)}"
            )
        if self.sample_by and self.sample_by not in SAMPLERS:
            raise UserError(
                f"setting sample_by={self.sample_by}: choose one of {', '.join(SAMPLERS)}"
            )
        if self.actions and not all(a.strip() for a in self.actions.split(",")):
            raise UserError(f"setting actions={self.actions!r}: an empty action name")
        if self.root not in tuple(RootFrame):
            raise UserError(f"setting root={self.root}: choose one of {', '.join(RootFrame)}")


TRAIN_KEYS = {f.name for f in dataclasses.fields(TrainConfig)}


def _coerce(value: object, target_type: type | str) -> object:
    if value is None and target_type in (str, "str"):
        return ""  # how runs resumed before this was fixed recorded an empty text setting
    if not isinstance(value, str):
        # From a TOML file: already typed, and it must be the setting's type.
        numeric = isinstance(value, int | float) and not isinstance(value, bool)
        if target_type in (int, "int") and not (numeric and float(value).is_integer()):
            raise ValueError
        if target_type in (float, "float") and not numeric:
            raise ValueError
        if target_type in (str, "str") or (target_type == "str | None" and value is not None):
            raise ValueError
        return int(value) if target_type in (int, "int") else value
    if target_type in (int, "int"):
        return int(value)
    if target_type in (float, "float"):
        return float(value)
    if target_type == "str | None" and value.lower() in ("none", "null", ""):
        return None
    return value


def split_settings(settings: dict) -> tuple[TrainConfig, dict]:
    """Train keys into a :class:`TrainConfig`; every other key is a model setting."""
    train, model = {}, {}
    types = {f.name: f.type for f in dataclasses.fields(TrainConfig)}
    for key, value in settings.items():
        if key in TRAIN_KEYS:
            try:
                train[key] = _coerce(value, types[key])
            except ValueError:
                expected = getattr(types[key], "__name__", str(types[key]))
                raise UserError(f"setting {key}={value!r}: expected {expected}") from None
        else:
            model[key] = value
    return TrainConfig(**train), model


def check_model_settings(model: str, model_settings: dict) -> None:
    """Every key that is not a train setting must be one of ``model``'s; a typo is named with
    the closest known key and both lists (train settings and the model's)."""
    from forecast import models

    try:
        fields = [f.name for f in dataclasses.fields(models.config_class(model)) if f.init]
    except (KeyError, ValueError):
        return  # an unknown model is reported by name where the model is built
    unknown = [k for k in model_settings if k not in fields]
    if not unknown:
        return
    key = unknown[0]
    close = difflib.get_close_matches(key, [*TRAIN_KEYS, *fields], n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    raise UserError(
        f"unknown setting {key!r}{hint}; train settings: {', '.join(sorted(TRAIN_KEYS))}; "
        f"{model} settings: {', '.join(fields) or '(none)'}"
    )


def read_config_file(path: str) -> dict:
    p = Path(path)
    if not p.is_file():
        raise UserError(f"{p}: no such config file")
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise UserError(f"{p}: not a UTF-8 text file (TOML is UTF-8)") from None
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{p}: not valid TOML ({exc})") from None
    flat = {}
    for key, value in data.items():
        # [train] and [model] tables are allowed for readability; keys are unique across them.
        if isinstance(value, dict):
            flat.update(value)
        else:
            flat[key] = value
    return flat
