"""GPS readings with their own sigmas and quality fields (issue 6, Geodesy bullet 3), and the
initial yaw from the GPS course (filter.init = "first-readings" without a heading sensor)."""

import math

import numpy as np
import pytest

from kalnav_cli.config import load_config
from kalnav_cli.core.state import PITCH, V, WZ, X, Y, YAW, Z
from kalnav_cli.errors import ConfigError, LogFormatError
from kalnav_cli.georef import nav_sigmas
from kalnav_cli.gps_quality import hdop_sigmas, low_quality
from kalnav_cli.pipeline import prepare_replay, replay
from kalnav_cli.replay import records

RULES = {"max_hdop": 0.0, "min_satellites": 0, "accept_fix_types": (), "sigma_per_hdop_m": 0.0}


def test_quality_rules_drop_what_fails_them_and_a_missing_value_fails_a_rule_that_is_on():
    # hdop, fix_type, satellites
    quality = np.array([[1.0, 4, 9], [3.0, 4, 9], [1.0, -1, 9], [1.0, 5, 4], [np.nan, np.nan, np.nan]])
    assert low_quality(quality, RULES).tolist() == [False] * 5
    assert low_quality(quality, RULES | {"max_hdop": 2.0}).tolist() == [False, True, False, False, True]
    assert low_quality(quality, RULES | {"min_satellites": 5}).tolist() == [False, False, False, True, True]
    assert low_quality(quality, RULES | {"accept_fix_types": (4, 5, 6)}).tolist() == [False, False, True, False, True]


def test_hdop_times_the_configured_sigma_sets_x_and_y_unless_the_row_has_its_own_sigma():
    quality = np.array([[2.0, 4, 9], [np.nan, 4, 9], [3.0, 4, 9]])
    sigmas = np.array([[np.nan] * 3, [np.nan] * 3, [0.5, np.nan, np.nan]])
    out = hdop_sigmas(quality, sigmas, RULES | {"sigma_per_hdop_m": 1.5})
    np.testing.assert_array_equal(out, [[3.0, 3.0, np.nan], [np.nan] * 3, [0.5, 4.5, np.nan]])
    np.testing.assert_array_equal(hdop_sigmas(quality, sigmas, RULES), sigmas)  # 0: off


def test_converted_sigmas_are_east_north_up_metres_and_ecef_ones_are_rotated():
    geodetic = np.array([[1.0, 2.0, 3.0]])  # sigma_lat (north), sigma_lon (east), sigma_height
    np.testing.assert_array_equal(nav_sigmas(geodetic, "geodetic", [48.0], [8.0]), [[2.0, 1.0, 3.0]])
    np.testing.assert_array_equal(nav_sigmas(geodetic, "utm", [48.0], [8.0]), geodetic)
    # at lat 0, lon 0: east = ECEF y, north = ECEF z, up = ECEF x
    np.testing.assert_allclose(nav_sigmas(geodetic, "ecef", [0.0], [0.0]), [[2.0, 3.0, 1.0]], atol=1e-12)
    # at lat 90: east = ECEF y (lon 0), north = -ECEF x, up = ECEF z
    np.testing.assert_allclose(nav_sigmas(geodetic, "ecef", [90.0], [0.0]), [[2.0, 1.0, 3.0]], atol=1e-12)
    # 45 deg: north mixes x and z, var = (s_x^2 + s_z^2) / 2
    np.testing.assert_allclose(nav_sigmas(geodetic, "ecef", [45.0], [0.0])[0, 1], math.sqrt(5.0), rtol=1e-12)


GEO_CONFIG = """
[filter]
init = "first-readings"
[sensors.encoder]
type = "encoder"
[sensors.gps]
type = "gps"
coordinates = "geodetic"
sigma_m = [1.5, 1.5, 3.0]
sigma_per_hdop_m = 2.0
min_satellites = 5
accept_fix_types = [4, 5, 6]
"""


def _geo_log(tmp_path, quality_rows):
    """A long-format log: encoder at 10 m/s and geodetic fixes 1 s apart going north."""
    lines = ["t,sensor,v,lat,lon,height,sigma_lat,sigma_lon,hdop,fix_type,satellites"]
    for k, (sigma, hdop, fix, sats) in enumerate(quality_rows):
        lines.append(f"{k}.0,encoder,10.0,,,,,,,,")
        lat = 48.0 + 10.0 * k / 111_200.0
        lines.append(f"{k}.0,gps,,{lat!r},8.0,,{sigma},{sigma},{hdop},{fix},{sats}")
    path = tmp_path / "log.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_a_replay_drops_fixes_by_their_quality_and_weights_them_by_sigma_or_hdop(tmp_path):
    config_path = tmp_path / "c.toml"
    config_path.write_text(GEO_CONFIG)
    log = _geo_log(tmp_path, [("", 1.0, 4, 9), ("0.3", 1.0, 5, 9), ("", 2.0, -1, 9), ("", 1.0, 6, 4),
                              ("", "", 6, 9), ("", 1.5, 6, 9)])
    prepared = prepare_replay([log], load_config(config_path))
    t, sensor, z, sigma, skip = prepared.loop_arguments[:5]
    gps = prepared.sensors.names.index("gps")
    fixes = np.flatnonzero(sensor == gps)
    # the usable fixes up to fix 4 (40 m on, the first usable one 20 m from fix 0) are fitted for
    # the start's position and yaw (the course); the ones the quality rules drop are not used
    assert skip[fixes].tolist() == [records.INITIALISATION, records.INITIALISATION, records.LOW_QUALITY,
                                    records.LOW_QUALITY, records.INITIALISATION, 0]
    np.testing.assert_allclose(sigma[fixes[1], :2], [0.3, 0.3])      # the row's own sigma, m
    np.testing.assert_allclose(sigma[fixes[4], :2], [1.5, 1.5])      # no hdop: sigma_m
    np.testing.assert_allclose(sigma[fixes[5], :2], [3.0, 3.0])      # hdop 1.5 * 2 m
    assert np.isnan(z[fixes, 2]).all()                                # horizontal fixes
    run = replay([log], load_config(config_path))
    assert run.summary["sensors"]["gps"]["rejected"]["low_quality"] == 4  # 2 readings, x and y each
    assert "low_quality" in set(run.tables["residuals"]["reason"])


def test_quality_keys_are_checked_and_named(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(GEO_CONFIG.replace("[4, 5, 6]", "[4, 5.5]"))
    with pytest.raises(ConfigError, match=r"sensors\.gps\.accept_fix_types\[1\]: expected an integer"):
        load_config(bad)
    bad.write_text(GEO_CONFIG.replace("min_satellites = 5", "min_satellites = -1"))
    with pytest.raises(ConfigError, match=r"sensors\.gps\.min_satellites: must be >= 0"):
        load_config(bad)


def test_mapped_files_feed_sigma_and_quality_columns_and_refuse_unknown_ones(tmp_path):
    (tmp_path / "fix.csv").write_text("time,lat,lon,acc,mode\n0,48.0,8.0,0.2,4\n1,48.0001,8.0,-1,4\n")
    mapping = GEO_CONFIG + """
[inputs.fix]
match = "fix.csv"
time_column = "time"
[inputs.fix.columns]
"gps.lat" = "lat"
"gps.lon" = "lon"
"gps.sigma_lat" = "acc"
"gps.fix_type" = "mode"
"""
    config_path = tmp_path / "m.toml"
    config_path.write_text(mapping)
    with pytest.raises(LogFormatError, match=r'fix\.csv: row 2.*column .acc.*"gps\.sigma_lat": sigma must be > 0'):
        prepare_replay([tmp_path / "fix.csv"], load_config(config_path))
    config_path.write_text(mapping.replace('"gps.fix_type" = "mode"', '"gps.quality" = "mode"'))
    with pytest.raises(ConfigError, match=r"field 'quality' is not a field of gps"):
        load_config(config_path)


COURSE_CONFIG = """
[filter]
init = "first-readings"
[filter.initial]
course_baseline_m = 30.0
sigma_yaw_rate_degps = 2.0
[sensors.encoder]
type = "encoder"
[sensors.gyro]
type = "gyro"
sigma_degps = 0.2
[sensors.gps]
type = "gps"
sigma_m = [2.0, 2.0, 3.0]
"""


def _course_log(tmp_path, rate_radps, gyro=True):
    """A drive at 10 m/s from yaw 30 deg (north-west) turning at ``rate_radps``, fixes every 1 s
    exact, encoder and gyro at 10 Hz; the exact arc."""
    lines = ["t,sensor,v,wz,x,y"]
    psi0, v = math.radians(30.0), 10.0
    for k in range(0, 101):
        t = 0.1 * k
        lines.append(f"{t!r},encoder,{v},,,")
        if gyro:
            lines.append(f"{t!r},gyro,,{rate_radps},,")
        if k % 10 == 0:
            # r(t) = v int_0^t (-sin psi, cos psi) dt, psi = psi0 + w t
            if rate_radps == 0:
                x, y = -v * t * math.sin(psi0), v * t * math.cos(psi0)
            else:
                psi = psi0 + rate_radps * t
                x = v / rate_radps * (math.cos(psi) - math.cos(psi0))
                y = v / rate_radps * (math.sin(psi) - math.sin(psi0))
            lines.append(f"{t!r},gps,,,{x!r},{y!r}")
    path = tmp_path / "course.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_the_start_is_fitted_to_the_first_fixes_along_the_dead_reckoned_path(tmp_path):
    config_path = tmp_path / "c.toml"
    config_path.write_text(COURSE_CONFIG)
    run = replay([_course_log(tmp_path, 0.0)], load_config(config_path))
    states = run.summary["initialisation"]["states"]
    yaw = states["yaw"]
    # the fixes at 0, 1, 2 and 3 s (30 m from the first): exact, so the fit is the truth
    assert yaw["from"] == states["x"]["from"] == states["y"]["from"] == "gps course"
    assert yaw["t"] == 0.0 and yaw["t_last"] == 3.0 and yaw["n_fixes"] == 4 and yaw["method"] == "fit"
    assert yaw["baseline_m"] == pytest.approx(30.0) and yaw["rms_m"] < 1e-9
    assert math.degrees(yaw["value"]) == pytest.approx(30.0, abs=1e-9)
    assert states["x"]["value"] == pytest.approx(0.0, abs=1e-9) and states["y"]["value"] == pytest.approx(0.0, abs=1e-9)
    assert states["z"]["from"] == "config"  # horizontal fixes: z keeps its configured value
    assert run.summary["sensors"]["gps"]["rejected"]["initialisation"] == 8  # the four fixes, x and y


def test_a_turn_in_the_fitted_fixes_is_followed_with_the_gyro_and_counted_in_the_sigma_without(tmp_path):
    config_path = tmp_path / "c.toml"
    config_path.write_text(COURSE_CONFIG)
    rate = math.radians(10.0)
    with_gyro = replay([_course_log(tmp_path, rate)], load_config(config_path)).summary
    yaw = with_gyro["initialisation"]["states"]["yaw"]
    # the 30 m chord of the arc needs 4 s; the path turns with the gyro, so the fit is exact (to
    # the trapezoids of the path)
    assert yaw["t_last"] == 4.0 and yaw["rms_m"] < 1e-3
    assert math.degrees(yaw["value"]) == pytest.approx(30.0, abs=1e-4)
    without = replay([_course_log(tmp_path, rate, gyro=False)],
                     load_config(config_path, ["sensors.gyro.enabled=false"])).summary
    yaw = without["initialisation"]["states"]["yaw"]
    # no rate: a straight path fitted to the arc points along its mean course, 20 deg on, and the
    # configured rate sigma (2 deg/s) over the 2 s to the fixes' middle is in the yaw's sigma
    assert math.degrees(yaw["value"]) == pytest.approx(50.0, abs=1.0)
    assert yaw["sigma"] > math.radians(2.0) * 2.0


@pytest.mark.parametrize("rate_degps, encoder", [(0.0, "off"), (10.0, "off"), (10.0, "standing")])
def test_without_a_speed_reading_the_yaw_is_the_chord_of_two_fixes(tmp_path, rate_degps, encoder):
    """No path to fit along (the encoder disabled, or reading 0 while the fixes move): the chord
    from the first fix to the first one 30 m from it points along the heading at their middle;
    the gyro's turn from the start to there is taken out. Variance (s_a^2 + s_b^2) / L^2 +
    P_wz (t_m - t0)^2."""
    config_path = tmp_path / "c.toml"
    config_path.write_text(COURSE_CONFIG)
    rate = math.radians(rate_degps)
    log = _course_log(tmp_path, rate)
    if encoder == "standing":
        log.write_text(log.read_text().replace(",encoder,10.0,", ",encoder,0.0,"))
    overrides = ["sensors.encoder.enabled=false"] if encoder == "off" else ["filter.zupt.enabled=false"]
    run = replay([log], load_config(config_path, overrides))
    states = run.summary["initialisation"]["states"]
    yaw = states["yaw"]
    assert yaw["method"] == "chord" and yaw["n_fixes"] == 2 and states["x"]["from"] == "gps"
    assert math.degrees(yaw["value"]) == pytest.approx(30.0, abs=1e-6)
    t_mid = yaw["t_last"] / 2
    expected = math.sqrt((2 * 2.0**2) / yaw["baseline_m"] ** 2 + (math.radians(0.2) * t_mid) ** 2)
    assert yaw["sigma"] == pytest.approx(expected, rel=1e-9)
    assert run.summary["sensors"]["gps"]["rejected"]["initialisation"] == 4  # fix a (the position) and b


def test_the_fitted_start_has_the_covariance_of_its_errors(tmp_path):
    """The fit's covariance is honest: over 400 seeded draws of 2 m noise on the fixes and a
    common rate error of one gyro sigma, the errors of (x, y, yaw) at the start against the
    noiseless fit have a mean NEES (each draw against its own P0: the noise moves the fix that
    ends the baseline) of 3 within its 99 % band, 3 +- 2.58 sqrt(6 / 400); the yaw alone, 1 +-
    2.58 sqrt(2 / 400)."""
    from kalnav_cli.initialisation import initial_estimate

    config_path = tmp_path / "c.toml"
    config_path.write_text(COURSE_CONFIG)
    prepared = prepare_replay([_course_log(tmp_path, math.radians(10.0))], load_config(config_path))
    t, sensor, z, sigma, skip = (np.array(a) for a in prepared.loop_arguments[:5])
    names = prepared.sensors.names
    gps, gyro = sensor == names.index("gps"), sensor == names.index("gyro")
    usable = (skip == 0) | (skip == records.INITIALISATION)  # as before the start consumed its readings
    x_config, P_config = np.zeros(8), np.diag([25.0, 25.0, 25.0, 1.0, 1e-4, 1e-4, 1.0, 1e-3])
    states = [X, Y, YAW]

    def start(z_drawn):
        init = initial_estimate("first-readings", x_config, P_config, t, sensor, z_drawn, sigma, usable,
                                prepared.sensors, 1.0, 30.0)
        return init.x0[states], init.P0[np.ix_(states, states)]

    truth, _ = start(z)
    rng = np.random.default_rng(7)
    nees, nees_yaw = [], []
    for _ in range(400):
        drawn = z.copy()
        drawn[gps, :2] += rng.normal(0.0, 2.0, (int(gps.sum()), 2))
        drawn[gyro, 0] += rng.normal(0.0, sigma[gyro, 0][0])
        x0, P0 = start(drawn)
        e = x0 - truth
        e[2] = math.remainder(e[2], math.tau)
        nees.append(e @ np.linalg.solve(P0, e))
        nees_yaw.append(e[2] ** 2 / P0[2, 2])
    assert abs(np.mean(nees) - 3.0) < 2.58 * math.sqrt(6.0 / 400)
    assert abs(np.mean(nees_yaw) - 1.0) < 2.58 * math.sqrt(2.0 / 400)


@pytest.mark.parametrize("state, type_name", [(V, "encoder"), (WZ, "gyro")])
def test_the_start_moves_with_a_common_speed_or_rate_error_as_its_correlations_say(tmp_path, state, type_name):
    """The fit's path is dead-reckoned on the speed and rate readings: shifting all of one
    sensor's readings by delta moves (x, y, yaw) at the start by delta P0[s, q] / P0[q, q]
    (central differences; q the speed or the rate, which the first reading sets)."""
    from kalnav_cli.initialisation import initial_estimate

    config_path = tmp_path / "c.toml"
    config_path.write_text(COURSE_CONFIG)
    prepared = prepare_replay([_course_log(tmp_path, math.radians(10.0))], load_config(config_path))
    t, sensor, z, sigma, skip = (np.array(a) for a in prepared.loop_arguments[:5])
    usable = (skip == 0) | (skip == records.INITIALISATION)
    shifted = sensor == prepared.sensors.names.index(type_name)
    x_config, P_config = np.zeros(8), np.diag([25.0, 25.0, 25.0, 1.0, 1e-4, 1e-4, 1.0, 1e-3])

    def start(delta):
        drawn = z.copy()
        drawn[shifted, 0] += delta
        return initial_estimate("first-readings", x_config, P_config, t, sensor, drawn, sigma, usable,
                                prepared.sensors, 1.0, 30.0)

    P0 = start(0.0).P0
    delta = 1e-5
    moved = (start(delta).x0 - start(-delta).x0)[[X, Y, YAW]] / (2 * delta)
    expected = P0[[X, Y, YAW], state] / P0[state, state]
    assert np.abs(expected).max() > 0.1  # the path's start depends on it
    np.testing.assert_allclose(moved, expected, rtol=1e-3, atol=1e-6)


@pytest.mark.parametrize("with_height", [4, 2])
def test_fixes_with_heights_give_the_start_height_as_their_weighted_mean(tmp_path, with_height):
    config_path = tmp_path / "c.toml"
    config_path.write_text(COURSE_CONFIG)
    log = _course_log(tmp_path, 0.0)
    lines = log.read_text().splitlines()
    fixes = [i for i, line in enumerate(lines) if ",gps," in line]
    heights = set(fixes[:4:4 // with_height])  # of the four fitted fixes: all, or the first and third
    lines = [lines[0] + ",z"] + [line + (",5.0" if i in heights else ",") for i, line in enumerate(lines) if i > 0]
    log.write_text("\n".join(lines) + "\n")
    prepared = prepare_replay([log], load_config(config_path))
    record = prepared.initialisation["states"]
    P0 = prepared.loop_arguments[11]
    # level (pitch 0): the path does not climb, so z0 = the heights' mean, variance sigma_z^2 / n
    # plus the pitch's share (the path's height is its length times sin(pitch))
    assert record["z"]["from"] == "gps course" and record["z"]["value"] == pytest.approx(5.0, abs=1e-12)
    assert P0[Z, Z] == pytest.approx(9.0 / with_height + P0[Z, PITCH] ** 2 / P0[PITCH, PITCH], rel=1e-9)


def test_a_log_without_quality_columns_carries_no_quality_block_and_its_fixes_fail_the_rules_that_are_on(tmp_path):
    """A long log's readings get no (n, 3) block of NaN when no file has a quality column (a
    10-hour log held 148 MB of it); a rule that is on then drops every fix (no value to check)."""
    from kalnav_cli.io.logs import read_logs

    path = tmp_path / "log.csv"
    path.write_text("t,sensor,x,y,z,v\n0.0,gps,0,0,0,\n0.5,encoder,,,,1.0\n1.0,gps,0,1,0,\n")
    log = read_logs([path], {"gps": ("x", "y", "z"), "encoder": ("v",)},
                    quality_fields={"gps": ("hdop", "fix_type", "satellites")})
    assert log.quality is None
    prepared = prepare_replay([path], load_config(None, ["sensors.gps.min_satellites=5"]))
    t, sensor, z, sigma, skip = prepared.loop_arguments[:5]
    assert (skip[sensor == prepared.sensors.names.index("gps")] == records.LOW_QUALITY).all()
