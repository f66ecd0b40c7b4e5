"""The model file: a model spec printed as MJCF text at a fixed precision.

MjSpec's own ``to_xml`` prints six significant digits and turns capsules' ``fromto`` into ``pos``
and ``quat``, so it can give neither the fixed precision of :data:`NUM_DIGITS` nor files that are
the same on every machine. The writer (:mod:`sim.mjcf.writer`) therefore puts every number into
the spec already rounded as the file prints it, and this prints what the spec holds, with the
comments a spec cannot hold (each range's source, the header), so the model compiled from the
file is the model compiled from the spec.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from xml.sax.saxutils import escape as xml_escape

import mujoco
import numpy as np

from forecast.skeleton import Skeleton
from sim.mjcf.ranges import (
    _DEG,
    RANGE_MARGIN_DEG,
    RANGE_MARGIN_FRACTION,
    RANGE_PERCENTILES,
    JointRange,
)
from sim.mjcf.species import Species

MODEL_VERSION = 1

NUM_DIGITS = 9
"""Precision of every position, rotation and size in a model file: each number is rounded to a
fixed step, ``10**-(NUM_DIGITS - 1)`` of its scale (1 for quaternions, directions and rotation
matrices; the skeleton's size for lengths). That keeps MuJoCo's joint positions within about 1e-8
of the skeleton's size of the exact kinematics, and it makes the files byte-for-byte the same on
any machine: the last bits of the computed numbers (BLAS kernels, thread counts, LAPACK's 3x3
solvers) differ between machines, a step of 1e-8 of the scale does not (a step relative to each
number would not do: a rotation entry of 1e-7 that is 0 up to rounding would print its noise)."""


def _num(x: float, scale: float = 1.0) -> str:
    """``x`` rounded to the step of :data:`NUM_DIGITS` digits of ``scale``, shortest text."""
    decimals = max(NUM_DIGITS - 1 - math.floor(math.log10(scale)), 0)
    text = f"{float(x):.{decimals}f}"
    if "." in text:
        text = text.rstrip("0").rstrip(".")
    return "0" if text == "-0" else text


def _vec(v, scale: float = 1.0) -> str:
    return " ".join(_num(x, scale) for x in v)


def _short(x: float, digits: int = 4) -> str:
    """A readable number for sizes and ranges (not used where exactness matters)."""
    return f"{float(x):.{digits}g}"


def _comment(text: str) -> str:
    return text.replace("--", "- -")


def _name(text: str) -> str:
    """A name as an XML attribute value (skeletons from files may name joints anything)."""
    return xml_escape(text, {'"': "&quot;"})


def _lit(v) -> str:
    """Constants (colours, friction) in their shortest form: ``.4`` rather than ``0.4``."""
    texts = (_short(x, 6) for x in np.atleast_1d(v))
    return " ".join(t[1:] if t.startswith("0.") else t for t in texts)


@dataclass(frozen=True)
class Plan:
    """What a model is made from: the writer builds its spec from it, and the printer takes the
    numbers' scales and the comments (which a spec cannot hold) from it."""

    skeleton: Skeleton
    species: Species
    ranges: dict[str, JointRange]
    reference_label: str
    gravity: float  # |g| in skeleton units per s^2 (0: none)
    density: float


def make_plan(sk: Skeleton, species: Species, ranges: dict[str, JointRange], label: str) -> Plan:
    """Gravity (none for fish, which float, nor without a known unit) and water's density, in
    skeleton units (without a known unit the body is taken to be a metre long)."""
    mpu = species.meters_per_unit
    g = 9.81 / mpu if (mpu and species.kind != "fish") else 0.0
    density = 1000.0 * mpu**3 if mpu else 1000.0 * (1.0 / sk.size) ** 3
    return Plan(sk, species, ranges, label, g, density)


class _Xml:
    """MJCF text, one element a line, two spaces an indent, attribute values escaped."""

    def __init__(self) -> None:
        self.lines: list[str] = []
        self.depth = 0

    def comment(self, text: str) -> None:
        self.lines.append(f"{'  ' * self.depth}<!-- {_comment(text)} -->")

    def element(
        self,
        tag: str,
        attrs: dict[str, str] | None = None,
        open_: bool = False,
        inner: tuple[str, dict[str, str]] | None = None,
    ) -> None:
        """One line: ``<tag .../>``, an opening tag (``open_``) or ``<tag><inner/></tag>``."""
        text = f"<{tag}{self._attrs(attrs)}"
        if inner is not None:
            text += f"><{inner[0]}{self._attrs(inner[1])}/></{tag}>"
        else:
            text += ">" if open_ else "/>"
        self.lines.append("  " * self.depth + text)
        self.depth += open_

    @staticmethod
    def _attrs(attrs: dict[str, str] | None) -> str:
        return "".join(f' {k}="{_name(v)}"' for k, v in (attrs or {}).items())

    def close(self, tag: str) -> None:
        self.depth -= 1
        self.lines.append(f"{'  ' * self.depth}</{tag}>")

    def text(self) -> str:
        return "\n".join(self.lines) + "\n"


def mjcf_text(spec: mujoco.MjSpec, plan: Plan) -> str:
    """The file of a model spec (:func:`_model_spec`). MjSpec's own ``to_xml`` prints six
    significant digits and turns capsules' ``fromto`` into ``pos`` and ``quat``, so it can give
    neither the fixed precision (:data:`NUM_DIGITS`) nor files the same on every machine; this
    prints what the spec holds, and the comments the spec cannot hold."""
    sk, species = plan.skeleton, plan.species
    S = sk.size
    x = _Xml()
    pct = f"p{RANGE_PERCENTILES[0]:g} - m .. p{RANGE_PERCENTILES[1]:g} + m"
    margin = f"m = max({RANGE_MARGIN_DEG:g} deg, {RANGE_MARGIN_FRACTION:.0%} of the span)"
    x.element("mujoco", {"model": spec.modelname}, open_=True)
    x.comment(
        f"Generated by sim.mjcf (model format {MODEL_VERSION}) from skeleton {sk.name!r} "
        f"({sk.num_joints} joints, size {_short(S, 6)} {sk.units or 'units'}). Written by "
        "`hmrsim sim build-models`: do not edit."
    )
    x.comment(
        "Body j is joint j's bone frame (pos = bone_t[j]). qpos: free root = (t_0, quat exp "
        "omega_0), ball joint j = quat exp(omega_j); 0-DoF joints welded at their rest "
        "rotation."
    )
    x.comment(
        "Per-DoF ranges (degrees; kept in <custom>, checked by sim.plausibility, since a "
        "MuJoCo ball joint's range is one cone) are commented at each joint. 'the data' = "
        f"{pct} of the reference motion, {margin}."
    )
    if plan.reference_label:
        x.comment(f"Reference motion: {plan.reference_label}.")
    x.element(
        "compiler",
        {
            "angle": "degree" if spec.compiler.degree else "radian",
            "autolimits": str(spec.compiler.autolimits).lower(),
        },
    )
    mpu = species.meters_per_unit
    note = (
        "fish: neutrally buoyant, none"
        if species.kind == "fish"
        else f"1 unit = {_short(mpu or 0.0, 6)} m"
    )
    x.comment(f"Gravity along -up, in skeleton units per s^2 ({note}).")
    x.element("option", {"gravity": _vec(spec.option.gravity, max(plan.gravity, 1.0))})
    x.element("visual", open_=True)
    x.element(
        "global",
        {
            "offwidth": str(spec.visual.global_.offwidth),
            "offheight": str(spec.visual.global_.offheight),
        },
    )
    x.element("quality", {"shadowsize": str(spec.visual.quality.shadowsize)})
    x.close("visual")
    x.element("asset", open_=True)
    for t in spec.textures:
        attrs = {
            "name": t.name,
            "type": _TEXTURE_TYPES[t.type],
            "builtin": _BUILTINS[t.builtin],
            "rgb1": _lit(t.rgb1),
            "rgb2": _lit(t.rgb2),
            "width": str(t.width),
            "height": str(t.height),
        }
        if t.mark == mujoco.mjtMark.mjMARK_EDGE:
            attrs |= {"mark": "edge", "markrgb": _lit(t.markrgb)}
        x.element("texture", attrs)
    for m in spec.materials:
        attrs = {"name": m.name}
        texture = m.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB]
        if texture:
            attrs |= {
                "texture": texture,
                "texrepeat": _lit(m.texrepeat),
                "texuniform": str(m.texuniform).lower(),
                "reflectance": _lit(m.reflectance),
            }
        else:
            attrs["rgba"] = _lit(m.rgba)
        x.element("material", attrs)
    x.close("asset")
    body = spec.find_default("body")
    x.element("default", open_=True)
    x.element("default", {"class": "body"}, open_=True)
    x.element(
        "geom",
        {
            "type": "capsule",
            "material": body.geom.material,
            "density": _short(body.geom.density, 6),
            "condim": str(body.geom.condim),
            "friction": _lit(body.geom.friction[0]),
        },
    )
    x.element("joint", {"type": "ball"})
    for seg in sorted(set(species.segment.values())):
        size = spec.find_default(seg).geom.size[0]
        if size != body.geom.size[0]:
            x.element("default", {"class": seg}, inner=("geom", {"size": _short(size)}))
        else:
            x.element("default", {"class": seg})
    x.close("default")
    x.close("default")
    x.element("worldbody", open_=True)
    for light in spec.worldbody.lights:
        attrs = {
            "name": light.name,
            "directional": "true",
            "diffuse": _lit(light.diffuse),
            "pos": _vec(light.pos, S),
            "dir": _vec(light.dir),
        }
        if not light.castshadow:
            attrs["castshadow"] = "false"
        x.element("light", attrs)
    where = (
        "where the neutral pose stands"
        if species.kind == "human" and not plan.reference_label
        else "under the reference motion's lowest body points (5th percentile)"
    )
    x.comment(f"Floor: {where}.")
    floor = spec.worldbody.geoms[0]
    x.element(
        "geom",
        {
            "name": floor.name,
            "type": "plane",
            "size": " ".join(_short(v) for v in floor.size),
            "pos": _vec(floor.pos, S),
            "zaxis": _vec(floor.alt.zaxis),
            "material": floor.material,
        },
    )
    _body_text(x, spec.worldbody.bodies[0], plan, spec, root=True)
    x.close("worldbody")
    if spec.excludes:
        x.element("contact", open_=True)
        x.comment("Exactly the body pairs whose geoms overlap in the neutral pose.")
        for e in spec.excludes:
            x.element("exclude", {"body1": e.bodyname1, "body2": e.bodyname2})
        x.close("contact")
    x.element("keyframe", open_=True)
    for key in spec.keys:
        qpos = list(key.qpos)
        x.element("key", {"name": key.name, "qpos": f"{_vec(qpos[:3], S)} {_vec(qpos[3:])}"})
    x.close("keyframe")
    x.element("custom", open_=True)
    numeric = {n.name: list(n.data) for n in spec.numerics}
    text = {t.name: t.data for t in spec.texts}
    x.element("numeric", {"name": "hmrsim_model_version", "data": str(MODEL_VERSION)})
    x.element("numeric", {"name": "up", "data": _vec(numeric["up"])})
    x.element("numeric", {"name": "floor", "data": _num(numeric["floor"][0], S)})
    x.element("numeric", {"name": "size", "data": _num(numeric["size"][0], S)})
    x.element(
        "numeric",
        {"name": "meters_per_unit", "data": _num(numeric["meters_per_unit"][0], mpu or 1.0)},
    )
    x.element("text", {"name": "species", "data": text["species"]})
    if "feet" in text:
        x.element("text", {"name": "feet", "data": text["feet"]})
    for joint in plan.ranges:
        x.element("text", {"name": f"rangekind_{joint}", "data": text[f"rangekind_{joint}"]})
        x.element(
            "numeric",
            {
                "name": f"range_{joint}",
                "data": " ".join(_short(v, 6) for v in numeric[f"range_{joint}"]),
            },
        )
        x.element(
            "numeric", {"name": f"rangeframe_{joint}", "data": _vec(numeric[f"rangeframe_{joint}"])}
        )
    x.close("custom")
    x.close("mujoco")
    return x.text()


_TEXTURE_TYPES = {
    mujoco.mjtTexture.mjTEXTURE_SKYBOX: "skybox",
    mujoco.mjtTexture.mjTEXTURE_2D: "2d",
}
_BUILTINS = {
    mujoco.mjtBuiltin.mjBUILTIN_GRADIENT: "gradient",
    mujoco.mjtBuiltin.mjBUILTIN_CHECKER: "checker",
}


def _body_text(x: _Xml, body, plan: Plan, spec: mujoco.MjSpec, root: bool = False) -> None:
    sk = plan.skeleton
    S = sk.size
    attrs = {"name": body.name}
    if root:
        attrs["childclass"] = body.childclass
    else:
        attrs["pos"] = _vec(body.pos, S)
        if not np.array_equal(body.quat, [1, 0, 0, 0]):
            attrs["quat"] = _vec(body.quat)
    x.element("body", attrs, open_=True)
    for joint in body.joints:
        if joint.type == mujoco.mjtJoint.mjJNT_FREE:
            x.element("freejoint", {"name": joint.name})
            continue
        r = plan.ranges.get(joint.name)
        if r is None:
            x.comment("no range: no reference motion for this skeleton")
        else:
            for k in range(3):
                if r.checked[k]:
                    x.comment(
                        f"{'xyz'[k]} {_short(r.lower[k] / _DEG)} .. "
                        f"{_short(r.upper[k] / _DEG)} ({r.kind}): {r.sources[k]}"
                    )
        x.element("joint", {"name": joint.name})
    for camera in body.cameras:
        x.element(
            "camera",
            {
                "name": camera.name,
                "mode": "trackcom",
                "pos": _vec(camera.pos, S),
                "xyaxes": _vec(camera.alt.xyaxes),
            },
        )
    if body.explicitinertial:
        i = _short(body.inertia[0])
        x.element(
            "inertial",
            {"pos": "0 0 0", "mass": _short(body.mass, 6), "diaginertia": f"{i} {i} {i}"},
        )
    for geom in body.geoms:
        attrs = {"name": geom.name, "class": geom.classname.name}
        if geom.type == mujoco.mjtGeom.mjGEOM_SPHERE:
            attrs |= {"type": "sphere", "pos": _vec(geom.pos, S)}
        else:
            attrs["fromto"] = _vec(geom.fromto, S)
        if geom.size[0] != spec.find_default(geom.classname.name).geom.size[0]:
            attrs["size"] = _short(geom.size[0])
        x.element("geom", attrs)
    for child in body.bodies:
        _body_text(x, child, plan, spec)
    x.close("body")
