"""Data-parallel training: two processes take the steps one process takes, resume included."""

from __future__ import annotations

import json

import pytest
import torch

from forecast import distributed
from forecast.errors import UserError
from forecast.train import train
from sim.cli import main

# Batch 5 on 2 processes: shares of 2 and 3 windows, so the share weighting is exercised too.
TINY = {
    "dataset": "synthetic-mouse",
    "model": "hmr",
    "hidden": 8,
    "steps": 2,
    "batch_size": 5,
    "observed": 10,
    "horizon": 4,
    "val_every": 2,
    "val_windows": 8,
    "checkpoint_every": 2,
    "seed": 5,
}


def _weights(run_dir) -> dict[str, torch.Tensor]:
    return torch.load(run_dir / "last.pt", weights_only=True)["model"]


def _log(run_dir) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "log.jsonl").read_text().splitlines()]


def test_shares_cover_the_batch_and_weigh_it_evenly() -> None:
    for world in (1, 2, 3):
        shards = [distributed.Shard(r, world) for r in range(world)]
        covered = [i for s in shards for i in range(16)[s.share(7)]]
        assert covered == list(range(7))
        # DDP averages: the weights of the shares average to one.
        assert sum(s.loss_weight(7) for s in shards) == pytest.approx(world)


def test_two_processes_with_a_resume_match_one_process(tmp_path) -> None:
    one, two = tmp_path / "one", tmp_path / "two"
    train({**TINY, "iterations": 6}, one, progress=False)
    train({**TINY, "iterations": 4}, two, progress=False, nproc=2)
    result = train({"iterations": 6}, two, resume=True, progress=False, nproc=2)
    assert result["iterations"] == 6 and result["trained_iterations"] == 2
    a, b = _weights(one), _weights(two)
    assert a.keys() == b.keys()
    for key in a:
        torch.testing.assert_close(
            b[key], a[key], rtol=distributed.EQUIVALENCE_RTOL, atol=distributed.EQUIVALENCE_ATOL
        )
    # Rank 0 alone logs: the same records, the global batch's loss in each.
    log_one, log_two = _log(one), _log(two)
    assert [r["iteration"] for r in log_two] == [r["iteration"] for r in log_one]
    for r1, r2 in zip(log_one[1:], log_two[1:], strict=True):
        assert r2["loss"] == pytest.approx(r1["loss"], rel=distributed.EQUIVALENCE_RTOL)
        assert r2["val_loss"] == pytest.approx(r1["val_loss"], rel=distributed.EQUIVALENCE_RTOL)
    assert json.loads((two / "config.json").read_text())["train"]["threads"] == 1
    assert not list(two.glob(".*tmp"))


def test_nproc_errors_are_one_line(tmp_path, capsys) -> None:
    with pytest.raises(UserError, match="batch_size must be at least the number of processes"):
        train({**TINY, "iterations": 2}, tmp_path / "run", progress=False, nproc=6)
    argv = ["train", "--dataset", "synthetic-mouse", "--model", "hmr", "--out", str(tmp_path)]
    with pytest.raises(SystemExit) as exit_info:
        main([*argv, "--nproc", "0"])
    assert exit_info.value.code == 2
    assert "--nproc: must be at least 1" in capsys.readouterr().err


def test_a_diverged_run_stops_every_rank_with_one_message(tmp_path) -> None:
    # The loss is reduced over the ranks, so all of them stop at the same step, none waits.
    with pytest.raises(UserError, match="training diverged at iteration 2"):
        train({**TINY, "iterations": 4, "lr": 1e30}, tmp_path / "run", progress=False, nproc=2)
