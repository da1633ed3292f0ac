"""Track figures of Kelly 1994 section 17: overhead path with error ellipses (17.2), plane
position with the fixes (17.3) and height against time (17.4)."""

import numpy as np

from kalnav_cli.errors import KalnavError
from kalnav_cli.plots import ledger
from kalnav_cli.plots.artists import (
    STATE_COLOR,
    TRUTH_COLOR,
    TYPE_COLORS,
    annotate,
    finish,
    plot_readings,
    true_spans,
)
from kalnav_cli.plots.ellipse import (
    MAX_ELLIPSES,
    auto_magnification,
    default_spacing,
    ellipse_axes,
    ellipse_patch,
    ellipse_stations,
    path_distance,
)
from kalnav_cli.plots.units import axis_label

#: Sensor types whose readings are positions drawn on the plane figure.
FIX_TYPES = ("gps", "survey")

#: Name of the optional boolean states column marking zero-velocity (zup) periods.
ZUPT_COLUMN = "zupt"


def _mark_ends(ax, x_m, y_m):
    ax.plot(x_m[0], y_m[0], "o", ms=8, color="tab:green", label="start", zorder=5)
    ax.plot(x_m[-1], y_m[-1], "s", ms=8, color="tab:red", label="end", zorder=5)


def _plane_axes(ax, title):
    ax.set_aspect("equal", adjustable="datalim")
    finish(ax, title, axis_label("x"), axis_label("y"))


def plot_path(ax, states, covariance, probability=0.95, every_m=None, magnify=None) -> list:
    """Fig. 17.2: the estimated path with its position error ellipses.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
    states, covariance : mapping of column -> numpy.ndarray
        The run's state and covariance tables (same rows; SI units).
    probability : float
        Probability of each ellipse, in (0, 1).
    every_m : float or None
        Path distance between ellipses (m); None picks 1, 2, 2.5 or 5 x 10^k m for 30 to 60.
    magnify : float or None
        Factor on the semi-axes; None magnifies only ellipses too small to see at the path's
        scale (:func:`~kalnav_cli.plots.ellipse.auto_magnification`). The legend gives it.

    Returns
    -------
    list of str
        Notes on what could not be drawn (none for this figure).

    Raises
    ------
    KalnavError
        If ``every_m`` would draw more than :data:`~kalnav_cli.plots.ellipse.MAX_ELLIPSES`.
    """
    x, y = states["x"], states["y"]
    distance = path_distance(x, y)
    spacing = default_spacing(distance[-1]) if every_m is None else every_m
    stations = ellipse_stations(distance, spacing)
    if stations.size > MAX_ELLIPSES:
        raise KalnavError(
            f"an ellipse every {spacing:g} m of the {distance[-1]:.1f} m path gives {stations.size} ellipses "
            f"(at most {MAX_ELLIPSES}); choose a larger spacing"
        )
    covs = [[[covariance["P_x_x"][k], covariance["P_x_y"][k]], [covariance["P_x_y"][k], covariance["P_y_y"][k]]]
            for k in stations]
    semi_major = np.array([ellipse_axes(cov, probability)[0] for cov in covs])
    factor = auto_magnification(semi_major, spacing) if magnify is None else magnify
    ax.plot(x, y, "-", lw=1.0, color=STATE_COLOR, label="estimated path")
    for k, cov in zip(stations, covs):
        ax.add_patch(ellipse_patch((x[k], y[k]), cov, probability, factor, fill=False, edgecolor="tab:red", lw=0.8))
    scale_text = "to scale" if factor == 1.0 else f"semi-axes x{factor:g}"
    ax.plot([], [], "-", color="tab:red", lw=0.8,
            label=f"{probability:.0%} error ellipses every {spacing:g} m ({scale_text}; "
                  f"largest true semi-axis {semi_major.max():.2f} m)")
    _mark_ends(ax, x, y)
    title = f"Overhead path and {probability:.0%} position error ellipses"
    _plane_axes(ax, title + ("" if factor == 1.0 else f" (magnified x{factor:g})"))
    return []


def plot_plane(ax, states, residuals, truth=None) -> list:
    """Fig. 17.3: plane position with start and end, the position fixes and the truth.

    Fixes are the ``x``, ``y`` readings of every gps and survey sensor (a gps fix is the
    antenna position), accepted ones as dots and rejected ones marked by reason.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
    states, residuals : mapping of column -> numpy.ndarray
        The run's state table and residual ledger (nav frame: x east, y north; m).
    truth : mapping of column -> numpy.ndarray or None
        Truth table, drawn dashed.

    Returns
    -------
    list of str
        Notes: no GPS fixes, or a fix sensor whose readings were all rejected.
    """
    notes = []
    # the tracks above the (dense) fixes, the rejected fixes above both
    if truth is not None:
        ax.plot(truth["x"], truth["y"], "--", lw=1.0, color=TRUTH_COLOR, label="truth", zorder=3)
    ax.plot(states["x"], states["y"], "-", lw=1.0, color=STATE_COLOR, label="estimated path", zorder=3)
    for type_name in FIX_TYPES:
        for sensor in ledger.sensors_of_type(residuals, type_name):
            fixes, n_unpaired = ledger.position_fixes(residuals, sensor)
            size = 5.0 if type_name == "gps" else 12.0
            plot_readings(ax, fixes["x"], fixes["y"], fixes["accepted"], fixes["reason"], f"{sensor} fixes",
                          TYPE_COLORS[type_name], size, "o", rejected_color="tab:red")
            note = ledger.all_rejected_note(sensor, fixes)
            if note:
                notes.append(note)
            if n_unpaired:
                notes.append(f"{sensor}: {n_unpaired} reading(s) without both x and y not drawn")
    if not ledger.sensors_of_type(residuals, "gps"):
        notes.append("no GPS fixes in this run")
    _mark_ends(ax, states["x"], states["y"])
    _plane_axes(ax, "Plane position" + (" against truth" if truth is not None else ""))
    return annotate(ax, notes)


def plot_height(ax, states, truth=None) -> list:
    """Fig. 17.4: height (z up) against time with its 2-sigma band; zero-velocity periods
    shaded when the states table has a boolean ``zupt`` column (without one nothing is shaded).

    Parameters
    ----------
    ax : matplotlib.axes.Axes
    states : mapping of column -> numpy.ndarray
        The run's state table (m).
    truth : mapping of column -> numpy.ndarray or None
        Truth table, drawn dashed.

    Returns
    -------
    list of str
        Notes on what could not be drawn (none for this figure).
    """
    t, z = states["t"], states["z"]
    ax.fill_between(t, z - 2 * states["sigma_z"], z + 2 * states["sigma_z"], color=STATE_COLOR, alpha=0.2,
                    lw=0, label="state +-2 sigma")
    ax.plot(t, z, "-", lw=1.0, color=STATE_COLOR, label="z state")
    if truth is not None:
        ax.plot(truth["t"], truth["z"], "--", lw=1.0, color=TRUTH_COLOR, label="truth")
    if ZUPT_COLUMN in states:
        for i, (start, end) in enumerate(true_spans(t, states[ZUPT_COLUMN])):
            ax.axvspan(start, end, color="0.85", lw=0, label="zero-velocity period" if i == 0 else None)
    finish(ax, "Vertical position", "t (s)", axis_label("z"))
    return []

