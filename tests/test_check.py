"""``kalnav check``: exact pass, tolerance compare, tolerance files, --update, exit codes, baselines."""

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from kalnav_cli.check import (
    ANGLE_STATES, BASELINE_FILES, STATE_COLUMNS, _compare_states, DEFAULT_TOLERANCES, compare_run, decimated_rows, load_tolerances, read_baseline,
)
from kalnav_cli.cli.main import cli
from kalnav_cli.errors import ConfigError
from kalnav_cli.io.logs import file_sha256
from kalnav_cli.io.writers import read_table, write_table
from kalnav_cli.sim import simulate

REPO = Path(__file__).resolve().parent.parent
DURATION_S = 60.0
PERTURBED = "sensors.encoder.sigma_min_mps=0.05"


def kalnav(*args, code=0):
    """Run ``kalnav ARGS`` in-process; assert the exit status; return click's Result."""
    result = CliRunner().invoke(cli, [str(a) for a in args], prog_name="kalnav", catch_exceptions=False)
    assert result.exit_code == code, f"exit {result.exit_code}\nstdout: {result.stdout}\nstderr: {result.stderr}"
    return result


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    """The first 60 s of the clean simulated drive: log, truth, a run folder and its baseline."""
    root = tmp_path_factory.mktemp("check")
    sim = simulate("clean", 11)
    keep = sim.log["t"] <= DURATION_S
    write_table(root / "log.parquet", {k: np.asarray(v)[keep] for k, v in sim.log.items()}, "parquet")
    write_table(root / "truth.parquet", sim.truth, "parquet")
    kalnav("replay", root / "log.parquet", "--out", root / "run", "-q")
    kalnav("check", root / "run", "--baseline", root / "golden", "--update", "--truth", root / "truth.parquet")
    kalnav("replay", root / "log.parquet", "--out", root / "perturbed", "-q", "--set", PERTURBED)
    return root


def rows(report: str) -> dict:
    """The figure lines of a check report: figure -> (x tol, beyond)."""
    found = {}
    for line in report.splitlines():
        match = re.match(r"  (\S.*?\S)\s{2,}.*?\s(\S+)(  BEYOND)?$", line)
        if match and not line.startswith("  figure") and "..." not in line:
            found[match.group(1)] = (float(match.group(2)), bool(match.group(3)))
    return found


def test_an_unchanged_run_passes_exactly(drive):
    result = kalnav("check", drive / "run", "--baseline", drive / "golden")
    assert result.stdout == f"kalnav check: {drive / 'run'} against {drive / 'golden'}: pass (every output " \
                            "file is byte-identical to the baseline's)\n"


def test_a_replay_to_another_folder_differs_only_in_its_manifest_and_passes_within_tolerances(drive, tmp_path):
    kalnav("replay", drive / "log.parquet", "--out", tmp_path / "again", "-q")
    out = kalnav("check", tmp_path / "again", "--baseline", drive / "golden").stdout
    assert "  not byte-identical: manifest.json\n" in out
    assert "accuracy not compared: the baseline has it, give the truth file with --truth" in out
    assert out.endswith("kalnav check: pass within tolerances (0 figures moved, none beyond its tolerance)\n")


def test_a_perturbed_noise_setting_fails_and_names_what_moved(drive):
    result = kalnav("check", drive / "perturbed", "--baseline", drive / "golden", "--truth", drive / "truth.parquet",
                    code=1)
    out = result.stdout
    assert "note: the effective config differs from the baseline's" in out
    figures = rows(out)
    beyond = {name.split(" at t = ")[0] for name, (_, flag) in figures.items() if flag}
    assert {"states.v", "states.sigma_v"} <= beyond
    assert "encoder mean_nis" in figures and "encoder innovation_rms v" in figures
    assert any(name.startswith("accuracy.") for name in figures)
    ratios = [ratio for ratio, _ in figures.values()]
    assert ratios == sorted(ratios, reverse=True)
    assert re.search(r"kalnav check: REGRESSION: \d+ figure\(s\) beyond tolerance, 0 other problem\(s\)\n$", out)


def test_the_differences_are_worst_first_with_values_in_display_units(drive):
    result = compare_run(drive / "perturbed", drive / "golden", load_tolerances())
    assert not result.passed and not result.exact and result.problems == ()
    assert [d.ratio for d in result.differences] == sorted((d.ratio for d in result.differences), reverse=True)
    sigma_v = next(d for d in result.differences if d.what.startswith("states.sigma_v"))
    assert sigma_v.unit == "m/s" and sigma_v.exceeded
    assert sigma_v.tolerance == pytest.approx(0.001 + 0.02 * sigma_v.baseline)
    assert sigma_v.ratio == pytest.approx(abs(sigma_v.run - sigma_v.baseline) / sigma_v.tolerance)
    yaw = [d for d in result.differences if d.what.startswith("states.yaw ")]
    assert all(d.unit == "deg" for d in yaw)


def test_a_tolerance_file_widens_a_tolerance(drive, tmp_path):
    wide = tmp_path / "wide.toml"
    wide.write_text("[states.v]\nabs_mps = 1.0\n[states.sigma_v]\nabs_mps = 1.0\n", encoding="utf-8")
    result = compare_run(drive / "perturbed", drive / "golden", load_tolerances(wide))
    moved = {d.what.split(" at t = ")[0]: d for d in result.differences}
    assert not moved["states.v"].exceeded and moved["states.v"].tolerance == pytest.approx(1.0)
    assert not moved["states.sigma_v"].exceeded
    everything = tmp_path / "everything.toml"
    everything.write_text("".join(f"[{name}]\nrel = 10.0\n" for name in DEFAULT_TOLERANCES), encoding="utf-8")
    passed = kalnav("check", drive / "perturbed", "--baseline", drive / "golden", "--tolerances", everything)
    assert passed.stdout.endswith("none beyond its tolerance)\n")


@pytest.mark.parametrize("text,message", [
    ("[states.x]\nabs_m = -0.1\n", "states.x.abs_m: must be >= 0, got -0.1"),
    ("[states.x]\nrel = -1\n", "states.x.rel: must be >= 0, got -1"),
    ("[states.q]\nabs_m = 1\n", "states.q: unknown table (known in states: pitch, roll, sigma_pitch, sigma_roll, "
                                "sigma_v, sigma_wz, sigma_x, sigma_y, sigma_yaw, sigma_z, v, wz, x, y, yaw, z)"),
    ("[states.yaw]\nabs_m = 1\n", "states.yaw.abs_m: unknown key (known in states.yaw: abs_deg, rel)"),
    ("[states.wz]\nabs_deg = \"0.1\"\n", "states.wz.abs_deg: unknown key (known in states.wz: abs_degps, rel)"),
    ("[states.yaw]\nabs_deg = \"0.1\"\n", "states.yaw.abs_deg: expected a number, got string '0.1'"),
    ("[sensors.innovation_rms]\nabs = 1\n", "sensors.innovation_rms.abs: unknown key (known in "
                                            "sensors.innovation_rms: rel)"),
    ("[sensors.mean_nis]\nabs = true\n", "sensors.mean_nis.abs: expected a number, got boolean true"),
    ("states = 1\n", "states: expected a table, got number 1"),
    ("[states]\nx = 0.1\n", "states.x: expected a table, got number 0.1"),
    ("[tolerances]\n", "tolerances: unknown table (known: accuracy, sensors, states)"),
    ("[accuracy.horizontal_rms]\nabs_m = inf\n", "accuracy.horizontal_rms.abs_m: must be a finite number, got inf"),
    ("x = [\n", "invalid TOML: "),
], ids=["negative-abs", "negative-rel", "unknown-column", "unit-of-another-column", "degrees-for-a-rate",
        "string", "abs-of-relative-only", "boolean", "group-not-a-table", "column-not-a-table", "unknown-group",
        "infinite", "invalid-toml"])
def test_tolerance_files_are_validated_like_configs(drive, tmp_path, text, message):
    path = tmp_path / "tol.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError) as raised:
        load_tolerances(path)
    assert str(raised.value).startswith(f"{path}: {message}")
    result = kalnav("check", drive / "run", "--baseline", drive / "golden", "--tolerances", path, code=2)
    assert result.stderr.startswith(f"kalnav: error: {path}: {message}") and result.stdout == ""


def test_tolerances_convert_degrees_and_keep_unset_defaults(tmp_path):
    path = tmp_path / "tol.toml"
    path.write_text("[states.yaw]\nabs_deg = 1.0\n", encoding="utf-8")
    tolerances = load_tolerances(path)
    assert tolerances["states.yaw"].abs_si == pytest.approx(np.radians(1.0)) and tolerances["states.yaw"].rel == 0.0
    assert tolerances["states.x"] == load_tolerances()["states.x"]
    assert load_tolerances()["states.x"].abs_si == 0.05


def test_update_rewrites_the_baseline_and_a_following_check_passes(drive, tmp_path):
    baseline = tmp_path / "golden"
    shutil.copytree(drive / "golden", baseline)
    result = kalnav("check", drive / "perturbed", "--baseline", baseline, "--update")
    assert "kalnav check: REGRESSION" in result.stdout      # what the update changes is shown first
    assert result.stdout.endswith(f"kalnav check: --update: baseline {baseline} rewritten from {drive / 'perturbed'}\n")
    golden, _ = read_baseline(baseline)
    assert golden["files"]["states.parquet"] == file_sha256(drive / "perturbed" / "states.parquet")
    assert golden["accuracy"] is None
    passed = kalnav("check", drive / "perturbed", "--baseline", baseline)
    assert "pass (every output file is byte-identical to the baseline's)" in passed.stdout
    assert "REGRESSION" not in passed.stdout
    # the run the old baseline was made of is now the one that differs
    failed = kalnav("check", drive / "run", "--baseline", baseline, code=1)
    assert "not byte-identical: " in failed.stdout and "kalnav check: REGRESSION" in failed.stdout


def test_a_baseline_is_small_and_holds_hashes_summary_and_decimated_states(drive):
    golden, states = read_baseline(drive / "golden")
    assert sorted(p.name for p in (drive / "golden").iterdir()) == sorted(BASELINE_FILES)
    assert sum(p.stat().st_size for p in (drive / "golden").iterdir()) < 100_000
    run_files = sorted(p.name for p in (drive / "run").iterdir())
    assert sorted(golden["files"]) == run_files
    assert golden["files"]["summary.json"] == file_sha256(drive / "run" / "summary.json")
    assert golden["summary"] == json.loads((drive / "run" / "summary.json").read_text(encoding="utf-8"))
    assert golden["accuracy"]["truth_sha256"] == file_sha256(drive / "truth.parquet")
    assert 0.0 < golden["accuracy"]["horizontal_rms"] < golden["accuracy"]["horizontal_max"] < 10.0
    np.testing.assert_allclose(states["t"], np.arange(0.0, DURATION_S + 1.0), atol=1e-9)
    assert golden["state_statistics"]["x"]["final"] == states["x"][-1]


def test_decimation_keeps_the_first_row_of_each_second_and_the_last_row():
    t = np.round(np.arange(0, 35) * 0.1, 10) + 0.05
    assert decimated_rows(t).tolist() == [0, 10, 20, 30, 34]
    assert decimated_rows(np.arange(0, 31) * 0.1).tolist() == [0, 10, 20, 30]


def test_a_shorter_run_is_a_regression_that_names_the_uncovered_times(drive, tmp_path):
    sim = simulate("clean", 11)
    keep = sim.log["t"] <= 30.0
    write_table(tmp_path / "short.parquet", {k: np.asarray(v)[keep] for k, v in sim.log.items()}, "parquet")
    kalnav("replay", tmp_path / "short.parquet", "--out", tmp_path / "short", "-q")
    out = kalnav("check", tmp_path / "short", "--baseline", drive / "golden", code=1).stdout
    assert "  REGRESSION: the run's states cover t = 0.000 to 30.000 s, the baseline's 0.000 to 60.000 s: " \
           "30 baseline rows not compared\n" in out
    short_hash = file_sha256(tmp_path / "short.parquet")[:12]
    assert f"note: the input files differ from the baseline's: {tmp_path / 'short.parquet'} (sha256 {short_hash}) vs " \
           in out


def test_usage_problems_exit_2(drive, tmp_path):
    missing_run = kalnav("check", tmp_path / "nowhere", "--baseline", drive / "golden", code=2)
    assert "Directory" in missing_run.stderr and "nowhere" in missing_run.stderr
    no_baseline = kalnav("check", drive / "run", "--baseline", tmp_path / "none", code=2)
    assert no_baseline.stderr == f"kalnav: error: {tmp_path / 'none'}: no golden.json (not a baseline folder; " \
                                 "make one with --update)\n"
    assert "Missing option '--baseline'" in kalnav("check", drive / "run", code=2).stderr
    not_a_run = kalnav("check", tmp_path, "--baseline", drive / "golden", code=2)
    assert not_a_run.stderr == f"kalnav: error: {tmp_path}: no summary.json (not a kalnav run folder?)\n"


@pytest.mark.parametrize("change, message", [
    (lambda golden: golden.pop("files"), "missing key 'files' (remake the baseline with --update)"),
    (lambda golden: golden.update(summary=[]), "key 'summary': expected dict, got list"),
    (lambda golden: golden.update(accuracy=3), "key 'accuracy': expected dict or NoneType, got int"),
])
def test_a_baseline_missing_a_key_is_a_usage_error_naming_it(drive, tmp_path, change, message):
    baseline = tmp_path / "golden"
    shutil.copytree(drive / "golden", baseline)
    golden = json.loads((baseline / "golden.json").read_text())
    change(golden)
    (baseline / "golden.json").write_text(json.dumps(golden))
    result = kalnav("check", drive / "run", "--baseline", baseline, code=2)
    assert result.stderr == f"kalnav: error: {baseline / 'golden.json'}: {message}\n"


def test_a_truth_missing_a_column_or_holding_nan_is_a_usage_error_naming_it(drive, tmp_path):
    """(With --update: a run byte-identical to its baseline is not scored against the truth.)"""
    truth = read_table(drive / "truth.parquet")
    baseline = tmp_path / "golden"
    shutil.copytree(drive / "golden", baseline)
    write_table(tmp_path / "xy.parquet", {name: truth[name].to_numpy() for name in ("t", "x", "y")}, "parquet")
    result = kalnav("check", drive / "run", "--baseline", baseline, "--truth", tmp_path / "xy.parquet", "--update",
                    code=2)
    assert result.stderr.startswith(f"kalnav: error: {tmp_path / 'xy.parquet'}: missing column(s) 'z', 'v'")
    columns = {name: truth[name].to_numpy().copy() for name in truth.columns}
    columns["pitch"][99] = np.nan
    write_table(tmp_path / "nan.parquet", columns, "parquet")
    result = kalnav("check", drive / "run", "--baseline", baseline, "--truth", tmp_path / "nan.parquet", "--update",
                    code=2)
    assert result.stderr == (f"kalnav: error: {tmp_path / 'nan.parquet'}: row 100: column 'pitch': not a finite "
                             "number (nan); 1 such row(s)\n")
    assert (baseline / "golden.json").read_bytes() == (drive / "golden" / "golden.json").read_bytes()


def test_update_refuses_a_folder_that_is_not_a_baseline(drive, tmp_path):
    (tmp_path / "log.parquet").write_bytes(b"precious")
    result = kalnav("check", drive / "run", "--baseline", tmp_path, "--update", code=2)
    assert result.stderr == (f"kalnav: error: {tmp_path}: not a baseline folder (holds log.parquet); "
                             "refusing to replace it\n")
    assert (tmp_path / "log.parquet").read_bytes() == b"precious"


@pytest.mark.parametrize("name", ["urban", "hilly"])
def test_the_committed_sample_baselines_are_small_and_made_from_the_sample_logs(name):
    folder = REPO / "sample_logs" / name / "golden"
    golden, states = read_baseline(folder)
    assert sum(p.stat().st_size for p in folder.iterdir()) < 300_000
    [source] = golden["provenance"]["inputs"]
    assert source == {"path": f"sample_logs/{name}/log.parquet",
                      "sha256": file_sha256(REPO / "sample_logs" / name / "log.parquet")}
    assert golden["accuracy"]["truth_sha256"] == file_sha256(REPO / "sample_logs" / name / "truth.parquet")
    assert states["t"][-1] == golden["summary"]["t_end_s"]


def test_identical_states_across_the_yaw_wrap_compare_as_unmoved():
    # yaw crossing +-pi: the run's unwrapped series is 2 pi off its own values after the crossing,
    # and a difference taken through it was rounded (5.7e-14 deg on the urban sample)
    t = np.arange(0.0, 60.0, 0.1)
    run = {name: np.full(t.size, 0.1) for name in STATE_COLUMNS} | {"t": t}
    # 0.7 rad/s: the yaw crosses +-pi 6 times (the unwrapped differences were off by 3.6e-15 rad)
    run["yaw"] = np.angle(np.exp(1j * (3.0 + 0.7 * t)))
    run["roll"] = np.angle(np.exp(1j * (-3.1 - 1.3 * t)))
    keep = decimated_rows(t)
    base = {name: values[keep] for name, values in run.items()}
    assert np.sum(np.abs(np.diff(base["yaw"])) > np.pi) >= 5 and "yaw" in ANGLE_STATES  # the crossings
    problems, differences = _compare_states(base, run, load_tolerances())
    assert problems == [] and differences == []
    # a real move is still seen, at its size
    moved = {**run, "yaw": np.angle(np.exp(1j * (run["yaw"] + 1e-3)))}
    _, differences = _compare_states(base, moved, load_tolerances())
    assert [d.what.split(" at ")[0] for d in differences] == ["states.yaw"]
    assert differences[0].run - differences[0].baseline == pytest.approx(np.degrees(1e-3), rel=1e-6)
