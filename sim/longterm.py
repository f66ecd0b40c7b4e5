"""The paper's long-term protocol (section 4.2, Fig. 4) as one scored experiment.

Each model is trained on one activity (CMU: an action such as walking; the animals: their whole
training split) with a training output window of ``T = 100`` frames, rolled out for 50 s from
every test window, and every rollout is scored by the simulator. The table gives, per model, the
median 50-s score, how long the per-second timeline stays natural, and the metrics behind the
paper's five sentences (frozen fraction and freeze time, jerk ratio, bone drift, joint-range
excess); :func:`claims` says which sentences the simulator confirms, and with which metric.

Data flow as everywhere in hmrsim: runs (``OUT/runs/MODEL``, resumed where they stopped) ->
rollout files (``OUT/rollouts/MODEL/window_K.npz``) -> reports (``OUT/scores.jsonl``, scored on
every core by :mod:`sim.batch` and resumed) -> the table, the timeline plot and a video.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from forecast import datasets, evaluate
from forecast import rollout as rollouts
from forecast import train as training
from forecast.errors import UserError
from forecast.fileio import write_atomic
from forecast.forecaster import Forecaster, Projection
from sim import batch
from sim.projection import calibrated

MODELS = ("hmr", "res_gru", "erd", "lstm3lr", "xyz", "dct_mlp")
# Sizes of the long-term runs: the shipped short-term sizes for HMR and Res-GRU; 256 units for
# the baselines, whose paper sizes (1000-unit LSTMs) take several hours a run on one CPU core.
MODEL_SETTINGS = {
    "hmr": {"hidden": 128, "normalise_gates": True},
    "res_gru": {"hidden": 256},
    "erd": {"encoder": 256, "hidden": 256, "decoder": 256},
    "lstm3lr": {"hidden": 256},
    "xyz": {"hidden": 256},
    "dct_mlp": {},
}
# Per dataset: the animals' HMR sizes are the paper's (mouse 100); the fish's 800 is cut to 128
# as for the short-term runs.
DATASET_SETTINGS = {"mouse": {"hmr": {"hidden": 100}}}
TRAIN_WINDOW = 100  # the paper's T
NATURAL = 50.0  # a second whose timeline score is below this is not natural
SHORT_TERM_MS = (80, 160, 320, 400)


@dataclass(frozen=True)
class Setup:
    """What the experiment runs on: ``dataset`` (``cmu``, ``mouse`` or ``fish``), its
    ``actions`` (CMU; empty: all) and the data folder."""

    dataset: str
    data_dir: str | None = None
    actions: tuple[str, ...] = ()
    seconds: float = 50.0
    iterations: int = 1500
    extra: dict = field(default_factory=dict)  # more train settings for every run
    # The world root of the rollouts (forecast.trajectory.METHODS); None: poses only, as the
    # paper compares them (it does not model global translation), so no ground terms.
    trajectory: str | None = None

    def __post_init__(self) -> None:
        if self.dataset not in ("cmu", "mouse", "fish"):
            raise UserError(f"long-term: dataset {self.dataset!r}; choose cmu, mouse or fish")
        if self.actions and self.dataset != "cmu":
            raise UserError(f"long-term: {self.dataset} has no actions; it trains on all of it")
        known = datasets.get(self.dataset).actions if self.actions else ()
        unknown = [a for a in self.actions if a not in known]
        if unknown:
            raise UserError(f"long-term: {', '.join(unknown)} not among cmu's actions "
                            f"({', '.join(known)})")  # fmt: skip

    def windows(self) -> list:
        """The test windows the rollouts start from (the dataset's default protocol)."""
        ds = datasets.get(self.dataset, **({"actions": self.actions} if self.actions else {}))
        ws = ds.test_windows(self.data_dir, progress=False)
        if not ws.windows:
            raise UserError(f"{ws.describe()}: no test windows ({'; '.join(ws.missing)})")
        return ws

    def train_settings(self, model: str) -> dict:
        settings = {
            "dataset": self.dataset, "model": model, "horizon": TRAIN_WINDOW,
            "anchor_every": TRAIN_WINDOW, "iterations": self.iterations, "val_every": 100,
            "checkpoint_every": 100, **MODEL_SETTINGS[model],
            **DATASET_SETTINGS.get(self.dataset, {}).get(model, {}), **self.extra,
        }  # fmt: skip
        if self.data_dir is not None:
            settings["data_dir"] = self.data_dir
        if self.actions:
            settings["actions"] = ",".join(self.actions)
        return settings


def train_runs(setup: Setup, models: Sequence[str], out: Path, progress: bool = True) -> dict:
    """Train (or resume, or keep when finished) ``OUT/runs/MODEL`` for each model; returns
    model -> run folder."""
    runs = {}
    for model in models:
        if model not in MODEL_SETTINGS:
            raise UserError(f"long-term: unknown model {model!r}; choose from {', '.join(MODELS)}")
        run_dir = out / "runs" / model
        started = (run_dir / "last.pt").exists()
        training.train(setup.train_settings(model), run_dir, resume=started, progress=progress)
        runs[model] = run_dir
    return runs


@dataclass(frozen=True)
class Entry:
    """One row of the table: a forecaster, and the projection it runs with (or none)."""

    forecaster: Forecaster
    project: Projection | None = None


def make_rollouts(
    setup: Setup, entries: dict[str, Entry], out: Path, progress: bool = True
) -> list[Path]:
    """``seconds`` of forecast from every test window by every forecaster, as rollout files
    (existing ones are kept: a rerun after a crash does not redo them)."""
    from tqdm import tqdm

    ws = setup.windows()
    paths = []
    jobs = [(name, k, w) for name in entries for k, w in enumerate(ws.windows)]
    for name, k, w in tqdm(jobs, desc="forecast", unit="rollout", disable=not progress):
        path = out / "rollouts" / name / f"window_{k}.npz"
        paths.append(path)
        if path.exists():
            continue
        fc, project = entries[name].forecaster, entries[name].project
        observed = w.observed_frames("free" if fc.space == "lie" else "positions")
        if fc.space != "lie":
            observed = observed.reshape(len(observed), -1)
        fc.predict(observed, seconds=setup.seconds, project=project, root=setup.trajectory).save(
            path
        )
    return paths


def short_term_mae(setup: Setup, entries: dict[str, Entry]) -> dict[str, list[float]]:
    """Average MAE at :data:`SHORT_TERM_MS` (the protocol's columns) on the same test windows,
    what a long-term technique may cost in the short term."""
    ws = setup.windows()
    frames, ms = evaluate.horizons(ws)
    cols = [frames[ms.index(m)] for m in SHORT_TERM_MS if m in ms]
    out = {}
    for name, entry in entries.items():
        fc = entry.forecaster
        if fc.space != "lie":
            continue  # MAE is on rotations; the xyz baseline has none
        errors = evaluate.evaluate_method(fc, ws, ("mae",), _NoBar(), project=entry.project)["mae"]
        out[name] = [float(np.mean([v[i] for v in errors.values()])) for i in cols]
    return out


class _NoBar:
    def update(self, n: int) -> None:
        pass


def _first_below(scores: list[float], level: float) -> float:
    for i, s in enumerate(scores):
        if s < level:
            return float(i)
    return float(len(scores))


def _metric(term: str, key: str):
    return lambda rep: rep["metrics"].get(term, {}).get(key)


def summarise(records: list[dict], names: Sequence[str]) -> dict[str, dict]:
    """Per model: medians over its rollouts of the table's columns."""
    by_model: dict[str, list[dict]] = {n: [] for n in names}
    for r in records:
        model = Path(r["rollout"]).parent.name
        if model in by_model:
            by_model[model].append(r["report"])
    table = {}
    for name, reports in by_model.items():
        if not reports:
            continue

        def med(get, reports=reports) -> float | None:
            vals = [v for v in (get(rep) for rep in reports) if v is not None]
            return float(np.median(vals)) if vals else None

        timelines = [rep["timeline"]["score"] for rep in reports]
        table[name] = {
            "rollouts": len(reports),
            "score": med(lambda rep: rep["score"]),
            "first_below_50_s": med(lambda rep: _first_below(rep["timeline"]["score"], NATURAL)),
            "seconds_at_least_50": med(
                lambda rep: float(sum(s >= NATURAL for s in rep["timeline"]["score"]))),
            "frozen_fraction": med(_metric("freezing", "frozen_fraction")),
            "freeze_time_s": med(_metric("freezing", "freeze_time_s")),
            # A forecast can keep a sliver of motion for 50 s and never count as frozen; this
            # says how much it moves: mean squared joint speed over real motion's.
            "energy_ratio": med(_metric("freezing", "energy_ratio")),
            "frozen_rollouts": sum(
                rep["metrics"].get("freezing", {}).get("freeze_time_s") is not None
                for rep in reports),
            "jerk_ratio": med(_metric("smoothness", "jerk_ratio")),
            "jerk_ok": med(lambda rep: rep["terms"].get("smoothness", {}).get("ok")),
            "bone_drift": med(_metric("bone_length", "mean_drift")),
            "joint_excess_deg": med(_metric("joint_limits", "frame_excess_deg")),
            "self_penetration_rate": med(_metric("self_penetration", "rate")),
            "timeline": [float(np.median([t[i] for t in timelines if i < len(t)]))
                         for i in range(max(map(len, timelines)))],
        }  # fmt: skip
    return table


def claims(table: dict[str, dict]) -> list[dict]:
    """The paper's five sentences on the 50-s rollouts, each with the metric that tests it and
    whether the simulator confirms it (``None`` where the model is not in the table)."""

    def row(model: str, sentence: str, metric: str, test) -> dict:
        t = table.get(model)
        if t is None:
            return {"model": model, "sentence": sentence, "metric": metric,
                    "measured": "not run", "confirmed": None}  # fmt: skip
        measured, ok = test(t)
        return {"model": model, "sentence": sentence, "metric": metric, "measured": measured,
                "confirmed": bool(ok)}  # fmt: skip

    def freezes_by(limit_s: float):
        def test(t):
            ft = t["freeze_time_s"]
            said = (f"frozen in {t['frozen_rollouts']}/{t['rollouts']} rollouts, median freeze "
                    f"time {_fmt(ft)} s, frozen fraction {_fmt(t['frozen_fraction'])}")  # fmt: skip
            return said, ft is not None and t["frozen_rollouts"] * 2 > t["rollouts"] and (
                ft <= limit_s
            )

        return test

    def jittery(t):
        ratio, ok = t["jerk_ratio"], t["jerk_ok"]
        return (
            f"jerk ratio {_fmt(ratio)} (real motion's ok: {_fmt(ok)})",
            ratio is not None and ok is not None and ratio > ok,
        )

    def deforms(t):
        d = t["bone_drift"]
        return f"mean bone-length drift {_fmt(d)}", d is not None and d > 0.01

    def natural(t):
        return (f"median score {_fmt(t['score'])}, {_fmt(t['seconds_at_least_50'])} of the "
                f"seconds at >= {NATURAL:g}, frozen fraction {_fmt(t['frozen_fraction'])}",
                t["score"] >= 80 and t["frozen_fraction"] <= 0.05
                and t["seconds_at_least_50"] >= 0.9 * len(t["timeline"]))  # fmt: skip

    return [
        row("lstm3lr", "LSTM-3LR converges to a motionless state within 1 sec", "freezing",
            freezes_by(1.0)),
        row("erd", "ERD exhibits jittery (nonsmooth) and unrealistic motion", "smoothness",
            jittery),
        row("res_gru", "Res-GRU converges to a motionless pose after 5 sec", "freezing",
            freezes_by(10.0)),
        row("xyz", "XYZ suffers from bone length deformation", "bone_length", deforms),
    ] + [
        row(label, "HMR is capable of producing natural pose predictions throughout the entire "
            f"forecast window ({label})", "score and timeline", natural)
        for label in [m for m in table if m.split("+")[0].startswith("hmr")] or ["hmr"]
    ]  # fmt: skip


def _fmt(x) -> str:
    if x is None:
        return "-"
    if isinstance(x, float) and not math.isfinite(x):
        return "-"
    return f"{x:.3g}" if isinstance(x, float) else str(x)


def format_table(result: dict) -> str:
    """The result as Markdown: the per-model table, the short-term MAE, the five sentences."""
    table, mae = result["table"], result["short_term_mae"]
    cols = ["model", "median score", "s before first < 50", "s at >= 50", "frozen fraction",
            "freeze time s", "motion energy / real", "jerk ratio", "bone drift",
            "joint-range excess deg", "self-penetration rate"]  # fmt: skip
    keys = ["score", "first_below_50_s", "seconds_at_least_50", "frozen_fraction",
            "freeze_time_s", "energy_ratio", "jerk_ratio", "bone_drift", "joint_excess_deg",
            "self_penetration_rate"]  # fmt: skip
    lines = [f"| {' | '.join(cols)} |", "|" + "---|" * len(cols)]
    for name, t in table.items():
        lines.append(f"| {name} | " + " | ".join(_fmt(t.get(k)) for k in keys) + " |")
    if mae:
        ms = [m for m in SHORT_TERM_MS]
        lines += ["", "| model | " + " | ".join(f"MAE {m}" for m in ms) + " |",
                  "|" + "---|" * (len(ms) + 1)]  # fmt: skip
        lines += [f"| {n} | " + " | ".join(f"{v:.3f}" for v in vals) + " |"
                  for n, vals in mae.items()]  # fmt: skip
    lines += ["", "| the paper says | metric | measured | confirmed |", "|---|---|---|---|"]
    verdict = {True: "yes", False: "**no**", None: "not run"}
    for c in result["claims"]:
        lines.append(f"| {c['sentence']} | {c['metric']} | {c['measured']} | "
                     f"{verdict[c['confirmed']]} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def plot_timelines(table: dict[str, dict], title: str, path: Path) -> Path:
    """Median per-second score over the rollouts, one line per model."""
    from matplotlib.figure import Figure

    from forecast.plots import save_png

    fig = Figure(figsize=(9.0, 3.8))
    ax = fig.subplots()
    colours = [f"C{i}" for i in range(10)] + ["black", "tab:olive"]
    for i, (name, t) in enumerate(table.items()):
        style = "--" if "+" in name else "-"  # projected rows dashed, over their model's colour
        ax.plot(np.arange(len(t["timeline"])) + 0.5, t["timeline"], style, label=name,
                color=colours[i % len(colours)], linewidth=1.6)  # fmt: skip
    ax.axhline(NATURAL, color="black", linestyle=":", linewidth=1)
    ax.set_ylim(0, 102)
    ax.set_xlabel("second of the forecast")
    ax.set_ylabel("naturalness (median over rollouts)")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="center left", bbox_to_anchor=(1.01, 0.5))
    fig.subplots_adjust(right=0.78)
    return save_png(fig, path)


def run(
    setup: Setup,
    out: str | Path,
    models: Sequence[str] = MODELS,
    runs: dict[str, str] | None = None,
    *,
    project: Sequence[str] = (),
    workers: int | None = None,
    video: bool = True,
    progress: bool = True,
) -> dict:
    """The whole protocol into ``out``: trains each of ``models`` that ``runs`` (label -> run
    folder or shipped checkpoint; labels may name variants, e.g. ``hmr_noise``) does not give;
    adds a ``LABEL+project`` row for each label in ``project``, that model with the projection
    in the loop (:func:`sim.projection.calibrated`: contacts, then joint ranges); rolls out,
    scores, and writes ``table.md``, ``result.json``, ``timeline.png`` and ``video.mp4``."""
    out = Path(out)
    given = dict(runs or {})
    to_train = [m for m in models if m not in given]
    trained = train_runs(setup, to_train, out, progress)
    sources = {**{m: trained[m] for m in to_train}, **given}
    ws = setup.windows()
    skeleton = ws.windows[0].motion.skeleton
    entries = {"zero_velocity": Entry(Forecaster.zero_velocity(skeleton, ws.fps))}
    entries.update({label: Entry(Forecaster.load(src)) for label, src in sources.items()})
    unknown = [label for label in project if label not in entries]
    if unknown:
        raise UserError(
            f"--project {', '.join(unknown)}: not among the rows ({', '.join(entries)})"
        )
    if project:
        projection = calibrated(skeleton, ws.fps)
        for label in project:
            entries[f"{label}+project"] = Entry(entries[label].forecaster, projection)
    paths = make_rollouts(setup, entries, out, progress)
    scores = batch.score_many(paths, out / "scores.jsonl", workers=workers, resume=True,
                              progress=progress)  # fmt: skip
    wanted = {str(p) for p in paths}
    records = [r for r in batch.read_lines(scores) if r["rollout"] in wanted]
    table = summarise(records, list(entries))
    result = {
        "dataset": setup.dataset,
        "actions": list(setup.actions),
        "seconds": setup.seconds,
        "trajectory": setup.trajectory,
        "windows": len(ws.windows),
        "train_window": TRAIN_WINDOW,
        "runs": {m: str(s) for m, s in sources.items()},
        "projected": list(project),
        "table": table,
        "short_term_mae": short_term_mae(setup, entries),
        "claims": [],
    }
    result["claims"] = claims(table)
    what = f"{setup.dataset} {'/'.join(setup.actions) or 'all'}"
    write_atomic(out / "result.json", (json.dumps(result, indent=1) + "\n").encode())
    write_atomic(out / "table.md", format_table(result).encode())
    plot_timelines(table, f"{what}: {setup.seconds:g} s rollouts from {len(ws.windows)} test "
                   f"windows (T = {TRAIN_WINDOW} training)", out / "timeline.png")  # fmt: skip
    if video:
        from sim import video as videos

        first = [rollouts.load(p) for p in paths if p.stem == "window_0"]
        videos.render(first, out / "video.mp4", progress=progress)
    return result
