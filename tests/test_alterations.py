"""What-if runs (kalnav_cli.alterations): parsing, errors, and each alteration's effect on a replay."""

import json
import zlib

import numpy as np
import pytest
from click.testing import CliRunner

from kalnav_cli.alterations import (
    NO_ALTERATIONS, Alterations, Outage, add_noise, apply_alterations, parse_alterations, parse_window,
)
from kalnav_cli.cli.main import cli
from kalnav_cli.config import load_config, reference_toml
from kalnav_cli.errors import KalnavError
from kalnav_cli.io.writers import write_table
from kalnav_cli.pipeline import replay
from kalnav_cli.sim import simulate

#: Seconds of the clean drive kept (it stops from about 55 to 75 s).
CUT_S = 150.0


@pytest.fixture(scope="module")
def clean_path(tmp_path_factory):
    """The first 150 s of the clean simulated drive (seed 0) as a Parquet log."""
    log = simulate("clean", 0).log
    keep = log["t"] <= CUT_S
    path = tmp_path_factory.mktemp("alterations") / "clean.parquet"
    write_table(path, {k: np.asarray(v)[keep] for k, v in log.items()}, "parquet")
    return path


@pytest.fixture(scope="module")
def baseline(clean_path):
    return replay([clean_path])


def rows_of(result, sensor):
    res = result.tables["residuals"]
    mine = res["sensor"] == sensor
    return {name: column[mine] for name, column in res.items()}


def reasons(result, sensor):
    found = rows_of(result, sensor)["reason"]
    return {reason: int(np.sum(found == reason)) for reason in sorted(set(found))}


# --- parsing ---------------------------------------------------------------------------------


def test_parse_sorts_joins_and_keeps_outages_in_order():
    parsed = parse_alterations(
        drop=["gps", "compass", "gps"], only=["gps, encoder", "ahrs"], outage=["gps:100-220.5", "gps:-5--2"],
        decimate=["encoder:10", "ahrs:2"], time_offset=["compass:0.05", "ahrs:-1e-3"],
    )
    assert parsed == Alterations(
        drop=("compass", "gps"),
        only=("ahrs", "encoder", "gps"),
        outages=(Outage("gps", 100.0, 220.5), Outage("gps", -5.0, -2.0)),
        decimate=(("ahrs", 2), ("encoder", 10)),
        time_offsets=(("ahrs", -0.001), ("compass", 0.05)),
    )
    assert parsed.specs() == [
        "--drop compass", "--drop gps", "--only ahrs,encoder,gps", "--outage gps:100-220.5",
        "--outage gps:-5--2", "--decimate ahrs:2", "--decimate encoder:10", "--time-offset ahrs:-0.001",
        "--time-offset compass:0.05",
    ]
    assert parse_alterations() == NO_ALTERATIONS and NO_ALTERATIONS.specs() == []


@pytest.mark.parametrize("kwargs, message", [
    ({"outage": ["gps"]}, "--outage 'gps': expected SENSOR:T0-T1"),
    ({"outage": ["gps:10"]}, "--outage 'gps:10': expected SENSOR:T0-T1 with T0 and T1 in seconds, e.g. gps:100-220"),
    ({"outage": ["gps:a-b"]}, "--outage 'gps:a-b': expected SENSOR:T0-T1 with T0 and T1 in seconds"),
    ({"outage": [":1-2"]}, "--outage ':1-2': expected SENSOR:T0-T1"),
    ({"outage": ["gps:20-10"]}, "--outage 'gps:20-10': T1 (10) is before T0 (20)"),
    ({"outage": ["gps:0-1e999"]}, "--outage 'gps:0-1e999': T0 and T1 must be finite"),
    ({"decimate": ["gps:0"]}, "--decimate 'gps:0': N must be >= 1, got 0"),
    ({"decimate": ["gps:99999999999999999999999"]}, "--decimate 'gps:99999999999999999999999': N must be at most 1e+12"),
    ({"decimate": ["gps:2.5"]}, "--decimate 'gps:2.5': N must be an integer"),
    ({"decimate": ["gps:2", "gps:3"]}, "--decimate 'gps:3': sensor 'gps' is given twice"),
    ({"time_offset": ["gps:soon"]}, "--time-offset 'gps:soon': SECONDS must be a number"),
    ({"time_offset": ["gps"]}, "--time-offset 'gps': expected SENSOR:SECONDS"),
    ({"only": ["gps,,encoder"]}, "--only 'gps,,encoder': expected SENSOR,SENSOR,... (no empty names)"),
    ({"drop": [" "]}, "--drop ' ': expected a sensor name"),
    ({"noise": ["gps"]}, "--noise 'gps': expected SENSOR:SIGMA"),
    ({"noise": ["gps:loud"]}, "--noise 'gps:loud': SIGMA must be a number"),
    ({"noise": ["gps:-0.5"]}, "--noise 'gps:-0.5': SIGMA must be >= 0, got -0.5"),
    ({"noise": ["gps:inf"]}, "--noise 'gps:inf': SIGMA must be a number"),
    ({"noise": ["gps:1e999"]}, "--noise 'gps:1e999': SIGMA must be finite"),
    ({"noise": ["gps:1", "gps:2"]}, "--noise 'gps:2': sensor 'gps' is given twice"),
    ({"noise_seed": 3}, "--noise-seed 3: given without --noise"),
    ({"noise": ["gps:1"], "noise_seed": -1}, "--noise-seed -1: expected an integer >= 0"),
])
def test_malformed_specs_name_the_option_and_value(kwargs, message):
    with pytest.raises(KalnavError) as info:
        parse_alterations(**kwargs)
    assert str(info.value).startswith(message)


@pytest.mark.parametrize("kwargs, message", [
    ({"drop": ["gpx"]}, "--drop gpx: unknown sensor 'gpx' (configured: a, b)"),
    ({"only": ["a,c"]}, "--only c: unknown sensor 'c' (configured: a, b)"),
    ({"outage": ["z:1-2"]}, "--outage z: unknown sensor 'z' (configured: a, b)"),
    ({"decimate": ["z:2"]}, "--decimate z: unknown sensor 'z' (configured: a, b)"),
    ({"time_offset": ["z:2"]}, "--time-offset z: unknown sensor 'z' (configured: a, b)"),
    ({"noise": ["z:2"]}, "--noise z: unknown sensor 'z' (configured: a, b)"),
])
def test_unknown_sensors_name_the_option(kwargs, message):
    with pytest.raises(KalnavError) as info:
        apply_alterations(parse_alterations(**kwargs), ("a", "b"), (0.0, 0.0), np.zeros(1), np.zeros(1, int),
                          np.ones(1, bool))
    assert str(info.value) == message


def test_masks_combine_and_spare_ineligible_readings():
    """Sensor 0 at t = 0..9 (rows in time order), sensor 1 at t = 0..9; sensor 1 row 5 ineligible."""
    t = np.concatenate([np.arange(10.0), np.arange(10.0)])
    sensor = np.repeat([0, 1], 10)
    eligible = np.ones(20, bool)
    eligible[15] = False
    applied = apply_alterations(parse_alterations(outage=["b:2-4"], decimate=["a:3"], time_offset=["b:0.5"]),
                                ("a", "b"), (0.25, 0.0), t, sensor, eligible)
    np.testing.assert_array_equal(applied.t, t + np.repeat([0.25, 0.5], 10))
    # a: keep readings 0, 3, 6, 9; b (shifted to 0.5, 1.5, ...): 2.5 and 3.5 lie in [2, 4]
    assert np.flatnonzero(applied.withheld).tolist() == [1, 2, 4, 5, 7, 8, 12, 13]
    assert applied.record["sensors"] == {"a": {"withheld": 6, "shifted": 10}, "b": {"withheld": 2, "shifted": 10}}
    assert applied.record["time_offsets_s"] == {"a": {"seconds": 0.25, "from": "config"},
                                                "b": {"seconds": 0.5, "from": "--time-offset"}}
    only = apply_alterations(parse_alterations(only=["b"]), ("a", "b"), (0.0, 0.0), t, sensor, eligible)
    assert np.flatnonzero(only.withheld).tolist() == list(range(10))
    none = apply_alterations(NO_ALTERATIONS, ("a", "b"), (0.0, 0.0), t, sensor, eligible)
    assert none.record is None and not none.withheld.any() and np.array_equal(none.t, t)


def test_decimation_counts_in_time_order_not_file_order():
    t = np.array([3.0, 1.0, 2.0, 0.0])
    applied = apply_alterations(parse_alterations(decimate=["a:2"]), ("a",), (0.0,), t, np.zeros(4, int),
                                np.ones(4, bool))
    # time order 0, 1, 2, 3 s: keep 0 s and 2 s
    assert applied.withheld.tolist() == [True, True, False, False]


def test_noise_specs_and_the_window_parser():
    parsed = parse_alterations(noise=["gps:2", "compass: 0.01"], noise_seed=7)
    assert parsed.noise == (("compass", 0.01), ("gps", 2.0)) and parsed.noise_seed == 7
    assert parsed.specs() == ["--noise compass:0.01", "--noise gps:2", "--noise-seed 7"]
    assert parse_alterations(noise=["gps:0.5"]).specs() == ["--noise gps:0.5", "--noise-seed 0"]
    assert parse_window("--window", " 40 - 60.5 ") == (40.0, 60.5)
    with pytest.raises(KalnavError, match=r"^--window '60-40': T1 \(40\) is before T0 \(60\)$"):
        parse_window("--window", "60-40")


def test_add_noise_draws_per_sensor_and_raises_the_sigmas():
    """Sensor 0 (a) at rows 0, 2, 5 with one field; sensor 1 (b) at rows 1, 3, 4 with three."""
    sensor = np.array([0, 1, 0, 1, 1, 0])
    values = np.where(sensor[:, None] == 1, 10.0, np.array([1.0, np.nan, np.nan]))
    sigmas = np.where(np.isnan(values), np.nan, 0.5)
    noisy, raised = values.copy(), sigmas.copy()
    add_noise(parse_alterations(noise=["b:2"], noise_seed=4), ("a", "b"), sensor, noisy, raised)
    draws = np.random.default_rng([4, zlib.crc32(b"b")]).standard_normal((3, 3))
    np.testing.assert_array_equal(noisy[[1, 3, 4]], 10.0 + 2.0 * draws)
    np.testing.assert_array_equal(noisy[[0, 2, 5]], values[[0, 2, 5]])  # a untouched, NaN stays NaN
    np.testing.assert_allclose(raised[[1, 3, 4]], np.hypot(0.5, 2.0), rtol=1e-15)
    np.testing.assert_array_equal(raised[[0, 2, 5]], sigmas[[0, 2, 5]])
    # b's noise does not depend on a's
    alone, _ = values.copy(), sigmas.copy()
    add_noise(parse_alterations(noise=["a:1", "b:2"], noise_seed=4), ("a", "b"), sensor, alone, _)
    np.testing.assert_array_equal(alone[[1, 3, 4]], noisy[[1, 3, 4]])
    assert not np.array_equal(alone[[0, 2, 5], 0], values[[0, 2, 5], 0])


# --- effects on a replay ---------------------------------------------------------------------


def test_outage_withholds_only_the_window_and_the_track_drifts_there(clean_path, baseline):
    result = replay([clean_path], alterations=parse_alterations(outage=["gps:100-140"]))
    gps = rows_of(result, "gps")
    withheld = gps["reason"] == "withheld"
    assert np.all((gps["t"][withheld] >= 100.0) & (gps["t"][withheld] <= 140.0))
    assert np.all(withheld[(gps["t"] >= 100.0) & (gps["t"] <= 140.0)])
    assert withheld.sum() == 3 * 41 and not gps["accepted"][withheld].any()
    assert result.summary["sensors"]["gps"]["rejected"]["withheld"] == 123
    assert result.manifest["alterations"]["sensors"] == {"gps": {"withheld": 41, "shifted": 0}}

    a, b = baseline.tables["states"], result.tables["states"]
    before = a["t"] < 100.0
    for name in ("x", "y", "sigma_x"):
        np.testing.assert_array_equal(b[name][before], a[name][before])  # nothing changed before T0
    window = (a["t"] >= 100.0) & (a["t"] <= 140.0)
    sigma_x = b["sigma_x"][window]
    assert sigma_x[-1] > 1.4 * sigma_x[0] and sigma_x[-1] > 1.4 * a["sigma_x"][window][-1]
    moved = np.hypot(b["x"] - a["x"], b["y"] - a["y"])[window]
    assert moved[-1] > 0.2 and moved[-1] > 3 * moved[10]  # grows through the window


def test_decimate_keeps_every_tenth_reading(clean_path, baseline):
    result = replay([clean_path], alterations=parse_alterations(decimate=["gps:10"]))
    gps = rows_of(result, "gps")
    logged = np.unique(rows_of(baseline, "gps")["t"])
    kept = np.unique(gps["t"][gps["reason"] != "withheld"])
    np.testing.assert_array_equal(kept, logged[::10])
    assert reasons(result, "gps") == {"accepted": 3 * 16, "withheld": 3 * 135}
    assert result.manifest["alterations"]["decimate"] == {"gps": 10}


def test_drop_and_only(clean_path):
    dropped = replay([clean_path], alterations=parse_alterations(drop=["gps", "survey"]))
    assert reasons(dropped, "gps") == {"withheld": 3 * 151} and reasons(dropped, "survey") == {"withheld": 3}
    only = replay([clean_path], alterations=parse_alterations(only=["encoder,gyro,compass"]))
    for sensor in ("ahrs", "doppler", "gps", "steering", "survey"):
        assert set(reasons(only, sensor)) == {"withheld"}, sensor
    encoder = reasons(only, "encoder")
    assert encoder["accepted"] + encoder["zupt"] > 2900  # used, or withheld at rest by zero-velocity mode
    assert only.manifest["alterations"]["only"] == ["compass", "encoder", "gyro"]


def test_disabled_readings_stay_disabled(clean_path):
    result = replay([clean_path], overrides=["sensors.gps.enabled=false"],
                    alterations=parse_alterations(drop=["gps"]))
    assert reasons(result, "gps") == {"disabled": 3 * 151}
    assert result.manifest["alterations"]["sensors"] == {}


def test_time_offset_shifts_ledger_times_and_the_event_order(clean_path, baseline):
    shifted = replay([clean_path], alterations=parse_alterations(time_offset=["compass:-0.02"]))
    base, moved = rows_of(baseline, "compass"), rows_of(shifted, "compass")
    np.testing.assert_array_equal(moved["source_row"], base["source_row"])
    np.testing.assert_allclose(moved["t"], base["t"] - 0.02, rtol=0, atol=1e-12)
    res = shifted.tables["residuals"]
    assert np.all(np.diff(res["t"]) >= 0)  # the ledger is in event order
    # compass now shares t = 0 with encoder, steering and gps: ties break by sensor priority
    at_zero = list(dict.fromkeys(res["sensor"][res["t"] == 0.0]))
    assert at_zero == ["encoder", "steering", "compass", "gps"]
    assert list(dict.fromkeys(baseline.tables["residuals"]["sensor"][baseline.tables["residuals"]["t"] == 0.0])) \
        == ["encoder", "steering", "gps"]
    assert shifted.manifest["alterations"]["sensors"] == {"compass": {"withheld": 0, "shifted": 750}}


def test_config_time_offset_and_the_command_line_override(clean_path):
    from_config = replay([clean_path], overrides=["sensors.compass.time_offset_s=-0.02"])
    from_cli = replay([clean_path], overrides=["sensors.compass.time_offset_s=5.0"],
                      alterations=parse_alterations(time_offset=["compass:-0.02"]))
    np.testing.assert_array_equal(from_config.tables["residuals"]["t"], from_cli.tables["residuals"]["t"])
    np.testing.assert_array_equal(from_config.tables["states"]["yaw"], from_cli.tables["states"]["yaw"])
    assert from_config.manifest["alterations"]["time_offsets_s"] == {"compass": {"seconds": -0.02, "from": "config"}}
    assert from_config.manifest["alterations"]["specs"] == []
    assert from_cli.manifest["alterations"]["time_offsets_s"] == {
        "compass": {"seconds": -0.02, "from": "--time-offset"}}
    assert from_config.manifest["config"]["sensors"]["compass"]["time_offset_s"] == -0.02


def test_an_unaltered_run_records_no_alterations_and_a_zero_time_offset(baseline):
    assert "alterations" not in baseline.manifest and "alterations" not in baseline.summary
    assert baseline.manifest["config"]["sensors"]["gps"]["time_offset_s"] == 0.0
    assert "time_offset_s = 0.0\n" in reference_toml()
    assert load_config(None, ["sensors.gps.time_offset_s=0.0"]).sha256 == load_config().sha256


def test_noise_is_seeded_recorded_and_known_to_the_filter(clean_path, baseline):
    noisy = replay([clean_path], alterations=parse_alterations(noise=["gps:2"]))
    again = replay([clean_path], alterations=parse_alterations(noise=["gps:2"], noise_seed=0))
    other = replay([clean_path], alterations=parse_alterations(noise=["gps:2"], noise_seed=1))
    for name in ("x", "y", "sigma_x"):
        np.testing.assert_array_equal(again.tables["states"][name], noisy.tables["states"][name])
    assert np.abs(other.tables["states"]["x"] - noisy.tables["states"]["x"]).max() > 0.05

    gps, base = rows_of(noisy, "gps"), rows_of(baseline, "gps")
    # the ledger's z is the reading the filter saw: the logged one plus 2 m times the seeded draws
    draws = np.random.default_rng([0, zlib.crc32(b"gps")]).standard_normal((151, 3))
    np.testing.assert_allclose(gps["z"] - base["z"], 2.0 * draws.ravel(), rtol=0, atol=1e-9)
    # innovation sigma^2 = H P H^T + R with R raised to 1.5^2 + 2^2 (x, y) and 3^2 + 2^2 (z)
    for field, raised in (("x", 2.5), ("y", 2.5), ("z", np.hypot(3.0, 2.0))):
        mine, theirs = gps["field"] == field, base["field"] == field
        assert gps["innovation_sigma"][mine].min() > raised > base["innovation_sigma"][theirs].min(), field
    summary = noisy.summary["sensors"]["gps"]
    assert 0.7 < summary["mean_nis"] / summary["mean_dof"] < 1.3 and summary["rejected"].get("gated", 0) < 10
    assert noisy.manifest["alterations"]["noise"] == {"seed": 0, "sigma": {"gps": 2.0}, "readings": {"gps": 151}}
    assert noisy.manifest["alterations"]["specs"] == ["--noise gps:2", "--noise-seed 0"]
    assert noisy.summary["alterations"] == noisy.manifest["alterations"]
    assert "noise" not in replay([clean_path], alterations=parse_alterations(drop=["survey"])).manifest["alterations"]


# --- command line ----------------------------------------------------------------------------


def test_cli_records_the_alterations_and_rejects_bad_specs(clean_path, tmp_path):
    out = tmp_path / "run"
    result = CliRunner().invoke(cli, ["replay", str(clean_path), "--out", str(out), "--outage", "gps:100-140",
                                      "--drop", "survey", "--time-offset", "compass:0.05"], prog_name="kalnav")
    assert result.exit_code == 0, result.output
    assert "kalnav: what-if run: 42 reading(s) withheld, --drop survey --outage gps:100-140 " \
           "--time-offset compass:0.05" in result.stdout
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["alterations"]["specs"] == ["--drop survey", "--outage gps:100-140", "--time-offset compass:0.05"]
    assert manifest["alterations"]["outages"] == [{"sensor": "gps", "t0_s": 100.0, "t1_s": 140.0}]
    summary_md = (out / "summary.md").read_text()
    assert "## Alterations (what-if run)\n" in summary_md
    assert "| compass | +0.05 s (--time-offset) | 0 | 750 | - |" in summary_md
    assert "| gps | - | 41 | 0 | - |" in summary_md

    bad = CliRunner().invoke(cli, ["replay", str(clean_path), "--out", str(tmp_path / "bad"), "--decimate", "gps:0"],
                             prog_name="kalnav")
    assert bad.exit_code == 1
    assert bad.stderr == "kalnav: error: --decimate 'gps:0': N must be >= 1, got 0\n"
    unknown = CliRunner().invoke(cli, ["replay", str(clean_path), "--out", str(tmp_path / "bad"), "--drop", "lidar"],
                                 prog_name="kalnav")
    assert unknown.exit_code == 1 and unknown.stderr.startswith("kalnav: error: --drop lidar: unknown sensor 'lidar'")
    seed_only = CliRunner().invoke(cli, ["replay", str(clean_path), "--out", str(tmp_path / "bad"), "--noise-seed", "2"],
                                   prog_name="kalnav")
    assert seed_only.exit_code == 1 and seed_only.stderr == "kalnav: error: --noise-seed 2: given without --noise\n"
    assert not (tmp_path / "bad").exists()


def test_cli_noise_is_recorded_in_the_manifest_and_summary(clean_path, tmp_path):
    out = tmp_path / "noisy"
    result = CliRunner().invoke(cli, ["replay", str(clean_path), "--out", str(out), "--noise", "compass:0.02",
                                      "--noise-seed", "3"], prog_name="kalnav")
    assert result.exit_code == 0, result.output
    assert "kalnav: what-if run: 0 reading(s) withheld, --noise compass:0.02 --noise-seed 3" in result.stdout
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["alterations"]["noise"] == {"seed": 3, "sigma": {"compass": 0.02}, "readings": {"compass": 750}}
    assert "Options: `--noise compass:0.02` `--noise-seed 3`." in (out / "summary.md").read_text()


def test_summary_md_lists_every_alteration_with_the_noise_column(clean_path, tmp_path):
    """Noise on a sensor nothing else alters (gps) gets a row of its own; noise and a time offset
    on one sensor share a row; the sigma is shown in summary.md's units (the compass in degrees)."""
    out = tmp_path / "noisy"
    result = CliRunner().invoke(cli, ["replay", str(clean_path), "--out", str(out), "--noise", "compass:0.02",
                                      "--noise", "gps:2", "--time-offset", "compass:0.05", "--drop", "survey"],
                                prog_name="kalnav")
    assert result.exit_code == 0, result.output
    summary_md = (out / "summary.md").read_text()
    section = summary_md.split("## Alterations (what-if run)\n", 1)[1].split("\n## ", 1)[0]
    assert section.splitlines() == [
        "",
        "Options: `--drop survey` `--time-offset compass:0.05` `--noise compass:0.02` `--noise gps:2` "
        "`--noise-seed 0`.",
        "",
        "| sensor | time offset | readings withheld | readings shifted | noise added (sigma) |",
        "| --- | --- | --- | --- | --- |",
        "| compass | +0.05 s (--time-offset) | 0 | 750 | 1.146 deg on 750 readings |",
        "| gps | - | 0 | 0 | 2.000 m on 151 readings |",
        "| survey | - | 1 | 0 | - |",
    ]
