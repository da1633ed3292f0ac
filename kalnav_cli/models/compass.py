"""Compass yaw (seed 7.3; SPEC 6.3, 1.6).

``h(x) = yaw``, ``H = e_yaw``, residual wrapped, constant sigma. With the ``heading_deg``
convention a reading is a heading ``H_mag`` in degrees clockwise from magnetic north; with
declination ``D`` (east positive) it becomes Kelly's counter-clockwise yaw
``psi = wrap(-(H_mag + D))``.

Calibration (``bias_deg`` b, ``deviation_deg`` a1, b1, a2, b2, from ``kalnav calibrate``): the
converted yaw reads ``z = psi + b + dev(psi)`` with ``dev(psi) = sum_k a_k cos(k psi) + b_k sin(k
psi)`` at the true yaw; a reading is corrected to the root ``psi`` by Newton's method
(:func:`~kalnav_cli.models.correction.true_yaw`, steps down to 1e-13 rad).
"""

import math

import numpy as np

from kalnav_cli.core.angles import wrap
from kalnav_cli.core.jit import jit
from kalnav_cli.core.state import YAW
from kalnav_cli.models.correction import DEVIATION_TERMS, deviation_parameters, true_yaw
from kalnav_cli.models.rows import clear_row

SIGMA, HEADING_INPUT, DECLINATION, BIAS, DEVIATION = range(5)


def from_config(params, wheelbase_m):
    """Parameters from ``sigma_deg``, ``convention``, ``declination_deg`` and the calibration
    ``bias_deg`` and ``deviation_deg`` (absent: none); the deviation takes the last 4 entries."""
    heading = 1.0 if params["convention"] == "heading_deg" else 0.0
    return np.array([math.radians(params["sigma_deg"]), heading, math.radians(params["declination_deg"]),
                     math.radians(params.get("bias_deg", 0.0)), *deviation_parameters(params.get("deviation_deg", ()))])


def convert(values, params):
    """Yaw readings (rad) wrapped, or headings (deg) converted: ``psi = wrap(-(H + D))``."""
    if params[HEADING_INPUT]:
        return wrap(-(np.radians(values) + params[DECLINATION]))
    return wrap(values)


def correct(values, params):
    """Calibrated yaw: the root ``psi`` of ``psi + b + dev(psi) = z`` (rad, wrapped), shape (n, 3)."""
    return true_yaw(values, params[BIAS], params[DEVIATION:DEVIATION + DEVIATION_TERMS], "compass")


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
    clear_row(H)
    H[YAW] = 1.0

