"""The README's Python example runs verbatim; its commands exist."""

import re
from pathlib import Path

import imageio_ffmpeg

from sim.cli import command_names

README = Path(__file__).resolve().parents[1] / "README.md"


def python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_python_api_example_runs_verbatim(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("HMRSIM_DATA", raising=False)
    code = python_blocks()[0]
    assert len(code.strip().splitlines()) <= 12
    exec(compile(code, "README.md", "exec"), {})
    assert re.search(r"naturalness \d+/100", capsys.readouterr().out)
    frames, _ = imageio_ffmpeg.count_frames_and_secs(str(tmp_path / "mouse.mp4"))
    assert frames == 50 + 250  # observed part, then 10 s at 25 fps


def test_streaming_example_runs_verbatim(capsys):
    (code,) = [b for b in python_blocks() if "StreamingForecaster" in b]
    assert len(code.strip().splitlines()) <= 12
    exec(compile(code, "README.md", "exec"), {})
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 60 - 50 + 1  # from the 50th frame on, when the window is full
    assert re.fullmatch(r"to \d+\.\d\d s: 10 frames, band \d+\.\d", lines[-1])


def test_every_documented_subcommand_exists():
    text = README.read_text()
    blocks = "\n".join(re.findall(r"```\n(.*?)```", text, flags=re.S))
    commands = set(re.findall(r"^hmrsim (\w[\w-]*)", blocks, flags=re.M))
    known = set(command_names())
    assert commands and commands <= known, commands - known
