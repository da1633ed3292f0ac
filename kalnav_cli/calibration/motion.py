"""Signals the fits share: readings of one field, interpolation, rest periods, gyro heading and
the dead-reckoned track (nav frame x east, y north; yaw 0 = north, counter-clockwise)."""

from dataclasses import dataclass

import numpy as np

from kalnav_cli.calibration.observability import (
    MAX_INTERP_GAP_S,
    STATIONARY_MARGIN_S,
    STATIONARY_MIN_S,
    STATIONARY_SPEED_MPS,
)
from kalnav_cli.models.registry import SENSOR_TYPES


@dataclass(frozen=True)
class Series:
    """One field of one sensor: the readings that have it, in time order.

    Attributes
    ----------
    t : numpy.ndarray, shape (n,)
        Time (s).
    values : numpy.ndarray, shape (n,)
        The field, SI units / rad.
    """

    t: np.ndarray
    values: np.ndarray

    def at(self, t_s: np.ndarray) -> tuple:
        """Linear interpolation at ``t_s`` (shape (m,)): ``(values, valid)``; valid where ``t_s``
        lies between two readings at most MAX_INTERP_GAP_S apart."""
        return interpolate(self.t, self.values, t_s)


def field_series(t_s: np.ndarray, values: np.ndarray, type_name: str, field: str) -> Series:
    """The readings of ``field`` from a sensor's ``(t (n,), values (n, 3))``, NaN rows left out."""
    column = values[:, SENSOR_TYPES[type_name].fields.index(field)]
    present = np.isfinite(column) & np.isfinite(t_s)
    order = np.argsort(t_s[present], kind="stable")
    return Series(t_s[present][order], column[present][order])


def interpolate(t_ref: np.ndarray, y_ref: np.ndarray, t_s: np.ndarray) -> tuple:
    """``(np.interp(t_s, t_ref, y_ref), valid)``: valid inside ``t_ref`` and across no gap longer
    than MAX_INTERP_GAP_S. ``y_ref`` may be (n,) or (n, k)."""
    if t_ref.size < 2:
        return np.full(np.shape(t_s) + np.shape(y_ref)[1:], np.nan), np.zeros(np.shape(t_s), dtype=bool)
    lower = np.clip(np.searchsorted(t_ref, t_s, side="right") - 1, 0, t_ref.size - 2)
    valid = (t_s >= t_ref[0]) & (t_s <= t_ref[-1]) & (t_ref[lower + 1] - t_ref[lower] <= MAX_INTERP_GAP_S)
    if y_ref.ndim == 1:
        return np.interp(t_s, t_ref, y_ref), valid
    return np.column_stack([np.interp(t_s, t_ref, column) for column in y_ref.T]), valid


def rest_intervals(speed: Series) -> np.ndarray:
    """Stops seen by a speed sensor, shape (k, 2) of (start, end) times (s).

    A stop is a run of consecutive readings with ``|v| < STATIONARY_SPEED_MPS`` lasting at least
    STATIONARY_MIN_S, trimmed by STATIONARY_MARGIN_S at each end.
    """
    at_rest = np.abs(speed.values) < STATIONARY_SPEED_MPS
    edges = np.diff(np.concatenate(([0], at_rest.astype(np.int8), [0])))
    first, last = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    start, end = speed.t[first], speed.t[last]
    long_enough = end - start >= STATIONARY_MIN_S
    return np.column_stack((start[long_enough] + STATIONARY_MARGIN_S, end[long_enough] - STATIONARY_MARGIN_S))


def within(t_s: np.ndarray, intervals: np.ndarray) -> np.ndarray:
    """True where ``t_s`` lies inside one of ``intervals`` (shape (k, 2), closed)."""
    inside = np.zeros(np.shape(t_s), dtype=bool)
    for start, end in intervals:
        inside |= (t_s >= start) & (t_s <= end)
    return inside


def gyro_heading(gyro: Series, bias_radps: float) -> Series:
    """Heading relative to the first gyro reading: ``psi(t) = integral of (wz - b)`` (rad,
    trapezoid rule; continuous, not wrapped). Treats body z as vertical (pitch, roll small)."""
    rate = gyro.values - bias_radps
    # psi_k = sum of (w_i + w_i-1) / 2 (t_i - t_i-1)
    steps = (rate[1:] + rate[:-1]) / 2.0 * np.diff(gyro.t)
    return Series(gyro.t, np.concatenate(([0.0], np.cumsum(steps))))


@dataclass(frozen=True)
class DeadReckoning:
    """A track dead-reckoned from a speed sensor and a heading, in the heading's frame.

    Attributes
    ----------
    t : numpy.ndarray, shape (m,)
        The speed readings' times (s) inside the heading's time span.
    position_m : numpy.ndarray, shape (m, 2)
        Horizontal position from the first of them (m of the speed sensor's distance).
    heading_rad : numpy.ndarray, shape (m,)
        The heading used (rad).
    distance_m : numpy.ndarray, shape (m,)
        Path length travelled (m, as the speed sensor reads it).
    """

    t: np.ndarray
    position_m: np.ndarray
    heading_rad: np.ndarray
    distance_m: np.ndarray


def dead_reckon(speed: Series, heading: Series, pitch: "Series | None") -> DeadReckoning:
    """Integrate ``r' = v cos(theta) [-sin psi, cos psi]`` (trapezoid rule) at the speed times.

    ``pitch`` (rad) projects the speed on the horizontal; without it the road is taken as level.
    """
    inside = (speed.t >= heading.t[0]) & (speed.t <= heading.t[-1])
    t, v = speed.t[inside], speed.values[inside]
    psi = np.interp(t, heading.t, heading.values)
    horizontal = v * np.cos(np.interp(t, pitch.t, pitch.values)) if pitch is not None and pitch.t.size else v
    velocity = horizontal[:, None] * np.column_stack((-np.sin(psi), np.cos(psi)))
    dt = np.diff(t)[:, None]
    position = np.concatenate((np.zeros((1, 2)), np.cumsum((velocity[1:] + velocity[:-1]) / 2.0 * dt, axis=0)))
    distance = np.concatenate(([0.0], np.cumsum((np.abs(v[1:]) + np.abs(v[:-1])) / 2.0 * dt[:, 0])))
    return DeadReckoning(t, position, psi, distance)
