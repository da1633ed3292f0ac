"""Attitude and heading reference system: pitch, roll and yaw (seed 7.4, 8.3.3; SPEC 6.4).

Readings are Kelly's z-x-y Euler angles (convert an aerospace AHRS first, SPEC 1.6).
``h(x) = [pitch, roll, yaw]``, ``H`` = rows ``e_pitch, e_roll, e_yaw``; all residuals wrapped.
``R = diag(s^2, s^2, (k s)^2)`` with the yaw factor ``k > 1`` (illegible in the seed, E12).
Any subset of the three angles may be present in a reading.
"""

import math

import numpy as np

from kalnav_cli.core.angles import wrap
from kalnav_cli.core.jit import jit
from kalnav_cli.core.state import PITCH

SIGMA, YAW_FACTOR = range(2)

#: Component i measures state PITCH + i (pitch, roll, yaw).
_FIRST_STATE = PITCH


def from_config(params, wheelbase_m):
    """Parameters from ``sigma_deg`` and ``yaw_sigma_factor``."""
    return np.array([math.radians(params["sigma_deg"]), params["yaw_sigma_factor"]])


def convert(values, params):
    """Angles (rad) wrapped into [-pi, pi), shape (n, 3)."""
    return wrap(values)


def noise_sigma(z, params, component):
    """``s`` for pitch and roll, ``k s`` for yaw (rad), broadcast over ``z``."""
    factor = params[YAW_FACTOR] if component == 2 else 1.0
    return np.full(np.shape(z), params[SIGMA] * factor)


@jit
def predict(x, params, component):
    """``h_i(x)`` = pitch, roll or yaw (rad)."""
    return x[_FIRST_STATE + component]


@jit
def jacobian(x, params, component, H):
    """Unit row on the measured angle; fills ``H``, shape (8,)."""
    H[:] = 0.0
    H[_FIRST_STATE + component] = 1.0

