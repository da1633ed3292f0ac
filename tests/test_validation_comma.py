"""comma2k19 (issue 6's targets, issue 5's real-data figures), when ``../shared/datasets`` is
present: CAN speed, gyro and u-blox fixes (configs/examples/comma2k19.toml) scored against the
reference pose; the u-blox latency and the CAN speed scale estimated by ``kalnav calibrate`` and
by the filter's calibration states; dead reckoning before and after calibration.

Figures and commands: README (Validation on recorded logs) and configs/examples/comma2k19.toml.
The first test is synthetic (no dataset): the output grid must not move the track, which the
comma2k19 figures depend on."""

import functools
import re
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from kalnav_cli.alterations import parse_alterations
from kalnav_cli.cli.main import cli
from kalnav_cli.config import load_config
from kalnav_cli.evaluate import evaluate
from kalnav_cli.pipeline import replay, replay_to_folder

ROOT = Path(__file__).resolve().parents[1]
COMMA = ROOT.parent / "shared" / "datasets" / "comma2k19_segment"
CONFIG = ROOT / "configs" / "examples" / "comma2k19.toml"
LOGS = ("can_speed_wheels.csv", "imu.csv", "gnss_ublox_fix.csv")
#: The segment's first pose time (boot clock, s): outages are placed from it.
T0 = 46408.5475
#: The CAN speed scale the issue gives (true speed = SCALE * CAN speed), and its tolerance.
SCALE, SCALE_TOLERANCE = 1.0087, 0.002

needs_data = pytest.mark.skipif(not COMMA.is_dir(),
                                reason=f"{COMMA} absent: the recorded logs are not on this machine")


def test_the_output_grid_does_not_move_the_track(tmp_path):
    """An encoder at 88.5 Hz (times off the output grid), 10 m/s straight ahead: 190 m at 19 s
    whatever the output step. The loop once predicted the span from the last reading to each
    output time twice (+5.6 % at a 0.1 s step, +55 % at 0.01 s)."""
    t = np.round(np.arange(0.0, 20.0, 0.0113), 6)
    pd.DataFrame({"t": t, "sensor": "encoder", "v": 10.0}).to_csv(tmp_path / "log.csv", index=False)
    for step in (0.1, 0.01):
        states = replay([tmp_path / "log.csv"], overrides=[f"filter.predict_step_s={step}",
                                                           "filter.initial.speed_mps=10.0"]).tables["states"]
        assert np.interp(19.0, states["t"], states["y"]) == pytest.approx(190.0, abs=1e-6), step


def logs(gps: str = "gnss_ublox_fix.csv") -> list:
    return [str(COMMA / name) for name in (*LOGS[:2], gps)]


def calibrate(config: Path, out: Path, gps: str = "gnss_ublox_fix.csv") -> dict:
    """``kalnav calibrate`` of the segment: the written config's text and TOML, and stdout."""
    result = CliRunner().invoke(cli, ["calibrate", *logs(gps), "--config", str(config), "--out", str(out)],
                                prog_name="kalnav", catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return {"out": out, "stdout": result.stdout, "text": out.read_text(), "document": tomllib.loads(out.read_text())}


def comment_sigma(text: str, key: str) -> float:
    """The sigma of the comment kalnav calibrate writes above ``key = ...``."""
    return float(re.search(rf"^# {key} = \S+ \+- (\S+)", text, re.M).group(1))


def filter_estimate(stdout: str, state: str) -> tuple:
    """``(value, sigma)`` in % of the augmented filter's ``state`` from calibrate's stdout."""
    match = re.search(rf"filter: {re.escape(state)} = (\S+) \+- (\S+) %", stdout)
    return float(match.group(1)), float(match.group(2))


@functools.cache
def folder(tmp: str) -> dict:
    """The reference (the pose's ENU, which is the nav frame), the calibrated config, and the
    config with the pose as the position sensor, in ``tmp``."""
    tmp = Path(tmp)
    pose = pd.read_csv(COMMA / "pose_ground_truth.csv")
    reference = tmp / "reference.csv"
    pose.rename(columns={"t_boot_s": "t", "east_m": "x", "north_m": "y"})[["t", "x", "y"]].to_csv(reference,
                                                                                               index=False)
    # the pose as a gps sensor: its lat, lon and ellipsoidal height, 0.1 m
    text = CONFIG.read_text()
    for old, new in (('match = "gnss_ublox_fix.csv"', 'match = "pose_ground_truth.csv"'),
                     ('"gps.height" = "alt_m"', '"gps.height" = "height_m"'),
                     ("sigma_m = [0.5, 0.5, 1.5]", "sigma_m = [0.1, 0.1, 0.1]")):
        assert old in text
        text = text.replace(old, new)
    (tmp / "pose.toml").write_text(text)
    return {"tmp": tmp, "reference": reference, "pose_velocity": pose,
            "ublox": calibrate(CONFIG, tmp / "calibrated.toml"),
            "pose": calibrate(tmp / "pose.toml", tmp / "pose-calibrated.toml", "pose_ground_truth.csv")}


@pytest.fixture(scope="module")
def comma(tmp_path_factory):
    return folder(str(tmp_path_factory.mktemp("comma")))


def scored(comma, config, name, window=None, overrides=(), **alterations) -> dict:
    """Replay into ``tmp/name`` and score it against the pose (``window``: seconds from T0)."""
    run_dir = comma["tmp"] / name
    replay_to_folder(logs(), run_dir, config=config, overrides=list(overrides),
                     alterations=parse_alterations(**alterations), force=True)
    absolute = None if window is None else (T0 + window[0], T0 + window[1])
    return evaluate(run_dir, comma["reference"], window=absolute)["horizontal"]


@needs_data
def test_the_example_config_maps_the_three_files_into_the_poses_frame():
    config = load_config(CONFIG)
    assert sorted(config.sensors) == ["encoder", "gps", "gyro"]
    assert config.inputs["imu"].columns == {"gyro.wz": "gyro_down_radps", "gyro.acc_forward": "acc_fwd_mps2",
                                            "gyro.pitch_rate": "gyro_right_radps"}
    assert config.inputs["imu"].scale == {"gyro.wz": -1.0}  # down (clockwise) to Kelly's counter-clockwise
    assert config.inputs["ublox"].columns == {"gps.lat": "lat_deg", "gps.lon": "lon_deg", "gps.height": "alt_m"}
    first = pd.read_csv(COMMA / "pose_ground_truth.csv", nrows=1)
    frame = tomllib.loads(CONFIG.read_text())["nav_frame"]
    assert (frame["origin_lat_deg"], frame["origin_lon_deg"], frame["origin_height_m"]) == (
        first["lat_deg"][0], first["lon_deg"][0], first["height_m"][0])


def offset_and_sigma(calibration: dict, sensor: str) -> tuple:
    """The written ``sensors.<sensor>.time_offset_s`` and the sigma of its comment."""
    text = calibration["text"][calibration["text"].index(f"[sensors.{sensor}]"):]
    return calibration["document"]["sensors"][sensor]["time_offset_s"], comment_sigma(text, "time_offset_s")


@needs_data
def test_the_ublox_latency_is_estimated_on_the_imus_clock(comma):
    """The CAN speed is timed against the IMU's accelerometer (its stamps about 0.025 s behind
    the speed it gives), then the u-blox fixes against the CAN dead reckoning on the IMU's clock:
    about 0.08 s late. With the pose as the position sensor (the pose is on the IMU's clock) the
    fixes' offset left is within the accelerometer fit's 2 sigma of zero (it was -0.038 s against
    the CAN clock)."""
    ublox, pose = comma["ublox"], comma["pose"]
    (encoder, encoder_sigma), (offset, sigma) = (offset_and_sigma(ublox, name) for name in ("encoder", "gps"))
    pose_offset, pose_sigma = offset_and_sigma(pose, "gps")
    print(f"encoder.time_offset_s {encoder:+.4f} +- {encoder_sigma:.4f} s against the IMU; gps.time_offset_s "
          f"{offset:+.4f} +- {sigma:.4f} s; with the pose as gps {pose_offset:+.4f} +- {pose_sigma:.4f} s")
    assert 0.0 < encoder < 0.05 and encoder >= 2.0 * encoder_sigma
    assert offset == pytest.approx(-0.08, abs=0.02) and sigma < 0.01
    assert abs(pose_offset) < 2.0 * encoder_sigma


@needs_data
def test_rms_against_the_reference_pose_with_the_estimated_latency(comma):
    report = scored(comma, comma["ublox"]["out"], "all-gps")
    print(f"RMS {report['rms_m']:.3f} m, max {report['max_m']:.3f} m, coverage {report['coverage']:.3f}")
    assert report["rms_m"] <= 0.5
    # honest about it: the fixes' slow error is modelled, as bias states (1.000: the segment's one
    # draw of the bias, 0.39 m, inside its 0.5 m sigma; 0.139 with 0.5 m of white noise alone)
    assert report["coverage"] >= 0.85


@needs_data
@pytest.mark.parametrize("start_s", [10.0, 20.0, 30.0])
def test_a_20_s_ublox_gap_stays_within_2_5_m(comma, start_s):
    window = (start_s, start_s + 20.0)
    gap = f"gps:{T0 + window[0]:.4f}-{T0 + window[1]:.4f}"
    report = scored(comma, comma["ublox"]["out"], f"gap-{start_s:g}", window=window, outage=[gap])
    print(f"gap {window}: max {report['max_m']:.3f} m, RMS {report['rms_m']:.3f} m, coverage {report['coverage']:.3f}")
    assert report["max_m"] <= 2.5
    # the gap's growing error stays inside the ellipse (1.00 in each; from 30 s 0.000 with white
    # noise alone at 0.5 m, 0.28 at 1.2 m)
    assert report["coverage"] >= 0.85


@needs_data
@pytest.mark.parametrize("source", ["ublox", "pose"])
def test_the_can_speed_scale_from_the_batch_fit_and_the_filter_state(comma, source):
    """Against the u-blox fixes (issue 6) and against the reference pose (issue 5): true speed =
    CAN / (1 + k) = 1.0087 CAN within 0.002, from both estimators."""
    calibration = comma[source]
    k = calibration["document"]["sensors"]["encoder"]["scale_error"]
    sigma = comment_sigma(calibration["text"], "scale_error")
    k_filter, sigma_filter = (value / 100.0 for value in filter_estimate(calibration["stdout"], "encoder.scale_error"))
    print(f"{source}: batch k {100 * k:+.3f} +- {100 * sigma:.3f} % (scale {1 / (1 + k):.5f}); filter "
          f"{100 * k_filter:+.3f} +- {100 * sigma_filter:.3f} % (scale {1 / (1 + k_filter):.5f})")
    assert 1.0 / (1.0 + k) == pytest.approx(SCALE, abs=SCALE_TOLERANCE)
    assert 1.0 / (1.0 + k_filter) == pytest.approx(SCALE, abs=SCALE_TOLERANCE)
    assert 0.0 < sigma < SCALE_TOLERANCE and 0.0 < sigma_filter < SCALE_TOLERANCE


def without_states(config_text: str) -> str:
    """A config without its ``[sensors.*.states.*]`` tables: with no position reference a scale
    state is unobservable, and the extended filter walks it (+17 % over the segment)."""
    return re.sub(r"^\[sensors\.\w+\.states\.\w+\]\n(?:(?!\[).*\n)*", "", config_text, flags=re.M)


def along_track_final_m(comma, run_dir: Path) -> float:
    """The final error of a run's track along the pose's velocity (m; positive ahead)."""
    states = pd.read_parquet(run_dir / "states.parquet")
    pose = comma["pose_velocity"].iloc[-1]
    error = np.array([np.interp(pose["t_boot_s"], states["t"], states[c]) for c in ("x", "y")]) - np.array(
        [pose["east_m"], pose["north_m"]])
    direction = np.array([pose["vel_east_mps"], pose["vel_north_mps"]])
    return float(error @ direction / np.linalg.norm(direction))


@needs_data
def test_dead_reckoning_after_calibration_drifts_less_along_track(comma):
    """The u-blox for the first 10 s (the heading), withheld for the last 50 s (864 m). The
    batch calibration corrects the speed (along track); the cross-track drift is the gyro bias
    the car never stops to show."""
    figures = {}
    for name, config in (("before", CONFIG), ("after", comma["ublox"]["out"])):
        path = comma["tmp"] / f"dr-{name}.toml"
        path.write_text(without_states(Path(config).read_text()))
        assert "states" not in tomllib.loads(path.read_text())["sensors"]["encoder"]
        report = scored(comma, path, f"dr-{name}", window=(10.0, 61.0), outage=[f"gps:{T0 + 10.0:.4f}-{T0 + 61.0:.4f}"])
        figures[name] = (report, along_track_final_m(comma, comma["tmp"] / f"dr-{name}"))
    for name, (report, along) in figures.items():
        print(f"{name}: final {report['final_m']:.2f} m ({report['final_percent_of_distance']:.3f} % of "
              f"{report['distance_m']:.0f} m), along track {along:+.2f} m, RMS {report['rms_m']:.2f} m")
    (before, along_before), (after, along_after) = figures["before"], figures["after"]
    assert abs(along_after) < abs(along_before) / 3.0
    assert after["final_percent_of_distance"] < before["final_percent_of_distance"]
