"""Batch calibration fits (issue 5): known simulated errors recovered, observability reported."""

import functools
import math
from dataclasses import replace

import numpy as np
import pytest

from kalnav_cli.calibration import Calibration, SensorInfo, calibrate_readings, odometry
from kalnav_cli.calibration.observability import heading_coverage_deg
from kalnav_cli.core.angles import wrap
from kalnav_cli.errors import KalnavError
from kalnav_cli.models.correction import deviation
from kalnav_cli.models.registry import MAX_FIELDS, SENSOR_TYPES
from kalnav_cli.sim import (
    SAMPLE_SENSORS,
    Scenario,
    SensorSpec,
    simulate,
    stop,
    straight,
)
from kalnav_cli.sim.faults import clock_skew
from kalnav_cli.sim.scenarios import CALIBRATION

DEG = math.pi / 180.0
SEED = 1
WHEELBASE_M = CALIBRATION.vehicle.wheelbase_m
SENSORS = {name: SensorInfo(name, CALIBRATION.vehicle.gps_lever_arm_body_m if name == "gps" else (0.0, 0.0, 0.0))
           for name in SENSOR_TYPES}

#: The errors of the calibration scenario: (sensor, parameter) -> true value (SI, rad).
TRUTH = {
    ("encoder", "scale_error"): 0.03,
    ("doppler", "scale_error"): -0.02,
    ("steering", "bias"): 1.5 * DEG,
    ("steering", "scale_error"): -0.05,
    ("steering", "cubic"): -1.0,
    ("gyro", "bias"): 0.5 * DEG,
    ("compass", "bias"): 4.0 * DEG,
    ("compass", "deviation_a1"): 2.0 * DEG,
    ("compass", "deviation_b1"): -1.5 * DEG,
    ("compass", "deviation_a2"): 1.0 * DEG,
    ("compass", "deviation_b2"): 0.8 * DEG,
    ("ahrs", "pitch_bias"): 0.3 * DEG,
    ("ahrs", "roll_bias"): -0.2 * DEG,
    ("ahrs", "yaw_bias"): 1.0 * DEG,
    ("ahrs", "yaw_deviation_a1"): 0.0,
    ("ahrs", "yaw_deviation_b2"): 0.0,
}

#: The issue's absolute tolerances.
TOLERANCE = {
    ("encoder", "scale_error"): 0.003,
    ("steering", "bias"): 0.15 * DEG,
    ("compass", "bias"): 0.5 * DEG,
    ("gyro", "bias"): 0.05 * DEG,
}

#: Recovered time offsets must lie this close to the injected ones (s).
TIME_OFFSET_TOLERANCE_S = 0.02


def readings_of(log: dict) -> dict:
    """Converted readings per sensor, as the pipeline hands them over (Doppler slant removed)."""
    out = {}
    for name in dict.fromkeys(np.asarray(log["sensor"]).tolist()):
        rows = np.asarray(log["sensor"]) == name
        values = np.full((rows.sum(), MAX_FIELDS), np.nan)
        for j, field in enumerate(SENSOR_TYPES[name].fields):
            values[:, j] = log[field][rows]
        if name == "doppler":
            values /= math.cos(math.radians(CALIBRATION.vehicle.doppler_slant_deg))
        out[name] = (log["t"][rows], values)
    return out


def truth_track(truth: dict) -> tuple:
    """The simulator's truth as a reference track (t, states (m, 8))."""
    return truth["t"], np.column_stack([truth[k] for k in ("x", "y", "z", "v", "pitch", "roll", "yaw", "wz")])


@functools.cache
def calibration_run():
    return simulate(CALIBRATION, SEED)


@functools.cache
def calibrated() -> Calibration:
    run = calibration_run()
    return calibrate_readings(readings_of(run.log), SENSORS, WHEELBASE_M, reference=truth_track(run.truth))


def calibrate(log: dict, reference=None) -> Calibration:
    return calibrate_readings(readings_of(log), SENSORS, WHEELBASE_M, reference=reference)


# --- known errors ---------------------------------------------------------------------------------


@pytest.mark.parametrize("key", list(TRUTH), ids=lambda k: ".".join(k))
def test_each_known_error_is_recovered_within_3_sigma(key):
    estimate = calibrated().get(*key)
    assert estimate.determined, estimate.note
    assert 0.0 < estimate.sigma and abs(estimate.value - TRUTH[key]) <= 3.0 * estimate.sigma, (
        estimate.value, estimate.sigma, TRUTH[key])


@pytest.mark.parametrize("key", list(TOLERANCE), ids=lambda k: ".".join(k))
def test_the_issue_tolerances_hold(key):
    estimate = calibrated().get(*key)
    assert abs(estimate.value - TRUTH[key]) <= TOLERANCE[key]
    assert 3.0 * estimate.sigma <= TOLERANCE[key]  # the fit itself is good enough to tell


def test_estimates_say_how_they_were_made_and_suggest_sigmas():
    cal = calibrated()
    encoder = cal.get("encoder", "scale_error")
    assert encoder.method.startswith("encoder distance vs gps positions in windows of 40 s, heading from gyro")
    assert encoder.data["distance_m"] > 2500.0 and encoder.data["windows"] >= 8
    compass = cal.get("compass", "bias")
    assert compass.data["coverage_deg"] == 360.0
    # the misfit of a fit is the sensor's sigma: compass 2 deg, gyro 0.3 deg/s, steering 0.5 deg
    assert compass.suggested_sigma == pytest.approx(2.0 * DEG, rel=0.15)
    assert cal.get("gyro", "bias").suggested_sigma == pytest.approx(0.3 * DEG, rel=0.1)
    assert cal.get("steering", "bias").suggested_sigma == pytest.approx(0.5 * DEG, rel=0.15)
    assert cal.get("ahrs", "pitch_bias").suggested_sigma == pytest.approx(0.5 * DEG, rel=0.15)


def test_the_known_log_raises_no_observability_warning():
    assert calibrated().warnings == ()


def test_without_a_reference_ahrs_pitch_and_roll_are_undetermined_and_the_rest_unchanged():
    cal = calibrate(calibration_run().log)
    pitch = cal.get("ahrs", "pitch_bias")
    assert not pitch.determined and pitch.sigma is None
    assert pitch.note.startswith("no attitude reference")
    assert [w.split(":")[0] for w in cal.warnings] == ["ahrs.pitch_bias", "ahrs.roll_bias"]
    # the raw-sensor fits do not use the reference: same values with and without it
    assert cal.get("compass", "bias").value == calibrated().get("compass", "bias").value


# --- time offsets ---------------------------------------------------------------------------------


@pytest.mark.parametrize("sensor,late_s", [("doppler", 0.2), ("steering", -0.15), ("compass", 0.1), ("gps", 0.3)])
def test_a_shifted_sensor_clock_is_recovered_as_its_time_offset(sensor, late_s):
    cal = calibrate(clock_skew(calibration_run().log, sensor, late_s))
    offset = cal.get(sensor, "time_offset_s")
    # a clock running late_s late needs time_offset_s = -late_s (event time = logged + offset)
    assert offset.determined, offset.note
    assert abs(offset.value + late_s) <= TIME_OFFSET_TOLERANCE_S and abs(offset.value + late_s) <= 3.0 * offset.sigma


def test_unshifted_sensors_have_time_offsets_near_zero():
    cal = calibrated()
    for sensor in ("doppler", "steering", "compass", "ahrs", "gps"):
        offset = cal.get(sensor, "time_offset_s")
        assert abs(offset.value) <= 3.0 * offset.sigma and offset.sigma < TIME_OFFSET_TOLERANCE_S, sensor


# --- observability --------------------------------------------------------------------------------


STRAIGHT = Scenario(
    name="straight",
    duration_s=240.0,
    legs=(stop(15.0), straight(1200.0, 12.0), stop(15.0), straight(1000.0, 12.0)),
    sensors=tuple(replace(s, at_stops=(1,)) if s.name == "survey" else s for s in CALIBRATION.sensors),
    vehicle=CALIBRATION.vehicle,
    grid_rate_hz=200.0,
)


@functools.cache
def straight_drive() -> Calibration:
    return calibrate(simulate(STRAIGHT, SEED).log)


def test_a_straight_drive_weakens_steering_and_leaves_compass_deviation_unfitted():
    cal = straight_drive()
    bias = cal.get("steering", "bias")
    assert bias.determined and bias.note.endswith("no turns to both sides (0 readings left, 0 right beyond 2 deg; "
                                                  "need 20 each): steering bias weakly determined")
    scale = cal.get("steering", "scale_error")
    assert not scale.determined and scale.note.endswith("steering scale not determined")
    assert not cal.get("steering", "cubic").determined
    deviation_a1 = cal.get("compass", "deviation_a1")
    assert not deviation_a1.determined
    assert deviation_a1.note.startswith("fewer than a full turn (heading coverage ")
    assert deviation_a1.note.endswith(" of 360 deg): compass deviation not fitted")
    assert "the bias includes the deviation" in cal.get("compass", "bias").note
    # what a straight drive does determine is still there, and right
    assert abs(cal.get("encoder", "scale_error").value - 0.03) <= 0.003
    assert abs(cal.get("gyro", "bias").value - 0.5 * DEG) <= 0.05 * DEG


def test_without_gps_or_survey_the_scales_are_not_determined():
    log = calibration_run().log
    keep = ~np.isin(log["sensor"], ["gps", "survey"])
    cal = calibrate({k: v[keep] for k, v in log.items()})
    encoder = cal.get("encoder", "scale_error")
    assert (encoder.value, encoder.sigma) == (None, None)
    assert encoder.note == "no GPS or survey points: encoder scale not determined"
    doppler = cal.get("doppler", "scale_error")
    assert not doppler.determined and doppler.note.startswith("encoder scale not determined: doppler known only "
                                                              "relative to it ((1 + k) / (1 + k_encoder) = 0.95")
    # without GPS no absolute heading: the compass is not calibrated, the steering still is
    assert cal.get("compass", "bias").note.startswith("no absolute heading")
    assert "encoder (scale not corrected)" in cal.get("steering", "bias").method


def test_without_a_stop_the_gyro_bias_is_not_determined():
    legs = tuple(leg for leg in CALIBRATION.legs if not leg.is_stop)
    sensors = tuple(s for s in CALIBRATION.sensors if s.name != "survey")
    moving = replace(CALIBRATION, name="no-stop", legs=legs, sensors=sensors, duration_s=320.0)  # route ends 325.7 s
    cal = calibrate(simulate(moving, SEED).log)
    gyro = cal.get("gyro", "bias")
    assert not gyro.determined and gyro.note == "no stationary period: gyro bias not determined"
    assert cal.get("steering", "bias").method.endswith("above 3 m/s") and "gyro (bias not removed)" in \
        cal.get("steering", "bias").method


def test_a_log_of_survey_points_only_needs_three_of_them():
    log = calibration_run().log
    keep = log["sensor"] != "gps"
    cal = calibrate({k: v[keep] for k, v in log.items()})
    assert cal.get("encoder", "scale_error").note == "no GPS and 2 survey points (need 3): encoder scale not determined"


# --- inputs -----------------------------------------------------------------------------------------


def test_readings_of_an_unconfigured_sensor_are_an_error_naming_it():
    readings = readings_of(calibration_run().log)
    with pytest.raises(KalnavError, match="readings of sensor 'gps', which is not configured"):
        calibrate_readings(readings, {n: s for n, s in SENSORS.items() if n != "gps"}, WHEELBASE_M)
    with pytest.raises(KalnavError, match=r"reference: expected t \(m,\) and states \(m, 8\)"):
        calibrate_readings(readings, SENSORS, WHEELBASE_M, reference=(np.zeros(3), np.zeros((3, 7))))


def test_heading_coverage_counts_sectors_with_readings():
    assert heading_coverage_deg(np.radians(np.arange(0.0, 360.0, 1.0))) == 360.0
    assert heading_coverage_deg(np.radians(np.arange(0.0, 90.0, 1.0))) == 90.0
    assert heading_coverage_deg(np.radians([0.0, 0.1, 20.0])) == 0.0  # fewer than 3 readings per sector


# --- simulator additions ----------------------------------------------------------------------------


def test_simulated_deviation_and_cubic_follow_their_formulas():
    quiet = {spec.name: replace(spec, sigma_si=(1e-9,) * spec.dim, dropout_fraction=0.0, outlier_fraction=0.0)
             for spec in CALIBRATION.sensors}
    run = simulate(replace(CALIBRATION, sensors=tuple(quiet.values())), SEED)
    log, truth = run.log, run.truth
    compass = log["sensor"] == "compass"
    yaw = np.interp(log["t"][compass], truth["t"], np.unwrap(truth["yaw"]))
    dev = deviation(yaw, quiet["compass"].deviation_si)[0]
    np.testing.assert_allclose(wrap(log["yaw"][compass] - yaw - 4.0 * DEG - dev), 0.0, atol=2e-3)
    assert np.ptp(dev) > 4.0 * DEG
    # steering at the truth's times (both 10 Hz from 0 s): z = b + (1 + k) alpha + c3 alpha^3
    steering = log["sensor"] == "steering"
    at = np.searchsorted(truth["t"], log["t"][steering])
    moving = truth["v"][at] > 3.0
    alpha = np.arctan(WHEELBASE_M * truth["wz"][at] / np.where(moving, truth["v"][at], 1.0))[moving]
    expected = 1.5 * DEG + 0.95 * alpha - 1.0 * alpha**3
    np.testing.assert_allclose(log["steer"][steering][moving], expected, atol=1e-6)
    assert np.abs(alpha).max() > 10.0 * DEG


def test_default_sensor_specs_add_no_curve():
    assert all(spec.cubic_error == 0.0 and spec.deviation_si == () for spec in SAMPLE_SENSORS.values())
    with pytest.raises(Exception, match=r"sensors.gyro.deviation_si: only for a sensor with a yaw field"):
        replace(CALIBRATION, sensors=(SensorSpec("gyro", 20.0, (0.01,), deviation_si=(0.1, 0.0)),))


# --- without a gyro: the odometry fit --------------------------------------------------------------


#: The readings the gyro-free fit must do without: every yaw-rate and heading sensor, and the Doppler.
NO_GYRO = ("gyro", "compass", "ahrs", "doppler")


def without(log: dict, sensors) -> dict:
    keep = ~np.isin(log["sensor"], list(sensors))
    return {k: v[keep] for k, v in log.items()}


@functools.cache
def gyro_free() -> Calibration:
    return calibrate(without(calibration_run().log, NO_GYRO))


@pytest.mark.parametrize("key", [("encoder", "scale_error"), ("steering", "bias")], ids=lambda k: ".".join(k))
def test_without_a_gyro_the_odometry_fit_recovers_encoder_scale_and_steering_bias(key):
    estimate = gyro_free().get(*key)
    assert estimate.method.startswith("bicycle model (no gyro) dead-reckoned from encoder and steering vs gps "
                                      "positions in windows of 40 s, each window's start pose free")
    assert estimate.note is None
    assert abs(estimate.value - TRUTH[key]) <= TOLERANCE[key]
    assert 0.0 < estimate.sigma and abs(estimate.value - TRUTH[key]) <= 3.0 * estimate.sigma, (
        estimate.value, estimate.sigma, TRUTH[key])


def test_without_a_gyro_the_steering_scale_and_cubic_are_fitted_and_the_time_offsets_are_near_zero():
    cal = gyro_free()
    for name in ("scale_error", "cubic"):
        estimate = cal.get("steering", name)
        assert abs(estimate.value - TRUTH[("steering", name)]) <= 3.0 * estimate.sigma, name
    assert cal.get("steering", "bias").data["left"] >= 20 and cal.get("steering", "bias").data["right"] >= 20
    assert cal.get("encoder", "scale_error").data["windows"] >= 8
    for sensor in ("steering", "gps"):  # against the encoder's clock, which the simulator shares
        offset = cal.get(sensor, "time_offset_s")
        assert offset.method.startswith("bicycle model (no gyro)")
        assert abs(offset.value) <= 3.0 * offset.sigma and offset.sigma < 0.1, sensor
    assert cal.warnings == ()


@pytest.mark.parametrize("sensor,late_s", [("steering", 0.8), ("gps", -0.3)])
def test_without_a_gyro_a_shifted_steering_or_gps_clock_is_recovered_as_its_time_offset(sensor, late_s):
    """The odometry fit's time offsets (Victoria Park's steering lags by 0.8 s); beyond the gyro
    fits' +-0.5 s."""
    cal = calibrate(clock_skew(without(calibration_run().log, NO_GYRO), sensor, late_s))
    offset = cal.get(sensor, "time_offset_s")
    assert offset.determined, offset.note
    assert abs(offset.value + late_s) <= 3.0 * offset.sigma and offset.sigma < 0.1, (offset.value, offset.sigma)
    # the other parameters as without the shift
    bias = cal.get("steering", "bias")
    assert abs(bias.value - TRUTH[("steering", "bias")]) <= 3.0 * bias.sigma


def test_an_odometry_time_offset_beyond_its_range_or_too_uncertain_is_not_determined():
    assert odometry._time_offset_note(0.8, 0.15) is None
    assert odometry._time_offset_note(2.5, 0.01) == ("the best time shift is beyond +-2 s: time offset not "
                                                     "determined")
    assert odometry._time_offset_note(0.3, 0.25) == ("the fit hardly changes with the time shift (sigma 0.25 s "
                                                     "> 0.2 s): time offset not determined")
    assert odometry._time_offset_note(float("nan"), 0.1) is not None


def test_the_odometry_window_is_a_parameter_of_the_fit():
    """The gyro-free fit's dead-reckoning horizon (Victoria Park: see OdometryInputs.window_s): 80 s
    windows halve the windows of the 420 s drive and still find the encoder scale."""
    readings = readings_of(without(calibration_run().log, NO_GYRO))
    long = calibrate_readings(readings, SENSORS, WHEELBASE_M, odometry_window_s=80.0).get("encoder", "scale_error")
    assert "positions in windows of 80 s, each window's start pose free" in long.method
    assert long.data["windows"] == 5 and gyro_free().get("encoder", "scale_error").data["windows"] == 10
    assert abs(long.value - TRUTH[("encoder", "scale_error")]) <= min(TOLERANCE[("encoder", "scale_error")],
                                                                      3.0 * long.sigma)
    with pytest.raises(KalnavError, match=r"^odometry_window_s \(--odometry-window-s\): must be > 0 s, got 0$"):
        calibrate_readings(readings, SENSORS, WHEELBASE_M, odometry_window_s=0.0)


def test_a_wheel_off_the_centreline_is_modelled_by_its_lateral_offset():
    """The encoder moved to a rear-left wheel 0.76 m from the centreline reads V + wz l, l = -0.76 m."""
    run = calibration_run()
    log = without(run.log, NO_GYRO)
    encoder = log["sensor"] == "encoder"
    wz = np.interp(log["t"][encoder], run.truth["t"], run.truth["wz"])
    log["v"] = log["v"].copy()
    # z = (1 + k) (V + wz l)
    log["v"][encoder] += (1.0 + TRUTH[("encoder", "scale_error")]) * wz * -0.76
    sensors = SENSORS | {"encoder": SensorInfo("encoder", lateral_offset_m=-0.76)}
    modelled = calibrate_readings(readings_of(log), sensors, WHEELBASE_M)
    for key in (("encoder", "scale_error"), ("steering", "bias")):
        estimate = modelled.get(*key)
        assert abs(estimate.value - TRUTH[key]) <= min(TOLERANCE[key], 3.0 * estimate.sigma)
        # the same as with the encoder on the centreline, but for the steering noise in wz
        assert abs(estimate.value - gyro_free().get(*key).value) <= 0.3 * estimate.sigma
    assert "encoder at -0.76 m on body x" in modelled.get("encoder", "scale_error").method
    # ignored, the offset's heading-rate error V l tan(alpha)^2 / L^2 (one sign in both turns)
    # moves the steering bias by more than a sigma (the time offsets, free, take up part of it)
    # and the fit is worse
    ignored = calibrate_readings(readings_of(log), SENSORS, WHEELBASE_M).get("steering", "bias")
    bias = modelled.get("steering", "bias")
    assert abs(ignored.value - bias.value) > bias.sigma
    assert ignored.data["residual_sigma_m"] > bias.data["residual_sigma_m"]


def test_without_a_gyro_or_fixes_the_odometry_is_not_calibrated():
    cal = calibrate(without(calibration_run().log, NO_GYRO + ("gps", "survey")))
    assert cal.get("encoder", "scale_error").note == "no GPS or survey points: encoder scale not determined"
    bias = cal.get("steering", "bias")
    assert (bias.value, bias.note) == (None, "no gyro, and no GPS or survey points: steering not calibrated")
