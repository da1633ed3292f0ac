"""Scoring a run's track against a reference trajectory (``kalnav evaluate``).

The reference is a table (CSV or Parquet) with a time column ``t`` (s, the log's time base) and
either ``x, y`` (nav-frame metres, x east, y north; ``z`` may be present) or ``lat, lon``
(WGS-84 degrees; ``height`` optional, m, ellipsoidal), and optionally ``valid`` (bool or 0/1).
A lat/lon reference is converted into the run's nav frame (the manifest's ``nav_frame``,
:class:`kalnav_cli.geodesy.frames.NavFrame`); a missing height (column or cell) is taken as the
frame origin's, which in an ENU frame moves the horizontal position by distance x height error /
6400 km (8 mm at 1 km and 50 m). ``z`` and ``height`` are not scored.

The reference's clock may differ from the run's: ``time_offset_s`` is added to its times (a
reference row at ``t`` is compared with the track at ``t + time_offset_s``), as a sensor's
``time_offset_s`` is added to its readings' (a reference recorded with a sensor whose clock the
config shifts takes that sensor's offset). The window is on the run's clock.

Alignment: none beyond time. The nav frame is absolute (GPS fixes put the track in it), so no
rigid-body fit is made: a fit would hide a constant offset or a rotation the track really has.
The track (states ``t, x, y`` and the covariance's ``P_x_x, P_x_y, P_y_y``) is interpolated
linearly in time to each reference time inside its span ``[t_first, t_last]``.

Each reference row falls in exactly one class, in this order: ``invalid`` (``valid`` false),
``outside_window`` (a ``window = (t0, t1)`` was given and ``t`` is not in it),
``outside_span`` (outside the track's span), or ``scored``. The horizontal error of a scored
row is ``e = r_track(t) - r_ref(t)`` (x, y). Metrics: RMS, max and its time, the final error,
the distance travelled along the scored reference rows (sum of the straight segments between
them) and the final error as a percentage of it, the error at each distance checkpoint (the
first scored row at or past every ``checkpoint_m`` of that distance), and the coverage: the
fraction of scored rows inside the track's ``probability`` error ellipse,
``e^T P_xy^-1 e <= chi2inv(probability, 2)``, counted over the rows whose P_xy is positive
definite (a relative-navigation start has P_xy = 0).

numpy only; tables read through :mod:`kalnav_cli.io`.
"""

from pathlib import Path

import numpy as np

from kalnav_cli.core.chi2 import chi2_quantile
from kalnav_cli.core.state import X, Y, covariance_column
from kalnav_cli.errors import KalnavError, LogFormatError
from kalnav_cli.io import read_table
from kalnav_cli.run_folder import load_run

#: What the report says of the alignment.
ALIGNMENT = "none: the nav frame is absolute; the track is interpolated linearly in time to each reference time"

#: The error-ellipse entries of the covariance table.
P_COLUMNS = {"xx": covariance_column(X, X), "xy": covariance_column(X, Y), "yy": covariance_column(Y, Y)}

_LOCAL, _GEODETIC = ("x", "y"), ("lat", "lon")


def evaluate(run_dir, reference_path, window=None, probability=0.95, checkpoint_m=100.0, time_offset_s=0.0) -> dict:
    """Score a run folder's horizontal track against a reference trajectory.

    Parameters
    ----------
    run_dir : str or Path
        Output folder of ``kalnav replay``.
    reference_path : str or Path
        Reference table (see the module docstring for its columns).
    window : (float, float) or None
        Score only the reference rows with ``t0 <= t <= t1`` (s).
    probability : float
        Probability of the error ellipse of the coverage, in (0, 1).
    checkpoint_m : float
        Distance (m, > 0) between the error checkpoints.
    time_offset_s : float
        Added to the reference's times (s, finite): the offset that puts its clock on the run's.

    Returns
    -------
    dict
        JSON-ready, deterministic: ``run_dir``, ``reference``, ``reference_coordinates``
        (``"x, y"`` or ``"lat, lon"``), ``alignment``, ``reference_time_offset_s``, ``window_s`` (``[t0, t1]`` or None),
        ``probability``, ``track_span_s``, ``scored_span_s``, ``rows`` (``total``, ``invalid``,
        ``outside_window``, ``outside_span``, ``scored``), ``horizontal`` (``rms_m``, ``max_m``,
        ``max_t_s``, ``final_m``, ``final_t_s``, ``distance_m``, ``final_percent_of_distance``
        (None over no distance), ``coverage`` (None without a positive-definite P),
        ``coverage_rows``, ``coverage_d2_limit``) and ``checkpoints`` (``every_m`` and
        ``points``: ``distance_m``, ``t_s``, ``error_m``, ``percent_of_distance``).

    Raises
    ------
    KalnavError
        An unreadable run folder or reference (missing columns, bad values, time not
        increasing; the message names the file, row and column), a lat/lon reference for a run
        without a nav frame, a bad window, probability, checkpoint or time offset, or no reference row to
        score.
    """
    if not 0.0 < probability < 1.0:
        raise KalnavError(f"probability (--probability): expected a value in (0, 1), got {probability}")
    if not (np.isfinite(checkpoint_m) and checkpoint_m > 0.0):
        raise KalnavError(f"checkpoint_m (--checkpoint-m): expected a distance > 0 m, got {checkpoint_m}")
    if not np.isfinite(time_offset_s):
        raise KalnavError(f"time_offset_s (--time-offset): expected a finite offset in s, got {time_offset_s}")
    if window is not None and not (np.all(np.isfinite(window)) and window[0] <= window[1]):
        raise KalnavError(f"window (--window): expected (t0, t1) with t0 <= t1, both finite, got {tuple(window)}")
    run = load_run(run_dir)
    reference_path = Path(reference_path)
    t_ref, r_ref, valid, coordinates = read_reference(reference_path, run.manifest.get("nav_frame"))
    # on the run's clock
    t_ref = t_ref + time_offset_s

    t_track = np.asarray(run.states["t"], dtype=float)
    span = (float(t_track[0]), float(t_track[-1]))
    in_window = np.ones(t_ref.size, bool) if window is None else (t_ref >= window[0]) & (t_ref <= window[1])
    in_span = (t_ref >= span[0]) & (t_ref <= span[1])
    scored = valid & in_window & in_span
    rows = {"total": int(t_ref.size), "invalid": int(np.sum(~valid)),
            "outside_window": int(np.sum(valid & ~in_window)), "outside_span": int(np.sum(valid & in_window & ~in_span)),
            "scored": int(np.sum(scored))}
    if not scored.any():
        within = "" if window is None else f" and the window {window[0]:g} to {window[1]:g} s"
        raise KalnavError(f"{reference_path}: no valid reference row inside the track's span "
                          f"{span[0]:g} to {span[1]:g} s{within} ({rows['invalid']} invalid, "
                          f"{rows['outside_window']} outside the window, {rows['outside_span']} outside the span)")

    t = t_ref[scored]
    track = np.column_stack([np.interp(t, t_track, np.asarray(run.states[name], dtype=float)) for name in ("x", "y")])
    P = {key: np.interp(t, t_track, np.asarray(run.covariance[column], dtype=float))
         for key, column in P_COLUMNS.items()}
    # e = r_track(t) - r_ref(t), horizontal
    e = track - r_ref[scored]
    error = np.hypot(e[:, 0], e[:, 1])
    # distance along the reference: s_k = sum of |r_i - r_(i-1)| up to row k
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(r_ref[scored], axis=0).T))])
    inside, defined = _inside_ellipse(e, P, probability)
    return {
        "run_dir": str(run_dir),
        "reference": str(reference_path),
        "reference_coordinates": ", ".join(coordinates),
        "alignment": ALIGNMENT,
        "reference_time_offset_s": float(time_offset_s),
        "window_s": None if window is None else [float(window[0]), float(window[1])],
        "probability": float(probability),
        "track_span_s": list(span),
        "scored_span_s": [float(t[0]), float(t[-1])],
        "rows": rows,
        "horizontal": _horizontal(t, error, s, inside, defined, probability),
        "checkpoints": {"every_m": float(checkpoint_m), "points": _checkpoints(t, error, s, checkpoint_m)},
    }


def read_reference(path: Path, nav_frame):
    """A reference table's times, nav-frame horizontal positions and validity.

    Parameters
    ----------
    path : Path
    nav_frame : dict or None
        The run manifest's ``nav_frame`` entry (needed for a lat/lon reference).

    Returns
    -------
    t : numpy.ndarray, shape (n,)
        Time (s), strictly increasing.
    r : numpy.ndarray, shape (n, 2)
        x east, y north (m) in the nav frame.
    valid : numpy.ndarray of bool, shape (n,)
    coordinates : tuple of str
        The position columns read: ``("x", "y")`` or ``("lat", "lon")``.

    Raises
    ------
    KalnavError
        Missing or ambiguous columns, non-numeric or non-finite values in a valid row, a
        ``valid`` column that is not bool or 0/1, time not strictly increasing (the row is
        named, counting data rows from 1), or lat/lon without a nav frame.
    """
    if not path.is_file():
        raise LogFormatError(f"{path}: no such reference file")
    frame = read_table(path)
    has = {name: name in frame.columns for name in (*_LOCAL, *_GEODETIC)}
    if "t" not in frame.columns:
        raise LogFormatError(f"{path}: missing column 't'")
    if all(has[c] for c in _LOCAL) and all(has[c] for c in _GEODETIC):
        raise LogFormatError(f"{path}: has both x, y and lat, lon columns; keep one pair")
    coordinates = next((pair for pair in (_LOCAL, _GEODETIC) if all(has[c] for c in pair)), None)
    if coordinates is None:
        raise LogFormatError(f"{path}: expected columns x, y (nav-frame metres) or lat, lon (degrees) "
                             f"beside t; found {', '.join(map(str, frame.columns))}")
    if len(frame) == 0:
        raise LogFormatError(f"{path}: no rows")
    valid = _valid_column(path, frame)
    t = _numbers(path, frame, "t", np.ones(len(frame), bool))
    bad = np.flatnonzero(~(np.diff(t) > 0))
    if bad.size:
        raise LogFormatError(f"{path}: row {bad[0] + 2}: column 't' does not increase")
    first, second = (_numbers(path, frame, name, valid) for name in coordinates)
    if coordinates == _LOCAL:
        return t, np.column_stack([first, second]), valid, coordinates
    return t, _geodetic_to_nav(path, frame, nav_frame, first, second, valid), valid, coordinates


def _geodetic_to_nav(path, frame, nav_frame, lat_deg, lon_deg, valid):
    """x, y (m) of lat/lon reference rows in the run's nav frame, shape (n, 2); NaN where not valid."""
    if nav_frame is None:
        raise KalnavError(f"{path}: reference in lat/lon needs the run's nav_frame, and the run's manifest.json has "
                          "none (its GPS fixes were given in nav-frame metres); give the reference as x, y")
    from kalnav_cli.geodesy.frames import NavFrame

    # a NaN height (column or cell absent) puts the point at the frame origin's height
    height_m = (_numbers(path, frame, "height", np.zeros(len(frame), bool)) if "height" in frame.columns
                else np.full(len(frame), np.nan))
    x, y, _ = NavFrame.from_dict(nav_frame).geodetic_to_nav(lat_deg[valid], lon_deg[valid], height_m[valid])
    r = np.full((len(frame), 2), np.nan)
    r[valid] = np.column_stack([x, y])
    return r


def _valid_column(path, frame) -> np.ndarray:
    if "valid" not in frame.columns:
        return np.ones(len(frame), bool)
    column = frame["valid"].to_numpy()
    if column.dtype == bool:
        return column
    if column.dtype.kind in "iuf":
        ok = np.isin(column, (0, 1))
    else:  # e.g. a CSV column of true/false with empty cells
        ok = np.array([isinstance(value, (bool, np.bool_)) for value in column])
    if not ok.all():
        row = int(np.flatnonzero(~ok)[0])
        value = column[row].item() if isinstance(column[row], np.generic) else column[row]
        raise LogFormatError(f"{path}: row {row + 1}: column 'valid': expected true/false or 0/1, got {value!r}")
    return column.astype(bool)


def _numbers(path, frame, name, needed) -> np.ndarray:
    """Column ``name`` as float; it must be numeric and finite on the ``needed`` rows."""
    column = frame[name].to_numpy()
    if column.dtype.kind == "b":
        raise LogFormatError(f"{path}: column {name!r}: expected numbers, got {column.dtype} values")
    if column.dtype.kind not in "iuf":
        # text among the numbers (a CSV column with a word in it): a row that is not needed may
        # hold anything
        values = np.full(column.shape[0], np.nan)
        for row, value in enumerate(column):
            try:
                values[row] = float(value)
            except (TypeError, ValueError):
                if needed[row]:
                    raise LogFormatError(f"{path}: row {row + 1}: column {name!r}: not a number: {value!r}") from None
        column = values
    column = column.astype(float)
    bad = np.flatnonzero(needed & ~np.isfinite(column))
    if bad.size:
        raise LogFormatError(f"{path}: row {bad[0] + 1}: column {name!r}: not a finite number ({column[bad[0]]})")
    return column


def _inside_ellipse(e, P, probability):
    """Whether each error is inside the P-probability ellipse of its 2x2 covariance, and where
    that is defined (P positive definite); shapes (k,)."""
    det = P["xx"] * P["yy"] - P["xy"] ** 2
    defined = (P["xx"] > 0.0) & (det > 0.0)
    safe = np.where(defined, det, 1.0)
    # d^2 = e^T P^-1 e, P^-1 = [[P_yy, -P_xy], [-P_xy, P_xx]] / det
    d2 = (P["yy"] * e[:, 0] ** 2 - 2.0 * P["xy"] * e[:, 0] * e[:, 1] + P["xx"] * e[:, 1] ** 2) / safe
    return defined & (d2 <= chi2_quantile(probability, 2)), defined


def _horizontal(t, error, s, inside, defined, probability) -> dict:
    worst = int(np.argmax(error))
    distance = float(s[-1])
    n_defined = int(np.sum(defined))
    return {
        # RMS = sqrt(mean(|e|^2))
        "rms_m": float(np.sqrt(np.mean(error ** 2))),
        "max_m": float(error[worst]),
        "max_t_s": float(t[worst]),
        "final_m": float(error[-1]),
        "final_t_s": float(t[-1]),
        "distance_m": distance,
        "final_percent_of_distance": float(100.0 * error[-1] / distance) if distance > 0.0 else None,
        "coverage": float(np.sum(inside) / n_defined) if n_defined else None,
        "coverage_rows": n_defined,
        "coverage_d2_limit": float(chi2_quantile(probability, 2)),
    }


#: Most distance checkpoints a report holds.
MAX_CHECKPOINTS = 100_000


def _checkpoints(t, error, s, checkpoint_m) -> list:
    n = s[-1] // checkpoint_m
    if n > MAX_CHECKPOINTS:
        raise KalnavError(f"checkpoint_m (--checkpoint-m): {checkpoint_m:g} m gives {n:.3g} checkpoints over the "
                          f"{s[-1]:.6g} m travelled (at most {MAX_CHECKPOINTS:,})")
    marks = checkpoint_m * np.arange(1, int(n) + 1)
    first = np.searchsorted(s, marks, side="left")  # first row with s >= mark
    return [{"distance_m": float(mark), "t_s": float(t[k]), "error_m": float(error[k]),
             "percent_of_distance": float(100.0 * error[k] / mark)} for mark, k in zip(marks, first)]


def markdown(report: dict) -> str:
    """The report of :func:`evaluate` as Markdown (metres, seconds)."""
    h, rows, p = report["horizontal"], report["rows"], report["probability"]
    window = report["window_s"]
    percent = "-" if h["final_percent_of_distance"] is None else f"{h['final_percent_of_distance']:.3f} %"
    coverage = "-" if h["coverage"] is None else f"{h['coverage']:.3f} ({h['coverage_rows']} rows)"
    lines = [
        "# kalnav evaluate",
        "",
        f"- run: {report['run_dir']}; reference: {report['reference']} ({report['reference_coordinates']})",
        f"- alignment: {report['alignment']}",
        *([f"- reference times shifted by {report['reference_time_offset_s']:+g} s onto the run's clock"]
          if report["reference_time_offset_s"] else []),
        f"- window: {'none' if window is None else f'{window[0]:g} to {window[1]:g} s'}; scored "
        f"{report['scored_span_s'][0]:.3f} to {report['scored_span_s'][1]:.3f} s (track "
        f"{report['track_span_s'][0]:.3f} to {report['track_span_s'][1]:.3f} s)",
        f"- reference rows: {rows['total']}; scored {rows['scored']}, invalid {rows['invalid']}, outside the window "
        f"{rows['outside_window']}, outside the track's span {rows['outside_span']}",
        "",
        "| horizontal error | value |",
        "| --- | --- |",
        f"| RMS | {h['rms_m']:.3f} m |",
        f"| max | {h['max_m']:.3f} m at t = {h['max_t_s']:.3f} s |",
        f"| final | {h['final_m']:.3f} m at t = {h['final_t_s']:.3f} s |",
        f"| distance travelled (reference) | {h['distance_m']:.1f} m |",
        f"| final error / distance | {percent} |",
        f"| inside the {p * 100:g}% ellipse | {coverage} |",
        "",
    ]
    points = report["checkpoints"]["points"]
    if points:
        lines += [f"## Error at distance checkpoints (every {report['checkpoints']['every_m']:g} m)", "",
                  "| distance (m) | t (s) | error (m) | % of distance |", "| --- | --- | --- | --- |"]
        lines += [f"| {c['distance_m']:g} | {c['t_s']:.3f} | {c['error_m']:.3f} | {c['percent_of_distance']:.3f} |"
                  for c in points]
        lines.append("")
    return "\n".join(lines)
