"""The simulator: exact kinematics, sensor noise and errors, long-format log, determinism."""

import functools
import json
import math
import tomllib
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import pytest

from kalnav_cli import __version__
from kalnav_cli.core.angles import wrap
from kalnav_cli.core.rotation import rotation_nav_body
from kalnav_cli.errors import ModelError
from kalnav_cli.models.registry import ALL_FIELDS, SENSOR_TYPES
from kalnav_cli.sim import SAMPLE_SENSORS, SCENARIOS, TRUTH_COLUMNS, simulate, stop, straight, turn
from kalnav_cli.sim.kinematics import body_to_nav, truth_on_grid

CLEAN = SCENARIOS["clean"]
DEG = math.pi / 180.0
DEFAULT_TOML = Path(__file__).resolve().parent.parent / "kalnav_cli" / "config" / "default.toml"


SEEDS = {"urban": 1, "hilly": 2, "clean": 7, "bench": 0, "calibration": 1, "poor_heading": 1}


@functools.cache
def run_of(name):
    """The simulation of a built-in scenario with its test seed (computed once)."""
    return simulate(name, SEEDS[name])


@functools.cache
def grid_of(name):
    """The fine-grid truth of a built-in scenario (computed once)."""
    return truth_on_grid(SCENARIOS[name])


@pytest.fixture
def clean_truth():
    return grid_of("clean")


@pytest.fixture
def clean_run():
    return run_of("clean")


@pytest.fixture
def urban_run():
    return run_of("urban")


def rows_of(log, name):
    """Row mask, grid indices (1 kHz) and field values of sensor ``name``."""
    mask = log["sensor"] == name
    index = np.round(log["t"][mask] * 1000.0).astype(int)
    values = np.column_stack([log[f][mask] for f in SENSOR_TYPES[name].fields])
    return mask, index, values


# --- determinism ------------------------------------------------------------------------------


def test_same_seed_gives_identical_output_and_other_seeds_differ(clean_run):
    again = simulate(CLEAN, 7)
    other = simulate("clean", 8)
    for column in clean_run.log:
        np.testing.assert_array_equal(again.log[column], clean_run.log[column])
    for column in clean_run.truth:
        np.testing.assert_array_equal(again.truth[column], clean_run.truth[column])
    assert json.dumps(again.metadata) == json.dumps(clean_run.metadata)
    np.testing.assert_array_equal(other.log["t"], clean_run.log["t"])  # same schedule, no dropouts
    assert not np.array_equal(np.nan_to_num(other.log["v"]), np.nan_to_num(clean_run.log["v"]))
    np.testing.assert_array_equal(other.truth["x"], clean_run.truth["x"])  # truth needs no seed


def test_metadata_is_json_and_records_every_parameter(clean_run):
    meta = clean_run.metadata
    assert json.loads(json.dumps(meta)) == meta
    assert meta["scenario"] == "clean" and meta["seed"] == 7 and meta["kalnav_version"] == __version__
    assert meta["parameters"] == json.loads(json.dumps(asdict(CLEAN)))
    assert meta["parameters"]["sensors"][6]["sigma_si"] == [1.5, 1.5, 3.0]
    assert meta["route"]["stops_s"][1] == pytest.approx([59.0015, 74.0015], abs=1e-3)
    assert meta["sensors"]["gps"] == {"rows": 181, "scheduled": 181, "dropped": 0, "in_outage": 0, "outlier_t_s": []}


# --- kinematics -------------------------------------------------------------------------------


def test_body_to_nav_equals_the_core_rotation_matrix():
    rng = np.random.default_rng(0)
    angles = rng.uniform(-1.2, 1.2, size=(20, 3))
    vectors = rng.normal(size=(20, 3))
    got = body_to_nav(angles[:, 0], angles[:, 1], angles[:, 2], vectors)
    want = np.array([rotation_nav_body(*a) @ v for a, v in zip(angles, vectors)])
    np.testing.assert_allclose(got, want, atol=1e-14)


def test_position_derivative_is_speed_along_body_forward_axis(clean_truth):
    tr, h = clean_truth, 1e-3
    fd_velocity = (tr.position_nav_m[2:] - tr.position_nav_m[:-2]) / (2 * h)
    p, y, v = tr.pitch_rad[1:-1], tr.yaw_rad[1:-1], tr.speed_mps[1:-1]
    # r' = V [-sps cth, cps cth, sth]
    forward = np.column_stack((-np.sin(y) * np.cos(p), np.cos(y) * np.cos(p), np.sin(p)))
    np.testing.assert_allclose(fd_velocity, v[:, None] * forward, atol=2e-5)
    assert tr.speed_mps.max() == pytest.approx(12.0)


def test_body_rate_is_E_times_finite_difference_euler_rates(clean_truth):
    tr, h = clean_truth, 1e-3
    angles = np.column_stack((tr.pitch_rad, tr.roll_rad, tr.yaw_rad))
    rates = (angles[2:] - angles[:-2]) / (2 * h)
    th, ph = tr.pitch_rad[1:-1], tr.roll_rad[1:-1]
    # w_b = E @ [thetadot, phidot, psidot], E = [[cph, 0, -sph cth], [0, 1, sth], [sph, 0, cph cth]]
    w = np.column_stack(
        (
            np.cos(ph) * rates[:, 0] - np.sin(ph) * np.cos(th) * rates[:, 2],
            rates[:, 1] + np.sin(th) * rates[:, 2],
            np.sin(ph) * rates[:, 0] + np.cos(ph) * np.cos(th) * rates[:, 2],
        )
    )
    np.testing.assert_allclose(tr.angular_velocity_body_radps[1:-1], w, atol=1e-6)
    assert np.abs(tr.angular_velocity_body_radps[:, :2]).max() > 1e-3  # terrain rolls and pitches


def test_steering_is_the_bicycle_angle(clean_truth):
    tr = clean_truth
    moving = tr.speed_mps > 0.05
    wz = tr.angular_velocity_body_radps[:, 2]
    np.testing.assert_allclose(
        np.tan(tr.steer_rad[moving]), 2.7 * wz[moving] / tr.speed_mps[moving], rtol=1e-9, atol=1e-12
    )
    assert np.abs(tr.steer_rad).max() > 10 * DEG


def test_position_integration_error_is_far_below_a_millimetre():
    short = replace(CLEAN, duration_s=80.0)
    coarse = truth_on_grid(short)
    fine = truth_on_grid(replace(short, grid_rate_hz=4000.0))
    np.testing.assert_allclose(fine.position_nav_m[::4], coarse.position_nav_m, atol=1e-4)
    assert np.linalg.norm(coarse.position_nav_m[-1]) > 250.0


def test_speed_changes_respect_acceleration_and_jerk_limits(clean_truth):
    h = 1e-3
    accel = np.diff(clean_truth.speed_mps) / h
    jerk = np.diff(accel) / h
    assert accel.max() <= 1.5 + 1e-6 and accel.min() >= -2.0 - 1e-6
    assert np.abs(jerk).max() <= 2.0 + 1e-3
    assert accel.max() > 1.4 and accel.min() < -1.9


def test_drive_starts_at_rest_at_the_origin_heading_north_and_level(clean_run):
    start = {name: values[0] for name, values in clean_run.truth.items()}
    assert start == {name: 0.0 for name in TRUTH_COLUMNS}


#: The drives (poor_heading is one turn and a straight line on the flat, on purpose).
DRIVES = sorted(set(SCENARIOS) - {"poor_heading"})


@pytest.mark.parametrize("name", DRIVES)
def test_routes_turn_both_ways_stop_and_change_height(name):
    truth = run_of(name).truth
    assert truth["wz"].max() > 0.2 and truth["wz"].min() < -0.2
    heading_change = np.diff(np.unwrap(truth["yaw"]))
    quarter_turn = 0.999 * math.pi / 2  # at least one 90 deg turn each way
    assert heading_change[heading_change > 0].sum() > quarter_turn
    assert heading_change[heading_change < 0].sum() < -quarter_turn
    at_rest = truth["v"] == 0.0
    starts = np.flatnonzero(at_rest[1:] & ~at_rest[:-1]) + 1
    assert len(starts) >= 1  # a stop after the initial rest
    assert np.ptp(truth["z"]) > 3.0
    assert truth["t"][1] == pytest.approx(0.1) and truth["t"][-1] == SCENARIOS[name].duration_s
    assert truth["yaw"].min() >= -math.pi and truth["yaw"].max() < math.pi


def test_urban_stops_last_10_to_30_s_and_speed_stays_near_14():
    truth = grid_of("urban")
    dwell = [end - start for start, end in truth.stops_s[1:]]
    assert len(dwell) >= 3 and min(dwell) >= 10.0 and max(dwell) <= 30.0
    assert truth.speed_mps.max() == pytest.approx(14.0)


def test_hilly_route_climbs_and_descends_on_banked_curves():
    truth = run_of("hilly").truth
    z = truth["z"]
    top = np.argmax(z)
    assert z[top] - z[0] > 20.0 and z[top] - z[top:].min() > 20.0
    assert 5.0 * DEG < truth["pitch"].max() < 7.0 * DEG and truth["pitch"].min() < -5.0 * DEG
    assert truth["roll"].max() > 4.0 * DEG and truth["roll"].min() < -4.0 * DEG
    assert truth["v"].max() == pytest.approx(20.0)


# --- log format -------------------------------------------------------------------------------


def test_log_is_long_format_sorted_with_fields_only_for_the_rows_sensor(urban_run):
    log = urban_run.log
    assert list(log) == ["t", "sensor", *ALL_FIELDS]
    assert log["t"].dtype == np.float64 and log["sensor"].dtype.kind == "U"
    assert set(np.unique(log["sensor"])) == set(SENSOR_TYPES)
    for name, sensor_type in SENSOR_TYPES.items():
        rows = log["sensor"] == name
        for field in ALL_FIELDS:
            values = log[field][rows]
            assert log[field].dtype == np.float64
            if field in sensor_type.fields:
                assert np.isfinite(values).all(), (name, field)
            else:
                assert np.isnan(values).all(), (name, field)
    code = np.array([SENSOR_TYPES[name].code for name in log["sensor"]])
    key = list(zip(log["t"], code, log["sensor"]))
    assert key == sorted(key)
    assert np.diff(log["t"]).min() == 0.0  # ties exist (encoder, steering and GPS share times)


def test_dropouts_and_outliers_have_the_stated_counts(urban_run):
    meta = urban_run.metadata["sensors"]
    for name in ("encoder", "gyro", "ahrs", "gps"):
        assert meta[name]["dropped"] == round(0.01 * meta[name]["scheduled"])
        assert meta[name]["rows"] == meta[name]["scheduled"] - meta[name]["dropped"]
        assert np.count_nonzero(urban_run.log["sensor"] == name) == meta[name]["rows"]
    assert meta["gps"]["scheduled"] == 601 and len(meta["gps"]["outlier_t_s"]) == 3
    assert len(meta["encoder"]["outlier_t_s"]) == round(0.002 * meta["encoder"]["scheduled"])
    assert meta["survey"]["rows"] == 2


def test_gps_outliers_are_jumps_of_tens_of_metres(urban_run):
    truth = grid_of("urban")
    _, index, values = rows_of(urban_run.log, "gps")
    antenna = truth.position_nav_m[index] + body_to_nav(
        truth.pitch_rad[index], truth.roll_rad[index], truth.yaw_rad[index], np.array([0.0, 1.0, 1.5])
    )
    error = np.linalg.norm(values - antenna, axis=1)
    outliers = np.isin(index, np.round(np.array(urban_run.metadata["sensors"]["gps"]["outlier_t_s"]) * 1000))
    assert outliers.sum() == 3
    assert error[outliers].min() > 15.0 - 4 * 3.0 and error[outliers].max() < 40.0 + 4 * 3.0
    assert error[~outliers].max() < 5 * 3.0


def test_gps_outage_is_empty_of_gps_rows():
    run = run_of("hilly")
    t_gps = run.log["t"][run.log["sensor"] == "gps"]
    assert not np.any((t_gps >= 600.0) & (t_gps < 720.0))
    assert 599.0 in t_gps and 720.0 in t_gps
    assert run.metadata["sensors"]["gps"]["in_outage"] == 120
    t_other = run.log["t"][run.log["sensor"] == "encoder"]
    assert np.count_nonzero((t_other >= 600.0) & (t_other < 720.0)) > 2000


# --- noise and injected errors ----------------------------------------------------------------


def normalised_errors(name, run, truth):
    """(reading - truth) / sigma for every reading of ``name``, shape (k, dim)."""
    _, index, values = rows_of(run.log, name)
    spec = SAMPLE_SENSORS[name]
    if name in ("encoder", "doppler"):
        true = truth.speed_mps[index, None]
        if name == "doppler":
            values = values / math.cos(30 * DEG)
        sigma = np.maximum(spec.sigma_si[0], spec.sigma_scale_factor * np.abs(true))
        return (values - true) / sigma
    attitude = np.column_stack((truth.pitch_rad[index], truth.roll_rad[index], truth.yaw_rad[index]))
    true = {
        "steering": truth.steer_rad[index, None],
        "gyro": truth.angular_velocity_body_radps[index, 2:3],
        "compass": truth.yaw_rad[index, None],
        "ahrs": attitude,
        "gps": truth.position_nav_m[index] + np.array([rotation_nav_body(*a) @ [0.0, 1.0, 1.5] for a in attitude]),
    }[name]
    error = values - true
    if name in ("compass", "ahrs", "steering"):
        error = wrap(error)
    return error / np.array(spec.sigma_si)


@pytest.mark.parametrize("name", ["encoder", "doppler", "steering", "gyro", "compass", "ahrs", "gps"])
def test_clean_noise_matches_the_stated_sigmas(name, clean_run, clean_truth):
    z = normalised_errors(name, clean_run, clean_truth)
    n = len(z)
    assert n >= 181
    # mean within 4 standard errors of 0, standard deviation within 4 standard errors of 1
    np.testing.assert_array_less(np.abs(z.mean(axis=0)), 4.0 / math.sqrt(n))
    np.testing.assert_array_less(np.abs(z.std(axis=0) - 1.0), 4.0 / math.sqrt(2 * n))


def test_survey_reads_once_in_the_middle_of_the_chosen_stops(urban_run):
    truth = grid_of("urban")
    _, index, values = rows_of(urban_run.log, "survey")
    middles = [(truth.stops_s[i][0] + truth.stops_s[i][1]) / 2 for i in (1, 3)]
    np.testing.assert_allclose(index / 1000.0, middles, atol=1e-3)
    assert np.all(truth.speed_mps[index] == 0.0)
    assert np.abs(values - truth.position_nav_m[index]).max() < 4 * 0.05


def test_urban_biases_and_scale_errors_show_in_the_readings(urban_run):
    truth = grid_of("urban")
    log = urban_run.log
    _, index, enc = rows_of(log, "encoder")
    fast = truth.speed_mps[index] > 5.0
    ratio = np.median(enc[fast, 0] / truth.speed_mps[index][fast])
    assert ratio == pytest.approx(1.005, abs=0.0005)
    _, index, gyro = rows_of(log, "gyro")
    gyro_error = gyro[:, 0] - truth.angular_velocity_body_radps[index, 2]
    assert np.mean(gyro_error) == pytest.approx(0.05 * DEG, abs=0.01 * DEG)
    _, index, compass = rows_of(log, "compass")
    compass_bias = {spec.name: spec for spec in SCENARIOS["urban"].sensors}["compass"].bias_si[0]
    assert compass_bias != 0.0
    assert np.median(wrap(compass[:, 0] - truth.yaw_rad[index])) == pytest.approx(compass_bias, abs=0.15 * DEG)


def test_sample_sensors_equal_the_builtin_default_config():
    cfg = tomllib.loads(DEFAULT_TOML.read_text())
    sensors = cfg["sensors"]
    assert set(sensors) == set(SAMPLE_SENSORS) == set(SENSOR_TYPES)
    sim = SAMPLE_SENSORS
    for name in ("encoder", "doppler"):
        assert sim[name].sigma_si == (sensors[name]["sigma_min_mps"],)
        assert sim[name].sigma_scale_factor == sensors[name]["scale_factor"]
    assert SCENARIOS["urban"].vehicle.doppler_slant_deg == sensors["doppler"]["slant_deg"]
    assert sim["compass"].sigma_si == pytest.approx((sensors["compass"]["sigma_deg"] * DEG,))
    assert sensors["compass"]["convention"] == "yaw_rad"
    ahrs_deg = sensors["ahrs"]["sigma_deg"]
    yaw_factor = sensors["ahrs"]["yaw_sigma_factor"]
    assert sim["ahrs"].sigma_si == pytest.approx((DEG * ahrs_deg, DEG * ahrs_deg, DEG * ahrs_deg * yaw_factor))
    assert sim["gyro"].sigma_si == pytest.approx((sensors["gyro"]["sigma_degps"] * DEG,))
    assert sim["steering"].sigma_si == pytest.approx((sensors["steering"]["sigma_deg"] * DEG,))
    assert sensors["steering"]["steering_ratio"] == 1.0
    for name in ("gps", "survey"):
        assert sim[name].sigma_si == tuple(sensors[name]["sigma_m"])
    assert SCENARIOS["urban"].vehicle.gps_lever_arm_body_m == tuple(sensors["gps"]["lever_arm_body_m"])
    assert sensors["survey"]["lever_arm_body_m"] == [0.0, 0.0, 0.0]
    assert SCENARIOS["urban"].vehicle.wheelbase_m == cfg["vehicle"]["wheelbase_m"]


# --- errors -----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "change, message",
    [
        (
            lambda s: s.with_sensor("gps", rate_hz=3.0),
            "scenario 'clean': sensors.gps.rate_hz: 0.3333333333333333 s is not a whole number",
        ),
        (lambda s: s.with_sensor("ahrs", offset_s=0.0005), "sensors.ahrs.offset_s: 0.0005 s is not a whole number"),
        (lambda s: s.with_sensor("gps", sigma_si=(1.0,)), "sigma_si: expected one value per field (x, y, z), got 1"),
        (lambda s: s.with_sensor("gyro", bias_si=(0.1, 0.2)), "gyro.bias_si: expected one value per field (wz), got 2"),
        (lambda s: s.with_sensor("encoder", sigma_si=(0.0,)), "sensors.encoder.sigma_si: must be > 0"),
        (lambda s: s.with_sensor("compass", dropout_fraction=1.5), "dropout_fraction: must be in [0, 1], got 1.5"),
        (lambda s: s.with_sensor("gps", outlier_size_si=(40.0, 15.0)), "gps.outlier_size_si: expected 0 <= min <= max"),
        (
            lambda s: s.with_sensor("gps", outages_s=((720.0, 600.0),)),
            "sensors.gps.outages_s: window (720.0, 600.0) must have start < end",
        ),
        (lambda s: s.with_sensor("survey", at_stops=(5,)), "survey.at_stops: no stop [5] (the route has 2 stops)"),
        (lambda s: s.with_sensor("survey", at_stops=()), "sensors.survey.at_stops: rate_hz is 0"),
        (lambda s: s.with_sensor("gps", at_stops=(1,)), "sensors.gps.at_stops: only for a sensor with rate_hz = 0"),
        (lambda s: replace(s, sensors=s.sensors + (s.sensors[0],)), "sensors: duplicate sensor names"),
        (
            lambda s: replace(s, legs=(stop(5.0), straight(30.0, 12.0))),
            "legs[1]: length_m 30.0 is too short for its speed changes (0.0 -> 12.0 -> 0.0 m/s need",
        ),
        (
            lambda s: replace(s, legs=(straight(100.0, 0.0),)),
            "legs[0]: a moving leg needs length_m > 0, speed_mps > 0 and dwell_s = 0 (got 100.0, 0.0, 0.0)",
        ),
        (lambda s: replace(s, legs=(turn(90.0, 40.0, 5.0, bank_deg=-2.0),)), "legs[0].bank_deg: must be >= 0"),
        (lambda s: replace(s, duration_s=0.0), "duration_s: must be > 0, got 0.0"),
        (lambda s: replace(s, truth_rate_hz=3.0), "truth_rate_hz: 0.3333333333333333 s is not a whole number"),
    ],
)
def test_invalid_scenarios_are_rejected_with_the_parameter_named(change, message):
    with pytest.raises(ModelError) as error:
        change(CLEAN)
    assert message in str(error.value)


def test_unknown_sensor_and_scenario_and_bad_seed_are_rejected():
    with pytest.raises(ModelError, match=r"sensors.odometer: unknown sensor type 'odometer' \(known: ahrs, compass"):
        replace(CLEAN, sensors=(replace(SAMPLE_SENSORS["encoder"], name="odometer"),))
    with pytest.raises(ModelError, match=r"unknown scenario 'rural' \(known: bench, calibration, clean, hilly, poor_heading, urban\)"):
        simulate("rural", 1)
    for seed in (-1, 1.5, True, "1"):
        with pytest.raises(ModelError, match=r"seed \(--seed\): expected an integer >= 0"):
            simulate("clean", seed)
