"""End-to-end tests of the ``kalnav`` command line (click's CliRunner) and of the replay API.

Tiny logs are written by hand inside ``tmp_path`` (CSV text, Parquet via pyarrow); a realistic
log is simulated once per module (``kalnav simulate --scenario clean --seed 1``) and cut to its
first 20 s so that every replay of it takes a fraction of a second.
"""

import hashlib
import json
import math
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

import kalnav_cli
from kalnav_cli.cli.main import cli
from kalnav_cli.config import DEFAULT_CONFIG_PATH, load_config, schema
from kalnav_cli.core.state import STATE_NAMES
from kalnav_cli.io.writers import read_table
from kalnav_cli.models.registry import ALL_FIELDS, SENSOR_TYPES
from kalnav_cli.pipeline import RunResult
from kalnav_cli.pipeline import replay as pipeline_replay
from kalnav_cli.sim import SCENARIOS

#: Seconds of the simulated drive kept for the realistic log.
CUT_S = 20.0

LONG_COLUMNS = ("t", "sensor") + ALL_FIELDS
TABLES = ("states", "covariance", "residuals")
DOCUMENTS = ("summary.json", "summary.md", "manifest.json")
RESIDUAL_COLUMNS = [
    "t", "sensor", "type", "field", "z", "predicted", "innovation", "innovation_sigma", "nis", "dof",
    "gate", "accepted", "reason", "file_index", "source_row",
]
DEFAULT_SENSORS = tuple(sorted(load_config().sensors))
KNOWN_SENSORS = ", ".join(DEFAULT_SENSORS)
# lists that messages name, from the schema (so that a new key does not break these tests)
SENSOR_TYPE_NAMES = ", ".join(sorted(SENSOR_TYPES))
FILTER_KEYS = ", ".join(sorted([key.name for key in schema.FILTER.keys] + ["initial", "zupt", "failure"]))
GPS_KEYS = ", ".join(sorted([key.name for key in schema.sensor_keys("gps")] + ["states"]))
TOP_LEVEL_TABLES = ", ".join(sorted(schema.TOP_LEVEL))


# --------------------------------------------------------------------------- helpers


def invoke(args, code=0):
    """Run ``kalnav ARGS`` in-process; assert the exit status and return click's Result."""
    result = CliRunner().invoke(cli, [str(arg) for arg in args], prog_name="kalnav", catch_exceptions=False)
    assert result.exit_code == code, (
        f"exit {result.exit_code} (wanted {code})\nstdout: {result.stdout}\nstderr: {result.stderr}"
    )
    return result


def long_csv(rows):
    """Long-format CSV text of ``rows`` = [(t, sensor, {field: value})], empty cells elsewhere."""
    lines = [",".join(LONG_COLUMNS)]
    for t, sensor, cells in rows:
        lines.append(",".join([str(t), sensor] + [str(cells.get(name, "")) for name in ALL_FIELDS]))
    return "\n".join(lines) + "\n"


def tiny_rows():
    """A 3 s straight drive north at 1 m/s: encoder 10 Hz, gyro 5 Hz, compass 2 Hz, gps 1 Hz."""
    rows = []
    for k in range(30):
        t = round(0.1 * k, 3)
        rows.append((t, "encoder", {"v": 1.0}))
        if k % 2:
            rows.append((t, "gyro", {"wz": 0.0}))
        if k % 5 == 0:
            rows.append((t, "compass", {"yaw": 0.0}))
        if k % 10 == 0:
            rows.append((t, "gps", {"x": 0.0, "y": 1.0 + t, "z": 1.5}))
    return rows


TINY_CSV = long_csv(tiny_rows())

MAPPED_INPUT = """
[inputs.dr]
match = "dr*.csv"
time_column = "time_ms"
time_scale = 0.001

[inputs.dr.columns]
"encoder.v" = "speed"
"steering.steer" = "steer_deg"

[inputs.dr.scale]
"steering.steer" = 0.0174533
"""
MAPPED_CONFIG = DEFAULT_CONFIG_PATH.read_text(encoding="utf-8") + MAPPED_INPUT


def write_files(root, files):
    """Create ``files`` (name -> CSV/TOML text, bytes, or a dict of Parquet columns) under root."""
    for name, content in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, dict):
            pq.write_table(pa.table(content), path)
        elif isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content, encoding="utf-8")


def tree(root):
    """Every path below ``root`` (hidden ones included) with the bytes of each file."""
    return {str(p.relative_to(root)): (p.read_bytes() if p.is_file() else None) for p in root.rglob("*")}


def load_run(out, fmt="parquet"):
    """The tables (DataFrames) and JSON documents of a run folder."""
    extension = {"parquet": ".parquet", "csv": ".csv"}[fmt]
    run = {name: read_table(out / f"{name}{extension}") for name in TABLES}
    for name in ("summary", "manifest"):
        run[name] = json.loads((out / f"{name}.json").read_text(encoding="utf-8"))
    return run


def present_cells(table: pa.Table) -> np.ndarray:
    """Number of field cells with a value in each row of a long-format table, shape (n,)."""
    fields = [name for name in ALL_FIELDS if name in table.column_names]
    cells = [np.asarray(table[f].to_numpy(zero_copy_only=False), dtype=float) for f in fields]
    return np.sum(~np.isnan(cells), axis=0)


def expected_ledger_rows(table: pa.Table) -> np.ndarray:
    """Residual rows each log row must give: its present cells, or one per field if none."""
    n = present_cells(table)
    dims = np.array([SENSOR_TYPES[name].dim for name in table["sensor"].to_pylist()])
    return np.where(n == 0, dims, n)


def assert_frames_equal(left: pd.DataFrame, right: pd.DataFrame):
    """Same columns in the same order and the same values (NaN equal to NaN)."""
    assert list(left.columns) == list(right.columns)
    pd.testing.assert_frame_equal(left.reset_index(drop=True), right.reset_index(drop=True), check_dtype=False)


# --------------------------------------------------------------------------- module fixtures


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    """``kalnav simulate --scenario clean --seed 1``: (folder, stdout)."""
    out = tmp_path_factory.mktemp("sim") / "clean"
    result = invoke(["simulate", "--scenario", "clean", "--seed", "1", "--out", out])
    return out, result.stdout


@pytest.fixture(scope="module")
def real_log(simulated, tmp_path_factory):
    """The simulated log cut to t <= CUT_S, as Parquet."""
    table = pq.read_table(simulated[0] / "log.parquet")
    path = tmp_path_factory.mktemp("real") / "log.parquet"
    pq.write_table(table.filter(pc.less_equal(table["t"], CUT_S)), path)
    return path


@pytest.fixture(scope="module")
def baseline(real_log, tmp_path_factory):
    """A replay of the realistic log with the built-in config: the run folder's contents."""
    out = tmp_path_factory.mktemp("baseline") / "run"
    result = invoke(["replay", real_log, "--out", out, "-q"])
    run = load_run(out)
    # -q: no result line, no progress; the warnings still go to stderr, one line each
    assert result.stdout == "" and run["summary"]["warnings"]
    assert result.stderr == "".join(f"kalnav: warning: {w}\n" for w in run["summary"]["warnings"])
    run["out"] = out
    return run


@pytest.fixture
def in_tmp(tmp_path, monkeypatch):
    """Work inside tmp_path so that messages show the short relative names given."""
    monkeypatch.chdir(tmp_path)
    return tmp_path


# --------------------------------------------------------------------------- 1. bad inputs


#: 0-based data row of the tiny log that gets a non-numeric speed (the encoder reading at 2.3 s)
BAD_VALUE_ROW = tiny_rows().index((2.3, "encoder", {"v": 1.0}))


def _tiny_with_bad_value():
    rows = tiny_rows()
    rows[BAD_VALUE_ROW] = (2.3, "encoder", {"v": "abc"})
    return long_csv(rows)


GOOD = {"log.csv": TINY_CSV}
LONG_HINT = "a long-format log needs 't' and 'sensor', and no inputs spec matches this file name"

BAD_CASES = [
    pytest.param(
        {"log.csv": "time,sensor,v\n0.0,encoder,1.0\n"}, ["log.csv"], 1,
        [f"log.csv: missing column 't' (columns in file: time, sensor, v); {LONG_HINT}"],
        id="missing-t-column",
    ),
    pytest.param(
        {"log.parquet": {"t": [0.0], "name": ["encoder"], "v": [1.0]}}, ["log.parquet"], 1,
        [f"log.parquet: missing column 'sensor' (columns in file: t, name, v); {LONG_HINT}"],
        id="missing-sensor-column",
    ),
    pytest.param(
        {"log.csv": _tiny_with_bad_value()}, ["log.csv"], 1,
        [f"log.csv: row {BAD_VALUE_ROW + 1} (line {BAD_VALUE_ROW + 2}): column 'v': not a number: 'abc'"],
        id="non-numeric-value-csv",
    ),
    pytest.param(
        {"log.parquet": {"t": [0.0, 1.0], "sensor": ["gps", "gps"], "x": ["1.5", "east"]}}, ["log.parquet"], 1,
        ["log.parquet: row 2: column 'x': not a number: 'east'"],
        id="non-numeric-value-parquet",
    ),
    pytest.param(
        {"log.csv": "t,sensor,v\n0.0,encoder,1.0\nnan,encoder,1.0\n"}, ["log.csv"], 1,
        ["log.csv: row 2 (line 3): column 't': time is not finite (nan)"],
        id="nan-time",
    ),
    pytest.param(
        {"log.csv": "t,sensor,v\n0.0,encoder,1.0\n,encoder,1.0\n"}, ["log.csv"], 1,
        ["log.csv: row 2 (line 3): column 't': time is empty"],
        id="empty-time",
    ),
    pytest.param(
        {"log.csv": "t,sensor,v\n0.0,encoder,1.0\n0.2,encoder,1.0\n0.1,encoder,1.0\n"}, ["log.csv"], 1,
        ["log.csv: row 3 (line 4): column 't': time goes backwards (0.1 after 0.2); use --sort to sort"],
        id="time-backwards",
    ),
    pytest.param(
        {"log.csv": "t,sensor,v\n0.0,encoder,1.0\n0.1,lidar,1.0\n"}, ["log.csv"], 1,
        [f"log.csv: row 2 (line 3): column 'sensor': unknown sensor 'lidar' (known: {KNOWN_SENSORS})"],
        id="unknown-sensor-csv",
    ),
    pytest.param(
        {"log.parquet": {"t": [0.0, 0.5], "sensor": ["gps", "radar"], "x": [0.0, 1.0]}}, ["log.parquet"], 1,
        [f"log.parquet: row 2: column 'sensor': unknown sensor 'radar' (known: {KNOWN_SENSORS})"],
        id="unknown-sensor-parquet",
    ),
    pytest.param(
        {"log.parquet": {"t": [0.0], "sensor": [3], "v": [1.0]}}, ["log.parquet"], 1,
        ["log.parquet: column 'sensor': expected text, got type int64"],
        id="sensor-column-not-text",
    ),
    pytest.param(
        {"log.csv": "t,sensor,v,x\n0.0,encoder,1.0,\n0.1,encoder,1.0,5.0\n"}, ["log.csv"], 1,
        ["log.csv: row 2 (line 3): column 'x': sensor 'encoder' has no field 'x' (its fields: v)"],
        id="field-the-sensor-lacks",
    ),
    pytest.param(
        {"log.csv": "t,sensor,v,sigma_v\n0.0,encoder,1.0,0.1\n0.1,encoder,1.0,-0.5\n"}, ["log.csv"], 1,
        ["log.csv: row 2 (line 3): column 'sigma_v': sigma must be > 0, got -0.5"],
        id="negative-sigma",
    ),
    pytest.param(
        {"log.csv": "t,sensor,v\n0.0,encoder,1.0\n0.1,encoder,inf\n"}, ["log.csv"], 1,
        ["log.csv: row 2 (line 3): column 'v': value is not finite (inf)"],
        id="infinite-value",
    ),
    pytest.param(
        {"log.csv": "t,sensor,v,v\n0.0,encoder,1.0,1.0\n"}, ["log.csv"], 1,
        ["log.csv: column 'v' appears more than once"],
        id="repeated-column",
    ),
    pytest.param(
        {"log.parquet": b"PAR1 this is not a parquet file"}, ["log.parquet"], 1,
        ["log.parquet: cannot read as parquet: ", "Parquet magic bytes not found"],
        id="corrupt-parquet",
    ),
    pytest.param(
        {"log.txt": TINY_CSV}, ["log.txt"], 1,
        ["log.txt: unknown file extension '.txt' (supported: .csv, .parquet, .pq)"],
        id="unknown-extension",
    ),
    pytest.param(
        {}, ["nope.csv"], 1,
        ["nope.csv: cannot read: No such file or directory"],
        id="missing-file",
    ),
    pytest.param(
        GOOD, ["log.csv", "./log.csv"], 1,
        ["log.csv: input file given more than once"],
        id="file-given-twice",
    ),
    pytest.param(
        {**GOOD, "bad.toml": "[filter]\npredict_step_s = 0.1\nbogus = 1\n"}, ["log.csv", "--config", "bad.toml"], 1,
        [f"bad.toml: filter.bogus: unknown key (known in filter: {FILTER_KEYS})"],
        id="config-unknown-key",
    ),
    pytest.param(
        {**GOOD, "bad.toml": '[sensors.gps]\ntype = "gps"\nsigma_m = [1.5, 3.0]\n'},
        ["log.csv", "--config", "bad.toml"], 1, ["bad.toml: sensors.gps.sigma_m: expected 3 numbers, got 2"],
        id="config-wrong-array-length",
    ),
    pytest.param(
        GOOD, ["log.csv", "--set", "sensors.gps.sigma_m=[3,3]"], 1,
        ["--set: sensors.gps.sigma_m: expected 3 numbers, got 2"],
        id="set-wrong-array-length",
    ),
    pytest.param(
        {**GOOD, "bad.toml": '[sensors.gps]\ntype = "gps"\nenabled = "yes"\n'}, ["log.csv", "--config", "bad.toml"],
        1, ["bad.toml: sensors.gps.enabled: expected true or false, got string 'yes'"],
        id="config-wrong-type",
    ),
    pytest.param(
        GOOD, ["log.csv", "--set", 'sensors.gps.sigma_m=[1,2,"a"]'], 1,
        ["--set: sensors.gps.sigma_m[2]: expected a number, got string 'a'"],
        id="set-wrong-element-type",
    ),
    pytest.param(
        {**GOOD, "bad.toml": '[sensors.gps]\ntype = "gps"\ngate_probability = 1.5\n'},
        ["log.csv", "--config", "bad.toml"], 1,
        ["bad.toml: sensors.gps.gate_probability: must be in (0, 1), got 1.5"],
        id="config-out-of-range",
    ),
    pytest.param(
        GOOD, ["log.csv", "--set", "filter.predict_step_s=-1"], 1,
        ["--set: filter.predict_step_s: must be in (0, 10], got -1"],
        id="set-out-of-range",
    ),
    pytest.param(
        {**GOOD, "bad.toml": '[sensors.radar]\ntype = "lidar"\n'}, ["log.csv", "--config", "bad.toml"], 1,
        [f"bad.toml: sensors.radar.type: unknown sensor type 'lidar' (known: {SENSOR_TYPE_NAMES})"],
        id="config-unknown-sensor-type",
    ),
    pytest.param(
        {**GOOD, "bad.toml": "[sensors.gps\n"}, ["log.csv", "--config", "bad.toml"], 1,
        ["bad.toml: invalid TOML: ", "line 1"],
        id="config-invalid-toml",
    ),
    pytest.param(
        GOOD, ["log.csv", "--config", "absent.toml"], 1,
        ["absent.toml: cannot read: No such file or directory"],
        id="config-missing-file",
    ),
    pytest.param(
        GOOD, ["log.csv", "--set", "sensors.gps.sigma_m"], 1,
        ["--set: 'sensors.gps.sigma_m': expected key.path=value"],
        id="set-without-equals",
    ),
    pytest.param(
        GOOD, ["log.csv", "--set", "sensors.gps.sigma=[1,1,1]"], 1,
        [f"--set: sensors.gps.sigma: unknown key (known for gps: {GPS_KEYS})"],
        id="set-unknown-key",
    ),
    pytest.param(
        GOOD, ["log.csv", "--set", "process_noise.a_max_mps2=1e300"], 1,
        ["--set: process_noise: a_max_mps2 = 1e+300, omega_max_degps = 15, tau_s = 0.7 give an "
         "infinite noise density; the bounds are physical rates, a few m/s^2 and deg/s"],
        id="process-noise-overflows",
    ),
    pytest.param(
        {**GOOD, "pn.toml": DEFAULT_CONFIG_PATH.read_text(encoding="utf-8").replace("a_max_mps2 = 1.0",
                                                                                   "a_max_mps2 = 1e300")},
        ["log.csv", "--config", "pn.toml"], 1,
        ["pn.toml: process_noise: a_max_mps2 = 1e+300, omega_max_degps = 15, tau_s = 0.7 give an infinite noise "
         "density; the bounds are physical rates, a few m/s^2 and deg/s"],
        id="process-noise-overflows-in-the-file",
    ),
    pytest.param(
        GOOD, ["log.csv", "--set", "vehicle.wheelbase_m=3", "--set", "vehicle.wheelbase_m=2"], 1,
        ["--set: vehicle.wheelbase_m: given twice ('vehicle.wheelbase_m=3' and 'vehicle.wheelbase_m=2'); "
         "give each key once"],
        id="set-twice",
    ),
    pytest.param(
        GOOD, ["log.csv", "--set", "vehicel.wheelbase_m=3"], 1,
        [f"--set: vehicel: unknown table (known: {TOP_LEVEL_TABLES})"],
        id="set-unknown-table",
    ),
    pytest.param(
        {"dr1.csv": "time_ms,speed\n0,1.0\n100,1.1\n", "map.toml": MAPPED_CONFIG},
        ["dr1.csv", "--config", "map.toml"], 1,
        ["dr1.csv: inputs.dr.columns.\"steering.steer\": column 'steer_deg' not found "
         "(columns in file: time_ms, speed)"],
        id="mapped-column-absent",
    ),
    pytest.param(
        {"dr1.csv": "time_ms,speed,steer_deg\n0,1.0,2.0\n",
         "map.toml": MAPPED_CONFIG.replace('"encoder.v"', '"lidar.v"')},
        ["dr1.csv", "--config", "map.toml"], 1,
        [f"map.toml: inputs.dr.columns.\"lidar.v\": unknown sensor 'lidar' (configured: {KNOWN_SENSORS})"],
        id="mapped-unknown-sensor",
    ),
    pytest.param(
        {**GOOD, "out/keep.txt": "mine\n"}, ["log.csv"], 1,
        ["out: folder exists and is not empty (use --force to replace it)"],
        id="out-not-empty",
    ),
    pytest.param(
        {"runs/log.csv": TINY_CSV}, ["runs/log.csv", "--out", "runs", "--force"], 1,
        ["runs: holds the input runs/log.csv; refusing to write over inputs"],
        id="out-holds-input-even-with-force",
    ),
    pytest.param(
        {**GOOD, "runs/vehicle.toml": load_config().to_toml()},
        ["log.csv", "--config", "runs/vehicle.toml", "--out", "runs", "--force"], 1,
        ["runs: holds the input runs/vehicle.toml; refusing to write over inputs"],
        id="out-holds-the-config-even-with-force",
    ),
    pytest.param(
        {"jump.csv": long_csv(tiny_rows() + [(1e9, "encoder", {"v": 1.0})])}, ["jump.csv"], 1,
        ["jump.csv: row 54 (line 55), t = 2.9 s, and jump.csv: row 55 (line 56), t = 1e+09 s: consecutive readings "
         "1e+09 s apart: "
         "1e+10 state rows at the output step of 0.1 s (at most 1,000,000 in a gap); check the time column's unit "
         "(time_scale), the time offsets, or set a lower filter.output_rate_hz"],
        id="time-jump-too-long-for-the-output-rows",
    ),
    pytest.param(
        GOOD, ["log.csv", "--set", "process_noise.a_max_mps2=1e100"], 1,
        ["the filter covariance became invalid (non-finite or negative variance) at t = ",
         " reading (log.csv: row ", "; check the process noise and the sensor sigmas"],
        id="covariance-overflows",
    ),
    pytest.param(
        GOOD, [], 2,
        ["Usage: kalnav replay [OPTIONS] LOGS...", "Error: Missing argument 'LOGS...'."],
        id="usage-no-log",
    ),
    pytest.param(
        GOOD, ["log.csv", "--format", "xml"], 2,
        ["Usage: kalnav replay", "Error: Invalid value for '--format': 'xml' is not one of 'parquet', 'csv'."],
        id="usage-bad-format",
    ),
    pytest.param(
        {**GOOD, "notes.txt": "x\n"}, ["log.csv", "--out", "notes.txt"], 2,
        ["Error: Invalid value for '--out': Directory 'notes.txt' is a file."],
        id="usage-out-is-a-file",
    ),
]


@pytest.mark.parametrize("files,args,code,expected", BAD_CASES)
def test_bad_input_is_refused_with_a_message_naming_the_place(in_tmp, files, args, code, expected):
    write_files(in_tmp, files)
    if "--out" not in args:
        args = [*args, "--out", "out"]
    before = tree(in_tmp)
    result = invoke(["replay", *args], code=code)
    assert result.stdout == ""
    for fragment in expected:
        assert fragment in result.stderr
    if code == 1:
        # one line, the message alone: no traceback, no usage text
        assert result.stderr.startswith("kalnav: error: ") and result.stderr.count("\n") == 1
        assert len(expected) > 1 or result.stderr == f"kalnav: error: {expected[0]}\n"
    # nothing written, nothing removed, no staging folder left behind
    assert tree(in_tmp) == before


def test_sort_replays_a_log_whose_time_goes_backwards(in_tmp):
    back = "t,sensor,v\n0.0,encoder,1.0\n0.2,encoder,1.2\n0.1,encoder,1.1\n0.3,encoder,1.3\n"
    write_files(in_tmp, {"back.csv": back})
    refused = invoke(["replay", "back.csv", "--out", "refused"], code=1)
    assert refused.stderr.startswith("kalnav: error: back.csv") and refused.stderr.endswith(
        ": time goes backwards (0.1 after 0.2); use --sort to sort\n")
    assert not (in_tmp / "refused").exists()
    result = invoke(["replay", "back.csv", "--out", "out", "--sort"])
    run = load_run(in_tmp / "out")
    assert run["summary"]["sorted_rows_moved"] == 2
    assert "back.csv: sorted by time; 2 row(s) moved" in run["summary"]["warnings"]
    assert "rows moved by --sort: 2" in (in_tmp / "out" / "summary.md").read_text()
    res = run["residuals"]
    # replayed in time order; each reading keeps the row number it has in the file
    assert res["t"].tolist() == [0.0, 0.1, 0.2, 0.3]
    assert res["source_row"].tolist() == [1, 3, 2, 4]
    assert res["z"].tolist() == [1.0, 1.1, 1.2, 1.3]
    assert len(run["summary"]["warnings"]) == 1 + 7  # the sort, and 7 silent sensors
    assert result.stdout == (
        "kalnav: 4 rows read; 4 measurement components: 4 accepted, 0 rejected; 8 warning(s); wrote out\n"
    )


# --------------------------------------------------------------------------- 2. determinism


@pytest.mark.parametrize("fmt", ["parquet", "csv"])
def test_replaying_twice_gives_byte_identical_files(real_log, tmp_path, fmt):
    out = tmp_path / "run"
    args = ["replay", real_log, "--out", out, "--force", "--format", fmt, "-q"]
    invoke(args)
    first = {p.name: p.read_bytes() for p in out.iterdir()}
    extension = ".parquet" if fmt == "parquet" else ".csv"
    assert sorted(first) == sorted([f"{name}{extension}" for name in TABLES] + list(DOCUMENTS))
    invoke(args)
    second = {p.name: p.read_bytes() for p in out.iterdir()}
    for name in first:
        assert second[name] == first[name], name
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # no staging or old folder left


def test_csv_tables_hold_the_same_values_as_parquet(real_log, baseline, tmp_path):
    invoke(["replay", real_log, "--out", tmp_path / "csv", "--format", "csv", "-q"])
    run = load_run(tmp_path / "csv", "csv")
    for name in TABLES:
        assert_frames_equal(run[name], baseline[name])
    assert run["summary"] == baseline["summary"]


def test_a_different_config_changes_states_and_config_hash(real_log, baseline, tmp_path):
    override = "sensors.gps.sigma_m=[3,3,6]"
    invoke(["replay", real_log, "--out", tmp_path / "run", "--set", override, "-q"])
    run = load_run(tmp_path / "run")
    manifest, base_manifest = run["manifest"], baseline["manifest"]
    assert base_manifest["config_sha256"] == load_config().sha256
    assert manifest["config_sha256"] == load_config(None, [override]).sha256
    assert manifest["config_sha256"] != base_manifest["config_sha256"]
    assert manifest["config"]["sensors"]["gps"]["sigma_m"] == [3.0, 3.0, 6.0]
    assert base_manifest["config"]["sensors"]["gps"]["sigma_m"] == [1.5, 1.5, 3.0]
    states, base_states = run["states"], baseline["states"]
    np.testing.assert_array_equal(states["t"], base_states["t"])
    assert np.max(np.abs(states["x"] - base_states["x"])) > 1e-3
    # a GPS twice as noisy: its innovations are spread by (at least) the larger sigma
    gps = run["residuals"][run["residuals"]["sensor"] == "gps"]
    base_gps = baseline["residuals"][baseline["residuals"]["sensor"] == "gps"]
    assert gps[["t", "field"]].equals(base_gps[["t", "field"]])
    sigma_m = gps["field"].map({"x": 3.0, "y": 3.0, "z": 6.0})
    assert (gps["innovation_sigma"] >= sigma_m).all()
    assert (gps["innovation_sigma"].to_numpy() > base_gps["innovation_sigma"].to_numpy()).all()


# --------------------------------------------------------------------------- 3. outputs


def test_states_follow_the_simulated_truth(baseline, simulated):
    states = baseline["states"]
    truth = pq.read_table(simulated[0] / "truth.parquet")
    for name in STATE_NAMES:
        expected = np.interp(states["t"], truth["t"].to_numpy(), truth[name].to_numpy())
        error = states[name].to_numpy() - expected
        if name == "yaw":
            error = (error + math.pi) % (2 * math.pi) - math.pi
        # a consistent filter: the error stays within 3 sigma nearly everywhere
        assert np.mean(np.abs(error) < 3 * states[f"sigma_{name}"]) >= 0.95, name


def test_states_and_covariance_tables(baseline, real_log):
    states, cov = baseline["states"], baseline["covariance"]
    assert list(states.columns) == ["t", *STATE_NAMES, *[f"sigma_{name}" for name in STATE_NAMES], "zupt"]
    pairs = [(a, b) for i, a in enumerate(STATE_NAMES) for b in STATE_NAMES[i:]]
    assert list(cov.columns) == ["t"] + [f"P_{a}_{b}" for a, b in pairs]
    assert len(cov.columns) == 1 + 36
    # one state row every predict step (0.1 s) from the first to the last reading
    log_t = pq.read_table(real_log)["t"].to_numpy()
    np.testing.assert_allclose(states["t"], log_t.min() + 0.1 * np.arange(len(states)), atol=1e-9)
    assert states["t"].iloc[-1] == pytest.approx(log_t.max(), abs=1e-9)
    assert len(states) == baseline["summary"]["state_rows"]
    np.testing.assert_array_equal(cov["t"], states["t"])
    for name in STATE_NAMES:
        np.testing.assert_allclose(np.sqrt(cov[f"P_{name}_{name}"]), states[f"sigma_{name}"], rtol=1e-12)
    final = baseline["summary"]["final_state"]
    for name in STATE_NAMES:
        assert states[name].iloc[-1] == pytest.approx(final[name], abs=1e-12)


def test_residual_table_has_one_row_per_component(baseline, real_log):
    res = baseline["residuals"]
    log = pq.read_table(real_log)
    assert list(res.columns) == RESIDUAL_COLUMNS
    assert len(res) == int(expected_ledger_rows(log).sum())
    assert len(res) == baseline["summary"]["measurement_components"]
    # every log row's readings, in its sensor's field order, with the logged value as z
    sizes = res.groupby("source_row").size()
    assert sizes.index.tolist() == list(range(1, log.num_rows + 1))
    np.testing.assert_array_equal(sizes.to_numpy(), expected_ledger_rows(log))
    values = np.column_stack([log[f].to_numpy(zero_copy_only=False) for f in ALL_FIELDS])
    sensors = np.array(log["sensor"].to_pylist())
    present_fields = [
        tuple(f for f in SENSOR_TYPES[name].fields if not np.isnan(values[i, ALL_FIELDS.index(f)]))
        for i, name in enumerate(sensors)
    ]
    assert res.groupby("source_row")["field"].agg(tuple).tolist() == present_fields
    row = res["source_row"].to_numpy() - 1
    assert (res["sensor"].to_numpy() == sensors[row]).all() and (res["type"] == res["sensor"]).all()
    np.testing.assert_array_equal(res["t"], log["t"].to_numpy()[row])
    logged = values[row, [ALL_FIELDS.index(f) for f in res["field"]]]
    # the radar reads v*cos(slant); its z is the speed (slant 30 deg in the built-in config)
    logged[res["sensor"].to_numpy() == "doppler"] /= math.cos(math.radians(30.0))
    np.testing.assert_allclose(res["z"], logged, rtol=1e-12)
    assert set(res["file_index"]) == {0}
    assert (res["accepted"] == (res["reason"] == "accepted")).all()
    used = res[res["accepted"]]
    assert (used["nis"] <= used["gate"]).all() and used["dof"].between(1, 3).all()
    linear = used[~used["field"].isin(["yaw", "pitch", "roll"])]
    np.testing.assert_allclose(linear["innovation"], linear["z"] - linear["predicted"], atol=1e-12)
    assert (used["innovation_sigma"] > 0).all()


def test_summary_and_manifest_agree_with_tables_and_inputs(baseline, real_log):
    res, summary, manifest = baseline["residuals"], baseline["summary"], baseline["manifest"]
    log = pq.read_table(real_log)
    rows_per_sensor = pd.Series(log["sensor"].to_pylist()).value_counts()
    assert list(summary["sensors"]) == list(DEFAULT_SENSORS)
    for name, s in summary["sensors"].items():
        mine = res[res["sensor"] == name]
        assert s["accepted"] == int(mine["accepted"].sum())
        assert s["components"] == len(mine)
        assert s["rows"] == int(rows_per_sensor.get(name, 0))
        rejected = mine[~mine["accepted"]]["reason"].value_counts().to_dict()
        assert s["rejected"] == rejected
    assert summary["accepted"] == int(res["accepted"].sum())
    assert summary["accepted"] + summary["rejected"] == len(res)
    assert summary["rows_read"] == log.num_rows
    assert summary["silent_sensors"] == ["survey"]  # no stop in the first 20 s
    assert summary["warnings"] == ["sensor 'survey': no rows in any input file"]
    (entry,) = manifest["inputs"]
    assert entry["sha256"] == hashlib.sha256(real_log.read_bytes()).hexdigest()
    assert entry == {"path": str(real_log), "format": "parquet", "sha256": entry["sha256"],
                     "rows": log.num_rows, "mapping": None}
    assert manifest["kalnav_version"] == kalnav_cli.__version__
    assert manifest["config_source"] == "<built-in default>"
    assert manifest["config"] == load_config().to_dict()


def test_disabled_sensor_is_ledgered_and_changes_no_other_accounting(real_log, baseline, tmp_path):
    invoke(["replay", real_log, "--out", tmp_path / "run", "--set", "sensors.gyro.enabled=false", "-q"])
    run = load_run(tmp_path / "run")
    res, base = run["residuals"], baseline["residuals"]
    gyro = res[res["sensor"] == "gyro"]
    assert len(gyro) == (base["sensor"] == "gyro").sum() > 0
    assert set(gyro["reason"]) == {"disabled"} and not gyro["accepted"].any()
    assert gyro["innovation"].isna().all() and gyro["nis"].isna().all()
    # the same ledger rows, sensor for sensor, field for field, row for row
    key = ["t", "sensor", "field", "source_row"]
    assert_frames_equal(res[key], base[key])
    s = run["summary"]["sensors"]
    assert s["gyro"]["enabled"] is False and s["gyro"]["accepted"] == 0
    assert s["gyro"]["rejected"] == {"disabled": len(gyro)}
    for name in DEFAULT_SENSORS:
        assert s[name]["components"] == baseline["summary"]["sensors"][name]["components"]
        assert s[name]["rows"] == baseline["summary"]["sensors"][name]["rows"]
    warning = "sensor 'gyro' is disabled in the config; its readings are ledgered, not applied"
    assert warning in run["summary"]["warnings"]
    # without the gyro the yaw rate is known less well
    assert run["summary"]["final_sigma"]["wz"] > baseline["summary"]["final_sigma"]["wz"]


def test_duplicates_missing_rows_and_silent_sensors_are_reported(in_tmp):
    rows = tiny_rows()
    enc = rows.index((0.5, "encoder", {"v": 1.0}))
    rows.insert(enc + 1, rows[enc])                      # exact repeat of an encoder row
    fix = rows.index((1.0, "gps", {"x": 0.0, "y": 2.0, "z": 1.5}))
    rows.insert(fix + 1, rows[fix])                      # exact repeat of a GPS fix
    rows.insert(fix + 2, (1.05, "ahrs", {}))             # an AHRS row without any value
    rows.insert(fix + 3, (1.05, "encoder", {}))          # an encoder row without any value
    write_files(in_tmp, {"log.csv": long_csv(rows)})
    result = invoke(["replay", "log.csv", "--out", "out"])
    run = load_run(in_tmp / "out")
    res, summary = run["residuals"], run["summary"]

    table = pa.table({name: [cells.get(name) for _, _, cells in rows] for name in ALL_FIELDS})
    table = table.append_column("sensor", pa.array([sensor for _, sensor, _ in rows]))
    assert len(res) == int(expected_ledger_rows(table).sum()) == int(present_cells(table).sum()) + 3 + 1
    dup_enc, dup_fix, empty_ahrs, empty_enc = enc + 2, fix + 2, fix + 3, fix + 4  # 1-based source rows
    by_row = res.set_index("source_row")
    assert by_row.loc[[dup_enc], "reason"].tolist() == ["duplicate"]
    assert by_row.loc[[dup_fix], "reason"].tolist() == ["duplicate"] * 3
    assert by_row.loc[[dup_fix], "field"].tolist() == ["x", "y", "z"]
    assert by_row.loc[[empty_ahrs], "reason"].tolist() == ["missing"] * 3
    assert by_row.loc[[empty_ahrs], "field"].tolist() == ["pitch", "roll", "yaw"]
    assert by_row.loc[[empty_enc], "reason"].tolist() == ["missing"]
    assert by_row.loc[[empty_ahrs, empty_enc], "z"].isna().all()
    assert by_row.loc[[enc + 1, fix + 1], "reason"].eq("accepted").all()   # the originals are used

    assert summary["duplicates"] == 2
    assert summary["sensors"]["encoder"]["rejected"] == {"missing": 1, "duplicate": 1}
    assert summary["sensors"]["gps"]["rejected"] == {"duplicate": 3}
    assert summary["sensors"]["ahrs"]["rejected"] == {"missing": 3}
    assert summary["sensors"]["ahrs"]["rows"] == 1 and summary["sensors"]["ahrs"]["accepted"] == 0
    assert summary["silent_sensors"] == ["doppler", "steering", "survey"]
    for name in summary["silent_sensors"]:
        assert summary["sensors"][name]["rows"] == summary["sensors"][name]["components"] == 0
    assert summary["warnings"] == [
        "log.csv: sensor 'ahrs': 1 row(s) without any field value (kept; the replay ledgers them as missing)",
        "log.csv: sensor 'encoder': 1 row(s) without any field value (kept; the replay ledgers them as missing)",
        "log.csv: 2 exact duplicate row(s) (kept; the replay ledgers them as duplicate)",
        "sensor 'doppler': no rows in any input file",
        "sensor 'steering': no rows in any input file",
        "sensor 'survey': no rows in any input file",
    ]
    assert run["manifest"]["inputs"][0]["rows"] == len(rows)
    assert run["manifest"]["inputs"][0]["sha256"] == hashlib.sha256((in_tmp / "log.csv").read_bytes()).hexdigest()
    assert result.stdout == (
        f"kalnav: {len(rows)} rows read; {len(res)} measurement components: {summary['accepted']} accepted, "
        f"{summary['rejected']} rejected; 6 warning(s); wrote out\n"
    )
    assert result.stderr == "".join(f"kalnav: warning: {w}\n" for w in summary["warnings"])


# --------------------------------------------------------------------------- 4. per-row sigma


def test_per_row_sigma_override_weakens_only_those_updates(real_log, baseline, tmp_path):
    table = pq.read_table(real_log)
    t = table["t"].to_numpy()
    is_encoder = np.array(table["sensor"].to_pylist()) == "encoder"
    window = is_encoder & (t >= 8.0) & (t < 12.0)
    huge_sigma = 1000.0
    v = table["v"].to_numpy(zero_copy_only=False)

    def replay_with(speed_error_mps, name):
        """The log with ``sigma_v = huge_sigma`` and ``v += speed_error_mps`` on the window's rows."""
        changed = table.set_column(
            table.schema.get_field_index("v"), "v", pa.array(np.where(window, v + speed_error_mps, v))
        ).append_column("sigma_v", pa.array(np.where(window, huge_sigma, np.nan)))
        pq.write_table(changed, tmp_path / f"{name}.parquet")
        invoke(["replay", tmp_path / f"{name}.parquet", "--out", tmp_path / name, "-q"])
        return load_run(tmp_path / name)

    wrong, right = replay_with(3.0, "wrong"), replay_with(0.0, "right")
    res, base = wrong["residuals"], baseline["residuals"]
    assert res[["t", "sensor", "source_row"]].equals(base[["t", "sensor", "source_row"]])  # the same ledger rows
    hit = res["source_row"].isin(set(np.flatnonzero(window) + 1))
    assert hit.sum() == window.sum() > 50
    assert (res.loc[hit, "innovation_sigma"] >= huge_sigma).all()
    assert (base.loc[hit, "innovation_sigma"] < 1.0).all()        # the same rows without the column
    assert res.loc[hit, "accepted"].all() and (res.loc[hit, "nis"] < 1e-4).all()
    np.testing.assert_allclose(res.loc[hit, "innovation"], 3.0, atol=0.5)
    # only those rows: before the window nothing changes, elsewhere the sigmas stay ordinary
    before = res["t"] < 8.0
    np.testing.assert_array_equal(res.loc[before, "innovation_sigma"], base.loc[before, "innovation_sigma"])
    others = ~hit & res["sensor"].isin(["encoder", "doppler"]) & (res["reason"] != "zupt")  # zupt: no innovation
    assert (res.loc[others, "innovation_sigma"] < 1.0).all()
    # 3 m/s errors at sigma 1000 m/s barely move the state ...
    for name in ("x", "y", "v", "yaw"):
        assert np.max(np.abs(wrong["states"][name] - right["states"][name])) < 1e-5, name
    # ... whereas the same readings at their modelled sigma do move it
    assert np.max(np.abs(baseline["states"]["v"] - right["states"]["v"])) > 0.05
    assert np.max(right["states"]["sigma_v"] - baseline["states"]["sigma_v"]) > 0.05


# --------------------------------------------------------------------------- 5. mapped files


DR_CSV = "time_ms,speed,steer_deg\n0,1.00,2.0\n50,1.02,\n100,1.04,2.5\n150,,\n200,1.06,3.0\n250,1.08,3.5\n"
GPS_COLUMNS = {"t": [0.0, 0.1, 0.2], "sensor": ["gps"] * 3, "x": [0.1, 0.1, 0.2], "y": [1.0, 1.1, 1.2],
               "z": [1.5, 1.5, 1.5]}


def _check_mapped_run(run):
    res = run["residuals"]
    time_ms = np.array([0, 50, 100, 150, 200, 250])
    speed = np.array([1.00, 1.02, 1.04, np.nan, 1.06, 1.08])
    steer_deg = np.array([2.0, np.nan, 2.5, np.nan, 3.0, 3.5])
    for sensor, values in (("encoder", speed), ("steering", steer_deg * 0.0174533)):
        mine = res[res["sensor"] == sensor]
        rows = np.flatnonzero(~np.isnan(values))
        assert mine["source_row"].tolist() == (rows + 1).tolist()
        assert (mine["file_index"] == 0).all()
        np.testing.assert_array_equal(mine["t"], time_ms[rows] * 0.001)
        np.testing.assert_allclose(mine["z"], values[rows], rtol=1e-12)
    gps = res[res["sensor"] == "gps"]
    assert (gps["file_index"] == 1).all() and gps["source_row"].tolist() == [1, 1, 1, 2, 2, 2, 3, 3, 3]
    np.testing.assert_array_equal(gps["z"], np.column_stack([GPS_COLUMNS[c] for c in "xyz"]).ravel())
    assert res["t"].is_monotonic_increasing
    dr, gps_input = run["manifest"]["inputs"]
    assert (dr["path"], dr["format"], dr["rows"], dr["mapping"]) == ("dr.csv", "csv", 6, "dr")
    assert (gps_input["path"], gps_input["format"], gps_input["rows"], gps_input["mapping"]) == (
        "gps.parquet", "parquet", 3, None)
    assert "dr.csv: 1 row(s) without any value mapped by inputs.dr (no events)" in run["summary"]["warnings"]


def test_mapped_file_with_a_long_format_file(in_tmp):
    write_files(in_tmp, {"dr.csv": DR_CSV, "gps.parquet": GPS_COLUMNS, "map.toml": MAPPED_CONFIG})
    invoke(["replay", "dr.csv", "gps.parquet", "--config", "map.toml", "--out", "out", "-q"])
    run = load_run(in_tmp / "out")
    _check_mapped_run(run)
    assert run["manifest"]["config"]["inputs"]["dr"]["scale"] == {"steering.steer": 0.0174533}


def test_mapping_given_by_set_overrides_equals_the_config_file(in_tmp):
    write_files(in_tmp, {"dr.csv": DR_CSV, "gps.parquet": GPS_COLUMNS, "map.toml": MAPPED_CONFIG})
    invoke(["replay", "dr.csv", "gps.parquet", "--config", "map.toml", "--out", "file", "-q"])
    overrides = [
        'inputs.dr.match="dr*.csv"', "inputs.dr.time_column=time_ms", "inputs.dr.time_scale=0.001",
        'inputs.dr.columns."encoder.v"=speed', 'inputs.dr.columns."steering.steer"=steer_deg',
        'inputs.dr.scale."steering.steer"=0.0174533',
    ]
    invoke(["replay", "dr.csv", "gps.parquet", "--out", "set", "-q", *[a for o in overrides for a in ("--set", o)]])
    from_file, from_set = load_run(in_tmp / "file"), load_run(in_tmp / "set")
    _check_mapped_run(from_set)
    assert_frames_equal(from_set["residuals"], from_file["residuals"])
    assert from_set["manifest"]["config_sha256"] == from_file["manifest"]["config_sha256"]


# --------------------------------------------------------------------------- 6. config, version, simulate


def test_config_show_round_trips_and_shows_overrides(in_tmp):
    shown = invoke(["config", "show"]).stdout
    (in_tmp / "shown.toml").write_text(shown, encoding="utf-8")
    assert load_config(in_tmp / "shown.toml") == load_config()
    assert tomllib.loads(shown)["sensors"]["gps"]["sigma_m"] == [1.5, 1.5, 3.0]

    overrides = ["sensors.gps.sigma_m=[3,3,6]", "vehicle.wheelbase_m=3"]
    changed = invoke(["config", "show", "--set", overrides[0], "--set", overrides[1]]).stdout
    document = tomllib.loads(changed)
    assert document["sensors"]["gps"]["sigma_m"] == [3.0, 3.0, 6.0]
    assert document["vehicle"]["wheelbase_m"] == 3.0
    (in_tmp / "changed.toml").write_text(changed, encoding="utf-8")
    loaded = load_config(in_tmp / "changed.toml")
    assert loaded == load_config(None, overrides)
    assert loaded != load_config()


def test_config_show_reads_a_file_and_reports_its_errors(in_tmp):
    write_files(in_tmp, {"mine.toml": '[sensors.front]\ntype = "gps"\nsigma_m = [2, 2, 4]\n'})
    document = tomllib.loads(invoke(["config", "show", "--config", "mine.toml"]).stdout)
    assert list(document["sensors"]) == ["front"]
    assert document["sensors"]["front"]["sigma_m"] == [2.0, 2.0, 4.0]
    assert document["filter"]["predict_step_s"] == 0.1   # schema default filled in
    result = invoke(["config", "show", "--config", "mine.toml", "--set", "sensors.front.sigma_m=[2,2]"], code=1)
    assert result.stderr == "kalnav: error: --set: sensors.front.sigma_m: expected 3 numbers, got 2\n"


def test_config_init_writes_a_loadable_file_and_refuses_to_overwrite(in_tmp):
    result = invoke(["config", "init", "vehicle.toml"])
    assert result.stdout == "kalnav: wrote vehicle.toml\n"
    written = (in_tmp / "vehicle.toml").read_text(encoding="utf-8")
    assert written.startswith("#")
    assert load_config(in_tmp / "vehicle.toml") == load_config()
    (in_tmp / "vehicle.toml").write_text("# my edits\n" + written, encoding="utf-8")
    refused = invoke(["config", "init", "vehicle.toml"], code=1)
    assert refused.stderr == "kalnav: error: vehicle.toml: exists; use --force to overwrite\n"
    assert (in_tmp / "vehicle.toml").read_text(encoding="utf-8") == "# my edits\n" + written
    invoke(["config", "init", "vehicle.toml", "--force"])
    assert (in_tmp / "vehicle.toml").read_text(encoding="utf-8") == written
    # into a folder that is not there yet: made, with nothing but the file left in it
    invoke(["config", "init", "new/folder/vehicle.toml"])
    assert [p.name for p in (in_tmp / "new" / "folder").iterdir()] == ["vehicle.toml"]


def test_version_in_process_and_as_a_real_command():
    expected = f"kalnav, version {kalnav_cli.__version__}\n"
    assert invoke(["--version"]).stdout == expected
    command = [shutil.which("kalnav")] if shutil.which("kalnav") else [sys.executable, "-m", "kalnav_cli"]
    done = subprocess.run([*command, "--version"], capture_output=True, text=True, timeout=60, check=False)
    assert (done.returncode, done.stdout, done.stderr) == (0, expected, "")


def test_console_script_is_main_which_skips_the_interpreters_teardown(tmp_path):
    # main (the console script and python -m kalnav_cli) ends the process with os._exit once
    # stdout and stderr are flushed: no teardown (an atexit handler does not run), the same exit
    # status and output as cli, which, called in-process, leaves the interpreter to end as usual
    pyproject = Path(__file__).resolve().parents[1] / "pyproject.toml"
    scripts = tomllib.loads(pyproject.read_text(encoding="utf-8"))["project"]["scripts"]
    assert scripts == {"kalnav": "kalnav_cli.cli.main:main"}
    probe = ("import atexit, sys\nfrom kalnav_cli.cli.main import {0}\n"
             "atexit.register(lambda: print('teardown'))\nsys.argv = ['kalnav', *{1!r}]\n{0}()\n")
    version = f"kalnav, version {kalnav_cli.__version__}\n"
    refused = "kalnav: error: absent.csv: cannot read: No such file or directory\n"
    runs = (("main", ["--version"], 0, version, ""), ("main", ["replay", "absent.csv", "--out", "run"], 1, "", refused),
            ("cli", ["--version"], 0, version + "teardown\n", ""))
    for entry, argv, code, stdout, stderr in runs:
        done = subprocess.run([sys.executable, "-c", probe.format(entry, argv)], capture_output=True, text=True,
                              timeout=120, check=False, cwd=tmp_path)
        assert (done.returncode, done.stdout, done.stderr) == (code, stdout, stderr)


def run_under_main(folder, imports: str, body: str):
    """Run a one-off command ``probe`` whose body is ``body`` (indented lines) through
    :func:`kalnav_cli.cli.main.main`, in a child process in ``folder``."""
    probe = (f"import os, signal, sys, time\nimport kalnav_cli.cli.main as m\n{imports}\n"
             "sys.argv = ['kalnav', 'probe']\n@m.cli.command('probe')\ndef probe():\n"
             f"{body}\nm.main()\n")
    return subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, check=False,
                          cwd=folder)


def test_a_termination_signal_unwinds_the_command_and_leaves_no_staging_folder(tmp_path):
    # main's SIGTERM handler ends the command by an exception, as Ctrl-C does: a run folder
    # being written is removed with its staging folder (a child signals itself mid-write)
    done = run_under_main(tmp_path, "from kalnav_cli.io.writers import RunWriter",
                          "    with RunWriter('run', 'parquet'):\n"
                          "        os.kill(os.getpid(), signal.SIGTERM)\n"
                          "        time.sleep(30)")
    assert (done.returncode, done.stderr) == (128 + 15, "kalnav: terminated\n")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("signame, code, said", [("SIGTERM", 143, "terminated"), ("SIGINT", 130, "interrupted")])
def test_a_second_signal_does_not_cut_the_clean_up_short(tmp_path, signame, code, said):
    # the staging folder's removal is itself signalled (as `timeout` or an impatient user does):
    # the second signal is ignored and the folder still goes
    done = run_under_main(tmp_path, "import shutil\nfrom kalnav_cli.io.writers import RunWriter\n"
                                    "real_rmtree = shutil.rmtree\n"
                                    "def rmtree(*args, **kwargs):\n"
                                    f"    os.kill(os.getpid(), signal.{signame})\n"
                                    "    time.sleep(0.2)\n"
                                    "    return real_rmtree(*args, **kwargs)\n"
                                    "shutil.rmtree = rmtree",
                          "    with RunWriter('run', 'parquet'):\n"
                          f"        os.kill(os.getpid(), signal.{signame})\n"
                          "        time.sleep(30)")
    assert (done.returncode, done.stderr) == (code, f"kalnav: {said}\n")
    assert list(tmp_path.iterdir()) == []


def test_a_termination_during_held_writes_waits_for_both(tmp_path):
    # calibrate writes its config and its report under signals_held: a SIGTERM between the two
    # writes takes effect after the second
    done = run_under_main(tmp_path, "from kalnav_cli.cli.options import signals_held\n"
                                    "from kalnav_cli.io.writers import write_text_atomically",
                          "    with signals_held():\n"
                          "        write_text_atomically('first.txt', 'a')\n"
                          "        os.kill(os.getpid(), signal.SIGTERM)\n"
                          "        write_text_atomically('second.txt', 'b')\n"
                          "    write_text_atomically('after.txt', 'c')")
    assert (done.returncode, done.stderr) == (128 + 15, "kalnav: terminated\n")
    assert sorted(path.name for path in tmp_path.iterdir()) == ["first.txt", "second.txt"]


def test_simulate_unknown_scenario_names_the_known_ones(in_tmp):
    result = invoke(["simulate", "--scenario", "motorway", "--out", "sim"], code=2)
    known = ", ".join(sorted(SCENARIOS))
    assert "clean" in SCENARIOS
    assert f"Invalid value for --scenario: unknown scenario 'motorway' (known: {known})" in result.stderr
    assert not (in_tmp / "sim").exists()


def test_simulate_writes_log_truth_and_metadata(simulated):
    out, stdout = simulated
    log = pq.read_table(out / "log.parquet")
    assert stdout == f"kalnav: simulated 'clean' (seed 1): {log.num_rows} log rows; wrote {out}\n"
    assert log.column_names == list(LONG_COLUMNS)
    metadata = json.loads((out / "scenario.json").read_text(encoding="utf-8"))
    assert (metadata["scenario"], metadata["seed"]) == ("clean", 1)
    assert pq.read_table(out / "truth.parquet").column_names[:2] == ["t", "x"]


# --------------------------------------------------------------------------- 7. python API


def test_api_replay_equals_what_the_cli_wrote(real_log, baseline):
    result = pipeline_replay([str(real_log)])
    assert isinstance(result, RunResult)
    assert result.config == load_config()
    for name in TABLES:
        assert_frames_equal(pd.DataFrame(result.tables[name]), baseline[name])
    assert json.loads(json.dumps(result.summary)) == baseline["summary"]
    cli_manifest = dict(baseline["manifest"], command_line=None)
    assert json.loads(json.dumps(result.manifest)) == cli_manifest


def test_the_package_exports_no_replay_function_that_its_subpackage_would_shadow():
    """The library entry point is kalnav_cli.pipeline.replay; kalnav_cli.replay is the loop's package."""
    import kalnav_cli.replay.engine  # noqa: F401  (what any replay imports)

    assert not callable(kalnav_cli.replay)
    assert "kalnav_cli.pipeline.replay" in kalnav_cli.__doc__


def test_manifest_records_the_command_line_given(baseline, real_log):
    out = baseline["out"]
    assert baseline["manifest"]["command_line"] == ["kalnav", "replay", str(real_log), "--out", str(out), "-q"]


def test_progress_bar_is_quiet_for_short_replays_and_draws_for_long_ones(capsys, monkeypatch):
    from kalnav_cli.cli import replay_cmd

    clock = [100.0]
    monkeypatch.setattr(replay_cmd.time, "monotonic", lambda: clock[0])
    bar = replay_cmd.ProgressBar()
    bar(0.5)
    bar.close()
    assert capsys.readouterr().err == ""
    bar = replay_cmd.ProgressBar()
    clock[0] += 1.5
    bar(0.25)
    bar(1.0)
    bar.close()
    err = capsys.readouterr().err
    assert " 25.0%" in err and "100.0%" in err and err.endswith("\n")


@pytest.mark.parametrize("cached, quiet, said", [(False, False, True), (True, False, False), (False, True, False)])
def test_a_replay_says_when_it_compiles_the_loop_first(tmp_path, monkeypatch, cached, quiet, said):
    from kalnav_cli.replay import engine

    monkeypatch.setattr(engine, "loop_is_cached", lambda: cached)
    log = tmp_path / "log.csv"
    log.write_text(long_csv([(0.0, "encoder", {"v": 1.0}), (0.1, "encoder", {"v": 1.0})]))
    result = invoke(["replay", log, "--out", tmp_path / "run", *(["-q"] if quiet else [])])
    assert ("compiling the replay loop for this machine, once" in result.stderr) == said
