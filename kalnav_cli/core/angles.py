"""Angle wrapping (SPEC 1.5, 11.3)."""

import math

import numpy as np

from kalnav_cli.core.jit import jit

TWO_PI = 2.0 * math.pi


def wrap(angle_rad):
    """Wrap an angle, or an array of angles, into [-pi, pi).

    ``wrap(a) = ((a + pi) mod 2 pi) - pi`` (SPEC 1.5).

    Parameters
    ----------
    angle_rad : float or numpy.ndarray
        Angle(s) in radians, any range.

    Returns
    -------
    float or numpy.ndarray
        The same angle(s) in [-pi, pi).
    """
    return np.mod(angle_rad + math.pi, TWO_PI) - math.pi


@jit
def wrap_scalar(angle_rad):
    """Scalar form of :func:`wrap` for the replay loop (plain float in, plain float out)."""
    if -math.pi <= angle_rad < math.pi:
        return angle_rad  # already in range: the common case, without a float modulo
    return (angle_rad + math.pi) % TWO_PI - math.pi


#: Largest |angle| (rad) of the series below: their first dropped terms are below 1e-24 of the
#: result there, far under double-precision rounding.
SERIES_LIMIT_RAD = 1e-2

# Taylor coefficients: sin d = d + d^3 (S3 + d^2 (S5 + ...)), cos d = 1 + d^2 (C2 + d^2 (C4 + ...)),
# asin s = s + s^3 (B3 + s^2 (B5 + ...))
S3, S5, S7, S9 = -1.0 / 6.0, 1.0 / 120.0, -1.0 / 5040.0, 1.0 / 362880.0
C2, C4, C6, C8, C10 = -0.5, 1.0 / 24.0, -1.0 / 720.0, 1.0 / 40320.0, -1.0 / 3628800.0
B3, B5, B7, B9 = 1.0 / 6.0, 3.0 / 40.0, 5.0 / 112.0, 35.0 / 1152.0


@jit
def sin_cos_small(d):
    """``(sin d, cos d)`` of a small angle, ``|d| <= SERIES_LIMIT_RAD``, by their Taylor series
    (to d^9 and d^10): no libm call in the replay loop's hot path."""
    d2 = d * d
    # sin d = d - d^3/3! + d^5/5! - d^7/7! + d^9/9!
    s = d + d * d2 * (S3 + d2 * (S5 + d2 * (S7 + d2 * S9)))
    # cos d = 1 - d^2/2! + d^4/4! - d^6/6! + d^8/8! - d^10/10!
    c = 1.0 + d2 * (C2 + d2 * (C4 + d2 * (C6 + d2 * (C8 + d2 * C10))))
    return s, c


@jit
def sin_cos(a):
    """``(sin a, cos a)``: :func:`sin_cos_small` within ``SERIES_LIMIT_RAD``, libm beyond."""
    if abs(a) <= SERIES_LIMIT_RAD:
        return sin_cos_small(a)
    return math.sin(a), math.cos(a)


@jit
def asin_small(s):
    """``asin s`` of ``|s| <= SERIES_LIMIT_RAD`` by its series (to s^9; the first term dropped,
    63 s^11 / 2816, is below 3e-24 of the result there)."""
    s2 = s * s
    # asin s = s + s^3/6 + 3 s^5/40 + 5 s^7/112 + 35 s^9/1152
    return s + s * s2 * (B3 + s2 * (B5 + s2 * (B7 + s2 * B9)))
