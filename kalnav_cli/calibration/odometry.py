"""Gyro-free odometry calibration: the speed sensor's scale error, the steering bias (scale,
cubic) and the time offsets of the steering and of the fixes of a car without a gyro, from the
bicycle model dead-reckoned against position fixes.

The model (bicycle, SPEC 6.5; reference point the rear-axle centre; the speed sensor at lateral
offset ``l`` on body x, which under the principal motion assumption reads ``u = V + wz l``)::

    u     = z_v / (1 + k)                        speed of the sensor's point
    z_s(t - o_s) = b + (1 + s) alpha + c3 alpha^3    steering reading -> alpha (Newton)
    V     = u / (1 + l tan(alpha) / L)           reference-point speed
    wz    = V tan(alpha) / L
    psi   = integral of wz,   D = integral of V (-sin psi, cos psi)

dead-reckoned over windows of ``window_s`` (default :data:`ODOMETRY_WINDOW_S`), each with its
own free start position ``p_w`` and rotation ``phi_w`` (the unknown heading), against the fixes
in it::

    fix = p_w + R(phi_w) (D(t) - D(t_w)) + R(phi_w + psi(t)) a      (a: antenna lever arm)

with ``(k, b, s, c3, o_s, o_f)`` shared by all windows, the track ``D`` taken at each fix's
event time ``t_fix + o_f``. The time offsets follow ``sensors.<name>.time_offset_s`` (event time =
logged time + offset; :mod:`~kalnav_cli.calibration.timing`) with the speed sensor as the
reference clock: ``o_s`` the steering's, ``o_f`` the fixes' (a steering reading that lags the
motion by 0.8 s gets ``o_s = -0.8``). Both are corrections to the offsets the readings' times
already hold. A turn determines ``o_s`` (a late steering turns the track late) and ``o_f``
(the track's shape against the fixes' in the turn; on a straight line a time shift is an
along-track offset, which the window's pose takes up). The poses are eliminated (variable
projection): for given shared parameters each window's pose is the closed-form rigid alignment
of its fixes, and Levenberg-Marquardt fits the shared parameters on the aligned residuals.

The steering bias turns the dead-reckoned track (1.5 deg is a 100 m circle for a 2.7 m
wheelbase), so the fit starts from a scan of the bias over +-:data:`ODOMETRY_BIAS_SCAN_DEG`,
each window aligned as a similarity by :func:`~kalnav_cli.calibration.lsq.fit_linear`, whose
outlier rejection gives the first set of fixes kept (GPS jumps of 100 m and more). Fixes are
then rejected as fit_linear does (beyond OUTLIER_SIGMAS robust sigmas, per coordinate, refitted
until none changes); a pass that would reject more than MAX_OUTLIER_FRACTION keeps the previous
pass's set. The sigmas are the fit's covariance scaled by the misfit and inflated for clustered
residuals (:mod:`~kalnav_cli.calibration.lsq`, blocks of CLUSTER_S), the poses counted in the
degrees of freedom.
"""

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from kalnav_cli.calibration.estimates import Estimate, undetermined
from kalnav_cli.calibration.lsq import fit_covariance, fit_linear, time_blocks
from kalnav_cli.calibration.motion import Series
from kalnav_cli.calibration.observability import (
    MAX_INTERP_GAP_S,
    MAX_OUTLIER_FRACTION,
    MIN_SPEED_MPS,
    MIN_WINDOW_FIXES,
    ODOMETRY_BIAS_SCAN_DEG,
    ODOMETRY_BIAS_SCAN_STEP_DEG,
    ODOMETRY_MAX_TIME_OFFSET_S,
    ODOMETRY_MAX_TIME_OFFSET_SIGMA_S,
    ODOMETRY_MIN_WINDOW_DISTANCE_M,
    ODOMETRY_WINDOW_S,
    OUTLIER_SIGMAS,
    check_distance,
    check_steering,
    turns,
)
from kalnav_cli.calibration.speed import NAME as SCALE
from kalnav_cli.calibration.steering import PARAMETERS as STEERING_PARAMETERS
from kalnav_cli.calibration.timing import NAME as TIME_OFFSET

#: Largest number of outlier-rejection passes (as lsq).
_MAX_PASSES = 5
#: Typical sizes of the shared parameters k, b (rad), s, c3 (1/rad^2), o_s, o_f (s):
#: least_squares' x_scale.
_X_SCALE = np.array([0.01, 0.01, 0.05, 1.0, 0.1, 0.1])
#: Indices of the time offsets (o_s, o_f) among the shared parameters.
_OFFSETS = slice(4, 6)


@dataclass(frozen=True)
class OdometryInputs:
    """What the fit reads.

    Attributes
    ----------
    speed : Series
        The speed sensor's readings (m/s), the dead-reckoning grid.
    steer : Series
        Road-wheel angle readings (rad, converted).
    t_fix : numpy.ndarray, shape (n,)
        Times of the position fixes (s).
    xy_fix : numpy.ndarray, shape (n, 2)
        Fixes (m, nav x east, y north).
    lever_arm_m : tuple of 2 float
        Antenna position on body x (right) and y (forward) (m).
    lateral_offset_m : float
        The speed sensor's position on body x (m, right positive; a rear-left wheel is negative).
    wheelbase_m : float
    window_s : float
        Length of the dead-reckoning windows (s): the horizon over which the bicycle model is
        held to the fixes with one start pose. Longer windows hold the steering bias, cubic and
        time offsets to the track's shape over more turns, but let the steering noise walk the
        heading further (Victoria Park, where the fixes' error is correlated over seconds and
        the log is 26 min long: 40 s windows predict 60 s of dead reckoning to 8.5 m RMS, 80 to
        240 s windows to 4.7-5.1 m; on the simulated 7-min drive 80 s windows leave 5 windows
        and the steering fits 2-2.5 sigma off their truth, 120 s windows miss a 0.8 s steering
        lag).
    """

    speed: Series
    steer: Series
    t_fix: np.ndarray
    xy_fix: np.ndarray
    lever_arm_m: tuple
    lateral_offset_m: float
    wheelbase_m: float
    window_s: float = ODOMETRY_WINDOW_S


class _Problem:
    """The dead-reckoning grid, its windows and the fixes inside them."""

    def __init__(self, inputs: OdometryInputs):
        self.inputs = inputs
        t, z_steer = inputs.speed.t, inputs.steer.at(inputs.speed.t)
        steer_ok = z_steer[1]
        self.t, self.z_speed, self.steer_ok = t, inputs.speed.values, steer_ok
        # segments: runs of grid points with a steering reading and no gap between them
        breaks = np.concatenate(([True], (np.diff(t) > MAX_INTERP_GAP_S) | ~steer_ok[1:] | ~steer_ok[:-1]))
        segment = np.cumsum(breaks) - 1
        segment_start = t[np.flatnonzero(breaks)][segment]
        window = np.where(steer_ok, segment * 10**6 + np.floor((t - segment_start) / inputs.window_s), -1)
        self.window_of_grid = window.astype(np.int64)
        # a fix belongs to a window when both grid points around it do
        after = np.clip(np.searchsorted(t, inputs.t_fix, side="right"), 1, max(len(t) - 1, 1))
        inside = (inputs.t_fix >= t[0]) & (inputs.t_fix <= t[-1]) & (window[after - 1] == window[after]) \
            & (window[after] >= 0)
        speed = np.abs(self.z_speed)
        self.distance_m = np.concatenate(([0.0], np.cumsum((speed[1:] + speed[:-1]) / 2.0 * np.diff(t))))
        keep, labels = [], []
        for w in np.unique(window[after[inside]]):
            mine = np.flatnonzero(inside & (window[after] == w))
            span = np.interp(inputs.t_fix[mine[[0, -1]]], t, self.distance_m)
            if mine.size >= MIN_WINDOW_FIXES and span[1] - span[0] >= ODOMETRY_MIN_WINDOW_DISTANCE_M:
                keep.append(mine)
                labels.append(np.full(mine.size, len(labels)))
        self.n_windows = len(keep)
        self.fix = np.concatenate(keep) if keep else np.zeros(0, np.int64)
        self.fix_window = np.concatenate(labels) if labels else np.zeros(0, np.int64)
        self.t_fix, self.xy_fix = inputs.t_fix[self.fix], inputs.xy_fix[self.fix]
        # grid index where each used window starts
        starts = [np.flatnonzero(window == window[after[rows[0]]])[0] for rows in keep]
        self.start = np.array(starts, dtype=np.int64)

    def track(self, shared: np.ndarray) -> tuple:
        """``(psi (m,), D (m, 2), V (m,), alpha (m,))`` on the grid for the shared parameters.

        The steering readings are interpolated at ``t - o_s`` (the reading whose event time is
        ``t``); where they did not cover the grid without the shift the angle is 0 (those grid
        points are in no window)."""
        k, b, s, c3, steer_offset, _ = shared
        L, lx = self.inputs.wheelbase_m, self.inputs.lateral_offset_m
        z_steer = np.where(self.steer_ok, np.interp(self.t - steer_offset, self.inputs.steer.t,
                                                    self.inputs.steer.values), 0.0)
        alpha = _road_wheel_angle(z_steer, b, s, c3)
        # u = z_v / (1 + k);  V = u / (1 + l tan(alpha) / L);  wz = V tan(alpha) / L
        u = self.z_speed / (1.0 + k)
        speed = u / (1.0 + lx * np.tan(alpha) / L)
        wz = speed * np.tan(alpha) / L
        dt = np.diff(self.t)
        psi = np.concatenate(([0.0], np.cumsum((wz[1:] + wz[:-1]) / 2.0 * dt)))
        velocity = speed[:, None] * np.column_stack((-np.sin(psi), np.cos(psi)))
        d = np.concatenate((np.zeros((1, 2)), np.cumsum((velocity[1:] + velocity[:-1]) / 2.0 * dt[:, None], axis=0)))
        return psi, d, speed, alpha

    def arms(self, shared: np.ndarray) -> np.ndarray:
        """Per fix ``q = D(t) - D(t_w) + R(psi(t)) a`` (n, 2) at its event time ``t = t_fix + o_f``:
        the antenna from its window's start in the frame of the grid's heading; the fix is
        ``p_w + R(phi_w) q``."""
        psi, d, _, _ = self.track(shared)
        t = self.t_fix + shared[5]
        at_fix = np.column_stack([np.interp(t, self.t, column) for column in d.T])
        arm = np.broadcast_to(np.asarray(self.inputs.lever_arm_m, float), at_fix.shape)
        return at_fix - d[self.start[self.fix_window]] + _rotate(np.interp(t, self.t, psi), arm)

    def residual(self, shared: np.ndarray, kept: np.ndarray) -> tuple:
        """``(residual (n, 2), poses (w, 3))``: predicted minus fix for every fix, each window's
        pose ``(p_w, phi_w)`` the rigid alignment of its ``kept`` fixes (:func:`_rigid`)."""
        q = self.arms(shared)
        poses = _rigid(q, self.xy_fix, self.fix_window, kept.astype(float), self.n_windows)
        return poses[self.fix_window, :2] + _rotate(poses[self.fix_window, 2], q) - self.xy_fix, poses


def _road_wheel_angle(z: np.ndarray, b: float, s: float, c3: float) -> np.ndarray:
    """The root alpha of ``b + (1 + s) alpha + c3 alpha^3 = z`` (rad), by Newton's method."""
    alpha = (z - b) / (1.0 + s)
    for _ in range(20 if c3 else 0):
        # alpha -= f / f',  f = b + (1 + s) alpha + c3 alpha^3 - z
        step = (b + (1.0 + s) * alpha + c3 * alpha**3 - z) / (1.0 + s + 3.0 * c3 * alpha**2)
        alpha = alpha - step
        if np.max(np.abs(step), initial=0.0) < 1e-13:
            break
    return alpha


def _rotate(angle: np.ndarray, vector: np.ndarray) -> np.ndarray:
    """``R(angle) vector`` row by row: counter-clockwise rotation, shapes (n,) and (n, 2)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.column_stack((c * vector[:, 0] - s * vector[:, 1], s * vector[:, 0] + c * vector[:, 1]))


def _rigid(q: np.ndarray, f: np.ndarray, window: np.ndarray, weight: np.ndarray, n_windows: int) -> np.ndarray:
    """Least-squares rigid alignment ``f ~ p_w + R(phi_w) q`` in each window (2-D Procrustes),
    weights ``weight`` (n,); returns ``(p_x, p_y, phi)`` per window, shape (w, 3)."""
    def mean(values):
        return np.bincount(window, weight * values, n_windows) / np.bincount(window, weight, n_windows)

    q_mean = np.column_stack((mean(q[:, 0]), mean(q[:, 1])))
    f_mean = np.column_stack((mean(f[:, 0]), mean(f[:, 1])))
    qc, fc = q - q_mean[window], f - f_mean[window]
    # phi = atan2(sum w (q x f), sum w (q . f)) over the centred vectors
    cross = np.bincount(window, weight * (qc[:, 0] * fc[:, 1] - qc[:, 1] * fc[:, 0]), n_windows)
    dot = np.bincount(window, weight * (qc[:, 0] * fc[:, 0] + qc[:, 1] * fc[:, 1]), n_windows)
    phi = np.arctan2(cross, dot)
    # p = mean f - R(phi) mean q
    return np.column_stack((f_mean - _rotate(phi, q_mean), phi))


@dataclass(frozen=True)
class _Solution:
    shared: np.ndarray
    poses: np.ndarray
    kept: np.ndarray
    covariance: np.ndarray
    residual_sigma_m: float


def _scan_bias(problem: _Problem) -> tuple:
    """``(b, k, kept)``: the bias of the scan whose per-window similarity alignments fit best
    (:func:`~kalnav_cli.calibration.lsq.fit_linear`, outliers rejected; no time offsets), the
    speed scale error and the fixes those alignments kept."""
    best = None
    for b in np.radians(np.arange(-ODOMETRY_BIAS_SCAN_DEG, ODOMETRY_BIAS_SCAN_DEG + 1e-9,
                                  ODOMETRY_BIAS_SCAN_STEP_DEG)):
        q = problem.arms(np.array([0.0, b, 0.0, 0.0, 0.0, 0.0]))
        rss, scales, kept = 0.0, [], []
        for w in range(problem.n_windows):
            rows = problem.fix_window == w
            one, zero = np.ones(rows.sum()), np.zeros(rows.sum())
            # fix = p + (a I + b J) q,  x rows then y rows interleaved
            design = np.stack((np.column_stack((one, zero, q[rows, 0], -q[rows, 1])),
                               np.column_stack((zero, one, q[rows, 1], q[rows, 0]))), axis=1).reshape(-1, 4)
            fit = fit_linear(design, problem.xy_fix[rows].reshape(-1), np.zeros(2 * rows.sum(), dtype=np.int64))
            rss += fit.residual_sigma**2 * fit.kept.sum()
            scales.append(np.hypot(*fit.params[2:]))
            kept.append(fit.kept.reshape(-1, 2).all(axis=1))
        if best is None or rss < best[0]:
            best = (rss, b, scales, kept)
    _, b, scales, kept = best
    # fix distance = s * sensor distance, k = 1/s - 1
    return b, 1.0 / float(np.median(scales)) - 1.0, np.concatenate(kept)


def _solve(problem: _Problem, free: np.ndarray, shared0: np.ndarray, kept: np.ndarray) -> _Solution:
    """The fit of the shared parameters (k, b, s, c3, o_s, o_f) marked ``free`` (bool, (6,); the
    rest held at ``shared0``), the windows' poses eliminated (variable projection: each residual
    evaluation aligns every window rigidly), from ``shared0`` (6,) and the fixes ``kept``;
    outliers rejected as in fit_linear. The covariance is that of the free parameters."""
    n_fix, columns = len(problem.t_fix), int(free.sum())

    def shared_of(p):
        shared = shared0.copy()
        shared[free] = p
        return shared

    def residual(p, rows):
        return problem.residual(shared_of(p), rows)[0][rows].reshape(-1)

    def fitted(p, kept):
        return least_squares(residual, p, args=(kept,), method="lm", x_scale=_X_SCALE[free])

    fit = fitted(shared0[free], kept)
    for _ in range(_MAX_PASSES):
        p = fit.x
        r = problem.residual(shared_of(p), kept)[0]
        # robust sigma = 1.4826 median(|r - median r|), per coordinate
        center = np.median(r[kept], axis=0)
        robust = 1.4826 * np.median(np.abs(r[kept] - center), axis=0)
        again = np.all(np.abs(r - center) <= OUTLIER_SIGMAS * robust, axis=1)
        if np.sum(~again) > MAX_OUTLIER_FRACTION * n_fix or np.array_equal(again, kept):
            break
        kept = again
        fit = fitted(p, kept)
    p = fit.x
    r, poses = problem.residual(shared_of(p), kept)
    residual_kept = r[kept].reshape(-1)
    n, n_params = len(residual_kept), columns + 3 * problem.n_windows
    blocks = np.repeat(time_blocks(problem.t_fix[kept]), 2)
    # the profiled Jacobian is J_g with the poses' columns projected out (to first order)
    covariance = fit_covariance(fit.jac, residual_kept, blocks, p, np.ones(n, dtype=bool)).covariance
    # fit_covariance divides the RSS by n - columns; the poses are parameters too
    covariance = covariance * (n - columns) / max(n - n_params, 1)
    return _Solution(shared_of(p), poses, kept, covariance,
                     math.sqrt(float(residual_kept @ residual_kept) / max(n - n_params, 1)))


def odometry_fit(speed_name: str, steering_name: str, inputs: OdometryInputs, fixes_name: str) -> list:
    """Estimates ``speed_name.scale_error``, ``steering_name.bias``, ``scale_error``, ``cubic``,
    ``time_offset_s`` and ``fixes_name.time_offset_s`` from the odometry dead-reckoned against
    fixes (the time offsets against the speed sensor's clock).

    The steering parameters fitted are those :func:`~kalnav_cli.calibration.observability.
    check_steering` supports on the road-wheel angles of a first bias-and-scale fit (moving
    readings in the used windows, no time offsets); the scale error needs
    :data:`~kalnav_cli.calibration.observability.MIN_SCALE_DISTANCE_M` of aligned travel. The
    time offsets are then fitted with them; one beyond
    +-:data:`~kalnav_cli.calibration.observability.ODOMETRY_MAX_TIME_OFFSET_S` or with a sigma
    above :data:`~kalnav_cli.calibration.observability.ODOMETRY_MAX_TIME_OFFSET_SIGMA_S` is undetermined,
    held at zero and the rest refitted.
    """
    problem = _Problem(inputs)
    offset = f", {speed_name} at {inputs.lateral_offset_m:+g} m on body x" if inputs.lateral_offset_m else ""
    method = (f"bicycle model (no gyro) dead-reckoned from {speed_name} and {steering_name}{offset} vs "
              f"{fixes_name} positions in windows of {inputs.window_s:g} s, each window's start pose free")
    distance = float(sum(np.ptp(np.interp(problem.t_fix[problem.fix_window == w], problem.t, problem.distance_m))
                         for w in range(problem.n_windows)))
    distance_note = check_distance(distance, f"{speed_name} scale")
    offset_sensors = (steering_name, fixes_name)
    if problem.n_windows == 0:
        note = (f"no window of {inputs.window_s:g} s with {MIN_WINDOW_FIXES} {fixes_name} fixes and "
                f"{ODOMETRY_MIN_WINDOW_DISTANCE_M:g} m of travel: odometry not calibrated")
        return ([undetermined(speed_name, SCALE, "1", method, note, {"distance_m": distance})]
                + [undetermined(steering_name, name, unit, method, note) for name, unit in STEERING_PARAMETERS]
                + [undetermined(sensor, TIME_OFFSET, "s", method, note) for sensor in offset_sensors])
    b0, k0, kept = _scan_bias(problem)
    first = _solve(problem, np.arange(6) < 3, np.array([k0, b0, 0.0, 0.0, 0.0, 0.0]), kept)
    notes = check_steering(_turn_stats(problem, first))
    free = np.arange(6) < (2 if notes["scale"] else 3 if notes["curve"] else 4)
    solution, sigmas, offset_notes = _with_time_offsets(problem, free, first)
    stats = _turn_stats(problem, solution)
    data = {"windows": problem.n_windows, "fixes": len(problem.t_fix), "rejected_fixes": int((~solution.kept).sum()),
            "distance_m": distance, "span_s": float(sum(np.ptp(problem.t_fix[problem.fix_window == w])
                                                        for w in range(problem.n_windows))),
            "residual_sigma_m": solution.residual_sigma_m,
            "first_window_start_s": float(problem.t[problem.start[0]]),
            "first_window_yaw_rad": float(solution.poses[0, 2])}
    method = f"{method}: {distance:.0f} m in {problem.n_windows} windows, {data['fixes']} fixes"
    speed = undetermined(speed_name, SCALE, "1", method, distance_note, data) if distance_note else \
        Estimate(speed_name, SCALE, "1", float(solution.shared[0]), float(sigmas[0]), method, data)
    steering_data = data | {key: stats[key] for key in ("left", "right", "spread_deg", "max_left_deg",
                                                        "max_right_deg")}
    out = [speed]
    for i, ((name, unit), note) in enumerate(zip(STEERING_PARAMETERS, (notes["bias"], notes["scale"], notes["curve"]))):
        if free[i + 1]:
            out.append(Estimate(steering_name, name, unit, float(solution.shared[i + 1]), float(sigmas[i + 1]),
                                method, steering_data, None, note))
        else:
            out.append(undetermined(steering_name, name, unit, method, note, steering_data))
    for i, (sensor, note) in enumerate(zip(offset_sensors, offset_notes), start=_OFFSETS.start):
        out.append(undetermined(sensor, TIME_OFFSET, "s", method, note, data) if note else
                   Estimate(sensor, TIME_OFFSET, "s", float(solution.shared[i]), float(sigmas[i]), method, data))
    return out


def _with_time_offsets(problem: _Problem, free: np.ndarray, first: _Solution) -> tuple:
    """``(solution, sigmas (6,), notes (2,))``: the parameters ``free`` and the two time offsets
    fitted from ``first``, the offsets first with the linear terms (k, b, s) alone: from a large
    lag, a cubic fitted at once ran to where the reading is not invertible (a slope
    ``1 + s + 3 c3 alpha^2 <= 0`` within the angles driven). An offset with a note
    (:func:`_time_offset_note`) is held at zero and the rest refitted once; ``sigmas`` is NaN for
    a held parameter."""
    start = np.where(free, first.shared, 0.0)
    held = [None, None]
    for _ in range(2):
        fitted = free.copy()
        fitted[_OFFSETS] = [note is None for note in held]
        if fitted[3]:
            linear = fitted & (np.arange(6) != 3)
            start = _solve(problem, linear, start, first.kept).shared
        solution = _solve(problem, fitted, start, first.kept)
        sigmas = np.full(6, np.nan)
        sigmas[fitted] = np.sqrt(np.diag(solution.covariance))
        notes = [note or _time_offset_note(solution.shared[i], sigmas[i])
                 for i, note in zip(range(_OFFSETS.start, _OFFSETS.stop), held)]
        if notes == held:
            break
        held = notes
    return solution, sigmas, notes


def _time_offset_note(value_s: float, sigma_s: float) -> "str | None":
    """Why a fitted time offset is not determined, or None."""
    if not abs(value_s) <= ODOMETRY_MAX_TIME_OFFSET_S:
        return f"the best time shift is beyond +-{ODOMETRY_MAX_TIME_OFFSET_S:g} s: time offset not determined"
    if not sigma_s <= ODOMETRY_MAX_TIME_OFFSET_SIGMA_S:
        return (f"the fit hardly changes with the time shift (sigma {sigma_s:.3g} s > "
                f"{ODOMETRY_MAX_TIME_OFFSET_SIGMA_S:g} s): time offset not determined")
    return None


def _turn_stats(problem: _Problem, solution: _Solution) -> dict:
    """:func:`~kalnav_cli.calibration.observability.turns` of the fitted road-wheel angles of the
    moving readings in the used windows."""
    _, _, _, alpha = problem.track(solution.shared)
    used = np.isin(problem.window_of_grid, problem.window_of_grid[problem.start])
    moving = used & (np.abs(problem.z_speed) >= MIN_SPEED_MPS)
    return turns(alpha[moving])
