"""Georeferenced gps fixes: the nav frame of a run and the one conversion of its fixes into it.

A gps sensor with ``coordinates = "geodetic"``, ``"ecef"`` or ``"utm"`` is read with the field
names of :data:`~kalnav_cli.config.schema.GPS_COORDINATE_FIELDS` (:func:`logged_fields`), and
:func:`to_nav_frame` turns its readings into nav-frame x, y, z (m) once, vectorised, before the
replay's events are built, with their per-row sigma columns (:func:`nav_sigmas`); from there on
they are ordinary gps readings. The frame
(:class:`~kalnav_cli.geodesy.frames.NavFrame`, ``[nav_frame]``) has its origin configured or at
the first converted fix, and goes into the run's manifest (README: Geodesy).
"""

import dataclasses

import numpy as np

from kalnav_cli.config import Config
from kalnav_cli.config.schema import logged_fields as sensor_logged_fields
from kalnav_cli.config.schema import quality_fields as sensor_quality_fields
from kalnav_cli.errors import KalnavError, LogFormatError
from kalnav_cli.geodesy.frames import NavFrame, ecef_to_geodetic, utm_to_geodetic, zone_exit_warning

#: Columns :func:`geodetic_state_columns` adds to the states table.
GEODETIC_STATE_COLUMNS = ("lat", "lon", "height")


def logged_fields(config: Config) -> dict:
    """Sensor name -> the field names its readings are read with (the ``sensor_fields`` of
    :func:`~kalnav_cli.io.logs.read_logs`): the type's fields, or a converted gps sensor's
    coordinates (``lat, lon, height``; ``ecef_x, ecef_y, ecef_z``; ``easting, northing, height``)."""
    return {name: sensor_logged_fields(sensor.type, sensor.params) for name, sensor in config.sensors.items()}


def quality_fields(config: Config) -> dict:
    """Sensor name -> the quality columns its readings may carry (the ``quality_fields`` of
    :func:`~kalnav_cli.io.logs.read_logs`): a gps sensor's ``hdop, fix_type, satellites``."""
    return {name: sensor_quality_fields(sensor.type) for name, sensor in config.sensors.items()
            if sensor_quality_fields(sensor.type)}


def to_nav_frame(log, config: Config):
    """The log with every converted gps sensor's readings in nav-frame x, y, z, and the frame.

    Parameters
    ----------
    log : LogData
        As read with :func:`logged_fields` (:func:`~kalnav_cli.io.logs.read_logs`).
    config : Config

    Returns
    -------
    log : LogData
        A converted sensor's value slots hold nav x, y, z (m), NaN where absent (z NaN for a
        fix without height: horizontal only); its sigma slots the nav x, y, z sigmas (m) of
        its per-row sigma columns (:func:`nav_sigmas`), NaN where none. Warnings added: fixes leaving a UTM frame's zone,
        an origin without height, no fix to put a first-fix origin at.
    frame : NavFrame or None
        None when the run is not georeferenced (no converted sensor and no configured origin,
        or no converted fix to put a first-fix origin at).

    Raises
    ------
    LogFormatError
        A converted fix with only some of its coordinates (a height alone, a latitude without
        longitude, an incomplete ECEF position), a latitude outside -90..90 deg or longitude
        outside -180..360 deg; naming file, row, sensor.
    KalnavError
        ``nav_frame.write_geodetic`` without a frame.
    """
    settings = config.nav_frame
    converted = [name for name, sensor in config.sensors.items()
                 if sensor.type == "gps" and sensor.params["coordinates"] != "nav"]
    rows = {name: np.flatnonzero(log.sensor == log.sensor_names.index(name)) for name in converted}
    geodetic = {name: _geodetic(log, rows[name], name, config.sensors[name].params) for name in converted}
    warnings = []
    frame = _frame(log, settings, rows, geodetic, warnings)
    if frame is None and settings.write_geodetic:
        raise KalnavError(f"{config.source_of(('nav_frame', 'write_geodetic'))}: nav_frame.write_geodetic: the run is not georeferenced "
                          "(no converted gps fix in the logs to put the first-fix origin at)")
    if not converted or frame is None:
        return dataclasses.replace(log, warnings=log.warnings + tuple(warnings)), frame
    values, sigmas = np.array(log.values), np.array(log.sigmas)
    for name in converted:
        params = config.sensors[name].params
        values[rows[name]] = np.column_stack(_to_nav(frame, values[rows[name]], params))
        sigmas[rows[name]] = nav_sigmas(log.sigmas[rows[name]], params["coordinates"], *geodetic[name][:2])
        message = zone_exit_warning(frame, log.t[rows[name]], *geodetic[name][:2], f"sensor {name!r}")
        if message is not None:
            warnings.append(message)
    values.setflags(write=False)
    sigmas.setflags(write=False)
    return dataclasses.replace(log, values=values, sigmas=sigmas, warnings=log.warnings + tuple(warnings)), frame


def nav_sigmas(sigmas: np.ndarray, coordinates: str, lat_deg: np.ndarray, lon_deg: np.ndarray) -> np.ndarray:
    """Nav x, y, z sigmas (m) of a converted gps sensor's per-row sigma columns.

    Parameters
    ----------
    sigmas : numpy.ndarray, shape (n, 3)
        The sigma columns in the order of the sensor's fields (NaN none): ``sigma_lat,
        sigma_lon, sigma_height`` (geodetic: metres north, east, up, not degrees);
        ``sigma_easting, sigma_northing, sigma_height`` (utm: metres along the grid);
        ``sigma_ecef_x, sigma_ecef_y, sigma_ecef_z`` (ecef: metres along the ECEF axes).
    coordinates : str
        ``"geodetic"``, ``"utm"`` or ``"ecef"``.
    lat_deg, lon_deg : numpy.ndarray, shape (n,)
        WGS-84 position of each fix (for the ECEF rotation).

    Returns
    -------
    numpy.ndarray, shape (n, 3)
        Sigmas of nav x (east), y (north), z (up). The nav frame's axes are taken as the local
        east, north, up at the fix: the small rotation between them (the meridian convergence
        of a UTM frame, the tangent plane's tilt away from its origin) is not applied, which is
        exact when the east and north sigmas are equal. ECEF sigmas become the marginal sigmas
        of east, north, up, ``var_i = sum_j M_ij^2 sigma_j^2`` with ``M`` the ECEF-to-ENU
        rotation at the fix (the correlations M introduces are dropped: the filter takes one
        sigma per component); a component is NaN (the configured sigma) where a sigma it needs
        is missing.
    """
    if coordinates == "geodetic":
        return sigmas[:, [1, 0, 2]]
    if coordinates == "utm":
        return np.array(sigmas, dtype=float)
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    sin_lat, cos_lat, sin_lon, cos_lon = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
    zero = np.zeros_like(lat)
    # rows of M: east, north, up unit vectors in ECEF, shape (n, 3, 3)
    M = np.stack([np.stack([-sin_lon, cos_lon, zero], axis=1),
                  np.stack([-sin_lat * cos_lon, -sin_lat * sin_lon, cos_lat], axis=1),
                  np.stack([cos_lat * cos_lon, cos_lat * sin_lon, sin_lat], axis=1)], axis=1)
    # var_enu_i = sum_j M_ij^2 sigma_j^2
    return np.sqrt(np.einsum("nij,nj->ni", M**2, sigmas**2))


def geodetic_state_columns(states: dict, frame: NavFrame) -> dict:
    """A states table with ``lat, lon`` (WGS-84 deg) and ``height`` (ellipsoidal m) of its x, y,
    z added after the existing columns (``nav_frame.write_geodetic``)."""
    lat, lon, height = frame.nav_to_geodetic(states["x"], states["y"], states["z"])
    return states | dict(zip(GEODETIC_STATE_COLUMNS, (lat, lon, height)))


def _frame(log, settings, rows: dict, geodetic: dict, warnings: list):
    """The configured frame, or the frame at the first converted fix in time order (None, with
    a warning, when there is none)."""
    if settings.origin == "configured":
        return NavFrame.at(settings.kind, settings.origin_lat_deg, settings.origin_lon_deg, settings.origin_height_m,
                           settings.utm_zone or None)
    if not rows:
        return None
    index = np.concatenate(list(rows.values()))
    lat, lon, height = (np.concatenate([geodetic[name][k] for name in rows]) for k in range(3))
    fixed = ~np.isnan(lat)
    if not fixed.any():
        warnings.append(f"gps sensor(s) {', '.join(repr(n) for n in rows)}: no fix to put the nav frame's first-fix "
                        "origin at; the run is not georeferenced")
        return None
    # the earliest fix; among equal times the first in file and row order
    candidates = np.flatnonzero(fixed)
    first = candidates[np.lexsort((index[candidates], log.t[index[candidates]]))[0]]
    origin_height = height[first]
    if np.isnan(origin_height):
        warnings.append(f"nav frame: the first fix ({log.where(index[first])}) has no height; the origin's height "
                        "is taken as 0 m (ellipsoid)")
        origin_height = 0.0
    return NavFrame.at(settings.kind, lat[first], lon[first], origin_height, settings.utm_zone or None)


def _geodetic(log, rows: np.ndarray, name: str, params) -> tuple:
    """Checked WGS-84 latitude, longitude (deg) and height (m) of a converted sensor's rows."""
    a, b, c = (log.values[rows, k] for k in range(3))
    coordinates = params["coordinates"]
    fields = sensor_logged_fields("gps", params)
    horizontal = (a, b) if coordinates != "ecef" else (a, b, c)
    present = np.column_stack([~np.isnan(v) for v in horizontal])
    partial = present.any(axis=1) & ~present.all(axis=1)
    if coordinates != "ecef":
        partial |= ~present.any(axis=1) & ~np.isnan(c)
    if partial.any():
        row = np.flatnonzero(partial)[0]
        given = ", ".join(f for f, v in zip(fields, (a, b, c)) if not np.isnan(v[row]))
        needed = ", ".join(fields[:len(horizontal)])
        _fail(log, rows[row], name, f"a {coordinates} fix needs {needed} (given: {given})")
    if coordinates == "ecef":
        return ecef_to_geodetic(a, b, c)
    if coordinates == "utm":
        lat, lon = utm_to_geodetic(a, b, int(params["utm_zone"]), params["hemisphere"] == "south")
        return lat, lon, c
    for field, values, low, high in (("lat", a, -90.0, 90.0), ("lon", b, -180.0, 360.0)):
        outside = (values < low) | (values > high)
        if outside.any():
            row = np.flatnonzero(outside)[0]
            _fail(log, rows[row], name, f"column {field!r}: {float(values[row])!r} deg is outside {low:g}..{high:g}")
    return a, b, c


def _to_nav(frame: NavFrame, values: np.ndarray, params) -> tuple:
    """Nav x, y, z (m) of a converted sensor's value slots."""
    a, b, c = values[:, 0], values[:, 1], values[:, 2]
    if params["coordinates"] == "geodetic":
        return frame.geodetic_to_nav(a, b, c)
    if params["coordinates"] == "ecef":
        return frame.ecef_to_nav(a, b, c)
    return frame.utm_to_nav(a, b, c, int(params["utm_zone"]), params["hemisphere"] == "south")


def _fail(log, event: int, name: str, problem: str):
    raise LogFormatError(f"{log.where(event)}: sensor {name!r}: {problem}")

