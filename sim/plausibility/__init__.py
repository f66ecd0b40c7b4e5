"""Physical plausibility and naturalness of a rollout, scored against real motion of the skeleton.

Definitions (units, formulas, sources) are in ``docs/plausibility.md``; the version string
:data:`DEFINITIONS_VERSION` goes into every report. In short, on the predicted frames of a
rollout driven through the skeleton's MuJoCo model (:mod:`sim.drive`):

=====================  ======================================================================
``joint_limits``       per-DoF range excess of every moving joint (:mod:`sim.mjcf` ranges)
``self_penetration``   depth of MuJoCo contacts between the body's own geoms
``smoothness``         jerk of root-relative joint positions / the reference motion's, or the
                       observed frames' where they are noisier (a tracker's jitter)
``discontinuity``      jump in velocity at the first forecast frame / the observed step (or the
                       observed frames' own second difference, their noise floor)
``freezing``           share of the forecast after which motion energy stays below 5 % of the
                       observed motion's and below a tenth of real motion's stillest
                       ("converges to a motionless state")
``bone_length``        how far position-space forecasts' bones move from their observed lengths
``spectrum``           power-spectrum KL divergence to the reference (``forecast.metrics``)
``ground_*``           with a root trajectory (humans): penetration, floating, foot skating,
``root_force``         and MuJoCo inverse-dynamics root force / body weight (contacts off)
=====================  ======================================================================

Each metric's reference value is measured on real motion of the same skeleton (the training
split, or ``--reference``), on windows of 1 s observed + 2 s predicted: ``ok`` is its 99th
percentile there (contacts and the floor get per-pair and per-floor allowances first). A metric
beyond ``ok`` is penalised, ``e = excess / scale`` (``log2`` of the ratio for ratio metrics),
and its factor is ``s = 1 / (1 + e)``; the naturalness score is ``100 * prod(s)`` over the
metrics that apply. Per-second timelines score each second of the forecast the same way, against
real motion's one-second blocks. Reference statistics are cached on disk (``$HMRSIM_CACHE``,
else ``$XDG_CACHE_HOME/hmrsim``, else ``~/.cache/hmrsim``), keyed by the definitions version,
the model and the reference files.

Modules, one job each: :mod:`.definitions` (version, thresholds, the :class:`Term` records),
:mod:`.context` (the model), :mod:`.series` (the per-frame pass), :mod:`.terms` (one metric
function per term, :data:`METRICS`), :mod:`.calibration`
(reference statistics, allowances, caches, shipped statistics) and :mod:`.scoring` (the score,
the timeline, the report).
"""

from __future__ import annotations

from sim.plausibility.calibration import (
    _STATS,
    SHIPPED_REFERENCES,
    ReferenceStats,
    build_shipped_references,
    reference_stats,
    resolve_reference,
    shipped_stats,
)  # fmt: skip
from sim.plausibility.context import Context, context
from sim.plausibility.definitions import (
    DEFINITIONS_VERSION,
    OK_PERCENTILE,
    TERMS,
    WINDOW_OBSERVED_S,
    WINDOW_PREDICTED_S,
    WINDOW_STRIDE_S,
    Term,
)  # fmt: skip
from sim.plausibility.scoring import score, score_terms, term_factor, versus_ground_truth
from sim.plausibility.series import Contacts, Series, _velocities, frame_series
from sim.plausibility.terms import METRICS, Evaluation, evaluate
from sim.report import Report

__all__ = [
    "DEFINITIONS_VERSION", "METRICS", "OK_PERCENTILE", "SHIPPED_REFERENCES", "TERMS", "Term",
    "WINDOW_OBSERVED_S", "WINDOW_PREDICTED_S", "WINDOW_STRIDE_S", "Contacts", "Context",
    "Evaluation", "ReferenceStats", "Report", "Series", "_STATS", "_velocities",
    "build_shipped_references", "context", "evaluate", "frame_series", "reference_stats",
    "resolve_reference", "score", "score_terms", "shipped_stats", "term_factor",
    "versus_ground_truth",
]  # fmt: skip
