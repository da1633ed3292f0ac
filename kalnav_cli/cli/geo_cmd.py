"""``kalnav geo``: convert points between geodetic, ECEF, UTM and local ENU coordinates."""

from pathlib import Path

import click
import numpy as np

SYSTEMS = ("geodetic", "ecef", "utm", "enu")


@click.command("geo", context_settings={"ignore_unknown_options": True})
@click.option("--from", "source", type=click.Choice(SYSTEMS), required=True,
              help="System of the input points: geodetic (lat, lon deg, height m; WGS-84), ecef (m), "
                   "utm (easting, northing, height m; needs --zone), enu (east, north, up m; needs --origin).")
@click.option("--to", "target", type=click.Choice(SYSTEMS), required=True, help="System of the output.")
@click.option("--origin", metavar="LAT,LON[,H]", default=None, help="ENU origin: latitude, longitude (deg), height (m).")
@click.option("--zone", type=click.IntRange(1, 60), default=None,
              help="UTM zone of utm input; for utm output, the zone to project in (default: each point's own).")
@click.option("--south", is_flag=True, help="The --zone is in the southern hemisphere.")
@click.option("--input", "input_path", type=click.Path(exists=True, dir_okay=False), default=None,
              help="CSV with a header naming the input columns (lat,lon,height | ecef_x,ecef_y,ecef_z | "
                   "easting,northing,height | east,north,up).")
@click.option("--output", "output_path", type=click.Path(dir_okay=False), default=None,
              help="Write the CSV here instead of to stdout.")
@click.argument("point", nargs=-1, type=float)
def geo(source, target, origin, zone, south, input_path, output_path, point):
    """Convert POINT (the numbers of one point) or the rows of --input between coordinate systems.

    Example: kalnav geo --from geodetic --to utm 51.5 -0.12 45
    """
    from kalnav_cli.errors import KalnavError
    from kalnav_cli.geodesy.convert import (
        convert_points, format_points_csv, parse_origin, points_from_values, read_points_csv,
    )

    from kalnav_cli.io.writers import write_text_atomically

    if bool(point) == bool(input_path):
        raise KalnavError("give either the numbers of one point or --input FILE")
    if input_path and output_path and Path(output_path).resolve() == Path(input_path).resolve():
        raise KalnavError(f"--output {output_path}: is the --input; the points are never written over their input")
    if input_path:
        points = read_points_csv(Path(input_path).read_text(encoding="utf-8"), source, input_path)
        where, first = f"{input_path}: row", 2
    else:
        points = points_from_values(point, source)
        where, first = "point", 1
    if target in ("ecef", "enu") and target != source and np.isnan(points[2]).any():
        # a point without its height (or up) is horizontal only: it has no ECEF or ENU coordinates
        raise KalnavError(f"{where} {first + int(np.flatnonzero(np.isnan(points[2]))[0])}: no "
                          f"{'up' if source == 'enu' else 'height'}, which {target} coordinates need")
    origin_deg = parse_origin(origin) if origin is not None else None
    text = format_points_csv(convert_points(points, source, target, origin_deg, zone, south, where, first))
    if output_path:
        write_text_atomically(Path(output_path), text)
        click.echo(f"kalnav: wrote {output_path}")
    else:
        click.echo(text, nl=False)
