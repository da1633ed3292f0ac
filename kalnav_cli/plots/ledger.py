"""Selections from the residual ledger (``residuals`` table: one row per scalar component).

Every function takes the table as a mapping of column name -> 1-D numpy array and returns
plain arrays in ledger (time) order.
"""

import numpy as np

#: Bits of a reading key holding the source row (rows of one file stay far below 2^40).
READING_KEY_BITS = 40


def take(table: dict, mask) -> dict:
    """The rows of ``table`` selected by a boolean mask or an index array."""
    return {name: values[mask] for name, values in table.items()}


def sensors_of_type(residuals: dict, type_name: str) -> list:
    """Names of the sensors of one type present in the ledger, sorted."""
    return sorted(set(residuals["sensor"][residuals["type"] == type_name]))


def sensor_names(residuals: dict) -> list:
    """Names of every sensor present in the ledger, sorted."""
    return sorted(set(residuals["sensor"]))


def field_rows(residuals: dict, sensor: str, field: str) -> dict:
    """The ledger rows of one sensor's field."""
    return take(residuals, (residuals["sensor"] == sensor) & (residuals["field"] == field))


def fields_of(residuals: dict, sensor: str) -> list:
    """The fields of a sensor in the order they first appear in the ledger."""
    return list(dict.fromkeys(residuals["field"][residuals["sensor"] == sensor]))


def _reading_keys(rows: dict) -> np.ndarray:
    """One integer per reading, from its input file and row: ``file_index * 2^40 + source_row``."""
    return (rows["file_index"].astype(np.int64) << READING_KEY_BITS) + rows["source_row"].astype(np.int64)


def reading_rows(residuals: dict, sensor: str) -> dict:
    """One ledger row per reading of ``sensor`` (its first component; the NIS, dof, gate and
    decision are those of the whole reading)."""
    rows = take(residuals, residuals["sensor"] == sensor)
    _, first = np.unique(_reading_keys(rows), return_index=True)
    return take(rows, np.sort(first))


def rejection_counts(rows: dict) -> dict:
    """Reason -> number of rejected rows, reasons sorted by name."""
    reasons = rows["reason"][~rows["accepted"]]
    return {reason: int(np.sum(reasons == reason)) for reason in sorted(set(reasons))}


def describe_rejections(counts: dict) -> str:
    """``'gated: 3, disabled: 600'`` (or ``'none'``)."""
    return ", ".join(f"{reason}: {n}" for reason, n in counts.items()) or "none"


def all_rejected_note(sensor: str, rows: dict):
    """A note when a sensor has rows but none accepted (for example disabled), else None."""
    n = rows["accepted"].size
    if n == 0 or rows["accepted"].any():
        return None
    return f"{sensor}: none of its {n} reading(s) applied ({describe_rejections(rejection_counts(rows))})"


def position_fixes(residuals: dict, sensor: str):
    """The readings of a position sensor that have both ``x`` and ``y``, paired by reading.

    Returns
    -------
    fixes : dict of str -> numpy.ndarray
        ``x``, ``y`` (m, nav) and the reading's ``accepted`` and ``reason``, in file-row order.
    n_unpaired : int
        Readings without both ``x`` and ``y`` (not in ``fixes``).
    """
    xs, ys = field_rows(residuals, sensor, "x"), field_rows(residuals, sensor, "y")
    _, ix, iy = np.intersect1d(_reading_keys(xs), _reading_keys(ys), assume_unique=True, return_indices=True)
    fixes = {"x": xs["z"][ix], "y": ys["z"][iy], "accepted": xs["accepted"][ix], "reason": xs["reason"][ix]}
    n_readings = np.unique(_reading_keys(take(residuals, residuals["sensor"] == sensor))).size
    return fixes, int(n_readings - ix.size)
