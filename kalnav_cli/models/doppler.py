"""Doppler ground-speed radar (seed 7.2, 8.3.2; SPEC 6.2).

The beam is slanted down by ``slant`` from body forward, so the radar reads ``v cos(slant)``;
the reading is converted to ``z = v_dop / cos(slant)``. Then as the encoder: ``h(x) = v``,
``H = e_v``, ``sigma = max(sigma_min, SF |z|)`` on the converted speed.

Calibration (``scale_error`` k): the converted speed is ``(1 + k) v`` and is corrected to
``z / (1 + k)``; the sigma is taken on the corrected speed.
"""

import math

import numpy as np

from kalnav_cli.models import encoder

SIGMA_MIN, SCALE_FACTOR, COS_SLANT, SCALE_ERROR = range(4)

noise_sigma = encoder.noise_sigma
predict = encoder.predict
jacobian = encoder.jacobian


def from_config(params, wheelbase_m):
    """Parameters from ``sigma_min_mps``, ``scale_factor``, ``slant_deg`` and ``scale_error``
    (absent: 0, no correction)."""
    cos_slant = math.cos(math.radians(params["slant_deg"]))
    return np.array([params["sigma_min_mps"], params["scale_factor"], cos_slant, params.get("scale_error", 0.0)],
                    dtype=float)


def convert(values, params):
    """``z = v_dop / cos(slant)`` (m/s along body y), shape (n, 3)."""
    return values / params[COS_SLANT]


def correct(values, params):
    """Calibrated speed ``v = z / (1 + scale_error)`` (m/s), shape (n, 3)."""
    return values / (1.0 + params[SCALE_ERROR])
