"""Figures with the Agg canvas, a fixed style and byte-reproducible files.

Nothing here touches pyplot or its global figure list. Inside :func:`fixed_style` the rc
parameters are matplotlib's defaults (whatever a user's matplotlibrc says) plus
:data:`STYLE`; saved files carry no dates, tool versions or random ids.
"""

import io
from contextlib import contextmanager

import matplotlib
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

#: Output formats and the metadata that keeps their bytes fixed.
SAVE_METADATA = {
    "png": {"Software": None},
    "svg": {"Date": None},
    "pdf": {"CreationDate": None, "ModDate": None},
}

#: rc parameters on top of matplotlib's defaults (``svg.hashsalt`` fixes the SVG ids).
STYLE = {
    "svg.hashsalt": "kalnav",
    "figure.dpi": 100,
    "savefig.dpi": 100,
    "font.size": 9,
    "axes.titlesize": 10,
    "axes.formatter.useoffset": False,
}


@contextmanager
def fixed_style():
    """rc parameters set to matplotlib's defaults plus :data:`STYLE`, restored on exit."""
    with matplotlib.rc_context():
        matplotlib.rcdefaults()
        matplotlib.rcParams.update(STYLE)
        yield


def new_figure(width_in: float, height_in: float, rows: int = 1, cols: int = 1, sharex: bool = False):
    """A figure on the Agg canvas with a grid of axes (constrained layout), x axes shared
    when ``sharex``.

    Returns
    -------
    fig : matplotlib.figure.Figure
    axes : numpy.ndarray of Axes, shape (rows, cols)
    """
    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False, sharex=sharex)
    return fig, axes


def figure_bytes(fig, fmt: str) -> bytes:
    """The figure saved as ``png``, ``svg`` or ``pdf`` with fixed metadata."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format=fmt, metadata=SAVE_METADATA[fmt])
    return buffer.getvalue()
