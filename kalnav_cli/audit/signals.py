"""Signal helpers of the audit: interval statistics, cumulative tracks, smoothed rates on a
common grid, cross-correlation lag and an outlier-trimmed line fit. numpy only.

A *track* is a signal in integrated form, ``A(t)``: a yaw angle (its rate is the yaw rate), or
the integral of a rate or a speed. Every source of one quantity is smoothed the same way, as the
boxcar average of its rate over a window ``W``: ``(A(t + W/2) - A(t - W/2)) / W``, which is
zero-phase, so comparing two smoothed sources neither shifts nor scales one against the other.
"""

import math
from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

#: A gap is an interval longer than GAP_FACTOR median intervals, and at least GAP_MIN_S.
GAP_FACTOR = 10.0
GAP_MIN_S = 1.0

#: Readings in the running median that removes single-reading outliers from angle and speed tracks.
MEDIAN_READINGS = 5

#: Points of a smoothing window W checked for a gap, as fractions of W: spacing W / 4, so that for
#: windows up to 2 s no gap longer than GAP_MIN_S fits between them.
_COVERAGE_POINTS = np.linspace(-0.5, 0.5, 5)

#: Residuals beyond this many robust sigmas (1.4826 MAD) are left out of a line fit, refitted
#: until the points kept settle, in at most _FIT_PASSES fits.
TRIM_SIGMAS = 4.0
_FIT_PASSES = 20


@dataclass(frozen=True)
class Track:
    """A signal in integrated form.

    Attributes
    ----------
    name : str
        The sensor it comes from.
    t : numpy.ndarray, shape (k,)
        Strictly increasing times, s.
    value : numpy.ndarray, shape (k,)
        ``A(t)``: angle (rad) or distance (m).
    gap_s : float
        Intervals longer than this are gaps (no rate is computed across them).
    """

    name: str
    t: np.ndarray
    value: np.ndarray
    gap_s: float

    def rate(self, grid: np.ndarray, window_s: float):
        """Boxcar-smoothed rate on ``grid`` and where it is valid (no gap in the window).

        Returns
        -------
        rate : numpy.ndarray, shape (m,)
            ``(A(t + W/2) - A(t - W/2)) / W``, units of A per second.
        valid : numpy.ndarray of bool, shape (m,)
        """
        # boxcar average of the rate: (A(t + W/2) - A(t - W/2)) / W
        rate = (np.interp(grid + window_s / 2, self.t, self.value)
                - np.interp(grid - window_s / 2, self.t, self.value)) / window_s
        valid = np.ones(grid.size, bool)
        for fraction in _COVERAGE_POINTS:
            valid &= self.covers(grid + fraction * window_s)
        return rate, valid

    def covers(self, times: np.ndarray) -> np.ndarray:
        """True where ``times`` lie between two readings no more than ``gap_s`` apart."""
        i = np.searchsorted(self.t, times, side="right")
        inside = (i > 0) & (i < self.t.size)
        j = np.clip(i, 1, max(self.t.size - 1, 1))
        span = self.t[j] - self.t[j - 1] if self.t.size > 1 else np.full(times.shape, np.inf)
        return inside & (span <= self.gap_s)


def intervals(t: np.ndarray) -> dict:
    """Count, median, 5th and 95th percentile of the intervals between readings (s); None
    where there are fewer than two readings."""
    dt = np.diff(t)
    if not dt.size:
        return {"readings": int(t.size), "median_interval_s": None, "p5_interval_s": None, "p95_interval_s": None}
    p5, median, p95 = np.percentile(dt, [5.0, 50.0, 95.0])
    return {"readings": int(t.size), "median_interval_s": float(median), "p5_interval_s": float(p5),
            "p95_interval_s": float(p95)}


def gap_limit(t: np.ndarray) -> float:
    """Longest interval that is not a gap: ``max(GAP_FACTOR * median interval, GAP_MIN_S)``."""
    median = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    return max(GAP_FACTOR * median, GAP_MIN_S)


def integral(t: np.ndarray, rate: np.ndarray) -> np.ndarray:
    """Trapezoidal running integral of ``rate`` over ``t``, starting at 0, shape (k,)."""
    # A_i = sum_{j < i} (r_j + r_{j+1}) / 2 (t_{j+1} - t_j)
    steps = 0.5 * (rate[1:] + rate[:-1]) * np.diff(t)
    return np.concatenate([np.zeros(min(t.size, 1)), np.cumsum(steps)])


def running_median(x: np.ndarray, readings: int = MEDIAN_READINGS) -> np.ndarray:
    """Centred running median over ``readings`` (odd) values, the ends padded by repetition."""
    if x.size < readings or readings == 1:
        return x.copy()
    half = readings // 2
    padded = np.concatenate([np.full(half, x[0]), x, np.full(half, x[-1])])
    return np.median(sliding_window_view(padded, readings), axis=1)


#: Most times on a common grid (16 MB of float64; at 10 ms, 5.6 hours): a longer overlap is
#: sampled over its first stretch, so that a log with a jump in its clock cannot ask for an
#: array of any size.
MAX_GRID_POINTS = 2_000_000


def common_grid(tracks, step_s: float, margin_s: float) -> np.ndarray:
    """Times every ``step_s`` over the overlap of the tracks, ``margin_s`` inside each end; at
    most :data:`MAX_GRID_POINTS`, from the overlap's start."""
    start = max(track.t[0] for track in tracks) + margin_s
    end = min(track.t[-1] for track in tracks) - margin_s
    if end <= start:
        return np.zeros(0)
    return start + step_s * np.arange(min(math.floor((end - start) / step_s) + 1, MAX_GRID_POINTS))


def best_lag(a: np.ndarray, valid_a: np.ndarray, b: np.ndarray, valid_b: np.ndarray, step_s: float,
             max_lag_s: float):
    """Lag of ``b`` behind ``a`` at their highest normalised cross-correlation.

    ``a`` and ``b`` are sampled on one grid of step ``step_s``; only points valid in both
    members of a pair count. With the valid means removed, the lag maximises
    ``c(k) = sum a_i b_{i+k} / sqrt(sum a_i^2 * sum b_{i+k}^2)`` over the valid pairs, for
    ``|k step| <= max_lag_s``, refined by a parabola through the peak.

    Returns
    -------
    lag_s : float
        Positive when ``b``'s time stamps are late (``b(t + lag) ~ a(t)``).
    correlation : float
        The peak correlation, in [-1, 1] (0 without valid pairs).
    """
    # zero where invalid, so that the products below only count the valid pairs
    a = np.where(valid_a, a - a[valid_a].mean(), 0.0) if valid_a.any() else np.zeros(a.size)
    b = np.where(valid_b, b - b[valid_b].mean(), 0.0) if valid_b.any() else np.zeros(b.size)
    mask_a, mask_b = valid_a.astype(float), valid_b.astype(float)
    n_lags = round(max_lag_s / step_s)
    lags = np.arange(-n_lags, n_lags + 1)
    c = np.array([_correlation(a, mask_a, a * a, b, mask_b, b * b, k) for k in lags])
    j = int(np.argmax(c))
    shift = 0.0
    curvature = c[j - 1] - 2.0 * c[j] + c[j + 1] if 0 < j < lags.size - 1 else 0.0
    if curvature < 0:
        # vertex of the parabola through the peak and its neighbours
        shift = 0.5 * (c[j - 1] - c[j + 1]) / curvature
    return float((lags[j] + shift) * step_s), float(c[j])


def _correlation(a, mask_a, a2, b, mask_b, b2, k: int) -> float:
    """Normalised correlation of ``a_i`` with ``b_{i+k}`` over the pairs valid in both
    (``a``, ``b`` zero where invalid; ``mask_a``, ``mask_b`` 1.0 where valid; ``a2``, ``b2``
    the squares)."""
    n = a.size
    i, j = (slice(0, n - k), slice(k, n)) if k >= 0 else (slice(-k, n), slice(0, n + k))
    denominator = math.sqrt(float(np.dot(a2[i], mask_b[j])) * float(np.dot(b2[j], mask_a[i])))
    return float(np.dot(a[i], b[j])) / denominator if denominator > 0 else 0.0


def trimmed_line(x: np.ndarray, y: np.ndarray):
    """Least-squares ``y = k x + c``, refitted without the points whose residual is beyond
    TRIM_SIGMAS robust sigmas (1.4826 MAD) until the set of points settles (at most a few passes).

    Returns
    -------
    k, c : float
        Slope and intercept of the last fit.
    used : int
        Points in the last fit.
    """
    keep = np.ones(x.size, bool)
    for _ in range(_FIT_PASSES):
        design = np.column_stack([x[keep], np.ones(int(keep.sum()))])
        (k, c), *_ = np.linalg.lstsq(design, y[keep], rcond=None)
        residual = y - (k * x + c)
        # robust sigma = 1.4826 median(|r - median(r)|)
        sigma = 1.4826 * float(np.median(np.abs(residual[keep] - np.median(residual[keep]))))
        trimmed = np.abs(residual) <= TRIM_SIGMAS * sigma
        if sigma == 0 or np.array_equal(trimmed, keep) or trimmed.sum() < 2:
            break
        keep = trimmed
    return float(k), float(c), int(keep.sum())
