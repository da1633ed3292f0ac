"""Write run folders (tables and documents) atomically and byte-reproducibly; read tables back.

A run folder holds one file per table (``<name>.parquet`` or ``<name>.csv``) and one per
document (JSON or text). It is assembled in a hidden sibling folder and renamed into place,
so a failure never leaves a partial folder. Identical inputs give identical bytes: tables are
written by pyarrow with fixed options and no pandas metadata, JSON with a fixed layout.
"""

import glob
import json
import math
import os
import shutil
import tempfile
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from kalnav_cli.coded import Coded
from kalnav_cli.errors import LogFormatError, OutputError
from kalnav_cli.io.tables import file_format

#: File extension of each output table format.
TABLE_EXTENSIONS = {"parquet": ".parquet", "csv": ".csv"}

#: Fixed Parquet writer options (the encodings are chosen per table, :func:`_encodings`).
#: LZ4 (Parquet's LZ4_RAW codec; pyarrow's "lz4"), not zstd level 1: the 1-hour bench replay's
#: three tables took 0.75 s of CPU time to write against 1.15 s (best of 3), for 158 MB against
#: 152 MB; a replay's writer threads share the machine with its loop. No Arrow schema is stored:
#: text columns are handed to the writer dictionary-encoded (codes and labels,
#: :func:`_arrow_column`), and readers are to see them as the strings Parquet's own schema says
#: they are, not as Arrow dictionaries.
PARQUET_OPTIONS = {
    "version": "2.6",
    "compression": "lz4",
    "row_group_size": 1 << 20,
    "data_page_version": "1.0",
    "write_statistics": True,
    "store_schema": False,
}


def write_run(out_dir, tables: dict, documents: dict, fmt="parquet", force=False, input_paths=()):
    """Write a run folder atomically.

    Parameters
    ----------
    out_dir : str or Path
        The folder to create (its parents are created as needed).
    tables : dict
        Table name -> dict column name -> 1-D numpy array (float, int, bool), list/array of
        str, or :class:`Coded` text; written as ``<name>.parquet`` or ``<name>.csv``.
    documents : dict
        File name -> dict (written as JSON: indent 2, keys in the given order, NaN/inf as
        null, trailing newline), str (written as UTF-8 text, unchanged) or bytes (as they are).
    fmt : str
        ``"parquet"`` or ``"csv"``, for every table.
    force : bool
        Replace an existing non-empty folder (removed only once the new one is in place).
    input_paths : sequence of str or Path
        Input files; writing is refused when one of them is ``out_dir`` or inside it.

    Returns
    -------
    Path
        ``out_dir``.

    Raises
    ------
    OutputError
        Existing non-empty folder without ``force``, ``out_dir`` is a file or holds an input,
        a bad table/document name or column, or a write failure (nothing is left behind).
    """
    _check_names(tables, documents, _extension(fmt))
    with RunWriter(out_dir, fmt, force, input_paths) as run:
        for name, columns in tables.items():
            run.write_table(name, columns)
        return run.finish(documents)


class RunWriter:
    """A run folder written piece by piece, put in place atomically by :meth:`finish`.

    Use as a context manager: tables (whole through :meth:`write_table`, or chunk by chunk
    through :meth:`append`) go into a hidden staging folder beside ``out_dir``; :meth:`finish`
    adds the documents and renames the folder into place. Leaving the block without finishing
    (an error) removes the staging folder, so a failure never leaves a partial run folder.
    Raises :class:`OutputError` as :func:`write_run` does.

    Appended chunks are encoded and written in the background while the caller goes on (the
    replay loop runs without the GIL): one thread per table, which writes that table's chunks in
    the order given, so the files are the same whatever the threads' timing, and the tables are
    encoded side by side (pyarrow releases the GIL: the 1-hour bench replay's three CSV tables
    took 2.7 s written by three threads against 4.6 s one after the other). At most
    :attr:`MAX_PENDING` chunks wait at a time.
    """

    MAX_PENDING = 3

    def __init__(self, out_dir, fmt="parquet", force=False, input_paths=()):
        self.out_dir = Path(out_dir)
        self.fmt = fmt
        self.extension = _extension(fmt)
        check_output_folder(self.out_dir, force, input_paths)
        self.target = self.out_dir.resolve()
        self.open_tables = {}
        self.staging = None
        self.workers = {}
        self.pending = deque()

    def __enter__(self):
        try:
            self.target.parent.mkdir(parents=True, exist_ok=True)
            remove_stale_staging(self.target)
            self.staging = Path(tempfile.mkdtemp(prefix=f".{self.target.name}.tmp-{os.getpid()}-",
                                                 dir=self.target.parent))
            # mkdtemp makes the folder private (0700); a run folder gets the usual umask permissions
            self.staging.chmod(0o777 & ~_current_umask())
        except OSError as exc:
            raise OutputError(f"{self.out_dir}: cannot create: {exc}") from None
        return self

    def __exit__(self, exc_type, exc, traceback):
        for worker in self.workers.values():
            worker.shutdown(wait=True, cancel_futures=True)
        for table in self.open_tables.values():
            table.close()
        if self.staging is not None and self.staging.exists():
            shutil.rmtree(self.staging, ignore_errors=True)
        if isinstance(exc, OSError):
            raise OutputError(f"{self.out_dir}: cannot write: {exc}") from None
        return False

    def append(self, name: str, columns: dict):
        """Add rows to table ``name`` (opened on first use; columns as for :func:`write_table`,
        the first chunk fixing names and types). The columns are copied: the caller may reuse
        its arrays at once."""
        if name not in self.open_tables:
            self.open_tables[name] = TableWriter(self.staging / f"{name}{self.extension}", self.fmt)
            self.workers[name] = ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"kalnav-writer-{name}")
        copied = {key: _copy_column(column) for key, column in columns.items()}
        self.pending.append(self.workers[name].submit(self.open_tables[name].append, copied))
        while len(self.pending) > self.MAX_PENDING:
            self.pending.popleft().result()

    def write_table(self, name: str, columns: dict):
        """Write a whole table at once (:func:`write_table`)."""
        write_table(self.staging / f"{name}{self.extension}", columns, self.fmt)

    def finish(self, documents: dict) -> Path:
        """Wait for the appended chunks, close the tables, write the documents and rename the
        folder into place."""
        _check_names({}, documents, self.extension)
        try:
            while self.pending:
                self.pending.popleft().result()
            for table in self.open_tables.values():
                table.close()
            for name, document in documents.items():
                (self.staging / name).write_bytes(_document_bytes(name, document))
            _swap_in(self.staging, self.target)
        except OSError as exc:
            raise OutputError(f"{self.out_dir}: cannot write: {exc}") from None
        return self.out_dir


def _copy_column(column):
    if isinstance(column, Coded):
        return Coded(column.codes.copy(), column.labels)
    if isinstance(column, np.ndarray):
        return column.copy()
    return column


class TableWriter:
    """One output table written in chunks: each :meth:`append` adds rows (a Parquet row group,
    or CSV lines after one header). The columns of the first chunk fix the schema."""

    def __init__(self, path: Path, fmt: str):
        self.path, self.fmt = path, fmt
        self.writer = None
        self.schema = None

    def append(self, columns: dict):
        """Add rows; ``columns`` as for :func:`write_table`, with the first chunk's names and types."""
        table = _arrow_table(self.path, columns)
        if self.writer is None:
            self.schema = table.schema
            if self.fmt == "csv":
                self.writer = pacsv.CSVWriter(str(self.path), table.schema)
            else:
                options = {k: v for k, v in PARQUET_OPTIONS.items() if k != "row_group_size"}
                self.writer = pq.ParquetWriter(str(self.path), table.schema, **_encodings(table.schema), **options)
        elif table.schema != self.schema:
            raise OutputError(f"{self.path}: a chunk's columns differ from the first chunk's")
        if self.fmt == "csv":
            self.writer.write_table(table)
        else:
            self.writer.write_table(table, row_group_size=PARQUET_OPTIONS["row_group_size"])

    def close(self):
        """Finish the file (idempotent)."""
        if self.writer is not None:
            self.writer.close()
            self.writer = None


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _extension(fmt: str) -> str:
    if fmt not in TABLE_EXTENSIONS:
        supported = ", ".join(TABLE_EXTENSIONS)
        raise OutputError(f"unknown table format {fmt!r} (supported: {supported})")
    return TABLE_EXTENSIONS[fmt]


def write_text_atomically(path: Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to the file ``path`` in one step: into a staging file beside it,
    created with the umask's permissions, then renamed over ``path``, so that a reader never sees
    it half-written. Missing parent folders are made. Returns ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    staging = path.parent / f".{path.name}.{os.getpid()}.tmp"
    try:
        with os.fdopen(os.open(staging, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666), "w", encoding="utf-8") as out:
            out.write(text)
        os.replace(staging, path)
    except BaseException as error:  # an interrupt too leaves no staging file
        staging.unlink(missing_ok=True)
        if isinstance(error, OSError):
            raise OutputError(f"{path}: cannot write: {error.strerror or error}") from None
        raise
    return path


def check_output_folder(out_dir, force: bool = False, input_paths=()):
    """Raise :class:`OutputError` if :func:`write_run` would refuse ``out_dir``: it holds an
    input, is a file, or is a non-empty folder and ``force`` is not set."""
    out_dir = Path(out_dir)
    target = out_dir.resolve()
    for input_path in input_paths:
        # where the input's directory entry lives (a symbolic link inside the folder is an input
        # there too), and what it points to
        entry = Path(input_path).absolute()
        for source in (entry.parent.resolve() / entry.name, entry.resolve()):
            if source == target or target in source.parents:
                raise OutputError(
                    f"{out_dir}: holds the input {input_path}; refusing to write over inputs"
                )
    if out_dir.exists() and not out_dir.is_dir():
        raise OutputError(f"{out_dir}: exists and is not a folder")
    if out_dir.is_dir() and not force and any(out_dir.iterdir()):
        raise OutputError(f"{out_dir}: folder exists and is not empty (use --force to replace it)")


def _check_names(tables: dict, documents: dict, extension: str):
    """Every output file name must be a plain name, used once."""
    names = [f"{name}{extension}" for name in tables] + list(documents)
    for i, name in enumerate(names):
        if not name or Path(name).name != name or name in (".", ".."):
            raise OutputError(f"output file name {name!r} is not a plain file name")
        if name in names[:i]:
            raise OutputError(f"output file name {name!r} is used twice")


def remove_stale_staging(target: Path):
    """Remove the staging folders of ``target`` (``.NAME.tmp-PID-*`` beside it) that a process
    no longer running left behind: killed outright (SIGKILL, a power cut), a writer cannot
    clean up. Those of running processes, a concurrent write, are left alone."""
    for entry in sorted(target.parent.glob(f".{glob.escape(target.name)}.tmp-*")):
        pid = entry.name[len(target.name) + 6:].partition("-")[0]
        if entry.is_dir() and not entry.is_symlink() and pid.isdigit() and not _running(int(pid)):
            shutil.rmtree(entry, ignore_errors=True)


def _running(pid: int) -> bool:
    """Whether a process ``pid`` exists (another user's counts)."""
    try:
        os.kill(pid, 0)  # signal 0: nothing sent, only the checks made
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def _swap_in(staging: Path, target: Path):
    """Rename ``staging`` to ``target``; an existing ``target`` is removed only afterwards."""
    if not target.exists():
        os.rename(staging, target)
        return
    old = staging.with_name(staging.name.replace(".tmp-", ".old-", 1))
    os.rename(target, old)
    try:
        os.rename(staging, target)
    except OSError:
        os.rename(old, target)
        raise
    shutil.rmtree(old)


def _document_bytes(name: str, document) -> bytes:
    """Bytes as they are, UTF-8 bytes of a text document, or of a dict as JSON (indent 2, NaN/inf -> null)."""
    if isinstance(document, bytes):
        return document
    if isinstance(document, str):
        return document.encode("utf-8")
    if not isinstance(document, dict):
        kind = type(document).__name__
        raise OutputError(f"document {name!r}: expected a dict, str or bytes, got {kind}")
    try:
        text = json.dumps(_jsonable(document), indent=2, ensure_ascii=False, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise OutputError(f"document {name!r}: cannot write as JSON: {exc}") from None
    return (text + "\n").encode("utf-8")


def _jsonable(value):
    """``value`` with numpy scalars/arrays as Python values and non-finite floats as None."""
    if isinstance(value, dict):
        return {key: _jsonable(item) for key, item in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_jsonable(item) for item in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_table(path, columns: dict, fmt: str):
    """Write one table as Parquet or CSV.

    Parameters
    ----------
    path : str or Path
        The file to write.
    columns : dict
        Column name -> 1-D numpy array (float, int, bool) or list/array of str, all of one
        length; the dict order is the column order.
    fmt : str
        ``"parquet"`` (LZ4, fixed options, dictionary encoding for text columns, byte stream split
        for floats: :func:`_encodings`) or
        ``"csv"`` (header row, floats in shortest round-trip form, NaN as ``nan``).

    Raises
    ------
    OutputError
        Unknown format, a column of unsupported type or shape, or unequal column lengths.
    """
    _extension(fmt)
    table = _arrow_table(path, columns)
    if fmt == "csv":
        pacsv.write_csv(table, str(path))
        return
    pq.write_table(table, str(path), **_encodings(table.schema), **PARQUET_OPTIONS)


def _encodings(schema) -> dict:
    """The Parquet encodings of a table's columns: dictionary encoding for text, byte stream
    split for floats (their bytes regrouped by significance, which compress better and
    faster: the 1-hour bench replay's tables with LZ4, 197 -> 158 MB and 0.83 -> 0.73 s of CPU
    time to write; with zstd, 177 -> 153 MB, 0.82 -> 0.71 s and read twice as fast)."""
    return {"use_dictionary": [field.name for field in schema if _is_text_or_coded(field.type)],
            "use_byte_stream_split": [field.name for field in schema if pa.types.is_floating(field.type)]}


def _is_text_or_coded(kind: pa.DataType) -> bool:
    """A text column: strings, or strings dictionary-encoded (a Coded column)."""
    return pa.types.is_string(kind) or (pa.types.is_dictionary(kind) and pa.types.is_string(kind.value_type))


def _arrow_table(path, columns: dict) -> pa.Table:
    """The columns as one pyarrow table (every column of one length)."""
    arrays = {name: _arrow_column(path, name, values) for name, values in columns.items()}
    lengths = {name: len(array) for name, array in arrays.items()}
    if len(set(lengths.values())) > 1:
        listed = ", ".join(f"{name}: {length}" for name, length in lengths.items())
        raise OutputError(f"{path}: columns differ in length ({listed})")
    return pa.table(arrays)


def _arrow_column(path, name: str, values) -> pa.Array:
    """One output column as a pyarrow array (numbers and bools as they are, text as string)."""
    where = f"{path}: column {name!r}"
    if isinstance(values, Coded):
        # kept dictionary-encoded: the Parquet writer stores codes and labels as they are (the
        # 1-hour bench replay's residuals: 0.51-0.67 -> 0.37-0.41 s of CPU time), the CSV writer
        # writes the labels
        labels = pa.array(list(values.labels), type=pa.string())
        return pa.DictionaryArray.from_arrays(pa.array(values.codes, type=pa.int32()), labels)
    if isinstance(values, np.ndarray) and values.dtype.kind in "fiub":
        if values.ndim != 1:
            raise OutputError(f"{where}: expected a 1-D array, got shape {values.shape}")
        return pa.array(values)
    if isinstance(values, (list, tuple, np.ndarray)):
        try:
            return pa.array(values, type=pa.string())
        except (pa.ArrowInvalid, pa.ArrowTypeError):
            pass
    kind = values.dtype if isinstance(values, np.ndarray) else type(values).__name__
    raise OutputError(f"{where}: unsupported column type {kind} (expected numbers, bools or str)")


def read_table(path):
    """Read an output table (``.parquet``/``.pq`` or ``.csv`` by extension) as a DataFrame.

    CSV cells are typed by inference: an empty cell is null, ``nan`` is NaN.

    Raises
    ------
    LogFormatError
        Unknown extension, or a file that cannot be read.
    """
    path = Path(path)
    fmt = file_format(path)
    try:
        if fmt == "parquet":
            table = pq.read_table(path)
        else:
            table = pacsv.read_csv(path, convert_options=pacsv.ConvertOptions(null_values=[""]))
    except (pa.ArrowException, OSError) as exc:
        raise LogFormatError(f"{path}: cannot read: {exc}") from None
    return table.to_pandas()
