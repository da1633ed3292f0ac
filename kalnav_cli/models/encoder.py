"""Wheel encoder forward speed (seed 7.1, 8.3.1; SPEC 6.1).

``z = v_enc``; ``h(x) = v + wz l``; ``H = e_v + l e_wz``; ``sigma = max(sigma_min, SF |z|)``.
The floor ``sigma_min`` is not in the seed (E14): without it R = 0 at standstill.

Mounting (``lateral_offset_m`` l, body x, right positive; not in the seed): a wheel beside the
reference point moves with it as a rigid body under the principal motion assumption (no side
slip): its velocity is ``v e_y + wz e_z x (l e_x) = (v + wz l) e_y``, so along body y it reads
``v + wz l``. A left wheel (l < 0) reads low in a left turn (wz > 0). l = 0 (the default) is the
seed's ``h = v``.

Calibration (``scale_error`` k, from ``kalnav calibrate``): the encoder reads ``(1 + k) v``, so
a reading is corrected to ``z / (1 + k)`` before the filter sees it, and its sigma is taken on
the corrected speed.
"""

import numpy as np

from kalnav_cli.core.jit import jit
from kalnav_cli.core.state import V, WZ
from kalnav_cli.models.rows import clear_row

#: Parameter slots; the Doppler's vector starts with the same four (it shares predict and jacobian).
SIGMA_MIN, SCALE_FACTOR, SCALE_ERROR, LATERAL_OFFSET = range(4)


def from_config(params, wheelbase_m):
    """Parameter vector from the config keys ``sigma_min_mps``, ``scale_factor``, ``scale_error``
    and ``lateral_offset_m`` (the last two absent: 0)."""
    return np.array([params["sigma_min_mps"], params["scale_factor"], params.get("scale_error", 0.0),
                     params.get("lateral_offset_m", 0.0)], dtype=float)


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
    """``h(x) = v + wz l`` (m/s)."""
    return x[V] + x[WZ] * params[LATERAL_OFFSET]


@jit
def jacobian(x, params, component, H):
    """``H = e_v + l e_wz``; fills ``H``, shape (8,)."""
    clear_row(H)
    H[V] = 1.0
    H[WZ] = params[LATERAL_OFFSET]

