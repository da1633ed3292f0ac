"""Fault injection into simulated logs (kalnav_cli.sim.faults): exact effects, inputs untouched."""

import functools
import math

import numpy as np
import pytest

from kalnav_cli.errors import ModelError
from kalnav_cli.sim import faults, simulate


@functools.cache
def _clean():
    return simulate("clean", 1).log


@pytest.fixture
def log():
    """The clean simulated log (shared: ``input_is_never_modified`` checks it stays as it was)."""
    return _clean()


def rows(log, sensor):
    return np.flatnonzero(log["sensor"] == sensor)


def assert_same(a, b, except_columns=()):
    assert list(a) == list(b)
    for name in a:
        if name not in except_columns:
            np.testing.assert_array_equal(a[name], b[name], err_msg=name)


@pytest.fixture(autouse=True)
def input_is_never_modified():
    before = {name: column.copy() for name, column in _clean().items()}
    yield
    assert_same(_clean(), before)


def test_stuck_sensor_freezes_the_field_from_t0_only(log):
    out = faults.stuck_sensor(log, "encoder", "v", 100.0)
    enc = rows(log, "encoder")
    later = enc[log["t"][enc] >= 100.0]
    assert np.all(out["v"][later] == log["v"][later[0]])
    assert log["v"][later[0]] != log["v"][later[1]]  # it was noisy before
    np.testing.assert_array_equal(out["v"][enc[log["t"][enc] < 100.0]], log["v"][enc[log["t"][enc] < 100.0]])
    assert_same(out, log, except_columns=("v",))
    with pytest.raises(ModelError, match="no reading at or after t0 = 999"):
        faults.stuck_sensor(log, "encoder", "v", 999.0)


def test_step_bias_adds_a_wrapped_step_from_t0(log):
    step = math.radians(30.0)
    out = faults.step_bias(log, "compass", "yaw", 60.0, step)
    compass = rows(log, "compass")
    later = compass[log["t"][compass] >= 60.0]
    earlier = compass[log["t"][compass] < 60.0]
    # the difference wrapped into [-pi, pi) is the step everywhere, also across the wrap
    difference = np.mod(out["yaw"][later] - log["yaw"][later] + math.pi, 2 * math.pi) - math.pi
    np.testing.assert_allclose(difference, step, atol=1e-12)
    assert np.all((out["yaw"] >= -math.pi) & (out["yaw"] < math.pi) | np.isnan(out["yaw"]))
    np.testing.assert_array_equal(out["yaw"][earlier], log["yaw"][earlier])
    ahrs = rows(log, "ahrs")
    np.testing.assert_array_equal(out["yaw"][ahrs], log["yaw"][ahrs])  # only the compass moved
    gps_out = faults.step_bias(log, "gps", "x", 80.0, 100.0)
    gps = rows(log, "gps")
    np.testing.assert_allclose(gps_out["x"][gps] - log["x"][gps], np.where(log["t"][gps] >= 80.0, 100.0, 0.0))


def test_drift_grows_linearly_from_t0(log):
    out = faults.drift(log, "gyro", "wz", 50.0, 0.001)
    gyro = rows(log, "gyro")
    expected = np.where(log["t"][gyro] >= 50.0, 0.001 * (log["t"][gyro] - 50.0), 0.0)
    np.testing.assert_allclose(out["wz"][gyro] - log["wz"][gyro], expected, atol=1e-15)


def test_scale_multiplies_one_sensor_and_minus_one_flips_the_sign(log):
    out = faults.scale(log, "gyro", "wz", -1.0)
    gyro = rows(log, "gyro")
    np.testing.assert_array_equal(out["wz"][gyro], -log["wz"][gyro])
    out = faults.scale(log, "steering", "steer", 1.1)
    steering = rows(log, "steering")
    np.testing.assert_allclose(out["steer"][steering], 1.1 * log["steer"][steering])
    assert_same(out, log, except_columns=("steer",))


def test_position_jumps_move_only_the_nearest_fixes(log):
    out = faults.position_jumps(log, "gps", [50.0, 120.2], (100.0, -20.0, 5.0))
    gps = rows(log, "gps")
    moved = gps[np.isin(log["t"][gps], [50.0, 120.0])]
    assert moved.size == 2
    for name, delta in zip("xyz", (100.0, -20.0, 5.0)):
        np.testing.assert_allclose(out[name][moved] - log[name][moved], delta)
        others = np.setdiff1d(gps, moved)
        np.testing.assert_array_equal(out[name][others], log[name][others])
    with pytest.raises(ModelError, match="offset_m must be"):
        faults.position_jumps(log, "gps", [50.0], 100.0)
    with pytest.raises(ModelError, match="sensor 'encoder' has no x, y, z values"):
        faults.position_jumps(log, "encoder", [50.0], (1.0, 0.0, 0.0))


def test_time_reversal_writes_one_reading_late(log):
    out = faults.time_reversal(log, "gyro", 1000)
    gyro = rows(log, "gyro")
    late, next_row = gyro[1000], gyro[1001]
    # the late row now sits where the next reading was; time goes backwards exactly there
    assert out["t"][next_row] == log["t"][late]
    assert out["t"][next_row - 1] == log["t"][next_row]
    backwards = np.flatnonzero(out["t"] < np.maximum.accumulate(np.r_[-np.inf, out["t"][:-1]]))
    np.testing.assert_array_equal(backwards, [next_row])
    assert sorted(out["t"].tolist()) == sorted(log["t"].tolist())
    with pytest.raises(ModelError, match=r"at_index must be in 0\.\.3598"):
        faults.time_reversal(log, "gyro", 3599)


def test_duplicate_rows_inserts_exact_copies_after_the_originals(log):
    out = faults.duplicate_rows(log, "ahrs", [10, 20])
    ahrs = rows(log, "ahrs")
    assert len(out["t"]) == len(log["t"]) + 2
    first = ahrs[10] + 1  # the copy follows the original
    for name in ("t", "sensor", "pitch", "roll", "yaw"):
        np.testing.assert_array_equal(out[name][first], out[name][first - 1])
    assert np.all(np.diff(out["t"]) >= 0)


def test_clock_skew_shifts_one_sensor_and_keeps_time_order(log):
    out = faults.clock_skew(log, "doppler", 0.3)
    np.testing.assert_allclose(np.sort(out["t"][out["sensor"] == "doppler"]),
                               np.sort(log["t"][log["sensor"] == "doppler"]) + 0.3)
    np.testing.assert_array_equal(out["v"][out["sensor"] == "doppler"], log["v"][log["sensor"] == "doppler"])
    np.testing.assert_array_equal(out["t"][out["sensor"] == "gyro"], log["t"][log["sensor"] == "gyro"])
    assert np.all(np.diff(out["t"]) >= 0)


def test_gap_removes_the_sensors_rows_in_the_window(log):
    out = faults.gap(log, "encoder", 30.0, 42.0)
    t = out["t"][out["sensor"] == "encoder"]
    assert not np.any((t >= 30.0) & (t < 42.0))
    assert np.count_nonzero(out["sensor"] == "encoder") == np.count_nonzero(log["sensor"] == "encoder") - 240
    assert np.count_nonzero(out["sensor"] == "gyro") == np.count_nonzero(log["sensor"] == "gyro")
    with pytest.raises(ModelError, match="expected t0 < t1"):
        faults.gap(log, "encoder", 42.0, 30.0)


def test_blank_makes_a_field_absent(log):
    out = faults.blank(log, "ahrs", "pitch", [5, 6])
    ahrs = rows(log, "ahrs")
    assert np.isnan(out["pitch"][ahrs[[5, 6]]]).all()
    assert np.isfinite(out["roll"][ahrs[[5, 6]]]).all()
    assert np.count_nonzero(np.isnan(out["pitch"][ahrs])) == 2


def test_unknown_sensor_or_field_is_refused_with_the_names(log):
    with pytest.raises(ModelError, match=r"no readings of sensor 'radar' in the log \(sensors: ahrs, compass"):
        faults.scale(log, "radar", "v", 2.0)
    with pytest.raises(ModelError, match="unknown field 'speed'"):
        faults.scale(log, "encoder", "speed", 2.0)
