"""Wheel encoder forward speed (seed 7.1, 8.3.1; SPEC 6.1).

``z = v_enc``; ``h(x) = v``; ``H = e_v``; ``sigma = max(sigma_min, SF |z|)``. The floor
``sigma_min`` is not in the seed (E14): without it R = 0 at standstill.

Calibration (``scale_error`` k, from ``kalnav calibrate``): the encoder reads ``(1 + k) v``, so
a reading is corrected to ``z / (1 + k)`` before the filter sees it, and its sigma is taken on
the corrected speed.
"""

import numpy as np

from kalnav_cli.core.jit import jit
from kalnav_cli.core.state import V

SIGMA_MIN, SCALE_FACTOR, SCALE_ERROR = range(3)


def from_config(params, wheelbase_m):
    """Parameter vector from the config keys ``sigma_min_mps``, ``scale_factor`` and
    ``scale_error`` (absent: 0, no correction)."""
    return np.array([params["sigma_min_mps"], params["scale_factor"], params.get("scale_error", 0.0)], dtype=float)


def convert(values, params):
    """Readings (m/s) are already forward speed; returned unchanged, shape (n, 3)."""
    return values


def correct(values, params):
    """Calibrated speed ``v = z / (1 + scale_error)`` (m/s), shape (n, 3)."""
    return values / (1.0 + params[SCALE_ERROR])


def noise_sigma(z, params, component):
    """``sigma = max(sigma_min, SF |z|)`` (m/s), elementwise over ``z``."""
    return np.maximum(params[SIGMA_MIN], params[SCALE_FACTOR] * np.abs(z))


@jit
def predict(x, params, component):
    """``h(x) = v`` (m/s)."""
    return x[V]


@jit
def jacobian(x, params, component, H):
    """``H = e_v``; fills ``H``, shape (8,)."""
    H[:] = 0.0
    H[V] = 1.0

