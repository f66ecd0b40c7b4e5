"""One long forecast of a recording (50 s by default), as a Rollout; ``hmrsim predict``."""

from __future__ import annotations

from pathlib import Path

from forecast import datasets, retarget, trajectory
from forecast.errors import UserError
from forecast.forecaster import Forecaster, Projection, model_arrays
from forecast.limits import MAX_SECONDS
from forecast.motion import Motion
from forecast.rollout import Rollout


def resolve_input(
    source: str,
    data_dir: str | None = None,
    split: str = "test",
    sequence: str | None = None,
    dataset: str | None = None,
) -> Motion:
    """A recording: a file (read by the `dataset` loader, or the one its suffix implies), or a
    dataset's sequence (by name or index)."""
    if Path(source).is_file():
        motions = datasets.load_path(source, dataset)
        if not motions:
            raise UserError(f"{source}: no motion in the file")
        return motions[0]
    if source not in datasets.available():
        raise UserError(
            f"--input {source!r}: neither a file nor a dataset (datasets: "
            f"{', '.join(datasets.available())})"
        )
    motions = datasets.get(source).sequences(data_dir, split)
    if not motions:
        raise UserError(f"dataset {source!r} has no {split} sequences in {data_dir}")
    if sequence is None:
        return motions[0]
    names = [m.name for m in motions]
    if sequence in names:
        return motions[names.index(sequence)]
    if sequence.isdigit() and int(sequence) < len(motions):
        return motions[int(sequence)]
    raise UserError(f"--sequence {sequence!r}: not one of {', '.join(names)}")


def forecast_motion(
    fc: Forecaster,
    motion: Motion,
    start: int | None = None,
    seconds: float = 50.0,
    threads: int | None = None,
    root: str | None = trajectory.DEFAULT,
    project: Projection | None = None,
) -> Rollout:
    """Observe the frames before ``start`` (default: the forecaster's observed length) and
    forecast ``seconds``; the ground truth is whatever of the recording follows. ``root``: the
    world root's forecast, ``project``: a projection in the loop (:meth:`Forecaster.predict`).
    A recording on another skeleton or at another frame rate is first carried onto the model's
    (:func:`forecast.retarget.retarget`; the rollout's ``meta["retargeted_from"]`` says what was
    changed)."""
    motion, changed = retarget.retarget(motion, fc.skeleton, fc.fps)
    frames = model_arrays(motion, fc.space)
    start = fc.observed if start is None else int(start)
    if start < 1 or start > len(frames):
        raise UserError(
            f"--start {start}: must be between 1 and the recording's {len(frames)} frames"
        )
    if not (0 < seconds <= MAX_SECONDS):
        raise UserError(f"seconds={seconds}: must be above 0 and at most {MAX_SECONDS:g}")
    horizon = int(round(seconds * fc.fps))
    observed = frames[max(0, start - fc.observed) : start]
    truth = frames[start : start + horizon]
    truth = truth if len(truth) else None
    meta = {"retargeted_from": changed} if changed else {}
    if "keypoints" in motion.meta:
        meta["keypoints"] = motion.meta["keypoints"]
    return fc.predict(observed, frames=horizon, ground_truth=truth, threads=threads, root=root,
                      meta=meta, project=project)  # fmt: skip
