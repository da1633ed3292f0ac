"""Audit checks that compare the sources of one quantity, and stationary intervals.

Sources (readings converted by their models; see :mod:`kalnav_cli.audit.signals` for tracks):

- speed: every encoder and Doppler sensor; the first (registry order, then name) is the
  *reference speed*;
- yaw rate: the first gyro is the reference; each other gyro; each steering sensor through the bicycle model
  ``wz = v tan(steer) / L`` (the inverse of the steering model's ``h``, with its wheelbase L and
  the reference speed at the steering reading's time); each compass and AHRS yaw, unwrapped,
  running-median filtered over 5 readings and differentiated.

Checks:

``clock_skew``
    For each other speed sensor against the reference speed, and each other yaw-rate source
    against the gyro: the lag of the best cross-correlation of the two rates, smoothed over
    ``SKEW_SMOOTHING_S`` (1 s) on a common ``SKEW_GRID_S`` (10 ms) grid, within
    ``SKEW_MAX_LAG_S`` (2 s). Warning when ``|lag|`` exceeds ``max(SKEW_MIN_S, SKEW_PERIODS x
    the longer median interval of the two)`` (20 ms, 1 period), else info. On the simulated
    drives the lag of unskewed sensors stays within 5 ms (speed) and 30 ms (yaw rate), hence a
    limit of a whole sample period. No estimate (info) when the peak correlation is below
    ``SKEW_MIN_CORRELATION`` (0.5) or the two overlap for less than ``SKEW_MIN_OVERLAP_S``
    (10 s) besides the margins of the lag range.
``yaw_rate``
    ``wz_other = k wz_gyro + c`` fitted by outlier-trimmed least squares over the samples of a
    ``YAW_RATE_GRID_S`` (0.1 s) grid where the reference speed exceeds ``MOVING_SPEED_MPS``
    (1 m/s; every sample without a speed sensor), both rates smoothed over
    ``YAW_RATE_SMOOTHING_S`` (2 s) and the other source's time stamps corrected by its
    clock skew when that is beyond its limit (so that a skew is reported once, as a skew).
    The offset c absorbs the biases of the sources (a steering
    offset, a gyro bias). Blocker when k < 0 (opposite signs); warning when
    ``|k - 1| > YAW_RATE_SCALE_TOLERANCE`` (0.05); info otherwise, and when the gyro turns too
    little (spread below ``YAW_RATE_MIN_TURNING_RADPS``, 1 deg/s) for a fit.
``yaw_step``
    For each compass and AHRS: ``d = yaw - (k A_gyro + c t)``, the yaw against the integrated
    gyro with the fitted k and c (raw yaw, skew-corrected time stamps); warning where the median of d over the next
    ``YAW_STEP_WINDOW_S`` (5 s) differs from that over the previous one by more than
    ``YAW_STEP_LIMIT_RAD`` (10 deg), with the time and size of each step (the middle of the
    readings where the difference exceeds the limit).
``stationary``
    Info per speed sensor: runs where the speed, running-median filtered over 5 readings,
    stays below ``STATIONARY_SPEED_MPS`` (0.1 m/s) for at least ``STATIONARY_MIN_S`` (1 s):
    zero-velocity candidates, with their count, total duration and the first few.
"""

import math
from dataclasses import replace

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from kalnav_cli.audit.findings import display, finding, listed
from kalnav_cli.audit.signals import (
    MAX_GRID_POINTS,
    MEDIAN_READINGS,
    Track,
    best_lag,
    common_grid,
    gap_limit,
    integral,
    running_median,
    trimmed_line,
)
from kalnav_cli.models import steering

SPEED_TYPES = ("encoder", "doppler")
#: Column of the yaw in the readings of each absolute yaw source.
YAW_COLUMN = {"compass": 0, "ahrs": 2}

SKEW_SMOOTHING_S = 1.0
SKEW_GRID_S = 0.01
SKEW_MAX_LAG_S = 2.0
SKEW_MIN_S = 0.02
SKEW_PERIODS = 1.0
SKEW_MIN_CORRELATION = 0.5
SKEW_MIN_OVERLAP_S = 10.0

YAW_RATE_SMOOTHING_S = 2.0
YAW_RATE_GRID_S = 0.1
MOVING_SPEED_MPS = 1.0
YAW_RATE_SCALE_TOLERANCE = 0.05
YAW_RATE_MIN_TURNING_RADPS = math.radians(1.0)

YAW_STEP_WINDOW_S = 5.0
YAW_STEP_LIMIT_RAD = math.radians(10.0)

STATIONARY_SPEED_MPS = 0.1
STATIONARY_MIN_S = 1.0

THRESHOLDS = {
    "skew_smoothing_s": SKEW_SMOOTHING_S, "skew_grid_s": SKEW_GRID_S, "skew_max_lag_s": SKEW_MAX_LAG_S,
    "skew_min_s": SKEW_MIN_S, "skew_periods": SKEW_PERIODS, "skew_min_correlation": SKEW_MIN_CORRELATION,
    "skew_min_overlap_s": SKEW_MIN_OVERLAP_S,
    "yaw_rate_smoothing_s": YAW_RATE_SMOOTHING_S, "yaw_rate_grid_s": YAW_RATE_GRID_S,
    "moving_speed_mps": MOVING_SPEED_MPS, "yaw_rate_scale_tolerance": YAW_RATE_SCALE_TOLERANCE,
    "yaw_rate_min_turning_radps": YAW_RATE_MIN_TURNING_RADPS, "yaw_step_window_s": YAW_STEP_WINDOW_S,
    "yaw_step_limit_rad": YAW_STEP_LIMIT_RAD, "stationary_speed_mps": STATIONARY_SPEED_MPS,
    "stationary_min_s": STATIONARY_MIN_S,
}


def motion_findings(audit) -> list:
    """Every finding of this module for an :class:`~kalnav_cli.audit.readings.AuditLog`."""
    # sources with fewer than two values are left out (the absent check reports them)
    speeds = [s for s in audit.of_types(SPEED_TYPES) if _integrated(s, 0).t.size > 1]
    findings = [f for stream in speeds for f in _stationary(stream)]
    speed_tracks = [_integrated(stream, 0) for stream in speeds]
    findings += [_skew(speed_tracks[0], track, "speed")[0] for track in speed_tracks[1:]]
    gyros = [s for s in audit.of_types(("gyro",)) if _integrated(s, 0).t.size > 1]
    others = gyros[1:] + audit.of_types(("steering",) if speeds else ()) + audit.of_types(tuple(YAW_COLUMN))
    if not speeds:
        findings += [finding("info", s.name, "yaw_rate", "no speed sensor: the bicycle-model yaw rate is not checked")
                     for s in audit.of_types(("steering",))]
    if not gyros:
        if others:
            findings.append(finding("info", None, "yaw_rate", "no gyro: yaw-rate agreement, yaw-rate clock skew "
                                    "and yaw steps not checked"))
        return findings
    gyro = _integrated(gyros[0], 0)
    reference_speed = speed_tracks[0] if speed_tracks else None
    for stream in others:
        track = _yaw_rate_track(stream, speeds[0] if speeds else None)
        if track.t.size < 2:
            continue
        skew, lag = _skew(gyro, track, "yaw rate")
        # the other checks see the source on the gyro's clock: a skew is reported once, as a skew
        fit = _yaw_rate_fit(gyro, _shifted(track, lag), reference_speed)
        findings += [skew, _yaw_rate_finding(stream, gyro, fit, speeds)]
        if stream.type in YAW_COLUMN:
            findings += _yaw_steps(_yaw(stream, 1), lag, gyro, fit)
    return findings


def _yaw_rate_track(stream, speed) -> Track:
    """A yaw-rate source as a track: a gyro's wz integrated, a steering's bicycle-model rate
    integrated (with the reference ``speed`` stream), or a yaw unwrapped and filtered."""
    if stream.type == "gyro":
        return _integrated(stream, 0)
    if stream.type == "steering":
        return _steering_rate(stream, speed)
    return _yaw(stream, MEDIAN_READINGS)


def _integrated(stream, column: int) -> Track:
    """A rate or speed reading integrated over time."""
    ok = np.isfinite(stream.z[:, column])
    t = stream.t[ok]
    return Track(stream.name, t, integral(t, stream.z[ok, column]), gap_limit(t))


def _yaw(stream, median_readings: int) -> Track:
    """An absolute yaw, unwrapped and running-median filtered over ``median_readings`` (1: raw)."""
    yaw = stream.z[:, YAW_COLUMN[stream.type]]
    ok = np.isfinite(yaw)
    t = stream.t[ok]
    return Track(stream.name, t, running_median(np.unwrap(yaw[ok]), median_readings), gap_limit(t))


def _shifted(track: Track, lag_s: float) -> Track:
    """The track on the reference clock: its time stamps minus its lag."""
    return replace(track, t=track.t - lag_s)


def _steering_rate(stream, speed) -> Track:
    """The yaw rate of the bicycle model from a steering angle and the reference speed."""
    steer = stream.z[:, 0]
    ok = np.isfinite(steer)
    t = stream.t[ok]
    v_ok = np.isfinite(speed.z[:, 0])
    v = np.interp(t, speed.t[v_ok], speed.z[v_ok, 0])
    # bicycle model, the inverse of the steering model's h = atan(L wz / v): wz = v tan(steer) / L
    wz = v * np.tan(steer[ok]) / stream.params[steering.WHEELBASE]
    return Track(stream.name, t, integral(t, wz), gap_limit(t))


def _skew(reference: Track, other: Track, quantity: str):
    """The clock-skew finding of ``other`` against ``reference``, and its lag (s) when that is
    beyond the limit (else 0: a lag within the limit is estimation noise, not corrected)."""
    grid = common_grid([reference, other], SKEW_GRID_S, SKEW_SMOOTHING_S + SKEW_MAX_LAG_S)
    period = max(float(np.median(np.diff(track.t))) for track in (reference, other))
    limit = max(SKEW_MIN_S, SKEW_PERIODS * period)
    if grid.size * SKEW_GRID_S < SKEW_MIN_OVERLAP_S:
        message = (f"{quantity} against {reference.name}: no clock-skew estimate, the two overlap for less than "
                   f"{SKEW_MIN_OVERLAP_S:g} s besides the lag range")
        return finding("info", other.name, "clock_skew", message, value=None, limit=limit), 0.0
    a, valid_a = reference.rate(grid, SKEW_SMOOTHING_S)
    b, valid_b = other.rate(grid, SKEW_SMOOTHING_S)
    lag, correlation = best_lag(a, valid_a, b, valid_b, SKEW_GRID_S, SKEW_MAX_LAG_S)
    against = f"{quantity} against {reference.name}"
    if correlation < SKEW_MIN_CORRELATION:
        message = (f"{against}: no clock-skew estimate, the best cross-correlation is {correlation:.2f} "
                   f"(below {SKEW_MIN_CORRELATION:g})")
        return finding("info", other.name, "clock_skew", message, value=None, limit=limit), 0.0
    stretch = f", over the first {grid[-1] - grid[0]:.0f} s of their overlap" if grid.size == MAX_GRID_POINTS else ""
    message = (f"{against}: time stamps {round(lag * 1000):+d} ms (best cross-correlation {correlation:.3f} of "
               f"the rates smoothed over {SKEW_SMOOTHING_S:g} s{stretch}; limit +-{limit * 1000:.0f} ms)")
    if abs(lag) > limit:
        late = "late" if lag > 0 else "early"
        return finding("warning", other.name, "clock_skew", message + f": its clock runs {late}", lag, limit), lag
    return finding("info", other.name, "clock_skew", message, lag, limit), 0.0


def _yaw_rate_fit(gyro: Track, other: Track, speed):
    """``(k, c, n)`` of ``wz_other = k wz_gyro + c`` over n moving samples, or None when the gyro
    does not turn enough (or there are no samples)."""
    grid = common_grid([gyro, other], YAW_RATE_GRID_S, YAW_RATE_SMOOTHING_S)
    g, use = gyro.rate(grid, YAW_RATE_SMOOTHING_S)
    o, valid = other.rate(grid, YAW_RATE_SMOOTHING_S)
    use &= valid
    if speed is not None:
        v, valid = speed.rate(grid, YAW_RATE_SMOOTHING_S)
        use &= valid & (np.abs(v) > MOVING_SPEED_MPS)
    if use.sum() < 3 or np.std(g[use]) < YAW_RATE_MIN_TURNING_RADPS:
        return None
    return trimmed_line(g[use], o[use])


def _yaw_rate_finding(stream, gyro: Track, fit, speeds) -> dict:
    source = {
        "gyro": f"wz of {stream.name}",
        "steering": f"v tan(steer) / L of {stream.name} (v from {speeds[0].name if speeds else '-'}, "
                    f"L = {stream.params[steering.WHEELBASE]:g} m)",
        "compass": f"the differentiated yaw of {stream.name}",
        "ahrs": f"the differentiated yaw of {stream.name}",
    }[stream.type]
    if fit is None:
        message = (f"{source} not compared with {gyro.name}: {gyro.name} turns too little while moving "
                   f"(spread below {display('wz', YAW_RATE_MIN_TURNING_RADPS)})")
        return finding("info", stream.name, "yaw_rate", message, limit=YAW_RATE_SCALE_TOLERANCE)
    k, c, n = fit
    fitted = (f"{source} = k x {gyro.name} wz + c with k = {k:.3f}, c = {display('wz', c)} "
              f"(trimmed least squares over {n} samples while moving)")
    if k < 0:
        return finding("blocker", stream.name, "yaw_rate", f"{fitted}: opposite sign to the gyro, one of them is "
                       "mounted or converted the wrong way round", k, 0.0)
    if abs(k - 1.0) > YAW_RATE_SCALE_TOLERANCE:
        return finding("warning", stream.name, "yaw_rate", f"{fitted}: the scales differ by {(k - 1) * 100:+.1f}% "
                       f"(limit +-{YAW_RATE_SCALE_TOLERANCE:.0%})", k, YAW_RATE_SCALE_TOLERANCE)
    return finding("info", stream.name, "yaw_rate", fitted, k, YAW_RATE_SCALE_TOLERANCE)


def _yaw_steps(yaw: Track, lag_s: float, gyro: Track, fit) -> list:
    """Steps of a raw (unfiltered) yaw track, whose clock is ``lag_s`` late, against the
    integrated gyro; times reported as the yaw's time stamps."""
    k, c, _ = fit if fit is not None else (1.0, 0.0, 0)
    covered = gyro.covers(yaw.t - lag_s)
    t = yaw.t[covered]
    t_gyro = t - lag_s
    # d = yaw - (k A_gyro + c t): the yaw against the scaled, de-biased integrated gyro
    d = yaw.value[covered] - (k * np.interp(t_gyro, gyro.t, gyro.value) + c * t_gyro)
    w = max(3, round(YAW_STEP_WINDOW_S / float(np.median(np.diff(yaw.t)))))
    if d.size < 2 * w + 1:
        return []
    medians = np.median(sliding_window_view(d, w), axis=1)
    # change at reading i = m + w: median of d[i : i + w] minus median of d[i - w : i]; a step of
    # size S at reading s gives about S for s - w/2 < i <= s + w/2, so its middle is the step
    change = medians[w:] - medians[:-w]
    above = np.abs(change) > YAW_STEP_LIMIT_RAD
    if not above.any():
        return []
    edges = np.flatnonzero(np.diff(np.r_[0, above.astype(int), 0]))
    steps = [(start + end - 1) // 2 for start, end in zip(edges[::2], edges[1::2])]
    evidence = [f"{display('yaw', change[m])} at {t[m + w]:.3f} s" for m in steps]
    message = (f"yaw steps against the integrated {gyro.name} (medians over {YAW_STEP_WINDOW_S:g} s before and "
               f"after, limit {display('yaw', YAW_STEP_LIMIT_RAD)}): {listed(evidence)}")
    return [finding("warning", yaw.name, "yaw_step", message, float(np.max(np.abs(change[steps]))),
                    YAW_STEP_LIMIT_RAD, t[steps[0] + w])]


def _stationary(stream) -> list:
    ok = np.isfinite(stream.z[:, 0])
    t = stream.t[ok]
    slow = np.abs(running_median(stream.z[ok, 0])) < STATIONARY_SPEED_MPS
    edges = np.flatnonzero(np.diff(np.r_[0, slow.astype(int), 0]))
    runs = [(t[a], t[b - 1]) for a, b in zip(edges[::2], edges[1::2]) if t[b - 1] - t[a] >= STATIONARY_MIN_S]
    rule = (f"|v| below {STATIONARY_SPEED_MPS:g} m/s for at least {STATIONARY_MIN_S:g} s, running median of "
            f"{MEDIAN_READINGS} readings")
    if not runs:
        return [finding("info", stream.name, "stationary", f"no stationary interval ({rule})", value=0)]
    total = sum(t1 - t0 for t0, t1 in runs)
    message = (f"{len(runs)} stationary interval(s) ({rule}), {total:.1f} s in all: "
               + listed([f"{t0:.3f} to {t1:.3f} s" for t0, t1 in runs]))
    return [finding("info", stream.name, "stationary", message, value=len(runs), t_s=runs[0][0])]

