"""The MJCF text of a skeleton's model.

Kinematic structure (docs/design.md sections 3 and 6). Body ``j`` is joint ``j``'s bone frame: its
``pos`` is the constant ``skeleton.bone_t[j]`` in the parent body, so its origin (``xpos``) is the
joint position of :func:`forecast.kinematics.lie_to_positions`. Joints:

* root: a free joint; ``qpos[0:3] = t_0 = V(omega_0) nu_0``, ``qpos[3:7]`` the quaternion of
  ``exp(omega_0)``;
* every moving joint (3-DoF human joints and 2-DoF animal bones alike): a ball joint at the body
  origin, ``qpos`` = the quaternion of ``exp(omega_j)``, exactly. A 2-DoF bone's twist is 0 in
  the Lie parameters, so its quaternion has no x part; hinges were rejected because a pair of
  hinges cannot represent the twist-free ``exp(0, w_y, w_z)`` (they compose to a rotation with a
  twist), and three hinges need an Euler map with a singularity;
* a 0-DoF joint: no joint (welded), the body's ``quat`` is the skeleton's constant rest rotation.

``qpos0`` is therefore the Lie zero pose (every bone along its parent's x-axis), not a natural
one; the keyframe ``neutral`` holds the anatomical neutral pose (T-pose for humans, a straight
body for animals). The per-DoF ranges (:mod:`sim.mjcf.ranges`) go into ``<custom>`` and into
comments naming each one's source. Contact exclusions: exactly the body pairs whose capsules
overlap in the neutral pose (found by MuJoCo's collision detection on a draft of the model);
parent-child pairs are already filtered by MuJoCo.
"""

from __future__ import annotations

import dataclasses
import math
from xml.sax.saxutils import escape as xml_escape

import mujoco
import numpy as np

from forecast import kinematics, poses
from forecast import lie as lie_maps
from forecast.errors import UserError
from forecast.motion import Motion
from forecast.skeleton import Skeleton
from sim import reference as references
from sim.mjcf.ranges import (
    _DEG,
    RANGE_MARGIN_DEG,
    RANGE_MARGIN_FRACTION,
    RANGE_PERCENTILES,
    JointRange,
    compute_ranges,
)
from sim.mjcf.species import Capsule, Species, lowest_points, species_for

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


def _neutral_qpos(skeleton: Skeleton, species: Species, ball_joints: list[int]) -> np.ndarray:
    """The neutral pose standing (or lying) on the floor below the origin."""
    lie = species.neutral
    positions = kinematics.lie_to_positions(lie, skeleton)
    if species.capsules:
        low = float(lowest_points(positions, species.capsules, species.up))
    else:
        low = float((positions @ species.up).min())
    E = lie_maps.se3_exp(lie[0])
    t = (
        E[:3, 3]
        - species.up * (E[:3, 3] @ species.up)
        + species.up * (species.floor - low + positions[0] @ species.up)
    )
    q = [t, poses.rotmat_to_quat(E[:3, :3])]
    for j in ball_joints:
        q.append(poses.rotmat_to_quat(lie_maps.so3_exp(lie[j, :3])))
    return np.concatenate(q)


def _frame_for(up: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two horizontal unit vectors ``e1, e2`` with ``e1 x e2 = up``."""
    ref = np.array([1.0, 0.0, 0.0]) if abs(up[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = ref - (ref @ up) * up
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(up, e1)


def build(
    skeleton: Skeleton,
    reference: Motion | list[Motion] | tuple[Motion, ...] | None = None,
    *,
    reference_label: str = "",
    ranges: dict[str, JointRange] | None = None,
    ground: tuple[np.ndarray, float] | None = None,
) -> str:
    """The MJCF text of ``skeleton``'s model.

    ``reference``: real motion of the skeleton (its ranges come from it, see the module
    docstring, and animals' floor and vertical axis); ``reference_label`` names it in the
    comments. ``ranges`` and ``ground`` (the vertical axis and the floor's height) override the
    computed ones: variants of built-ins keep the built-in model's."""
    motions = [reference] if isinstance(reference, Motion) else list(reference or [])
    motions = [references._on_skeleton(m, skeleton) for m in motions]
    ref_rot = ref_pos = None
    if motions:
        trajectories = [poses.from_motion(m) for m in motions]
        ref_rot = np.concatenate([p.rotations for p in trajectories])
        ref_pos = np.concatenate([poses.positions(p) for p in trajectories])
    species = species_for(skeleton, ref_pos)
    if ground is not None:
        species = dataclasses.replace(species, up=np.asarray(ground[0], float), floor=ground[1])
    if ranges is None:
        ranges = compute_ranges(skeleton, ref_rot, all(m.expmap is not None for m in motions))
    draft = _write(skeleton, species, ranges, exclusions=(), reference_label=reference_label)
    exclusions = _overlapping_pairs(draft, skeleton, species)
    return _write(skeleton, species, ranges, exclusions, reference_label=reference_label)


def _write(
    skeleton: Skeleton,
    species: Species,
    ranges: dict[str, JointRange],
    exclusions: tuple[tuple[str, str], ...],
    reference_label: str,
) -> str:
    sk = skeleton
    S = sk.size
    up = species.up
    by_body: dict[int, list[Capsule]] = {}
    for c in species.capsules:
        by_body.setdefault(c.body, []).append(c)
    mpu = species.meters_per_unit
    g = 9.81 / mpu if (mpu and species.kind != "fish") else 0.0
    density = 1000.0 * mpu**3 if mpu else 1000.0 * (1.0 / S) ** 3
    ball = [j for j in range(1, sk.num_joints) if sk.dof[j] > 0]
    pct = f"p{RANGE_PERCENTILES[0]:g} - m .. p{RANGE_PERCENTILES[1]:g} + m"
    margin = f"m = max({RANGE_MARGIN_DEG:g} deg, {RANGE_MARGIN_FRACTION:.0%} of the span)"
    lines = [
        f'<mujoco model="{_name(sk.name)}">',
        f"  <!-- Generated by sim.mjcf (model format {MODEL_VERSION}) from skeleton "
        f"{_comment(sk.name)!r} ({sk.num_joints} joints, size {_short(S, 6)} "
        f"{sk.units or 'units'}). Written by `hmrsim sim build-models`: do not edit. -->",
        "  <!-- Body j is joint j's bone frame (pos = bone_t[j]). qpos: free root = (t_0, quat "
        "exp omega_0), ball joint j = quat exp(omega_j); 0-DoF joints welded at their rest "
        "rotation. -->",
        "  <!-- Per-DoF ranges (degrees; kept in <custom>, checked by sim.plausibility, since a "
        "MuJoCo ball joint's range is one cone) are commented at each joint. 'the data' = "
        f"{pct} of the reference motion, {margin}. -->",
    ]
    if reference_label:
        lines.append(f"  <!-- Reference motion: {_comment(reference_label)}. -->")
    add = lines.append
    add('  <compiler angle="radian" autolimits="true"/>')
    note = ("fish: neutrally buoyant, none" if species.kind == "fish"
            else f"1 unit = {_short(mpu or 0.0, 6)} m")  # fmt: skip
    add(f"  <!-- Gravity along -up, in skeleton units per s^2 ({note}). -->")
    add(f'  <option gravity="{_vec(-g * up, max(g, 1.0))}"/>')
    add("  <visual>")
    add('    <global offwidth="1280" offheight="720"/>')
    add('    <quality shadowsize="4096"/>')
    add("  </visual>")
    add("  <asset>")
    add(
        '    <texture name="skybox" type="skybox" builtin="gradient" rgb1=".4 .6 .8" '
        'rgb2="0 0 0" width="512" height="512"/>'
    )
    add(
        '    <texture name="grid" type="2d" builtin="checker" rgb1=".1 .2 .3" rgb2=".2 .3 .4" '
        'width="512" height="512" mark="edge" markrgb=".2 .3 .4"/>'
    )
    add(
        '    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true" '
        'reflectance=".2"/>'
    )
    add('    <material name="self" rgba=".7 .5 .3 1"/>')
    add("  </asset>")
    add("  <default>")
    add('    <default class="body">')
    add(
        f'      <geom type="capsule" material="self" density="{_short(density, 6)}" '
        'condim="3" friction=".7"/>'
    )
    add('      <joint type="ball"/>')
    for seg in sorted(set(species.segment.values())):
        if species.kind == "human":
            r = next(c.radius for c in species.capsules if species.segment[c.body] == seg)
            add(f'      <default class="{seg}"><geom size="{_short(r)}"/></default>')
        else:
            add(f'      <default class="{seg}"/>')
    add("    </default>")
    add("  </default>")
    add("  <worldbody>")
    e1, e2 = _frame_for(up)
    add(
        f'    <light name="top" directional="true" diffuse=".6 .6 .6" '
        f'pos="{_vec(up * 4 * S, S)}" dir="{_vec(-up)}"/>'
    )
    fill = (up - 0.5 * e1) / np.linalg.norm(up - 0.5 * e1)
    add(
        f'    <light name="fill" directional="true" diffuse=".3 .3 .3" '
        f'pos="{_vec(fill * 4 * S, S)}" dir="{_vec(-fill)}" '
        'castshadow="false"/>'
    )
    where = ("where the neutral pose stands" if species.kind == "human" and not reference_label
             else "under the reference motion's lowest body points (5th percentile)")  # fmt: skip
    add(f"    <!-- Floor: {where}. -->")
    add(
        f'    <geom name="floor" type="plane" size="{_short(10 * S)} {_short(10 * S)} '
        f'{_short(S / 10)}" pos="{_vec(up * species.floor, S)}" '
        f'zaxis="{_vec(up)}" material="grid"/>'
    )
    lines.extend(_body_xml(sk, species, ranges, by_body, 0, "    ", e1, e2))
    add("  </worldbody>")
    if exclusions:
        add("  <contact>")
        add("    <!-- Exactly the body pairs whose geoms overlap in the neutral pose. -->")
        for a, b in exclusions:
            add(f'    <exclude body1="{_name(a)}" body2="{_name(b)}"/>')
        add("  </contact>")
    qpos = _neutral_qpos(sk, species, ball)
    add("  <keyframe>")
    add(f'    <key name="neutral" qpos="{_vec(qpos[:3], S)} {_vec(qpos[3:])}"/>')
    add("  </keyframe>")
    add("  <custom>")
    add(f'    <numeric name="hmrsim_model_version" data="{MODEL_VERSION}"/>')
    add(f'    <numeric name="up" data="{_vec(up)}"/>')
    add(f'    <numeric name="floor" data="{_num(species.floor, S)}"/>')
    add(f'    <numeric name="size" data="{_num(S, S)}"/>')
    add(f'    <numeric name="meters_per_unit" data="{_num(mpu or 0.0, mpu or 1.0)}"/>')
    add(f'    <text name="species" data="{species.kind}"/>')
    if species.feet:
        add(f'    <text name="feet" data="{_name(" ".join(species.feet))}"/>')
    for r in ranges.values():
        data = " ".join(f"{_short(lo / _DEG, 6)} {_short(hi / _DEG, 6)}"
                        for lo, hi in zip(r.lower, r.upper, strict=True))  # fmt: skip
        checked = "".join("xyz"[k] for k in range(3) if r.checked[k])
        frame = np.concatenate([r.P.reshape(-1), r.Q.reshape(-1)])
        joint = _name(r.joint)
        add(f'    <text name="rangekind_{joint}" data="{r.kind} {checked}"/>')
        add(f'    <numeric name="range_{joint}" data="{data}"/>')
        add(f'    <numeric name="rangeframe_{joint}" data="{_vec(frame)}"/>')
    add("  </custom>")
    add("</mujoco>")
    return "\n".join(lines) + "\n"


def _body_xml(
    sk: Skeleton,
    species: Species,
    ranges: dict[str, JointRange],
    by_body: dict[int, list[Capsule]],
    j: int,
    indent: str,
    e1: np.ndarray,
    e2: np.ndarray,
) -> list[str]:
    name = _name(sk.joint_names[j])
    attrs = f'name="{name}"'
    if j == 0:
        attrs += ' childclass="body"'
    else:
        attrs += f' pos="{_vec(sk.bone_t[j], sk.size)}"'
        if sk.dof[j] == 0:
            q = poses.rotmat_to_quat(sk.rest_rotation[j])
            if not np.allclose(q, [1, 0, 0, 0], rtol=0, atol=1e-15):
                attrs += f' quat="{_vec(q)}"'
    out = [f"{indent}<body {attrs}>"]
    inner = indent + "  "
    if j == 0:
        out.append(f'{inner}<freejoint name="{name}"/>')
        S = sk.size
        if species.kind == "human":
            a = 10 * _DEG  # look slightly down at the figure from its front (+z)
            cam = species.up * 0.25 * S + np.array([0.0, 0.0, 2.5 * S])
            xy = np.array([1.0, 0.0, 0.0, 0.0, math.cos(a), -math.sin(a)])
        else:
            cam, xy = species.up * 2.0 * S, np.concatenate([e1, e2])  # from above
        out.append(f'{inner}<camera name="track" mode="trackcom" pos="{_vec(cam, S)}" '
                   f'xyaxes="{_vec(xy)}"/>')  # fmt: skip
    elif sk.dof[j] > 0:
        r = ranges.get(name)
        if r is None:
            out.append(f"{inner}<!-- no range: no reference motion for this skeleton -->")
        else:
            for k in range(3):
                if r.checked[k]:
                    out.append(
                        f"{inner}<!-- {'xyz'[k]} {_short(r.lower[k] / _DEG)} .. "
                        f"{_short(r.upper[k] / _DEG)} ({r.kind}): {_comment(r.sources[k])} -->"
                    )
        out.append(f'{inner}<joint name="{name}"/>')
    if j not in by_body and (j == 0 or sk.dof[j] > 0):
        # A moving body without a geom (zero-length bone): MuJoCo needs mass on every body with
        # a joint; a point-like gram (in kg) changes no dynamics measurably.
        i = _short(0.4 * 1e-3 * (0.01 * sk.size) ** 2)
        out.append(f'{inner}<inertial pos="0 0 0" mass="0.001" diaginertia="{i} {i} {i}"/>')
    seg = species.segment.get(j)
    for c in by_body.get(j, []):
        size = "" if species.kind == "human" else f' size="{_short(c.radius)}"'
        gname = f"{name}__{_name(sk.joint_names[c.child])}"
        t = np.asarray(sk.bone_t[c.child])
        if c.s0 < c.s1:
            shape = f'fromto="{_vec(c.s0 * t, sk.size)} {_vec(c.s1 * t, sk.size)}"'
        else:
            shape = f'type="sphere" pos="{_vec(c.s0 * t, sk.size)}"'
        out.append(f'{inner}<geom name="{gname}" class="{seg}" {shape}{size}/>')
    for child in sk.children[j]:
        out.extend(_body_xml(sk, species, ranges, by_body, child, inner, e1, e2))
    out.append(f"{indent}</body>")
    return out


def _overlapping_pairs(xml: str, skeleton: Skeleton, species: Species) -> tuple:
    """Body pairs whose geoms touch in the neutral pose (MuJoCo collision on the draft)."""
    model = compile_xml(xml, skeleton.name)
    data = mujoco.MjData(model)
    data.qpos[:] = model.key_qpos[0]
    mujoco.mj_kinematics(model, data)
    mujoco.mj_collision(model, data)
    pairs = set()
    for c in data.contact[: data.ncon]:
        b1, b2 = model.geom_bodyid[c.geom1], model.geom_bodyid[c.geom2]
        if b1 == 0 or b2 == 0 or c.dist > 0:
            continue
        n1, n2 = model.body(b1).name, model.body(b2).name
        pairs.add(tuple(sorted((n1, n2), key=skeleton.joint_names.index)))
    return tuple(sorted(pairs, key=lambda p: (skeleton.joint_names.index(p[0]),
                                              skeleton.joint_names.index(p[1]))))  # fmt: skip


def compile_xml(xml: str, what: str = "model") -> mujoco.MjModel:
    """Compile MJCF text; a failure is one :class:`UserError` line."""
    try:
        return mujoco.MjModel.from_xml_string(xml)
    except ValueError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else "unknown error"
        raise UserError(f"MJCF of {what!r} failed to compile: {first}") from None
