"""A training run killed at any file write resumes to exactly the weights of a run that was never
interrupted; a second writer into a running folder is refused; a damaged resume state is one
clear error."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from forecast import checkpoint, fileio
from forecast.checkpoint import CheckpointError, load_tensors, save_tensors
from forecast.train import train

SETTINGS = {
    "dataset": "synthetic-mouse", "model": "res_gru", "hidden": 16, "iterations": 6,
    "batch_size": 4, "observed": 10, "horizon": 5, "val_every": 2, "checkpoint_every": 2,
    "val_windows": 4, "seed": 3, "threads": 1,
}  # fmt: skip


class Killed(BaseException):
    """The process dies here (not an Exception: nothing may catch it)."""


def _weights(run: Path) -> dict:
    return {name: load_tensors(run / name)["model"] for name in ("last.pt", "best.pt")}


def _same(a: dict, b: dict) -> bool:
    return all(torch.equal(a[f][k], b[f][k]) for f in a for k in a[f])


def test_a_kill_at_any_write_resumes_exactly(tmp_path: Path, monkeypatch) -> None:
    real = fileio.write_atomic
    writes: list[str] = []

    def counting(path, data):
        writes.append(Path(path).name)
        return real(path, data)

    monkeypatch.setattr(fileio, "write_atomic", counting)
    train(SETTINGS, tmp_path / "straight", progress=False)
    expected = _weights(tmp_path / "straight")
    assert len(writes) >= 8 and {"config.json", "best.pt", "best.json", "last.pt"} <= set(writes)

    for k in range(len(writes)):
        run = tmp_path / f"killed_at_{k}"
        count = [0]

        def dying(path, data, k=k, count=count):
            if count[0] == k:
                raise Killed
            count[0] += 1
            return real(path, data)

        monkeypatch.setattr(fileio, "write_atomic", dying)
        with pytest.raises(Killed):
            train(SETTINGS, run, progress=False)
        monkeypatch.setattr(fileio, "write_atomic", real)
        # As a user would: resume what there is, or start again when no checkpoint was made.
        train(SETTINGS, run, resume=(run / "last.pt").exists(), progress=False)
        assert _same(_weights(run), expected), f"killed before write {k} ({writes[k]})"
        log = [
            json.loads(line)["iteration"] for line in (run / "log.jsonl").read_text().splitlines()
        ]
        assert log == sorted(set(log)) and log[-1] == SETTINGS["iterations"]


@pytest.mark.parametrize("missing", ["optimizer", "scheduler", "torch_rng", "state", "model"])
def test_an_incomplete_resume_state_is_one_error(tmp_path: Path, missing: str) -> None:
    run = tmp_path / "run"
    train({**SETTINGS, "iterations": 2}, run, progress=False)
    data = torch.load(run / "last.pt", weights_only=True)
    data.pop("sha256")
    data.pop(missing)
    if missing == "model":
        torch.save(data, run / "last.pt")
    else:
        save_tensors(run / "last.pt", data)
    with pytest.raises(CheckpointError) as info:
        train({"iterations": 4}, run, resume=True, progress=False)
    # Without its state, last.pt is taken for a run of an earlier version, whose state is in
    # last.json: either way one line naming the file.
    assert "\n" not in str(info.value) and ("last.pt" in str(info.value) or missing == "state")


def test_a_second_writer_is_refused(tmp_path: Path) -> None:
    run = tmp_path / "run"
    train({**SETTINGS, "iterations": 2}, run, progress=False)
    with checkpoint.RunLock(run):  # as if a first run were still training into the folder
        with pytest.raises(CheckpointError, match="in use by another training run"):
            train({"iterations": 4}, run, resume=True, progress=False)


def test_a_run_resumes_again_and_again_with_its_recorded_settings(tmp_path: Path) -> None:
    whole, parts = tmp_path / "whole", tmp_path / "parts"
    train(SETTINGS, whole, progress=False)
    train({**SETTINGS, "iterations": 2}, parts, progress=False)
    for iterations in (4, 6):  # each resume reads the config.json the previous one wrote
        train({"iterations": iterations}, parts, resume=True, progress=False)
    recorded = json.loads((parts / "config.json").read_text())["train"]
    assert recorded["actions"] == "" and recorded["val_by"] == "" and recorded["sample_by"] == ""
    for a, b in zip(_weights(whole).values(), _weights(parts).values(), strict=True):
        for key in a:
            assert torch.equal(a[key], b[key]), key
