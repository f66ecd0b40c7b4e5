"""Forecasters side by side on a dataset's standard test windows (``hmrsim evaluate``).

Metrics (definitions in :mod:`forecast.metrics`):

* ``mae``: for exp-map data (H3.6M, CMU) the literature's Euler-angle error, computed on exp-maps
  recovered exactly from the forecast Lie parameters; for position data (fish, mouse) the same L2
  error on the free rotation parameters of the bones, the root's six excluded as the Euler
  protocol excludes the global translation and rotation. Forecasts in joint coordinates (the
  ``xyz`` baseline) have no angles: their MAE is not reported.
* ``mje``: mean joint error after forward kinematics, over all joints of the skeleton, in the
  root's frame (root position and orientation factored out), in the data's unit.

The channel selection of the angle error uses the ground truth's standard deviation over each
window's full predicted length, as Martinez et al.'s code does (100 frames for ``srnn8``).
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from forecast import datasets, kinematics, lie, metrics, poses
from forecast import threads as torch_threads
from forecast.datasets.base import WindowSet
from forecast.errors import CheckpointError, UserError
from forecast.forecaster import Forecaster, Projection
from forecast.rollout import Space
from forecast.skeleton import Skeleton

METRICS = ("mae", "mje")


@dataclass
class MethodSpec:
    label: str
    source: str  # "zero_velocity" or a run folder / shipped checkpoint name


def parse_methods(items: list[str]) -> list[MethodSpec]:
    """``zero_velocity``, ``NAME=RUN_DIR`` or a bare run folder (labelled by its model)."""
    specs = []
    for item in items:
        label, sep, source = item.partition("=")
        if sep:
            specs.append(MethodSpec(label.strip(), source.strip()))
        elif item == "zero_velocity":
            specs.append(MethodSpec("zero_velocity", "zero_velocity"))
        else:
            specs.append(MethodSpec("", item))
    labels = [s.label for s in specs if s.label]
    if len(set(labels)) != len(labels):
        raise UserError(f"--methods: repeated labels in {', '.join(items)}")
    return specs


def _load(source: str) -> Forecaster:
    """The forecaster of a method; a misspelt ``zero_velocity`` is named as such."""
    try:
        return Forecaster.load(source)
    except CheckpointError as exc:
        if difflib.get_close_matches(source, ["zero_velocity"], n=1, cutoff=0.8):
            raise CheckpointError(f"{exc}; or did you mean zero_velocity?") from None
        raise


def load_forecaster(
    spec: MethodSpec, skeleton: Skeleton, fps: float, loaded: Forecaster | None = None
) -> Forecaster:
    """The forecaster of `spec` for data of `skeleton` at `fps`; `loaded`: its checkpoint, if
    already read."""
    if spec.source == "zero_velocity":
        return Forecaster.zero_velocity(skeleton, fps)
    fc = loaded or Forecaster.load(spec.source)
    if not spec.label:
        spec.label = fc.method
    if fc.skeleton.parents != skeleton.parents or fc.skeleton.dof != skeleton.dof:
        raise UserError(
            f"{spec.source}: trained on skeleton {fc.skeleton.name!r}, which does not match the "
            f"dataset's {skeleton.name!r}"
        )
    return fc


def root_frame_positions(full_lie: np.ndarray, skeleton: Skeleton) -> np.ndarray:
    """Joint positions with the root's position and orientation factored out."""
    local = np.array(full_lie, dtype=np.float64)
    local[..., 0, :] = 0.0
    return kinematics.lie_to_positions(local, skeleton)


def positions_in_root_frame(positions: np.ndarray, skeleton: Skeleton) -> np.ndarray:
    """Same as :func:`root_frame_positions` for raw joint positions (may stretch bones): the
    root frame is the one :func:`~forecast.poses.positions_to_lie` fits."""
    root = poses.positions_to_lie(positions, skeleton)[..., 0, :3]
    R = lie.so3_exp(root)
    rel = positions - positions[..., :1, :]
    return np.einsum("...ji,...kj->...ki", R, rel)


def evaluate_method(
    fc: Forecaster,
    ws: WindowSet,
    metric_names: tuple[str, ...],
    bar,
    threads: int | None = None,
    project: Projection | None = None,
) -> dict:
    """Per-action per-frame errors ``{metric: {action: (T,) array}}``; ``project`` as for
    :meth:`Forecaster.forecast`."""
    sk = fc.skeleton
    out: dict[str, dict[str, np.ndarray]] = {m: {} for m in metric_names}
    expmap_data = ws.windows[0].motion.expmap is not None
    for action, windows in ws.by_action().items():
        obs = np.stack(
            [w.observed_frames("free" if fc.space == Space.LIE else "positions") for w in windows]
        )
        if fc.space == Space.POSITIONS:
            obs = obs.reshape(len(obs), obs.shape[1], -1)
        pred = fc.forecast(obs, ws.predicted, threads=threads, project=project)
        bar.update(len(windows))
        if fc.space == Space.LIE:
            pred_full = kinematics.unpack(pred, sk)
        if "mae" in metric_names:
            if fc.space != Space.LIE:
                out["mae"][action] = np.full(ws.predicted, np.nan)
            elif expmap_data:
                gt = np.stack([w.future_frames("expmap") for w in windows])
                out["mae"][action] = metrics.euler_angle_error(
                    kinematics.lie_to_expmap(pred_full, sk), gt
                )
            else:
                gt = np.stack([w.future_frames("free") for w in windows])
                channels = kinematics.rotation_channels(sk)
                out["mae"][action] = metrics.lie_angle_error(pred[..., channels], gt[..., channels])
        if "mje" in metric_names:
            gt_pos = root_frame_positions(np.stack([w.future_frames("lie") for w in windows]), sk)
            if fc.space == Space.LIE:
                pred_pos = root_frame_positions(pred_full, sk)
            else:
                pred_pos = positions_in_root_frame(pred.reshape(*pred.shape[:2], -1, 3), sk)
            out["mje"][action] = metrics.joint_error(pred_pos, gt_pos)
    return out


def horizons(ws: WindowSet) -> tuple[list[int], list[int]]:
    """Frame indices and their milliseconds; beyond the window they are omitted."""
    if ws.report_frames:
        return list(ws.report_frames), list(ws.report_ms)
    idx = metrics.horizon_indices(metrics.DEFAULT_HORIZONS_MS, ws.fps, n_frames=ws.predicted)
    return list(idx.values()), list(idx.keys())


def run(
    dataset: str,
    methods: list[str],
    data_dir: str | None = None,
    protocol: str | None = None,
    metric: str = "mae",
    observed: int = 50,
    progress: bool = True,
    threads: int | None = None,
) -> dict:
    """Evaluate and return ``{metric: report}`` where each report is the documented JSON.
    ``threads``: torch threads for the forecasts (default: the measured best, one)."""
    threads = torch_threads.resolve(threads, "evaluate")
    names = METRICS if metric == "all" else (metric,)
    if any(m not in METRICS for m in names):
        raise UserError(f"unknown metric {metric!r}; choose mae, mje or all")
    ds = datasets.get(dataset)
    specs = parse_methods(methods)
    # Checkpoints first: a bad one fails before the (possibly long) data loading.
    loaded = [None if s.source == "zero_velocity" else _load(s.source) for s in specs]
    ws = ds.test_windows(data_dir, protocol, observed=observed, progress=progress)
    if not ws.windows:
        raise UserError(f"{ws.describe()}: no test windows available ({'; '.join(ws.missing)})")
    skeleton = ws.windows[0].motion.skeleton
    forecasters = [
        load_forecaster(s, skeleton, ws.fps, fc) for s, fc in zip(specs, loaded, strict=True)
    ]
    frames, ms = horizons(ws)
    reports = {
        m: {
            "dataset": dataset,
            "protocol": ws.protocol,
            "metric": m,
            "unit": "rad" if m == "mae" else skeleton.units,
            "joints": "all" if m == "mje" else "channels with ground-truth std > 1e-4",
            "horizons_ms": ms,
            "frame_indices": frames,
            "observed_frames": ws.observed,
            "predicted_frames": ws.predicted,
            "fps": ws.fps,
            "windows": len(ws.windows),
            "description": ws.describe(),
            "results": {},
            "missing": list(ws.missing),
        }
        for m in names
    }
    total = len(ws.windows) * len(forecasters)
    with tqdm(total=total, desc="evaluate", unit="window", disable=not progress) as bar:
        for spec, fc in zip(specs, forecasters, strict=True):
            errors = evaluate_method(fc, ws, names, bar, threads)
            for m in names:
                table = {a: [float(v[i]) for i in frames] for a, v in errors[m].items()}
                table["average"] = [
                    float(np.mean([table[a][k] for a in errors[m]])) for k in range(len(frames))
                ]
                reports[m]["results"][spec.label] = table
    return reports


def _cell(v: float) -> str:
    return "n/a" if v is None or math.isnan(v) else f"{v:.3f}"


def format_table(report: dict, markdown: bool = False) -> str:
    """Per-action rows plus the average, one column per horizon, one block per method."""
    ms = report["horizons_ms"]
    header = (
        f"{report['description']}; metric {report['metric']} ({report['unit']}; {report['joints']})"
    )
    lines = [header, ""]
    for method, table in report["results"].items():
        cols = ["action", *[f"{m} ms" for m in ms]]
        rows = [[a, *map(_cell, vals)] for a, vals in table.items()]
        if markdown:
            lines += [f"**{method}**", "", "| " + " | ".join(cols) + " |"]
            lines += ["|" + "---|" * len(cols)]
            lines += ["| " + " | ".join(r) + " |" for r in rows]
        else:
            width = max(len(r[0]) for r in rows + [cols]) + 2
            lines.append(f"{method}")
            lines.append(cols[0].ljust(width) + "".join(c.rjust(9) for c in cols[1:]))
            lines += [r[0].ljust(width) + "".join(c.rjust(9) for c in r[1:]) for r in rows]
        lines.append("")
    if report["missing"]:
        lines.append(f"unavailable ({len(report['missing'])}): " + "; ".join(report["missing"]))
    return "\n".join(lines)
