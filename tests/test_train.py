"""Training, resume, checkpoints, the Forecaster, predict and evaluate, on tiny configurations."""

import json

import numpy as np
import pytest
import torch

from forecast import rollout as rollout_io
from forecast.errors import CheckpointError
from forecast.fileio import write_json
from forecast.forecaster import Forecaster
from forecast.train import train
from sim.cli import main

TINY = {
    "threads": 1,  # the same count in every run that is compared with another
    "dataset": "synthetic-mouse",
    "model": "hmr",
    "hidden": 8,
    "batch_size": 4,
    "observed": 10,
    "horizon": 4,
    "val_every": 3,
    "val_windows": 8,
    "checkpoint_every": 3,
    "seed": 3,
}


def weights(run_dir):
    return torch.load(run_dir / "last.pt", weights_only=True)["model"]


@pytest.mark.parametrize("model", ["hmr", "res_gru"])
def test_resume_gives_the_same_weights_as_straight_training(tmp_path, model):
    settings = {**TINY, "model": model, **({"steps": 2} if model == "hmr" else {})}
    train({**settings, "iterations": 8}, tmp_path / "straight", progress=False)
    train({**settings, "iterations": 4}, tmp_path / "resumed", progress=False)
    train({"iterations": 8}, tmp_path / "resumed", resume=True, progress=False)
    a, b = weights(tmp_path / "straight"), weights(tmp_path / "resumed")
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k
    log = [
        json.loads(line) for line in (tmp_path / "resumed" / "log.jsonl").read_text().splitlines()
    ]
    assert log[-1]["iteration"] == 8


def test_run_folder_contents_and_forecaster(tmp_path):
    result = train({**TINY, "iterations": 6}, tmp_path / "run", progress=False)
    run = tmp_path / "run"
    for name in ("config.json", "best.pt", "best.json", "last.pt", "log.jsonl"):
        assert (run / name).is_file(), name
    assert not (run / "last.json").exists()  # the loop's state lives in last.pt
    config = json.loads((run / "config.json").read_text())
    assert config["model"]["name"] == "hmr" and config["skeleton"]["name"] == "mouse"
    assert result["best"]["val_loss"] == json.loads((run / "best.json").read_text())["val_loss"]
    fc = Forecaster.load(run)
    observed = np.random.default_rng(0).normal(size=(10, fc.raw_dim))
    out = fc.forecast(observed, 7)
    assert out.shape == (7, fc.raw_dim) and np.all(np.isfinite(out))
    assert not (run / "tmp").exists() and not list(run.glob(".*tmp"))


def test_existing_run_is_not_overwritten(tmp_path):
    train({**TINY, "iterations": 3}, tmp_path / "run", progress=False)
    with pytest.raises(Exception, match="already holds a run"):
        train({**TINY, "iterations": 3}, tmp_path / "run", progress=False)


def test_corrupt_and_mismatched_checkpoints_are_clear_errors(tmp_path):
    train({**TINY, "iterations": 3}, tmp_path / "run", progress=False)
    run = tmp_path / "run"
    weights = (run / "best.pt").read_bytes()
    (run / "best.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="truncated or not a checkpoint"):
        Forecaster.load(run)
    (run / "best.pt").write_bytes(weights[: len(weights) // 2])  # a copy cut short
    with pytest.raises(CheckpointError, match="truncated or not a checkpoint"):
        Forecaster.load(run)
    (run / "best.pt").write_bytes(weights)
    config = json.loads((run / "config.json").read_text())
    config["model"]["config"]["hidden"] = 16
    (run / "config.json").write_text(json.dumps(config))  # an edit the digest does not match
    (run / "best.pt").unlink()
    with pytest.raises(CheckpointError, match="does not match the digest"):
        Forecaster.load(run)
    config.pop("sha256")
    # a consistent file for another model size
    write_json(run / "config.json", config, with_digest=True)
    with pytest.raises(CheckpointError, match="do not fit the model"):
        Forecaster.load(run)
    (run / "config.json").write_text("{")
    with pytest.raises(CheckpointError, match="corrupt JSON"):
        Forecaster.load(run)
    with pytest.raises(CheckpointError, match="not a run folder"):
        Forecaster.load(tmp_path / "nowhere")
    assert main(["predict", "--model", str(run), "--input", "synthetic-mouse", "-o", "x.npz"]) == 2


def test_bad_settings_exit_2(tmp_path, capsys):
    args = ["train", "--dataset", "synthetic-mouse", "--model", "hmr", "--out", str(tmp_path / "r")]
    assert main([*args, "--set", "iterations=many"]) == 2
    assert "iterations" in capsys.readouterr().err
    assert main([*args, "--set", "nonsense"]) == 2
    assert main([*args[:4], "zero_velocity", *args[5:]]) == 2
    assert main([*args, "--set", "loss=l3"]) == 2


def test_predict_writes_a_rollout_whose_observed_part_is_the_input(tmp_path, capsys):
    train({**TINY, "iterations": 3}, tmp_path / "run", progress=False)
    out = tmp_path / "r.npz"
    code = main(
        ["predict", "--model", str(tmp_path / "run"), "--input", "synthetic-mouse",
         "--seconds", "4", "--start", "30", "-o", str(out)]
    )  # fmt: skip
    assert code == 0
    r = rollout_io.load(out)
    assert r.predicted.shape == (100, r.skeleton.num_free)
    from forecast import datasets

    motion = datasets.get("synthetic-mouse").sequences(None, "test")[0]
    assert np.array_equal(r.observed, motion.free[20:30])
    assert np.array_equal(r.ground_truth, motion.free[30:130])
    assert r.method == "hmr" and r.fps == 25.0


def test_evaluate_json_schema_and_zero_velocity(tmp_path):
    out = tmp_path / "e.json"
    assert main(["evaluate", "--dataset", "synthetic-mouse", "--methods", "zero_velocity",
                 "--json", str(out), "--quiet"]) == 0  # fmt: skip
    report = json.loads(out.read_text())
    for key in ("dataset", "protocol", "metric", "horizons_ms", "observed_frames", "results"):
        assert key in report
    assert report["horizons_ms"] == [80, 160, 320, 400, 560, 640, 720, 1000]
    zv = report["results"]["zero_velocity"]
    assert "average" in zv and all(len(v) == 8 for v in zv.values())
    # Zero velocity's error grows with the horizon on moving data.
    assert zv["average"][0] < zv["average"][-1]


def test_evaluate_real_cmu_zero_velocity(data_dir, tmp_path):
    out = tmp_path / "cmu.json"
    code = main(
        ["evaluate", "--dataset", "cmu", "--data-dir", str(data_dir / "cmu_mocap_expmap"),
         "--methods", "zero_velocity", "--json", str(out), "--quiet"]
    )  # fmt: skip
    assert code == 0
    report = json.loads(out.read_text())
    avg = report["results"]["zero_velocity"]["average"]
    assert report["observed_frames"] == 50 and len(avg) == len(report["horizons_ms"])
    assert all(0 < a < b for a, b in zip(avg, avg[1:], strict=False))


def test_a_misspelt_zero_velocity_is_named(capsys):
    assert main(["evaluate", "--dataset", "synthetic-mouse", "--methods", "zero_velocty"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.endswith("or did you mean zero_velocity?")


def test_a_file_that_is_not_a_rollout_is_one_clear_error(tmp_path, capsys):
    bad = tmp_path / "bad.npz"
    bad.write_text("not an archive")
    assert main(["score", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "bad.npz: not an .npz archive" in err


def test_evaluate_and_score_plots(tmp_path, monkeypatch):
    monkeypatch.delenv("HMRSIM_DATA", raising=False)
    png = tmp_path / "errors.png"
    assert main(["evaluate", "--dataset", "synthetic-mouse", "--methods", "zero_velocity",
                 "--metric", "all", "--plot", str(png), "--quiet"]) == 0  # fmt: skip
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rollout = tmp_path / "r.npz"
    from forecast.shipped import data_path

    assert main(["predict", "--model", "mouse_hmr", "--input", str(data_path("mouse_s2.npz")),
                 "--seconds", "3", "-o", str(rollout)]) == 0  # fmt: skip
    timeline = tmp_path / "timeline.png"
    assert main(["score", str(rollout), "--plot", str(timeline)]) == 0
    assert timeline.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    "setting",
    ["iterations=0", "batch_size=0", "horizon=0", "lr=-1", "lr=nan", "clip=0", "lr_decay=1.5",
     "position_weight=-1", "threads=-1", "val_every=0"],
)  # fmt: skip
def test_out_of_range_training_settings_are_one_clear_error(tmp_path, capsys, setting):
    out = tmp_path / "run"
    assert main(["train", "--dataset", "synthetic-mouse", "--model", "hmr", "--set", setting,
                 "--out", str(out), "--quiet"]) == 2  # fmt: skip
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and f"setting {setting.split('=')[0]}=" in err
    assert not out.exists()


@pytest.mark.parametrize("seconds", ["0", "-2", "nan", "inf"])
def test_predict_rejects_a_bad_length(tmp_path, capsys, seconds):
    from forecast.shipped import data_path

    out = tmp_path / "r.npz"
    with pytest.raises(SystemExit) as exit_info:  # a usage error, as argparse reports it
        main(["predict", "--model", "zero_velocity", "--input", str(data_path("mouse_s2.npz")),
              f"--seconds={seconds}", "-o", str(out)])  # fmt: skip
    assert exit_info.value.code == 2
    assert "--seconds" in capsys.readouterr().err and not out.exists()


def test_predict_reads_a_txt_recording_with_its_dataset_named(data_dir, tmp_path, capsys):
    txt = data_dir / "cmu_mocap_expmap" / "test" / "walking" / "walking_1.txt"
    out = tmp_path / "walk.npz"
    assert main(["predict", "--model", "zero_velocity", "--input", str(txt), "-o", str(out)]) == 2
    assert "--dataset" in capsys.readouterr().err
    assert main(["predict", "--model", "zero_velocity", "--input", str(txt), "--dataset", "cmu",
                 "--seconds", "1", "-o", str(out)]) == 0  # fmt: skip
    rollout = rollout_io.load(out)
    assert rollout.skeleton.name == "cmu" and len(rollout.predicted) == 60


def test_an_output_path_the_system_refuses_is_one_clear_error(tmp_path, capsys):
    from forecast.shipped import data_path

    blocker = tmp_path / "a_file"
    blocker.write_text("")
    source = str(data_path("mouse_s2.npz"))
    for out in (blocker / "r.npz", tmp_path):  # a file where a folder should be; a folder
        assert main(["predict", "--model", "zero_velocity", "--input", source,
                     "--seconds", "1", "-o", str(out)]) == 2  # fmt: skip
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and err.startswith("hmrsim: error:"), err
    assert str(tmp_path) in err and "directory" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]  # no temporary left behind
    # A folder where no file can be made (Linux's /proc): the message names the output asked
    # for, not the temporary file it would be written through.
    assert main(["predict", "--model", "zero_velocity", "--input", source, "--seconds", "1",
                 "-o", "/proc/r.npz"]) == 2  # fmt: skip
    assert "hmrsim: error: /proc/r.npz:" in capsys.readouterr().err


def test_a_tiny_model_learns_to_beat_zero_velocity_on_held_out_windows(tmp_path):
    """Training is worth it: on held-out synthetic sequences (256 seeded windows of the held-out
    subject), a small Res-GRU after 80 iterations beats repeating the last frame clearly."""
    settings = {"dataset": "synthetic-mouse", "model": "res_gru", "hidden": 32, "batch_size": 16,
                "observed": 10, "horizon": 5, "iterations": 80, "val_every": 40}  # fmt: skip
    result = train(settings, tmp_path / "run", progress=False)
    v = result["validation"]
    assert v["by"] == "subject" and v["windows"] >= 256
    assert 0.7 < v["zero_velocity_ratio"] < 1.4  # the held-out windows are as hard as training's
    assert result["best"]["val_loss"] < 0.8 * v["zero_velocity_val_loss"]
    assert result["best"]["val_se"] < 0.1 * result["best"]["val_loss"]


def test_curves_plots_runs_validated_alike_and_refuses_others(tmp_path, capsys):
    train({**TINY, "iterations": 6}, tmp_path / "a", progress=False)
    train({**TINY, "model": "res_gru", "iterations": 6}, tmp_path / "b", progress=False)
    out = tmp_path / "curves.png"
    assert main(["curves", "--runs", f"hmr={tmp_path / 'a'}", str(tmp_path / "b"),
                 "--out", str(out)]) == 0  # fmt: skip
    assert out.read_bytes()[:4] == b"\x89PNG"
    train({**TINY, "val_windows": 16, "iterations": 3}, tmp_path / "c", progress=False)
    assert main(["curves", "--runs", str(tmp_path / "a"), str(tmp_path / "c"),
                 "--out", str(out)]) == 2  # fmt: skip
    assert "different windows" in capsys.readouterr().err
