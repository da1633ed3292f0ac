"""``kalnav calibrate`` (issue 5): the calibrated config, its comments, the drift it saves, the
report's warnings, refusals."""

import dataclasses
import math
import shutil
import tomllib

import numpy as np
import pytest
from click.testing import CliRunner

from kalnav_cli.alterations import parse_alterations
from kalnav_cli.calibrate import calibrate, calibrated_document, write_calibrated_config, write_report
from kalnav_cli.calibration import Calibration
from kalnav_cli.calibration.estimates import undetermined
from kalnav_cli.cli.main import cli
from kalnav_cli.config import DEFAULT_CONFIG_PATH, load_config
from kalnav_cli.errors import OutputError
from kalnav_cli.io.writers import read_table, write_run, write_table
from kalnav_cli.pipeline import replay
from kalnav_cli.plots.calibration import report_images
from kalnav_cli.sim import simulate
from kalnav_cli.truth import horizontal_error, state_errors

SEED = 1


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    """The calibration drive written as a log and truth, its calibration and the calibrated config."""
    folder = tmp_path_factory.mktemp("calibration")
    sim = simulate("calibration", SEED)
    write_run(folder / "sim", {"log": sim.log, "truth": sim.truth}, {})
    log = folder / "sim" / "log.parquet"
    run = calibrate([log], load_config())
    out = write_calibrated_config(run, folder / "calibrated.toml")
    return {"sim": sim, "log": log, "truth": folder / "sim" / "truth.parquet", "run": run, "out": out,
            "folder": folder}


def value(run, sensor, name):
    return run.calibration.get(sensor, name).value


def test_written_config_loads_with_the_estimates_in_the_keys_units(drive):
    run, config = drive["run"], load_config(drive["out"])
    params = {name: sensor.params for name, sensor in config.sensors.items()}
    assert params["encoder"]["scale_error"] == value(run, "encoder", "scale_error")
    assert params["doppler"]["scale_error"] == value(run, "doppler", "scale_error")
    assert params["steering"]["bias_deg"] == pytest.approx(math.degrees(value(run, "steering", "bias")), rel=1e-15)
    assert params["steering"]["cubic_per_rad2"] == value(run, "steering", "cubic")
    assert params["gyro"]["bias_degps"] == pytest.approx(math.degrees(value(run, "gyro", "bias")), rel=1e-15)
    deviation = [math.degrees(value(run, "compass", f"deviation_{c}")) for c in ("a1", "b1", "a2", "b2")]
    assert params["compass"]["deviation_deg"] == pytest.approx(deviation, rel=1e-15)
    # AHRS pitch and roll: no attitude reference, the input's zeros kept; the yaw bias written
    assert params["ahrs"]["bias_deg"][:2] == (0.0, 0.0)
    assert params["ahrs"]["bias_deg"][2] == pytest.approx(math.degrees(value(run, "ahrs", "yaw_bias")), rel=1e-15)
    # a time offset within 2 sigma of zero is not written (steering: 1.7 +- 9.2 ms), and is listed
    offset = run.calibration.get("steering", "time_offset_s")
    assert abs(offset.value) < 2 * offset.sigma and config.sensors["steering"].time_offset_s == 0.0
    assert (f"# - steering.time_offset_s: {offset.value * 1e3:+.1f} +- {offset.sigma * 1e3:.1f} ms"
            in drive["out"].read_text())
    # the tolerances hold for what was written
    assert params["encoder"]["scale_error"] == pytest.approx(0.03, abs=0.003)
    assert params["steering"]["bias_deg"] == pytest.approx(1.5, abs=0.15)
    assert params["compass"]["bias_deg"] == pytest.approx(4.0, abs=0.5)
    assert params["gyro"]["bias_degps"] == pytest.approx(0.5, abs=0.05)
    # every other key is the input's
    assert config.filter == load_config().filter and config.sensors["gps"].params["sigma_m"] == (1.5, 1.5, 3.0)


def test_comments_carry_sigma_method_and_the_undetermined_items(drive):
    text = drive["out"].read_text()
    sigma = math.degrees(drive["run"].calibration.get("steering", "bias").sigma)
    block = text[text.index("[sensors.steering]"):]
    above = block[:block.index("\nbias_deg = ")]
    assert f"# bias = {math.degrees(value(drive['run'], 'steering', 'bias')):.6g} +- {sigma:.2g} deg (1 sigma): " \
           "steering angle vs atan(L wz / v)" in above
    assert "# suggested sigma_deg = " in above and "not applied" in above
    header = text[:text.index("[filter]")]
    assert "# - ahrs.pitch_bias: no attitude reference" in header and "without the input config's" in header
    assert "pitch_bias =" not in text.replace("# - ahrs.pitch_bias", "")
    assert tomllib.loads(text)["sensors"]["encoder"]["scale_error"] == value(drive["run"], "encoder", "scale_error")


def final_drift_percent(log, config, truth_path):
    """Final horizontal error as % of the distance, dead reckoning (GPS and survey withheld)."""
    from kalnav_cli.io import read_table

    truth = read_table(truth_path)
    result = replay([log], config=config, alterations=parse_alterations(drop=("gps", "survey")))
    error = horizontal_error(state_errors(result.tables["states"], truth))[-1]
    return 100.0 * error / np.asarray(truth["distance_m"])[-1]


def test_calibrated_dead_reckoning_drifts_at_least_3x_less(drive):
    before = final_drift_percent(drive["log"], load_config(), drive["truth"])
    after = final_drift_percent(drive["log"], load_config(drive["out"]), drive["truth"])
    print(f"dead-reckoning drift: {before:.2f} % uncalibrated, {after:.2f} % calibrated")
    assert after * 3.0 <= before
    assert before > 1.0  # the errors of the drive are there to be calibrated


def test_cli_warns_writes_the_report_and_refuses_an_input_as_out(drive, tmp_path):
    args = ["calibrate", str(drive["log"]), "--out", str(tmp_path / "c.toml"), "--report", str(tmp_path / "report")]
    result = CliRunner().invoke(cli, args, prog_name="kalnav", catch_exceptions=False)
    assert result.exit_code == 0, result.output
    assert "kalnav calibrate: warning: ahrs.pitch_bias: no attitude reference" in result.stderr
    assert "21 of 23 parameters determined" in result.stdout
    report = (tmp_path / "report" / "report.md").read_text()
    assert "## Observability warnings\n\n- ahrs.pitch_bias: no attitude reference" in report
    assert "| encoder | scale_error | 0.0310444 |" in report
    assert sorted(p.name for p in (tmp_path / "report").iterdir()) == [
        "calibration_states.png", "heading_ahrs.png", "heading_compass.png", "report.md", "speed_windows_encoder.png",
        "steering_steering.png"]
    assert "kalnav calibrate: filter: encoder.scale_error = 3.05" in result.stdout
    refused = CliRunner().invoke(cli, ["calibrate", str(drive["log"]), "--config", str(tmp_path / "c.toml"),
                                       "--out", str(tmp_path / "c.toml"), "--force"], prog_name="kalnav")
    assert refused.exit_code == 1
    assert refused.stderr == (f"kalnav: error: {tmp_path / 'c.toml'}: is an input ({tmp_path / 'c.toml'}); "
                              "the calibrated config is never written over an input\n")


def test_a_log_too_short_to_align_determines_nothing_and_says_so(drive, tmp_path):
    log = read_table(drive["log"]).head(5)
    write_table(tmp_path / "tiny.parquet", {name: log[name].to_numpy() for name in log.columns}, "parquet")
    run = calibrate([tmp_path / "tiny.parquet"], load_config(), augmented=False)
    assert run.calibration.estimates and not any(e.determined for e in run.calibration.estimates)


def test_the_report_folder_may_not_hold_an_input_or_the_calibrated_config(drive, tmp_path):
    """Refused before the fits and before anything is written, even with --force."""
    folder = tmp_path / "folder"
    folder.mkdir()
    config = folder / "car.toml"
    config.write_text(load_config().to_toml(), encoding="utf-8")
    reference = folder / "ref.parquet"
    shutil.copyfile(drive["truth"], reference)
    cases = [
        (["--config", str(config), "--out", str(tmp_path / "a.toml")], config),
        (["--reference", str(reference), "--out", str(tmp_path / "b.toml")], reference),
        (["--out", str(folder / "c.toml")], folder / "c.toml"),
    ]
    for extra, held in cases:
        result = CliRunner().invoke(cli, ["calibrate", str(drive["log"]), *extra, "--report", str(folder), "--force"],
                                    prog_name="kalnav")
        assert result.exit_code == 1, result.output
        assert result.stderr == f"kalnav: error: {folder}: holds the input {held}; refusing to write over inputs\n"
        assert "parameters determined" not in result.stdout
    assert sorted(p.name for p in folder.iterdir()) == ["car.toml", "ref.parquet"]
    assert not (tmp_path / "a.toml").exists() and not (tmp_path / "b.toml").exists()


def test_existing_out_needs_force_and_a_reference_determines_the_ahrs_tilt_biases(drive):
    with pytest.raises(OutputError, match="exists \\(use --force"):
        write_calibrated_config(drive["run"], drive["out"])
    run = calibrate([drive["log"]], load_config(DEFAULT_CONFIG_PATH), reference_path=drive["truth"])
    assert math.degrees(value(run, "ahrs", "pitch_bias")) == pytest.approx(0.3, abs=0.05)
    assert math.degrees(value(run, "ahrs", "roll_bias")) == pytest.approx(-0.2, abs=0.05)
    assert run.reference_path == str(drive["truth"])
    folder = write_report(run, drive["folder"] / "with-reference", report_images(run.figures, run.filter))
    report = (folder / "report.md").read_text()
    assert "## Observability warnings\n\nNone.\n\n## Suggested sigmas" in report


def test_a_bias_refitted_without_its_deviation_clears_the_configured_deviation(drive):
    """Less than a full turn: the compass bias is fitted, its deviation is not; the bias then
    holds the deviation at the headings driven, so the input's deviation_deg is emptied."""
    run = drive["run"]
    estimates = tuple(
        undetermined(e.sensor, e.name, e.unit, e.method, "fewer than a full turn: compass deviation not fitted")
        if (e.sensor, e.name[:10]) == ("compass", "deviation_") else e
        for e in run.calibration.estimates)
    config = load_config(None, ["sensors.compass.deviation_deg=[1.0, 2.0, 0.5, 0.25]"])
    partial = dataclasses.replace(run, calibration=Calibration(estimates), config=config)
    document, comments, _ = calibrated_document(partial)
    assert document["sensors"]["compass"]["deviation_deg"] == []
    assert document["sensors"]["compass"]["bias_deg"] == pytest.approx(math.degrees(value(run, "compass", "bias")))
    (note,) = [line for line in comments[("sensors", "compass", "deviation_deg")] if line.startswith("cleared")]
    assert note.startswith("cleared (was [1, 2, 0.5, 0.25]): the deviation was not fitted")
    # with the deviation fitted, it is written as fitted
    document, _, _ = calibrated_document(dataclasses.replace(run, config=config))
    assert document["sensors"]["compass"]["deviation_deg"] == pytest.approx(
        [math.degrees(value(run, "compass", f"deviation_{c}")) for c in ("a1", "b1", "a2", "b2")])


def test_the_augmented_filter_estimates_the_simulated_errors_within_3_sigma(drive):
    """The default calibration states on the calibration drive (no calibration keys in the
    config, so the states are the whole errors); the steering scale and the compass bias are
    left out: the simulated steering has a cubic term and the compass a heading-dependent
    deviation, which constant states only approximate."""
    estimates = drive["run"].filter.estimates
    truth = {"encoder.scale_error": 3.0, "doppler.scale_error": -2.0, "gyro.bias_wz": 0.5,
             "steering.bias_steer": 1.5, "ahrs.bias_pitch": 0.3, "ahrs.bias_roll": -0.2, "ahrs.bias_yaw": 1.0}
    for name, value in truth.items():
        e = estimates[name]
        assert abs(e["value"] - value) < 3 * e["sigma"], (name, e)
        assert e["sigma_ratio"] < 0.1, name
    assert set(estimates) == set(truth) | {"steering.scale_error", "compass.bias_yaw"}


def test_the_report_has_the_augmented_filter_section_and_figure(drive, tmp_path):
    report = write_report(drive["run"], tmp_path / "report", report_images(drive["run"].figures, drive["run"].filter))
    text = (report / "report.md").read_text()
    assert "## Augmented filter (seed 5)" in text
    assert "| encoder.scale_error | random_constant |" in text
    assert (report / "calibration_states.png").stat().st_size > 10_000


def test_the_report_plots_the_arrays_the_fits_were_made_on(drive):
    """The steering figure's curve is the fitted model at the readings used, and the speed
    windows combine to the written scale error (the plots do not recompute their own)."""
    run = drive["run"]
    steering = run.figures["steering"]["steering"]
    b, k, c = (value(run, "steering", n) for n in ("bias", "scale_error", "cubic"))
    a = steering["alpha_rad"]
    np.testing.assert_allclose(steering["fitted_rad"], b + (1 + k) * a + c * a**3, rtol=0, atol=1e-12)
    assert len(a) == run.calibration.get("steering", "bias").data["readings"] + \
        run.calibration.get("steering", "bias").data["outliers"]
    windows = run.figures["speed_windows"]["encoder"]
    weights = 1.0 / windows["sigma"] ** 2
    combined = np.sum(weights * windows["scale_error"]) / np.sum(weights)
    assert abs(combined - value(run, "encoder", "scale_error")) < 3 * run.calibration.get("encoder", "scale_error").sigma


def test_fits_leave_out_the_readings_a_replay_would_not_apply(tmp_path, monkeypatch):
    """Exact repeats, fixes the GPS quality rules drop and rows an input marks unusable never
    reach the fits (the readings handed to calibrate_readings)."""
    import kalnav_cli.calibrate as calibrate_module

    path = tmp_path / "log.csv"
    path.write_text("t,sensor,x,y,z,v,satellites\n"
                    "0.0,gps,0,0,0,,9\n0.5,encoder,,,,1.0,\n1.0,gps,0,1,0,,2\n1.5,encoder,,,,1.0,\n"
                    "1.5,encoder,,,,1.0,\n2.0,gps,0,2,0,,9\n")
    seen = {}

    def capture(readings, *args):
        seen.update(readings)
        return Calibration(())

    monkeypatch.setattr(calibrate_module, "calibrate_readings", capture)
    calibrate([path], load_config(None, ["sensors.gps.min_satellites=5"]), augmented=False)
    np.testing.assert_array_equal(seen["gps"][0], [0.0, 2.0])        # the 2-satellite fix left out
    np.testing.assert_array_equal(seen["encoder"][0], [0.5, 1.5])    # the repeat left out


def test_the_logs_are_read_once_and_the_filter_replays_what_the_fits_read(drive, monkeypatch):
    """The augmented filter is handed the log the fits read (one read_logs call for both), and
    estimates exactly what a filter reading the logs itself does."""
    import kalnav_cli.pipeline as pipeline_module
    from kalnav_cli.calibrate import filter_estimates

    reads = []
    read_logs = pipeline_module.read_logs
    monkeypatch.setattr(pipeline_module, "read_logs", lambda paths, *a, **k: reads.append(list(paths)) or
                        read_logs(paths, *a, **k))
    run = calibrate([drive["log"]], load_config())
    assert reads == [[drive["log"]]]
    own = filter_estimates([drive["log"]], load_config())
    assert len(reads) == 2  # the filter alone reads them itself
    assert run.filter.estimates == own.estimates and run.filter.config_source == own.config_source
    np.testing.assert_array_equal(run.filter.t, own.t)
    for name, (value, sigma) in own.tracks.items():
        np.testing.assert_array_equal(run.filter.tracks[name][0], value)
        np.testing.assert_array_equal(run.filter.tracks[name][1], sigma)


def test_an_existing_out_is_refused_before_the_fits(drive, tmp_path, monkeypatch):
    import kalnav_cli.calibrate as calibrate_module

    monkeypatch.setattr(calibrate_module, "calibrate", lambda *a, **k: pytest.fail("the fits ran"))
    out = tmp_path / "c.toml"
    out.write_text("# mine\n")
    result = CliRunner().invoke(cli, ["calibrate", str(drive["log"]), "--out", str(out), "--report", str(tmp_path / "r")],
                                prog_name="kalnav")
    assert (result.exit_code, result.stderr) == (1, f"kalnav: error: {out}: exists (use --force to replace it)\n")
    assert out.read_text() == "# mine\n" and not (tmp_path / "r").exists()


def test_overrides_apply_to_the_fits_and_are_named_in_the_written_config(drive, tmp_path):
    out = tmp_path / "c.toml"
    args = ["calibrate", str(drive["log"]), "--out", str(out), "--no-filter", "--set", "vehicle.wheelbase_m=2.9",
            "--set", "sensors.gps.enabled=false"]
    result = CliRunner().invoke(cli, args, prog_name="kalnav")
    assert result.exit_code == 0, result.output
    text = out.read_text()
    assert ("with the config <built-in default> with --set vehicle.wheelbase_m=2.9 --set sensors.gps.enabled=false"
            in " ".join(line.lstrip("# ") for line in text.splitlines()))
    written = tomllib.loads(text)
    assert written["vehicle"]["wheelbase_m"] == 2.9 and written["sensors"]["gps"]["enabled"] is False


def test_the_odometry_window_option_states_the_fits_default_and_refuses_a_bad_window(tmp_path):
    from kalnav_cli.calibration.observability import ODOMETRY_WINDOW_S

    help_text = CliRunner().invoke(cli, ["calibrate", "--help"]).output
    assert f"(s; default {ODOMETRY_WINDOW_S:g})" in " ".join(help_text.split())
    log = tmp_path / "log.csv"
    log.write_text("t,sensor,v\n0.0,encoder,1.0\n")
    result = CliRunner().invoke(cli, ["calibrate", str(log), "--out", str(tmp_path / "c.toml"),
                                      "--odometry-window-s", "0", "--no-filter"])
    assert result.exit_code == 1
    assert "odometry_window_s (--odometry-window-s): must be > 0 s, got 0" in result.output
