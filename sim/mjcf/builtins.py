"""The committed model files of the built-in skeletons, built from the real data
(``hmrsim sim build-models``)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from forecast import skeleton as skeletons
from forecast.fileio import write_atomic
from sim import reference as references
from sim.mjcf.ranges import marginal_ranges
from sim.mjcf.writer import build, compile_xml


def reference_label(ref: references.Reference) -> str:
    """A path-free description of a reference (the committed files must not depend on where
    the data folder is)."""
    names = sorted(Path(m.source.split(" (")[0]).name for m in ref.motions)
    shown = ", ".join(names[:3]) + (", ..." if len(names) > 3 else "")
    return f"{ref.source}, {ref.num_frames} frames ({shown})"


def build_builtin(name: str, data_dir: str | Path) -> str:
    """The committed model text of built-in skeleton ``name`` from the data in ``data_dir``."""
    sk = skeletons.get(name)
    ref = references.builtin_reference(name, data_dir, "train")
    motions = [references._on_skeleton(m, sk) for m in ref.motions]
    label = reference_label(ref)
    ranges = None
    marginals = references.h36m_marginal_rotations(data_dir) if name == "h36m" else None
    if marginals is not None:
        source = f"H3.6M training subjects' marginals ({len(marginals)} samples a joint)"
        ranges = marginal_ranges(sk, marginals, source)
        label += f"; ranges: {source}"
    return build(sk, motions, reference_label=label, ranges=ranges)


def build_models(
    out_dir: str | Path, data_dir: str | Path, names: Sequence[str] = skeletons.BUILTINS
) -> list[Path]:
    """Write ``<out_dir>/<name>.xml`` for the built-in skeletons (atomically)."""
    out = []
    for name in names:
        xml = build_builtin(name, data_dir)
        compile_xml(xml, name)
        out.append(write_atomic(Path(out_dir) / f"{name}.xml", xml.encode()))
    return out
