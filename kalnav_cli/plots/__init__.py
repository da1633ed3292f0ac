"""Figures and a one-file report from a run folder (``kalnav plot``); reads output tables only.

- :func:`make_plots` draws a run's figure set and writes it with ``report.html``; it reads the
  run folder with :func:`kalnav_cli.run_folder.load_run` (re-exported here as :func:`load_run`).
- The drawing functions draw into axes they are given, from table columns (dicts of arrays):
  :func:`plot_path`, :func:`plot_plane`, :func:`plot_height` (Kelly 1994 fig. 17.2-17.4),
  :func:`plot_yaw_rate` and :func:`plot_state_against_sensors` (17.5-17.9),
  :func:`plot_innovations`, :func:`plot_nis`, :func:`plot_sigma`, :func:`plot_state_error`,
  :func:`plot_nees`.
"""

from kalnav_cli.plots.diagnostics import (
    compare_with_truth,
    plot_innovations,
    plot_nees,
    plot_nis,
    plot_sigma,
    plot_state_error,
)
from kalnav_cli.plots.ellipse import ellipse_axes, ellipse_patch
from kalnav_cli.plots.figures import make_plots
from kalnav_cli.plots.signals import plot_state_against_sensors, plot_yaw_rate
from kalnav_cli.plots.tracks import plot_height, plot_path, plot_plane
from kalnav_cli.run_folder import load_run

__all__ = [
    "compare_with_truth",
    "ellipse_axes",
    "ellipse_patch",
    "load_run",
    "make_plots",
    "plot_height",
    "plot_innovations",
    "plot_nees",
    "plot_nis",
    "plot_path",
    "plot_plane",
    "plot_sigma",
    "plot_state_against_sensors",
    "plot_state_error",
    "plot_yaw_rate",
]
