"""Attitude and heading reference system: pitch, roll and yaw (seed 7.4, 8.3.3; SPEC 6.4).

Readings are Kelly's z-x-y Euler angles (convert an aerospace AHRS first, SPEC 1.6).
``h(x) = [pitch, roll, yaw]``, ``H`` = rows ``e_pitch, e_roll, e_yaw``; all residuals wrapped.
``R = diag(s^2, s^2, (k s)^2)`` with the yaw factor ``k > 1`` (illegible in the seed, E12).
Any subset of the three angles may be present in a reading.

Calibration (``bias_deg`` pitch, roll, yaw biases and ``yaw_deviation_deg`` a1, b1, a2, b2, from
``kalnav calibrate``): pitch and roll read the angle plus its bias and are corrected by
subtracting it; the yaw reads ``psi + b + dev(psi)`` like a compass and is corrected to the
root ``psi`` (:func:`~kalnav_cli.models.correction.true_yaw`, steps down to 1e-13 rad).
"""

import math

import numpy as np

from kalnav_cli.core.angles import wrap
from kalnav_cli.core.jit import jit
from kalnav_cli.core.state import PITCH
from kalnav_cli.models.correction import DEVIATION_TERMS, deviation_parameters, in_range, true_yaw
from kalnav_cli.models.rows import clear_row

SIGMA, YAW_FACTOR, BIAS_PITCH, BIAS_ROLL, BIAS_YAW, DEVIATION = range(6)

#: Component i measures state PITCH + i (pitch, roll, yaw).
_FIRST_STATE = PITCH


def from_config(params, wheelbase_m):
    """Parameters from ``sigma_deg``, ``yaw_sigma_factor`` and the calibration ``bias_deg`` (3)
    and ``yaw_deviation_deg`` (absent: none); the deviation takes the last 4 entries."""
    bias_rad = np.radians(params.get("bias_deg", (0.0, 0.0, 0.0)))
    return np.array([math.radians(params["sigma_deg"]), params["yaw_sigma_factor"], *bias_rad,
                     *deviation_parameters(params.get("yaw_deviation_deg", ()))])


def convert(values, params):
    """Angles (rad) wrapped into [-pi, pi), shape (n, 3)."""
    return wrap(values)


def correct(values, params):
    """Calibrated angles: pitch and roll minus their biases, the yaw the root ``psi`` of
    ``psi + b + dev(psi) = z`` (rad, wrapped), shape (n, 3)."""
    out = np.array(values, dtype=float)
    out[:, :2] = in_range(values[:, :2] - params[BIAS_PITCH:BIAS_ROLL + 1])
    out[:, 2] = true_yaw(values[:, 2], params[BIAS_YAW], params[DEVIATION:DEVIATION + DEVIATION_TERMS], "ahrs")
    return out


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
    clear_row(H)
    H[_FIRST_STATE + component] = 1.0

