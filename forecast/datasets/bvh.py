"""BVH files (Biovision hierarchy): skeleton from the HIERARCHY, motion from the MOTION section.

Skeleton. One joint per ``ROOT`` / ``JOINT`` and per ``End Site`` (named ``<parent>_end``, a
0-DoF leaf), in file order, which puts parents before children. Offsets are the ``OFFSET``
vectors (the root's OFFSET is the constant added to its position). DoF: 6 for the root, 3 for
every joint with at least one rotation channel, 0 for the rest. The skeleton is named after the
file stem; its frame rate is ``1 / Frame Time``, rounded to the integer it is within 0.1 % of
(``.0083333`` -> 120).

Motion. Channel order is free per joint (``Zrotation Yrotation Xrotation``,
``Xrotation Zrotation Yrotation``, ...): BVH applies a joint's channels as written, left to
right, so its local transform is ``T(position channels) R(c1) R(c2) R(c3)`` acting on column
vectors, and ``G_j = G_parent(j) [R_j, offset_j]``. The exp-maps returned follow
:mod:`forecast.kinematics` (``L_j = exp(-r_j)`` is the local column rotation), so
``r_j = -log(R_j)`` and ``kinematics.expmap_to_positions`` reproduces the file's own forward
kinematics. Position channels on a non-root joint are folded into its offset when they are
constant over the file (exporters that write 6 channels everywhere); moving ones would change a
bone's length, which a skeleton of fixed bones cannot hold, so they are an error.

Units are not part of BVH: ``scale`` multiplies offsets and root positions (for example 56.444
turns the CMU conversions, which are in ASF units, into millimetres) and ``units`` names the
result.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from forecast.datasets.base import parse_rows, read_lines
from forecast.errors import DataError, UserError
from forecast.motion import Motion
from forecast.skeleton import Skeleton

_ROT = {"xrotation": "X", "yrotation": "Y", "zrotation": "Z"}
_POS = {"xposition": 0, "yposition": 1, "zposition": 2}


@dataclass
class _Node:
    name: str
    parent: int
    line: int
    offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
    channels: list[str] = field(default_factory=list)
    end_site: bool = False


def fps_from_frame_time(frame_time: float) -> float:
    """Frames per second from a (rounded) frame time: ``1 / frame_time``, snapped to the
    integer it is within 0.1 % of, since files write the time to 5-7 decimals."""
    fps = 1.0 / frame_time
    nearest = round(fps)
    return float(nearest) if nearest > 0 and abs(fps - nearest) < 1e-3 * fps else fps


def _tokens(lines: list[tuple[int, str]]):
    for number, text in lines:
        for tok in text.split():
            yield number, tok


def _parse_hierarchy(path: Path, lines: list[tuple[int, str]]) -> list[_Node]:
    toks = list(_tokens(lines))
    nodes: list[_Node] = []
    stack: list[int] = []
    i = 0

    def need(count: int, what: str, line: int) -> list[str]:
        if i + count > len(toks):
            raise DataError(f"{path}:{line}: {what} is cut short")
        return [t for _, t in toks[i : i + count]]

    pending: _Node | None = None
    while i < len(toks):
        line, tok = toks[i]
        key = tok.upper()
        if key == "HIERARCHY":
            i += 1
        elif key in ("ROOT", "JOINT"):
            if (key == "ROOT") == bool(stack or nodes) or (key == "JOINT" and not stack):
                raise DataError(f"{path}:{line}: {tok} in the wrong place (one ROOT, then JOINTs)")
            if i + 1 >= len(toks) or toks[i + 1][1] in ("{", "}"):
                raise DataError(f"{path}:{line}: {tok} without a name")
            pending = _Node(toks[i + 1][1], stack[-1] if stack else -1, line)
            i += 2
        elif key == "END":
            if i + 1 >= len(toks) or toks[i + 1][1].upper() != "SITE" or not stack:
                raise DataError(f"{path}:{line}: 'End' must be 'End Site' inside a joint")
            parent = nodes[stack[-1]]
            taken = {n.name for n in nodes}
            name, k = f"{parent.name}_end", 2
            while name in taken:
                name, k = f"{parent.name}_end{k}", k + 1
            pending = _Node(name, stack[-1], line, end_site=True)
            i += 2
        elif tok == "{":
            if pending is None:
                raise DataError(f"{path}:{line}: '{{' without a ROOT, JOINT or End Site before it")
            nodes.append(pending)
            stack.append(len(nodes) - 1)
            pending = None
            i += 1
        elif tok == "}":
            if not stack:
                raise DataError(f"{path}:{line}: unmatched '}}'")
            stack.pop()
            i += 1
        elif key == "OFFSET":
            if not stack:
                raise DataError(f"{path}:{line}: OFFSET outside a joint")
            i += 1
            values = need(3, "OFFSET", line)
            try:
                nodes[stack[-1]].offset = np.array([float(v) for v in values])
            except ValueError:
                raise DataError(f"{path}:{line}: OFFSET needs 3 numbers, got {values}") from None
            i += 3
        elif key == "CHANNELS":
            if not stack or nodes[stack[-1]].end_site:
                raise DataError(f"{path}:{line}: CHANNELS outside a joint")
            i += 1
            (count,) = need(1, "CHANNELS", line)
            if not count.isdigit():
                raise DataError(f"{path}:{line}: CHANNELS needs a count, got {count!r}")
            i += 1
            names = need(int(count), "CHANNELS", line)
            for c in names:
                if c.lower() not in _ROT and c.lower() not in _POS:
                    raise DataError(f"{path}:{line}: unknown channel {c!r}")
            nodes[stack[-1]].channels = [c.lower() for c in names]
            i += int(count)
        else:
            raise DataError(f"{path}:{line}: unexpected {tok!r} in the HIERARCHY")
    if stack or pending is not None:
        raise DataError(f"{path}: HIERARCHY ends inside a joint (missing '}}')")
    if not nodes:
        raise DataError(f"{path}: HIERARCHY has no ROOT")
    names = [n.name for n in nodes]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise DataError(f"{path}: joint names used twice: {', '.join(dup)}")
    return nodes


def _header_value(path, number: int, line: str, name: str, shown: str, cast):
    """The value of the MOTION header line ``name: value``, or one clear error naming it."""
    key, _, value = line.partition(":")
    try:
        if key.strip().lower() != name.lower():
            raise ValueError
        return cast(value)
    except ValueError:
        raise DataError(f"{path}:{number}: expected '{name}: {shown}', got {line[:60]!r}") from None


def read_bvh(path: str | Path) -> tuple[list[_Node], float, np.ndarray]:
    """The hierarchy nodes, the frame time and the ``(F, channels)`` motion of a BVH file."""
    path = Path(path)
    lines = read_lines(path)
    if not lines:
        raise DataError(f"{path}: empty file")
    if lines[0][1].split()[0].upper() != "HIERARCHY":
        raise DataError(f"{path}:{lines[0][0]}: not a BVH file (it must start with HIERARCHY)")
    cut = next((k for k, (_, ln) in enumerate(lines) if ln.upper() == "MOTION"), None)
    if cut is None:
        raise DataError(f"{path}: no MOTION section")
    nodes = _parse_hierarchy(path, lines[:cut])
    header = lines[cut + 1 : cut + 3]
    if len(header) < 2:
        raise DataError(f"{path}: MOTION needs 'Frames:' and 'Frame Time:' lines")
    (n1, frames_line), (n2, time_line) = header
    frames = _header_value(path, n1, frames_line, "Frames", "N", int)
    frame_time = _header_value(path, n2, time_line, "Frame Time", "t", float)
    if not (frame_time > 0 and np.isfinite(frame_time)):
        raise DataError(f"{path}:{n2}: Frame Time must be a positive number")
    body = lines[cut + 3 :]
    if frames < 1 or not body:
        raise DataError(f"{path}: no frames in the MOTION section")
    if len(body) != frames:
        raise DataError(f"{path}:{n1}: declares {frames} frames, the file has {len(body)}")
    width = sum(len(n.channels) for n in nodes)
    data = parse_rows(body, width, str(path)) if width else np.zeros((frames, 0))
    return nodes, frame_time, data


def load_bvh(
    path: str | Path, *, scale: float = 1.0, units: str = "", name: str | None = None
) -> Motion:
    """A BVH file as an exp-map :class:`Motion` on its own :class:`Skeleton` (module docstring)."""
    path = Path(path)
    if not scale > 0:
        raise UserError(f"{path}: scale must be positive, got {scale}")
    nodes, frame_time, data = read_bvh(path)
    F = len(data)
    J = len(nodes)
    offsets = np.array([n.offset for n in nodes]) * scale
    root_pos = np.zeros((F, 3))
    rotvec = np.zeros((F, J, 3))
    col = 0
    for j, node in enumerate(nodes):
        block = data[:, col : col + len(node.channels)]
        col += len(node.channels)
        pos = np.zeros((F, 3))
        axes, angle_cols = "", []
        for c, ch in enumerate(node.channels):
            if ch in _POS:
                pos[:, _POS[ch]] = block[:, c]
            else:
                axes += _ROT[ch]
                angle_cols.append(c)
        pos *= scale
        if j == 0:
            root_pos = pos
        elif any(ch in _POS for ch in node.channels):
            spread = np.ptp(pos, axis=0).max()
            if spread > 1e-6 * max(1.0, float(np.abs(offsets).max())):
                raise DataError(
                    f"{path}:{node.line}: joint {node.name!r} has moving position channels "
                    f"(range {spread:.4g}); bones of fixed length cannot follow them"
                )
            offsets[j] = offsets[j] + pos[0]
        if axes:
            # Upper-case axes: intrinsic rotations in the order written, R = R(c1) R(c2) R(c3).
            R = Rotation.from_euler(axes, block[:, angle_cols], degrees=True)
            rotvec[:, j] = -R.as_rotvec()
    dof = tuple(
        6 if j == 0 else (3 if any(c in _ROT for c in n.channels) else 0)
        for j, n in enumerate(nodes)
    )
    try:
        skeleton = Skeleton(
            name or path.stem,
            tuple(n.name for n in nodes),
            tuple(n.parent for n in nodes),
            offsets,
            dof,
            units=units,
            fps=fps_from_frame_time(frame_time),
            description=f"from {path.name}",
        )
    except UserError as exc:
        raise DataError(f"{path}: {exc}") from None
    expmap = np.concatenate([root_pos, rotvec.reshape(F, -1)], axis=1)
    return Motion(
        skeleton, skeleton.fps, expmap=expmap, source=str(path), name=path.stem,
        meta={"action": path.stem, "format": "bvh", "frame_time": frame_time, "scale": scale},
    )  # fmt: skip
