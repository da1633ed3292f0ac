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
