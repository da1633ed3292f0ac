"""Figures of ``kalnav calibrate --report``: the steering fit and its residuals, the yaw error
against heading, the speed scale per alignment window (each reads only the arrays of
:attr:`kalnav_cli.calibrate.CalibrationRun.figures`, SI units, rad; drawn in degrees), and the
augmented filter's calibration states over time (:attr:`~kalnav_cli.calibrate.CalibrationRun.filter`)."""

import numpy as np

from kalnav_cli.plots.diagnostics import plot_calibration_state
from kalnav_cli.plots.render import figure_bytes, fixed_style, new_figure

_DEG = 180.0 / np.pi


def steering_figure(name: str, arrays: dict) -> bytes:
    """Reading against the reference road-wheel angle with the fitted curve; residuals below (PNG)."""
    alpha, reading, fitted = (arrays[k] * _DEG for k in ("alpha_rad", "reading_rad", "fitted_rad"))
    order = np.argsort(alpha)
    with fixed_style():
        fig, axes = new_figure(6.5, 5.5, rows=2, sharex=True)
        top, bottom = axes[:, 0]
        top.plot(alpha, reading, ".", ms=2, alpha=0.4, label="readings")
        top.plot(alpha[order], fitted[order], "-", color="C3", label="fit b + (1+k) a + c3 a^3")
        top.set(ylabel="reading (deg)", title=f"{name}: reading vs atan(L wz / v)")
        top.legend(loc="upper left")
        bottom.plot(alpha, reading - fitted, ".", ms=2, alpha=0.4)
        bottom.axhline(0.0, color="k", lw=0.8)
        bottom.set(xlabel="reference road-wheel angle (deg)", ylabel="residual (deg)")
        return figure_bytes(fig, "png")


def heading_figure(name: str, arrays: dict) -> bytes:
    """The fitted yaw error ``bias + dev(psi)`` over heading, with the readings' errors against a
    reference yaw when there is one (PNG)."""
    with fixed_style():
        fig, axes = new_figure(6.5, 3.5)
        ax = axes[0, 0]
        if arrays["psi_rad"].size:
            ax.plot(arrays["psi_rad"] * _DEG, arrays["error_rad"] * _DEG, ".", ms=2, alpha=0.3,
                    label="reading - reference yaw")
        ax.plot(arrays["curve_psi_rad"] * _DEG, arrays["curve_rad"] * _DEG, "-", color="C3",
                label="fit: bias + deviation")
        ax.set(xlabel="yaw (deg, 0 = north, CCW)", ylabel="yaw error (deg)", xlim=(-180, 180),
               title=f"{name}: yaw error against heading")
        ax.legend(loc="upper right")
        return figure_bytes(fig, "png")


def speed_windows_figure(name: str, arrays: dict) -> bytes:
    """Scale error of each alignment window with its 1-sigma bar, at the window's middle (PNG)."""
    with fixed_style():
        fig, axes = new_figure(6.5, 3.0)
        ax = axes[0, 0]
        middle = (arrays["start_s"] + arrays["end_s"]) / 2.0
        ax.errorbar(middle, arrays["scale_error"] * 100.0, yerr=arrays["sigma"] * 100.0, fmt="o", ms=3)
        ax.set(xlabel="time (s)", ylabel="scale error (%)", title=f"{name}: scale error per window vs GPS")
        return figure_bytes(fig, "png")


def filter_states_figure(t, tracks: dict, estimates: dict) -> bytes:
    """Each calibration state of the augmented filter over time with its +-2 sigma band, two a
    row (PNG); ``tracks``: name -> (value, sigma) in SI, ``estimates``: the summary's entries
    (their display unit and factor)."""
    names = list(tracks)
    rows = (len(names) + 1) // 2
    with fixed_style():
        fig, axes = new_figure(11.0, 2.4 * rows + 0.6, rows=rows, cols=2, sharex=True)
        for ax in axes.ravel()[len(names):]:
            ax.set_visible(False)
        for ax, name in zip(axes.ravel(), names):
            value, sigma = tracks[name]
            plot_calibration_state(ax, {"t": t, name: value, f"sigma_{name}": sigma}, name,
                                   estimates[name]["unit"], estimates[name]["scale_from_si"])
        return figure_bytes(fig, "png")


def report_images(figures: dict, filter_run=None) -> dict:
    """The calibration report's figures, file name -> PNG bytes.

    Parameters
    ----------
    figures : dict
        ``steering``, ``heading`` and ``speed_windows``: sensor name -> the arrays its fit was
        made on (``CalibrationRun.figures`` of :mod:`kalnav_cli.calibrate`).
    filter_run : object or None
        The augmented filter pass (``t``, ``tracks``, ``estimates``), or None when there was none.
    """
    images = {}
    for name, arrays in figures["steering"].items():
        images[f"steering_{name}.png"] = steering_figure(name, arrays)
    for name, arrays in figures["heading"].items():
        images[f"heading_{name}.png"] = heading_figure(name, arrays)
    for name, arrays in figures["speed_windows"].items():
        images[f"speed_windows_{name}.png"] = speed_windows_figure(name, arrays)
    if filter_run is not None:
        images["calibration_states.png"] = filter_states_figure(filter_run.t, filter_run.tracks, filter_run.estimates)
    return images
