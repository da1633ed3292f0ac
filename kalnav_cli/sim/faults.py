"""Fault injection into a simulated long-format log (the ``log`` of :func:`~kalnav_cli.sim.simulate`).

Every function takes a log, a dict of equal-length columns (``t`` in s, ``sensor`` names and the
field columns of :data:`~kalnav_cli.models.registry.ALL_FIELDS` in SI units and radians, NaN
where absent), and returns a new dict; the input is never modified. A sensor's *readings* are
its rows in log order, numbered from 0. Angle fields (``steer``, ``pitch``, ``roll``, ``yaw``)
are wrapped to [-pi, pi) after a change. Functions that change time stamps say whether they
keep the rows sorted by time. numpy only. For example, a compass disturbed by +30 deg from 60 s::

    log = step_bias(simulate("clean", 1).log, "compass", "yaw", 60.0, math.radians(30.0))
"""

import numpy as np

from kalnav_cli.core.angles import wrap
from kalnav_cli.errors import ModelError
from kalnav_cli.models.registry import SENSOR_TYPES

#: Field names that hold angles (wrapped after a change).
ANGLE_FIELDS = frozenset(
    name for t in SENSOR_TYPES.values() for name, is_angle in zip(t.fields, t.angle_fields) if is_angle
)

#: Position fields moved by :func:`position_jumps`.
POSITION_FIELDS = ("x", "y", "z")


def stuck_sensor(log: dict, sensor: str, field: str, t0: float) -> dict:
    """Freeze a field from ``t0``: every reading of ``sensor`` at ``t >= t0`` gets the ``field``
    value of the first such reading (a stuck sensor repeating its last output).

    Raises
    ------
    ModelError
        Unknown sensor or field, or no reading at or after ``t0``.
    """
    rows = _readings(log, sensor)
    _require_field(log, field)
    later = rows[log["t"][rows] >= t0]
    if not later.size:
        raise ModelError(f"stuck_sensor: sensor {sensor!r} has no reading at or after t0 = {t0} s")
    out = _copy(log)
    out[field][later] = log[field][later[0]]
    return out


def step_bias(log: dict, sensor: str, field: str, t0: float, step: float) -> dict:
    """Add ``step`` (SI units, rad for angles) to ``field`` of every reading of ``sensor`` at
    ``t >= t0``: a bias that appears at ``t0`` and stays (a compass disturbed by +30 deg is
    ``step = radians(30)``; a GPS fix that jumps 100 m east and stays is field ``x``, step 100)."""
    rows = _readings(log, sensor)
    _require_field(log, field)
    later = rows[log["t"][rows] >= t0]
    out = _copy(log)
    out[field][later] = _wrapped(field, log[field][later] + step)
    return out


def drift(log: dict, sensor: str, field: str, t0: float, rate_per_s: float) -> dict:
    """Add ``rate_per_s * (t - t0)`` (SI units per second) to ``field`` of every reading of
    ``sensor`` at ``t >= t0``: a bias growing linearly from zero at ``t0``."""
    rows = _readings(log, sensor)
    _require_field(log, field)
    later = rows[log["t"][rows] >= t0]
    out = _copy(log)
    # value += rate (t - t0)
    out[field][later] = _wrapped(field, log[field][later] + rate_per_s * (log["t"][later] - t0))
    return out


def scale(log: dict, sensor: str, field: str, factor: float) -> dict:
    """Multiply ``field`` of every reading of ``sensor`` by ``factor`` (a scale-factor error;
    ``factor = -1`` flips the sign, as a gyro or steering encoder mounted the wrong way round)."""
    rows = _readings(log, sensor)
    _require_field(log, field)
    out = _copy(log)
    out[field][rows] = _wrapped(field, log[field][rows] * factor)
    return out


def position_jumps(log: dict, sensor: str, times, offset_m) -> dict:
    """Move single position fixes: the reading of ``sensor`` nearest to each of ``times`` (s)
    gets ``offset_m`` (nav frame, m; a sequence ``(dx, dy, dz)``) added to its ``x, y, z``; the
    readings around it are untouched (an outlier fix, e.g. ``offset_m = (100, 0, 0)``).

    Raises
    ------
    ModelError
        Unknown sensor, a sensor without position fields, or ``offset_m`` not of length 3.
    """
    rows = _readings(log, sensor)
    offset = np.asarray(offset_m, dtype=float)
    if offset.shape != (3,):
        raise ModelError(f"position_jumps: offset_m must be (dx, dy, dz), got {offset_m!r}")
    if not all(np.isfinite(log[name][rows]).any() for name in POSITION_FIELDS):
        raise ModelError(f"position_jumps: sensor {sensor!r} has no x, y, z values")
    moved = rows[[int(np.argmin(np.abs(log["t"][rows] - t))) for t in np.atleast_1d(times)]]
    out = _copy(log)
    for name, delta in zip(POSITION_FIELDS, offset):
        out[name][moved] += delta
    return out


def time_reversal(log: dict, sensor: str, at_index: int) -> dict:
    """Move reading ``at_index`` of ``sensor`` to just after its next reading, keeping its time
    stamp (a row written late): time then goes backwards at that row. Only this fault leaves the
    rows out of time order.

    Raises
    ------
    ModelError
        Unknown sensor, or ``at_index`` not followed by another reading of the sensor.
    """
    rows = _readings(log, sensor)
    if not 0 <= at_index < rows.size - 1:
        raise ModelError(
            f"time_reversal: at_index must be in 0..{rows.size - 2} for sensor {sensor!r}, got {at_index}"
        )
    late, next_row = rows[at_index], rows[at_index + 1]
    order = np.arange(len(log["t"]))
    order = np.concatenate([order[:late], order[late + 1 : next_row + 1], [late], order[next_row + 1 :]])
    return _taken(log, order)


def duplicate_rows(log: dict, sensor: str, indices) -> dict:
    """Repeat readings: each reading of ``sensor`` numbered in ``indices`` gets an exact copy
    right after it (a logger writing a record twice)."""
    rows = _readings(log, sensor)
    repeated = rows[np.asarray(indices, dtype=int)]
    order = np.sort(np.concatenate([np.arange(len(log["t"])), repeated]), kind="stable")
    return _taken(log, order)


def clock_skew(log: dict, sensor: str, offset_s: float) -> dict:
    """Add ``offset_s`` to the time stamps of every reading of ``sensor`` (its clock runs
    ``offset_s`` late; the readings are of the instants they were before), then sort the rows
    stably by time so that the log stays in time order."""
    rows = _readings(log, sensor)
    out = _copy(log)
    out["t"][rows] += offset_s
    return _taken(out, np.argsort(out["t"], kind="stable"))


def gap(log: dict, sensor: str, t0: float, t1: float) -> dict:
    """Remove every reading of ``sensor`` with ``t0 <= t < t1`` (an outage of that sensor)."""
    rows = _readings(log, sensor)
    if not t0 < t1:
        raise ModelError(f"gap: expected t0 < t1, got {t0} and {t1}")
    removed = rows[(log["t"][rows] >= t0) & (log["t"][rows] < t1)]
    keep = np.ones(len(log["t"]), bool)
    keep[removed] = False
    return _taken(log, np.flatnonzero(keep))


def blank(log: dict, sensor: str, field: str, indices) -> dict:
    """Make ``field`` absent (NaN) in the readings of ``sensor`` numbered in ``indices``."""
    rows = _readings(log, sensor)
    _require_field(log, field)
    out = _copy(log)
    out[field][rows[np.asarray(indices, dtype=int)]] = np.nan
    return out


def _readings(log: dict, sensor: str) -> np.ndarray:
    """Row numbers of the readings of ``sensor``, in log order; ModelError when it has none."""
    rows = np.flatnonzero(np.asarray(log["sensor"]) == sensor)
    if not rows.size:
        known = ", ".join(sorted(set(np.asarray(log["sensor"]).tolist())))
        raise ModelError(f"no readings of sensor {sensor!r} in the log (sensors: {known})")
    return rows


def _require_field(log: dict, field: str):
    if field not in log or field in ("t", "sensor"):
        raise ModelError(f"unknown field {field!r} (log columns: {', '.join(log)})")


def _wrapped(field: str, values: np.ndarray) -> np.ndarray:
    return wrap(values) if field in ANGLE_FIELDS else values


def _copy(log: dict) -> dict:
    """A deep copy of the columns."""
    return {name: np.array(column) for name, column in log.items()}


def _taken(log: dict, order: np.ndarray) -> dict:
    """A new log of the rows ``order`` (row numbers, any order, repeats allowed)."""
    return {name: np.asarray(column)[order] for name, column in log.items()}
