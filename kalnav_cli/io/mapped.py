"""Mapped files: logs in their own column layout, described by an ``[inputs.<name>]`` spec.

A spec is any object with the attributes ``name, match, time_column, time_scale,
time_offset_s, columns, scale`` (see :class:`kalnav_cli.config` ``InputConfig``): ``columns``
maps ``"sensor.field"`` to a column name and ``scale`` maps ``"sensor.field"`` to a multiplier.
One source row gives one event per mapped sensor with a value in that row.
"""

from fnmatch import fnmatchcase
from pathlib import Path

import numpy as np
import pyarrow as pa

from kalnav_cli.errors import LogFormatError
from kalnav_cli.io.events import FileEvents, nan_block
from kalnav_cli.io.tables import Where, time_column, value_column


def spec_for(path: Path, inputs, where: Where):
    """The one inputs spec whose ``match`` glob matches the file's basename, or None.

    Raises
    ------
    LogFormatError
        If more than one spec matches.
    """
    matching = [spec for spec in inputs if fnmatchcase(path.name, spec.match)]
    if len(matching) > 1:
        listed = ", ".join(f"inputs.{spec.name} (match {spec.match!r})" for spec in matching)
        raise LogFormatError(f"{where.path}: file name matches more than one inputs spec: {listed}")
    return matching[0] if matching else None


def read_mapped(table: pa.Table, where: Where, spec, sensor_fields: dict) -> FileEvents:
    """Events of a mapped table: rows in order, a row's events in sorted sensor-name order.

    ``t = column[time_column] * time_scale + time_offset_s``; each ``columns`` entry feeds
    ``sensor.field`` with ``column * scale.get(key, 1)``.

    Raises
    ------
    LogFormatError
        A mapped column missing from the file, a mapped sensor or field that is not
        configured, a bad time cell, or a non-numeric or infinite value.
    """
    names = table.column_names
    key_path = f"inputs.{spec.name}"
    wanted = [("time_column", spec.time_column)]
    wanted += [(f'columns."{key}"', column) for key, column in spec.columns.items()]
    for key, column in wanted:
        if column not in names:
            raise LogFormatError(
                f"{where.path}: {key_path}.{key}: column {column!r} not found "
                f"(columns in file: {', '.join(names)})"
            )
    # t = column * time_scale + time_offset_s
    row_t = time_column(table, spec.time_column, where) * spec.time_scale + spec.time_offset_s
    sensor_names = tuple(sensor_fields)
    event_rows = [np.zeros(0, np.int64)]
    event_sensor = [np.zeros(0, np.int32)]
    event_values = [nan_block(0)]
    for sensor, keys in _keys_by_sensor(spec, sensor_fields, where).items():
        block = nan_block(len(row_t))
        for key, slot in keys:
            cells = value_column(table, spec.columns[key], where)
            # value = column * scale
            block[:, slot] = cells * spec.scale.get(key, 1.0)
        rows = np.flatnonzero(~np.isnan(block).all(axis=1))
        event_rows.append(rows)
        event_sensor.append(np.full(len(rows), sensor_names.index(sensor), np.int32))
        event_values.append(block[rows])
    rows = np.concatenate(event_rows)
    # blocks were added in sorted sensor-name order, so a stable sort by row keeps that order
    order = np.argsort(rows, kind="stable")
    used = {spec.time_column, *spec.columns.values()}
    return FileEvents(
        t=row_t[rows[order]],
        sensor=np.concatenate(event_sensor)[order],
        values=np.concatenate(event_values)[order],
        sigmas=nan_block(len(rows)),
        row_index=rows[order].astype(np.int64),
        row_t=row_t,
        time_column=spec.time_column,
        ignored=tuple(name for name in names if name not in used),
        warnings=_rows_without_value(len(row_t), rows, where, key_path),
    )


def _keys_by_sensor(spec, sensor_fields: dict, where: Where) -> dict:
    """Sorted sensor name -> list of (``"sensor.field"`` key, value slot) of the spec."""
    grouped = {}
    for key in sorted(spec.columns):
        sensor, _, field = key.partition(".")
        prefix = f'{where.path}: inputs.{spec.name}.columns."{key}"'
        if sensor not in sensor_fields:
            raise LogFormatError(
                f"{prefix}: unknown sensor {sensor!r} (known: {', '.join(sorted(sensor_fields))})"
            )
        if field not in sensor_fields[sensor]:
            raise LogFormatError(
                f"{prefix}: sensor {sensor!r} has no field {field!r} "
                f"(its fields: {', '.join(sensor_fields[sensor])})"
            )
        grouped.setdefault(sensor, []).append((key, sensor_fields[sensor].index(field)))
    return grouped


def _rows_without_value(n_rows: int, event_rows: np.ndarray, where: Where, key_path: str) -> tuple:
    """A warning when some source rows have no mapped value at all (they give no event)."""
    has_event = np.zeros(n_rows, bool)
    has_event[event_rows] = True
    n_empty = n_rows - int(has_event.sum())
    if not n_empty:
        return ()
    return (f"{where.path}: {n_empty} row(s) without any value mapped by {key_path} (no events)",)
