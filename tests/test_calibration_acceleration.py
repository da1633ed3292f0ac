"""A speed sensor's clock against the accelerometer of the gyro's IMU
(kalnav_cli.calibration.acceleration) and its use by calibrate_readings: synthetic, seeded."""

import numpy as np
import pytest

from kalnav_cli.calibration import SensorInfo, calibrate_readings
from kalnav_cli.calibration.acceleration import GRAVITY_MPS2, ImuSeries, speed_offset_vs_accelerometer
from kalnav_cli.calibration.motion import Series

#: The speed sensor's stamps run this far behind the IMU's clock (s): offset = -LATE.
LATE_S = 0.04


def drive(seed: int = 3, span_s: float = 60.0):
    """A straight drive north: speed 10 m/s plus 0.1-1 Hz swings; a hill (pitch 2 deg swings
    over 20 s) and the body's pitching (0.5 deg, 3 s) the accelerometer feels; accelerometer
    bias 0.05 m/s^2, pitch-rate bias 0.01 deg/s. Returns t_imu (100 Hz), f, q, t_speed (83 Hz), the true speed at t_speed."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, span_s, 0.01)
    periods = (1.3, 2.1, 3.4, 5.5, 8.9)
    speed = lambda s: 10.0 + sum(0.3 * np.sin(2 * np.pi * s / p + k) for k, p in enumerate(periods))
    accel = lambda s: sum(0.3 * 2 * np.pi / p * np.cos(2 * np.pi * s / p + k) for k, p in enumerate(periods))
    # the hill, and the body pitching 0.5 deg with a 3 s period (in the fit's band)
    theta = np.radians(2.0) * np.sin(2 * np.pi * t / 20.0) + np.radians(0.5) * np.sin(2 * np.pi * t / 3.0 + 1.0)
    q = (np.radians(2.0) * 2 * np.pi / 20.0 * np.cos(2 * np.pi * t / 20.0)
         + np.radians(0.5) * 2 * np.pi / 3.0 * np.cos(2 * np.pi * t / 3.0 + 1.0) + np.radians(0.01))
    # f = dv/dt + g sin(theta) + bias + noise
    f = accel(t) + GRAVITY_MPS2 * np.sin(theta) + 0.05 + rng.normal(0.0, 0.02, t.size)
    t_speed = np.arange(0.0, span_s, 0.012)
    return t, f, q + rng.normal(0.0, 1e-4, t.size), t_speed, speed(t_speed)


def test_the_speed_sensors_lateness_is_found_against_the_accelerometer():
    t, f, q, t_speed, v = drive()
    # a reading stamped at t_s measured the speed at t_s - LATE
    stamped = Series(t_speed + LATE_S, np.round(v / 0.0028) * 0.0028)  # quantised like wheel speeds
    estimate = speed_offset_vs_accelerometer("encoder", stamped, ImuSeries(Series(t, f), Series(t, q)), "gyro")
    assert estimate.determined and estimate.name == "time_offset_s"
    assert estimate.value == pytest.approx(-LATE_S, abs=0.003)
    assert 0.0 < estimate.sigma < 0.01
    assert estimate.data == {"runs": 1, "span_s": pytest.approx(49.97, abs=0.05)}


def test_without_the_grade_from_the_pitch_rate_the_pitching_stays_as_misfit():
    """The same drive with a zero pitch rate: the pitching's g sin(theta) stays in the
    acceleration, uncorrelated with the speed here, so it widens the sigma tenfold."""
    t, f, q, t_speed, v = drive()
    without = speed_offset_vs_accelerometer("encoder", Series(t_speed + LATE_S, v),
                                            ImuSeries(Series(t, f), Series(t, np.zeros_like(q))), "gyro")
    with_grade = speed_offset_vs_accelerometer("encoder", Series(t_speed + LATE_S, v),
                                               ImuSeries(Series(t, f), Series(t, q)), "gyro")
    print(f"without the pitch rate {without.value:+.4f} +- {without.sigma:.4f} s, with it "
          f"{with_grade.value:+.4f} +- {with_grade.sigma:.4f} s")
    assert with_grade.value == pytest.approx(-LATE_S, abs=1e-3)
    assert without.sigma > 10.0 * with_grade.sigma


def test_a_short_or_gapped_log_leaves_the_offset_undetermined():
    t, f, q, t_speed, v = drive(span_s=15.0)
    estimate = speed_offset_vs_accelerometer("encoder", Series(t_speed, v), ImuSeries(Series(t, f), Series(t, q)),
                                             "gyro")
    assert not estimate.determined
    assert estimate.note == ("no 20 s run of encoder readings with gyro's acc_forward and pitch_rate: "
                             "time offset not determined")
    t, f, q, t_speed, v = drive(span_s=40.0)
    gap = (t_speed < 15.0) | (t_speed > 25.0)  # two 15 s runs
    estimate = speed_offset_vs_accelerometer("encoder", Series(t_speed[gap], v[gap]),
                                             ImuSeries(Series(t, f), Series(t, q)), "gyro")
    assert not estimate.determined and estimate.note.startswith("no 20 s run")


def test_calibrate_readings_moves_the_speed_sensor_before_the_gps_fit():
    """The encoder 0.04 s late, the gps fixes 0.1 s late against the IMU's clock: with the IMU
    columns the encoder's offset is fitted, and the gps offset is on the IMU's clock (-0.1);
    without them it is on the encoder's (-0.06)."""
    t, f, q, t_speed, v = drive(seed=5)
    rng = np.random.default_rng(7)
    distance = np.concatenate(([0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t_speed))))
    t_fix = np.arange(1.0, 59.0, 0.1)
    y_fix = np.interp(t_fix, t_speed, distance) + rng.normal(0.0, 0.05, t_fix.size)
    pad = lambda *columns: np.column_stack(columns + (np.full(len(columns[0]), np.nan),) * (3 - len(columns)))
    readings = {"encoder": (t_speed + LATE_S, pad(v)),
                "gyro": (t, pad(np.zeros_like(t))),
                "gps": (t_fix + 0.1, pad(np.zeros_like(t_fix), y_fix, np.zeros_like(t_fix)))}
    sensors = {"encoder": SensorInfo("encoder"), "gyro": SensorInfo("gyro"), "gps": SensorInfo("gps")}
    imu = {"gyro": ImuSeries(Series(t, f), Series(t, q))}
    timed = calibrate_readings(readings, sensors, 2.7, imu=imu)
    untimed = calibrate_readings(readings, sensors, 2.7)
    assert timed.get("encoder", "time_offset_s").value == pytest.approx(-LATE_S, abs=0.004)
    assert timed.get("gps", "time_offset_s").value == pytest.approx(-0.1, abs=0.004)
    assert untimed.get("gps", "time_offset_s").value == pytest.approx(-0.1 + LATE_S, abs=0.004)
    assert [e.name for e in untimed.estimates if e.sensor == "encoder"] == ["scale_error"]
    assert timed.get("encoder", "scale_error").value == pytest.approx(0.0, abs=1e-3)
