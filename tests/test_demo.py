"""The demo and the shipped assets: no data folder needed, checkpoints reproduce themselves."""

import json

import numpy as np
import pytest

from forecast import shipped
from forecast.forecaster import Forecaster
from forecast.train import validation_loss
from sim.cli import main

DATA_DIRS = {"cmu": "cmu_mocap_expmap", "fish": "animals", "mouse": "animals"}


def test_every_demo_checkpoint_is_shipped():
    names = shipped.checkpoint_names()
    for species in ("cmu", "fish", "mouse"):
        for method in ("hmr", "res_gru"):
            assert f"{species}_{method}" in names


@pytest.mark.parametrize("name", shipped.checkpoint_names())
def test_shipped_checkpoints_reproduce_their_validation_loss(data_dir, name):
    """On held-out training sequences drawn like the test set, where zero-velocity is about as
    good as on training windows."""
    run = shipped.checkpoint_path(name)
    recorded = json.loads((run / "best.json").read_text())["val_loss"]
    species = name.split("_")[0]
    assert validation_loss(run, data_dir / DATA_DIRS[species]) == pytest.approx(recorded, rel=1e-4)
    validation = json.loads((run / "config.json").read_text())["validation"]
    assert validation["windows"] >= 256 and 0.7 < validation["zero_velocity_ratio"] < 1.4


def test_shipped_checkpoints_load_and_forecast():
    for name in shipped.checkpoint_names():
        fc = Forecaster.load(name)
        out = fc.forecast(np.zeros((fc.observed, fc.raw_dim)), 3)
        assert out.shape == (3, fc.raw_dim) and np.all(np.isfinite(out))


def test_demo_runs_on_shipped_data_only(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("HMRSIM_DATA", raising=False)
    out = tmp_path / "demo"
    code = main(["demo", "--out", str(out), "--species", "mouse", "--seconds", "4",
                 "--video-seconds", "2", "--size", "160x120", "--quiet"])  # fmt: skip
    assert code == 0
    report = json.loads((out / "report.json").read_text())
    methods = report["species"]["mouse"]["methods"]
    assert set(methods) == {"hmr", "res_gru", "zero_velocity"}
    for m in methods.values():
        assert 0 <= m["naturalness"] <= 100
        assert (out / m["rollout"]).is_file() and (out / m["score_plot"]).is_file()
    assert (out / "mouse.mp4").stat().st_size > 0
    summary = (out / "summary.md").read_text()
    assert "| mouse | hmr |" in summary and "plausible for" in summary
    for m in methods.values():
        assert 0 <= m["plausible_seconds"] <= 4
    assert main(["demo", "--out", str(out), "--size", "big"]) == 2


def test_api_latency_bench_runs(capsys):
    assert main(["bench", "api", "--repeats", "1"]) == 0
    out = capsys.readouterr().out
    assert "median ms" in out and "mouse_hmr" in out
