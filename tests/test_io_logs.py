"""Tests of kalnav_cli.io.logs: long-format and mapped CSV/Parquet logs, errors and warnings."""

import hashlib
from dataclasses import dataclass, field

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from kalnav_cli.errors import LogFormatError
from kalnav_cli.io.logs import file_sha256, read_logs

SENSORS = {
    "enc": ("v",),
    "steer": ("steer",),
    "gyro": ("wz",),
    "ahrs": ("pitch", "roll", "yaw"),
    "gps": ("x", "y", "z"),
    "compass": ("yaw",),
}
NAN = np.nan

LONG_CSV = (
    "t,sensor,v,steer,wz,pitch,roll,yaw,x,y,z,sigma_x\n"
    "0.0,enc,1.5,,,,,,,,,\n"
    "0.0,ahrs,,,,0.01,-0.02,1.2,,,,\n"
    "0.1,gps,,,,,,,10,20,nan,0.5\n"
    "0.2,compass,,,,,,0.7,,,,\n"
    "0.2,steer,,0.05,,,,,,,,\n"
)
LONG_VALUES = np.array(
    [
        [1.5, NAN, NAN],
        [0.01, -0.02, 1.2],
        [10.0, 20.0, NAN],
        [0.7, NAN, NAN],
        [0.05, NAN, NAN],
    ]
)


@dataclass(frozen=True)
class Spec:
    """Stand-in for the config layer's InputConfig (duck-typed by the io layer)."""

    name: str
    match: str
    time_column: str
    columns: dict
    time_scale: float = 1.0
    time_offset_s: float = 0.0
    scale: dict = field(default_factory=dict)
    unusable_rows: dict = field(default_factory=dict)


def write(path, content):
    """Write CSV text, raw bytes, or a dict of columns as Parquet; return the path."""
    if isinstance(content, str):
        path.write_text(content)
    elif isinstance(content, bytes):
        path.write_bytes(content)
    else:
        pq.write_table(pa.table(content), path)
    return path


def test_long_csv_round_trip(tmp_path):
    log = read_logs([write(tmp_path / "log.csv", LONG_CSV)], SENSORS)
    assert log.sensor_names == tuple(SENSORS)
    np.testing.assert_array_equal(log.t, [0.0, 0.0, 0.1, 0.2, 0.2])
    np.testing.assert_array_equal(log.sensor, [0, 3, 4, 5, 1])
    np.testing.assert_array_equal(log.values, LONG_VALUES)
    np.testing.assert_array_equal(log.sigmas[2], [0.5, NAN, NAN])
    assert np.isnan(np.delete(log.sigmas, 2, axis=0)).all()
    np.testing.assert_array_equal(log.row_index, np.arange(5))
    np.testing.assert_array_equal(log.file_index, np.zeros(5))
    assert log.sensor.dtype == np.int32 and log.row_index.dtype == np.int64
    assert log.files[0].format == "csv" and log.files[0].rows == 5 and log.files[0].mapping is None
    assert log.silent_sensors == ("gyro",)
    assert log.warnings == ("sensor 'gyro': no rows in any input file",)
    assert log.n_duplicates == 0 and not log.duplicate.any()
    assert not log.values.flags.writeable


@pytest.mark.parametrize("dictionary", [False, True])
def test_long_parquet_matches_csv(tmp_path, dictionary):
    sensor = pa.array(["enc", "ahrs", "gps", "compass", "steer"])
    columns = {
        "t": pa.array([0, 0, 0.1, 0.2, 0.2]),
        "sensor": sensor.dictionary_encode() if dictionary else sensor,
        "v": pa.array([1.5, None, None, None, None]),
        "steer": pa.array([None, None, None, None, 0.05]),
        "pitch": pa.array([None, 0.01, None, None, None]),
        "roll": pa.array([None, -0.02, None, None, None]),
        "yaw": pa.array([None, 1.2, None, 0.7, None]),
        "x": pa.array([None, None, 10, None, None], pa.int64()),
        "y": pa.array([None, None, 20.0, None, None]),
        "z": pa.array([None, None, NAN, None, None]),
        "sigma_x": pa.array([None, None, 0.5, None, None]),
    }
    log = read_logs([write(tmp_path / "log.parquet", columns)], SENSORS)
    np.testing.assert_array_equal(log.values, LONG_VALUES)
    np.testing.assert_array_equal(log.sensor, [0, 3, 4, 5, 1])
    np.testing.assert_array_equal(log.sigmas[2], [0.5, NAN, NAN])
    assert log.files[0].format == "parquet"


def test_absent_fields_stay_nan_and_empty_rows_are_kept(tmp_path):
    path = write(tmp_path / "log.csv", "t,sensor,x,y,z\n0,gps,1,2,\n1,gps,,,\n2,gps,0,0,0\n")
    log = read_logs([path], {"gps": SENSORS["gps"]})
    np.testing.assert_array_equal(log.values, [[1, 2, NAN], [NAN, NAN, NAN], [0, 0, 0]])
    assert log.warnings == (
        f"{path}: sensor 'gps': 1 row(s) without any field value "
        "(kept; the replay ledgers them as missing)",
    )


def test_per_row_sigma_goes_to_the_field_slot(tmp_path):
    path = write(
        tmp_path / "log.csv",
        "t,sensor,pitch,roll,yaw,sigma_roll,sigma_yaw\n0,ahrs,0,0,0,,0.1\n1,ahrs,0,0,0,0.02,\n",
    )
    log = read_logs([path], SENSORS)
    np.testing.assert_array_equal(log.sigmas, [[NAN, NAN, 0.1], [NAN, 0.02, NAN]])


def test_mapped_file_with_ms_time_and_two_sensors(tmp_path):
    spec = Spec(
        name="dr",
        match="dr_*.csv",
        time_column="stamp_ms",
        time_scale=0.001,
        time_offset_s=100.0,
        columns={"gyro.wz": "yawrate", "enc.v": "speed_kmh"},
        scale={"enc.v": 1 / 3.6},
    )
    path = write(
        tmp_path / "dr_001.csv",
        "stamp_ms,speed_kmh,yawrate,note\n0,36,0.1,a\n10,,0.2,b\n20,,,c\n30,72,,d\n",
    )
    log = read_logs([path], SENSORS, inputs=[spec])
    np.testing.assert_allclose(log.t, [100.0, 100.0, 100.01, 100.03])
    # a row's events come in sorted sensor-name order: enc before gyro
    np.testing.assert_array_equal(log.sensor, [0, 2, 2, 0])
    np.testing.assert_array_equal(log.row_index, [0, 0, 1, 3])
    np.testing.assert_allclose(log.values[:, 0], [10.0, 0.1, 0.2, 20.0])
    assert np.isnan(log.values[:, 1:]).all() and np.isnan(log.sigmas).all()
    assert log.files[0].mapping == "dr" and log.files[0].rows == 4
    assert log.ignored_columns == {str(path): ("note",)}
    assert f"{path}: 1 row(s) without any value mapped by inputs.dr (no events)" in log.warnings
    assert f"{path}: ignored columns: note" in log.warnings


def test_mapped_parquet_and_long_csv_join_in_file_order(tmp_path):
    spec = Spec(name="pos", match="*.pq", time_column="time", columns={"gps.x": "e", "gps.y": "n"})
    mapped = write(tmp_path / "fix.pq", {"time": [5.0, 6.0], "e": [1.0, 2.0], "n": [3.0, 4.0]})
    long = write(tmp_path / "log.csv", "t,sensor,v\n0,enc,1\n")
    log = read_logs([mapped, long], SENSORS, inputs=[spec])
    np.testing.assert_array_equal(log.t, [5.0, 6.0, 0.0])
    np.testing.assert_array_equal(log.file_index, [0, 0, 1])
    np.testing.assert_array_equal(log.values[:2], [[1, 3, NAN], [2, 4, NAN]])
    assert [f.mapping for f in log.files] == ["pos", None]


def twelve_rows_then(bad_row):
    return "t,sensor,v\n" + "".join(f"{i},enc,1\n" for i in range(11)) + bad_row


GOOD = "t,sensor,v\n0,enc,1\n"  # header and one good row (row 1, line 2)
SIG = "t,sensor,v,sigma_v\n"
ROW2 = "row 2 (line 3): column"
KNOWN = "(known: ahrs, compass, enc, gps, gyro, steer)"

BAD_FILES = [
    # (file name, content, text the message must contain after the file path)
    ("log.csv", GOOD + "abc,enc,1\n", f"{ROW2} 't': not a number: 'abc'"),
    ("log.csv", GOOD + "1,enc,1.x\n", f"{ROW2} 'v': not a number: '1.x'"),
    ("log.csv", GOOD + ",enc,1\n", f"{ROW2} 't': time is empty"),
    ("log.csv", GOOD + "\n2,enc,1\n", f"{ROW2} 't': time is empty"),
    ("log.csv", GOOD + "inf,enc,1\n", f"{ROW2} 't': time is not finite (inf)"),
    ("log.csv", GOOD + "nan,enc,1\n", f"{ROW2} 't': time is not finite (nan)"),
    ("log.csv", GOOD + "1,enc,-inf\n", f"{ROW2} 'v': value is not finite (-inf)"),
    (
        "log.csv",
        twelve_rows_then("11,gsp,1\n"),
        f"row 12 (line 13): column 'sensor': unknown sensor 'gsp' {KNOWN}",
    ),
    ("log.csv", "t,sensor,v\n0,,1\n", f"row 1 (line 2): column 'sensor': no sensor name {KNOWN}"),
    (
        "log.csv",
        "t,sensor,v,steer\n0,enc,1,\n1,enc,1,0.2\n",
        f"{ROW2} 'steer': sensor 'enc' has no field 'steer' (its fields: v)",
    ),
    (
        "log.csv",
        "t,sensor,v,sigma_wz\n0,enc,1,0.1\n",
        "row 1 (line 2): column 'sigma_wz': sensor 'enc' has no field 'wz' (its fields: v)",
    ),
    ("log.csv", SIG + "0,enc,1,\n1,enc,1,-0.1\n", f"{ROW2} 'sigma_v': sigma must be > 0, got -0.1"),
    ("log.csv", SIG + "0,enc,1,0\n", "(line 2): column 'sigma_v': sigma must be > 0, got 0.0"),
    (
        "log.csv",
        "t,sensor,v\n12.0,enc,1\n12.5,enc,1\n12.3,enc,1\n",
        "row 3 (line 4): column 't': time goes backwards (12.3 after 12.5); use --sort to sort",
    ),
    ("log.csv", "t,v\n0,1\n", "missing column 'sensor' (columns in file: t, v)"),
    ("log.csv", "time,sensor,v\n", "missing column 't' (columns in file: time, sensor, v)"),
    ("log.csv", "t,sensor,v,v\n0,enc,1,2\n", "column 'v' appears more than once"),
    ("log.csv", GOOD + "0,enc,1,2\n", "cannot read as csv: CSV parse error: Expected 3 columns"),
    ("log.txt", GOOD, "unknown file extension '.txt' (supported: .csv, .parquet, .pq)"),
    ("log.parquet", b"PAR1 not really parquet", "cannot read as parquet"),
    (
        "log.parquet",
        {"t": [0.0, 1.0], "sensor": ["enc", "gsp"], "v": [1.0, 2.0]},
        f"row 2: column 'sensor': unknown sensor 'gsp' {KNOWN}",
    ),
    (
        "log.parquet",
        {"t": [0.0, 1.0], "sensor": ["enc", "enc"], "v": ["1", "x"]},
        "row 2: column 'v': not a number: 'x'",
    ),
    (
        "log.parquet",
        {"t": [0.0, 1.0], "sensor": ["enc", "enc"], "v": [True, False]},
        "column 'v': expected numbers, got type bool",
    ),
    (
        "log.parquet",
        {"t": [0.0], "sensor": [3], "v": [1.0]},
        "column 'sensor': expected text, got type int64",
    ),
    (
        "dr_1.csv",
        "ms,speed\n0,1\n",
        "inputs.dr.time_column: column 'stamp' not found (columns in file: ms, speed)",
    ),
    (
        "dr_2.csv",
        "stamp,spd\n0,1\n",
        "inputs.dr.columns.\"enc.v\": column 'speed' not found (columns in file: stamp, spd)",
    ),
    ("dr_3.csv", "stamp,speed\n0,1\n1,fast\n", f"{ROW2} 'speed': not a number: 'fast'"),
    (
        "dr_4.csv",
        "stamp,speed\n10,1\n5,1\n",
        f"{ROW2} 'stamp': time goes backwards (0.005 after 0.01); use --sort to sort",
    ),
]


@pytest.mark.parametrize("name, content, expected", BAD_FILES)
def test_bad_file_message_names_file_row_and_column(tmp_path, name, content, expected):
    spec = Spec(
        name="dr", match="dr_*", time_column="stamp", time_scale=0.001, columns={"enc.v": "speed"}
    )
    path = write(tmp_path / name, content)
    with pytest.raises(LogFormatError) as info:
        read_logs([path], SENSORS, inputs=[spec])
    message = str(info.value)
    assert message.startswith(f"{path}: ")
    assert expected in message


def test_exact_unknown_sensor_and_backwards_messages(tmp_path):
    path = write(tmp_path / "log.csv", twelve_rows_then("11,gsp,1\n"))
    with pytest.raises(LogFormatError) as info:
        read_logs([path], SENSORS)
    assert str(info.value) == (
        f"{path}: row 12 (line 13): column 'sensor': unknown sensor 'gsp' "
        "(known: ahrs, compass, enc, gps, gyro, steer)"
    )
    path = write(tmp_path / "back.csv", "t,sensor,v\n12.0,enc,1\n12.5,enc,1\n12.3,enc,1\n")
    with pytest.raises(LogFormatError) as info:
        read_logs([path], SENSORS)
    assert str(info.value) == (
        f"{path}: row 3 (line 4): column 't': "
        "time goes backwards (12.3 after 12.5); use --sort to sort"
    )


def test_missing_file_and_repeated_file(tmp_path):
    with pytest.raises(LogFormatError, match="nothere.csv: cannot read: No such file"):
        read_logs([tmp_path / "nothere.csv"], SENSORS)
    path = write(tmp_path / "log.csv", "t,sensor,v\n0,enc,1\n")
    with pytest.raises(LogFormatError, match="log.csv: input file given more than once"):
        read_logs([path, tmp_path / "." / "log.csv"], SENSORS)


def test_mapped_spec_errors(tmp_path):
    path = write(tmp_path / "dr.csv", "stamp,speed\n0,1\n")
    both = [
        Spec(name="a", match="dr*", time_column="stamp", columns={"enc.v": "speed"}),
        Spec(name="b", match="*.csv", time_column="stamp", columns={"enc.v": "speed"}),
    ]
    with pytest.raises(LogFormatError) as info:
        read_logs([path], SENSORS, inputs=both)
    assert str(info.value) == (
        f"{path}: file name matches more than one inputs spec: "
        "inputs.a (match 'dr*'), inputs.b (match '*.csv')"
    )
    unknown = Spec(name="a", match="dr*", time_column="stamp", columns={"odo.v": "speed"})
    with pytest.raises(LogFormatError, match=r"inputs.a.columns.\"odo.v\": unknown sensor 'odo'"):
        read_logs([path], SENSORS, inputs=[unknown])


def test_first_bad_cell_is_found_in_a_long_column(tmp_path):
    rows = [f"{i},enc,{i * 0.5}\n" for i in range(5000)]
    rows[4321] = "4321,enc,1..5\n"
    path = write(tmp_path / "log.csv", "t,sensor,v\n" + "".join(rows))
    with pytest.raises(LogFormatError) as info:
        read_logs([path], SENSORS)
    assert str(info.value) == f"{path}: row 4322 (line 4323): column 'v': not a number: '1..5'"


def test_sort_reorders_stably_and_counts(tmp_path):
    content = "t,sensor,v\n0,enc,0\n2,enc,2\n1,enc,1\n2,enc,3\n1.5,enc,4\n"
    path = write(tmp_path / "log.csv", content)
    log = read_logs([path], SENSORS, sort=True)
    np.testing.assert_array_equal(log.t, [0, 1, 1.5, 2, 2])
    np.testing.assert_array_equal(log.row_index, [0, 2, 4, 1, 3])
    np.testing.assert_array_equal(log.values[:, 0], [0, 1, 4, 2, 3])
    assert log.n_sorted_moved == 4
    assert f"{path}: sorted by time; 4 row(s) moved" in log.warnings


def test_sort_keeps_a_mapped_rows_events_together(tmp_path):
    columns = {"enc.v": "speed", "gyro.wz": "rate"}
    spec = Spec(name="dr", match="dr*", time_column="ms", time_scale=0.001, columns=columns)
    path = write(tmp_path / "dr.csv", "ms,speed,rate\n20,2,0.2\n10,1,0.1\n30,3,\n")
    log = read_logs([path], SENSORS, inputs=[spec], sort=True)
    np.testing.assert_allclose(log.t, [0.01, 0.01, 0.02, 0.02, 0.03])
    np.testing.assert_array_equal(log.row_index, [1, 1, 0, 0, 2])
    np.testing.assert_array_equal(log.sensor, [0, 2, 0, 2, 0])
    np.testing.assert_array_equal(log.values[:, 0], [1, 0.1, 2, 0.2, 3])
    assert log.n_sorted_moved == 2


def test_duplicates_flagged_and_counted_per_file(tmp_path):
    rows = ["0,enc,1,", "0,enc,1,", "0,enc,1,0.1", "1,enc,2,", "0.5,enc,1,", "1,enc,2,", "1,enc,2,"]
    content = "t,sensor,v,sigma_v\n" + "".join(row + "\n" for row in rows)
    first = write(tmp_path / "a.csv", content)
    second = write(tmp_path / "b.csv", "t,sensor,v\n0,enc,1\n")
    log = read_logs([first, second], SENSORS, sort=True)
    # sorted: 0 0 0 0.5 1 1 1; b.csv's row repeats a.csv's first (overlapping split logs)
    expected = [False, True, False, False, False, True, True, True]
    np.testing.assert_array_equal(log.duplicate, expected)
    assert log.n_duplicates == 4
    assert log.warnings == (
        f"{first}: sorted by time; 2 row(s) moved",
        f"{first}: 3 exact duplicate row(s) (kept; the replay ledgers them as duplicate)",
        f"{second}: 1 row(s) exactly repeat rows of an earlier input file (kept; the replay ledgers them as duplicate)",
        *(f"sensor {name!r}: no rows in any input file" for name in log.silent_sensors))
    # the earlier file's row is the one kept, whichever the order of the rows' times
    swapped = read_logs([second, first], SENSORS, sort=True)
    np.testing.assert_array_equal(swapped.duplicate, [False, True, True, False, False, False, True, True])


def test_a_reading_with_another_value_or_sigma_in_another_file_is_not_a_duplicate(tmp_path):
    first = write(tmp_path / "a.csv", "t,sensor,v,sigma_v\n0,enc,1,\n1,enc,2,0.1\n")
    second = write(tmp_path / "b.csv", "t,sensor,v,sigma_v\n0,enc,1.5,\n1,enc,2,0.2\n2,enc,3,\n")
    log = read_logs([first, second], SENSORS)
    assert not log.duplicate.any() and log.n_duplicates == 0


def test_silent_sensors_empty_files_and_ignored_columns(tmp_path):
    header_only = write(tmp_path / "h.csv", "t,sensor,v\n")
    zero_bytes = write(tmp_path / "z.csv", "")
    extra = write(tmp_path / "e.csv", "t,sensor,wz,speed,comment\n0,gyro,0.1,3,x\n")
    log = read_logs([header_only, zero_bytes, extra], SENSORS)
    assert log.silent_sensors == ("enc", "steer", "ahrs", "gps", "compass")
    assert [f.rows for f in log.files] == [0, 0, 1]
    assert log.ignored_columns == {str(extra): ("speed", "comment")}
    assert log.warnings == (
        f"{header_only}: no data rows",
        f"{zero_bytes}: empty file",
        f"{extra}: ignored columns: speed, comment",
        *(f"sensor {name!r}: no rows in any input file" for name in log.silent_sensors),
    )
    np.testing.assert_array_equal(log.file_index, [2])


def test_sha256_is_of_the_file_bytes(tmp_path):
    path = write(tmp_path / "log.csv", LONG_CSV)
    expected = hashlib.sha256(LONG_CSV.encode()).hexdigest()
    assert file_sha256(path) == expected
    assert read_logs([path], SENSORS).files[0].sha256 == expected
