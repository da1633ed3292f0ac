"""Signal figures of Kelly 1994 section 17: each state against the sensors that read it,
yaw rate (17.5), yaw (17.6), roll (17.7), pitch (17.8) and speed (17.9).

Sensor readings are the ledger's ``z`` (the reading as the filter used it: Doppler divided by
the slant cosine, compass in Kelly's yaw, steering as the road-wheel angle). Angles in degrees.
"""

import numpy as np

from kalnav_cli.core.angles import wrap
from kalnav_cli.plots import ledger
from kalnav_cli.plots.artists import STATE_COLOR, TYPE_COLORS, annotate, break_at_wraps, finish, plot_readings
from kalnav_cli.plots.units import axis_label, display

#: The sensor (type, field) pairs that read each plotted state.
READERS = {
    "wz": (("gyro", "wz"),),
    "yaw": (("compass", "yaw"), ("ahrs", "yaw")),
    "roll": (("ahrs", "roll"),),
    "pitch": (("ahrs", "pitch"),),
    "v": (("encoder", "v"), ("doppler", "v")),
}

#: Figure title of each plotted state.
TITLES = {
    "wz": "Yaw rate: state, gyro and steering-derived rate",
    "yaw": "Yaw: state, compass and AHRS",
    "roll": "Roll: state and AHRS",
    "pitch": "Pitch: state and AHRS",
    "v": "Speed: state, encoder and Doppler",
}


def _plot_state(ax, states, name, wrapped=False):
    _, scale = display(name)
    t, values = states["t"], states[name] * scale
    if wrapped:
        t, values = break_at_wraps(t, values)
    ax.plot(t, values, "-", lw=1.0, color=STATE_COLOR, label=f"{name} state", zorder=3)


def _as_read(rows):
    return rows["z"]


def _plot_sensor_field(ax, residuals, type_name, field, shown_as, value_si=_as_read, label="") -> list:
    """Readings of ``field`` of every sensor of ``type_name``, drawn in the display unit of
    ``shown_as`` after ``value_si(rows)``; notes when there are none, or none was applied."""
    sensors = ledger.sensors_of_type(residuals, type_name)
    if not sensors:
        return [f"no {type_name} readings in this run"]
    _, scale = display(shown_as)
    notes = []
    for sensor in sensors:
        rows = ledger.field_rows(residuals, sensor, field)
        plot_readings(ax, rows["t"], value_si(rows) * scale, rows["accepted"], rows["reason"],
                      f"{sensor} {label or field}", TYPE_COLORS[type_name])
        note = ledger.all_rejected_note(sensor, rows)
        if note:
            notes.append(note)
    return notes


def _wrapped(rows):
    return wrap(rows["z"])


def plot_state_against_sensors(ax, states, residuals, name: str) -> list:
    """One state (``wz``, ``yaw``, ``roll``, ``pitch`` or ``v``) against its sensors' readings.

    Yaw (state and readings) is drawn wrapped to [-180, 180) deg with the state line broken
    where it wraps, so no false +-180 deg jumps appear.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
    states, residuals : mapping of column -> numpy.ndarray
        The run's state table and residual ledger (SI units, radians).
    name : str
        A key of :data:`READERS`.

    Returns
    -------
    list of str
        Notes: sensor types without readings, sensors with every reading rejected.
    """
    wrapped = name == "yaw"
    _plot_state(ax, states, name, wrapped)
    notes = []
    for type_name, field in READERS[name]:
        notes += _plot_sensor_field(ax, residuals, type_name, field, name, _wrapped if wrapped else _as_read)
    ylabel = axis_label(name) + (", wrapped to [-180, 180)" if wrapped else "")
    finish(ax, TITLES[name], "t (s)", ylabel)
    return annotate(ax, notes)


def steering_rate(t_s, steer_rad, states, wheelbase_m: float):
    """Yaw rate implied by the road-wheel angle, rad/s, shape (n,).

    ``wz = v tan(alpha) / L`` with the speed state interpolated to the reading times.
    """
    v_mps = np.interp(t_s, states["t"], states["v"])
    # wz = v tan(alpha) / L  (bicycle model, SPEC 6.5)
    return v_mps * np.tan(steer_rad) / wheelbase_m


def plot_yaw_rate(ax, states, residuals, wheelbase_m=None) -> list:
    """Fig. 17.5: the yaw-rate state against the gyro and the steering-derived rate.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
    states, residuals : mapping of column -> numpy.ndarray
        The run's state table and residual ledger (SI units, radians; drawn in deg/s).
    wheelbase_m : float or None
        Wheelbase of the run's config (``manifest.json`` ``config.vehicle.wheelbase_m``); without
        it the steering-derived rate is not drawn (and a note says so).

    Returns
    -------
    list of str
        Notes on missing sensors or wheelbase.
    """
    _plot_state(ax, states, "wz")
    notes = _plot_sensor_field(ax, residuals, "gyro", "wz", "wz")
    if wheelbase_m is None:
        notes.append("no wheelbase in manifest.json: steering-derived rate not drawn")
    else:
        notes += _plot_sensor_field(
            ax, residuals, "steering", "steer", "wz",
            lambda rows: steering_rate(rows["t"], rows["z"], states, wheelbase_m), "v tan(steer) / L",
        )
    finish(ax, TITLES["wz"], "t (s)", axis_label("wz"))
    return annotate(ax, notes)
