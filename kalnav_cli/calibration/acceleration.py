"""A speed sensor's clock against the accelerometer of the gyro's IMU.

The gyro's IMU may give, on the gyro's rows and so on its clock, the accelerometer's forward
specific force ``f`` (m/s^2, body y) and the pitch rate ``q`` (rad/s, nose up positive)
(:data:`~kalnav_cli.config.schema.GYRO_IMU_FIELDS`). Along the body's forward axis

    f = dv/dt + g sin(theta),    theta = theta_0 + integral of q dt,

so the speed changes as ``u(t) = integral of (f - g sin(theta - theta_0)) dt`` up to a constant, a
slow drift (the accelerometer's bias, the pitch's unknown start ``theta_0``, small, and the pitch
rate's bias) and the mounting's scale. The speed sensor ``z`` and ``u`` are resampled to a uniform
grid, both band-passed by the same zero-phase filter (:data:`~kalnav_cli.calibration.observability.
ACCEL_BAND_HZ`: the drift below it, the wheels' drivetrain oscillation above it), and the time
offset fitted as in :func:`~kalnav_cli.calibration.lsq.fit_time_offset`: ``z_bp(t) = a
u_bp(t + lag)``. A pure delay passes a filter applied to both signals unchanged. With the
accelerometer on the gyro's clock, the speed sensor's offset puts it on that clock too.

The fit's rows are 100 Hz samples of a band-limited signal: their misfit is far from white, so
the sigma is scaled by ``sqrt(n / n_eff)`` with ``n_eff = 2 B T`` the independent samples of a
band ``B`` wide over ``T`` seconds.

numpy and scipy only.
"""

from dataclasses import dataclass

import numpy as np
from scipy import signal

from kalnav_cli.calibration.estimates import Estimate, undetermined
from kalnav_cli.calibration.lsq import fit_time_offset
from kalnav_cli.calibration.motion import Series
from kalnav_cli.calibration.observability import (
    ACCEL_BAND_HZ,
    ACCEL_EDGE_S,
    ACCEL_GRID_S,
    ACCEL_MIN_RUN_S,
    check_time_offset,
)
from kalnav_cli.calibration.timing import NAME

#: Standard gravity (m/s^2).
GRAVITY_MPS2 = 9.80665
#: Order of each side of the Butterworth band-pass (applied forward and backward).
_ORDER = 2


@dataclass(frozen=True)
class ImuSeries:
    """The gyro's IMU columns: ``acc_forward`` (m/s^2) and ``pitch_rate`` (rad/s, nose up
    positive), each a :class:`~kalnav_cli.calibration.motion.Series` on the gyro's clock."""

    acc_forward: Series
    pitch_rate: Series


def speed_offset_vs_accelerometer(sensor: str, speed: Series, imu: ImuSeries, imu_name: str) -> Estimate:
    """The time offset of speed sensor ``sensor`` against the accelerometer of ``imu_name``.

    Parameters
    ----------
    sensor : str
    speed : Series
        The sensor's speed readings (m/s).
    imu : ImuSeries
    imu_name : str
        The gyro whose rows carry ``imu`` (its clock is the reference).

    Returns
    -------
    Estimate
        ``time_offset_s`` (s; :mod:`~kalnav_cli.calibration.timing`'s sign convention), not
        determined when no run of shared readings lasts ACCEL_MIN_RUN_S or the fit fails
        :func:`~kalnav_cli.calibration.observability.check_time_offset`.
    """
    method = (f"{sensor} speed vs the integrated forward acceleration of {imu_name}'s IMU (grade from its pitch "
              f"rate), both band-passed {ACCEL_BAND_HZ[0]:g}-{ACCEL_BAND_HZ[1]:g} Hz")
    runs = _runs(speed, imu)
    if not runs:
        note = (f"no {ACCEL_MIN_RUN_S:g} s run of {sensor} readings with {imu_name}'s acc_forward and pitch_rate: "
                "time offset not determined")
        return undetermined(sensor, NAME, "s", method, note)

    def build(lag):
        shifted = [(np.interp(t + lag, t, u), (t + lag >= t[0]) & (t + lag <= t[-1])) for t, _, u in runs]
        design = np.concatenate([u for u, _ in shifted])[:, None]
        return design, np.concatenate([z for _, z, _ in runs]), np.concatenate([v for _, v in shifted])

    inner = np.concatenate([np.abs(t - 0.5 * (t[0] + t[-1])) <= 0.5 * (t[-1] - t[0]) - ACCEL_EDGE_S
                            for t, _, _ in runs])
    lag, sigma = fit_time_offset(build, inner)
    span_s = float(sum(t[-1] - t[0] - 2.0 * ACCEL_EDGE_S for t, _, _ in runs))
    # n_eff = 2 B T;  sigma *= sqrt(n / n_eff)
    effective = 2.0 * (ACCEL_BAND_HZ[1] - ACCEL_BAND_HZ[0]) * span_s
    sigma *= max(1.0, float(np.sqrt(inner.sum() / effective)))
    data = {"runs": len(runs), "span_s": span_s}
    note = check_time_offset(lag, sigma)
    if note:
        return undetermined(sensor, NAME, "s", method, note, data)
    return Estimate(sensor, NAME, "s", lag, sigma, f"{method}: {span_s:.0f} s in {len(runs)} run(s)", data)


def _runs(speed: Series, imu: ImuSeries) -> list:
    """``(t, z_bp, u_bp)`` on the uniform grid of each run of shared readings (each (m,))."""
    start = max(speed.t[0], imu.acc_forward.t[0], imu.pitch_rate.t[0]) if min(
        len(speed.t), len(imu.acc_forward.t), len(imu.pitch_rate.t)) >= 2 else np.inf
    end = min(speed.t[-1], imu.acc_forward.t[-1], imu.pitch_rate.t[-1]) if np.isfinite(start) else -np.inf
    if end - start < ACCEL_MIN_RUN_S:
        return []
    grid = np.arange(start, end, ACCEL_GRID_S)
    (z, z_ok), (f, f_ok), (q, q_ok) = (s.at(grid) for s in (speed, imu.acc_forward, imu.pitch_rate))
    ok = z_ok & f_ok & q_ok
    edges = np.diff(np.concatenate(([0], ok.astype(np.int8), [0])))
    b, a = signal.butter(_ORDER, ACCEL_BAND_HZ, btype="bandpass", fs=1.0 / ACCEL_GRID_S)
    runs = []
    for first, stop in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):
        if (stop - first - 1) * ACCEL_GRID_S < ACCEL_MIN_RUN_S:
            continue
        piece = slice(first, stop)
        # theta - theta_0 = integral of q dt;  u = integral of (f - g sin(theta - theta_0)) dt
        theta = _integral(q[piece])
        u = _integral(f[piece] - GRAVITY_MPS2 * np.sin(theta))
        runs.append((grid[piece], signal.filtfilt(b, a, z[piece]), signal.filtfilt(b, a, u)))
    return runs


def _integral(rate: np.ndarray) -> np.ndarray:
    """The trapezoidal integral over the grid from its first sample (shape (m,)): a running sum
    would be half a step ahead, half a step of lag."""
    # I_k = sum_{j<k} (r_j + r_{j+1}) h / 2
    return np.concatenate(([0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1])) * ACCEL_GRID_S))
