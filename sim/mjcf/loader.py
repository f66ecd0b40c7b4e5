"""Loading models: the committed file of a built-in, one built for any other skeleton, the
compiled-model cache, and what a model's ``<custom>`` data holds (vertical axis, floor, ranges)."""

from __future__ import annotations

import functools
from collections.abc import Sequence
from importlib import resources
from importlib.resources.abc import Traversable

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from forecast import skeleton as skeletons
from forecast.errors import UserError
from forecast.motion import Motion
from forecast.skeleton import Skeleton
from sim.mjcf.ranges import _DEG, JointRange
from sim.mjcf.writer import build, compile_xml


def builtin_xml_path(name: str) -> Traversable:
    """The committed model file of a built-in skeleton, inside the installed ``models_xml``."""
    return resources.files("models_xml").joinpath(f"{name}.xml")


_XML_CACHE: dict[str, str] = {}


def model_xml(skeleton: Skeleton, reference: Sequence[Motion] | None = None) -> str:
    """The MJCF text :func:`load_model` compiles: the committed file for a built-in; for a
    variant of a built-in (other bone lengths), one built on the fly with the built-in's ranges;
    for any other skeleton, one built from ``reference`` (no ranges without it)."""
    key = skeleton.fingerprint()
    if reference is None and key in _XML_CACHE:
        return _XML_CACHE[key]
    base = skeleton.variant_of()
    if skeleton.is_builtin():
        path = builtin_xml_path(base)
        if not path.is_file():
            raise UserError(
                f"the committed model {base}.xml is missing from models_xml; run "
                "`hmrsim sim build-models`"
            )
        xml = path.read_text()
    elif base is not None and reference is None:
        note = (f"as in the built-in {base} model",) * 3
        ranges = {
            n: JointRange(r.joint, r.index, r.kind, r.checked, r.lower, r.upper, r.P, r.Q, note)
            for n, r in joint_ranges(skeletons.get(base)).items()
        }
        # The same species with other bone lengths (a recording's own medians, say): the
        # built-in's vertical axis and floor, which come from real motion, not the rest pose.
        model = load_model(skeletons.get(base))
        up, floor = custom_numeric(model, "up"), custom_numeric(model, "floor")
        ground = None if up is None or floor is None else (up, float(floor[0]))
        xml = build(skeleton, None, ranges=ranges, ground=ground,
                    reference_label=f"ranges of the built-in {base} model")  # fmt: skip
    else:
        xml = build(skeleton, reference)
    if reference is None:
        _XML_CACHE[key] = xml
    return xml


@functools.lru_cache(maxsize=32)
def _load_cached(key: str, xml: str, what: str) -> mujoco.MjModel:
    return compile_xml(xml, what)


def load_model(skeleton: Skeleton, reference: Sequence[Motion] | None = None) -> mujoco.MjModel:
    """The compiled model of ``skeleton`` (cached; see :func:`model_xml` for which text).

    The returned model is shared: copy it (``copy.deepcopy``) before changing its options."""
    xml = model_xml(skeleton, reference)
    return _load_cached(skeleton.fingerprint(), xml, skeleton.name)


def custom_numeric(model: mujoco.MjModel, name: str) -> np.ndarray | None:
    try:
        return np.array(model.numeric(name).data)
    except KeyError:
        return None


def custom_text(model: mujoco.MjModel, name: str) -> str | None:
    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TEXT, name)
    if i < 0:
        return None
    adr, size = model.text_adr[i], model.text_size[i]
    return bytes(model.text_data[adr : adr + size]).rstrip(b"\x00").decode()


def ranges_from_model(model: mujoco.MjModel, skeleton: Skeleton) -> dict[str, JointRange]:
    """The per-DoF ranges stored in a model's ``<custom>`` data."""
    out = {}
    for j, name in enumerate(skeleton.joint_names):
        kind = custom_text(model, f"rangekind_{name}")
        if kind is None:
            continue
        kind_name, checked_axes = (kind.split() + [""])[:2]
        data = custom_numeric(model, f"range_{name}")
        frame = custom_numeric(model, f"rangeframe_{name}")
        if data is None or frame is None or data.size != 6 or frame.size != 18:
            raise UserError(f"model of {skeleton.name!r}: malformed range data for joint {name}")
        box = data.reshape(3, 2) * _DEG
        # The file holds P and Q at NUM_DIGITS digits: back to exact rotations, so that
        # coordinates and their inverse map stay inverse to machine precision.
        P, Q = Rotation.from_matrix(frame.reshape(2, 3, 3)).as_matrix()
        out[name] = JointRange(
            name, j, kind_name, tuple(a in checked_axes for a in "xyz"), box[:, 0].copy(),
            box[:, 1].copy(), P, Q, ("", "", ""),
        )  # fmt: skip
    return out


def joint_ranges(skeleton: Skeleton) -> dict[str, JointRange]:
    """The per-DoF ranges of ``skeleton``'s model, by joint name (radians)."""
    return ranges_from_model(load_model(skeleton), skeleton)
