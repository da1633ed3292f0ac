"""Tests of kalnav_cli.io.writers: run folders, table round trips, determinism, refusals."""

import os
import subprocess
import sys

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from kalnav_cli.coded import Coded
from kalnav_cli.errors import OutputError
from kalnav_cli.io.writers import RunWriter, read_table, write_run, write_table


def columns():
    return {
        "t": np.array([0.0, 0.1, 1 / 3, 1e9 + 0.125]),
        "x": np.array([1.5, np.nan, -0.0, 2.0e-12]),
        "n": np.array([0, 1, -2, 2**40], dtype=np.int64),
        "ok": np.array([True, False, True, True]),
        "sensor": ["gps", "enc, front", 'say "hi"', "yaw°"],
    }


def expected_frame():
    data = columns()
    return pd.DataFrame({**data, "sensor": pd.array(data["sensor"], dtype="str")})


@pytest.mark.parametrize("fmt", ["parquet", "csv"])
def test_table_written_and_read_back_equal(tmp_path, fmt):
    path = tmp_path / f"track.{fmt}"
    write_table(path, columns(), fmt)
    frame = read_table(path)
    assert list(frame.columns) == ["t", "x", "n", "ok", "sensor"]
    assert frame["n"].dtype == np.int64 and frame["ok"].dtype == bool
    pd.testing.assert_frame_equal(frame, expected_frame(), check_exact=True, check_dtype=False)
    assert np.signbit(frame["x"][2]) and np.isnan(frame["x"][1])


@pytest.mark.parametrize("fmt", ["parquet", "csv"])
def test_coded_columns_are_written_as_their_text(tmp_path, fmt):
    # handed to pyarrow as dictionaries (codes and labels), read back as plain strings
    text = columns()["sensor"]
    coded = Coded(np.array([3, 0, 1, 0]), tuple(text))
    path = tmp_path / f"coded.{fmt}"
    write_table(path, {"t": columns()["t"], "sensor": coded}, fmt)
    frame = read_table(path)
    assert list(frame["sensor"]) == [text[3], text[0], text[1], text[0]]
    if fmt == "parquet":
        field = pq.read_schema(path).field("sensor")
        assert field.type == pa.string()
        with RunWriter(tmp_path / "run", fmt) as run:
            run.append("residuals", {"t": columns()["t"], "sensor": coded})
            out = run.finish({})
        assert pq.read_table(out / "residuals.parquet").equals(pq.read_table(path))


def test_parquet_has_no_pandas_metadata_and_fixed_encoding(tmp_path):
    path = tmp_path / "track.parquet"
    write_table(path, columns(), "parquet")
    schema_metadata = pq.read_schema(path).metadata or {}
    assert b"pandas" not in schema_metadata
    meta = pq.ParquetFile(path).metadata
    assert meta.row_group(0).column(0).compression == "LZ4"  # the LZ4_RAW codec (pyarrow names it LZ4)
    chunks = [meta.row_group(0).column(i) for i in range(meta.num_columns)]
    encodings = {chunk.path_in_schema: chunk.encodings for chunk in chunks}
    assert "RLE_DICTIONARY" in encodings["sensor"] and "RLE_DICTIONARY" not in encodings["t"]
    # floats byte stream split, integers and booleans not
    assert "BYTE_STREAM_SPLIT" in encodings["t"] and "BYTE_STREAM_SPLIT" in encodings["x"]
    assert not any("BYTE_STREAM_SPLIT" in encodings[name] for name in ("n", "ok", "sensor"))


def test_chunked_parquet_tables_have_the_same_encodings(tmp_path):
    with RunWriter(tmp_path / "run", "parquet") as run:
        run.append("states", columns())
        run.append("states", columns())
        out = run.finish({})
    meta = pq.ParquetFile(out / "states.parquet").metadata
    encodings = {meta.row_group(0).column(i).path_in_schema: meta.row_group(0).column(i).encodings
                 for i in range(meta.num_columns)}
    assert "BYTE_STREAM_SPLIT" in encodings["x"] and "RLE_DICTIONARY" in encodings["sensor"]
    assert read_table(out / "states.parquet")["x"].size == 2 * len(columns()["x"])


@pytest.mark.parametrize("fmt", ["parquet", "csv"])
def test_chunks_of_tables_written_side_by_side_keep_each_tables_order(tmp_path, fmt, monkeypatch):
    """Each table's chunks are written by its own thread, in the order given: with one table's
    writer held back, every file still equals its chunks joined and written at once."""
    import threading
    import time

    from kalnav_cli.io import writers

    original = writers.TableWriter.append
    seen = []

    def slow_states(self, chunk):
        if self.path.stem == "states":
            time.sleep(0.01)
        seen.append(threading.current_thread().name)
        original(self, chunk)

    monkeypatch.setattr(writers.TableWriter, "append", slow_states)
    chunks = {name: [{"t": np.arange(k, k + 5, dtype=float) + offset, "k": np.full(5, k, dtype=np.int64)}
                     for k in range(8)] for offset, name in enumerate(("states", "covariance", "residuals"))}
    with RunWriter(tmp_path / "run", fmt) as run:
        for k in range(8):
            for name in chunks:
                run.append(name, chunks[name][k])
        out = run.finish({})
    for name, parts in chunks.items():
        whole = tmp_path / f"whole_{name}.{fmt}"
        write_table(whole, {key: np.concatenate([part[key] for part in parts]) for key in ("t", "k")}, fmt)
        written = read_table(out / f"{name}.{fmt}")
        assert np.array_equal(written["k"], np.repeat(np.arange(8), 5))
        pd.testing.assert_frame_equal(written, read_table(whole), check_exact=True)
        if fmt == "csv":  # a Parquet file's row groups differ from one written at once; its rows do not
            assert (out / f"{name}.{fmt}").read_bytes() == whole.read_bytes()
    assert {name.rsplit("_", 1)[0] for name in seen} == {f"kalnav-writer-{name}" for name in chunks}


@pytest.mark.parametrize("fmt", ["parquet", "csv"])
def test_reruns_are_byte_identical(tmp_path, fmt):
    documents = {"summary.json": {"b": 1, "a": [np.float64(0.5), np.nan]}, "c.toml": "[filter]\n"}
    first = write_run(tmp_path / "one", {"states": columns()}, documents, fmt=fmt)
    second = write_run(tmp_path / "two", {"states": columns()}, documents, fmt=fmt)
    names = sorted(p.name for p in first.iterdir())
    assert names == sorted(["c.toml", "summary.json", f"states.{fmt}"])
    assert names == sorted(p.name for p in second.iterdir())
    for name in names:
        assert (first / name).read_bytes() == (second / name).read_bytes()


def test_documents_json_layout_and_text(tmp_path):
    inner = {"nan": np.nan, "inf": -np.inf, "n": np.int64(3), "v": np.array([1.0, 2.5])}
    document = {"z": 1, "a": inner, "ok": True}
    out = write_run(tmp_path / "run", {}, {"summary.json": document, "notes.txt": "héllo\nworld"})
    assert (out / "summary.json").read_text() == (
        '{\n  "z": 1,\n  "a": {\n    "nan": null,\n    "inf": null,\n    "n": 3,\n    "v": [\n'
        '      1.0,\n      2.5\n    ]\n  },\n  "ok": true\n}\n'
    )
    assert (out / "notes.txt").read_bytes() == "héllo\nworld".encode()


def test_non_empty_folder_refused_and_force_replaces(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "old.txt").write_text("old")
    with pytest.raises(OutputError) as info:
        write_run(out, {}, {"new.txt": "new"})
    assert str(info.value) == f"{out}: folder exists and is not empty (use --force to replace it)"
    assert (out / "old.txt").read_text() == "old"
    write_run(out, {}, {"new.txt": "new"}, force=True)
    assert sorted(p.name for p in out.iterdir()) == ["new.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_empty_existing_folder_is_used_without_force(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    write_run(out, {}, {"a.txt": "a"})
    assert (out / "a.txt").read_text() == "a"


def test_out_dir_that_is_a_file_is_refused(tmp_path):
    out = tmp_path / "run"
    out.write_text("x")
    with pytest.raises(OutputError, match="run: exists and is not a folder"):
        write_run(out, {}, {"a.txt": "a"}, force=True)
    assert out.read_text() == "x"


def test_input_inside_or_equal_to_out_dir_refused_even_with_force(tmp_path):
    out = tmp_path / "run"
    (out / "logs").mkdir(parents=True)
    log = out / "logs" / "log.csv"
    log.write_text("t,sensor\n")
    for inputs in ([log], [out]):
        with pytest.raises(OutputError) as info:
            write_run(out, {}, {"a.txt": "a"}, force=True, input_paths=inputs)
        expected = f"{out}: holds the input {inputs[0]}; refusing to write over inputs"
        assert str(info.value) == expected
    assert log.read_text() == "t,sensor\n"
    # a symbolic link in the folder to a log elsewhere is an input there too
    elsewhere = tmp_path / "elsewhere.csv"
    elsewhere.write_text("t,sensor\n")
    link = out / "link.csv"
    link.symlink_to(elsewhere)
    with pytest.raises(OutputError, match=f"holds the input {link}; refusing"):
        write_run(out, {}, {"a.txt": "a"}, force=True, input_paths=[link])
    assert link.is_symlink() and log.is_file()


def test_failure_part_way_leaves_no_partial_folder(tmp_path):
    bad = {"states": columns(), "residuals": {"z": np.array([1 + 2j])}}
    message = r"residuals.parquet: column 'z': unsupported column type complex128"
    with pytest.raises(OutputError, match=message):
        write_run(tmp_path / "run", bad, {"a.txt": "a"})
    assert list(tmp_path.iterdir()) == []
    # with force over an existing folder, the old contents survive the failure
    out = tmp_path / "run"
    out.mkdir()
    (out / "old.txt").write_text("old")
    with pytest.raises(OutputError, match="document 'bad.json': cannot write as JSON"):
        write_run(out, {"states": columns()}, {"bad.json": {"p": object()}}, force=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]
    assert sorted(p.name for p in out.iterdir()) == ["old.txt"]


def test_staging_folders_left_by_dead_processes_are_removed_by_the_next_write(tmp_path):
    done = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True,
                          check=True)
    dead = int(done.stdout)  # a process that has ended
    stale = tmp_path / f".run.tmp-{dead}-abc"
    live = tmp_path / f".run.tmp-{os.getpid()}-def"  # a concurrent write of this process: kept
    other = tmp_path / f".run2.tmp-{dead}-ghi"  # another target's: kept
    for folder in (stale, live, other):
        folder.mkdir()
        (folder / "states.parquet").write_text("partial")
    write_run(tmp_path / "run", {"states": columns()}, {})
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([live.name, other.name, "run"])


@pytest.mark.parametrize(
    "tables, documents, fmt, message",
    [
        ({}, {}, "xlsx", "unknown table format 'xlsx' (supported: parquet, csv)"),
        ({}, {"../x.txt": "x"}, "csv", "output file name '../x.txt' is not a plain file name"),
        ({"states": {}}, {"states.csv": "x"}, "csv", "output file name 'states.csv' is used twice"),
        ({"s": {"a": np.zeros(2), "b": np.zeros(3)}}, {}, "csv", "s.csv: columns differ in length"),
        ({"s": {"a": np.zeros((2, 2))}}, {}, "csv", "column 'a': expected a 1-D array, got shape"),
        ({"s": {"a": [1.0, 2.0]}}, {}, "csv", "s.csv: column 'a': unsupported column type list"),
    ],
)
def test_bad_requests_refused_without_leaving_files(tmp_path, tables, documents, fmt, message):
    with pytest.raises(OutputError) as info:
        write_run(tmp_path / "run", tables, documents, fmt=fmt)
    assert message in str(info.value)
    assert list(tmp_path.iterdir()) == []
