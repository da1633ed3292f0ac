"""Rate gyro about body z (seed 7.4 rate sensors; SPEC 1.3 with w_b = [0, 0, wz]).

Under the principal motion assumption the body angular velocity is ``[0, 0, wz]``, so a gyro on
the body z axis reads the state directly: ``h(x) = wz``, ``H = e_wz``, constant sigma.

Calibration (``bias_degps`` b): the gyro reads ``wz + b``; a reading is corrected to ``z - b``.
"""

import numpy as np

from kalnav_cli.core.jit import jit
from kalnav_cli.core.state import WZ
from kalnav_cli.models.rows import clear_row

SIGMA, BIAS = range(2)


def from_config(params, wheelbase_m):
    """Parameters from ``sigma_degps`` and ``bias_degps`` (absent: 0, no correction)."""
    return np.radians([params["sigma_degps"], params.get("bias_degps", 0.0)])


def convert(values, params):
    """Readings (rad/s) are used as they are, shape (n, 3)."""
    return values


def correct(values, params):
    """Calibrated rate ``wz = z - bias`` (rad/s), shape (n, 3)."""
    return values - params[BIAS]


def noise_sigma(z, params, component):
    """Constant sigma (rad/s), broadcast over ``z``."""
    return np.full(np.shape(z), params[SIGMA])


@jit
def predict(x, params, component):
    """``h(x) = wz`` (rad/s)."""
    return x[WZ]


@jit
def jacobian(x, params, component, H):
    """``H = e_wz``; fills ``H``, shape (8,)."""
    clear_row(H)
    H[WZ] = 1.0

