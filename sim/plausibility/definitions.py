"""Definitions of the plausibility score: its version, window shape, thresholds and the score
terms (docs/plausibility.md)."""

from __future__ import annotations

from dataclasses import dataclass

DEFINITIONS_VERSION = "hmrsim-plausibility-2"

# Window shape of the calibration (seconds): what a forecaster sees and what it predicts.
WINDOW_OBSERVED_S = 1.0
WINDOW_PREDICTED_S = 2.0
WINDOW_STRIDE_S = 1.0
# ok: the 99th percentile of real reference windows. Each window faces about ten terms, so at the
# 95th as many as two in five real windows were penalised somewhere (in-sample, more on new data).
OK_PERCENTILE = 99.0
# Freezing: motion energy (mean squared joint speed), smoothed over FREEZE_SMOOTH_S, below this
# fraction of the observed motion's and below FREEZE_STILL of real motion's 5th percentile, to
# the end. Real pauses keep sway and marker noise (CMU's stillest seconds sit at about half of
# that percentile); a forecast that has stopped falls far below a tenth of it.
FREEZE_FRACTION = 0.05
FREEZE_STILL = 0.1
FREEZE_SMOOTH_S = 0.25
SPEED_FLOOR = 0.1  # discontinuity denominator: at least 10 % of the reference's mean speed
# Contacts real motion makes (upper arm on the trunk, thighs together): each body pair may
# penetrate as deep as real reference motion does in all but PAIR_PERCENTILE % of its frames.
PAIR_PERCENTILE = 99.0
# The floor is estimated from the observed frames, so real motion dips below it (marker noise; a
# foot's capsules reach lower when it rolls from heel to toes): the depth below it that real
# predicted frames stay within 99 % of the time is allowed.
GROUND_PERCENTILE = 99.0
# Tracked input: its bones' mean length may move over a forecast by up to this multiple of the
# observed frames' mean bone-length drift (their tracking noise and body proportions) before
# it counts as a stretch; real tracks (fish S6, mouse S2) stay within twice it.
STRETCH_NOISE = 2.0
# Ground contact (PhysDiff-style penetrate / float / skate on the capsule body; the skating
# ratio of Karunratanakul et al. 2023): metres, converted with the model's unit.
FLOAT_TOLERANCE_M = 0.005
CONTACT_HEIGHT_M = 0.05
SKID_SPEED_M_S = 0.5  # 2.5 cm per frame at 20 fps
SKID_INTERVAL_S = 0.05  # ... measured over 1/20 s whatever the frame rate (less noise-bound)
SPECTRUM_MAX_BLOCKS = 128  # one-second blocks of reference motion the spectra compare with
CALIBRATION_SPECTRA = 64  # reference windows whose spectra (and timeline blocks) calibrate


@dataclass(frozen=True)
class Term:
    """One score term. The penalty is the excess of ``key``'s value over ok divided by
    ``scale`` (so an excess of one scale halves the factor); ``"log"`` terms measure the excess
    as log2(value / ok); a scale of None means "ok itself". ``floor`` keeps ok from being 0
    where real motion never shows the artefact (any trace would otherwise be infinitely bad)."""

    key: str  # the metric value the term scores
    scale: float | None
    kind: str  # "linear" or "log"
    floor: float


# bone_length: mocap keeps its bones exactly, so its floor is a tolerance, half a percent (a
# linear extrapolation of a nearly still pose stretches the bones by 0.5-1 % in 2 s).
TERMS = {
    "joint_limits": Term("frame_excess_deg", 10.0, "linear", 0.5),
    "self_penetration": Term("frame_depth_rel", 0.005, "linear", 1e-4),
    "smoothness": Term("jerk_ratio", 0.5, "log", 1.0),
    "discontinuity": Term("ratio", 1.0, "log", 0.05),
    "freezing": Term("frozen_fraction", 0.2, "linear", 0.0),
    "bone_length": Term("stretch", 0.02, "linear", 0.005),
    "spectrum": Term("kl", None, "linear", 1e-3),
    "ground_penetration": Term("mean_depth_rel", 0.005, "linear", 1e-4),
    "floating": Term("mean_height_rel", 0.02, "linear", 1e-3),
    "foot_skating": Term("ratio", 0.25, "linear", 0.01),
    "root_force": Term("excess_rate", 0.25, "linear", 0.01),
}
