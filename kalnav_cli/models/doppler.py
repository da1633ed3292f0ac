"""Doppler ground-speed radar (seed 7.2, 8.3.2; SPEC 6.2).

The beam is slanted down by ``slant`` from body forward, so the radar reads ``v cos(slant)``;
the reading is converted to ``z = v_dop / cos(slant)``. Then as the encoder, mounting offset
included: ``h(x) = v + wz l``, ``H = e_v + l e_wz``, ``sigma = max(sigma_min, SF |z|)`` on the
converted speed.

Calibration (``scale_error`` k): the converted speed is ``(1 + k) v`` and is corrected to
``z / (1 + k)``; the sigma is taken on the corrected speed.
"""

import math

import numpy as np

from kalnav_cli.models import encoder

#: Parameter slots: the encoder's four (its predict and jacobian are used), then the slant.
SIGMA_MIN, SCALE_FACTOR, SCALE_ERROR, LATERAL_OFFSET = (encoder.SIGMA_MIN, encoder.SCALE_FACTOR, encoder.SCALE_ERROR,
                                                     encoder.LATERAL_OFFSET)
COS_SLANT = 4

noise_sigma = encoder.noise_sigma
predict = encoder.predict
jacobian = encoder.jacobian


def from_config(params, wheelbase_m):
    """The encoder's parameters (``sigma_min_mps``, ``scale_factor``, ``scale_error``,
    ``lateral_offset_m``), then ``cos(slant_deg)``."""
    cos_slant = math.cos(math.radians(params["slant_deg"]))
    return np.append(encoder.from_config(params, wheelbase_m), cos_slant)


def convert(values, params):
    """``z = v_dop / cos(slant)`` (m/s along body y), shape (n, 3)."""
    return values / params[COS_SLANT]


def correct(values, params):
    """Calibrated speed ``v = z / (1 + scale_error)`` (m/s), shape (n, 3)."""
    return values / (1.0 + params[SCALE_ERROR])
