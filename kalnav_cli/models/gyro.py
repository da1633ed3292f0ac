"""Rate gyro about body z (seed 7.4 rate sensors; SPEC 1.3 with w_b = [0, 0, wz]).

Under the principal motion assumption the body angular velocity is ``[0, 0, wz]``, so a gyro on
the body z axis reads the state directly: ``h(x) = wz``, ``H = e_wz``, constant sigma.
"""

import numpy as np

from kalnav_cli.core.jit import jit
from kalnav_cli.core.state import WZ

SIGMA, = range(1)


def from_config(params, wheelbase_m):
    """Parameters from ``sigma_degps``."""
    return np.array([np.radians(params["sigma_degps"])])


def convert(values, params):
    """Readings (rad/s) are used as they are, shape (n, 3)."""
    return values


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
    H[:] = 0.0
    H[WZ] = 1.0

