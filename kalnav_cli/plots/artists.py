"""Drawing pieces shared by the figures: reading markers, notes, wrap breaks, shaded spans."""

import numpy as np
from matplotlib.lines import Line2D

#: Colour of each plotted sensor, by sensor type (several sensors of one type cycle shades).
TYPE_COLORS = {
    "encoder": "tab:orange",
    "doppler": "tab:green",
    "steering": "tab:purple",
    "gyro": "tab:red",
    "compass": "tab:brown",
    "ahrs": "tab:cyan",
    "gps": "tab:olive",
    "survey": "tab:pink",
}

#: Smallest marker size (points) in legends, so that small data dots stay visible there.
LEGEND_MARKER_SIZE = 6.0

#: Colour of state estimates and of truth.
STATE_COLOR = "tab:blue"
TRUTH_COLOR = "black"

#: Marker of rejected readings by reason; reasons not listed get the last one.
REASON_MARKERS = {
    "gated": "x",
    "discarded_low_speed": "1",
    "disabled": "|",
    "duplicate": "+",
    "not_finite": "4",
    "missing": "3",
    "innovation_invalid": "2",
}


def plot_readings(ax, x, y, accepted, reasons, label: str, color: str, size: float = 4.0, marker: str = ".",
                  rejected_color=None):
    """Accepted readings as ``marker`` and rejected ones with the marker of their reason
    (gated opaque, other reasons faint; in ``rejected_color``, default ``color``) above them;
    points with a NaN coordinate are not drawn.

    Parameters
    ----------
    x, y, accepted, reasons : numpy.ndarray, shape (n,)
        Coordinates in display units (time and value, or east and north), the filter's
        decisions and the ledger reasons.
    """
    n_ok = int(accepted.sum())
    # dense dots are rasterised in SVG and PDF files (no effect on PNG), keeping them small
    ax.plot(x[accepted], y[accepted], marker, ms=size * 0.5, color=color, label=f"{label} ({n_ok} accepted)",
            rasterized=True)
    rejected = ~accepted & np.isfinite(x) & np.isfinite(y)
    for reason in sorted(set(reasons[rejected])):
        mine = rejected & (reasons == reason)
        ax.plot(x[mine], y[mine], REASON_MARKERS.get(reason, "2"), ms=size, mew=0.8, color=rejected_color or color,
                alpha=0.9 if reason == "gated" else 0.4, label=f"{label} rejected: {reason} ({int(mine.sum())})",
                zorder=4)


def annotate(ax, notes: list) -> list:
    """Write ``notes`` (what is missing from the figure) in a box in the axes; return them."""
    if notes:
        ax.text(
            0.01, 0.98, "\n".join(notes), transform=ax.transAxes, ha="left", va="top", fontsize=8,
            bbox={"boxstyle": "round", "facecolor": "lightyellow", "edgecolor": "0.6", "alpha": 0.9},
        )
    return notes


def break_at_wraps(t_s, angle_deg):
    """A line's points with a NaN inserted wherever the angle wraps (steps over 180 deg), so
    no false +-180 deg jump is drawn. Returns the new (t, angle) arrays."""
    cut = np.flatnonzero(np.abs(np.diff(angle_deg)) > 180.0) + 1
    return np.insert(t_s, cut, np.nan), np.insert(angle_deg, cut, np.nan)


#: A gap between readings longer than this many median intervals breaks a band or line.
GAP_FACTOR = 10.0


def break_at_gaps(t_s, *values):
    """The points with a NaN inserted wherever readings pause for more than :data:`GAP_FACTOR`
    median intervals (a GPS outage), so a band or line is not bridged across the gap.
    Returns the new ``(t, *values)`` arrays."""
    dt = np.diff(t_s)
    if dt.size == 0:
        return (t_s, *values)
    cut = np.flatnonzero(dt > GAP_FACTOR * max(float(np.median(dt)), 1e-9)) + 1
    return (np.insert(t_s, cut, np.nan), *(np.insert(v, cut, np.nan) for v in values))


def true_spans(t_s, flag):
    """``(start, end)`` times of each run of True in ``flag`` (end = the run's last time)."""
    padded = np.concatenate([[False], np.asarray(flag, dtype=bool), [False]])
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return [(float(t_s[a]), float(t_s[b - 1])) for a, b in zip(edges[::2], edges[1::2])]


def finish(ax, title: str, xlabel: str, ylabel: str, legend: str = "inside"):
    """Title, axis labels, grid and, when anything is labelled, a legend ``"inside"`` the axes
    (best place), ``"outside"`` (to the right) or ``"none"``."""
    ax.set_title(title)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, lw=0.4, alpha=0.6)
    if legend == "none" or not ax.get_legend_handles_labels()[0]:
        return
    if legend == "outside":
        shown = ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0.0)
    else:
        shown = ax.legend(loc="best", fontsize=8)
    for handle in shown.legend_handles:
        if isinstance(handle, Line2D):
            handle.set_markersize(max(handle.get_markersize(), LEGEND_MARKER_SIZE))
