"""Calibration corrections shared by the models: the inverse of a sensor's error model.

The error models are those of ``kalnav calibrate`` and the simulator::

    z = (1 + scale_error) truth + bias (+ cubic truth^3) (+ dev(psi))
    dev(psi) = sum_k a_k cos(k psi) + b_k sin(k psi)      (a yaw reading, at the true yaw psi)

A scale and a bias are undone by dividing and subtracting. The cubic and the deviation are
undone by Newton's method, vectorised over the readings, from the start ``(z - bias) / (1 +
scale_error)``, until every step is at most :data:`NEWTON_TOLERANCE`; with the default (zero)
corrections the start is the answer and the reading comes back bit for bit.
"""

import math

import numpy as np

from kalnav_cli.core.angles import wrap
from kalnav_cli.errors import ModelError

#: Newton iterations stop when every step is at most this (rad, or the reading's SI unit).
NEWTON_TOLERANCE = 1e-13
#: ... or fail after this many.
MAX_NEWTON_STEPS = 30
#: Coefficients of a deviation in the parameter vectors: a1, b1, a2, b2 (rad).
DEVIATION_TERMS = 4


def in_range(angle_rad):
    """:func:`~kalnav_cli.core.angles.wrap`, leaving angles already in [-pi, pi) bit for bit."""
    return np.where((angle_rad >= -math.pi) & (angle_rad < math.pi), angle_rad, wrap(angle_rad))


def newton(residual, derivative, start, what: str, readings):
    """Elementwise root of ``residual`` by Newton's method from ``start`` (NaN stays NaN);
    ``what`` and ``readings`` (same shape) name a failure.

    Raises
    ------
    ModelError
        A finite reading whose iteration does not converge, or converges where ``derivative``
        is not positive (the error model, increasing in the truth, is not invertible there).
    """
    x = np.array(start, dtype=float)
    for _ in range(MAX_NEWTON_STEPS):
        # x <- x - f(x) / f'(x)
        step = residual(x) / derivative(x)
        x = x - step
        if not np.any(np.abs(step) > NEWTON_TOLERANCE):
            break
    # the error models increase with the truth; a root where they do not is outside their range
    failed = np.isfinite(start) & ~((np.abs(step) <= NEWTON_TOLERANCE) & (derivative(x) > 0.0))
    if failed.any():
        raise ModelError(f"{what}: the correction does not converge at the reading {float(readings[failed][0]):.6g} "
                         f"({int(failed.sum())} reading(s); the error model is not invertible there)")
    return x


def deviation(psi_rad, coefficients):
    """``dev(psi)`` (rad) and ``d dev / d psi``; ``coefficients`` (a1, b1, a2, b2) in rad."""
    value, rate = np.zeros_like(psi_rad), np.zeros_like(psi_rad)
    for k, (a, b) in enumerate(zip(coefficients[::2], coefficients[1::2]), start=1):
        if a == 0.0 and b == 0.0:
            continue  # adds zeros (a configured deviation is often none or one harmonic)
        # dev += a_k cos(k psi) + b_k sin(k psi);  dev' += k (b_k cos(k psi) - a_k sin(k psi))
        value += a * np.cos(k * psi_rad) + b * np.sin(k * psi_rad)
        rate += k * (b * np.cos(k * psi_rad) - a * np.sin(k * psi_rad))
    return value, rate


def true_yaw(z_rad, bias_rad: float, coefficients, what: str):
    """The yaw ``psi`` of readings ``z = psi + bias + dev(psi)`` (rad, wrapped into [-pi, pi))."""

    def residual(psi):
        return wrap(psi + bias_rad + deviation(psi, coefficients)[0] - z_rad)

    return in_range(newton(residual, lambda psi: 1.0 + deviation(psi, coefficients)[1], z_rad - bias_rad, what,
                           z_rad))


def deviation_parameters(coefficients_deg) -> list:
    """A ``deviation_deg`` key (0, 2 or 4 numbers, deg) as the 4 coefficients in rad, zero-padded."""
    return [math.radians(c) for c in coefficients_deg] + [0.0] * (DEVIATION_TERMS - len(coefficients_deg))
