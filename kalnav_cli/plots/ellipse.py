"""Position error ellipses from the 2x2 horizontal covariance (Kelly 1994, fig. 17.2).

For a Gaussian position error with covariance ``C`` (2x2, m^2), the region
``e^T C^-1 e <= chi2_inv(p, 2)`` holds the error with probability ``p``. Its semi-axes lie
along the eigenvectors of ``C`` with lengths ``sqrt(chi2_inv(p, 2) * lambda_i)``.
"""

import math

import numpy as np
from matplotlib.patches import Ellipse

from kalnav_cli.core.chi2 import chi2_quantile

#: Mantissas of the spacings offered between ellipses (1, 2, 2.5, 5 times a power of ten):
#: neighbours differ by at most a factor 2, so some spacing always gives 30 to 60 ellipses.
SPACING_MANTISSAS = (1.0, 2.0, 2.5, 5.0)

#: The ellipse count the default spacing aims at, and its acceptable range.
TARGET_COUNT = 45
COUNT_RANGE = (30, 60)

#: Most ellipses one figure will draw.
MAX_ELLIPSES = 2000

#: Mantissas of the magnification factors (1, 2, 5 times a power of ten).
MAGNIFICATION_MANTISSAS = (1.0, 2.0, 5.0)

#: Without magnification ellipses whose median semi-major axis is under this fraction of their
#: spacing are too small to see; magnified, the median reaches at most ``MAGNIFIED_FRACTION``
#: and the largest at most the spacing.
VISIBLE_FRACTION = 0.05
MAGNIFIED_FRACTION = 0.25


def ellipse_axes(cov_xy_m2, probability: float):
    """Semi-axes and orientation of the error ellipse of a 2x2 position covariance.

    Parameters
    ----------
    cov_xy_m2 : array_like, shape (2, 2)
        Covariance of the nav-frame (x east, y north) position error, m^2.
    probability : float
        Probability the ellipse contains, in (0, 1).

    Returns
    -------
    semi_major_m, semi_minor_m : float
        Semi-axis lengths (m).
    angle_rad : float
        Direction of the major axis, counter-clockwise from nav x (east), in [0, pi).
    """
    eigenvalues, eigenvectors = np.linalg.eigh(np.asarray(cov_xy_m2, dtype=float))
    # semi-axis a_i = sqrt(chi2_inv(p, 2) * lambda_i)
    semi_axes = np.sqrt(chi2_quantile(probability, 2) * np.clip(eigenvalues, 0.0, None))
    major = eigenvectors[:, 1]
    angle_rad = math.atan2(major[1], major[0]) % math.pi
    return float(semi_axes[1]), float(semi_axes[0]), angle_rad


def ellipse_patch(center_m, cov_xy_m2, probability: float, magnify: float = 1.0, **style) -> Ellipse:
    """A matplotlib Ellipse of the error ellipse centred at ``center_m`` (x east, y north; m),
    its semi-axes multiplied by ``magnify``."""
    semi_major, semi_minor, angle_rad = ellipse_axes(cov_xy_m2, probability)
    return Ellipse(
        tuple(center_m), width=2.0 * magnify * semi_major, height=2.0 * magnify * semi_minor,
        angle=math.degrees(angle_rad), **style,
    )


def auto_magnification(semi_major_m, spacing_m: float) -> float:
    """1 when the ellipses are visible at the path's scale, else the largest factor 1, 2 or
    5 x 10^k that keeps the median semi-major axis within a quarter of the spacing and the
    largest within the spacing.

    Parameters
    ----------
    semi_major_m : numpy.ndarray, shape (n,)
        Semi-major axes of the ellipses to draw (m).
    spacing_m : float
        Path distance between them (m).
    """
    median, largest = float(np.median(semi_major_m)), float(np.max(semi_major_m))
    if median <= 0.0 or median >= VISIBLE_FRACTION * spacing_m:
        return 1.0
    limit = min(MAGNIFIED_FRACTION * spacing_m / median, spacing_m / largest)
    exponent = math.floor(math.log10(limit))
    factors = [m * 10.0**e for e in (exponent, exponent + 1) for m in MAGNIFICATION_MANTISSAS]
    return max([1.0] + [f for f in factors if f <= limit])


def path_distance(x_m, y_m) -> np.ndarray:
    """Horizontal distance travelled along a path up to each of its points (m), shape (n,)."""
    step = np.hypot(np.diff(x_m), np.diff(y_m))
    return np.concatenate([[0.0], np.cumsum(step)])


def default_spacing(path_length_m: float) -> float:
    """The spacing (m) from 1, 2, 2.5, 5 x 10^k giving the ellipse count nearest to 45 within
    30 to 60; 1 m for paths shorter than 30 m."""
    if path_length_m < COUNT_RANGE[0]:
        return 1.0
    exponent = math.floor(math.log10(path_length_m / TARGET_COUNT))
    candidates = [m * 10.0**e for e in (exponent - 1, exponent, exponent + 1) for m in SPACING_MANTISSAS]
    counts = {spacing: math.floor(path_length_m / spacing) + 1 for spacing in candidates}
    in_range = [s for s in candidates if COUNT_RANGE[0] <= counts[s] <= COUNT_RANGE[1]]
    return min(in_range, key=lambda s: (abs(counts[s] - TARGET_COUNT), s))


def ellipse_stations(distance_m, every_m: float) -> np.ndarray:
    """Indices of the first path points at or past each multiple of ``every_m`` metres.

    Parameters
    ----------
    distance_m : numpy.ndarray, shape (n,)
        Distance along the path (non-decreasing), m.
    every_m : float
        Spacing, m (> 0).

    Returns
    -------
    numpy.ndarray of int
        Distinct point indices, increasing; the first is 0.
    """
    marks = np.arange(math.floor(distance_m[-1] / every_m) + 1) * every_m
    return np.unique(np.searchsorted(distance_m, marks, side="left"))
