"""Compass yaw (seed 7.3; SPEC 6.3, 1.6).

``h(x) = yaw``, ``H = e_yaw``, residual wrapped, constant sigma. With the ``heading_deg``
convention a reading is a heading ``H_mag`` in degrees clockwise from magnetic north; with
declination ``D`` (east positive) it becomes Kelly's counter-clockwise yaw
``psi = wrap(-(H_mag + D))``.
"""

import math

import numpy as np

from kalnav_cli.core.angles import wrap
from kalnav_cli.core.jit import jit
from kalnav_cli.core.state import YAW

SIGMA, HEADING_INPUT, DECLINATION = range(3)


def from_config(params, wheelbase_m):
    """Parameters from ``sigma_deg``, ``convention`` and ``declination_deg``."""
    heading = 1.0 if params["convention"] == "heading_deg" else 0.0
    return np.array([math.radians(params["sigma_deg"]), heading, math.radians(params["declination_deg"])])


def convert(values, params):
    """Yaw readings (rad) wrapped, or headings (deg) converted: ``psi = wrap(-(H + D))``."""
    if params[HEADING_INPUT]:
        return wrap(-(np.radians(values) + params[DECLINATION]))
    return wrap(values)


def noise_sigma(z, params, component):
    """Constant sigma (rad), broadcast over ``z``."""
    return np.full(np.shape(z), params[SIGMA])


@jit
def predict(x, params, component):
    """``h(x) = yaw`` (rad)."""
    return x[YAW]


@jit
def jacobian(x, params, component, H):
    """``H = e_yaw``; fills ``H``, shape (8,)."""
    H[:] = 0.0
    H[YAW] = 1.0

