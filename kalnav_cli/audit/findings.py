"""Audit findings: one dict per finding, ranked blocker > warning > info, then sensor, then time."""

import math
import numbers

from kalnav_cli.summary import FIELD_DISPLAY

#: Finding levels from worst to mildest.
LEVELS = ("blocker", "warning", "info")

#: How many items (gaps, jumps, intervals) a message lists before saying "and N more".
LISTED = 5


def finding(level: str, sensor, check: str, message: str, value=None, limit=None, t_s=None) -> dict:
    """One finding.

    Parameters
    ----------
    level : str
        One of :data:`LEVELS`.
    sensor : str or None
        The sensor it is about (None for a file or the whole log).
    check : str
        The check's id.
    message : str
        Readable, with the evidence (times in s, counts, values in display units).
    value, limit : float, list or None
        The figure tested and its threshold, SI units and radians.
    t_s : float or None
        Time of the first evidence (s); used for ranking.
    """
    return {
        "level": level,
        "sensor": sensor,
        "check": check,
        "message": message,
        "value": _plain(value),
        "limit": _plain(limit),
        "t_s": _plain(t_s),
    }


def ranked(findings) -> list:
    """Findings sorted by level (blocker first), sensor name (None first), time, check, message."""

    def key(f):
        t = -math.inf if f["t_s"] is None else f["t_s"]
        return LEVELS.index(f["level"]), f["sensor"] or "", t, f["check"], f["message"]

    return sorted(findings, key=key)


def display(field: str, value_si: float) -> str:
    """A field value in display units (degrees for angles): ``'30.0 deg'``."""
    unit, factor = FIELD_DISPLAY[field]
    return f"{value_si * factor:.3g} {unit}"


def listed(items: list) -> str:
    """The first :data:`LISTED` items joined by ``'; '``, with ``'; and N more'`` after them."""
    text = "; ".join(items[:LISTED])
    extra = len(items) - LISTED
    return text + (f"; and {extra} more" if extra > 0 else "")


def _plain(value):
    """Floats and ints as plain Python numbers (non-finite -> None), lists element-wise."""
    if value is None or isinstance(value, (str, bool)):
        return value
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, numbers.Integral):
        return int(value)
    number = float(value)
    return number if math.isfinite(number) else None
