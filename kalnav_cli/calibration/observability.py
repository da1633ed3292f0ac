"""What the log must contain for each fit, checked and reported, never assumed.

Every threshold of the calibration fits is a named constant here. Each check returns None when
the data suffice, or the message that goes into the estimate's ``note``.
"""

import math

import numpy as np

_DEG = math.pi / 180.0

# --- rest (gyro bias, AHRS pitch and roll bias) ----------------------------------------------
#: A speed reading below this |v| counts as at rest (m/s): 5 sigma of the sample encoder's floor.
STATIONARY_SPEED_MPS = 0.1
#: Shortest run of rest readings that is a stop (s); shorter ones are slow rolling or noise.
STATIONARY_MIN_S = 3.0
#: Trimmed from each end of a stop (s): the car settles after braking, the speed is filtered.
STATIONARY_MARGIN_S = 0.5
#: Total time at rest, after trimming, needed for a bias from rest periods (s).
MIN_STATIONARY_S = 5.0

# --- distance and speed scale ----------------------------------------------------------------
#: Speed readings below this are not used in a speed-ratio fit (m/s): the noise floor dominates.
MIN_SPEED_MPS = 1.0
#: Length of the windows in which dead reckoning is aligned to position fixes (s): long enough
#: for a good GPS baseline, short enough that the gyro heading drifts little (~0.3 deg).
ALIGN_WINDOW_S = 40.0
#: A window is used only when the vehicle travels at least this far in it (m).
MIN_WINDOW_DISTANCE_M = 100.0
#: ... and has at least this many position fixes.
MIN_WINDOW_FIXES = 10
#: Distance over the used windows needed for a scale factor (m): 1.5 m GPS noise over 500 m of
#: aligned track gives about 0.1 % per window.
MIN_SCALE_DISTANCE_M = 500.0
#: Survey points needed for a scale without GPS (two fit exactly and leave no misfit to judge).
MIN_SURVEY_POINTS = 3

# --- odometry without a gyro (speed scale and steering from the bicycle model) ---------------
#: Length of the windows in which the bicycle model is dead-reckoned against position fixes (s):
#: the heading comes from the steering, whose noise walks it faster than a gyro's.
ODOMETRY_WINDOW_S = 40.0
#: A window is used only when the vehicle travels at least this far in it (m).
ODOMETRY_MIN_WINDOW_DISTANCE_M = 50.0
#: The nonlinear fit starts from the best steering bias in +-this range (deg) ...
ODOMETRY_BIAS_SCAN_DEG = 5.0
#: ... scanned in steps of this (deg): a wrong bias turns the track by v b / L.
ODOMETRY_BIAS_SCAN_STEP_DEG = 0.1
#: The odometry fit's time offsets (steering against the speed sensor, the fixes against both)
#: beyond +-this (s) are reported as not determined. Wider than MAX_TIME_OFFSET_S: a steering
#: encoder's reading may lag the motion by a second (Victoria Park: 0.8 s).
ODOMETRY_MAX_TIME_OFFSET_S = 2.0
#: ... or with a sigma above this (s). Looser than MAX_TIME_OFFSET_SIGMA_S: the fit's sigmas are
#: inflated for residuals clustered over CLUSTER_S, and a steering offset known to 0.2 s still
#: removes most of a 0.8 s lag (Victoria Park: sigma 0.15 s).
ODOMETRY_MAX_TIME_OFFSET_SIGMA_S = 0.2

# --- steering ---------------------------------------------------------------------------------
#: Readings below this speed are not used (m/s): atan(L wz / v) amplifies the gyro noise by L / v.
STEERING_MIN_SPEED_MPS = 3.0
#: A reading turns to one side when the reference road-wheel angle exceeds this (rad).
TURN_ANGLE_RAD = 2.0 * _DEG
#: Readings needed on each side for the bias to be well separated from the scale.
MIN_TURN_READINGS = 20
#: Spread (standard deviation) of the reference angle needed for a scale factor (rad).
MIN_STEER_SPREAD_RAD = 1.0 * _DEG
#: Both sides must reach this angle for the cubic nonlinearity (rad).
MIN_CURVE_ANGLE_RAD = 6.0 * _DEG

# --- compass deviation -------------------------------------------------------------------------
#: Heading coverage is counted in sectors of this width (deg) ...
HEADING_SECTOR_DEG = 15.0
#: ... each holding at least this many readings; a full turn covers every sector (360 deg).
MIN_SECTOR_READINGS = 3

# --- time offsets ------------------------------------------------------------------------------
#: A time offset beyond +-MAX (s) is reported as not determined (a wrong clock, not a latency).
MAX_TIME_OFFSET_S = 0.5
#: Half span of the central difference giving the reference's rate (s): longer than the sample
#: period of any reference used (gyro, encoder: 0.05 s; a reference track: 0.1 s).
LAG_HALF_SPAN_S = 0.25
#: Gauss-Newton steps stop below this (s).
LAG_TOLERANCE_S = 1e-5
#: A time offset with a larger sigma is reported as not determined (s).
MAX_TIME_OFFSET_SIGMA_S = 0.05
#: A fitted time offset is applied (written by kalnav calibrate; a speed sensor's offset against
#: the accelerometer moves its readings before the other fits) only when it is at least this many
#: sigmas from zero; one consistent with zero would only move the clock by the fit's noise.
MIN_OFFSET_SIGMAS = 2.0

# --- a speed sensor's clock against the accelerometer (calibration/acceleration.py) ------------
#: Pass band of the zero-phase Butterworth filter applied alike to the speed and to the integrated
#: accelerometer (Hz): below it the integral of the accelerometer's bias and of the pitch rate's
#: bias (a grade error g d(theta)) drift; above it wheel speeds carry the drivetrain's oscillation
#: and their quantisation. A pure delay passes any filter applied to both signals unchanged.
ACCEL_BAND_HZ = (0.2, 1.0)
#: Step of the uniform grid both signals are resampled to (s).
ACCEL_GRID_S = 0.01
#: Rows this close to the ends of a run of shared readings are left out: the filter's transient (s).
ACCEL_EDGE_S = 5.0
#: A run of shared readings (speed and IMU, no gap over MAX_INTERP_GAP_S) is used from this long (s).
ACCEL_MIN_RUN_S = 20.0

# --- fitting -----------------------------------------------------------------------------------
#: Residuals beyond this many robust sigmas (1.4826 MAD) are outliers, left out of a fit.
OUTLIER_SIGMAS = 5.0
#: ... unless that would leave out more than this fraction of the rows: then the residuals are
#: not noise with rare outliers (e.g. a misfit of the model larger than the noise), and all stay.
MAX_OUTLIER_FRACTION = 0.1
#: Residuals are grouped into blocks of this length (s) for the clustered covariance ...
CLUSTER_S = 30.0
#: ... which is used (when it is larger) only with at least this many blocks.
MIN_CLUSTERS = 8
#: A reference signal is not interpolated across a gap longer than this (s).
MAX_INTERP_GAP_S = 0.5


def check_rest(rest_s: float, what: str) -> "str | None":
    """Message when the log rests for less than :data:`MIN_STATIONARY_S` (``what`` is the loss)."""
    if rest_s >= MIN_STATIONARY_S:
        return None
    if rest_s == 0.0:
        return f"no stationary period: {what} not determined"
    return f"only {rest_s:.1f} s at rest (need {MIN_STATIONARY_S:g} s): {what} not determined"


def check_distance(distance_m: float, what: str) -> "str | None":
    """Message when the aligned windows cover less than :data:`MIN_SCALE_DISTANCE_M`."""
    if distance_m >= MIN_SCALE_DISTANCE_M:
        return None
    return (f"only {distance_m:.0f} m of travel aligned to position fixes (need {MIN_SCALE_DISTANCE_M:g} m): "
            f"{what} not determined")


def turns(alpha_rad: np.ndarray) -> dict:
    """Turning statistics of reference road-wheel angles ``alpha_rad`` (rad, shape (n,)).

    Returns
    -------
    dict
        ``left``, ``right`` (readings beyond :data:`TURN_ANGLE_RAD` each way), ``spread_deg``,
        ``max_left_deg``, ``max_right_deg`` (largest angle each way, >= 0).
    """
    return {
        "left": int(np.sum(alpha_rad > TURN_ANGLE_RAD)),
        "right": int(np.sum(alpha_rad < -TURN_ANGLE_RAD)),
        "spread_deg": float(np.degrees(np.std(alpha_rad))) if alpha_rad.size else 0.0,
        "max_left_deg": float(np.degrees(max(alpha_rad.max(initial=0.0), 0.0))),
        "max_right_deg": float(np.degrees(max(-alpha_rad.min(initial=0.0), 0.0))),
    }


def check_steering(stats: dict) -> dict:
    """Messages for the steering bias, scale and curve from :func:`turns` (None: supported)."""
    sides = min(stats["left"], stats["right"]) >= MIN_TURN_READINGS
    spread = stats["spread_deg"] >= math.degrees(MIN_STEER_SPREAD_RAD)
    sharp = min(stats["max_left_deg"], stats["max_right_deg"]) >= math.degrees(MIN_CURVE_ANGLE_RAD)
    return {
        "bias": None if sides else (
            f"no turns to both sides ({stats['left']} readings left, {stats['right']} right beyond "
            f"{math.degrees(TURN_ANGLE_RAD):g} deg; need {MIN_TURN_READINGS} each): steering bias weakly determined"),
        "scale": None if spread else (
            f"road-wheel angle spread {stats['spread_deg']:.2f} deg (need {math.degrees(MIN_STEER_SPREAD_RAD):g}): "
            "steering scale not determined"),
        "curve": None if spread and sharp else (
            f"turns reach {stats['max_left_deg']:.1f} deg left and {stats['max_right_deg']:.1f} deg right (need "
            f"{math.degrees(MIN_CURVE_ANGLE_RAD):g} deg both ways): steering nonlinearity not fitted"),
    }


def heading_coverage_deg(heading_rad: np.ndarray) -> float:
    """Degrees of heading covered: sectors of :data:`HEADING_SECTOR_DEG` holding at least
    :data:`MIN_SECTOR_READINGS` of the headings ``heading_rad`` (rad, any range)."""
    n_sectors = round(360.0 / HEADING_SECTOR_DEG)
    sector = np.floor(np.mod(np.degrees(heading_rad), 360.0) / HEADING_SECTOR_DEG).astype(int)
    counts = np.bincount(np.clip(sector, 0, n_sectors - 1), minlength=n_sectors)
    return float(np.sum(counts >= MIN_SECTOR_READINGS) * HEADING_SECTOR_DEG)


def check_heading_coverage(coverage_deg: float, what: str) -> "str | None":
    """Message when the heading coverage is less than a full turn."""
    if coverage_deg >= 360.0:
        return None
    return f"fewer than a full turn (heading coverage {coverage_deg:.0f} of 360 deg): {what} not fitted"


def check_time_offset(lag_s: float, sigma_s: float) -> "str | None":
    """Message when a time offset leaves the accepted range or is too uncertain."""
    if not math.isfinite(lag_s):
        return f"the best time shift is beyond +-{MAX_TIME_OFFSET_S:g} s: time offset not determined"
    if not math.isfinite(sigma_s) or sigma_s > MAX_TIME_OFFSET_SIGMA_S:
        return (f"the residual hardly correlates with the reference's rate (sigma {sigma_s:.3g} s > "
                f"{MAX_TIME_OFFSET_SIGMA_S:g} s): time offset not determined")
    return None
