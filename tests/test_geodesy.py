"""Geodesy (SPEC 10): reference points, round trips, southern hemisphere, zone edges, SPEC's
series against PROJ, the NavFrame API and ``kalnav geo``."""

import math

import numpy as np
import pytest
from click.testing import CliRunner

from kalnav_cli.cli.main import cli
from kalnav_cli.config import schema
from kalnav_cli.errors import KalnavError
from kalnav_cli.geodesy import NavFrame, series, zone_exit_warning
from kalnav_cli.geodesy.convert import COLUMNS, convert_points, parse_origin, read_points_csv
from kalnav_cli.geodesy.frames import ecef_to_geodetic, geodetic_to_ecef, geodetic_to_utm, utm_to_geodetic

MM = 1e-3
#: one degree of latitude, m (to express angle errors as lengths)
DEG_M = 111_320.0


# --- published reference points -------------------------------------------------------------

def test_ecef_of_points_on_the_axes_is_a_and_b():
    """Equator/prime meridian at (a, 0, 0), 90E at (0, a, 0), the pole at (0, 0, b) with
    b = 6356752.314245 m (SPEC 10): both the PROJ path and SPEC's formulas."""
    lat, lon, h = np.array([0.0, 0.0, 90.0, -90.0]), np.array([0.0, 90.0, 0.0, 0.0]), np.zeros(4)
    expected = np.array([[6378137.0, 0, 0], [0, 6378137.0, 0], [0, 0, 6356752.314245], [0, 0, -6356752.314245]])
    np.testing.assert_allclose(np.column_stack(geodetic_to_ecef(lat, lon, h)), expected, atol=1e-6)
    np.testing.assert_allclose(np.column_stack(series.geodetic_to_ecef(np.radians(lat), np.radians(lon), h)),
                               expected, atol=1e-6)


def test_utm_reference_points():
    """45N 15E is on zone 33's central meridian: E 500000, N 4982950.4 (0.9996 x the meridian arc
    4984944.38 m); the Eiffel Tower 48.8582N 2.2945E is '31 N 448251 5411932' (movable-type.co.uk,
    truncated metres)."""
    e, n = geodetic_to_utm(45.0, 15.0, 33, False)
    assert abs(e - 500000.0) < MM and abs(n - 4982950.4) < 0.05
    assert abs(series.meridian_arc(math.radians(45.0)) * series.K0 - n) < MM
    e, n = geodetic_to_utm(48.8582, 2.2945, 31, False)
    assert (math.floor(e), math.floor(n)) == (448251, 5411932)
    assert series.utm_zone(48.8582, 2.2945) == 31 and series.latitude_band(48.8582) == "U"


def test_southern_hemisphere_uses_the_10000_km_false_northing():
    """Cape Town 33.9249S 18.4241E: zone 34H south; the northing is 10,000 km minus the distance
    south of the equator, the same point in the northern grid is exactly 10,000 km less."""
    lat, lon = -33.9249, 18.4241
    assert series.utm_zone(lat, lon) == 34 and series.latitude_band(lat) == "H"
    e_s, n_s = geodetic_to_utm(lat, lon, 34, True)
    e_n, n_n = geodetic_to_utm(lat, lon, 34, False)
    assert abs(e_s - e_n) < 1e-9 and abs(n_s - n_n - 10_000_000.0) < 1e-6 and 6_200_000 < n_s < 6_300_000
    back = utm_to_geodetic(e_s, n_s, 34, True)
    assert abs(back[0] - lat) * DEG_M < MM and abs(back[1] - lon) * DEG_M < MM
    se, sn = series.geodetic_to_utm(math.radians(lat), math.radians(lon), 34, True)
    assert abs(se - e_s) < MM and abs(sn - n_s) < MM


# --- zones and bands (SPEC 10.4) -----------------------------------------------------------------

def test_zone_edges_and_the_norway_and_svalbard_exceptions():
    lat = [0, 0, 0, 0, 0, 56, 56, 63.9, 64, 55.9, 72, 72, 72, 72, 72, 72, 71.9]
    lon = [-180, -174.0001, 179.9999, 180, 6, 2.9999, 3, 11.9, 5, 5, 8.9999, 9, 20.9999, 21, 33, 41.9, 9]
    expected = [1, 1, 60, 1, 32, 31, 32, 32, 31, 31, 31, 33, 33, 35, 37, 37, 32]
    assert series.utm_zone(lat, lon).tolist() == expected
    # 0..360 E longitudes (the seed's form) give the zone of the wrapped longitude
    assert series.utm_zone(0, 357.0) == series.utm_zone(0, -3.0) == 30
    # central meridians 6z - 183 (the seed's 6z + 173 for z <= 30 is E38)
    assert series.central_meridian_deg(np.array([1, 30, 31, 60])).tolist() == [-177, -3, 3, 177]


def test_latitude_bands():
    assert [series.latitude_band(v) for v in (-80, -72.01, -72, 0, 7.99, 8, 71.99, 72, 84)] == \
        ["C", "C", "D", "N", "N", "P", "W", "X", "X"]
    assert series.latitude_band(-80.01) == "" and series.latitude_band(84.01) == ""
    assert "I" not in series.BANDS and "O" not in series.BANDS and len(series.BANDS) == 20


# --- SPEC's series against PROJ ------------------------------------------------------------------

GRID_LAT = np.linspace(-80.0, 84.0, 83)
GRID_DLON = np.linspace(-3.0, 3.0, 13)


@pytest.mark.parametrize("zone", [1, 31, 60])
def test_spec_tm_series_agree_with_proj_to_1_mm(zone):
    """SPEC 10.5/10.6 (constants corrected) against EPSG:326zz/327zz within 3 deg of the central
    meridian, 80S to 84N: forward and inverse within 1 mm."""
    lat, dlon = np.meshgrid(GRID_LAT, GRID_DLON)
    lon = series.central_meridian_deg(zone) + dlon
    south = lat < 0
    e, n = np.empty(lat.shape), np.empty(lat.shape)
    for s in (False, True):
        e[south == s], n[south == s] = geodetic_to_utm(lat[south == s], lon[south == s], zone, s)
    se, sn = series.geodetic_to_utm(np.radians(lat), np.radians(lon), zone, south)
    assert np.abs(se - e).max() < MM and np.abs(sn - n).max() < MM
    ilat, ilon = series.utm_to_geodetic(e, n, zone, south)
    assert np.abs(np.degrees(ilat) - lat).max() * DEG_M < MM
    assert (np.abs(series.wrap_lon_deg(np.degrees(ilon) - lon)) * np.cos(np.radians(lat))).max() * DEG_M < MM


def test_spec_ecef_and_bowring_agree_with_proj_and_round_trip():
    """SPEC 10.1 against EPSG:4979 -> 4978 and Bowring (10.2) back, heights -400 m .. 9 km,
    poles included, within 1 mm (the round trip far inside)."""
    lat, lon = np.meshgrid(np.linspace(-90, 90, 37), np.linspace(-180, 175, 72))
    h = np.linspace(-400.0, 9000.0, lat.size).reshape(lat.shape)
    x, y, z = geodetic_to_ecef(lat, lon, h)
    sx, sy, sz = series.geodetic_to_ecef(np.radians(lat), np.radians(lon), h)
    assert max(np.abs(sx - x).max(), np.abs(sy - y).max(), np.abs(sz - z).max()) < MM
    blat, blon, bh = series.ecef_to_geodetic(x, y, z)
    assert np.abs(bh - h).max() < MM and np.abs(np.degrees(blat) - lat).max() * DEG_M < MM
    plat, plon, ph = ecef_to_geodetic(x, y, z)
    assert np.abs(ph - h).max() < MM and np.abs(plat - lat).max() * DEG_M < MM


def test_spec_enu_agrees_with_the_nav_frame():
    """SPEC 10.3 r_n = R_e2n (r - r0) against PROJ's topocentric conversion, 20 km around."""
    frame = NavFrame.at("enu", 49.0, 8.4, 110.0)
    lat, lon = np.meshgrid(np.linspace(48.9, 49.1, 9), np.linspace(8.25, 8.55, 9))
    h = np.full(lat.shape, 250.0)
    expected = np.column_stack([v.ravel() for v in frame.geodetic_to_nav(lat, lon, h)])
    ecef = series.geodetic_to_ecef(np.radians(lat), np.radians(lon), h)
    spec = series.ecef_to_enu(*ecef, math.radians(49.0), math.radians(8.4), 110.0)
    assert np.abs(np.column_stack([v.ravel() for v in spec]) - expected).max() < MM
    assert np.allclose(frame.geodetic_to_nav(49.0, 8.4, 110.0), 0.0, atol=1e-6)


# --- NavFrame -----------------------------------------------------------------------------------

def test_nav_frame_round_trips_to_under_1_mm_in_both_kinds():
    rng = np.random.default_rng(3)
    lat = -33.9 + rng.uniform(-0.2, 0.2, 200)
    lon = 18.4 + rng.uniform(-0.2, 0.2, 200)
    h = rng.uniform(-20, 500, 200)
    for frame in (NavFrame.at("enu", -33.9, 18.4, 10.0), NavFrame.at("utm", -33.9, 18.4, 10.0)):
        x, y, z = frame.geodetic_to_nav(lat, lon, h)
        blat, blon, bh = frame.nav_to_geodetic(x, y, z)
        assert np.abs(blat - lat).max() * DEG_M < MM and np.abs(blon - lon).max() * DEG_M < MM
        assert np.abs(bh - h).max() < MM
        np.testing.assert_allclose(np.column_stack(frame.ecef_to_nav(*geodetic_to_ecef(lat, lon, h))),
                                   np.column_stack((x, y, z)), atol=MM, rtol=0)
        e, n = geodetic_to_utm(lat, lon, 34, True)
        np.testing.assert_allclose(np.column_stack(frame.utm_to_nav(e, n, h, 34, True)), np.column_stack((x, y, z)),
                                   atol=MM, rtol=0)
    assert NavFrame.at("utm", -33.9, 18.4, 10.0) == NavFrame("utm", -33.9, 18.4, 10.0, 34, True)


def test_a_fix_without_height_is_horizontal():
    """NaN height -> z NaN; x, y as at the origin's height (ENU) or exact (UTM)."""
    enu = NavFrame.at("enu", 49.0, 8.4, 110.0)
    x, y, z = enu.geodetic_to_nav([49.01], [8.41], [np.nan])
    ref = enu.geodetic_to_nav([49.01], [8.41], [110.0])
    assert np.isnan(z[0]) and abs(x[0] - ref[0][0]) < 1e-9 and abs(y[0] - ref[1][0]) < 1e-9
    utm = NavFrame.at("utm", 49.0, 8.4, 110.0)
    x, y, z = utm.geodetic_to_nav([49.01], [8.41], [np.nan])
    assert np.isnan(z[0]) and (x[0], y[0]) == tuple(v[0] for v in utm.geodetic_to_nav([49.01], [8.41], [900.0])[:2])


def test_to_dict_records_datum_and_epsg_and_round_trips():
    frame = NavFrame.at("utm", 60.0, 5.0, 12.5)
    d = frame.to_dict()
    assert d == {"kind": "utm", "origin_lat_deg": 60.0, "origin_lon_deg": 5.0, "origin_height_m": 12.5,
                 "utm_zone": 32, "southern": False, "datum": "WGS84", "epsg_geodetic": 4979, "epsg_ecef": 4978,
                 "epsg_utm": 32632}
    assert NavFrame.from_dict(d) == frame
    enu = NavFrame.at("enu", -10.0, 200.0, 0.0)
    assert enu.origin_lon_deg == -160.0 and enu.to_dict()["epsg_utm"] is None
    assert NavFrame.from_dict(enu.to_dict()) == enu
    with pytest.raises(KalnavError, match="datum 'ED50' is not WGS84"):
        NavFrame.from_dict(d | {"datum": "ED50"})
    with pytest.raises(KalnavError, match="utm_zone in 1..60, got 61"):
        NavFrame("utm", 0.0, 0.0, 0.0, 61)


def test_zone_exit_warning_counts_and_names_the_first_time():
    frame = NavFrame.at("utm", 48.0, 11.9, 500.0)  # zone 32 (6E-12E)
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    lat = np.array([48.0, 48.0, 48.0, -0.1, np.nan])
    lon = np.array([11.9, 12.05, 12.2, 11.0, np.nan])
    assert frame.outside_zone(lat, lon).tolist() == [False, True, True, True, False]
    message = zone_exit_warning(frame, t, lat, lon, "sensor 'gps'")
    assert message.startswith("sensor 'gps': 3 fix(es) outside the nav frame's UTM zone 32N (first at t = 1.000 s)")
    assert zone_exit_warning(frame, t[:1], lat[:1], lon[:1], "x") is None
    assert zone_exit_warning(NavFrame.at("enu", 48.0, 11.9, 0.0), t, lat, lon, "x") is None


# --- kalnav geo ----------------------------------------------------------------------------------

def test_convert_points_between_every_pair_round_trips():
    lat, lon, h = np.array([51.5, -33.9]), np.array([-0.12, 18.4]), np.array([45.0, 7.0])
    origin = (51.0, 0.0, 0.0)
    for target in ("ecef", "utm", "enu"):
        out = convert_points((lat, lon, h), "geodetic", target, origin_deg=origin, zone=30 if target == "utm" else None)
        back = convert_points([out[c] for c in COLUMNS[target]], target, "geodetic", origin_deg=origin, zone=30)
        assert np.abs(back["lat"] - lat).max() * DEG_M < MM, target
        assert np.abs(back["height"] - h).max() < MM, target
    own = convert_points((lat, lon, h), "geodetic", "utm")
    assert own["zone"].tolist() == [30, 34] and own["band"].tolist() == ["U", "H"]
    assert own["hemisphere"].tolist() == ["N", "S"]
    with pytest.raises(KalnavError, match="ENU coordinates need an origin"):
        convert_points((lat, lon, h), "geodetic", "enu")
    with pytest.raises(KalnavError, match="UTM input needs its zone"):
        convert_points((lat, lon, h), "utm", "geodetic")


def test_parse_origin_and_csv_errors():
    assert parse_origin("51.5, -0.12, 45") == (51.5, -0.12, 45.0) and parse_origin("1,2") == (1.0, 2.0, 0.0)
    with pytest.raises(KalnavError, match="origin '95,0': expected LAT,LON"):
        parse_origin("95,0")
    with pytest.raises(KalnavError, match="p.csv: missing column\\(s\\) height for geodetic points"):
        read_points_csv("lat,lon\n1,2\n", "geodetic", "p.csv")
    with pytest.raises(KalnavError, match="p.csv: row 3, column 'lon': not a number: 'x'"):
        read_points_csv("lat,lon,height\n1,2,3\n4,x,6\n", "geodetic", "p.csv")


def test_kalnav_geo_point_and_csv(tmp_path):
    runner = CliRunner()
    result = runner.invoke(cli, ["geo", "--from", "geodetic", "--to", "utm", "51.5", "-0.12", "45"])
    assert result.exit_code == 0, result.output
    assert result.output == "easting,northing,height,zone,band,hemisphere\n699889.8070,5709362.2928,45.0000,30,U,N\n"
    source = tmp_path / "in.csv"
    source.write_text("east,north,up\n0,0,0\n100,0,\n", encoding="utf-8")
    out = tmp_path / "out.csv"
    result = runner.invoke(cli, ["geo", "--from", "enu", "--to", "geodetic", "--origin", "45,15,100",
                                 "--input", str(source), "--output", str(out)])
    assert result.exit_code == 0, result.output
    lines = out.read_text(encoding="utf-8").splitlines()
    assert lines[:2] == ["lat,lon,height", "45.0000000000,15.0000000000,100.0000"]
    lat, lon, height = lines[2].split(",")
    assert height == "" and abs((float(lon) - 15.0) * DEG_M * math.cos(math.radians(45)) - 100.0) < 0.5
    result = runner.invoke(cli, ["geo", "--from", "geodetic", "--to", "enu", "1", "2", "3"])
    assert result.exit_code == 1 and "ENU coordinates need an origin" in result.output


@pytest.mark.parametrize("args,text,message", [
    (["nan", "0", "0"], None, "the point's lat is nan: the numbers must be finite"),
    (["51", "0"], None, "point 1: no height, which ecef coordinates need"),
    (["95", "0", "0"], None, "point 1: latitude 95 deg is outside -90..90 (lat 95, lon 0, height 0)"),
    ([], "lat,lon,height\n51.5,,45\n", "in.csv: row 2, column 'lon': not a number: ''"),
    ([], "lat,lon,height\n51.5,0,45\n51,inf,2\n", "in.csv: row 3, column 'lon': not a finite number: 'inf'"),
    ([], "lat,lon,height\n51.5,0,45\n51,1,\n", "in.csv: row 3: no height, which ecef coordinates need"),
    ([], "lat,lon,height\n51.5,0,45\n95,1,3\n",
     "in.csv: row 3: latitude 95 deg is outside -90..90 (lat 95, lon 1, height 3)"),
])
def test_kalnav_geo_refuses_points_it_cannot_convert_naming_them(tmp_path, monkeypatch, args, text, message):
    monkeypatch.chdir(tmp_path)
    if text is not None:
        (tmp_path / "in.csv").write_text(text, encoding="utf-8")
        args = ["--input", "in.csv"]
    result = CliRunner().invoke(cli, ["geo", "--from", "geodetic", "--to", "ecef", *args, "--output", "out.csv"])
    assert result.exit_code == 1 and result.stderr == f"kalnav: error: {message}\n"
    assert not (tmp_path / "out.csv").exists()


def test_kalnav_geo_never_writes_over_its_input_and_makes_the_output_folder(tmp_path):
    source = tmp_path / "in.csv"
    source.write_text("lat,lon,height\n51.5,0,45\n", encoding="utf-8")
    runner = CliRunner()
    result = runner.invoke(cli, ["geo", "--from", "geodetic", "--to", "ecef", "--input", str(source), "--output",
                                 str(source)])
    assert result.exit_code == 1 and "is the --input; the points are never written over their input" in result.stderr
    assert source.read_text(encoding="utf-8") == "lat,lon,height\n51.5,0,45\n"
    out = tmp_path / "new" / "folder" / "out.csv"
    result = runner.invoke(cli, ["geo", "--from", "geodetic", "--to", "ecef", "--input", str(source), "--output",
                                 str(out)])
    assert result.exit_code == 0 and out.read_text(encoding="utf-8").startswith("ecef_x,ecef_y,ecef_z\n3978676.5438,0.0000,")
    assert [p.name for p in out.parent.iterdir()] == ["out.csv"]  # no staging file left


def test_gps_coordinate_fields_are_the_geo_columns():
    """The log field names of a converted gps sensor are the `kalnav geo` CSV columns."""
    for name, fields in schema.GPS_COORDINATE_FIELDS.items():
        assert fields == (("x", "y", "z") if name == "nav" else COLUMNS[name])
