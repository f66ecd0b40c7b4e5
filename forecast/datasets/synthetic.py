"""Seeded procedural motion: human, fish and mouse data that need no download.

The embedded default for tests, the demo and smoke runs. Every sequence is a pure function of
its seed (``numpy.random.default_rng((dataset id, seed))``), so the data are the same on every
machine; the training split uses seeds ``0 .. n - 1`` and the test split seeds ``1000 ..``, so
the two never share a sequence. All smooth random signals are band-limited noise (white noise
low-passed in the frequency domain, scaled to unit standard deviation).

``synthetic-human`` (exp-maps on the built-in ``h36m`` skeleton, 25 fps, mm): walking. The
    speed wanders between 0.5 and 1.8 m/s; cadence follows it (0.6 + 0.45 v gait cycles per
    second) and so do the joint amplitudes; the heading turns at a wandering rate (up to about
    30 deg/s). Each leg follows a gait cycle half a cycle from the other: hip flexion
    sinusoidal, knee flexion peaking at about 55 deg in swing and 7 deg in stance (at 1.2 m/s),
    ankle and toe rolls; the pelvis rotates, tilts and drops with the stride, the trunk
    counter-rotates and leans with speed, the arms hang and swing against the opposite leg with
    a bent elbow, the head looks around. The ``h36m`` skeleton was chosen over ``cmu`` because
    it is the paper's human skeleton and its 0-DoF joints stay at rest exactly as in H3.6M.
``synthetic-fish`` (positions on the built-in ``fish`` chain, 50 fps): swimming in bouts and
    glides. A bout (0.3-1.2 s) drives a body wave travelling from head to tail at 2-4 Hz with
    one wavelength per body, its amplitude growing towards the tail; a glide (0.3-2 s) lets it
    decay (time constant 0.25 s). Bouts may start with a turn of up to 90 deg, shown as a
    C-bend; speed follows the thrust of the wave with drag (time constant 0.5 s); the body
    pitches slowly, so the path is 3-D.
``synthetic-mouse`` (positions on the built-in ``mouse`` chain, 25 fps, mm): locomotion. Bouts
    of walking (1-4 s, 50-150 mm/s, wandering heading), pauses (0.5-2 s, sometimes turning on
    the spot) and rearing (0.8-2.5 s: the head end pitches up by up to 63 deg while the hind end
    stays on the ground); the body bends into turns and bobs with the stride.

Test protocol ``paper`` mirrors the real datasets': 8 windows per test sequence at the
1-based first-observed frames 1, 201, ..., 1401 (human, fish: 50 -> 100) or 1, 243, 374, 499,
624, 749, 878, 1003 (mouse: 50 -> 75); ``all``: every valid start.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from forecast import skeleton as skeletons
from forecast.datasets.base import Dataset, Protocol, Split, WindowSet, make_window
from forecast.errors import UserError
from forecast.motion import Motion
from forecast.skeleton import Skeleton

TEST_SEED0 = 1000
_FISH_STARTS = tuple(range(1, 1402, 200))
_MOUSE_STARTS = (1, 243, 374, 499, 624, 749, 878, 1003)


def band_noise(rng: np.random.Generator, n: int, fps: float, timescale: float) -> np.ndarray:
    """``(n,)`` smooth noise of unit std whose variations last about ``timescale`` seconds."""
    m = 2 * n + 64  # pad so the circular filter does not tie the end to the start
    white = rng.standard_normal(m)
    freq = np.fft.rfftfreq(m, d=1.0 / fps)
    gain = np.exp(-0.5 * (freq * timescale) ** 2)
    out = np.fft.irfft(np.fft.rfft(white) * gain, n=m)[:n]
    return out / max(float(out.std()), 1e-12)


def _states(rng: np.random.Generator, n: int, fps: float, table) -> np.ndarray:
    """Integer state per frame: a run of states, each drawn with the table's weights and
    lasting a uniform time in its ``(low, high)`` seconds. ``table``: ``[(weight, low, high)]``."""
    weights = np.array([w for w, _, _ in table], dtype=float)
    out = np.empty(n, dtype=np.int64)
    t = 0
    state = int(rng.choice(len(table), p=weights / weights.sum()))
    while t < n:
        lo, hi = table[state][1:]
        length = max(1, int(round(rng.uniform(lo, hi) * fps)))
        out[t : t + length] = state
        t += length
        p = weights.copy()
        p[state] = 0.0  # a new state each time, so every run has its drawn duration
        state = int(rng.choice(len(table), p=p / p.sum()))
    return out


def _lowpass(x: np.ndarray, fps: float, tau: float) -> np.ndarray:
    """First-order smoothing with time constant ``tau`` seconds (causal, along axis 0)."""
    a = 1.0 - np.exp(-1.0 / (fps * tau))
    out = np.empty_like(x, dtype=np.float64)
    acc = x[0].astype(np.float64)
    for i in range(len(x)):
        acc = acc + a * (x[i] - acc)
        out[i] = acc
    return out


def _axis_rotation(angles: np.ndarray, axis: int) -> np.ndarray:
    """``(n, 3, 3)`` rotations by ``angles`` about the coordinate axis ``axis``."""
    rotvec = np.zeros((len(angles), 3))
    rotvec[:, axis] = angles
    return Rotation.from_rotvec(rotvec).as_matrix()


def _rx(a: np.ndarray) -> np.ndarray:
    return _axis_rotation(a, 0)


def _ry(a: np.ndarray) -> np.ndarray:
    return _axis_rotation(a, 1)


def _rz(a: np.ndarray) -> np.ndarray:
    return _axis_rotation(a, 2)


# ---------------------------------------------------------------------- human


def human_walk(seed: int, frames: int, fps: float = 25.0) -> np.ndarray:
    """``(frames, 99)`` exp-map frames of a walk on the ``h36m`` skeleton (module docstring)."""
    rng = np.random.default_rng((1, seed))
    n, dt = frames, 1.0 / fps
    v = np.clip(1.15 + 0.35 * band_noise(rng, n, fps, 4.0), 0.5, 1.8)  # m/s
    cadence = 0.6 + 0.45 * v  # gait cycles per second
    phi = 2 * np.pi * np.cumsum(cadence) * dt + rng.uniform(0, 2 * np.pi)
    turn = 0.35 * band_noise(rng, n, fps, 3.0)  # rad/s
    psi = np.cumsum(turn) * dt + rng.uniform(-np.pi, np.pi)
    a = np.clip(v / 1.2, 0.4, 1.3)
    look = 0.25 * band_noise(rng, n, fps, 2.5)
    root = np.zeros((n, 3))
    root[:, 0] = 1000.0 * np.cumsum(v * np.sin(psi)) * dt + rng.uniform(-500, 500)
    root[:, 2] = 1000.0 * np.cumsum(v * np.cos(psi)) * dt + rng.uniform(-500, 500)
    root[:, 1] = 960.0 + 15.0 * np.cos(2 * phi) - 25.0 * (v - 1.0)

    sk = skeletons.get("h36m")
    J = sk.num_joints
    G = np.tile(np.eye(3), (n, J, 1, 1))
    G[:, 0] = (
        _ry(psi + 0.08 * a * np.sin(phi))
        @ _rx(0.05 * a + 0.02 * np.sin(2 * phi))
        @ _rz(0.04 * a * np.sin(phi))
    )

    def leg(hip: int, phase: np.ndarray, side: float) -> None:
        flex = a * (0.38 * np.sin(phase) + 0.05)
        knee = a * (0.12 + 0.85 * ((1 + np.cos(phase)) / 2) ** 3)
        ankle = a * 0.12 * np.sin(phase + 0.5)
        toe = 0.25 * a * np.clip(-np.sin(phase + 0.3), 0, None)
        G[:, hip] = G[:, 0] @ _rx(-flex) @ _rz(side * 0.03 * np.ones(n))
        G[:, hip + 1] = G[:, hip] @ _rx(knee)
        G[:, hip + 2] = G[:, hip + 1] @ _rx(-ankle)
        G[:, hip + 3] = G[:, hip + 2] @ _rx(toe)

    leg(1, phi, -1.0)  # right leg
    leg(6, phi + np.pi, 1.0)  # left leg
    G[:, 11] = G[:, 0] @ _ry(-0.1 * a * np.sin(phi)) @ _rx(0.06 * a)
    G[:, 12] = G[:, 11] @ _ry(-0.05 * a * np.sin(phi))
    G[:, 13] = G[:, 12] @ _rx(-0.05 * np.ones(n))
    G[:, 14] = G[:, 13] @ _ry(look) @ _rx(0.05 * band_noise(rng, n, fps, 2.0))

    def arm(clavicle: int, side: float, swing: np.ndarray) -> None:
        # Rest: H3.6M arm bones point up (+y); the clavicle turns a quarter outwards, the upper
        # arm hangs (half a turn), abducted a little so it clears the trunk.
        G[:, clavicle] = G[:, 12] @ _rz(-side * np.pi / 2 * np.ones(n))
        G[:, clavicle + 1] = (
            G[:, 12] @ _rx(-swing) @ _rz(side * 0.12 * np.ones(n)) @ _rz(np.pi * np.ones(n))
        )
        G[:, clavicle + 2] = G[:, clavicle + 1] @ _rx(0.3 + 0.2 * a * (1 - np.sin(swing)))
        G[:, clavicle + 3] = G[:, clavicle + 2]

    arm(16, 1.0, 0.35 * a * np.sin(phi))  # left arm swings with the right leg
    arm(24, -1.0, 0.35 * a * np.sin(phi + np.pi))

    r = np.zeros((n, J, 3))
    r[:, 0] = -Rotation.from_matrix(G[:, 0]).as_rotvec()
    moving = [j for j in range(1, J) if sk.dof[j] > 0]
    for j in moving:
        local = np.swapaxes(G[:, sk.parents[j]], -1, -2) @ G[:, j]
        r[:, j] = -Rotation.from_matrix(local).as_rotvec()
    return np.concatenate([root, r.reshape(n, -1)], axis=1)


# ---------------------------------------------------------------------- fish


def fish_swim(seed: int, frames: int, fps: float = 50.0) -> np.ndarray:
    """``(frames, 21, 3)`` joint positions of a swimming fish (module docstring)."""
    rng = np.random.default_rng((2, seed))
    sk = skeletons.get("fish")
    n, dt = frames, 1.0 / fps
    bones = sk.num_joints - 1
    lengths = sk.lengths[1:]
    body = float(lengths.sum())
    state = _states(rng, n, fps, [(1.0, 0.3, 1.2), (1.0, 0.3, 2.0)])  # 0 bout, 1 glide
    onset = np.flatnonzero(np.diff(np.r_[1, state]) == -1)
    amp_target = np.zeros(n)
    freq = np.full(n, 3.0)
    turn_rate = np.zeros(n)
    for s in onset:  # each bout draws its own strength and beat frequency, and maybe a turn
        e = s + int(np.argmax(state[s:] != 0)) if np.any(state[s:] != 0) else n
        amp_target[s:e] = rng.uniform(0.22, 0.4)
        freq[s:e] = rng.uniform(2.0, 4.0)
        turn_len = max(1, int(0.2 * fps))
        turn_rate[s : s + turn_len] = rng.uniform(-np.pi / 2, np.pi / 2) / (turn_len * dt)
    amp = np.empty(n)
    acc = 0.0
    rise, decay = 1 - np.exp(-dt / 0.1), 1 - np.exp(-dt / 0.25)
    for i in range(n):
        acc += (rise if amp_target[i] > acc else decay) * (amp_target[i] - acc)
        amp[i] = acc
    theta = 2 * np.pi * np.cumsum(freq) * dt
    wander = 0.1 * band_noise(rng, n, fps, 2.0)
    psi = np.cumsum(turn_rate + wander) * dt + rng.uniform(-np.pi, np.pi)
    # Speed in body lengths per second: thrust ~ amplitude x beat frequency, linear drag with a
    # 0.5 s time constant (a steady 0.3 rad, 3 Hz bout settles near 0.6 body lengths / s).
    speed = np.empty(n)
    u = 0.2
    for i in range(n):
        u += dt * (4.0 * amp[i] * freq[i] / 3.0 - u / 0.5)
        speed[i] = u
    pitch = 0.15 * band_noise(rng, n, fps, 3.0)
    idx = np.arange(bones)
    # Bend of each bone relative to the one before it. The envelope grows from head to tail and
    # the 6 / bones share makes the summed bend swing the tail's heading by about 3 amp
    # (40-70 deg), whatever the number of bones; the wave travels one body length per cycle.
    share = 6.0 / bones
    envelope = 0.25 + 0.75 * (idx / (bones - 1)) ** 1.5
    wave = share * amp[:, None] * envelope * np.sin(theta[:, None] - 2 * np.pi * idx / bones)
    # A turn bends the whole body into it (a C-start), in proportion to the turn rate.
    cbend = share * 0.02 * np.clip(turn_rate, -8, 8)[:, None] * np.ones(bones)
    bend = wave + cbend
    yaw = psi[:, None] + np.pi + np.cumsum(bend, axis=1)
    elev = -pitch[:, None] + 0.03 * np.sin(theta[:, None] * 0.5 - idx)
    direction = np.stack(
        [np.cos(elev) * np.cos(yaw), np.cos(elev) * np.sin(yaw), np.sin(elev)], axis=-1
    )
    head = np.zeros((n, 3))
    head_step = body * speed * dt
    head[:, 0] = np.cumsum(head_step * np.cos(psi) * np.cos(pitch))
    head[:, 1] = np.cumsum(head_step * np.sin(psi) * np.cos(pitch))
    head[:, 2] = np.cumsum(head_step * np.sin(pitch))
    steps = direction * lengths[None, :, None]
    return np.concatenate([head[:, None], head[:, None] + np.cumsum(steps, axis=1)], axis=1)


# ---------------------------------------------------------------------- mouse


def mouse_move(seed: int, frames: int, fps: float = 25.0) -> np.ndarray:
    """``(frames, 5, 3)`` joint positions of a moving mouse, head first (module docstring)."""
    rng = np.random.default_rng((3, seed))
    sk = skeletons.get("mouse")
    n, dt = frames, 1.0 / fps
    lengths = sk.lengths[1:]
    state = _states(rng, n, fps, [(2.0, 1.0, 4.0), (1.0, 0.5, 2.0), (1.0, 0.8, 2.5)])
    walking, rearing = state == 0, state == 2
    target_speed = np.zeros(n)
    spin = np.zeros(n)
    for s in np.flatnonzero(np.diff(np.r_[-1, state]) != 0):
        e = s + int(np.argmax(state[s:] != state[s])) if np.any(state[s:] != state[s]) else n
        if state[s] == 0:
            target_speed[s:e] = rng.uniform(50.0, 150.0)
        elif state[s] == 1 and rng.random() < 0.5:
            spin[s:e] = rng.uniform(-2.0, 2.0)  # turning on the spot, rad/s
    speed = _lowpass(target_speed, fps, 0.2)
    wander = 1.5 * band_noise(rng, n, fps, 1.0) * walking
    omega = _lowpass(wander + spin, fps, 0.15)
    psi = np.cumsum(omega) * dt + rng.uniform(-np.pi, np.pi)
    rear = _lowpass(rearing.astype(float), fps, 0.3)
    stride = 2 * np.pi * np.cumsum(2.0 + speed / 40.0) * dt
    bob = 0.06 * np.sin(stride) * np.clip(speed / 100.0, 0, 1)
    pitch = rear[:, None] * np.array([1.1, 0.8, 0.35, 0.0]) + bob[:, None] * np.array(
        [1.0, 0.5, 0.2, 0.0]
    )
    bend = np.clip(0.45 * omega, -0.9, 0.9)[:, None] * np.array([0.0, 0.5, 1.0, 1.4])
    yaw = psi[:, None] + np.pi - bend
    direction = np.stack(
        [np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), -np.sin(pitch)], axis=-1
    )
    head = np.zeros((n, 3))
    head[:, 0] = np.cumsum(speed * np.cos(psi)) * dt
    head[:, 1] = np.cumsum(speed * np.sin(psi)) * dt
    pos = np.concatenate(
        [head[:, None], head[:, None] + np.cumsum(direction * lengths[None, :, None], axis=1)],
        axis=1,
    )
    pos[:, :, 2] += 4.0 - pos[:, -1:, 2]  # the hind end stays on the ground, 4 mm up
    return pos


# ---------------------------------------------------------------------- datasets


@lru_cache(maxsize=64)
def _generate(kind: str, seed: int, frames: int) -> np.ndarray:
    # Cached: tests, training and the demo ask for the same seeds again and again.
    data = {"human": human_walk, "fish": fish_swim, "mouse": mouse_move}[kind](seed, frames)
    data.setflags(write=False)
    return data


def _protocols(predicted: int, starts: tuple[int, ...]) -> dict[str, Protocol]:
    listed = ", ".join(map(str, starts[:3])) + ", ..., " + str(starts[-1])
    return {
        "paper": Protocol(
            "paper", f"8 windows per test sequence at frames {listed}, 50 -> {predicted}", predicted
        ),  # fmt: skip
        "all": Protocol("all", "every valid start (stride 1)", predicted),
    }


class SyntheticDataset(Dataset):
    """Procedural motion; ``data_dir`` is ignored (module docstring)."""

    kind: str = ""
    skeleton_name: str = ""
    fps = 25.0  # the fish override it
    starts: tuple[int, ...] = _FISH_STARTS  # the paper protocol's window starts (1-based)
    predicted: int = 100  # the frames its windows score
    needs_data = False
    default_protocol = "paper"

    def __init_subclass__(cls, **kwargs: object) -> None:
        super().__init_subclass__(**kwargs)
        cls.protocols = _protocols(cls.predicted, cls.starts)

    def __init__(
        self,
        train_sequences: int = 4,
        train_frames: int = 3000,
        test_sequences: int = 2,
        test_frames: int | None = None,
    ) -> None:
        need = self.starts[-1] - 1 + 50 + self.protocols["paper"].predicted
        self.train_sequences = int(train_sequences)
        self.train_frames = int(train_frames)
        self.test_sequences = int(test_sequences)
        self.test_frames = int(test_frames) if test_frames is not None else need + 50
        if min(self.train_sequences, self.test_sequences) < 1 or self.train_frames < 2:
            raise UserError(f"{self.name}: at least one sequence per split and two frames")
        self.splits = {
            "train": f"{self.train_sequences} sequences of {self.train_frames} frames, seeds "
            f"0..{self.train_sequences - 1}",
            "test": f"{self.test_sequences} sequences of {self.test_frames} frames, seeds "
            f"{TEST_SEED0}..{TEST_SEED0 + self.test_sequences - 1}",
        }

    @property
    def skeleton(self) -> Skeleton:
        return skeletons.get(self.skeleton_name)

    def load_split(
        self, data_dir: str | Path | None, split: str, *, progress: bool | None = None
    ) -> Split:
        self.check_split(split)
        if split == "train":
            seeds, frames = range(self.train_sequences), self.train_frames
        else:
            seeds = range(TEST_SEED0, TEST_SEED0 + self.test_sequences)
            frames = self.test_frames
        out = Split([])
        for seed in seeds:
            data = _generate(self.kind, seed, frames).copy()  # the cached array stays pristine
            kind = {"expmap": data} if self.kind == "human" else {"positions": data}
            out.motions.append(
                Motion(
                    self.skeleton,
                    self.fps,
                    **kind,
                    source=f"{self.name}:seed={seed}",
                    name=f"seed{seed}",
                    meta={
                        "action": self.action,
                        "seed": seed,
                        "split": split,
                        "dataset": self.name,
                    },
                )  # fmt: skip
            )
        return out

    def _protocol_windows(self, ws: WindowSet, motions: list[Motion]) -> None:
        for m in motions:
            for s in self.starts:
                make_window(ws, self.action, m, s - 1 + 50, f"{m.name} window at frame {s}")


class SyntheticHuman(SyntheticDataset):
    name = "synthetic-human"
    description = "procedural walking (speed, cadence and heading vary) on the h36m skeleton"
    kind, skeleton_name, action = "human", "h36m", "walking"


class SyntheticFish(SyntheticDataset):
    name = "synthetic-fish"
    description = "procedural swimming (body wave in bouts and glides, turns) on the fish chain"
    fps = 50.0
    kind, skeleton_name, action = "fish", "fish", "swimming"


class SyntheticMouse(SyntheticDataset):
    name = "synthetic-mouse"
    description = "procedural locomotion (walks, pauses, turns, rearing) on the mouse chain"
    kind, skeleton_name, action = "mouse", "mouse", "locomotion"
    starts, predicted = _MOUSE_STARTS, 75
