"""Run-folder files record a digest of their content and are checked when read; a run folder
is locked for one training run at a time."""

from __future__ import annotations

import json
import multiprocessing
from pathlib import Path

import pytest
import torch

from forecast.checkpoint import RunLock, load_tensors, save_tensors
from forecast.errors import CheckpointError
from forecast.fileio import read_json, write_json


def _weights() -> dict:
    torch.manual_seed(0)
    return {"model": {"a": torch.randn(64, 32), "b": torch.randn(32), "step": torch.tensor(3.0)},
            "note": [1, 2.5, "x"]}  # fmt: skip


def test_tensors_round_trip_with_their_digest(tmp_path: Path) -> None:
    save_tensors(tmp_path / "w.pt", _weights())
    back = load_tensors(tmp_path / "w.pt")
    assert "sha256" not in back and back["note"] == [1, 2.5, "x"]
    assert torch.equal(back["model"]["a"], _weights()["model"]["a"])
    assert "sha256" in torch.load(tmp_path / "w.pt", weights_only=True)  # plain torch.save


def test_damaged_weights_are_an_error_never_other_values(tmp_path: Path) -> None:
    path = tmp_path / "w.pt"
    save_tensors(path, _weights())
    good = path.read_bytes()
    zeroed = bytearray(good)
    zeroed[len(good) // 2 : len(good) // 2 + 200] = bytes(200)
    path.write_bytes(bytes(zeroed))
    with pytest.raises(CheckpointError):
        load_tensors(path)
    errors = 0
    for i in range(0, len(good), max(1, len(good) // 200)):
        flipped = bytearray(good)
        flipped[i] ^= 0x10
        path.write_bytes(bytes(flipped))
        try:
            back = load_tensors(path)
        except CheckpointError as exc:
            assert "\n" not in str(exc)
            errors += 1
            continue
        # A byte the reader never looks at (zip padding): what loads is exactly what was saved.
        for key, value in _weights()["model"].items():
            assert torch.equal(back["model"][key], value), i
    assert errors > 100


def test_json_digest(tmp_path: Path) -> None:
    path = tmp_path / "c.json"
    write_json(path, {"hidden": 128, "lr": 0.001, "names": ["a", "b"]}, with_digest=True)
    assert read_json(path) == {"hidden": 128, "lr": 0.001, "names": ["a", "b"]}
    path.write_text(path.read_text().replace("128", "129"))
    with pytest.raises(CheckpointError, match="does not match the digest"):
        read_json(path)
    path.write_text(json.dumps({"hidden": 129}))  # no digest: an older file, read unchecked
    assert read_json(path) == {"hidden": 129}


def _hold(run: str, ready, release) -> None:
    with RunLock(Path(run)):
        ready.set()
        release.wait(30)


def test_a_second_writer_is_refused_until_the_first_ends(tmp_path: Path) -> None:
    ctx = multiprocessing.get_context("spawn")
    ready, release = ctx.Event(), ctx.Event()
    other = ctx.Process(target=_hold, args=(str(tmp_path), ready, release))
    other.start()
    try:
        assert ready.wait(60)
        with pytest.raises(
            CheckpointError, match=rf"in use by another training run \(pid {other.pid}\)"
        ):
            RunLock(tmp_path).__enter__()
    finally:
        release.set()
        other.join(30)
    with RunLock(tmp_path):  # free again once the holder has ended
        pass
