"""Scoring many rollouts: files, folders and patterns; a process pool or Ray giving the same
JSON lines byte for byte as one process; resume after an interruption."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from forecast import shipped, threads
from forecast.datasets import load_path
from forecast.errors import UserError
from forecast.rollout import Rollout
from sim import batch
from sim.cli import main


@pytest.fixture(scope="module")
def rollouts(tmp_path_factory) -> list[Path]:
    """Four short real-motion rollouts of the mouse, with different forecasts."""
    folder = tmp_path_factory.mktemp("rollouts")
    m = load_path(shipped.data_path("mouse_s2.npz"))[0]
    out = []
    for k in range(4):
        start = 50 + 40 * k
        obs, pred = m.free[start - 50 : start], m.free[start : start + 60]
        if k % 2:
            pred = np.repeat(obs[-1:], len(pred), axis=0)  # frozen
        r = Rollout(m.skeleton, m.fps, obs, pred, f"method{k % 2}")
        out.append(r.save(folder / "sub" / f"r{k}.npz"))
    return out


def test_expand_files_folders_and_patterns(rollouts, tmp_path) -> None:
    folder = rollouts[0].parent
    assert batch.expand([folder]) == rollouts
    assert batch.expand([str(folder / "r[01].npz"), rollouts[0]]) == rollouts[:2]
    with pytest.raises(UserError, match="no .npz file matches"):
        batch.expand([str(tmp_path / "*.npz")])
    with pytest.raises(UserError, match="no .npz rollout files"):
        batch.expand([tmp_path])


def test_two_workers_write_the_same_lines_as_one(rollouts, tmp_path) -> None:
    one = batch.score_many(rollouts, tmp_path / "one.jsonl", workers=1)
    two = batch.score_many(rollouts, tmp_path / "two.jsonl", workers=2)
    assert one.read_bytes() == two.read_bytes()
    records = batch.read_lines(one)
    assert [r["rollout"] for r in records] == [str(p) for p in rollouts]
    assert records[1]["report"]["score"] < records[0]["report"]["score"]  # frozen scores lower


def test_resume_scores_only_what_is_missing_and_mends_a_torn_line(rollouts, tmp_path) -> None:
    full = batch.score_many(rollouts, tmp_path / "full.jsonl", workers=1).read_bytes()
    part = tmp_path / "part.jsonl"
    batch.score_many(rollouts[:2], part, workers=1)
    with part.open("ab") as f:
        f.write(full.splitlines(keepends=True)[2][:100])  # a crash in the middle of a line
    with pytest.raises(UserError, match="already exists"):
        batch.score_many(rollouts, part, workers=1)
    batch.score_many(rollouts, part, workers=1, resume=True)
    assert part.read_bytes() == full


def test_cli_scores_a_folder_in_parallel(rollouts, tmp_path, capsys) -> None:
    lines = tmp_path / "s.jsonl"
    out = tmp_path / "s.json"
    argv = ["score", str(rollouts[0].parent), "--workers", "2", "--jsonl", str(lines),
            "--json", str(out)]  # fmt: skip
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "mean naturalness, method1 on mouse" in printed
    assert list(json.loads(out.read_text())["reports"]) == [str(p) for p in rollouts]
    assert len(lines.read_text().splitlines()) == 4
    assert main([*argv, "--resume"]) == 0  # nothing left to score
    assert len(lines.read_text().splitlines()) == 4


def test_ray_gives_the_same_lines(rollouts, tmp_path) -> None:
    ray = pytest.importorskip("ray")  # the `ray` extra; part of the dev set-up, so CI runs this
    local = batch.score_many(rollouts, tmp_path / "local.jsonl", workers=1)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             runtime_env={"env_vars": threads.ONE_THREAD_ENV})  # fmt: skip
    try:
        remote = batch.score_many(rollouts, tmp_path / "ray.jsonl", engine="ray", workers=2)
    finally:
        ray.shutdown()
    assert remote.read_bytes() == local.read_bytes()


def test_a_bad_rollout_is_reported_and_the_others_scored(rollouts, tmp_path, capsys) -> None:
    folder = tmp_path / "sweep"
    folder.mkdir()
    good = [folder / p.name for p in rollouts[:2]]
    for src, dst in zip(rollouts, good, strict=False):
        dst.write_bytes(src.read_bytes())
    bad = folder / "r1b.npz"
    bad.write_bytes(rollouts[2].read_bytes()[:100])  # a truncated copy, between the good ones
    lines = tmp_path / "s.jsonl"
    with pytest.raises(batch.PartialFailure, match=r"1 of 3 rollouts could not be scored") as e:
        batch.score_many(batch.expand([folder]), lines, workers=2)
    assert list(e.value.failed) == [str(bad)]
    assert [r["rollout"] for r in batch.read_lines(lines)] == [str(p) for p in good]
    # The command prints the scored ones, then the one error line, and exits with 2.
    code = main(["score", str(folder), "--jsonl", str(lines), "--resume"])
    captured = capsys.readouterr()
    assert code == 2 and "r1b.npz" in captured.err and "Traceback" not in captured.err
    assert "mean naturalness" in captured.out
    # Without --jsonl the lines go to a temporary file, which the message does not name.
    code = main(["score", str(folder)])
    captured = capsys.readouterr()
    assert code == 2 and "(the other 2 are shown above)" in captured.err
    assert "hmrsim-score-" not in captured.err and captured.err.count(str(bad)) == 1


def test_a_failure_message_names_the_first_few_and_counts_the_rest() -> None:
    failed = {f"r{i}.npz": "not an .npz archive" for i in range(8)}
    error = batch.PartialFailure(Path("s.jsonl"), 3, failed)
    text = str(error)
    assert text.startswith("8 of 11 rollouts could not be scored (the other 3 are in s.jsonl)")
    assert "r4.npz" in text and "r5.npz" not in text and text.endswith("and 3 more")
    assert error.failed == failed
    assert "(the other one is in s.jsonl)" in str(batch.PartialFailure(Path("s.jsonl"), 1, failed))
