"""Real reference motion for the simulator, and a re-target of CMU motion onto h36m.

The simulator needs real motion of a skeleton twice: to set the joint ranges of the generated
models (percentiles, :mod:`sim.mjcf`) and to calibrate the plausibility score
(:mod:`sim.plausibility`). Both go through :func:`builtin_reference` (a dataset's split, read by
the project's loaders, ``forecast.datasets.get(name).sequences(data_dir, split)``) or
:func:`load_reference` (a user's ``--reference`` file or folder).

With no H3.6M recordings at hand (they cannot be redistributed), :func:`cmu_as_h36m` re-targets
CMU motion onto the h36m skeleton through a fixed joint correspondence (rotations, twists
included, carried over; see its docstring). The h36m model's ranges and the h36m score are
calibrated on it, and every report that uses it says so.
"""

from __future__ import annotations

import hashlib
import os
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from forecast import poses
from forecast import skeleton as skeletons
from forecast.errors import DataError, UserError
from forecast.lie import minimal_rotation
from forecast.motion import Motion
from forecast.skeleton import Skeleton

SPLITS = ("train", "test")


class Reference:
    """Real motion of one skeleton, and a sentence saying what it is.

    The motions are read on first use (``loader``), so that statistics cached under the
    ``fingerprint`` (the files' names, sizes and modification times) need no reading at all."""

    def __init__(
        self,
        motions: tuple[Motion, ...] | None,
        source: str,
        location: str = "",
        *,
        loader: Callable[[], tuple[Motion, ...]] | None = None,
        fingerprint: str | None = None,
        retargeted: bool = False,
    ) -> None:
        if motions is None and loader is None:
            raise ValueError("a Reference needs motions or a loader")
        self._motions = tuple(motions) if motions is not None else None
        self._loader = loader
        self.source = source  # without file paths: it goes into committed model files
        self.location = location  # where it was read from
        self.fingerprint = fingerprint
        # Motion of another skeleton carried over: its joint rotations are not this skeleton's
        # own (rest poses differ), so they must not calibrate joint limits.
        self.retargeted = retargeted

    @property
    def motions(self) -> tuple[Motion, ...]:
        if self._motions is None:
            self._motions = tuple(self._loader())
            if not self._motions:
                raise UserError(f"no reference motion in {self.location or self.source}")
        return self._motions

    @property
    def num_frames(self) -> int:
        return sum(m.num_frames for m in self.motions)

    def on(self, skeleton: Skeleton) -> Reference:
        """The same reference with every motion carried onto ``skeleton`` (see
        :func:`_on_skeleton`), still read lazily."""
        parent = self
        return Reference(
            None, self.source, self.location,
            loader=lambda: tuple(_on_skeleton(m, skeleton) for m in parent.motions),
            fingerprint=self.fingerprint, retargeted=self.retargeted,
        )  # fmt: skip


def files_fingerprint(*paths: Path) -> str:
    """Names, sizes and modification times of the files under ``paths`` (for cache keys)."""
    entries = []
    for base in paths:
        base = Path(base)
        files = [base] if base.is_file() else sorted(p for p in base.rglob("*") if p.is_file())
        for f in files:
            st = f.stat()
            entries.append(f"{f.resolve()}:{st.st_size}:{st.st_mtime_ns}")
    return hashlib.sha1("\n".join(entries).encode()).hexdigest()


def default_data_dir() -> Path | None:
    """``$HMRSIM_DATA`` if set (the data never ships with the package)."""
    value = os.environ.get("HMRSIM_DATA")
    return Path(value) if value else None


def reference_motions(name: str, data_dir: str | Path, split: str = "train") -> list[Motion]:
    """Real motion of built-in skeleton ``name`` found in a data folder, through the project's
    loaders (``forecast.datasets.get(name).sequences(data_dir, split)``); empty if none."""
    from forecast import datasets

    if split not in SPLITS:
        raise UserError(f"unknown split {split!r}; expected one of {', '.join(SPLITS)}")
    data_dir = Path(data_dir)
    if not data_dir.is_dir():
        raise UserError(f"{data_dir}: no such data folder")
    try:
        with warnings.catch_warnings():
            # An incomplete split is fine for a reference; which files it used is reported.
            warnings.simplefilter("ignore", datasets.MissingDataWarning)
            return list(datasets.get(name).sequences(data_dir, split, progress=False))
    except DataError:
        return []


def _dataset_root(name: str, data_dir: Path) -> Path | None:
    from forecast import datasets

    try:
        return Path(datasets.get(name).root(data_dir))
    except (UserError, AttributeError):
        return None


def has_recordings(name: str, data_dir: str | Path) -> bool:
    """Whether ``data_dir`` holds the dataset of built-in skeleton ``name``."""
    return Path(data_dir).is_dir() and _dataset_root(name, Path(data_dir)) is not None


_LOADED: dict[tuple, tuple[Motion, ...]] = {}


def _cached_motions(name: str, data_dir: Path, split: str, fingerprint: str) -> tuple:
    """One process reads a split once (tests, benchmarks and the CLI ask for it repeatedly)."""
    key = (name, str(Path(data_dir).resolve()), split, fingerprint)
    if key not in _LOADED:
        _LOADED[key] = tuple(reference_motions(name, data_dir, split))
    return _LOADED[key]


def builtin_reference(name: str, data_dir: str | Path, split: str = "train") -> Reference:
    """Reference motion of a built-in skeleton: its own recordings, or for h36m without
    H3.6M files, CMU motion of the same split re-targeted (:func:`cmu_as_h36m`)."""
    if split not in SPLITS:
        raise UserError(f"unknown split {split!r}; expected one of {', '.join(SPLITS)}")
    data_dir = Path(data_dir)
    if not data_dir.is_dir():
        raise UserError(f"{data_dir}: no such data folder")
    root = _dataset_root(name, data_dir)
    if root is not None:
        fp = f"{name}:{split}:{files_fingerprint(root)}"
        return Reference(None, f"{name} {split} split", str(root),
                         loader=lambda: _cached_motions(name, data_dir, split, fp),
                         fingerprint=fp)  # fmt: skip
    if name == "h36m":
        cmu_root = _dataset_root("cmu", data_dir)
        if cmu_root is not None:
            fp = f"cmu-as-h36m:{split}:{files_fingerprint(cmu_root)}"

            def retarget() -> tuple[Motion, ...]:
                cmu = _cached_motions("cmu", data_dir, split, fp)
                return tuple(cmu_as_h36m(m) for m in cmu)

            return Reference(
                None,
                f"no H3.6M recordings: CMU {split} split re-targeted onto h36m",
                str(cmu_root),
                loader=retarget,
                fingerprint=fp,
                retargeted=True,
            )
    raise UserError(f"no {name} {split} recordings found in {data_dir} (see --data-dir)")


# ---------------------------------------------------------------------- reference files


def _on_skeleton(motion: Motion, skeleton: Skeleton) -> Motion:
    """The same motion on ``skeleton`` (a variant with other bone lengths: via positions)."""
    if motion.skeleton is skeleton:
        return motion
    if motion.skeleton.num_joints != skeleton.num_joints or (
        motion.skeleton.parents != skeleton.parents
    ):
        raise DataError(
            f"{motion.source}: reference motion is on a {motion.skeleton.num_joints}-joint "
            f"skeleton {motion.skeleton.name!r}, the rollout on {skeleton.num_joints}-joint "
            f"{skeleton.name!r}"
        )
    if motion.expmap is not None and np.array_equal(motion.skeleton.offsets, skeleton.offsets):
        return Motion(skeleton, motion.fps, expmap=motion.expmap, source=motion.source,
                      name=motion.name)  # fmt: skip
    return Motion(skeleton, motion.fps, positions=motion.joint_positions, source=motion.source,
                  name=motion.name)  # fmt: skip


def load_reference(path: str | Path, skeleton: Skeleton) -> Reference:
    """Reference motion from ``--reference``: a data folder (its training split, for built-in
    skeletons), any file ``forecast.datasets.load_path`` reads (``.bvh``, ``.amc``, the ``.npz``
    motion file, a ``.txt`` in the layout of the skeleton's dataset), or a Rollout file (its
    observed frames followed by its ground truth)."""
    from forecast import datasets
    from forecast import rollout as rollouts

    path = Path(path)
    name = skeleton.variant_of()
    if path.is_dir() and name is not None and not any(path.glob("*.bvh")):
        return builtin_reference(name, path, "train").on(skeleton)
    if not path.exists():
        raise UserError(f"{path}: no such reference file or folder")
    fp = f"file:{files_fingerprint(path)}"
    if path.suffix == ".npz":
        try:
            with np.load(path, allow_pickle=False) as f:
                is_rollout = "predicted" in f.files and "observed" in f.files
        except (OSError, ValueError, EOFError) as exc:
            raise DataError(f"{path}: not a readable .npz ({exc})") from None
        if is_rollout:
            r = rollouts.load(path)
            parts = [r.positions("observed")]
            if r.ground_truth is not None:
                parts.append(r.positions("ground_truth"))
            motion = Motion(skeleton, r.fps, positions=np.concatenate(parts), source=str(path))
            return Reference((motion,), "a rollout's observed frames + ground truth", str(path),
                             fingerprint=fp)  # fmt: skip
    dataset = name if path.suffix == ".txt" and name is not None else None
    motions = datasets.load_path(path, dataset)
    if not motions:
        raise DataError(f"{path}: no motion in it")
    return Reference(
        tuple(_on_skeleton(m, skeleton) for m in motions), f"{len(motions)} sequence(s) from "
        f"{path.name}", str(path), fingerprint=fp,
    )  # fmt: skip


def resample(motion: Motion, fps: float) -> Motion:
    """``motion`` at another frame rate: local rotations interpolated along the shortest arc
    (exp-map recordings), joint positions linearly (tracks)."""
    if abs(motion.fps - fps) < 1e-9:
        return motion
    T = motion.num_frames
    t = np.arange(0.0, (T - 1) / motion.fps + 1e-12, 1.0 / fps) * motion.fps
    i = np.minimum(np.floor(t).astype(int), T - 2)
    f = (t - i)[:, None]
    if motion.expmap is None:
        x = motion.positions
        out = x[i] * (1 - f[..., None]) + x[i + 1] * f[..., None]
        return Motion(motion.skeleton, fps, positions=out, source=motion.source, name=motion.name)
    J = motion.skeleton.num_joints
    e = motion.expmap
    root = e[i, :3] * (1 - f) + e[i + 1, :3] * f
    r0 = Rotation.from_rotvec(e[i, 3:].reshape(-1, 3))
    r1 = Rotation.from_rotvec(e[i + 1, 3:].reshape(-1, 3))
    step = (r0.inv() * r1).as_rotvec() * np.repeat(f, J, axis=0)
    rot = (r0 * Rotation.from_rotvec(step)).as_rotvec().reshape(len(t), 3 * J)
    return Motion(motion.skeleton, fps, expmap=np.concatenate([root, rot], axis=1),
                  source=motion.source, name=motion.name)  # fmt: skip


# ---------------------------------------------------------------------- CMU -> h36m

# Each moving h36m joint takes the global rotation of one CMU joint; a CMU segment that h36m
# merges (upper back + thorax, lower + upper neck, wrist + hand) is represented by the last one.
H36M_FROM_CMU = {
    "Hips": "root",
    "RightUpLeg": "rfemur", "RightLeg": "rtibia", "RightFoot": "rfoot", "RightToeBase": "rtoes",
    "LeftUpLeg": "lfemur", "LeftLeg": "ltibia", "LeftFoot": "lfoot", "LeftToeBase": "ltoes",
    "Spine": "lowerback", "Spine1": "thorax", "Neck": "upperneck", "Head": "head",
    "LeftShoulder": "lclavicle", "LeftArm": "lhumerus", "LeftForeArm": "lradius",
    "LeftHand": "lhand",
    "RightShoulder": "rclavicle", "RightArm": "rhumerus", "RightForeArm": "rradius",
    "RightHand": "rhand",
}  # fmt: skip
# The CMU joints each h36m joint stands for (for summing their anatomical limits).
H36M_CMU_GROUPS = {
    "Spine1": ("upperback", "thorax"),
    "Neck": ("lowerneck", "upperneck"),
    "LeftHand": ("lwrist", "lhand"),
    "RightHand": ("rwrist", "rhand"),
}


def _rest_direction(skeleton: Skeleton, j: int) -> np.ndarray:
    """World direction, at rest, of the bone that joint ``j``'s rotation turns (its frame's x)."""
    return skeleton.align[j] @ np.array([1.0, 0.0, 0.0])


def h36m_alignment() -> dict[str, np.ndarray]:
    """``T_j`` for each mapped h36m joint: the least rotation taking the h36m rest direction of
    its bone onto the CMU rest direction of the corresponding bone (identity at the root).

    Both skeletons use world-aligned rest frames with x to the subject's left, y up, z forward
    (their exp-maps are local rotations in those frames), so the only difference is the rest
    pose: h36m rests with the arms straight up and the femurs vertical, CMU in a T-pose with
    femurs 20 degrees in. The least rotation assumes no twist between the two rest poses, which
    cannot be checked without H3.6M recordings."""
    h, c = skeletons.get("h36m"), skeletons.get("cmu")
    out = {}
    for hname, cname in H36M_FROM_CMU.items():
        j, k = h.joint_index(hname), c.joint_index(cname)
        if j == 0:
            out[hname] = np.eye(3)
        else:
            out[hname] = minimal_rotation(_rest_direction(h, j), _rest_direction(c, k))
    return out


def _global_rotations(local: np.ndarray, parents: tuple[int, ...]) -> np.ndarray:
    G = np.empty_like(local)
    G[:, 0] = local[:, 0]
    for j in range(1, len(parents)):
        G[:, j] = G[:, parents[j]] @ local[:, j]
    return G


def _leg_length(skeleton: Skeleton, hip: str, ankle: str) -> float:
    j, k = skeleton.joint_index(hip), skeleton.joint_index(ankle)
    total = 0.0
    while k != j:
        total += skeleton.lengths[k]
        k = skeleton.parents[k]
    return total


def cmu_as_h36m(motion: Motion) -> Motion:
    """A CMU exp-map motion re-targeted onto the h36m skeleton, as h36m exp-map frames.

    With ``G`` the global (world) rotations of a pose and ``T_j`` from :func:`h36m_alignment`,
    each mapped h36m joint gets ``G^h_j = G^c_{c(j)} T_j`` (its bone points where the CMU bone
    points, twist included); unmapped h36m joints (sites, thumbs) keep their rest rotation
    relative to the parent. Local rotations are ``G_parent^T G_j``. The root position is scaled
    by the ratio of the two skeletons' leg lengths so the hips stay at standing height."""
    h, c = skeletons.get("h36m"), skeletons.get("cmu")
    if motion.skeleton.name != "cmu" or motion.expmap is None:
        raise UserError("cmu_as_h36m needs a CMU exp-map motion")
    T = motion.num_frames
    r = motion.expmap[:, 3:].reshape(T, c.num_joints, 3)
    Lc = Rotation.from_rotvec(-r.reshape(-1, 3)).as_matrix().reshape(T, c.num_joints, 3, 3)
    Gc = _global_rotations(Lc, c.parents)
    align = h36m_alignment()
    Gh = np.empty((T, h.num_joints, 3, 3))
    for j, name in enumerate(h.joint_names):
        if name in H36M_FROM_CMU:
            Gh[:, j] = Gc[:, c.joint_index(H36M_FROM_CMU[name])] @ align[name]
        else:
            Gh[:, j] = Gh[:, h.parents[j]]
    Lh = np.empty_like(Gh)
    Lh[:, 0] = Gh[:, 0]
    parents = np.array(h.parents[1:])
    Lh[:, 1:] = np.swapaxes(Gh[:, parents], -1, -2) @ Gh[:, 1:]
    rh = -Rotation.from_matrix(Lh.reshape(-1, 3, 3)).as_rotvec().reshape(T, h.num_joints, 3)
    scale = _leg_length(h, "LeftUpLeg", "LeftFoot") / _leg_length(c, "lfemur", "lfoot")
    root = motion.expmap[:, :3] * scale
    frames = np.concatenate([root, rh.reshape(T, -1)], axis=1)
    return Motion(h, motion.fps, expmap=frames, source=f"{motion.source} (re-targeted)",
                  name=f"{motion.name}_as_h36m")  # fmt: skip


# Per-joint marginal samples of real H3.6M local rotations (training subjects), shipped with the
# real-data folder: statistics, not motion (each joint's samples come from independent frames).
H36M_MARGINALS = Path("h36m_marginals") / "h36m_train_marginals.npz"


def h36m_marginal_rotations(data_dir: str | Path) -> np.ndarray | None:
    """``(N, J, 3, 3)`` relative bone-frame rotations (:class:`forecast.poses.Pose` convention) of
    the H3.6M marginal samples in ``data_dir``, or None where the file is absent. Row ``n`` is
    no pose: only each joint's column is a sample of real H3.6M, so use it joint by joint."""

    path = Path(data_dir) / H36M_MARGINALS
    if not path.is_file():
        return None
    sk = skeletons.get("h36m")
    try:
        with np.load(path, allow_pickle=False) as f:
            samples = np.asarray(f["expmap"], dtype=np.float64)
    except (OSError, ValueError, KeyError) as exc:
        raise DataError(f"{path}: not a readable marginals file ({exc})") from None
    if samples.ndim != 3 or samples.shape[1:] != (sk.num_joints, 3):
        raise DataError(
            f"{path}: expmap of shape {samples.shape}, expected (N, {sk.num_joints}, 3)"
        )
    frames = np.zeros((len(samples), 3 + 3 * sk.num_joints))
    frames[:, 3:] = samples.reshape(len(samples), -1)
    return poses.from_expmap(frames, sk).rotations


def neutral_expmap(skeleton: Skeleton) -> np.ndarray:
    """One exp-map frame of the anatomical neutral pose (T-pose) of a human built-in.

    CMU's zero pose is its T-pose; h36m's zero pose has the arms straight up, so its neutral is
    the CMU zero pose re-targeted."""
    cmu = skeletons.get("cmu")
    zero = np.zeros((1, 3 + 3 * cmu.num_joints))
    if skeleton.name == "cmu":
        return zero[0]
    if skeleton.name == "h36m":
        return cmu_as_h36m(Motion(cmu, 25.0, expmap=zero)).expmap[0]
    raise UserError(f"no neutral pose for skeleton {skeleton.name!r}")
