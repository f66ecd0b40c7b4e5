"""Malformed input, generated: every case must end in exit status 2 with one line on stderr that
names the problem, no traceback, no hang, and no output file (nor a temporary one) left behind.

The cases are built from valid files by seeded mutations: each field of a Rollout file and of a
motion ``.npz`` replaced by values of the wrong kind, shape or range; archives truncated or with a
byte flipped inside a compressed member; inline skeleton definitions broken; out-of-range
arguments to every subcommand; bad training settings; damaged run folders. They run in-process
(``sim.cli.main``), so the whole set takes seconds.
"""

from __future__ import annotations

import json
import shutil
import signal
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import torch

from forecast import shipped
from forecast.datasets import load_path
from forecast.datasets.npz import save_npz
from sim.cli import main

CASE_TIMEOUT_S = 60


@dataclass(frozen=True)
class Case:
    name: str
    make: Callable[[Path], list[str]]  # builds the inputs in a folder, returns the argv


def _mouse():
    return load_path(shipped.data_path("mouse_s2.npz"))[0].slice(0, 120)


def _rollout_arrays() -> dict[str, np.ndarray]:
    """The fields of a valid Rollout file (every field present, a root included)."""
    m = _mouse()
    return {"format_version": np.array(1), "skeleton": np.array(m.skeleton.name),
            "fps": np.array(25.0), "space": np.array("lie"), "observed": m.free[:50],
            "predicted": m.free[50:80], "method": np.array("zv"),
            "ground_truth": m.free[50:80], "root": np.zeros((80, 3))}  # fmt: skip


def _data_arrays() -> dict[str, np.ndarray]:
    m = _mouse()
    return {
        "fps": np.array(25.0),
        "positions": m.positions,
        "parents": np.array(m.skeleton.parents),
    }


BAD_VALUES: dict[str, object] = {
    "text": np.array("abc"), "vector": np.array([1.0, 2.0]), "nan": np.array(np.nan),
    "inf": np.array(np.inf), "empty": np.zeros((0,)), "bool": np.array(True),
    "complex": np.array(1 + 2j), "object": np.array([{"a": 1}], dtype=object),
    "cube": np.zeros((2, 2, 2, 2)),
}  # fmt: skip
BAD_SCALARS = {**BAD_VALUES, "zero": np.array(0.0), "negative": np.array(-5.0)}


def _frames_variants(base: np.ndarray) -> dict[str, np.ndarray]:
    out = {}
    for label, value in (("nan", np.nan), ("inf", -np.inf), ("huge", 1e300)):
        a = base.astype(float).copy()
        a[len(a) // 2, 0] = value
        out[f"element_{label}"] = a
    out["wider"] = np.concatenate([base, base[:, :1]], axis=1)
    return {**BAD_VALUES, **out}


def _save(folder: Path, name: str, arrays: dict) -> Path:
    path = folder / name
    np.savez(path, **{k: v for k, v in arrays.items() if v is not None})
    return path


def _with(base: dict, key: str, value) -> dict:
    out = dict(base)
    if value is None:
        out.pop(key, None)
    else:
        out[key] = value
    return out


def _rollout_cases() -> list[Case]:
    base = _rollout_arrays()
    mutations: list[tuple[str, dict]] = []
    for key in ("observed", "predicted", "ground_truth", "root"):
        for label, value in _frames_variants(base[key]).items():
            mutations.append((f"{key}={label}", _with(base, key, value)))
    for key in ("fps",):
        mutations += [(f"fps={label}", _with(base, key, v)) for label, v in BAD_SCALARS.items()]
    for key in ("skeleton", "fps", "observed", "predicted"):
        mutations.append((f"no {key}", _with(base, key, None)))
    for label, value in {"number": np.array(3.0), "unknown": np.array("nope"),
                         "vector": np.array(["mouse", "fish"])}.items():  # fmt: skip
        mutations.append((f"skeleton={label}", _with(base, "skeleton", value)))
    for label, text in _inline_skeletons().items():
        mutations.append((f"inline {label}", _with(base, "skeleton", np.array(text))))
    for label, value in {"text": np.array("one"), "newer": np.array(2), "zero": np.array(0),
                         "fraction": np.array(1.5)}.items():  # fmt: skip
        mutations.append((f"format_version={label}", _with(base, "format_version", value)))
    mutations += [("space=xyz", _with(base, "space", np.array("xyz"))),
                  ("space=number", _with(base, "space", np.array(1.0))),
                  ("method=vector", _with(base, "method", np.array([1, 2])))]  # fmt: skip
    cases = []
    for label, arrays in mutations:

        def score(folder: Path, arrays=arrays) -> list[str]:
            path = _save(folder, "r.npz", arrays)
            return ["score", str(path), "--json", str(folder / "out" / "s.json")]

        def render(folder: Path, arrays=arrays) -> list[str]:
            path = _save(folder, "r.npz", arrays)
            return ["render", str(path), "-o", str(folder / "out" / "v.mp4"), "--size", "64x48"]

        cases += [Case(f"score rollout {label}", score), Case(f"render rollout {label}", render)]
    return cases


def _inline_skeletons() -> dict[str, str]:
    sk = _mouse().skeleton.to_dict()
    offsets = sk["offsets"]
    return {
        "ragged offsets": json.dumps({**sk, "offsets": [offsets[0][:2], *offsets[1:]]}),
        "text offsets": json.dumps({**sk, "offsets": "abc"}),
        "text fps": json.dumps({**sk, "fps": "fast"}),
        "negative fps": json.dumps({**sk, "fps": -25}),
        "fractional parents": json.dumps({**sk, "parents": [-1, 0.5, 1, 2, 3]}),
        "bad dof": json.dumps({**sk, "dof": [6, 7, 2, 2, 0]}),
        "numeric names": json.dumps({**sk, "joint_names": [1, 2, 3, 4, 5]}),
        "no parents": json.dumps({k: v for k, v in sk.items() if k != "parents"}),
        "deeply nested": "{" + '"a": ' + "[" * 100_000 + "]" * 100_000 + "}",
        "not json": "{name: mouse",
    }


def _data_cases() -> list[Case]:
    base = _data_arrays()
    mutations: list[tuple[str, dict]] = []
    for label, value in BAD_SCALARS.items():
        mutations.append((f"fps={label}", _with(base, "fps", value)))
    pos = base["positions"]
    for label, value in {**BAD_VALUES, "flat": pos.reshape(len(pos), -1)}.items():
        mutations.append((f"positions={label}", _with(base, "positions", value)))
    for label, fill in (("nan", np.nan), ("huge", 1e300)):
        a = pos.copy()
        a[3, 1, 2] = fill
        mutations.append((f"positions element {label}", _with(base, "positions", a)))
    for label, value in {"float": base["parents"] + 0.5, "matrix": np.zeros((2, 5), dtype=int),
                         "short": base["parents"][:3], "forward": np.array([-1, 2, 0, 1, 3]),
                         "text": np.array("0 1 2")}.items():  # fmt: skip
        mutations.append((f"parents={label}", _with(base, "parents", value)))
    for label, value in {"text": np.array("many"), "billion": np.array(10**9), "zero": np.array(0),
                         "fraction": np.array(2.5)}.items():  # fmt: skip
        mutations.append((f"num_sequences={label}", _with(base, "num_sequences", value)))
    mutations += [
        ("names wrong length", _with(base, "names", np.array(["a", "b"]))),
        ("names numeric", _with(base, "names", np.array([1.0]))),
        ("skeleton unknown", _with(base, "skeleton", np.array("nope"))),
        ("no fps", _with(base, "fps", None)),
        ("no frames", _with(base, "positions", None)),
        ("both kinds", _with(base, "expmap", np.zeros((5, 21)))),
        ("format_version newer", _with(base, "format_version", np.array(9))),
    ]
    cases = []
    for label, arrays in mutations:

        def info(folder: Path, arrays=arrays) -> list[str]:
            return ["data", "info", str(_save(folder, "d.npz", arrays))]

        def predict(folder: Path, arrays=arrays) -> list[str]:
            path = _save(folder, "d.npz", arrays)
            return ["predict", "--model", "zero_velocity", "--input", str(path), "-o",
                    str(folder / "out" / "p.npz")]  # fmt: skip

        cases += [Case(f"data info {label}", info), Case(f"predict input {label}", predict)]
    return cases


def _damaged_archives() -> list[Case]:
    cases = []
    rng = np.random.default_rng(0)
    for kind in ("rollout", "data"):
        arrays = _rollout_arrays() if kind == "rollout" else _data_arrays()

        def command(path: Path, folder: Path, kind=kind) -> list[str]:
            if kind == "rollout":
                return ["score", str(path), "--json", str(folder / "out" / "s.json")]
            return ["data", "convert", str(path), "-o", str(folder / "out" / "c.npz")]

        for frac in np.linspace(0.05, 0.95, 10):

            def truncate(folder: Path, frac=frac, arrays=arrays, command=command) -> list[str]:
                path = folder / "a.npz"
                np.savez_compressed(path, **arrays)
                data = path.read_bytes()
                path.write_bytes(data[: int(len(data) * frac)])
                return command(path, folder)

            cases.append(Case(f"{kind} archive truncated at {frac:.0%}", truncate))
        for k in range(10):
            where = float(rng.uniform(0.1, 0.9))

            def flip(folder: Path, where=where, arrays=arrays, command=command) -> list[str]:
                path = folder / "a.npz"
                np.savez_compressed(path, **arrays)
                with zipfile.ZipFile(path) as archive:
                    info = max(archive.infolist(), key=lambda i: i.compress_size)
                start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)
                data = bytearray(path.read_bytes())
                data[start + int(where * info.compress_size)] ^= 0x5A
                path.write_bytes(bytes(data))
                return command(path, folder)

            cases.append(Case(f"{kind} archive with a flipped byte ({k})", flip))
        cases.append(Case(f"{kind} archive: text file", lambda folder, command=command: command(
            _write(folder / "a.npz", b"not an archive"), folder)))  # fmt: skip
    return cases


def _zero(path: Path, count: int) -> Path:
    data = bytearray(path.read_bytes())
    middle = len(data) // 2
    data[middle : middle + count] = bytes(count)
    return _write(path, bytes(data))


def _write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


def _argument_cases() -> list[Case]:
    def with_rollout(extra: list[str], command: str = "render") -> Callable[[Path], list[str]]:
        def make(folder: Path) -> list[str]:
            path = _save(folder, "r.npz", _rollout_arrays())
            out = folder / "out" / ("v.mp4" if command == "render" else "s.json")
            flag = "-o" if command == "render" else "--json"
            return [command, str(path), flag, str(out), *extra]

        return make

    def with_recording(extra: list[str], model: str = "zero_velocity") -> Callable:
        def make(folder: Path) -> list[str]:
            path = save_npz(folder / "d.npz", [_mouse()])
            return ["predict", "--model", model, "--input", str(path), "-o",
                    str(folder / "out" / "p.npz"), *extra]  # fmt: skip

        return make

    def train(extra: list[str]) -> Callable[[Path], list[str]]:
        return lambda folder: ["train", "--dataset", "synthetic-mouse", "--model", "hmr",
                               "--out", str(folder / "out" / "run"), *extra]  # fmt: skip

    def toml(text: bytes) -> Callable[[Path], list[str]]:
        def make(folder: Path) -> list[str]:
            path = _write(folder / "c.toml", text)
            return train(["--config", str(path)])(folder)

        return make

    cases = []
    for value in ("inf", "nan", "-1", "0", "1e300", "abc"):
        cases.append(Case(f"render --seconds {value}", with_rollout([f"--seconds={value}"])))
        cases.append(Case(f"render --fps {value}", with_rollout([f"--fps={value}"])))
        cases.append(Case(f"predict --seconds {value}", with_recording([f"--seconds={value}"])))
        cases.append(Case(f"predict --threads {value}", with_recording([f"--threads={value}"])))
        cases.append(
            Case(f"score --threads {value}", with_rollout([f"--threads={value}"], "score"))
        )
    for size in ("0x240", "big", "100000x100000", "-5x5"):
        cases.append(Case(f"render --size {size}", with_rollout(["--size", size])))
    for start in ("0", "-3", "x", "100000"):
        cases.append(Case(f"predict --start {start}", with_recording([f"--start={start}"])))
    cases.append(Case("predict --start 1 with hmr", with_recording(["--start", "1"], "mouse_hmr")))
    cases.append(Case("predict unknown model", with_recording([], "nope")))
    for setting in ("seed=-1", "lr=inf", "lr=nan", "iterations=2.5", "iterations=0", "clip=0",
                    "hidden=-3", "batch_size=x", "observed=0", "lr_decay=2", "nokey"):  # fmt: skip
        cases.append(Case(f"train --set {setting}", train(["--set", setting])))
    for label, text in {"list": b"iterations = [1, 2]\n", "fraction": b"iterations = 2.5\n",
                        "text": b'lr = "fast"\n', "not utf-8": b"\xff\xfe = 1\n",
                        "not toml": b"iterations = = 3\n"}.items():  # fmt: skip
        cases.append(Case(f"train --config {label}", toml(text)))
    for value in ("0", "-1", "inf", "1e308"):
        cases.append(Case(f"demo --seconds {value}", lambda f, v=value: [
            "demo", "--out", str(f / "out" / "demo"), f"--seconds={v}"]))  # fmt: skip
    for value in ("-1", "inf", "1e308", "x"):
        cases.append(Case(f"demo --video-seconds {value}", lambda f, v=value: [
            "demo", "--out", str(f / "out" / "demo"), f"--video-seconds={v}"]))  # fmt: skip
    return cases


def _run_folder_cases() -> list[Case]:
    def damaged(edit: Callable[[Path], None]) -> Callable[[Path], list[str]]:
        def make(folder: Path) -> list[str]:
            run = folder / "run"
            shutil.copytree(shipped.checkpoint_path("mouse_res_gru"), run)
            edit(run)
            recording = save_npz(folder / "d.npz", [_mouse()])
            return ["predict", "--model", str(run), "--input", str(recording), "--seconds", "1",
                    "-o", str(folder / "out" / "p.npz")]  # fmt: skip

        return make

    def config(change: Callable[[dict], None]) -> Callable[[Path], None]:
        def edit(run: Path) -> None:
            data = json.loads((run / "config.json").read_text())
            change(data)
            (run / "config.json").write_text(json.dumps(data))

        return edit

    def weights(change: Callable[[dict], None]) -> Callable[[Path], None]:
        def edit(run: Path) -> None:
            data = torch.load(run / "best.pt", weights_only=True)
            change(data)
            torch.save(data, run / "best.pt")

        return edit

    def first(d: dict) -> str:
        return next(iter(d["model"]))

    edits = {
        "observed as text": config(lambda c: c["train"].update(observed="fifty")),
        "no model entry": config(lambda c: c.pop("model")),
        "dim as text": config(lambda c: c.update(dim="x")),
        "broken normaliser": config(lambda c: c.update(normalizer={"mean": [1]})),
        "negative hidden": config(lambda c: c["model"]["config"].update(hidden=-1)),
        "unknown architecture": config(lambda c: c["model"].update(name="nope")),
        "skeleton as number": config(lambda c: c.update(skeleton=3)),
        "config not json": lambda run: _write(run / "config.json", b"{not json"),
        "no config": lambda run: (run / "config.json").unlink(),
        "NaN weights": weights(lambda d: d["model"][first(d)].fill_(float("nan"))),
        "wrong-shape weights": weights(lambda d: d["model"].update({first(d): torch.zeros(3)})),
        "missing weights": weights(lambda d: d["model"].pop(first(d))),
        "no model weights": weights(lambda d: d.pop("model")),
        "truncated weights": lambda run: _write(run / "best.pt", b"PK\x03\x04" + bytes(995)),
        "garbage weights": lambda run: _write(run / "best.pt", b"garbage" * 10),
        "200 bytes of the weights zeroed": lambda run: _zero(run / "best.pt", 200),
        "a digit of the config changed": lambda run: _write(run / "config.json", (
            run / "config.json").read_bytes().replace(b'"observed": 50', b'"observed": 51')),
    }  # fmt: skip
    return [Case(f"run folder: {label}", damaged(edit)) for label, edit in edits.items()]


CASES = [*_rollout_cases(), *_data_cases(), *_damaged_archives(), *_argument_cases(),
         *_run_folder_cases()]  # fmt: skip


def test_there_are_enough_cases() -> None:
    assert len(CASES) >= 300
    assert len({c.name for c in CASES}) == len(CASES)


def _timeout(signum, frame):
    raise TimeoutError(f"no answer within {CASE_TIMEOUT_S} s")


@pytest.mark.parametrize("case", CASES, ids=lambda c: c.name)
def test_malformed_input_is_one_clear_error(case: Case, tmp_path: Path, capsys) -> None:
    argv = case.make(tmp_path)
    capsys.readouterr()
    previous = signal.signal(signal.SIGALRM, _timeout)
    signal.alarm(CASE_TIMEOUT_S)
    try:
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse's usage errors
            code = exc.code
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
        torch.set_num_threads(1)
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2, f"exit status {code}; stderr: {err!r}"
    assert len(lines) == 1 and lines[0].startswith("hmrsim"), err
    out = tmp_path / "out"
    left = sorted(p.name for p in out.rglob("*")) if out.exists() else []
    assert left == [], f"left behind: {left}"


def test_the_files_mutated_are_valid(tmp_path: Path, capsys) -> None:
    """Every case is one mutation away from a file that scores, converts and forecasts cleanly."""
    rollout = _save(tmp_path, "r.npz", _rollout_arrays())
    data = _save(tmp_path, "d.npz", _data_arrays())
    assert main(["score", str(rollout), "--no-spectra"]) == 0
    assert main(["data", "info", str(data)]) == 0
    assert main(["predict", "--model", "zero_velocity", "--input", str(data), "--seconds", "1",
                 "-o", str(tmp_path / "p.npz")]) == 0  # fmt: skip
    assert capsys.readouterr().err == ""
