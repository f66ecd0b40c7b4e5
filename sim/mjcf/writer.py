"""A skeleton's model, built as a MuJoCo ``MjSpec`` (:func:`build` returns its file text).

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
parent-child pairs are already filtered by MuJoCo. The file is the spec printed by
:mod:`sim.mjcf.printer`, at a fixed precision that MjSpec's ``to_xml`` cannot give.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import mujoco
import numpy as np

from forecast import kinematics, poses
from forecast import lie as lie_maps
from forecast.errors import UserError
from forecast.motion import Motion
from forecast.skeleton import Skeleton
from sim import reference as references
from sim.mjcf.printer import (
    MODEL_VERSION,
    Plan,
    _num,
    _short,
    make_plan,
    mjcf_text,
)
from sim.mjcf.ranges import (
    _DEG,
    JointRange,
    compute_ranges,
)
from sim.mjcf.species import Capsule, Species, lowest_points, species_for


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
    **options: Any,
) -> str:
    """The MJCF text of ``skeleton``'s model; ``reference`` and the keyword ``options``
    (``reference_label``, ``ranges``, ``ground``) as :func:`model_spec` takes them."""
    return mjcf_text(*model_spec(skeleton, reference, **options))


def model_spec(
    skeleton: Skeleton,
    reference: Motion | list[Motion] | tuple[Motion, ...] | None = None,
    *,
    reference_label: str = "",
    ranges: dict[str, JointRange] | None = None,
    ground: tuple[np.ndarray, float] | None = None,
) -> tuple[mujoco.MjSpec, Plan]:
    """``skeleton``'s model as a spec, and what its file prints besides (:mod:`.printer`).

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
    plan = make_plan(skeleton, species, ranges, reference_label)
    try:  # MjSpec refuses some models (repeated names) as they are built
        draft = _compile(_model_spec(plan, exclusions=()), skeleton.name)
        return _model_spec(plan, _overlapping_pairs(draft, skeleton)), plan
    except ValueError as exc:
        raise _failed(exc, skeleton.name) from None


def _at(x: float, scale: float = 1.0) -> float:
    """``x`` as the file holds it: the spec gets the printed numbers, so that the model compiled
    from the spec is the model compiled from the file."""
    return float(_num(x, scale))


def _at_vec(v, scale: float = 1.0) -> list[float]:
    return [_at(x, scale) for x in v]


def _at_short(x: float, digits: int = 4) -> float:
    return float(_short(x, digits))


def _model_spec(plan: Plan, exclusions: tuple[tuple[str, str], ...]) -> mujoco.MjSpec:
    """The model as an MjSpec, every number rounded as the file prints it."""
    sk, species = plan.skeleton, plan.species
    S, up = sk.size, species.up
    spec = mujoco.MjSpec()
    spec.modelname = sk.name
    spec.compiler.degree = False
    spec.compiler.autolimits = True
    spec.option.gravity = _at_vec(-plan.gravity * up, max(plan.gravity, 1.0))
    spec.visual.global_.offwidth, spec.visual.global_.offheight = 1280, 720
    spec.visual.quality.shadowsize = 4096
    tex, builtin = mujoco.mjtTexture, mujoco.mjtBuiltin
    # The sky's gradient, then the floor's checker with its edges marked.
    for name, kind, pattern, rgb1, rgb2, marks in (
        ("skybox", tex.mjTEXTURE_SKYBOX, builtin.mjBUILTIN_GRADIENT, [0.4, 0.6, 0.8], [0, 0, 0],
         {}),
        ("grid", tex.mjTEXTURE_2D, builtin.mjBUILTIN_CHECKER, [0.1, 0.2, 0.3], [0.2, 0.3, 0.4],
         {"mark": mujoco.mjtMark.mjMARK_EDGE, "markrgb": [0.2, 0.3, 0.4]}),
    ):  # fmt: skip
        spec.add_texture(
            name=name, type=kind, builtin=pattern, rgb1=rgb1, rgb2=rgb2, width=512, height=512,
            **marks,
        )  # fmt: skip
    grid = spec.add_material(name="grid", texrepeat=[1, 1], texuniform=True, reflectance=0.2)
    grid.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "grid"
    spec.add_material(name="self", rgba=[0.7, 0.5, 0.3, 1])
    body = spec.add_default("body", spec.default)
    body.geom.type = mujoco.mjtGeom.mjGEOM_CAPSULE
    body.geom.material = "self"
    body.geom.density = _at_short(plan.density, 6)
    body.geom.condim = 3
    body.geom.friction[0] = 0.7
    body.joint.type = mujoco.mjtJoint.mjJNT_BALL
    for seg in sorted(set(species.segment.values())):
        d = spec.add_default(seg, body)
        if species.kind == "human":
            r = next(c.radius for c in species.capsules if species.segment[c.body] == seg)
            d.geom.size[0] = _at_short(r)
    e1, e2 = _frame_for(up)
    fill = (up - 0.5 * e1) / np.linalg.norm(up - 0.5 * e1)
    directional = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
    for name, diffuse, d, shadow in (("top", 0.6, up, True), ("fill", 0.3, fill, False)):
        spec.worldbody.add_light(
            name=name,
            type=directional,
            diffuse=[diffuse] * 3,
            pos=_at_vec(d * 4 * S, S),
            dir=_at_vec(-d),
            castshadow=shadow,
        )
    floor = spec.worldbody.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[_at_short(10 * S), _at_short(10 * S), _at_short(S / 10)],
        pos=_at_vec(up * species.floor, S),
        material="grid",
    )
    floor.alt.type = mujoco.mjtOrientation.mjORIENTATION_ZAXIS
    floor.alt.zaxis = _at_vec(up)
    by_body: dict[int, list[Capsule]] = {}
    for c in species.capsules:
        by_body.setdefault(c.body, []).append(c)
    _add_body(spec, spec.worldbody, plan, by_body, 0, (e1, e2))
    for a, b in exclusions:
        spec.add_exclude(bodyname1=a, bodyname2=b)
    ball = [j for j in range(1, sk.num_joints) if sk.dof[j] > 0]
    qpos = _neutral_qpos(sk, species, ball)
    spec.add_key(name="neutral", qpos=_at_vec(qpos[:3], S) + _at_vec(qpos[3:]))
    mpu = species.meters_per_unit
    spec.add_numeric(name="hmrsim_model_version", data=[MODEL_VERSION])
    spec.add_numeric(name="up", data=_at_vec(up))
    spec.add_numeric(name="floor", data=[_at(species.floor, S)])
    spec.add_numeric(name="size", data=[_at(S, S)])
    spec.add_numeric(name="meters_per_unit", data=[_at(mpu or 0.0, mpu or 1.0)])
    spec.add_text(name="species", data=species.kind)
    if species.feet:
        spec.add_text(name="feet", data=" ".join(species.feet))
    for r in plan.ranges.values():
        checked = "".join("xyz"[k] for k in range(3) if r.checked[k])
        spec.add_text(name=f"rangekind_{r.joint}", data=f"{r.kind} {checked}")
        box = np.stack([r.lower, r.upper], axis=1).reshape(-1) / _DEG
        spec.add_numeric(name=f"range_{r.joint}", data=[_at_short(x, 6) for x in box])
        frame = np.concatenate([r.P.reshape(-1), r.Q.reshape(-1)])
        spec.add_numeric(name=f"rangeframe_{r.joint}", data=_at_vec(frame))
    return spec


def _add_body(
    spec: mujoco.MjSpec,
    parent,
    plan: Plan,
    by_body: dict[int, list[Capsule]],
    j: int,
    horizontal: tuple[np.ndarray, np.ndarray],
) -> None:
    sk, species = plan.skeleton, plan.species
    S = sk.size
    name = sk.joint_names[j]
    if j == 0:
        body = parent.add_body(name=name, childclass="body")
        body.add_freejoint(name=name)
        if species.kind == "human":
            a = 10 * _DEG  # look slightly down at the figure from its front (+z)
            cam = species.up * 0.25 * S + np.array([0.0, 0.0, 2.5 * S])
            xy = np.array([1.0, 0.0, 0.0, 0.0, math.cos(a), -math.sin(a)])
        else:
            cam, xy = species.up * 2.0 * S, np.concatenate(horizontal)  # from above
        camera = body.add_camera(
            name="track", mode=mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM, pos=_at_vec(cam, S)
        )
        camera.alt.type = mujoco.mjtOrientation.mjORIENTATION_XYAXES
        camera.alt.xyaxes = _at_vec(xy)
    else:
        body = parent.add_body(name=name, pos=_at_vec(sk.bone_t[j], S))
        if sk.dof[j] == 0:
            q = poses.rotmat_to_quat(sk.rest_rotation[j])
            if not np.allclose(q, [1, 0, 0, 0], rtol=0, atol=1e-15):
                body.quat = _at_vec(q)
        else:
            body.add_joint(default=spec.find_default("body"), name=name)
    if j not in by_body and (j == 0 or sk.dof[j] > 0):
        # A moving body without a geom (zero-length bone): MuJoCo needs mass on every body with
        # a joint; a point-like gram (in kg) changes no dynamics measurably.
        body.explicitinertial = True
        body.mass = 0.001
        body.inertia = [_at_short(0.4 * 1e-3 * (0.01 * S) ** 2)] * 3
    seg = spec.find_default(species.segment.get(j, "body"))
    for c in by_body.get(j, []):
        t = np.asarray(sk.bone_t[c.child])
        geom = body.add_geom(default=seg, name=f"{name}__{sk.joint_names[c.child]}")
        if c.s0 < c.s1:
            geom.fromto = _at_vec(c.s0 * t, S) + _at_vec(c.s1 * t, S)
        else:
            geom.type = mujoco.mjtGeom.mjGEOM_SPHERE
            geom.pos = _at_vec(c.s0 * t, S)
        if species.kind != "human":
            geom.size[0] = _at_short(c.radius)
    for child in sk.children[j]:
        _add_body(spec, body, plan, by_body, child, horizontal)


def _overlapping_pairs(model: mujoco.MjModel, skeleton: Skeleton) -> tuple:
    """Body pairs whose geoms touch in the neutral pose (MuJoCo collision on the draft)."""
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
    return tuple(
        sorted(
            pairs,
            key=lambda p: (skeleton.joint_names.index(p[0]), skeleton.joint_names.index(p[1])),
        )
    )


def compile_xml(xml: str, what: str = "model") -> mujoco.MjModel:
    """Compile MJCF text; a failure is one :class:`UserError` line."""
    return _compile(xml, what)


def _compile(model: str | mujoco.MjSpec, what: str) -> mujoco.MjModel:
    try:
        if isinstance(model, mujoco.MjSpec):
            return model.compile()
        return mujoco.MjModel.from_xml_string(model)
    except ValueError as exc:
        raise _failed(exc, what) from None


def _failed(exc: ValueError, what: str) -> UserError:
    """A compile failure as one line."""
    first = str(exc).strip().splitlines()[0] if str(exc).strip() else "unknown error"
    return UserError(f"MJCF of {what!r} failed to compile: {first}")
