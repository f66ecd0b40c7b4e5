"""The speed benchmark's plumbing, on tiny sizes (every model still runs in its own process)."""

from __future__ import annotations

import dataclasses
import json
import math

import pytest

from bench import speed
from sim.cli import main

TINY_SPEC = dataclasses.replace(
    speed.QUICK,
    dim=6,
    position_dim=9,
    observed=6,
    predicted=3,
    batch=2,
    throughput_batch=4,
    rollout_frames=40,
    rollout_measure_frames=12,
    gemm_size=32,
    gemm_seconds=0.0,
    overrides={
        "hmr": {"hidden": 8, "steps": 2},
        "res_gru": {"hidden": 8},
        "erd": {"encoder": 8, "hidden": 8, "decoder": 8, "decoder_bottleneck": 4},
        "lstm3lr": {"hidden": 8},
        "xyz": {"hidden": 8},
        "dct_mlp": {"blocks": 2},
    },
)


@pytest.fixture(scope="module")
def bench_json(tmp_path_factory, monkeypatch_module):
    monkeypatch_module.setattr(speed, "QUICK", TINY_SPEC)
    out = tmp_path_factory.mktemp("bench") / "speed.json"
    assert main(["bench", "speed", "--quick", "--json", str(out), "--threads", "1"]) == 0
    return json.loads(out.read_text())


@pytest.fixture(scope="module")
def monkeypatch_module():
    with pytest.MonkeyPatch.context() as patch:
        yield patch


def test_quick_json_has_every_key(bench_json):
    assert set(bench_json) >= {"machine", "torch_threads", "models"}
    assert bench_json["torch_threads"] == 1
    assert {"cpu", "logical_cores", "torch"} <= set(bench_json["machine"])
    assert list(bench_json["models"]) == speed.DEFAULT_MODELS
    for name, figures in bench_json["models"].items():
        assert set(figures) == set(speed.METRICS), name
        for key in speed.METRICS:
            value = figures[key]
            assert isinstance(value, int | float) and math.isfinite(value), (name, key)
            assert value >= 0, (name, key)
        assert figures["params"] > 0
        assert figures["fps_batch1"] > 0 and figures["fps_batch64"] > 0
        assert figures["rollout_50s_s"] > 0 and figures["train_s_per_1000_iter"] > 0
    assert bench_json["settings"]["configs"]["xyz"]["dim"] == TINY_SPEC.position_dim
    assert bench_json["settings"]["configs"]["dct_mlp"]["in_frames"] == TINY_SPEC.observed


def test_format_table_shows_ratios_and_notes(bench_json):
    table = speed.format_table(bench_json)
    for name in speed.DEFAULT_MODELS:
        assert name in table
    assert "(1.00x)" in table  # res_gru against itself
    assert "this CPU" in table
    assert "0.66x" in table and "2.0x" in table and "2.3x" in table


def test_run_rejects_unknown_models_and_bad_threads():
    with pytest.raises(ValueError, match="hmr"):
        speed.run(quick=True, models=["nope"])
    with pytest.raises(ValueError):
        speed.run(quick=True, models=["hmr"], threads=0)


def test_json_is_written_atomically(tmp_path):
    out = tmp_path / "sub" / "result.json"
    from forecast.fileio import write_atomic  # what --json writes through

    write_atomic(out, json.dumps({"a": 1}).encode())
    assert json.loads(out.read_text()) == {"a": 1}
    assert [p.name for p in out.parent.iterdir()] == ["result.json"]


def test_peak_rate_is_measured(bench_json):
    peak = bench_json["machine"]["peak_gemm_gflops"]
    assert isinstance(peak, float) and math.isfinite(peak) and peak > 0


def test_forecast_flops_match_a_hand_count(bench_json):
    # res_gru at batch 1: a GRU step costs 2 * 3H * (D + H) (input and recurrent products); the
    # encoder runs t - 1 steps, the decoder `predicted` steps, each followed by the H x D output.
    s = TINY_SPEC
    hidden, dim = s.overrides["res_gru"]["hidden"], s.dim
    gru_step = 2 * 3 * hidden * (dim + hidden)
    expected = (s.observed - 1) * gru_step + s.predicted * (gru_step + 2 * hidden * dim)
    got = bench_json["models"]["res_gru"]["forecast_gflop_batch1"] * 1e9
    assert got == pytest.approx(expected, rel=1e-9)


def test_training_flops_are_two_to_three_forward_passes(bench_json):
    # Backward costs one product per weight gradient plus one per input gradient still needed.
    for name in ("hmr", "res_gru", "lstm3lr"):
        figures = bench_json["models"][name]
        forward = figures["forecast_gflop_batch1"] * TINY_SPEC.batch
        assert 2 * forward < figures["train_gflop_per_iter"] <= 3 * forward + 1e-12, name


def _result(peak, hmr_train_gflop, hmr_forecast_gflop):
    return {
        "machine": {"peak_gemm_gflops": peak, "cpu": "test"},
        "models": {
            "hmr": {
                "train_gflop_per_iter": hmr_train_gflop,
                "forecast_gflop_batch1": hmr_forecast_gflop,
                "train_s_per_1000_iter": 2000.0,
                "fps_batch1": 10.0,
                "fps_batch64": 20.0,
            },
            "res_gru": {
                "train_gflop_per_iter": 20.0,
                "forecast_gflop_batch1": 0.4,
                "train_s_per_1000_iter": 600.0,
                "fps_batch1": 50.0,
                "fps_batch64": 100.0,
            },
        },
    }


def test_speedup_bounds_from_peak_rate():
    bounds = speed.speedup_bounds(_result(peak=100.0, hmr_train_gflop=85.0, hmr_forecast_gflop=2.0))
    # Floor: 85 GFLOP / 100 GFLOP/s = 0.85 s per iteration against res_gru's measured 0.6 s;
    # ceiling: 100 / 2 = 50 forecasts per second against res_gru's 50 and 100.
    assert bounds == pytest.approx({"train": 600 / 850, "fps_batch1": 1.0, "fps_batch64": 0.5})
    assert speed.speedup_bounds({"machine": {}, "models": {}}) is None


def test_table_says_when_the_paper_ratios_are_out_of_reach():
    slow = speed.format_table(_result(peak=100.0, hmr_train_gflop=85.0, hmr_forecast_gflop=2.0))
    assert "Arithmetic bound" in slow and "cannot be reached" in slow
    fast = speed.format_table(_result(peak=1000.0, hmr_train_gflop=85.0, hmr_forecast_gflop=2.0))
    assert "Arithmetic bound" in fast and "cannot be reached" not in fast


@pytest.mark.parametrize("name", speed.DEFAULT_MODELS)
def test_training_flops_grow_linearly_with_the_batch(name):
    # The benchmark counts one sequence and multiplies by the batch; this is what makes that exact.
    import torch

    from forecast import models

    dim = TINY_SPEC.model_dim(models.MODELS[name].space)
    model = models.build(name, dim, **TINY_SPEC.model_config(name))

    def count(batch):
        observed = torch.randn(batch, TINY_SPEC.observed, dim)
        target = torch.randn(batch, TINY_SPEC.predicted, dim)
        return speed._count_gflop(
            lambda: torch.nn.functional.mse_loss(
                model(observed, TINY_SPEC.predicted), target
            ).backward()
        )

    one = count(1)
    assert one > 0
    assert count(3) == pytest.approx(3 * one, rel=1e-12)


def test_busy_warning_discounts_the_benchmarks_own_threads():
    def table(start, end, threads):
        result = _result(peak=100.0, hmr_train_gflop=85.0, hmr_forecast_gflop=2.0)
        result["machine"].update(
            usable_cores=2, load_average_1min_at_start=start, load_average_1min=end
        )
        result["torch_threads"] = threads
        return speed.format_table(result)

    assert "WARNING" not in table(0.3, 1.1, 1)  # the benchmark's one thread, nothing else
    assert "WARNING" in table(0.3, 2.0, 1)  # another process on the second core
    assert "WARNING" in table(1.2, 1.0, 1)  # busy before the run began
    assert "WARNING" not in table(0.1, 2.2, 2)
