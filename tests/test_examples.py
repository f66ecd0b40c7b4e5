"""The examples run as a user runs them."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_example(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "examples" / "stream_replay.py"), *args],
                          capture_output=True, text=True, timeout=300, cwd=ROOT,
                          env=None if env is None else {**os.environ, **env})  # fmt: skip


def test_stream_replay_prints_a_forecast_per_frame():
    done = run_example("--frames", "60", "--speed", "20")  # 2.4 s of mouse in about 0.1 s
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert "mouse_s2.npz" in lines[0] and "mouse_hmr" in lines[0]
    forecasts = [line for line in lines[1:] if line.startswith("t=")]
    assert len(forecasts) == 60 - 50 + 1  # once the model's 50-frame window is full
    assert re.search(
        r"10 frames to \d+\.\d+ s, 90 % band at \d+ ms: \d+\.\d data units", forecasts[-1]
    )


def test_stream_replay_reads_a_recording_given_on_the_command_line():
    recording = ROOT / "forecast" / "assets" / "data" / "cmu_walking.npz"
    done = run_example(str(recording), "--model", "cmu_res_gru", "--frames", "80", "--speed", "0")
    assert done.returncode == 0, done.stderr
    assert done.stdout.count("24 frames to") == 80 - 50 + 1


def test_stream_replay_reports_a_bad_file_in_one_line():
    done = run_example("no_such_file.npz")
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and "no_such_file.npz" in done.stderr


def test_stream_replay_compile_without_a_cxx_compiler_is_one_clear_error(tmp_path):
    # A fresh process and an empty compile cache, so that the compiler is really needed.
    env = {"CXX": "/nonexistent/g++", "TORCHINDUCTOR_CACHE_DIR": str(tmp_path)}
    done = run_example("--model", "mouse_res_gru", "--compile", "--frames", "5", env=env)
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and "needs a working C++ compiler" in done.stderr
