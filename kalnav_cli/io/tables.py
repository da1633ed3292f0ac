"""Low-level access to input files: format by extension, bytes and hash, typed columns.

Everything here works on :mod:`pyarrow` tables. Cells are read as text (CSV) or in their stored
type (Parquet) and converted by one rule, so a value means the same in both formats: an empty
cell or the text ``nan`` is absent (NaN), a number is a number, anything else is an error that
names the file, the row and the column.
"""

import ctypes
import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from kalnav_cli.errors import LogFormatError

# Arrow allocates from the C library's heap, as NumPy does, so that memory an input table frees
# is reused by the arrays made from it (Arrow's own pool keeps it: a 10-hour log then peaked
# about 200 MB higher).
pa.set_memory_pool(pa.system_memory_pool())

# The C library's ``malloc_trim`` where there is one (glibc), else None.
_MALLOC_TRIM = getattr(ctypes.CDLL(None), "malloc_trim", None)


def return_freed_memory() -> None:
    """Give the C heap's free pages back to the system (glibc ``malloc_trim(0)``; nothing
    where the C library has no such call).

    Called at the end of a replay's phases. glibc keeps freed blocks below its mmap threshold,
    which rises to 32 MiB once large arrays have been freed, in the process: after reading a
    10-hour log about 490 MiB of it stayed resident, and the run peaked at 2.2 GiB instead of
    1.8 GiB.
    """
    if _MALLOC_TRIM is not None:
        _MALLOC_TRIM(0)

#: Input format of each supported file extension (compared in lower case).
FORMATS = {".csv": "csv", ".parquet": "parquet", ".pq": "parquet"}

_HASH_CHUNK_BYTES = 1 << 20


@dataclass(frozen=True)
class Where:
    """Builds message prefixes that name a file, a data row and a column.

    Attributes
    ----------
    path : str
        The file as the user gave it; every message starts with it.
    csv : bool
        True for CSV files, whose messages also give the line number (header = line 1).
    """

    path: str
    csv: bool

    def row(self, row: int) -> str:
        """Prefix for 0-based data row ``row``: ``'log.csv: row 12 (line 13)'``."""
        text = f"{self.path}: row {row + 1}"
        # line 1 holds the header, so 1-based data row N sits on line N + 1
        return f"{text} (line {row + 2})" if self.csv else text

    def cell(self, row: int, column: str) -> str:
        """Prefix for one cell: ``'log.csv: row 12 (line 13): column 'sensor''``."""
        return f"{self.row(row)}: column {column!r}"


def file_sha256(path) -> str:
    """Hex SHA-256 of a file's bytes, read in 1 MiB chunks.

    Raises
    ------
    LogFormatError
        If the file cannot be read.
    """
    digest = hashlib.sha256()
    try:
        with open(path, "rb") as stream:
            for chunk in iter(lambda: stream.read(_HASH_CHUNK_BYTES), b""):
                digest.update(chunk)
    except OSError as exc:
        raise LogFormatError(f"{path}: cannot read: {exc.strerror or exc}") from None
    return digest.hexdigest()


def file_format(path: Path) -> str:
    """``"csv"`` or ``"parquet"`` from the file extension; LogFormatError for any other."""
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise LogFormatError(
            f"{path}: unknown file extension {path.suffix!r} (supported: {', '.join(FORMATS)})"
        )
    return FORMATS[suffix]


def load_table(path: Path) -> tuple:
    """Read one input file.

    The bytes are read once, hashed and parsed, so the hash is that of the data used.

    Returns
    -------
    table : pyarrow.Table
        CSV: every column as nullable text (empty cell = null). Parquet: the stored types.
        A zero-byte CSV file gives a table without columns.
    fmt : str
        ``"csv"`` or ``"parquet"``.
    sha256 : str
        Hex SHA-256 of the file's bytes.

    Raises
    ------
    LogFormatError
        Unknown extension, unreadable or corrupt file, or a column name used twice.
    """
    fmt = file_format(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise LogFormatError(f"{path}: cannot read: {exc.strerror or exc}") from None
    try:
        table = _parse_csv(data) if fmt == "csv" else pq.read_table(pa.BufferReader(data))
    except (pa.ArrowException, OSError) as exc:
        raise LogFormatError(f"{path}: cannot read as {fmt}: {exc}") from None
    names = table.column_names
    repeated = [name for i, name in enumerate(names) if name in names[:i]]
    if repeated:
        raise LogFormatError(f"{path}: column {repeated[0]!r} appears more than once")
    return table, fmt, hashlib.sha256(data).hexdigest()


def _parse_csv(data: bytes) -> pa.Table:
    """Parse CSV bytes with every column as nullable text.

    Empty lines are not skipped: they become rows of empty cells, so data row N stays on
    line N + 1 and the row and line numbers in messages are exact.
    """
    if not data:
        return pa.table({})
    header_end = data.find(b"\n")
    header = (data if header_end < 0 else data[:header_end]) + b"\n"
    names = pacsv.read_csv(pa.BufferReader(header)).column_names
    convert = pacsv.ConvertOptions(
        column_types={name: pa.string() for name in names},
        null_values=[""],
        strings_can_be_null=True,
    )
    parse = pacsv.ParseOptions(ignore_empty_lines=False)
    return pacsv.read_csv(pa.BufferReader(data), parse_options=parse, convert_options=convert)


def _decoded(table: pa.Table, column: str) -> pa.ChunkedArray:
    """A column with dictionary encoding (Parquet categoricals) undone."""
    array = table.column(column)
    if pa.types.is_dictionary(array.type):
        array = array.cast(array.type.value_type)
    return array


def _is_text(kind: pa.DataType) -> bool:
    return pa.types.is_string(kind) or pa.types.is_large_string(kind)


def float_column(table: pa.Table, column: str, where: Where) -> np.ndarray:
    """A column as float64, shape (n,), NaN where the cell is empty or ``nan``.

    Text cells must parse as numbers (``1.5``, ``-2e3``, ``nan``, ``inf``); stored numbers
    (integer, floating, decimal) are converted. Infinite values are returned as they are.

    Raises
    ------
    LogFormatError
        The first cell that is not a number (row, column and value), or a column of a
        non-numeric stored type.
    """
    array = _decoded(table, column)
    kind = array.type
    if _is_text(kind):
        array = _parse_numbers(array, column, where)
    elif not (
        pa.types.is_integer(kind)
        or pa.types.is_floating(kind)
        or pa.types.is_decimal(kind)
        or pa.types.is_null(kind)
    ):
        raise LogFormatError(f"{where.path}: column {column!r}: expected numbers, got type {kind}")
    return pc.fill_null(array.cast(pa.float64()), np.nan).to_numpy()


def _parse_numbers(array: pa.ChunkedArray, column: str, where: Where) -> pa.ChunkedArray:
    try:
        return array.cast(pa.float64())
    except pa.ArrowInvalid:
        row = _first_unparsable(array.combine_chunks())
        value = array[row].as_py()
        raise LogFormatError(f"{where.cell(row, column)}: not a number: {value!r}") from None


def _parses(array: pa.Array) -> bool:
    try:
        array.cast(pa.float64())
    except pa.ArrowInvalid:
        return False
    return True


def _first_unparsable(array: pa.Array) -> int:
    """Index of the first text cell that does not parse as a number (one is known to exist)."""
    lo, hi = 0, len(array)
    # invariant: the first unparsable cell lies in array[lo:hi]; each step casts half of it
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if _parses(array.slice(lo, mid - lo)):
            lo = mid
        else:
            hi = mid
    return lo


def first_true(mask: np.ndarray):
    """Index of the first True in a boolean array, or None if there is none."""
    hits = np.flatnonzero(mask)
    return int(hits[0]) if hits.size else None


def value_column(table: pa.Table, column: str, where: Where) -> np.ndarray:
    """A measurement or sigma column: :func:`float_column` with infinite values refused."""
    values = float_column(table, column, where)
    row = first_true(np.isinf(values))
    if row is not None:
        raise LogFormatError(f"{where.cell(row, column)}: value is not finite ({values[row]})")
    return values


def time_column(table: pa.Table, column: str, where: Where) -> np.ndarray:
    """A time column as float64 (n,); every cell must hold a finite number.

    Raises
    ------
    LogFormatError
        A cell that is empty, not a number, NaN or infinite (first such row).
    """
    times = float_column(table, column, where)
    row = first_true(~np.isfinite(times))
    if row is not None:
        empty = not table.column(column)[row].is_valid
        problem = "is empty" if empty else f"is not finite ({times[row]})"
        raise LogFormatError(f"{where.cell(row, column)}: time {problem}")
    return times


def text_column(table: pa.Table, column: str, where: Where) -> pa.ChunkedArray:
    """A column of text (plain or dictionary-encoded), nulls kept; LogFormatError otherwise."""
    array = _decoded(table, column)
    if not _is_text(array.type):
        raise LogFormatError(
            f"{where.path}: column {column!r}: expected text, got type {array.type}"
        )
    return array
