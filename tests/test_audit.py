"""``kalnav audit``: each defect injected by kalnav_cli.sim.faults into the clean simulated drive
is reported with its level, sensor and evidence; the clean drive itself gives only info."""

import functools
import json
import math
import re

import numpy as np
import pytest
from click.testing import CliRunner

from kalnav_cli.audit import LEVELS, THRESHOLDS, audit_logs, audit_markdown
from kalnav_cli.cli.main import cli
from kalnav_cli.config import DEFAULT_CONFIG_PATH
from kalnav_cli.io.writers import write_table
from kalnav_cli.sim import faults, simulate

SEED = 1
DEG = math.radians(1.0)


@functools.cache
def clean_sim():
    return simulate("clean", SEED)


def clean_log():
    return clean_sim().log


def audit_of(log, folder, name="log.parquet", **kwargs):
    """Write ``log`` (CSV or Parquet by the name) into ``folder`` and audit it."""
    path = folder / name
    write_table(path, log, "csv" if name.endswith(".csv") else "parquet")
    return audit_logs([path], **kwargs)


def only(result, check, sensor):
    """The one finding of ``check`` about ``sensor``."""
    found = [f for f in result["findings"] if f["check"] == check and f["sensor"] == sensor]
    assert len(found) == 1, found
    return found[0]


def not_info(result):
    return [(f["level"], f["sensor"], f["check"]) for f in result["findings"] if f["level"] != "info"]


@pytest.fixture(scope="module")
def clean_result(tmp_path_factory):
    return audit_of(clean_log(), tmp_path_factory.mktemp("clean"))


# --------------------------------------------------------------------------- the clean drive


def test_clean_log_gives_only_info(clean_result):
    assert clean_result["counts"]["blocker"] == 0
    assert clean_result["counts"]["warning"] == 0
    assert not_info(clean_result) == []
    sensors = clean_result["sensors"]
    assert sensors["encoder"]["readings"] == 3601
    assert sensors["encoder"]["median_interval_s"] == pytest.approx(0.05)
    assert sensors["gps"]["median_interval_s"] == pytest.approx(1.0)
    assert sensors["survey"]["readings"] == 1 and sensors["survey"]["median_interval_s"] is None
    rate = only(clean_result, "rate", "encoder")
    assert "3601 readings from 0.000 to 180.000 s; median interval 0.05 s (20 Hz)" in rate["message"]
    json.dumps(clean_result, allow_nan=False)


def test_clean_log_stops_are_the_simulated_stops(clean_result):
    stops = clean_sim().metadata["route"]["stops_s"] + [[clean_sim().metadata["route"]["end_s"], 180.0]]
    for sensor in ("encoder", "doppler"):
        found = only(clean_result, "stationary", sensor)
        intervals = [tuple(map(float, m)) for m in re.findall(r"(\d+\.\d+) to (\d+\.\d+) s", found["message"])]
        assert found["value"] == len(stops) == len(intervals)
        np.testing.assert_allclose(intervals, stops, atol=1.0)


def test_clean_log_sources_agree_in_time_and_scale(clean_result):
    skews = {f["sensor"]: f for f in clean_result["findings"] if f["check"] == "clock_skew"}
    assert sorted(skews) == ["ahrs", "compass", "doppler", "steering"]
    assert abs(skews["doppler"]["value"]) < 0.01
    for sensor in ("ahrs", "compass", "steering"):
        assert abs(skews[sensor]["value"]) < 0.03
        assert skews[sensor]["limit"] == pytest.approx(0.2 if sensor == "compass" else 0.1)
        assert only(clean_result, "yaw_rate", sensor)["value"] == pytest.approx(1.0, abs=0.02)


# --------------------------------------------------------------------------- injected defects


def test_stuck_encoder_is_a_warning_from_t0(tmp_path):
    result = audit_of(faults.stuck_sensor(clean_log(), "encoder", "v", 100.0), tmp_path)
    assert not_info(result) == [("warning", "encoder", "stuck")]
    stuck = only(result, "stuck", "encoder")
    assert stuck["t_s"] == pytest.approx(100.0)
    assert stuck["value"] == pytest.approx(80.0)
    assert "from 100.000 to 180.000 s (1601 readings)" in stuck["message"]


def test_compass_step_is_a_yaw_step_warning_with_its_time_and_size(tmp_path):
    result = audit_of(faults.step_bias(clean_log(), "compass", "yaw", 100.0, 30.0 * DEG), tmp_path)
    assert not_info(result) == [("warning", "compass", "yaw_step")]
    step = only(result, "yaw_step", "compass")
    assert step["t_s"] == pytest.approx(100.0, abs=0.5)
    assert step["value"] == pytest.approx(30.0 * DEG, abs=3.0 * DEG)
    assert re.search(r": 2[789]\.\d deg at 100\.\d+ s$", step["message"])


def test_gps_outlier_fixes_and_a_lasting_jump_are_warned_with_times_and_distances(tmp_path):
    log = faults.position_jumps(clean_log(), "gps", [50.0, 120.0], (100.0, 0.0, 0.0))
    log = faults.step_bias(log, "gps", "y", 150.0, -100.0)
    result = audit_of(log, tmp_path)
    assert not_info(result) == [("warning", "gps", "position_jump")]
    jump = only(result, "position_jump", "gps")
    assert jump["t_s"] == 50.0
    times = [float(t) for t in re.findall(r"(\d+\.\d+) s: \d+\.\d m from the fix", jump["message"])]
    assert times == [50.0, 120.0, 150.0]
    assert "120.000 s: 100.0 m from the fix 1 s before (an outlier fix, back at the next)" in jump["message"]
    assert "150.000 s: " in jump["message"] and "(a jump that stays)" in jump["message"]
    assert jump["value"] > jump["limit"] > 3 * 12.0  # 3 x the top speed of the drive


def test_a_gap_the_replay_refuses_is_a_blocker(tmp_path):
    log = {k: np.asarray(v).copy() for k, v in clean_log().items()}
    late = log["t"] > 30.0
    log["t"] = np.where(late, log["t"] + 2e6, log["t"])  # a jump of 2e6 s in the logger's clock
    result = audit_of(log, tmp_path, name="log.csv")
    gap = only(result, "time_gap", None)
    assert gap["level"] == "blocker" and gap["value"] == pytest.approx(2e6, rel=1e-3)
    order = np.argsort(log["t"], kind="stable")
    before, after = order[np.flatnonzero(~late[order])[-1]], order[np.flatnonzero(late[order])[0]]
    path = tmp_path / "log.csv"
    assert gap["message"].startswith(
        f"readings {log['t'][after] - log['t'][before]:.6g} s apart ({path}: row {before + 1} (line {before + 2}), "
        f"t = {log['t'][before]:.6g} s, and {path}: row {after + 1} (line {after + 2}), t = {log['t'][after]:.6g} s): ")
    assert gap["message"].endswith("over the 1,000,000 a replay takes in a gap (a time column in another unit, a "
                                   "jump in a clock, a time offset): replay refuses the log")


def test_the_clean_log_has_no_time_gap(clean_result):
    assert "time_gap" not in [f["check"] for f in clean_result["findings"]]


def test_time_going_backwards_is_a_blocker_naming_the_row(tmp_path):
    log = faults.time_reversal(clean_log(), "gyro", 1000)
    gyro = np.flatnonzero(clean_log()["sensor"] == "gyro")
    row = gyro[1001] + 1  # the late row sits where the next gyro reading was (1-based data row)
    result = audit_of(log, tmp_path, "log.csv")
    assert not_info(result) == [("blocker", "gyro", "time_backwards")]
    backwards = only(result, "time_backwards", "gyro")
    t_late, t_before = clean_log()["t"][gyro[1000]], clean_log()["t"][gyro[1001]]
    assert backwards["t_s"] == pytest.approx(t_late)
    assert (f"log.csv: time goes backwards at 1 row(s) of gyro: row {row} (t = {t_late:.3f} s after "
            f"{t_before:.3f} s); replay refuses the file, --sort would move") in backwards["message"]
    # the other checks still run, on the rows sorted by time
    assert only(result, "rate", "gyro")["value"] == pytest.approx(0.05)


def test_duplicate_rows_are_a_warning_with_the_count(tmp_path):
    result = audit_of(faults.duplicate_rows(clean_log(), "ahrs", [10, 20, 30]), tmp_path)
    assert not_info(result) == [("warning", "ahrs", "duplicates")]
    duplicates = only(result, "duplicates", "ahrs")
    assert duplicates["value"] == 3
    assert "3 exact duplicate row(s), at 1.015; 2.015; 3.015 s" in duplicates["message"]
    assert result["sensors"]["ahrs"]["rows"] == 1803 and result["sensors"]["ahrs"]["readings"] == 1800


@pytest.mark.parametrize("sensor,offset_s", [("doppler", 0.3), ("compass", -0.5), ("ahrs", 0.25)])
def test_clock_skew_is_a_warning_with_the_lag(tmp_path, sensor, offset_s):
    result = audit_of(faults.clock_skew(clean_log(), sensor, offset_s), tmp_path)
    assert not_info(result) == [("warning", sensor, "clock_skew")]
    skew = only(result, "clock_skew", sensor)
    assert skew["value"] == pytest.approx(offset_s, abs=0.025)
    assert f"its clock runs {'late' if offset_s > 0 else 'early'}" in skew["message"]
    if sensor != "doppler":  # the yaw-rate fit uses the corrected clock: the skew is reported once
        assert only(result, "yaw_rate", sensor)["value"] == pytest.approx(1.0, abs=0.02)


def test_gap_is_a_warning_with_its_start_and_end(tmp_path):
    result = audit_of(faults.gap(clean_log(), "encoder", 30.0, 42.0), tmp_path)
    assert not_info(result) == [("warning", "encoder", "gap")]
    gap = only(result, "gap", "encoder")
    assert gap["t_s"] == pytest.approx(29.95)
    assert gap["value"] == pytest.approx(12.05) and gap["limit"] == 1.0
    assert "1 gap(s) longer than 1 s" in gap["message"] and "29.950 to 42.000 s (12.1 s)" in gap["message"]


def test_gyro_sign_flip_is_a_blocker_against_every_other_yaw_rate_source(tmp_path):
    result = audit_of(faults.scale(clean_log(), "gyro", "wz", -1.0), tmp_path)
    assert not_info(result) == [("blocker", s, "yaw_rate") for s in ("ahrs", "compass", "steering")]
    for sensor in ("ahrs", "compass", "steering"):
        flipped = only(result, "yaw_rate", sensor)
        assert flipped["value"] == pytest.approx(-1.0, abs=0.02)
        assert "opposite sign to the gyro" in flipped["message"]


def test_steering_scale_error_is_a_warning_with_k(tmp_path):
    result = audit_of(faults.scale(clean_log(), "steering", "steer", 1.1), tmp_path)
    assert not_info(result) == [("warning", "steering", "yaw_rate")]
    scaled = only(result, "yaw_rate", "steering")
    assert scaled["value"] == pytest.approx(1.1, abs=0.01)
    assert "k = 1.10" in scaled["message"] and "the scales differ by +10" in scaled["message"]
    # the audit looks at the readings as the replay does: a calibrated scale error is corrected
    calibrated = audit_of(faults.scale(clean_log(), "steering", "steer", 1.1), tmp_path,
                          overrides=["sensors.steering.scale_error=0.1"])
    assert not_info(calibrated) == []
    assert only(calibrated, "yaw_rate", "steering")["value"] == pytest.approx(1.0, abs=0.01)


@pytest.mark.parametrize("override,k", [("sensors.steering.steering_ratio=2.0", 0.5), ("vehicle.wheelbase_m=3.0", 0.9)])
def test_bicycle_model_uses_the_configured_steering_conversion_and_wheelbase(tmp_path, override, k):
    result = audit_of(clean_log(), tmp_path, overrides=[override])
    assert only(result, "yaw_rate", "steering")["value"] == pytest.approx(k, abs=0.01)
    assert not_info(result) == [("warning", "steering", "yaw_rate")]


def test_absent_field_values_are_a_warning_with_counts(tmp_path):
    result = audit_of(faults.blank(clean_log(), "ahrs", "pitch", [5, 6, 7]), tmp_path)
    assert not_info(result) == [("warning", "ahrs", "absent")]
    absent = only(result, "absent", "ahrs")
    assert absent["value"] == 3 and "pitch in 3 of 1800" in absent["message"]


def test_sensors_missing_from_the_log_or_from_the_config(tmp_path):
    text = DEFAULT_CONFIG_PATH.read_text()
    config = tmp_path / "no-doppler.toml"
    config.write_text(text[: text.index("[sensors.doppler]")] + text[text.index("[sensors.compass]"):])
    short = {name: column[clean_log()["t"] < 30.0] for name, column in clean_log().items()}
    result = audit_of(short, tmp_path, config=str(config))
    assert not_info(result) == [("blocker", "doppler", "presence"), ("warning", "survey", "presence")]
    assert only(result, "presence", "doppler")["message"] == (
        "300 row(s) in the logs, but no [sensors.doppler] in the config: replay refuses the log")
    assert only(result, "presence", "survey")["message"] == "configured, but no rows in any input file"
    assert "doppler" not in result["sensors"]


def test_unreadable_log_is_a_read_blocker_with_the_readers_message(tmp_path):
    log = dict(clean_log())
    log["sensor"] = np.where(log["sensor"] == "doppler", "radar", log["sensor"])
    result = audit_of(log, tmp_path, "log.csv")
    assert [(f["level"], f["sensor"], f["check"]) for f in result["findings"]] == [("blocker", None, "read")]
    assert re.match(r".*log\.csv: row 5 \(line 6\): column 'sensor': unknown sensor 'radar'",
                    result["findings"][0]["message"])
    assert result["sensors"] == {} and result["counts"] == {"blocker": 1, "warning": 0, "info": 0}


def test_findings_are_ranked_by_level_sensor_and_time_and_deterministic(tmp_path):
    log = faults.gap(clean_log(), "gps", 20.0, 40.0)
    log = faults.gap(log, "encoder", 100.0, 110.0)
    log = faults.gap(log, "encoder", 30.0, 35.0)
    log = faults.time_reversal(log, "compass", 10)
    result = audit_of(log, tmp_path)
    keys = [(LEVELS.index(f["level"]), f["sensor"] or "") for f in result["findings"]]
    assert keys == sorted(keys)
    assert not_info(result) == [("blocker", "compass", "time_backwards"), ("warning", "encoder", "gap"),
                                ("warning", "gps", "gap")]
    assert "29.950 to 35.000 s (5.1 s); 99.950 to 110.000 s (10.0 s)" in only(result, "gap", "encoder")["message"]
    again = audit_logs([tmp_path / "log.parquet"])
    assert json.dumps(again) == json.dumps(result)
    assert set(result["thresholds"]) == set(THRESHOLDS) and result["thresholds"]["gap_factor"] == 10.0


def test_markdown_lists_sensors_and_findings_by_level(clean_result):
    text = audit_markdown(clean_result)
    assert "**0 blockers, 0 warnings, 17 info** (nothing blocks a replay)" in text
    assert "| encoder | encoder | 3601 | 3601 | 0.05 | 20 | 0.05 to 0.05 |" in text
    assert "### Blockers\n\n- none\n\n### Warnings\n\n- none\n\n### Info\n\n- **ahrs** `clock_skew`: " in text


# --------------------------------------------------------------------------- the command line


def invoke(args):
    return CliRunner().invoke(cli, [str(a) for a in args], prog_name="kalnav", catch_exceptions=False)


def test_cli_clean_log_exits_0_with_the_markdown_report(tmp_path):
    path = tmp_path / "log.parquet"
    write_table(path, clean_log(), "parquet")
    result = invoke(["audit", path])
    assert result.exit_code == 0, result.output
    assert result.stdout.startswith("# kalnav audit\n\nLogs: ")
    assert "**0 blockers, 0 warnings, 17 info**" in result.stdout
    assert "- **encoder** `stationary`: 3 stationary interval(s)" in result.stdout
    assert result.stderr == ""


def test_cli_names_the_overrides_in_the_report_and_the_json(tmp_path):
    path = tmp_path / "log.parquet"
    write_table(path, clean_log(), "parquet")
    markdown = invoke(["audit", path, "--set", "sensors.gps.gate=false", "--set", "vehicle.wheelbase_m=2.5"]).stdout
    assert (f"Logs: {path}; config: <built-in default> with --set sensors.gps.gate=false --set vehicle.wheelbase_m=2.5\n"
            in markdown)
    document = json.loads(invoke(["audit", path, "--json", "--set", "vehicle.wheelbase_m=2.5"]).stdout)
    assert document["config_overrides"] == ["vehicle.wheelbase_m=2.5"]


def test_cli_blocker_exits_1_and_names_it(tmp_path):
    path = tmp_path / "log.csv"
    write_table(path, faults.time_reversal(clean_log(), "gyro", 1000), "csv")
    result = invoke(["audit", path])
    assert result.exit_code == 1
    assert "**1 blocker, 0 warnings," in result.stdout
    assert "- **gyro** `time_backwards`: " in result.stdout
    assert "time goes backwards at 1 row(s) of gyro: row " in result.stdout
    assert result.stderr == "kalnav audit: 1 blocker(s): gyro time_backwards\n"


def test_cli_json_is_the_library_result(tmp_path):
    path = tmp_path / "log.parquet"
    write_table(path, faults.gap(clean_log(), "encoder", 30.0, 42.0), "parquet")
    result = invoke(["audit", path, "--json", "--set", "sensors.gps.enabled=false"])
    assert result.exit_code == 0, result.output
    printed = json.loads(result.stdout)
    assert printed == json.loads(json.dumps(audit_logs([str(path)], overrides=["sensors.gps.enabled=false"])))
    assert [(f["level"], f["check"]) for f in printed["findings"] if f["level"] != "info"] == [("warning", "gap")]
    assert "(disabled in the config)" in only(printed, "rate", "gps")["message"]


def test_cli_bad_override_exits_1_naming_the_key(tmp_path):
    path = tmp_path / "log.parquet"
    write_table(path, clean_log(), "parquet")
    result = invoke(["audit", path, "--set", "vehicle.wheelbase=3"])
    assert result.exit_code == 1
    assert "vehicle.wheelbase" in result.stderr and result.stdout == ""


def test_second_gyro_is_compared_with_the_first_for_skew_and_scale(tmp_path):
    log = clean_log()
    gyro = log["sensor"] == "gyro"
    both = {name: np.concatenate([column, column[gyro]]) for name, column in log.items()}
    both["sensor"] = np.concatenate([log["sensor"], np.full(int(gyro.sum()), "gyro2")])
    both = faults.clock_skew(faults.scale(both, "gyro2", "wz", 0.9), "gyro2", 0.2)
    config = tmp_path / "two-gyros.toml"
    config.write_text(DEFAULT_CONFIG_PATH.read_text() + '\n[sensors.gyro2]\ntype = "gyro"\nsigma_degps = 0.3\n')
    result = audit_of(both, tmp_path, config=str(config))
    assert not_info(result) == [("warning", "gyro2", "clock_skew"), ("warning", "gyro2", "yaw_rate")]
    assert only(result, "clock_skew", "gyro2")["value"] == pytest.approx(0.2, abs=0.005)
    assert only(result, "yaw_rate", "gyro2")["value"] == pytest.approx(0.9, abs=0.005)


def test_readings_marked_low_quality_are_counted_per_sensor(tmp_path):
    """The quality check counts the fixes the GPS quality rules would drop, as info."""
    from kalnav_cli.audit import audit_logs

    path = tmp_path / "log.csv"
    path.write_text("t,sensor,x,y,z,v,satellites\n0.0,gps,0,0,0,,9\n0.5,encoder,,,,1.0,\n1.0,gps,0,1,0,,2\n"
                    "1.5,gps,0,2,0,,3\n2.0,gps,0,3,0,,9\n")
    result = audit_logs([path], None, ["sensors.gps.min_satellites=5"])
    (quality,) = [f for f in result["findings"] if f["check"] == "quality"]
    assert quality["level"] == "info" and quality["sensor"] == "gps" and quality["value"] == 2
    assert quality["message"].startswith("2 of 4 readings are marked low_quality") and quality["t_s"] == 1.0
    assert not [f for f in audit_logs([path])["findings"] if f["check"] == "quality"]  # no rule, no finding
