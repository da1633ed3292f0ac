"""Display units of plots: angles in degrees, everything else in its SI unit."""

import math

from kalnav_cli.core.state import STATE_NAMES, STATE_UNITS

#: Degrees per radian.
DEG_PER_RAD = math.degrees(1.0)

#: SI unit of each state and of each measurement field (the fields share the state names,
#: plus the road-wheel angle of the steering encoder).
SI_UNITS = {**dict(zip(STATE_NAMES, STATE_UNITS)), "steer": "rad"}

#: Axis-label name of each state and field.
LABELS = {
    "x": "x east",
    "y": "y north",
    "z": "z up",
    "v": "speed",
    "pitch": "pitch",
    "roll": "roll",
    "yaw": "yaw",
    "wz": "yaw rate",
    "steer": "road-wheel angle",
}

_DISPLAY = {"rad": ("deg", DEG_PER_RAD), "rad/s": ("deg/s", DEG_PER_RAD)}


def display(name: str):
    """Display unit and scale from SI of a state or field name.

    Returns
    -------
    unit : str
        ``"deg"`` or ``"deg/s"`` for angles and rates, else the SI unit (``""`` if unknown).
    scale : float
        Factor taking the SI value to the display unit.
    """
    unit = SI_UNITS.get(name, "")
    return _DISPLAY.get(unit, (unit, 1.0))


def axis_label(name: str, prefix: str = "") -> str:
    """``'<prefix><label> (<unit>)'`` for a state or field, e.g. ``'sigma yaw (deg)'``."""
    unit, _ = display(name)
    text = f"{prefix}{LABELS.get(name, name)}"
    return f"{text} ({unit})" if unit else text
