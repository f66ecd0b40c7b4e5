"""``hmrsim models list``: every shipped checkpoint, with numbers read from its run folder."""

from __future__ import annotations

import json

from forecast import catalog, shipped
from forecast.checkpoint import load_tensors
from sim.cli import main


def test_lists_every_shipped_checkpoint(capsys) -> None:
    assert main(["models", "list"]) == 0
    out = capsys.readouterr().out
    for name in shipped.checkpoint_names():
        assert f"\n{name} " in out


def test_entries_match_the_run_folders(capsys) -> None:
    assert main(["models", "list", "--json"]) == 0
    entries = {e["name"]: e for e in json.loads(capsys.readouterr().out)}
    assert set(entries) == set(shipped.checkpoint_names())
    for name, e in entries.items():
        run = shipped.checkpoint_path(name)
        config = json.loads((run / "config.json").read_text())
        best = json.loads((run / "best.json").read_text())
        assert e["model"] == config["model"]["name"] and e["skeleton"] == config["skeleton"]["name"]
        assert e["val_loss"] == best["val_loss"]
        state = load_tensors(run / "best.pt")["model"]
        assert e["parameters"] == sum(t.numel() for t in state.values())
        zero_velocity = config["validation"]["zero_velocity_val_loss"]
        assert e["zero_velocity_val_loss"] == zero_velocity
        assert e["versus_zero_velocity"] == e["val_loss"] / zero_velocity


def test_markdown_table_has_a_row_per_checkpoint() -> None:
    table = catalog.format_table(catalog.catalog(), markdown=True)
    assert table.count("\n") == 1 + len(shipped.checkpoint_names())
