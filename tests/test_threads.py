"""Thread settings per workload: the defaults, the option on every command that forecasts or
scores, and the API argument; a forecast's result does not depend on them."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from forecast import threads
from forecast.errors import UserError
from forecast.forecaster import Forecaster
from sim.cli import main


def test_defaults() -> None:
    for workload in ("forecast", "score", "render"):
        assert threads.default(workload) == 1
    assert threads.default("evaluate") == threads.CORES
    assert threads.default("train", load=0.2) == threads.CORES
    assert threads.default("train", load=threads.CORES + 3.0) == 1
    assert threads.idle_cores(1.5) == max(1, threads.CORES - 1)
    with pytest.raises(ValueError, match="unknown workload"):
        threads.default("nope")


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "2"])
def test_bad_thread_counts_are_user_errors(bad) -> None:
    with pytest.raises(UserError, match="at least 1"):
        threads.resolve(bad, "forecast")


def test_using_sets_and_restores() -> None:
    before = torch.get_num_threads()
    with threads.using(2, "forecast") as n:
        assert n == 2 and torch.get_num_threads() == 2
    assert torch.get_num_threads() == before
    with pytest.raises(RuntimeError), threads.using(2, "forecast"):
        raise RuntimeError("restored even on errors")
    assert torch.get_num_threads() == before


def test_forecast_is_the_same_with_any_thread_count() -> None:
    fc = Forecaster.load("mouse_hmr")
    observed = np.random.default_rng(0).normal(size=(fc.observed, fc.raw_dim)) * 0.1
    before = torch.get_num_threads()
    one = fc.forecast(observed, 20)
    assert torch.get_num_threads() == before
    two = fc.predict(observed, frames=20, threads=2, root="model").predicted
    np.testing.assert_allclose(two, one, rtol=1e-5, atol=1e-5)  # float32 sums


@pytest.mark.parametrize("command", [
    ["predict", "--model", "zero_velocity", "--input", "synthetic-mouse", "-o", "x.npz"],
    ["evaluate", "--dataset", "synthetic-mouse", "--methods", "zero_velocity"],
    ["score", "x.npz"],
    ["render", "x.npz", "-o", "x.mp4"],
    ["demo"],
    ["bench", "api"],
])  # fmt: skip
def test_every_command_takes_threads(command, capsys) -> None:
    at = command.index("bench") + 2 if "bench" in command else 1
    with pytest.raises(SystemExit) as exit_info:
        main([*command[:at], "--threads", "0", *command[at:]])
    assert exit_info.value.code == 2
    assert "--threads: must be at least 1" in capsys.readouterr().err


def test_predict_with_threads_writes_a_rollout(tmp_path, capsys) -> None:
    out = tmp_path / "m.npz"
    argv = ["predict", "--model", "mouse_res_gru", "--input", "synthetic-mouse", "--seconds", "2",
            "--threads", "2", "-o", str(out)]  # fmt: skip
    assert main(argv) == 0 and out.is_file()
    assert torch.get_num_threads() == 2  # the command's setting, for its whole run
    torch.set_num_threads(1)
