"""Bad arguments to the benchmarks are usage errors (exit 2, one message), never tracebacks."""

from __future__ import annotations

import pytest

from sim.cli import main


@pytest.mark.parametrize(
    "argv, message",
    [
        (["speed", "--threads", "0"], "--threads: must be at least 1"),
        (["speed", "--threads", "two"], "'two' is not an integer"),
        (["api", "--repeats", "0"], "--repeats: must be at least 1"),
        (["stream", "--pushes", "0"], "--pushes: must be at least 1"),
        (["render", "--cores", "-1"], "--cores: must be at least 1"),
        (["render", "--size", "0x240"], "expected WIDTHxHEIGHT"),
        (["plausibility", "--windows", "0"], "--windows: must be at least 1"),
        (["scale", "--rollouts", "0"], "--rollouts: must be at least 1"),
        (["scale", "--seconds", "0"], "seconds must be above 0"),
    ],
)
def test_bad_benchmark_arguments_are_usage_errors(argv, message, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["bench", *argv])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_unknown_model_is_one_clear_error(capsys):
    assert main(["bench", "speed", "--quick", "--models", "nope"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "unknown model 'nope'" in err
