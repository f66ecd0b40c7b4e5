"""The model context scoring needs from a skeleton: its MuJoCo model, ranges, geometry, floor."""

from __future__ import annotations

import copy
import hashlib
from dataclasses import dataclass

import mujoco
import numpy as np

from forecast.skeleton import Skeleton
from sim import drive, mjcf
from sim import reference as references


@dataclass
class Context:
    """Everything scoring needs from a skeleton's model, prepared once."""

    skeleton: Skeleton
    model: mujoco.MjModel  # a private copy: the floor does not collide, flags get toggled
    data: mujoco.MjData
    ranges: mjcf.RangeSet
    capsules: tuple[mjcf.Capsule, ...]
    up: np.ndarray
    floor: float
    size: float
    meters_per_unit: float | None
    species: str
    feet: np.ndarray
    bodies: np.ndarray
    xml_hash: str
    ranges_source: str  # where the joint ranges come from (the report says so)

    @property
    def ground(self) -> bool:
        """Ground metrics apply: a legged species with feet and a known unit (humans)."""
        return self.species == "human" and len(self.feet) > 0 and bool(self.meters_per_unit)

    def unit(self, metres: float) -> float:
        return metres / self.meters_per_unit if self.meters_per_unit else float("nan")


_CONTEXTS: dict[str, Context] = {}


def _own_reference(
    skeleton: Skeleton, reference: references.Reference | None
) -> references.Reference | None:
    """The reference a model is built from: only for a skeleton that is no built-in (nor a
    variant of one), whose ranges can come from nothing else."""
    if reference is None or skeleton.variant_of() is not None:
        return None
    return reference


def context(skeleton: Skeleton, reference: references.Reference | None = None) -> Context:
    """The scoring context of ``skeleton``'s model. A skeleton that is not a built-in gets a
    model built from ``reference`` (per-DoF ranges from its data interval, see
    :mod:`sim.mjcf`); without one it has no ranges."""
    own = _own_reference(skeleton, reference)
    key = skeleton.fingerprint() + (f"|{_reference_material(own)}" if own else "")
    if key in _CONTEXTS:
        return _CONTEXTS[key]
    motions = [references._on_skeleton(m, skeleton) for m in own.motions] if own else None
    xml = mjcf.model_xml(skeleton, motions)
    model = copy.deepcopy(mjcf.load_model(skeleton, motions))
    floor_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    if floor_id >= 0:
        # Ground contact is measured geometrically (it needs distances above the floor too).
        model.geom_contype[floor_id] = 0
        model.geom_conaffinity[floor_id] = 0
    species = mjcf.species_for(skeleton)
    up = mjcf.custom_numeric(model, "up")
    floor = mjcf.custom_numeric(model, "floor")
    mpu = mjcf.custom_numeric(model, "meters_per_unit")
    feet_text = mjcf.custom_text(model, "feet") or ""
    feet = np.array([skeleton.joint_index(n) for n in feet_text.split()], dtype=int)
    ranges = mjcf.RangeSet(mjcf.ranges_from_model(model, skeleton))
    base = skeleton.variant_of()
    if not len(ranges):
        ranges_source = "none (no reference motion of this skeleton)"
    elif own is not None:
        ranges_source = f"the data interval of the reference ({own.source})"
    else:
        ranges_source = f"the {base} model's (docs/plausibility.md, section 1)"
    ctx = Context(
        skeleton=skeleton,
        model=model,
        data=mujoco.MjData(model),
        ranges=ranges,
        capsules=species.capsules,
        up=np.asarray(up if up is not None else species.up, dtype=float),
        floor=float(floor[0]) if floor is not None else species.floor,
        size=skeleton.size,
        meters_per_unit=float(mpu[0]) if mpu is not None and mpu[0] > 0 else None,
        species=mjcf.custom_text(model, "species") or species.kind,
        feet=feet,
        bodies=drive.layout(model, skeleton).bodies,
        xml_hash=hashlib.sha1(xml.encode()).hexdigest()[:16],
        ranges_source=ranges_source,
    )
    _CONTEXTS[key] = ctx
    return ctx


def _reference_material(ref: references.Reference) -> str:
    """What identifies a reference's data: its files' fingerprint, else (motions made in
    memory) a digest of their content."""
    if ref.fingerprint is not None:
        return ref.fingerprint
    digest = hashlib.sha1()
    for m in ref.motions:
        digest.update(np.ascontiguousarray(m.expmap if m.expmap is not None else m.positions))
    return digest.hexdigest()
