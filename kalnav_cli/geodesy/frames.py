"""The nav frame of a georeferenced run, and conversions into and out of it with PROJ (pyproj).

A :class:`NavFrame` is either a local tangent plane (``"enu"``: x east, y north, z up, metres,
from a WGS-84 origin; SPEC 10.3) or UTM in one zone (``"utm"``: x easting, y northing, z
ellipsoidal height, metres, EPSG:326zz north / 327zz south; SPEC 10.5). Geodetic coordinates
are WGS-84 (EPSG:4979: latitude, longitude in degrees, ellipsoidal height in metres), ECEF is
EPSG:4978. :mod:`kalnav_cli.geodesy.series` holds SPEC 10's own formulas, which the tests hold
to 1 mm of these.

Every conversion is vectorised over arrays of points. A NaN height gives a NaN z (a fix that is
horizontal only): its x, y are then those of the point at the origin's height (ENU; an error of
about distance * height error / 6400 km, 1.6 cm at 1 km and 100 m) or exact (UTM).
"""

from dataclasses import asdict, dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

from kalnav_cli.errors import KalnavError
from kalnav_cli.geodesy.series import utm_zone, wrap_lon_deg

if TYPE_CHECKING:
    from pyproj import Transformer  # imported where used: a replay without geodetic fixes never needs it

DATUM = "WGS84"
#: EPSG codes: WGS-84 geographic 3D (lat, lon, ellipsoidal height) and geocentric (ECEF).
EPSG_GEODETIC, EPSG_ECEF = 4979, 4978
KINDS = ("enu", "utm")


def utm_epsg(zone: int, southern: bool) -> int:
    """EPSG code of WGS-84 / UTM ``zone`` (1..60): 326zz north, 327zz south."""
    return (32700 if southern else 32600) + int(zone)


@dataclass(frozen=True)
class NavFrame:
    """The nav frame: kind, WGS-84 origin and, for UTM, its zone and hemisphere.

    Attributes
    ----------
    kind : str
        ``"enu"`` (tangent plane at the origin) or ``"utm"`` (grid of ``utm_zone``).
    origin_lat_deg, origin_lon_deg : float
        WGS-84 latitude and longitude of the origin, deg (longitude in -180..180).
    origin_height_m : float
        Ellipsoidal height of the origin, m (ENU z = 0 there; unused by UTM).
    utm_zone : int or None
        1..60 for ``"utm"``; None for ``"enu"``.
    southern : bool
        UTM southern hemisphere (false northing 10,000,000 m); False for ``"enu"``.
    """

    kind: str
    origin_lat_deg: float
    origin_lon_deg: float
    origin_height_m: float
    utm_zone: "int | None" = None
    southern: bool = False

    def __post_init__(self):
        if self.kind not in KINDS:
            raise KalnavError(f"nav frame kind {self.kind!r} is not one of {', '.join(KINDS)}")
        if not (-90.0 <= self.origin_lat_deg <= 90.0 and -180.0 <= self.origin_lon_deg <= 180.0
                and np.isfinite(self.origin_height_m)):
            raise KalnavError(f"nav frame origin ({self.origin_lat_deg}, {self.origin_lon_deg}, "
                              f"{self.origin_height_m}) is not a latitude, longitude (deg) and height (m)")
        if self.kind == "utm" and not (isinstance(self.utm_zone, int) and 1 <= self.utm_zone <= 60):
            raise KalnavError(f"a utm nav frame needs utm_zone in 1..60, got {self.utm_zone!r}")
        if self.kind == "enu" and (self.utm_zone is not None or self.southern):
            raise KalnavError("an enu nav frame has no utm_zone or hemisphere")

    @classmethod
    def at(cls, kind: str, lat_deg: float, lon_deg: float, height_m: float, zone: "int | None" = None):
        """The frame of ``kind`` at an origin; UTM in ``zone`` or, when None, the origin's zone
        (Norway and Svalbard exceptions included), hemisphere by the origin's latitude."""
        lat_deg, lon_deg, height_m = float(lat_deg), float(wrap_lon_deg(lon_deg)), float(height_m)
        if kind != "utm":
            return cls(kind, lat_deg, lon_deg, height_m)
        zone = int(utm_zone(lat_deg, lon_deg)) if zone is None else int(zone)
        return cls(kind, lat_deg, lon_deg, height_m, zone, lat_deg < 0)

    @property
    def epsg(self) -> "int | None":
        """EPSG code of the UTM grid, None for ENU."""
        return utm_epsg(self.utm_zone, self.southern) if self.kind == "utm" else None

    def geodetic_to_nav(self, lat_deg, lon_deg, height_m):
        """WGS-84 latitude, longitude (deg), ellipsoidal height (m) -> nav x, y, z (m), arrays."""
        lat, lon, h = _arrays(lat_deg, lon_deg, height_m)
        if self.kind == "utm":
            x, y = _transformer(EPSG_GEODETIC, self.epsg).transform(lon, lat)
            return np.asarray(x, float), np.asarray(y, float), h
        flat = np.where(np.isnan(h), self.origin_height_m, h)
        x, y, z = _topocentric(self.origin_lat_deg, self.origin_lon_deg, self.origin_height_m, True).transform(
            lon, lat, flat)
        return np.asarray(x, float), np.asarray(y, float), np.where(np.isnan(h), np.nan, z)

    def nav_to_geodetic(self, x, y, z):
        """Nav x, y, z (m) -> WGS-84 latitude, longitude (deg), ellipsoidal height (m), arrays.

        A NaN z gives a NaN height, the latitude and longitude being those at z = 0.
        """
        x, y, z = _arrays(x, y, z)
        if self.kind == "utm":
            lon, lat = _transformer(self.epsg, EPSG_GEODETIC).transform(x, y)
            return np.asarray(lat, float), np.asarray(lon, float), z
        lon, lat, h = _topocentric(self.origin_lat_deg, self.origin_lon_deg, self.origin_height_m, True).transform(
            x, y, np.where(np.isnan(z), 0.0, z), direction="INVERSE")
        return np.asarray(lat, float), np.asarray(lon, float), np.where(np.isnan(z), np.nan, h)

    def ecef_to_nav(self, x_m, y_m, z_m):
        """ECEF X, Y, Z (m) -> nav x, y, z (m); r_n = R_e2n (r - r0) for ENU (SPEC 10.3)."""
        x_m, y_m, z_m = _arrays(x_m, y_m, z_m)
        if self.kind == "utm":
            return self.geodetic_to_nav(*ecef_to_geodetic(x_m, y_m, z_m))
        x, y, z = _topocentric(self.origin_lat_deg, self.origin_lon_deg, self.origin_height_m, False).transform(
            x_m, y_m, z_m)
        return np.asarray(x, float), np.asarray(y, float), np.asarray(z, float)

    def utm_to_nav(self, easting_m, northing_m, height_m, zone: int, southern: bool):
        """UTM easting, northing (m) of ``zone``/hemisphere and ellipsoidal height (m) -> nav x, y, z.

        In the frame's own zone and hemisphere the grid coordinates are taken as they are.
        """
        easting_m, northing_m, height_m = _arrays(easting_m, northing_m, height_m)
        if self.kind == "utm" and (int(zone), bool(southern)) == (self.utm_zone, self.southern):
            return easting_m, northing_m, height_m
        lon, lat = _transformer(utm_epsg(zone, southern), EPSG_GEODETIC).transform(easting_m, northing_m)
        return self.geodetic_to_nav(lat, lon, height_m)

    def outside_zone(self, lat_deg, lon_deg) -> np.ndarray:
        """True for each point outside the frame's UTM zone or hemisphere (standard zone rules,
        Norway and Svalbard included); all False for ENU and for NaN points."""
        lat, lon, _ = _arrays(lat_deg, lon_deg, 0.0)
        if self.kind != "utm":
            return np.zeros(lat.shape, bool)
        known = ~(np.isnan(lat) | np.isnan(lon))
        safe_lat, safe_lon = np.where(known, lat, 0.0), np.where(known, lon, 0.0)
        other = (utm_zone(safe_lat, safe_lon) != self.utm_zone) | ((safe_lat < 0) != self.southern)
        return known & other

    def to_dict(self) -> dict:
        """The manifest entry: the fields, datum and EPSG codes used."""
        return asdict(self) | {"datum": DATUM, "epsg_geodetic": EPSG_GEODETIC, "epsg_ecef": EPSG_ECEF,
                               "epsg_utm": self.epsg}

    @classmethod
    def from_dict(cls, d: dict) -> "NavFrame":
        """The frame of a :meth:`to_dict` entry (a run's ``manifest.json`` ``nav_frame``)."""
        if d.get("datum", DATUM) != DATUM:
            raise KalnavError(f"nav frame datum {d['datum']!r} is not {DATUM}")
        zone = d.get("utm_zone")
        return cls(d["kind"], float(d["origin_lat_deg"]), float(d["origin_lon_deg"]), float(d["origin_height_m"]),
                   None if zone is None else int(zone), bool(d.get("southern", False)))


def zone_exit_warning(frame: NavFrame, t_s, lat_deg, lon_deg, label: str) -> "str | None":
    """A warning naming how many points leave a UTM frame's zone and the first time, or None.

    Parameters
    ----------
    frame : NavFrame
    t_s, lat_deg, lon_deg : numpy.ndarray, shape (n,)
        Time (s) and WGS-84 position (deg) of each point.
    label : str
        What the points are (starts the message, e.g. ``"sensor 'gps'"``).
    """
    outside = frame.outside_zone(lat_deg, lon_deg)
    if not outside.any():
        return None
    first = float(np.min(np.asarray(t_s, float)[outside]))
    hemisphere = "S" if frame.southern else "N"
    return (f"{label}: {int(outside.sum())} fix(es) outside the nav frame's UTM zone {frame.utm_zone}{hemisphere} "
            f"(first at t = {first:.3f} s); they are projected in zone {frame.utm_zone} all the same, "
            "with a grid scale and convergence that grow away from its central meridian")


def geodetic_to_ecef(lat_deg, lon_deg, height_m):
    """WGS-84 latitude, longitude (deg), ellipsoidal height (m) -> ECEF X, Y, Z (m), arrays."""
    lat, lon, h = _arrays(lat_deg, lon_deg, height_m)
    x, y, z = _transformer(EPSG_GEODETIC, EPSG_ECEF).transform(lon, lat, h)
    return np.asarray(x, float), np.asarray(y, float), np.asarray(z, float)


def ecef_to_geodetic(x_m, y_m, z_m):
    """ECEF X, Y, Z (m) -> WGS-84 latitude, longitude (deg), ellipsoidal height (m), arrays."""
    x_m, y_m, z_m = _arrays(x_m, y_m, z_m)
    lon, lat, h = _transformer(EPSG_ECEF, EPSG_GEODETIC).transform(x_m, y_m, z_m)
    return np.asarray(lat, float), np.asarray(lon, float), np.asarray(h, float)


def geodetic_to_utm(lat_deg, lon_deg, zone: int, southern: bool):
    """WGS-84 latitude, longitude (deg) -> easting, northing (m) in ``zone``/hemisphere, arrays."""
    lat, lon, _ = _arrays(lat_deg, lon_deg, 0.0)
    e, n = _transformer(EPSG_GEODETIC, utm_epsg(zone, southern)).transform(lon, lat)
    return np.asarray(e, float), np.asarray(n, float)


def utm_to_geodetic(easting_m, northing_m, zone: int, southern: bool):
    """Easting, northing (m) in ``zone``/hemisphere -> WGS-84 latitude, longitude (deg), arrays."""
    e, n, _ = _arrays(easting_m, northing_m, 0.0)
    lon, lat = _transformer(utm_epsg(zone, southern), EPSG_GEODETIC).transform(e, n)
    return np.asarray(lat, float), np.asarray(lon, float)


def _arrays(a, b, c):
    """Three coordinates as float arrays of one broadcast shape."""
    return tuple(np.array(v, float) for v in np.broadcast_arrays(a, b, c))


@lru_cache(maxsize=64)
def _transformer(source: int, target: int) -> "Transformer":
    """The PROJ transformation between two EPSG codes, axes in x/lon-first order."""
    from pyproj import Transformer  # here: a replay without geodetic fixes never imports pyproj (0.06 s)

    return Transformer.from_crs(f"EPSG:{source}", f"EPSG:{target}", always_xy=True)


@lru_cache(maxsize=64)
def _topocentric(lat0_deg: float, lon0_deg: float, h0_m: float, from_geodetic: bool) -> "Transformer":
    """PROJ's topocentric conversion (ECEF -> ENU at the origin, SPEC 10.3), after the
    geodetic -> ECEF step (``cart``) when ``from_geodetic``."""
    from pyproj import Transformer  # here: as in _transformer

    topocentric = f"+step +proj=topocentric +ellps=WGS84 +lat_0={lat0_deg!r} +lon_0={lon0_deg!r} +h_0={h0_m!r}"
    cart = "+step +proj=cart +ellps=WGS84 " if from_geodetic else ""
    return Transformer.from_pipeline(f"+proj=pipeline {cart}{topocentric}")
