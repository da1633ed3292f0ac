"""Recorded logs (issues 5 and 6), when ``../shared/datasets`` is present: Victoria Park calibrated
without a gyro (encoder scale, steering bias, scale, cubic and the steering's and GPS's time
offsets against GPS), the example config's calibration keys equal to that calibration, and the
dead reckoning before and after it."""

import functools
import math
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from kalnav_cli.alterations import parse_alterations
from kalnav_cli.cli.main import cli
from kalnav_cli.config import load_config
from kalnav_cli.config.toml_text import dump_toml
from kalnav_cli.io import read_table
from kalnav_cli.pipeline import replay

ROOT = Path(__file__).resolve().parents[1]
DATASETS = ROOT.parent / "shared" / "datasets"
VICTORIA_PARK = DATASETS / "victoria_park"
VP_CONFIG = ROOT / "configs" / "examples" / "victoria_park.toml"

#: Dead reckoning is scored over the start of the log (s): from a guessed initial heading (README:
#: about 35 deg from east) the steering-only heading is lost within about 300 s either way, and
#: the tracks then wander inside the 300 m park (about 200 m RMS over the whole run, calibrated or
#: not), which measures no calibration.
DR_SCORED_UNTIL_S = 250.0

#: The odometry fit's window for this log (s): the example config's comment gives the reason.
ODOMETRY_WINDOW_S = 160.0

pytestmark = pytest.mark.skipif(not VICTORIA_PARK.is_dir(),
                                reason=f"{VICTORIA_PARK} absent: the recorded logs are not on this machine")


#: The example config's calibration keys, zeroed to give the uncalibrated input of the calibration.
CALIBRATION_KEYS = {"encoder": ("scale_error", "time_offset_s"), "gps": ("time_offset_s",),
                    "steering": ("bias_deg", "scale_error", "cubic_per_rad2", "time_offset_s")}


def vp_logs() -> list:
    return [str(VICTORIA_PARK / "dr.csv"), str(VICTORIA_PARK / "gps.csv")]


def uncalibrated(folder: Path) -> Path:
    """The example config with its calibration keys (:data:`CALIBRATION_KEYS`) at zero, written into
    ``folder``."""
    document = tomllib.loads(VP_CONFIG.read_text())
    for sensor, keys in CALIBRATION_KEYS.items():
        for key in keys:
            document["sensors"][sensor][key] = 0.0
    path = folder / "vp-uncalibrated.toml"
    path.write_text(dump_toml(document))
    return path


@functools.cache
def calibrated(folder: str) -> dict:
    """``kalnav calibrate`` of Victoria Park with the uncalibrated example config, written into
    ``folder``."""
    config = uncalibrated(Path(folder))
    out = Path(folder) / "vp-calibrated.toml"
    result = CliRunner().invoke(cli, ["calibrate", *vp_logs(), "--config", str(config), "--out", str(out),
                                      "--no-filter", "--odometry-window-s", str(ODOMETRY_WINDOW_S)],
                                prog_name="kalnav", catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return {"in": config, "out": out, "stdout": result.stdout, "stderr": result.stderr, "text": out.read_text(),
            "document": tomllib.loads(out.read_text())}


@pytest.fixture(scope="module")
def vp(tmp_path_factory):
    return calibrated(str(tmp_path_factory.mktemp("vp")))


def dr_error(config) -> dict:
    """Dead reckoning (GPS withheld) against the GPS fixes up to DR_SCORED_UNTIL_S: RMS and final
    horizontal error (m) and as % of the distance travelled by then."""
    run = replay(vp_logs(), load_config(config), alterations=parse_alterations(drop=["gps"]))
    states = run.tables["states"]
    gps = read_table(VICTORIA_PARK / "gps.csv")
    t = np.asarray(gps["time_s"], float)
    scored = t <= DR_SCORED_UNTIL_S
    error = np.hypot(np.interp(t, states["t"], states["x"]) - np.asarray(gps["x_east_m"]),
                     np.interp(t, states["t"], states["y"]) - np.asarray(gps["y_north_m"]))[scored]
    # distance = integral of |v| dt
    distance = np.concatenate(([0.0], np.cumsum(np.abs(states["v"][1:]) * np.diff(states["t"]))))
    travelled = float(np.interp(t[scored][-1], states["t"], distance))
    rms = float(np.sqrt(np.mean(error**2)))
    return {"rms_m": rms, "final_m": float(error[-1]), "rms_percent": 100.0 * rms / travelled,
            "final_percent": 100.0 * float(error[-1]) / travelled, "distance_m": travelled}


def test_victoria_park_calibrates_encoder_scale_steering_and_time_offsets_without_a_gyro(vp):
    sensors = vp["document"]["sensors"]
    encoder, steering, gps = sensors["encoder"], sensors["steering"], sensors["gps"]
    print(f"encoder scale_error {encoder['scale_error']:+.5f}, steering bias {steering['bias_deg']:+.4f} deg, "
          f"scale_error {steering['scale_error']:+.4f}, cubic {steering['cubic_per_rad2']:+.3f} /rad^2, "
          f"time offsets steering {steering['time_offset_s']:+.3f} s, gps {gps['time_offset_s']:+.3f} s")
    # each value written with its sigma and the gyro-free method in the comment above it
    comments = " ".join(line[2:] for line in vp["text"].splitlines() if line.startswith("# "))
    assert comments.count("(1 sigma): bicycle model (no gyro) dead-reckoned from encoder and steering, encoder "
                          "at -0.76 m on body x vs gps positions in windows of 160 s") == 5  # k; b, s, c3; gps offset
    assert "kalnav calibrate: 6 of 6 parameters determined" in vp["stdout"]
    assert "not determined" not in vp["stderr"]
    # plausible for a car: a small scale error, a steering bias under a degree
    assert abs(encoder["scale_error"]) < 0.02 and 0.1 < abs(steering["bias_deg"]) < 1.0
    sigma = float(comments.split("bias = ")[1].split("+-")[1].split()[0])  # deg
    assert 0.0 < sigma < 0.2 and abs(steering["bias_deg"]) > 3.0 * sigma
    # the steering shares the encoder's clock (the same logger): its offset is determined, within
    # 2 sigma of zero and not written; the GPS is stamped about a second early against them
    # "time_offset_s = 1.18088 +- 0.096 s (1 sigma): ...": fitted value and sigma
    written = [(float(value), float(sigma)) for value, sigma in
               re.findall(r"time_offset_s = (\S+) \+- (\S+) s \(1 sigma\)", comments)]
    assert [value for value, _ in written] == pytest.approx([gps["time_offset_s"]], abs=1e-4)
    assert 0.9 < gps["time_offset_s"] < 1.5 and gps["time_offset_s"] > 4.0 * written[0][1]
    assert steering["time_offset_s"] == 0.0
    steering_offset = re.search(r"- steering\.time_offset_s: (\S+) \+- (\S+) ms", vp["text"])
    assert abs(float(steering_offset[1])) < 2.0 * float(steering_offset[2])


def test_the_example_config_holds_that_calibration_on_the_gps_clock(vp):
    """The example's calibration keys are those of the calibration, the time offsets all moved by
    the GPS's (the replay is unchanged but for its time base, which is then the GPS fixes')."""
    fitted, example = vp["document"]["sensors"], tomllib.loads(VP_CONFIG.read_text())["sensors"]
    shift = -fitted["gps"]["time_offset_s"]
    for sensor, keys in CALIBRATION_KEYS.items():
        for key in keys:
            expected = fitted[sensor][key] + (shift if key == "time_offset_s" else 0.0)
            assert example[sensor][key] == pytest.approx(expected, abs=1e-3, rel=5e-3), (sensor, key)


def test_calibrated_dead_reckoning_drifts_less(vp):
    before, after = dr_error(vp["in"]), dr_error(vp["out"])
    print(f"dead reckoning to {DR_SCORED_UNTIL_S:g} s ({before['distance_m']:.0f} m): RMS {before['rms_m']:.1f} m "
          f"({before['rms_percent']:.2f} %) uncalibrated, {after['rms_m']:.1f} m ({after['rms_percent']:.2f} %) "
          f"calibrated; final {before['final_m']:.1f} m -> {after['final_m']:.1f} m")
    assert after["rms_percent"] < 0.8 * before["rms_percent"]
    assert math.isfinite(before["rms_m"]) and before["distance_m"] > 300.0
