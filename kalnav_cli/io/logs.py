"""Read input logs (CSV or Parquet, long format or mapped) into one :class:`LogData`.

A file whose basename matches an inputs spec's ``match`` glob is read as a mapped file
(:mod:`kalnav_cli.io.mapped`); any other file is a long-format log
(:mod:`kalnav_cli.io.long_format`). Rows come out in file order, then row order. Nothing is
repaired or dropped: bad data raises :class:`~kalnav_cli.errors.LogFormatError`, odd data
(duplicates, empty rows, unknown columns, silent sensors) is kept and reported in warnings.
"""

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pandas as pd

from kalnav_cli.errors import LogFormatError
from kalnav_cli.io.events import MAX_QUALITY, FileEvents
from kalnav_cli.io.long_format import TIME_COLUMN, read_long
from kalnav_cli.io.mapped import read_mapped, spec_for
from kalnav_cli.io.tables import Where, file_sha256, first_true, load_table
from kalnav_cli.models.registry import MAX_FIELDS

__all__ = ["FileInfo", "LogData", "file_sha256", "read_logs"]


@dataclass(frozen=True)
class FileInfo:
    """Provenance of one input file.

    Attributes
    ----------
    path : str
        The path as given by the caller.
    format : str
        ``"csv"`` or ``"parquet"``.
    sha256 : str
        Hex SHA-256 of the bytes that were parsed.
    rows : int
        Number of data rows in the file (source rows; a mapped row may give several events).
    mapping : str or None
        Name of the inputs spec that matched, None for a long-format log.
    """

    path: str
    format: str
    sha256: str
    rows: int
    mapping: "str | None"


@dataclass(frozen=True, eq=False)
class LogData:
    """All events of a set of input files (n rows), in file order then row order.

    The arrays are read-only.

    Attributes
    ----------
    t : numpy.ndarray, float64 (n,)
        Event time, s.
    sensor : numpy.ndarray, int32 (n,)
        Index into ``sensor_names``.
    sensor_names : tuple of str
        The sensors in the caller's order.
    values : numpy.ndarray, float64 (n, MAX_FIELDS)
        Column k = k-th field of the row's sensor (SI units, radians); NaN = absent.
    sigmas : numpy.ndarray, float64 (n, MAX_FIELDS)
        Per-row sigma override of each field (SI units); NaN = none.
    file_index : numpy.ndarray, int32 (n,)
        Index into ``files``.
    row_index : numpy.ndarray, int64 (n,)
        0-based data row within its file (a mapped row may give several events).
    quality : numpy.ndarray, float64 (n, MAX_QUALITY), or None
        Column k = the k-th quality column of the row's sensor (``quality_fields``); NaN = absent.
        None when no file has a quality column.
    unusable : numpy.ndarray, bool (n,)
        True for a reading of a row its mapping marks unusable (``inputs.<name>.unusable_rows``).
    duplicate : numpy.ndarray, bool (n,)
        True for an exact repeat (same sensor, t, values, sigmas) of an earlier row of its file
        or of an earlier file.
    files : tuple of FileInfo
        The input files in the order given.
    warnings : tuple of str
        Human-readable warnings, each naming its file or sensor.
    n_duplicates : int
        Number of rows flagged ``duplicate``.
    n_sorted_moved : int
        Number of source rows that changed place when sorting by time (``sort=True``).
    silent_sensors : tuple of str
        Sensors without any row, in ``sensor_names`` order.
    ignored_columns : dict
        File path -> tuple of the column names that were not read (files with any only).
    """

    t: np.ndarray
    sensor: np.ndarray
    sensor_names: tuple
    values: np.ndarray
    sigmas: np.ndarray
    file_index: np.ndarray
    row_index: np.ndarray
    quality: np.ndarray
    unusable: np.ndarray
    duplicate: np.ndarray
    files: tuple
    warnings: tuple
    n_duplicates: int
    n_sorted_moved: int
    silent_sensors: tuple
    ignored_columns: dict

    def where(self, event: int) -> str:
        """Where event ``event`` was read: ``'log.csv: row 12 (line 13)'`` (:class:`~kalnav_cli.io.tables.Where`)."""
        info = self.files[self.file_index[event]]
        return Where(info.path, csv=info.format == "csv").row(int(self.row_index[event]))


def read_logs(paths, sensor_fields: dict, inputs=(), sort: bool = False, quality_fields=None) -> LogData:
    """Read and check input logs.

    Parameters
    ----------
    paths : sequence of str or Path
        Input files; ``.csv`` is CSV, ``.parquet``/``.pq`` Parquet.
    sensor_fields : dict
        Sensor name -> tuple of the field names of its type (their order is the order of the
        value columns). Every sensor a log or a mapped spec names must be in it.
    inputs : sequence
        Mapped-input specs (attributes ``name, match, time_column, time_scale,
        time_offset_s, columns, scale, unusable_rows``).
    sort : bool
        Sort each file's rows stably by time instead of refusing time that goes backwards.
    quality_fields : dict, optional
        Sensor name -> tuple of the quality columns it may have (at most MAX_QUALITY; a gps
        sensor's ``hdop, fix_type, satellites``), read into ``quality``.

    Returns
    -------
    LogData

    Raises
    ------
    LogFormatError
        Any problem of a file's format or content; the message starts with the file path and
        names the row and column where there is one.
    """
    sensor_fields = {name: tuple(fields) for name, fields in sensor_fields.items()}
    paths = [Path(path) for path in paths]
    _refuse_repeats(paths)
    files, events, warnings, ignored = [], [], [], {}
    duplicate, n_moved = [], 0
    for path in paths:
        info, file_events, moved, file_duplicate = _read_file(path, sensor_fields, inputs, sort, quality_fields)
        files.append(info)
        events.append(file_events)
        duplicate.append(file_duplicate)
        warnings.extend(file_events.warnings)
        n_moved += moved
        if file_events.ignored:
            ignored[info.path] = file_events.ignored
    sensor = _joined([e.sensor for e in events], np.int32)
    names = tuple(sensor_fields)
    counts = np.bincount(sensor, minlength=len(names))
    silent = tuple(name for name, count in zip(names, counts) if count == 0)
    t = _joined([e.t for e in events], np.float64)
    values = _joined([e.values for e in events], np.float64, MAX_FIELDS)
    sigmas = _joined([e.sigmas for e in events], np.float64, MAX_FIELDS)
    file_index = _joined([np.full(len(e.t), i) for i, e in enumerate(events)], np.int32)
    flags = _joined(duplicate, bool)
    if len(paths) > 1:
        flags = _repeats_across_files(t, sensor, values, sigmas, file_index, flags, files, warnings)
    warnings.extend(f"sensor {name!r}: no rows in any input file" for name in silent)
    return LogData(
        t=t,
        sensor=sensor,
        sensor_names=names,
        values=values,
        sigmas=sigmas,
        file_index=file_index,
        row_index=_joined([e.row_index for e in events], np.int64),
        quality=_quality(events),
        unusable=_joined([e.unusable for e in events], bool),
        duplicate=flags,
        files=tuple(files),
        warnings=tuple(warnings),
        n_duplicates=int(flags.sum()),
        n_sorted_moved=n_moved,
        silent_sensors=silent,
        ignored_columns=ignored,
    )


def _refuse_repeats(paths: list):
    """Refuse a file given twice (its rows would count twice)."""
    resolved = [path.resolve() for path in paths]
    for i, path in enumerate(resolved):
        if path in resolved[:i]:
            raise LogFormatError(f"{paths[i]}: input file given more than once")


def _read_file(path: Path, sensor_fields: dict, inputs, sort: bool, quality_fields=None) -> tuple:
    """Read one file: (FileInfo, FileEvents in time order, rows moved, duplicate flags)."""
    table, fmt, sha256 = load_table(path)
    where = Where(str(path), csv=fmt == "csv")
    spec = spec_for(path, inputs, where)
    if table.num_columns == 0:
        events = FileEvents.empty(TIME_COLUMN, (f"{where.path}: empty file",))
    elif spec is None:
        events = read_long(table, where, sensor_fields, quality_fields)
    else:
        events = read_mapped(table, where, spec, sensor_fields, quality_fields)
    if table.num_columns and not table.num_rows:
        events = _with_warning(events, f"{where.path}: no data rows")
    del table  # the readings are in ``events`` now; a long log's table is hundreds of MB
    if events.ignored:
        ignored = ", ".join(events.ignored)
        events = _with_warning(events, f"{where.path}: ignored columns: {ignored}")
    events, moved = _in_time_order(events, where, sort)
    duplicate = _exact_repeats(events.t, events.sensor, events.values, events.sigmas)
    if duplicate.any():
        events = _with_warning(
            events,
            f"{where.path}: {int(duplicate.sum())} exact duplicate row(s) "
            "(kept; the replay ledgers them as duplicate)",
        )
    mapping = None if spec is None else spec.name
    info = FileInfo(where.path, fmt, sha256, len(events.row_t), mapping)
    return info, events, moved, duplicate


def _with_warning(events: FileEvents, warning: str) -> FileEvents:
    """The same events with one more warning."""
    return replace(events, warnings=events.warnings + (warning,))


def _in_time_order(events: FileEvents, where: Where, sort: bool) -> tuple:
    """Refuse (or, with ``sort``, stably sort) time going backwards between a file's rows.

    Returns the events in time order and the number of source rows that changed place.
    """
    row = first_true(np.diff(events.row_t) < 0)
    if row is None:
        return events, 0
    row += 1
    if not sort:
        raise LogFormatError(
            f"{where.cell(row, events.time_column)}: time goes backwards "
            f"({float(events.row_t[row])} after {float(events.row_t[row - 1])}); use --sort to sort"
        )
    order = np.argsort(events.row_t, kind="stable")
    moved = int(np.count_nonzero(order != np.arange(len(order))))
    # a row's events share its time, so a stable sort of events is the stable sort of rows
    events = events.take(np.argsort(events.t, kind="stable"))
    return _with_warning(events, f"{where.path}: sorted by time; {moved} row(s) moved"), moved


def _repeats_across_files(t, sensor, values, sigmas, file_index, flags, files, warnings) -> np.ndarray:
    """The duplicate flags with the events that exactly repeat an event of an earlier file
    added (split logs that overlap), and a warning per file that has any."""
    order = np.argsort(t, kind="stable")  # equal times keep the files' order: the first is kept
    repeats = np.zeros(len(t), bool)
    repeats[order] = _exact_repeats(t[order], sensor[order], values[order], sigmas[order])
    across = repeats & ~flags
    for i, count in enumerate(np.bincount(file_index[across], minlength=len(files))):
        if count:
            warnings.append(f"{files[i].path}: {int(count)} row(s) exactly repeat rows of an earlier input file "
                            "(kept; the replay ledgers them as duplicate)")
    flags = flags | across
    flags.setflags(write=False)
    return flags


def _exact_repeats(t, sensor, values, sigmas) -> np.ndarray:
    """True for each event that repeats an earlier one exactly (sensor, t, values, sigmas).

    The events are in time order, so a repeat shares a run of equal times and its sensor with
    an earlier event: only such candidates are compared in full.
    """
    flags = np.zeros(len(t), bool)
    if not flags.size:
        return flags
    run = np.cumsum(np.r_[True, t[1:] != t[:-1]])
    run_sensor = run * (int(sensor.max()) + 1) + sensor
    # events whose (time run, sensor) key occurs more than once: neighbours after a stable sort
    # of the keys (a sort, not a hash table: a long log's keys would need hundreds of MB)
    by_key = np.argsort(run_sensor, kind="stable")
    same = run_sensor[by_key[1:]] == run_sensor[by_key[:-1]]
    shared = np.zeros(len(by_key), bool)
    shared[1:] |= same
    shared[:-1] |= same
    candidates = np.sort(by_key[shared])
    if candidates.size:
        key = {"run_sensor": run_sensor[candidates]}
        for k in range(MAX_FIELDS):
            key[f"value_{k}"] = values[candidates, k]
            key[f"sigma_{k}"] = sigmas[candidates, k]
        flags[candidates] = pd.DataFrame(key).duplicated(keep="first").to_numpy()
    return flags


def _quality(events: list):
    """The quality blocks of the files joined, None when no file has one (NaN blocks for the
    files without one when another has)."""
    if all(e.quality is None for e in events):
        return None
    blocks = [e.quality if e.quality is not None else np.full((len(e.t), MAX_QUALITY), np.nan) for e in events]
    return _joined(blocks, np.float64, MAX_QUALITY)


def _joined(arrays: list, dtype, width: int = 0) -> np.ndarray:
    """Concatenate per-file arrays (1-D, or 2-D of ``width`` columns) into a read-only array
    (one file's array is taken as it is, not copied: a long log's readings are held once)."""
    if len(arrays) == 1:
        joined = np.asarray(arrays[0]).astype(dtype, copy=False)
    else:
        empty = np.zeros((0, width) if width else 0, dtype)
        joined = np.concatenate([empty, *arrays]).astype(dtype, copy=False)
    joined.setflags(write=False)
    return joined
