"""``hmrsim bench stream``: its table and its JSON (a few pushes; the committed figures are in
results/stream.json)."""

from __future__ import annotations

import json

from forecast import shipped
from sim.cli import main


def test_stream_benchmark_writes_the_documented_json(tmp_path, capsys):
    out = tmp_path / "stream.json"
    assert main(["bench", "stream", "--pushes", "5", "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    assert set(result["models"]) == set(shipped.checkpoint_names())
    for name, r in result["models"].items():
        assert {"p50_ms", "p99_ms", "frames"} <= set(r)
        assert 0 < r["p50_ms"] <= r["p99_ms"]
        assert r["frames"] == round(
            0.4 * {"cmu": 60, "fish": 50, "mouse": 25}[name[:-4].split("_")[0]]
        )
    table = capsys.readouterr().out
    assert "p99 ms" in table and "mouse_res_gru" in table
