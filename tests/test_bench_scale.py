"""``hmrsim bench scale`` end to end on a few short rollouts and one training iteration."""

from __future__ import annotations

import json

from sim.cli import main


def test_scale_benchmark_writes_the_schema(tmp_path, capsys) -> None:
    out = tmp_path / "scale.json"
    argv = [
        "bench",
        "scale",
        "--rollouts",
        "3",
        "--seconds",
        "1",
        "--iterations",
        "1",
        "--equivalence-iterations",
        "1",
    ]
    assert main([*argv, "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    score, train = result["score"], result["train"]
    for workers in ("1", "2"):
        assert score["workers"][workers]["rollouts_per_s"] > 0
        assert train["nproc"][workers]["samples_per_s"] > 0
    assert score["rollouts"] == 3 and score["workers_identical"]
    assert score["ray"]["rollouts_per_s"] > 0 and score["ray"]["identical"] is True
    assert train["equivalent"] is True
    assert len(result["load_average_before"]) == 3
    printed = capsys.readouterr().out
    assert "2 processes, 1 thread each" in printed and "load average" in printed
    assert not list(tmp_path.glob(".*tmp"))
