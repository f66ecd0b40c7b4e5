"""Malformed input: each kind raises a DataError naming the file, the line and the problem."""

from __future__ import annotations

import json

import numpy as np
import pytest

from forecast import datasets
from forecast.datasets import asfamc, h36m
from forecast.datasets.base import read_numeric
from forecast.errors import DataError, UserError


def _h36m_file(path, rows):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(rows) + "\n")
    return path


GOOD = ",".join(["0.1"] * 99)


def test_wrong_column_count(tmp_path):
    path = _h36m_file(tmp_path / "S5" / "walking_1.txt", [GOOD, GOOD, ",".join(["0.1"] * 98)])
    with pytest.raises(
        DataError, match=r"walking_1.txt:3: expected 99 comma-separated numbers, found 98"
    ):
        h36m.load_file(path)


def test_non_numeric_text(tmp_path):
    path = _h36m_file(tmp_path / "x.txt", [GOOD, GOOD.replace("0.1", "abc", 1) + ""])
    with pytest.raises(DataError, match=r"x.txt:2: 'abc' is not a number"):
        h36m.load_file(path)


@pytest.mark.parametrize("value", ["nan", "inf", "-Infinity"])
def test_nan_or_inf(tmp_path, value):
    path = _h36m_file(tmp_path / "x.txt", [GOOD, GOOD, ",".join(["0.1"] * 50 + [value] * 49)])
    with pytest.raises(DataError, match=r"x.txt:3: .*\(NaN or inf\) in column 51"):
        h36m.load_file(path)


def test_empty_file(tmp_path):
    path = tmp_path / "S5" / "walking_1.txt"
    path.parent.mkdir()
    path.write_text("\n  \n")
    with pytest.raises(DataError, match=r"walking_1.txt: empty file"):
        h36m.load_file(path)


def test_space_separated_tracks_with_the_wrong_joint_count(tmp_path):
    (tmp_path / "Fish").mkdir()
    (tmp_path / "Fish" / "S1.txt").write_text("1 2 3 4 5 6\n")
    with pytest.raises(DataError, match=r"S1.txt:1: expected 63 space-separated numbers, found 6"):
        datasets.get("fish").sequences(tmp_path, "train")


def test_sequence_shorter_than_the_protocol_needs(tmp_path):
    rows = [GOOD] * 320  # 160 frames at 25 fps; srnn8 needs more than 166
    _h36m_file(tmp_path / "S5" / "walking_1.txt", rows)
    _h36m_file(tmp_path / "S5" / "walking_2.txt", rows)
    with pytest.raises(DataError, match=r"walking: subaction 1 has 160 frames.*more than 166"):
        h36m.H36M(actions=("walking",)).test_windows(tmp_path)


def test_unknown_skeleton(tmp_path):
    np.savez(tmp_path / "m.npz", positions=np.zeros((5, 4, 3)), skeleton="dog", fps=25.0)
    with pytest.raises(DataError, match=r"m.npz: unknown skeleton 'dog'.*h36m"):
        datasets.load_npz(tmp_path / "m.npz")


def test_inline_skeleton_that_is_not_json(tmp_path):
    np.savez(tmp_path / "m.npz", expmap=np.zeros((5, 9)), skeleton="{oops", fps=25.0)
    with pytest.raises(DataError, match=r"m.npz: inline skeleton is not valid JSON"):
        datasets.load_npz(tmp_path / "m.npz")


def test_npz_shape_and_key_problems(tmp_path):
    np.savez(tmp_path / "a.npz", expmap=np.zeros((5, 10)), skeleton="mouse", fps=25.0)
    with pytest.raises(DataError, match=r"a.npz: 'expmap':.*expected \(T, 18\)"):
        datasets.load_npz(tmp_path / "a.npz")
    np.savez(tmp_path / "b.npz", positions=np.zeros((5, 5, 3)), skeleton="mouse")
    with pytest.raises(DataError, match=r"b.npz: no 'fps'"):
        datasets.load_npz(tmp_path / "b.npz")
    np.savez(tmp_path / "c.npz", positions=np.full((5, 5, 3), np.nan), skeleton="mouse", fps=1.0)
    with pytest.raises(DataError, match=r"c.npz: 'positions' has NaN or inf in frame 0"):
        datasets.load_npz(tmp_path / "c.npz")
    np.savez(tmp_path / "d.npz", positions=np.zeros((5, 5, 3)), fps=1.0)
    with pytest.raises(DataError, match=r"d.npz: sequence 0 has no 'skeleton'"):
        datasets.load_npz(tmp_path / "d.npz")
    (tmp_path / "e.npz").write_text("not a zip")
    with pytest.raises(DataError, match=r"e.npz: not an .npz archive"):
        datasets.load_npz(tmp_path / "e.npz")
    whole = (tmp_path / "d.npz").read_bytes()
    (tmp_path / "f.npz").write_bytes(whole[: len(whole) // 2])  # an interrupted copy
    with pytest.raises(DataError, match=r"f.npz: truncated or damaged .npz archive"):
        datasets.load_npz(tmp_path / "f.npz")


def test_missing_data_folder_says_where_to_get_it(tmp_path):
    where = tmp_path / "nothing-here"
    with pytest.raises(DataError, match=r"h36m data not found \(.*nothing-here.*una-dinosauria"):
        datasets.get("h36m").sequences(where, "train")
    with pytest.raises(DataError, match=r"cmu data not found.*DMGNN"):
        datasets.get("cmu").sequences(where, "test")
    with pytest.raises(DataError, match=r"fish data not found.*Lie-Group-Motion-Prediction"):
        datasets.get("fish").test_windows(where)
    with pytest.raises(DataError, match=r"mouse data not found \(no data folder given"):
        datasets.get("mouse").sequences(None, "train")


def test_unknown_split_and_protocol(tmp_path):
    with pytest.raises(UserError, match="unknown split 'val'"):
        datasets.get("synthetic-fish").sequences(None, "val")
    with pytest.raises(UserError, match="no protocol 'srnn8'; known: paper, all"):
        datasets.get("synthetic-fish").test_windows(None, "srnn8")


BVH_HEAD = """HIERARCHY
ROOT hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT knee
  {
    OFFSET 0 -1 0
    CHANNELS 3 Zrotation Yrotation Xrotation
    End Site
    {
      OFFSET 0 -1 0
    }
  }
}
MOTION
"""


_ONE = "Frames: 1\nFrame Time: 0.01\n"
BVH_CASES = [
    (BVH_HEAD + "Frames: 2\nFrame Time: 0.01\n" + "0 " * 9, "declares 2 frames, the file has 1"),
    (BVH_HEAD + _ONE + "0 " * 8, "bvh:19: expected 9 space-separated numbers, found 8"),
    (BVH_HEAD + _ONE + "0 " * 8 + "x", "bvh:19: 'x' is not a number"),
    (BVH_HEAD + "Frames: 1\nFrame Time: 0\n" + "0 " * 9, "bvh:18: Frame Time must be a positive"),
    (BVH_HEAD + "Frames: one\nFrame Time: 0.01\n", "bvh:17: expected 'Frames: N'"),
    (BVH_HEAD.replace("Xrotation\n  JOINT", "Wrotation\n  JOINT"), "bvh:5: unknown channel"),
    (BVH_HEAD.replace("MOTION\n", ""), "no MOTION section"),
    (BVH_HEAD.replace("  }\n}", "  }\n"), "HIERARCHY ends inside a joint"),
    ("ROOT x\n", "not a BVH file"),
    ("", "empty file"),
]


@pytest.mark.parametrize(("text", "message"), BVH_CASES)
def test_malformed_bvh(tmp_path, text, message):
    path = tmp_path / "m.bvh"
    path.write_text(text)
    with pytest.raises(DataError, match=message.replace("(", r"\(")):
        datasets.load_bvh(path)


@pytest.fixture(scope="module")
def asf_text(data_dir):
    return (data_dir / "cmu_asfamc" / "01.asf").read_text()


@pytest.fixture(scope="module")
def amc_head(data_dir):
    lines = (data_dir / "cmu_asfamc" / "01_01.amc").read_text().splitlines()
    return lines[: lines.index("3")]  # header and the first two frames


def _asfamc(tmp_path, asf, amc_lines):
    (tmp_path / "01.asf").write_text(asf)
    (tmp_path / "01_01.amc").write_text("\n".join(amc_lines) + "\n")
    return tmp_path / "01.asf", tmp_path / "01_01.amc"


def test_malformed_amc(tmp_path, asf_text, amc_head):
    ok = asfamc.load_asfamc(*_asfamc(tmp_path, asf_text, amc_head))
    assert ok.num_frames == 2
    cases = {
        "needs 6 values, got 5": [ln if not ln.startswith("root") else ln.rsplit(" ", 1)[0]
                                  for ln in amc_head],
        "bone 'tail' is not in 01.asf": [*amc_head, "tail 1 2"],
        "frame 2 has no values for bone 'head'": [ln for i, ln in enumerate(amc_head)
                                                  if not (ln.startswith("head") and i > 20)],
        "'1x' are not numbers": [ln if not ln.startswith("rtibia") else "rtibia 1x"
                                   for ln in amc_head],
        "given twice in frame 2": [*amc_head, amc_head[-1]],
        "NaN or inf for bone 'lfemur'": [ln if not ln.startswith("lfemur") else "lfemur nan 0 0"
                                         for ln in amc_head],
    }  # fmt: skip
    for message, lines in cases.items():
        with pytest.raises(DataError, match=message):
            asfamc.load_asfamc(*_asfamc(tmp_path, asf_text, lines))


def test_malformed_asf(tmp_path, asf_text, amc_head):
    direction = "direction 0.566809 -0.746272 0.349008"
    cases = {
        "dof 'tx' .* not supported": asf_text.replace("dof rx ry rz", "dof tx ry rz", 1),
        "hierarchy names unknown bone 'tail'": asf_text.replace(
            "upperneck head", "upperneck head\n    tail"
        ),
        "direction: '0.566809 oops 0.349008' are not numbers": asf_text.replace(
            direction, "direction 0.566809 oops 0.349008"
        ),
        "no bones or no :hierarchy": asf_text.split(":hierarchy")[0],
        "bones not in the hierarchy: lthumb": asf_text.replace(
            "lwrist lhand lthumb", "lwrist lhand"
        ),
    }
    for message, text in cases.items():
        with pytest.raises(DataError, match=message):
            asfamc.load_asfamc(*_asfamc(tmp_path, text, amc_head))


def test_numeric_reader_checks_multiples(tmp_path):
    path = tmp_path / "t.txt"
    path.write_text("1 2 3 4\n")
    with pytest.raises(DataError, match="t.txt:1: 4 numbers on the line, not a multiple of 3"):
        read_numeric(path, multiple_of=3)
    with pytest.raises(DataError, match="no such file"):
        read_numeric(tmp_path / "absent.txt")


def test_load_path_needs_a_known_format(tmp_path):
    (tmp_path / "x.csv").write_text("1,2\n")
    with pytest.raises(UserError, match="cannot tell the format from the suffix '.csv'"):
        datasets.load_path(tmp_path / "x.csv")
    with pytest.raises(DataError, match="no such file or folder"):
        datasets.load_path(tmp_path / "absent.bvh")
    (tmp_path / "sub").mkdir()
    with pytest.raises(UserError, match="no .bvh, .amc or .npz files"):
        datasets.load_path(tmp_path / "sub")
    assert json.dumps(datasets.get("npz").summary())
