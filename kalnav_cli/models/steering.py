"""Steering encoder: road-wheel angle of a bicycle (Ackermann) model (seed 7.5, 8.3.4; SPEC 6.5).

``h(x) = atan(L wz / v)`` with wheelbase L. ``atan``, not ``atan2``: correct when reversing.
Singularity-free Jacobian (equal to the seed's chain-rule form)::

    H[v]  = -L wz / (v^2 + L^2 wz^2)
    H[wz] =  L v  / (v^2 + L^2 wz^2)

Discard rule: a reading is not used when ``|v| < v_min`` or ``v^2 + L^2 wz^2 < eps``; the
prediction ``atan(0/0)`` is undefined and ill-conditioned at crawling speed (seed 7.5; E15).
A hand-wheel reading is divided by the steering ratio to give the road-wheel angle.

Calibration (``bias_deg`` b, ``scale_error`` k, ``cubic_per_rad2`` c3, from ``kalnav
calibrate``): the road-wheel angle reads ``z = b + (1 + k) alpha + c3 alpha^3``; a reading is
corrected to the root ``alpha`` of that cubic by Newton's method
(:func:`~kalnav_cli.models.correction.newton`, steps down to 1e-13 rad), which exists while
``1 + k + 3 c3 alpha^2 > 0`` over the angles driven.
"""

import math

import numpy as np

from kalnav_cli.core.angles import wrap
from kalnav_cli.core.jit import jit
from kalnav_cli.core.state import V, WZ
from kalnav_cli.models.correction import newton
from kalnav_cli.models.rows import clear_row

SIGMA, RATIO, MIN_SPEED, WHEELBASE, BIAS, SCALE_ERROR, CUBIC = range(7)

#: Smallest usable ``v^2 + L^2 wz^2`` (m^2/s^2).
EPS_SPEED_SQ = 1e-6


def from_config(params, wheelbase_m):
    """Parameters from ``sigma_deg``, ``steering_ratio``, ``min_speed_mps``, the wheelbase and the
    calibration ``bias_deg``, ``scale_error``, ``cubic_per_rad2`` (absent: 0, no correction)."""
    return np.array(
        [math.radians(params["sigma_deg"]), params["steering_ratio"], params["min_speed_mps"], wheelbase_m,
         math.radians(params.get("bias_deg", 0.0)), params.get("scale_error", 0.0), params.get("cubic_per_rad2", 0.0)]
    )


def convert(values, params):
    """Road-wheel angle ``alpha = reading / ratio`` (rad), shape (n, 3)."""
    return wrap(values / params[RATIO])


def correct(values, params):
    """Calibrated road-wheel angle: the root ``alpha`` of ``b + (1 + k) alpha + c3 alpha^3 = z``
    (rad), shape (n, 3)."""
    bias, slope, cubic = params[BIAS], 1.0 + params[SCALE_ERROR], params[CUBIC]
    return newton(lambda alpha: bias + slope * alpha + cubic * alpha**3 - values,
                  lambda alpha: slope + 3.0 * cubic * alpha**2, (values - bias) / slope, "steering",
                  values)


def noise_sigma(z, params, component):
    """Constant sigma of the road-wheel angle (rad), broadcast over ``z``."""
    return np.full(np.shape(z), params[SIGMA])


@jit
def predict(x, params, component):
    """``h(x) = atan(L wz / v)`` (rad)."""
    return math.atan(params[WHEELBASE] * x[WZ] / x[V])


@jit
def jacobian(x, params, component, H):
    """Singularity-free ``H`` with entries at v and wz; fills ``H``, shape (8,)."""
    L = params[WHEELBASE]
    v, wz = x[V], x[WZ]
    denom = v * v + L * L * wz * wz
    clear_row(H)
    H[V] = -L * wz / denom
    H[WZ] = L * v / denom


@jit
def applicable(x, params):
    """False when the speed is below ``v_min`` or ``v^2 + L^2 wz^2`` is below eps."""
    L = params[WHEELBASE]
    v, wz = x[V], x[WZ]
    return abs(v) >= params[MIN_SPEED] and v * v + L * L * wz * wz >= EPS_SPEED_SQ
