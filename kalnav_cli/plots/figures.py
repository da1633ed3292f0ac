"""The figure set of a run and its report: ``make_plots`` composes, renders and saves them.

Figures (file stem: content):

- ``fig17_2_path``: overhead path with position error ellipses (Kelly 1994 fig. 17.2);
- ``fig17_3_plane``: plane position, start and end, position fixes, truth (17.3);
- ``fig17_4_height``: height against time (17.4);
- ``fig17_5_yaw_rate`` ... ``fig17_9_speed``: yaw rate, yaw, roll, pitch, speed states
  against their sensors (17.5 to 17.9);
- ``sensor_<name>``: one per sensor of the ledger, its innovations and NIS;
- ``sigmas``: the state standard deviations;
- with truth, ``errors`` (state errors with +-2 sigma) and ``nees``.
"""

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from kalnav_cli.core.state import STATE_NAMES
from kalnav_cli.errors import KalnavError, LogFormatError
from kalnav_cli.io.writers import check_output_folder, write_run
from kalnav_cli.plots import diagnostics, ledger, signals, tracks
from kalnav_cli.plots.ellipse import default_spacing, path_distance
from kalnav_cli.plots.render import SAVE_METADATA, figure_bytes, fixed_style, new_figure
from kalnav_cli.plots.report import report_html
from kalnav_cli.run_folder import load_run

#: Default plot folder inside the run folder.
PLOT_DIR = "plots"

#: Name of the report page.
REPORT_NAME = "report.html"

_WIDE = (11.0, 5.5)


@dataclass(frozen=True)
class FigureSpec:
    """One figure: file stem, caption, size and grid, and how to draw it.

    ``draw(axes)`` draws into the (rows, cols) array of axes and returns notes on what is
    missing; ``label`` prefixes those notes.
    """

    name: str
    label: str
    caption: str
    draw: Callable
    size_in: tuple = _WIDE
    grid: tuple = (1, 1)


def _single(draw):
    return lambda axes: draw(axes[0, 0])


def _track_specs(run, probability, every_m):
    s, r, truth = run.states, run.residuals, run.truth
    spacing = every_m if every_m is not None else default_spacing(path_distance(s["x"], s["y"])[-1])
    truth_text = "; truth dashed" if truth is not None else ""
    zupt_text = ("zero-velocity periods shaded" if tracks.ZUPT_COLUMN in s
                 else "the states table has no zupt column, so zero-velocity periods are not marked")
    return [
        FigureSpec("fig17_2_path", "fig. 17.2 path",
                   f"Overhead path (x east, y north) with the {probability:.0%} position error ellipses every "
                   f"{spacing:g} m of travelled path; ellipses too small to see at this scale are magnified by the "
                   "factor in the legend (Kelly 1994 fig. 17.2).",
                   _single(lambda ax: tracks.plot_path(ax, s, run.covariance, probability, spacing)), (9.0, 8.0)),
        FigureSpec("fig17_3_plane", "fig. 17.3 plane",
                   f"Plane position with start and end, GPS and survey fixes (accepted dots, rejected ones marked "
                   f"by reason){truth_text} (fig. 17.3).",
                   _single(lambda ax: tracks.plot_plane(ax, s, r, truth)), (9.0, 8.0)),
        FigureSpec("fig17_4_height", "fig. 17.4 height",
                   f"Height z against time with its +-2 sigma band{truth_text}; {zupt_text} (fig. 17.4).",
                   _single(lambda ax: tracks.plot_height(ax, s, truth))),
    ]


def _signal_specs(run):
    s, r = run.states, run.residuals
    specs = [
        FigureSpec("fig17_5_yaw_rate", "fig. 17.5 yaw rate",
                   "Yaw-rate state against the gyro readings and the rate v tan(steer) / L implied by the steering "
                   "angle (v: speed state at the reading; L: wheelbase of the run's config) (fig. 17.5).",
                   _single(lambda ax: signals.plot_yaw_rate(ax, s, r, run.wheelbase_m))),
    ]
    for number, name, word, caption in (
        ("17.6", "yaw", "yaw", "Yaw state against compass and AHRS yaw, wrapped to [-180, 180) deg with the state "
                               "line broken at each wrap"),
        ("17.7", "roll", "roll", "Roll state against the AHRS roll"),
        ("17.8", "pitch", "pitch", "Pitch state against the AHRS pitch"),
        ("17.9", "v", "speed", "Speed state against the encoder and the Doppler (slant-corrected) speeds"),
    ):
        draw = _single(lambda ax, name=name: signals.plot_state_against_sensors(ax, s, r, name))
        specs.append(FigureSpec(f"fig{number.replace('.', '_')}_{word}", f"fig. {number} {word}",
                                f"{caption}; rejected readings marked by reason (fig. {number}).", draw))
    return specs


def _sensor_spec(run, sensor):
    r = run.residuals
    fields = ledger.fields_of(r, sensor)

    def draw(axes):
        notes = []
        for ax, field in zip(axes[:-1, 0], fields):
            notes += diagnostics.plot_innovations(ax, r, sensor, field)
        return notes + diagnostics.plot_nis(axes[-1, 0], r, sensor)

    type_name = r["type"][r["sensor"] == sensor][0]
    return FigureSpec(
        f"sensor_{sensor}", f"sensor_{sensor}",
        f"{sensor} ({type_name}): innovation of each field with +-2 innovation sigma, and the NIS of each reading "
        "with its 95% chi-square band and the gate; rejected readings marked by reason.",
        draw, (11.0, 2.6 * (len(fields) + 1)), (len(fields) + 1, 1),
    )


def _grid_of_states(draw_one):
    def draw(axes):
        notes = []
        for ax, name in zip(axes.ravel(), STATE_NAMES):
            notes += draw_one(ax, name)
        return notes

    return draw


def _diagnostic_specs(run):
    specs = [_sensor_spec(run, sensor) for sensor in ledger.sensor_names(run.residuals)]
    specs.append(FigureSpec("sigmas", "sigmas", "Filter standard deviation of each state over time.",
                            _grid_of_states(lambda ax, name: diagnostics.plot_sigma(ax, run.states, name)),
                            (11.0, 9.0), (4, 2)))
    calibration = run.summary.get("calibration_states")
    if calibration:
        specs.append(_calibration_spec(run.states, calibration))
    if run.truth is None:
        return specs
    comparison = diagnostics.compare_with_truth(run.states, run.covariance, run.truth)
    if comparison is None:
        raise LogFormatError(
            f"{run.truth_path}: truth covers t = {run.truth['t'][0]:g} to {run.truth['t'][-1]:g} s, "
            f"no state row of {run.run_dir} (t = {run.states['t'][0]:g} to {run.states['t'][-1]:g} s) inside it"
        )
    def draw_error(ax, name):
        i = STATE_NAMES.index(name)
        return diagnostics.plot_state_error(ax, comparison.t_s, comparison.errors[:, i], comparison.sigmas[:, i],
                                            name)

    def draw_nees(ax):
        return diagnostics.plot_nees(ax, comparison.t_s, comparison.nees) + comparison.notes

    specs.append(FigureSpec("errors", "errors", "Error of each state against truth with the filter's +-2 sigma "
                            "envelope (angle errors wrapped).", _grid_of_states(draw_error), (11.0, 9.0), (4, 2)))
    specs.append(FigureSpec("nees", "nees", "NEES of the 8-state error against truth with its two-sided 95% "
                            "chi-square band for 8 dof.", _single(draw_nees)))
    return specs


def _calibration_spec(states, calibration):
    """The convergence of the calibration states (summary ``calibration_states``), two a row."""
    names = list(calibration)

    def draw(axes):
        for ax in axes.ravel()[len(names):]:
            ax.set_visible(False)
        notes = []
        for ax, name in zip(axes.ravel(), names):
            entry = calibration[name]
            notes += diagnostics.plot_calibration_state(ax, states, name, entry["unit"], entry["scale_from_si"])
        return notes

    rows = (len(names) + 1) // 2
    return FigureSpec("calibration_states", "calibration states",
                      "Calibration states appended to the filter (sensor biases and scale errors) over time with "
                      "their +-2 sigma bands: how fast and how far the log determines each (seed 5).",
                      draw, (11.0, 2.4 * rows + 0.6), (rows, 2))


def figure_specs(run, probability=0.95, every_m=None) -> list:
    """Every figure of a run, in report order."""
    return _track_specs(run, probability, every_m) + _signal_specs(run) + _diagnostic_specs(run)


def make_plots(run_dir, truth=None, out_dir=None, fmt="png", probability=0.95, every_m=None, force=False,
               on_note=None) -> list:
    """Draw a run's figures and write them with ``report.html`` to a plot folder.

    Parameters
    ----------
    run_dir : str or Path
        Output folder of ``kalnav replay`` (Parquet or CSV tables).
    truth : str or Path or None
        Truth table of ``kalnav simulate``: adds the plane-figure overlay, errors and NEES.
    out_dir : str or Path or None
        Plot folder (default ``<run_dir>/plots``); written atomically.
    fmt : str
        Figure file format, ``png``, ``svg`` or ``pdf`` (the report embeds PNG).
    probability : float
        Probability of the position error ellipses, in (0, 1).
    every_m : float or None
        Path distance between ellipses (m, > 0); None chooses 30 to 60 ellipses.
    force : bool
        Replace a non-empty plot folder.
    on_note : callable or None
        Called with each note on what is missing (``'fig. 17.9 speed: no doppler readings in this run'``).

    Returns
    -------
    list of Path
        The written files (figures in report order, then ``report.html``).

    Raises
    ------
    KalnavError
        Bad arguments, an unreadable run folder or truth table (``LogFormatError``), or an
        unwritable plot folder (``OutputError``).
    """
    if fmt not in SAVE_METADATA:
        raise KalnavError(f"unknown figure format {fmt!r} (supported: {', '.join(SAVE_METADATA)})")
    if not 0.0 < probability < 1.0:
        raise KalnavError(f"ellipse probability must be in (0, 1), got {probability:g}")
    if every_m is not None and not 0.0 < every_m < math.inf:
        raise KalnavError(f"ellipse spacing (--ellipse-every) must be a finite distance > 0 m, got {every_m:g}")
    run = load_run(run_dir, truth)
    out_dir = Path(run_dir) / PLOT_DIR if out_dir is None else Path(out_dir)
    check_output_folder(out_dir, force, run.sources)  # refuse before drawing, not after
    notes = [f"sensor '{name}' is configured but has no readings" for name in run.summary.get("silent_sensors", [])]
    files, embedded = {}, []
    with fixed_style():
        for spec in figure_specs(run, probability, every_m):
            name = f"{spec.name}.{fmt}"
            figure_notes, files[name], png = draw_figure(spec, fmt)
            notes += [f"{spec.label}: {note}" for note in figure_notes]
            embedded.append((name, spec.caption, png))
    notes = list(dict.fromkeys(notes))
    files[REPORT_NAME] = report_html(run.run_dir.resolve().name, run.summary, run.manifest, embedded,
                                     notes).encode("utf-8")
    write_run(out_dir, {}, files, force=force, input_paths=run.sources)
    for note in notes if on_note is not None else ():
        on_note(note)
    return [out_dir / name for name in files]


def draw_figure(spec: FigureSpec, fmt: str):
    """Draw one figure (x axes shared, tick labels on the bottom row only).

    Returns
    -------
    notes : list of str
    file_bytes : bytes
        The figure as ``fmt``.
    png : bytes
        The figure as PNG (the same bytes when ``fmt`` is ``png``).
    """
    fig, axes = new_figure(*spec.size_in, *spec.grid, sharex=True)
    notes = spec.draw(axes)
    for ax in axes[:-1].ravel():
        ax.set_xlabel("")
        ax.tick_params(labelbottom=False)
    file_bytes = figure_bytes(fig, fmt)
    return notes, file_bytes, file_bytes if fmt == "png" else figure_bytes(fig, "png")
