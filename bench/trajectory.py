"""Root trajectory forecasts against the recordings: horizontal root position error.

Each method of :mod:`forecast.trajectory` is run on (1) each dataset's test protocol windows
(CMU ``ltd8``, fish and mouse ``paper``), at the protocol's report horizons, with the shipped HMR
model's own root beside them (``model``), and (2) long windows of the test recordings (a start
every second, the horizon as long as the recording allows, up to 50 s), at 1, 2, 5, 10, 20 and
40 s. The error is the horizontal distance of the forecast root from the recorded one, in the
data's unit and as a fraction of the skeleton's size; the training recordings give the same
figures for choosing the decay (``--decay``). The long windows are also reported on their own
where the body was moving when observed (mean speed at least ``MIN_SPEED`` sizes a second).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from forecast import datasets, evaluate, trajectory
from forecast.forecaster import Forecaster

KINEMATIC = ("hold", "constant_velocity", "body_frame")
LONG_HORIZONS_S = (1, 2, 5, 10, 20, 40)
DATASETS = {"cmu": "cmu_mocap_expmap", "fish": "animals", "mouse": "animals"}


def _errors(observed, future, fps: float, up, method: str, decay, size: float, skeleton):
    decay = trajectory.decay_for(skeleton) if decay is None else decay
    track = trajectory.extrapolate(
        observed, len(future), fps, up, method, decay_seconds=decay, size=size
    )
    truth = trajectory.root_transforms(future)[1]
    return trajectory.position_error(track.positions, truth, up)


def protocol(name: str, data_dir: Path, decay: float) -> dict:
    ws = datasets.get(name).test_windows(data_dir / DATASETS[name])
    sk = ws.windows[0].motion.skeleton
    frames, ms = evaluate.horizons(ws)
    out: dict = {"windows": len(ws), "horizons_ms": ms, "size": sk.size}
    per: dict[str, list[np.ndarray]] = {m: [] for m in (*KINEMATIC, "model")}
    fc = Forecaster.load(f"{name}_hmr")
    obs = np.stack([w.observed_frames() for w in ws])
    pred = fc.forecast(obs, ws.predicted)
    for i, w in enumerate(ws):
        up = trajectory.up_axis(sk)
        for m in KINEMATIC:
            per[m].append(
                _errors(obs[i], w.future_frames(), ws.fps, up, m, decay, sk.size, sk)[frames]
            )
        own = trajectory.root_transforms(pred[i])[1]
        truth = trajectory.root_transforms(w.future_frames())[1]
        per["model"].append(trajectory.position_error(own, truth, up)[frames])
    out["mean"] = {m: np.mean(v, 0).tolist() for m, v in per.items()}
    return out


def long_windows(name: str, data_dir: Path, split: str, decay: float) -> dict:
    motions = datasets.get(name).sequences(data_dir / DATASETS[name], split)
    sk = motions[0].skeleton
    fps = motions[0].fps
    observed = 50
    per = {m: {h: [] for h in LONG_HORIZONS_S} for m in KINEMATIC}
    moving = {m: {h: [] for h in LONG_HORIZONS_S} for m in KINEMATIC}
    for motion in motions:
        free = motion.free
        for start in range(observed, motion.num_frames - int(fps), int(fps)):
            obs = free[start - observed : start]
            future = free[start : start + int(50 * fps)]
            up = trajectory.up_axis(sk)
            travel = trajectory.observed_speed(obs, fps, up) >= trajectory.MIN_SPEED * sk.size
            for m in KINEMATIC:
                err = _errors(obs, future, fps, up, m, decay, sk.size, sk)
                for h in LONG_HORIZONS_S:
                    if len(err) >= h * fps:
                        per[m][h].append(float(err[int(h * fps) - 1]))
                        if travel:
                            moving[m][h].append(float(err[int(h * fps) - 1]))
    return {
        "size": sk.size,
        "windows": {str(h): len(per[KINEMATIC[0]][h]) for h in LONG_HORIZONS_S},
        "mean": _means(per),
        "moving_windows": {str(h): len(moving[KINEMATIC[0]][h]) for h in LONG_HORIZONS_S},
        "moving_mean": _means(moving),
    }


def _means(per: dict) -> dict:
    return {m: {str(h): (float(np.mean(v)) if v else None) for h, v in d.items()}
            for m, d in per.items()}  # fmt: skip


def run(data_dir: Path, decay: float | None, split: str = "test") -> dict:
    out = {"decay_seconds": decay, "fit_seconds": trajectory.FIT_SECONDS, "split": split}
    for name in DATASETS:
        entry = {"long": long_windows(name, data_dir, split, decay)}
        if split == "test":
            entry["protocol"] = protocol(name, data_dir, decay)
        out[name] = entry
    return out


def _fmt(x) -> str:
    return "-" if x is None else f"{x:.3g}"


def format_table(result: dict) -> str:
    decay = result["decay_seconds"]
    decay = "per skeleton" if decay is None else f"{decay:g} s"
    lines = [f"root position error (horizontal), decay {decay}, {result['split']} split"]
    for name in DATASETS:
        r = result[name]
        if "protocol" in r:
            p = r["protocol"]
            lines.append(f"\n{name}: protocol windows ({p['windows']}), ms: {p['horizons_ms']}")
            for m, v in p["mean"].items():
                lines.append(f"  {m:18s} " + " ".join(_fmt(x) for x in v))
        lg = r["long"]
        lines.append(f"{name}: long windows (per horizon {lg['windows']}), s: {LONG_HORIZONS_S}")
        for m, v in lg["mean"].items():
            lines.append(f"  {m:18s} " + " ".join(_fmt(v[str(h)]) for h in LONG_HORIZONS_S))
        lines.append(f"{name}: the long windows moving when observed ({lg['moving_windows']})")
        for m, v in lg["moving_mean"].items():
            lines.append(f"  {m:18s} " + " ".join(_fmt(v[str(h)]) for h in LONG_HORIZONS_S))
    return "\n".join(lines)
