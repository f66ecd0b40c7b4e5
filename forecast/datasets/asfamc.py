"""Acclaim ASF (skeleton) + AMC (motion) files, the native format of the CMU database.

ASF semantics (Acclaim; the CMU viewer's conventions). Each bone ``b`` has a rest ``direction``
(unit vector in world coordinates), a ``length``, an ``axis`` (Euler angles, with their order,
of the bone's local frame ``C_b``) and ``dof`` (rotation channels ``rx ry rz`` in the order the
AMC lists their values). Posed, its global rotation is ``G_b = G_parent C_b M_b C_b^-1``, with
``M_b`` the dof rotations applied in the order listed (``rx ry rz``: ``M = Rz Ry Rx`` on column
vectors; ``axis ... XYZ`` likewise gives ``C = Rz Ry Rx``); the bone starts at its parent's end
and ends at ``start + G_b (length direction)``. The root's ``order`` lists its AMC channels, its
``axis`` and ``orientation`` give ``C_root`` the same way.

Skeleton built from it (named after the ASF file stem): a joint ``root``; a joint per bone at
the bone's *start*, carrying that bone's rotation (``L = C_b M_b C_b^-1``), whose offset from
its parent bone's joint is the parent bone's rest vector; a 0-DoF ``<bone>_end`` joint at the
end of every leaf bone. So one rotation per joint holds: the bones leaving one point (the root's
three, the thorax's three, the wrist's two) are sibling joints at that same point, each with its
own rotation, and the root's children sit at zero offset -- the construction of the CMU
benchmark skeleton. Joints of bones with a rotation dof have 3 DoF, the others 0.

Units. ASF ``:units length L`` means a file length of ``x`` is ``x / L`` inches (CMU's
documented convention: ``x (1 / 0.45) 2.54 / 100`` metres, i.e. ``x 0.056444`` m for the usual
``L = 0.45``); ``units="mm"`` (default), ``"m"`` or ``"asf"`` (as written) picks the output.
Angles: the ASF ``:units angle`` (``deg``/``rad``) for ``axis``/``orientation``; the AMC's
``:DEGREES`` / ``:RADIANS`` header for motion values (the ASF's unit when absent).

AMC files carry no frame rate: ``fps`` defaults to CMU's 120 Hz. The root position is the AMC's
translation channels (ASF ``position`` fills any the root's ``order`` lacks). ``#`` lines are
comments. Translation or length dofs on bones (``tx ty tz l``) would change bone lengths and
are an error.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from forecast.datasets.base import read_lines
from forecast.errors import DataError, UserError
from forecast.motion import Motion
from forecast.skeleton import Skeleton

CMU_FPS = 120.0
_INCH_MM = 25.4
_UNITS = {"mm": _INCH_MM, "m": _INCH_MM / 1000.0}


@dataclass
class Bone:
    name: str
    direction: np.ndarray
    length: float
    axis: np.ndarray
    axis_order: str
    dof: list[str]
    line: int
    parent: str = ""
    children: list[str] = field(default_factory=list)


@dataclass
class ASF:
    path: Path
    length_unit: float
    angle_unit: str
    root_order: list[str]
    root_axis_order: str
    root_position: np.ndarray
    root_orientation: np.ndarray
    bones: dict[str, Bone]
    root_children: list[str]

    def order(self) -> list[str]:
        """Bone names, parents before children (depth first from the root)."""
        out: list[str] = []
        stack = list(reversed(self.root_children))
        while stack:
            name = stack.pop()
            out.append(name)
            stack.extend(reversed(self.bones[name].children))
        return out


def _lines(path: Path) -> list[tuple[int, str]]:
    """The numbered content lines, comments (``#``) left out; none at all is an error."""
    out = [(i, ln) for i, ln in read_lines(path) if not ln.startswith("#")]
    if not out:
        raise DataError(f"{path}: empty file")
    return out


def _floats(path: Path, line: int, parts: list[str], count: int, what: str) -> np.ndarray:
    if len(parts) < count:
        raise DataError(f"{path}:{line}: {what} needs {count} numbers, got {len(parts)}")
    try:
        values = np.array([float(p) for p in parts[:count]])
    except ValueError:
        shown = " ".join(parts[:count])
        raise DataError(f"{path}:{line}: {what}: {shown!r} are not numbers") from None
    if not np.all(np.isfinite(values)):
        raise DataError(f"{path}:{line}: {what}: NaN or inf")
    return values


def read_asf(path: str | Path) -> ASF:
    """Parse an ASF file (sections ``:units``, ``:root``, ``:bonedata``, ``:hierarchy``)."""
    path = Path(path)
    lines = _lines(path)
    section = ""
    length_unit, angle_unit = 1.0, "deg"
    root_order = ["tx", "ty", "tz", "rx", "ry", "rz"]
    root_axis, root_pos, root_orient = "xyz", np.zeros(3), np.zeros(3)
    bones: dict[str, Bone] = {}
    current: dict | None = None
    hierarchy_seen = False
    root_children: list[str] = []
    for number, ln in lines:
        parts = ln.split()
        key = parts[0].lower()
        if key.startswith(":"):
            section = key
            if section == ":name" or section == ":version":
                section = ""
            continue
        if section == ":units":
            if key == "length":
                length_unit = float(_floats(path, number, parts[1:], 1, "length unit")[0])
                if length_unit <= 0:
                    raise DataError(f"{path}:{number}: length unit must be positive")
            elif key == "angle":
                angle_unit = parts[1].lower() if len(parts) > 1 else ""
                if angle_unit not in ("deg", "rad"):
                    raise DataError(f"{path}:{number}: angle unit must be deg or rad")
        elif section == ":root":
            if key == "order":
                root_order = [p.lower() for p in parts[1:]]
                bad = [p for p in root_order if p not in ("tx", "ty", "tz", "rx", "ry", "rz")]
                if bad:
                    raise DataError(f"{path}:{number}: unknown root channel {bad[0]!r}")
            elif key == "axis":
                root_axis = parts[1].lower() if len(parts) > 1 else ""
            elif key == "position":
                root_pos = _floats(path, number, parts[1:], 3, "root position")
            elif key == "orientation":
                root_orient = _floats(path, number, parts[1:], 3, "root orientation")
        elif section == ":bonedata":
            if key == "begin":
                current = {"line": number, "dof": []}
            elif key == "end":
                if current is None:
                    raise DataError(f"{path}:{number}: 'end' without 'begin'")
                for need in ("name", "direction", "length", "axis"):
                    if need not in current:
                        raise DataError(f"{path}:{current['line']}: bone without {need}")
                name = current["name"]
                if name in bones or name == "root":
                    raise DataError(f"{path}:{current['line']}: bone {name!r} defined twice")
                bones[name] = Bone(
                    name, current["direction"], current["length"], current["axis"],
                    current["axis_order"], current["dof"], current["line"],
                )  # fmt: skip
                current = None
            elif current is not None:
                if key == "name":
                    current["name"] = parts[1] if len(parts) > 1 else ""
                elif key == "direction":
                    d = _floats(path, number, parts[1:], 3, "direction")
                    norm = np.linalg.norm(d)
                    current["direction"] = d / norm if norm > 0 else d
                elif key == "length":
                    current["length"] = float(_floats(path, number, parts[1:], 1, "length")[0])
                elif key == "axis":
                    current["axis"] = _floats(path, number, parts[1:], 3, "axis")
                    current["axis_order"] = parts[4].lower() if len(parts) > 4 else "xyz"
                elif key == "dof":
                    dof = [p.lower() for p in parts[1:]]
                    for d in dof:
                        if d in ("tx", "ty", "tz", "l"):
                            raise DataError(
                                f"{path}:{number}: dof {d!r} (translation or length) on a bone "
                                "is not supported: hmrsim bones have fixed lengths"
                            )
                        if d not in ("rx", "ry", "rz"):
                            raise DataError(f"{path}:{number}: unknown dof {d!r}")
                    current["dof"] = dof
        elif section == ":hierarchy":
            if key in ("begin", "end"):
                hierarchy_seen = hierarchy_seen or key == "begin"
                continue
            parent, kids = parts[0], parts[1:]
            for kid in kids:
                if kid not in bones:
                    raise DataError(f"{path}:{number}: hierarchy names unknown bone {kid!r}")
                if bones[kid].parent:
                    raise DataError(f"{path}:{number}: bone {kid!r} has two parents")
                bones[kid].parent = parent
            if parent == "root":
                root_children.extend(kids)
            elif parent in bones:
                bones[parent].children.extend(kids)
            else:
                raise DataError(f"{path}:{number}: hierarchy names unknown bone {parent!r}")
    for order in (root_axis, *(b.axis_order for b in bones.values())):
        if sorted(order) != ["x", "y", "z"]:
            raise DataError(f"{path}: axis order {order!r} is not a permutation of XYZ")
    if not bones or not hierarchy_seen:
        raise DataError(f"{path}: no bones or no :hierarchy section (not an ASF file?)")
    orphans = [b.name for b in bones.values() if not b.parent]
    if orphans:
        raise DataError(f"{path}: bones not in the hierarchy: {', '.join(orphans)}")
    asf = ASF(path, length_unit, angle_unit, root_order, root_axis, root_pos, root_orient, bones,
              root_children)  # fmt: skip
    if len(asf.order()) != len(bones):
        raise DataError(f"{path}: the hierarchy has a cycle")
    return asf


def read_amc(path: str | Path, asf: ASF) -> tuple[dict[str, np.ndarray], str, list[int]]:
    """Per bone (and ``root``) the ``(F, dof)`` values of an AMC file, its angle unit and the
    frame numbers as written."""
    path = Path(path)
    lines = _lines(path)
    counts = {"root": len(asf.root_order)} | {n: len(b.dof) for n, b in asf.bones.items()}
    unit = asf.angle_unit
    rows: dict[str, list[list[str]]] = {name: [] for name in counts}
    where: dict[str, list[int]] = {name: [] for name in counts}
    numbers: list[int] = []
    for number, ln in lines:
        if ln.startswith(":"):
            key = ln.upper()
            if key == ":DEGREES":
                unit = "deg"
            elif key == ":RADIANS":
                unit = "rad"
            continue
        parts = ln.split()
        if len(parts) == 1 and parts[0].isdigit():
            numbers.append(int(parts[0]))
            continue
        if not numbers:
            raise DataError(f"{path}:{number}: bone values before the first frame number")
        name = parts[0]
        if name not in counts:
            raise DataError(f"{path}:{number}: bone {name!r} is not in {asf.path.name}")
        if len(parts) - 1 != counts[name]:
            raise DataError(
                f"{path}:{number}: bone {name!r} needs {counts[name]} values, got {len(parts) - 1}"
            )
        # Each frame must give each bone exactly once: its entry count equals the frame count.
        if len(rows[name]) >= len(numbers):
            raise DataError(f"{path}:{number}: bone {name!r} given twice in frame {numbers[-1]}")
        if len(rows[name]) < len(numbers) - 1:
            frame = numbers[len(rows[name])]
            raise DataError(f"{path}: frame {frame} has no values for bone {name!r}")
        rows[name].append(parts[1:])
        where[name].append(number)
    if not numbers:
        raise DataError(f"{path}: no frames")
    out: dict[str, np.ndarray] = {}
    for name, count in counts.items():
        if count == 0:
            continue
        if len(rows[name]) != len(numbers):
            frame = numbers[len(rows[name])]
            raise DataError(f"{path}: frame {frame} has no values for bone {name!r}")
        try:
            arr = np.array(rows[name], dtype=np.float64).reshape(len(numbers), count)
        except ValueError:
            for line, values in zip(where[name], rows[name], strict=True):
                try:
                    [float(v) for v in values]
                except ValueError:
                    shown = " ".join(values)[:60]
                    raise DataError(
                        f"{path}:{line}: bone {name!r}: {shown!r} are not numbers"
                    ) from None
            raise
        if not np.all(np.isfinite(arr)):
            f = int(np.argwhere(~np.isfinite(arr))[0, 0])
            raise DataError(f"{path}:{where[name][f]}: NaN or inf for bone {name!r}")
        out[name] = arr
    return out, unit, numbers


def _rotations(values: np.ndarray, axes: list[str], unit: str) -> Rotation:
    """Rotations applied in the order listed (extrinsic): ``R = R(a_n) ... R(a_1)``."""
    seq = "".join(a[1] for a in axes)
    return Rotation.from_euler(seq, values, degrees=unit == "deg")


def load_asfamc(
    asf_path: str | Path, amc_path: str | Path, *, fps: float = CMU_FPS, units: str = "mm"
) -> Motion:
    """An AMC motion on its ASF skeleton, as an exp-map :class:`Motion` (module docstring)."""
    asf_path, amc_path = Path(asf_path), Path(amc_path)
    if units not in (*_UNITS, "asf"):
        raise UserError(f"units must be mm, m or asf, got {units!r}")
    if not fps > 0:
        raise UserError(f"fps must be positive, got {fps}")
    asf = read_asf(asf_path)
    values, unit, _ = read_amc(amc_path, asf)
    scale = 1.0 if units == "asf" else _UNITS[units] / asf.length_unit
    order = asf.order()
    names = ["root"]
    parents = [-1]
    offsets = [np.zeros(3)]
    dof = [6]
    joint_of = {"root": 0}
    for bone_name in order:
        bone = asf.bones[bone_name]
        parent = joint_of[bone.parent]
        parent_vec = (
            np.zeros(3) if bone.parent == "root"
            else asf.bones[bone.parent].direction * asf.bones[bone.parent].length
        )  # fmt: skip
        joint_of[bone_name] = len(names)
        names.append(bone_name)
        parents.append(parent)
        offsets.append(parent_vec * scale)
        dof.append(3 if bone.dof else 0)
        if not bone.children:
            names.append(f"{bone_name}_end")
            parents.append(joint_of[bone_name])
            offsets.append(bone.direction * bone.length * scale)
            dof.append(0)
    F = len(next(iter(values.values()))) if values else 1
    J = len(names)
    rotvec = np.zeros((F, J, 3))
    angle_unit = asf.angle_unit
    # Root: translation channels, rotation C M C^-1 with C from orientation and axis order.
    root_vals = values.get("root", np.zeros((F, 0)))
    root_pos = np.tile(asf.root_position * scale, (F, 1))
    rot_axes, rot_cols = [], []
    for c, ch in enumerate(asf.root_order):
        if ch.startswith("t"):
            root_pos[:, "xyz".index(ch[1])] = root_vals[:, c] * scale
        else:
            rot_axes.append(ch)
            rot_cols.append(c)
    C = Rotation.from_euler(asf.root_axis_order, asf.root_orientation, degrees=angle_unit == "deg")
    if rot_axes:
        M = _rotations(root_vals[:, rot_cols], rot_axes, unit)
        rotvec[:, 0] = -(C * M * C.inv()).as_rotvec()
    for bone_name in order:
        bone = asf.bones[bone_name]
        if not bone.dof:
            continue
        C = Rotation.from_euler(bone.axis_order, bone.axis, degrees=angle_unit == "deg")
        M = _rotations(values[bone_name], bone.dof, unit)
        # The joint's local column rotation is C M C^-1 and the layout stores r with L = exp(-r).
        rotvec[:, joint_of[bone_name]] = -(C * M * C.inv()).as_rotvec()
    try:
        skeleton = Skeleton(
            asf_path.stem, tuple(names), tuple(parents), np.array(offsets), tuple(dof),
            units=units, fps=float(fps), description=f"from {asf_path.name}",
        )  # fmt: skip
    except UserError as exc:
        raise DataError(f"{asf_path}: {exc}") from None
    expmap = np.concatenate([root_pos, rotvec.reshape(F, -1)], axis=1)
    return Motion(
        skeleton, float(fps), expmap=expmap, source=str(amc_path), name=amc_path.stem,
        meta={"action": amc_path.stem, "format": "asf/amc", "asf": str(asf_path),
              "length_scale": scale},
    )  # fmt: skip


def find_asf(amc_path: str | Path) -> Path:
    """The ASF beside an AMC: ``<subject>.asf`` for CMU's ``<subject>_<trial>.amc``, else the
    only ``.asf`` in the folder."""
    amc_path = Path(amc_path)
    subject = amc_path.stem.split("_")[0]
    cand = amc_path.with_name(f"{subject}.asf")
    if cand.is_file():
        return cand
    found = sorted(amc_path.parent.glob("*.asf"))
    if len(found) == 1:
        return found[0]
    raise DataError(
        f"{amc_path}: no skeleton file {cand.name} beside it"
        + (f" (and {len(found)} other .asf files, which is ambiguous)" if found else "")
    )


def amc_files(asf_path: str | Path) -> list[Path]:
    """The ``.amc`` files beside an ASF that belong to it (:func:`find_asf` names it for them):
    ``<subject>_*.amc`` for CMU's ``<subject>.asf``, or every one when it is the folder's only
    ASF. None is an error naming the ASF."""
    asf_path = Path(asf_path)
    found = []
    for amc in sorted(asf_path.parent.glob("*.amc")):
        try:
            if find_asf(amc).resolve() == asf_path.resolve():
                found.append(amc)
        except DataError:
            continue
    if not found:
        raise DataError(
            f"{asf_path}: no motion files beside it (an ASF is a skeleton; its .amc files, "
            f"e.g. {asf_path.stem}_01.amc, hold the motion)"
        )
    return found
