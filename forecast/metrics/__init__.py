"""Evaluation metrics: angle and joint errors, long-horizon spectral metrics (numpy, float64).

Every function validates its inputs (shape, finiteness) and raises ``ValueError`` naming the
argument and the problem. Shapes follow one convention:

* windows of forecasts: ``(W, T, D)`` (``W`` windows, ``T`` predicted frames, ``D`` channels);
  joint positions ``(W, T, J, 3)``;
* sets of sequences for spectral metrics: ``(N, T, D)`` (``N`` sequences, ``T`` frames, ``D``
  features).

Sources
-------
* Martinez, Black, Romero, "On human motion prediction using recurrent neural networks", CVPR 2017,
  code ``una-dinosauria/human-motion-prediction``: ``src/data_utils.py`` (``expmap2rotmat``,
  ``rotmat2euler``) and ``src/translate.py`` (srnn evaluation). These are numpy ports of the
  MATLAB code of Jain et al., "Structural-RNN", CVPR 2016 (``motionGenerationError.m``).
* Gopalakrishnan, Mali, Kifer, Giles, Ororbia, "A neural temporal model for human motion
  prediction", CVPR 2019, code ``cr7anand/neural_temporal_models``: ``metrics.py``
  (``compute_metrics``, NPSS).
* Hernandez, Gall, Moreno-Noguer, "Human motion prediction via spatio-temporal inpainting",
  ICCV 2019 (power-spectrum entropy and KL divergence), in the numpy form that Aksan et al. (3DV
  2021, ``eth-ait/motion-transformer``, ``metrics/distribution_metrics.py``) published from it.

The package is split by job: :mod:`~forecast.metrics.rotations` (exp-maps to rotations and
Euler angles), :mod:`~forecast.metrics.errors` (errors at the protocol's horizons),
:mod:`~forecast.metrics.spectra` (long-horizon spectral measures) and
:mod:`~forecast.metrics.checks` (the input checks they share).
"""

from forecast.metrics.checks import STD_THRESHOLD
from forecast.metrics.errors import (
    DEFAULT_HORIZONS_MS,
    euler_angle_error,
    horizon_indices,
    joint_error,
    lie_angle_error,
)
from forecast.metrics.rotations import (
    MARTINEZ_EPS,
    expmap_frames_to_euler,
    expmap_to_rotmat,
    rotmat_to_euler_srnn,
)
from forecast.metrics.spectra import (
    SPECTRUM_EPS,
    npss,
    per_second,
    power_spectrum,
    ps_entropy,
    ps_kl,
    ps_kl_symmetric,
    varying_channels,
    versus_ground_truth,
)

__all__ = [
    "DEFAULT_HORIZONS_MS",
    "MARTINEZ_EPS",
    "STD_THRESHOLD",
    "SPECTRUM_EPS",
    "expmap_to_rotmat",
    "rotmat_to_euler_srnn",
    "expmap_frames_to_euler",
    "euler_angle_error",
    "horizon_indices",
    "lie_angle_error",
    "joint_error",
    "varying_channels",
    "power_spectrum",
    "npss",
    "ps_entropy",
    "ps_kl",
    "ps_kl_symmetric",
    "per_second",
    "versus_ground_truth",
]
