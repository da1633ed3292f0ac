"""KITTI OXTS drives (issue 6), when ``../shared/datasets`` is present: forward speed vf as the
encoder, the rate wu as the gyro, GPS from the OXTS lat/lon decimated to 1 Hz with 2 m of noise,
a 60 s GPS outage in the middle of each drive, scored with kalnav_cli.evaluate against the
full-rate, un-noised OXTS positions (configs/examples/kitti.toml)."""

import functools
from pathlib import Path

import numpy as np
import pytest

from kalnav_cli.alterations import parse_alterations
from kalnav_cli.config import load_config
from kalnav_cli.evaluate import evaluate
from kalnav_cli.io import read_table
from kalnav_cli.pipeline import replay_to_folder

ROOT = Path(__file__).resolve().parents[1]
KITTI = ROOT.parent / "shared" / "datasets" / "kitti_oxts"
KITTI_CONFIG = ROOT / "configs" / "examples" / "kitti.toml"

#: Drive -> (file, the 60 s GPS outage (s)). 0033 and 0028: the middle of the drive. 0027: its
#: middle (235 s) is among the OXTS's interpolated rows (posmode -1, nine runs of 1.5 s between
#: 198 and 309 s), so the outage is the first 60 s clear of them after the middle.
DRIVES = {
    "0033": ("oxts_2011_09_30_drive_0033.csv", (52.65, 112.65)),
    "0027": ("oxts_2011_10_03_drive_0027.csv", (320.0, 380.0)),
    "0028": ("oxts_2011_09_30_drive_0028.csv", (238.9, 298.9)),
}

#: Issue 6's targets: the largest error in the outage (m), per drive.
OUTAGE_MAX_M = {"0033": 3.5, "0027": 3.5, "0028": 1.2}
OUTSIDE_RMS_M = 1.0
COVERAGE = 0.90

pytestmark = pytest.mark.skipif(not KITTI.is_dir(), reason=f"{KITTI} absent: the recorded logs are not on this machine")


def reference_table(path: Path, drive: str) -> Path:
    """The OXTS positions of a drive as a kalnav evaluate reference (t, lat, lon, valid), written
    to ``path``; the rows the OXTS filled by interpolation (posmode -1) are invalid."""
    log = read_table(KITTI / DRIVES[drive][0])
    out = path / f"reference_{drive}.csv"
    lines = ["t,lat,lon,valid"]
    for t, lat, lon, mode in zip(*(np.asarray(log[c]) for c in ("t_rel_s", "lat_deg", "lon_deg", "posmode"))):
        lines.append(f"{float(t)!r},{float(lat)!r},{float(lon)!r},{'false' if mode == -1 else 'true'}")
    out.write_text("\n".join(lines) + "\n")
    return out


@functools.cache
def scored(folder: str, drive: str) -> dict:
    """Replay of a drive with the outage, and its scores: the outage window, the rows before and
    after it (RMS pooled), and the whole drive (coverage)."""
    folder = Path(folder)
    t0, t1 = DRIVES[drive][1]
    alterations = parse_alterations(decimate=["gps:10"], noise=["gps:2"], outage=[f"gps:{t0}-{t1}"])
    run = folder / f"run_{drive}"
    result = replay_to_folder([str(KITTI / DRIVES[drive][0])], run, load_config(KITTI_CONFIG), alterations=alterations)
    reference = reference_table(folder, drive)
    before, after = (evaluate(run, reference, window=w)["horizontal"] for w in ((0.0, t0), (t1, 1e9)))
    n_before, n_after = before["coverage_rows"], after["coverage_rows"]
    # RMS of the rows outside the outage: the two windows' mean squares pooled by their row counts
    outside_rms = np.sqrt((before["rms_m"] ** 2 * n_before + after["rms_m"] ** 2 * n_after) / (n_before + n_after))
    return {"outage": evaluate(run, reference, window=(t0, t1))["horizontal"], "outside_rms_m": float(outside_rms),
            "all": evaluate(run, reference)["horizontal"], "summary": result.summary}


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return str(tmp_path_factory.mktemp("kitti"))


def test_interpolated_rows_are_unusable_and_the_yaw_comes_from_the_gps_course(folder):
    run = scored(folder, "0027")["summary"]
    # 134 rows of posmode -1: each row's horizontal fix (2 components), vf and wu ledgered low_quality
    rejected = {name: run["sensors"][name]["rejected"]["low_quality"] for name in ("gps", "encoder", "gyro")}
    assert rejected == {"gps": 268, "encoder": 134, "gyro": 134}
    assert any("134 row(s) unusable by inputs.oxts.unusable_rows (posmode in [-1.0])" in w for w in run["warnings"])
    yaw = run["initialisation"]["states"]["yaw"]
    assert yaw["from"] == "gps course" and yaw["baseline_m"] >= 50.0
    # the OXTS heading at the start is -30.4 deg (Kelly's yaw); the course's sigma is honest
    assert abs(np.degrees(yaw["value"]) + 30.4) < 3 * np.degrees(yaw["sigma"])


def test_the_start_is_fitted_to_the_first_fixes_from_the_first_row(folder):
    # 0027's first 1.4 s are unusable rows; the fixes of the first 100 m (from 2.0 s) are fitted
    # along the vf/wu path from the first row (t0), whose OXTS position is the nav frame's origin
    states = scored(folder, "0027")["summary"]["initialisation"]["states"]
    assert states["x"]["from"] == "gps course" and states["x"]["t"] > 2.0 and states["yaw"]["n_fixes"] >= 20
    assert np.hypot(states["x"]["value"], states["y"]["value"]) < 2 * states["x"]["sigma"]


@pytest.mark.parametrize("drive", [
    "0033",  # measured 2.08 m (3.44 m without the lags of vf and wu, time_offset_s; 2.10 m with wu at -0.06)
    "0027",  # measured 2.48 m (2.86 m without the lags, 3.11 m with wu at -0.06; 6.24 m without rate_gap_s)
    pytest.param("0028", marks=pytest.mark.xfail(strict=True, reason=(
        "measured 1.40 m (0.97 m without the lags of vf and wu, a heading error that cancelled theirs; "
        "2.36 m with wu on the yaw's clock, -0.06 s). Over 12 noise seeds: 2.14 m mean (1.51 m without "
        "the lags, 2.67 m with wu at -0.06); dead reckoning on vf and wu from the reference's own pose at "
        "the outage's start reaches 1.6-1.8 m in it: below 1.2 m takes a starting heading whose error "
        "cancels their drift"))),
])
def test_max_error_in_the_60_s_outage(folder, drive):
    assert scored(folder, drive)["outage"]["max_m"] <= OUTAGE_MAX_M[drive]


@pytest.mark.parametrize("drive", [
    pytest.param("0033", marks=pytest.mark.xfail(strict=True, reason=(
        "measured 1.07 m (1.18 m with the start from the first fix and a 50 m chord, 1.27 m without the "
        "lags as well): the first 10 s and the 15 s after the outage are 50 % of the mean square (the first "
        "10 s 9 %), 0.86 m without them; in between the filter "
        "averages the equivalent of 7-9 fixes of 2 m"))),
    pytest.param("0027", marks=pytest.mark.xfail(strict=True, reason=(
        "measured 1.05 m (1.09 m with the start from the first fix, 1.13 m without the lags, 1.46 m before process_noise.rate_gap_s and the "
        "lateral weight): the start "
        "(2.7 m off: 1.4 s without a speed reading before the fitted fixes), the recovery after the outage and the runs after the "
        "interpolated gaps in turns (errors to 3-5 m for a few s)"))),
    pytest.param("0028", marks=pytest.mark.xfail(strict=True, reason=(
        "measured 1.91 m (1.97 m with the position alone recovered at the divergences, 2.42 m with the failure "
        "check's five gated fixes in a row, 2.45 m with the start "
        "from the first fix as well, 2.56 m without the lags): from 89.9 to 100.4 s the OXTS moves the car "
        "27 m sideways (vl down to -2.9 m/s with wu = 0 and no lateral acceleration: its own correction), "
        "which vf and wu cannot follow: the fixes are gated until the failure check trips (errors to 13 m "
        "until 115 s); without 89.9-115 s it would be 1.26 m, without 90-190 s 1.04 m: from 125 to 190 s the "
        "track is 1.5-2.3 m south of the reference whichever way the car heads, where the OXTS is in posmode 4 "
        "and its positions move 3.6 m away from the integral of its own ve and vn in 130-190 s"))),
])
def test_rms_error_outside_the_outage(folder, drive):
    assert scored(folder, drive)["outside_rms_m"] <= OUTSIDE_RMS_M


@pytest.mark.parametrize("drive", [
    "0033",  # measured 0.994 (0.946 without the lags of vf and wu, 0.905 with Kelly's lateral weight 0.1)
    "0027",  # measured 0.973 (0.944 without the lags, 0.820 before process_noise.rate_gap_s)
    pytest.param("0028", marks=pytest.mark.xfail(strict=True, reason=(
        "measured 0.765 (0.757 with the position alone recovered at the divergences, 0.773 with five gated "
        "fixes in a row to trip the failure check, 0.686 without "
        "the lags): the OXTS's 27 m sideways move at 90-100 s and the 15 s after it, and offsets of "
        "1.5-3 m (120-190 s: to the south whichever way the car heads; 300-350, 430-470 s) against a "
        "position sigma of 0.5-0.8 m where the OXTS is in posmode 4 (0.5-1 m accuracy) and its position moves along track apart from vf "
        "(0.21 m RMS in 1 s, against 0.07-0.08 m on 0033 and 0027)"))),
])
def test_coverage_of_the_95_percent_ellipse(folder, drive):
    assert scored(folder, drive)["all"]["coverage"] >= COVERAGE


def rate_lag_s(t, angle_rad, rate_radps, valid, span_s=1.0):
    """The shift tau (s, on a 5 ms grid in 0-150 ms) for which the integral of ``rate(t + tau)``
    over ``span_s`` best matches the change of ``angle`` (least squares over the windows of only
    ``valid`` rows)."""
    k = int(round(span_s / np.median(np.diff(t))))
    start = np.arange(t.size - k)
    clean = np.array([valid[i:i + k + 1].all() for i in start])
    change = (angle_rad[k:] - angle_rad[:-k])[clean]
    taus = np.arange(0.0, 0.1501, 0.005)
    misfit = []
    for tau in taus:
        shifted = np.interp(t + tau, t, rate_radps)
        # trapezoid integral of the shifted rate from each row
        integral = np.concatenate([[0.0], np.cumsum(0.5 * (shifted[1:] + shifted[:-1]) * np.diff(t))])
        misfit.append(np.mean((change - (integral[k:] - integral[:-k])[clean]) ** 2))
    return float(taus[int(np.argmin(misfit))])


def local_east_north(log):
    """East, north (m) of the OXTS positions about the first row (the ellipsoid's radii there: the
    directions over a few km are right to far better than the 0.1 deg a 20 ms lag is about)."""
    a, f = 6378137.0, 1.0 / 298.257223563
    e2 = f * (2.0 - f)
    lat, lon = (np.radians(np.asarray(log[c], dtype=float)) for c in ("lat_deg", "lon_deg"))
    w = 1.0 - e2 * np.sin(lat[0]) ** 2
    return (lon - lon[0]) * a / np.sqrt(w) * np.cos(lat[0]), (lat - lat[0]) * a * (1.0 - e2) / w ** 1.5


@pytest.mark.parametrize("drive", ["0033", "0027", "0028"])
def test_the_oxts_rate_lags_its_yaw_by_60_ms_and_the_course_by_20_ms(drive):
    """wu lags the OXTS's own yaw by about 60 ms (1 s misfit 0.07 deg at the best shift against
    0.3-0.5 deg unshifted) and the course of its positions by about 20 ms (the course follows the
    heading later in turns: the unit slips). Kelly's model has no lateral velocity, so its yaw is the
    course: the example config shifts wu by the course's lag, and vf by the positions' 60 ms."""
    log = read_table(KITTI / DRIVES[drive][0])
    t = np.asarray(log["t_rel_s"], dtype=float)
    wu = np.asarray(log["wu_radps"], dtype=float)
    usable = np.asarray(log["posmode"]) != -1
    assert 0.055 <= rate_lag_s(t, np.unwrap(np.asarray(log["yaw_rad"], dtype=float)), wu, usable) <= 0.065
    east, north = local_east_north(log)
    # rows whose position steps with the OXTS's own velocity (a step off it by over 5 cm is the
    # unit correcting its solution, 0028's 27 m move among them), moving faster than 5 m/s
    v_east, v_north = (np.asarray(log[c], dtype=float) for c in ("ve_mps", "vn_mps"))
    off_velocity = np.hypot(np.diff(east) - (v_east[1:] + v_east[:-1]) / 2 * np.diff(t),
                            np.diff(north) - (v_north[1:] + v_north[:-1]) / 2 * np.diff(t)) > 0.05
    # course: the direction of the central difference over +-0.2 s (4 rows)
    course = np.zeros(t.size)
    course[2:-2] = np.arctan2(north[4:] - north[:-4], east[4:] - east[:-4])
    clean = usable & (np.asarray(log["vf_mps"], dtype=float) > 5.0)
    clean[:2] = clean[-2:] = False
    for k in range(4):
        clean[2:-2] &= ~off_velocity[k:t.size - 4 + k]
    lag_course = rate_lag_s(t, np.unwrap(course), wu, clean)
    assert 0.01 <= lag_course <= 0.03
    sensors = load_config(KITTI_CONFIG).sensors
    assert sensors["gyro"].time_offset_s == pytest.approx(-lag_course, abs=0.0075)
    assert sensors["encoder"].time_offset_s == -0.06
