"""Point conversions between geodetic, ECEF, UTM and local ENU coordinates (``kalnav geo``).

Every conversion goes through WGS-84 geodetic coordinates with :mod:`kalnav_cli.geodesy.frames`
(PROJ). Points are columns of equal-length arrays named as in :data:`COLUMNS`; degrees for
latitude and longitude, metres otherwise.
"""

import csv
import io
import math

import numpy as np

from kalnav_cli.errors import KalnavError
from kalnav_cli.geodesy.frames import (
    NavFrame, ecef_to_geodetic, geodetic_to_ecef, geodetic_to_utm, utm_to_geodetic,
)
from kalnav_cli.geodesy.series import latitude_band, utm_zone

#: The coordinate columns of each system; UTM output adds zone, band and hemisphere.
COLUMNS = {
    "geodetic": ("lat", "lon", "height"),
    "ecef": ("ecef_x", "ecef_y", "ecef_z"),
    "utm": ("easting", "northing", "height"),
    "enu": ("east", "north", "up"),
}
UTM_LABELS = ("zone", "band", "hemisphere")


def convert_points(points, source: str, target: str, origin_deg=None, zone=None, southern=False,
                   where="point", first=1) -> dict:
    """Convert points from one coordinate system to another.

    Parameters
    ----------
    points : sequence of 3 array-likes
        The three coordinates of :data:`COLUMNS` ``[source]``, each shape (n,).
    source, target : str
        Keys of :data:`COLUMNS`.
    origin_deg : tuple of 3 floats, optional
        ENU origin (latitude deg, longitude deg, ellipsoidal height m); needed by ``enu``.
    zone : int, optional
        UTM zone 1..60: that of the ``utm`` input, or of the output (each point's own zone,
        Norway and Svalbard included, when None).
    southern : bool
        Hemisphere of the ``utm`` input or of an output in a given ``zone``.
    where, first : str, int
        How an error names a point: ``f"{where} {first + i}"`` for the i-th (``"point"`` and 1:
        point 1, 2, ...; a CSV file's ``"FILE: row"`` and 2).

    Returns
    -------
    dict
        Column name -> numpy array, shape (n,): the target's :data:`COLUMNS`, then for ``utm``
        ``zone`` (int), ``band`` (letter, '' outside 80S-84N) and ``hemisphere`` ("N"/"S").

    Raises
    ------
    KalnavError
        An unknown system, a missing origin or zone, or a latitude outside -90..90.
    """
    for name in (source, target):
        if name not in COLUMNS:
            raise KalnavError(f"unknown coordinate system {name!r} (known: {', '.join(COLUMNS)})")
    a, b, c = (np.atleast_1d(np.asarray(p, float)) for p in points)
    lat, lon, height = _to_geodetic(a, b, c, source, origin_deg, zone, southern)
    outside = np.flatnonzero(np.abs(lat) > 90)
    if outside.size:
        i = int(outside[0])
        inputs = ", ".join(f"{name} {float(value[i]):.10g}" for name, value in zip(COLUMNS[source], (a, b, c)))
        raise KalnavError(f"{where} {first + i}: latitude {float(lat[i]):.10g} deg is outside -90..90 ({inputs})")
    return _from_geodetic(lat, lon, height, target, origin_deg, zone, southern)


def _enu_frame(origin_deg) -> NavFrame:
    if origin_deg is None:
        raise KalnavError("ENU coordinates need an origin (latitude, longitude deg, height m)")
    return NavFrame.at("enu", *origin_deg)


def _to_geodetic(a, b, c, source, origin_deg, zone, southern):
    if source == "geodetic":
        return a, b, c
    if source == "ecef":
        return ecef_to_geodetic(a, b, c)
    if source == "enu":
        return _enu_frame(origin_deg).nav_to_geodetic(a, b, c)
    if zone is None:
        raise KalnavError("UTM input needs its zone (1..60) and hemisphere")
    return (*utm_to_geodetic(a, b, zone, southern), c)


def _from_geodetic(lat, lon, height, target, origin_deg, zone, southern) -> dict:
    names = COLUMNS[target]
    if target == "geodetic":
        values = (lat, lon, height)
    elif target == "ecef":
        values = geodetic_to_ecef(lat, lon, height)
    elif target == "enu":
        values = _enu_frame(origin_deg).geodetic_to_nav(lat, lon, height)
    else:
        return _utm_columns(lat, lon, height, zone, southern)
    return dict(zip(names, values))


def _utm_columns(lat, lon, height, zone, southern) -> dict:
    """UTM of each point in ``zone`` (with ``southern``) or in its own zone and hemisphere."""
    zones = np.full(lat.shape, zone, int) if zone is not None else utm_zone(lat, lon)
    south = np.full(lat.shape, bool(southern)) if zone is not None else lat < 0
    easting, northing = np.full(lat.shape, np.nan), np.full(lat.shape, np.nan)
    for z, s in sorted(set(zip(zones.tolist(), south.tolist()))):
        rows = (zones == z) & (south == s)
        easting[rows], northing[rows] = geodetic_to_utm(lat[rows], lon[rows], z, s)
    bands = np.array([latitude_band(v) for v in lat.tolist()], dtype=object)
    return {"easting": easting, "northing": northing, "height": height, "zone": zones, "band": bands,
            "hemisphere": np.where(south, "S", "N").astype(object)}


def parse_origin(text: str) -> tuple:
    """``"LAT,LON,H"`` (deg, deg, m; the height may be left out, 0 m) -> (lat, lon, height).

    Raises
    ------
    KalnavError
        Not two or three numbers, or a latitude outside -90..90 deg.
    """
    parts = [p.strip() for p in text.split(",")]
    try:
        numbers = [float(p) for p in parts]
    except ValueError:
        numbers = []
    if len(numbers) not in (2, 3) or not all(np.isfinite(numbers)) or abs(numbers[0]) > 90:
        raise KalnavError(f"origin {text!r}: expected LAT,LON[,HEIGHT] (deg, deg, m), latitude within -90..90")
    return tuple(numbers) + (0.0,) * (3 - len(numbers))


def points_from_values(values, source: str) -> list:
    """One point typed on the command line -> its three coordinates (arrays of one); a geodetic
    or UTM point may leave out its height (NaN: horizontal only).

    Raises
    ------
    KalnavError
        The wrong number of values for ``source``.
    """
    wanted = (2, 3) if source in ("geodetic", "utm") else (3,)
    if len(values) not in wanted:
        names = ", ".join(COLUMNS[source])
        raise KalnavError(f"a {source} point is {' or '.join(map(str, wanted))} numbers ({names}), got {len(values)}")
    for name, value in zip(COLUMNS[source], values):
        if not math.isfinite(value):
            raise KalnavError(f"the point's {name} is {value}: the numbers must be finite")
    return [np.array([v], float) for v in list(values) + [np.nan] * (3 - len(values))]


def read_points_csv(text: str, source: str, where: str):
    """The three :data:`COLUMNS` ``[source]`` of a CSV text with a header row, as float arrays.

    Raises
    ------
    KalnavError
        A missing column, or a cell that is not a finite number, naming ``where``, the row and
        column; only a height (geodetic, UTM) or an ENU up may be empty (NaN: horizontal only).
    """
    reader = csv.DictReader(io.StringIO(text))
    names = COLUMNS[source]
    missing = [n for n in names if n not in (reader.fieldnames or ())]
    if missing:
        raise KalnavError(f"{where}: missing column(s) {', '.join(missing)} for {source} points "
                          f"(columns: {', '.join(reader.fieldnames or ())})")
    optional = names[2] if source != "ecef" else None
    columns = [[] for _ in names]
    for row_number, row in enumerate(reader, start=2):
        for column, name in zip(columns, names):
            cell = (row[name] or "").strip()
            if not cell and name == optional:
                column.append(np.nan)
                continue
            try:
                value = float(cell)
            except ValueError:
                raise KalnavError(f"{where}: row {row_number}, column {name!r}: not a number: {cell!r}") from None
            if not math.isfinite(value):
                raise KalnavError(f"{where}: row {row_number}, column {name!r}: not a finite number: {cell!r}")
            column.append(value)
    return [np.array(column, float) for column in columns]


def format_points_csv(columns: dict) -> str:
    """CSV text of converted points: degrees to 1e-10 (0.01 mm), metres to 0.1 mm; NaN empty."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(columns)
    n = len(next(iter(columns.values())))
    for i in range(n):
        writer.writerow([_cell(name, column[i]) for name, column in columns.items()])
    return out.getvalue()


def _cell(name: str, value) -> str:
    if name in UTM_LABELS:
        return str(value)
    if np.isnan(value):
        return ""
    return f"{value:.10f}" if name in ("lat", "lon") else f"{value:.4f}"
