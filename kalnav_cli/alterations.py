"""What-if runs without editing the log: withhold readings, shift sensor clocks, add noise.

``kalnav replay --drop S --only S,S --outage S:T0-T1 --decimate S:N --time-offset S:SECONDS
--noise S:SIGMA --noise-seed N`` is parsed by :func:`parse_alterations` into an
:class:`Alterations`, which :func:`apply_alterations` turns into each reading's event time and
a mask of the readings to withhold, and :func:`add_noise` applies to the converted readings.
Withheld readings are not removed: the replay ledgers them with reason ``withheld``.

* ``--drop S`` (repeatable) withholds every reading of sensor S; ``--only S,S`` (repeatable,
  the lists are joined) withholds those of every sensor not listed.
* ``--outage S:T0-T1`` (repeatable) withholds the readings of S with ``T0 <= t <= T1``, in
  seconds of the log's time base (the event time: logged time plus the sensor's time offset).
* ``--decimate S:N`` keeps every Nth reading of S, counting from its first in event order
  (readings 0, N, 2N, ... are kept), and withholds the rest.
* ``--time-offset S:SECONDS`` (repeatable): the event time of a reading of S is its logged time
  plus SECONDS; it replaces the config's ``sensors.S.time_offset_s``. The total event order is
  recomputed on the event times, so ties still break by sensor priority, then file, then row.
* ``--noise S:SIGMA`` (repeatable, one per sensor) adds Gaussian noise of standard deviation
  SIGMA to every component of every reading of S, in the units of the converted and corrected
  reading the filter sees (m/s, rad, rad/s, m), and raises that reading's sigma to
  ``sqrt(sigma^2 + SIGMA^2)`` so that the filter knows of it. The draws come from
  ``numpy.random.default_rng([--noise-seed, crc32(S)])`` (``--noise-seed N``, default 0), one
  standard normal per component (absent ones included) of S's readings in event order: the same
  seed gives the same noise, whatever the other sensors and alterations. Angles are not
  re-wrapped (every innovation is).

The masks of the four withholding alterations are independent and combined with "or".
numpy only.
"""

import re
import zlib
from dataclasses import dataclass

import numpy as np

from kalnav_cli.errors import KalnavError

_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_WINDOW = re.compile(rf"\s*({_NUMBER})\s*-\s*({_NUMBER})\s*")


@dataclass(frozen=True)
class Outage:
    """Readings of ``sensor`` with event time in ``[t0_s, t1_s]`` are withheld."""

    sensor: str
    t0_s: float
    t1_s: float


@dataclass(frozen=True)
class Alterations:
    """What a what-if run changes (see the module docstring); the default changes nothing.

    Attributes
    ----------
    drop : tuple of str
        Sensors whose readings are all withheld (sorted, unique).
    only : tuple of str
        If not empty, the only sensors whose readings are used (sorted, unique).
    outages : tuple of Outage
        Windows of withheld readings, in the order given.
    decimate : tuple of (str, int)
        ``(sensor, N)``: keep every Nth reading; sorted by sensor.
    time_offsets : tuple of (str, float)
        ``(sensor, seconds)`` from the command line, overriding the config; sorted by sensor.
    noise : tuple of (str, float)
        ``(sensor, sigma)``: Gaussian noise added to the converted readings; sorted by sensor.
    noise_seed : int
        Seed of the noise (>= 0).
    """

    drop: tuple = ()
    only: tuple = ()
    outages: tuple = ()
    decimate: tuple = ()
    time_offsets: tuple = ()
    noise: tuple = ()
    noise_seed: int = 0

    def specs(self) -> list:
        """The alterations as command-line options, e.g. ``['--drop gps', '--outage gps:10-20']``."""
        return (
            [f"--drop {name}" for name in self.drop]
            + ([f"--only {','.join(self.only)}"] if self.only else [])
            + [f"--outage {o.sensor}:{_shortest(o.t0_s)}-{_shortest(o.t1_s)}" for o in self.outages]
            + [f"--decimate {name}:{n}" for name, n in self.decimate]
            + [f"--time-offset {name}:{_shortest(s)}" for name, s in self.time_offsets]
            + [f"--noise {name}:{_shortest(sigma)}" for name, sigma in self.noise]
            + ([f"--noise-seed {self.noise_seed}"] if self.noise else [])
        )

    def sensors_named(self) -> list:
        """``(option, sensor)`` for every sensor the alterations name, in :meth:`specs` order."""
        return (
            [("--drop", name) for name in self.drop]
            + [("--only", name) for name in self.only]
            + [("--outage", o.sensor) for o in self.outages]
            + [("--decimate", name) for name, _ in self.decimate]
            + [("--time-offset", name) for name, _ in self.time_offsets]
            + [("--noise", name) for name, _ in self.noise]
        )


#: A run as logged.
NO_ALTERATIONS = Alterations()


@dataclass(frozen=True)
class AppliedAlterations:
    """Alterations applied to the readings of a log.

    Attributes
    ----------
    t : numpy.ndarray, shape (n,)
        Event time of each reading (s): logged time plus its sensor's time offset.
    withheld : numpy.ndarray of bool, shape (n,)
        The readings to withhold (only among the eligible ones).
    record : dict or None
        What was altered, for the manifest and the summary; None when nothing was: ``specs``
        (:meth:`Alterations.specs`), ``drop``, ``only`` (None for all), ``outages`` (list of
        ``{sensor, t0_s, t1_s}``), ``decimate`` (sensor -> N), ``time_offsets_s`` (sensor ->
        ``{seconds, from}``, ``from`` being ``"--time-offset"`` or ``"config"``; non-zero
        offsets only) and ``sensors`` (sensor -> ``{withheld, shifted}`` reading counts, for
        every sensor with any).
    """

    t: np.ndarray
    withheld: np.ndarray
    record: "dict | None"


#: Largest N of ``--decimate S:N`` (more than any log's readings; it stays an int64).
MAX_DECIMATION = 10**12


def parse_alterations(drop=(), only=(), outage=(), decimate=(), time_offset=(), noise=(),
                      noise_seed=None) -> Alterations:
    """Parse the what-if options of ``kalnav replay`` (each a sequence of the strings given).

    Parameters
    ----------
    drop : sequence of str
        ``SENSOR`` per option.
    only : sequence of str
        ``SENSOR,SENSOR,...`` per option; the lists are joined.
    outage : sequence of str
        ``SENSOR:T0-T1`` (s) per option, ``T0 <= T1``.
    decimate : sequence of str
        ``SENSOR:N`` per option, ``N`` an integer >= 1, one option per sensor.
    time_offset : sequence of str
        ``SENSOR:SECONDS`` per option, one option per sensor.
    noise : sequence of str
        ``SENSOR:SIGMA`` per option, ``SIGMA >= 0`` in the converted units, one option per sensor.
    noise_seed : int or None
        Seed of the noise (>= 0); None for the default 0. Only with ``noise``.

    Raises
    ------
    KalnavError
        A malformed value, naming the option and the value (sensor names are checked against
        the config by :func:`apply_alterations`), or a seed without ``noise``.
    """
    only_names = set()
    for text in only:
        names = [name.strip() for name in text.split(",")]
        if not all(names):
            _fail("--only", text, "expected SENSOR,SENSOR,... (no empty names)")
        only_names.update(names)
    for text in drop:
        if not text.strip():
            _fail("--drop", text, "expected a sensor name")
    return Alterations(
        drop=tuple(sorted({name.strip() for name in drop})),
        only=tuple(sorted(only_names)),
        outages=tuple(_outage(text) for text in outage),
        decimate=_per_sensor("--decimate", decimate, _decimation, "N"),
        time_offsets=_per_sensor("--time-offset", time_offset, _offset, "SECONDS"),
        noise=_per_sensor("--noise", noise, _noise_sigma, "SIGMA"),
        noise_seed=_noise_seed(noise_seed, bool(noise)),
    )


def apply_alterations(alterations: Alterations, sensor_names, config_offsets_s, t_logged_s, sensor,
                      eligible) -> AppliedAlterations:
    """Event times and withheld readings of a log under ``alterations``.

    Parameters
    ----------
    alterations : Alterations
    sensor_names : sequence of str
        The configured sensors; ``sensor`` indexes them.
    config_offsets_s : sequence of float
        ``time_offset_s`` of each configured sensor (s).
    t_logged_s : numpy.ndarray, shape (n,)
        Logged time of each reading (s), in file order then row order.
    sensor : numpy.ndarray of int, shape (n,)
        Sensor of each reading.
    eligible : numpy.ndarray of bool, shape (n,)
        Readings that may be withheld (the others keep their own ledger reason, e.g. disabled).

    Returns
    -------
    AppliedAlterations

    Raises
    ------
    KalnavError
        An alteration names a sensor that is not configured.
    """
    names = list(sensor_names)
    for option, name in alterations.sensors_named():
        if name not in names:
            raise KalnavError(f"{option} {name}: unknown sensor {name!r} (configured: {', '.join(names)})")
    index = {name: i for i, name in enumerate(names)}

    offsets = np.asarray(config_offsets_s, dtype=float).copy()
    source = ["config"] * len(names)
    for name, seconds in alterations.time_offsets:
        offsets[index[name]], source[index[name]] = seconds, "--time-offset"
    # event time = logged time + the sensor's offset
    t = t_logged_s + offsets[sensor]
    t.setflags(write=False)

    withheld = np.isin(sensor, [index[name] for name in alterations.drop])
    if alterations.only:
        withheld |= ~np.isin(sensor, [index[name] for name in alterations.only])
    for outage in alterations.outages:
        withheld |= (sensor == index[outage.sensor]) & (t >= outage.t0_s) & (t <= outage.t1_s)
    for name, n in alterations.decimate:
        mine = np.flatnonzero(sensor == index[name])
        # rank of each reading among its sensor's readings in event order (time, then file, then row)
        rank = np.empty(mine.size, dtype=np.int64)
        rank[np.argsort(t[mine], kind="stable")] = np.arange(mine.size)
        withheld[mine[rank % n != 0]] = True
    withheld &= eligible

    shifted = offsets[sensor] != 0.0
    record = None
    if alterations != NO_ALTERATIONS or shifted.any():
        record = _record(alterations, names, offsets, source, sensor, withheld, shifted)
    return AppliedAlterations(t, withheld, record)


def _record(alterations, names, offsets, source, sensor, withheld, shifted) -> dict:
    counts = {}
    for i, name in enumerate(names):
        n_withheld, n_shifted = int(np.sum(withheld & (sensor == i))), int(np.sum(shifted & (sensor == i)))
        if n_withheld or n_shifted:
            counts[name] = {"withheld": n_withheld, "shifted": n_shifted}
    record = {
        "specs": alterations.specs(),
        "drop": list(alterations.drop),
        "only": list(alterations.only) or None,
        "outages": [{"sensor": o.sensor, "t0_s": o.t0_s, "t1_s": o.t1_s} for o in alterations.outages],
        "decimate": dict(alterations.decimate),
        "time_offsets_s": {name: {"seconds": float(offsets[i]), "from": source[i]}
                           for i, name in enumerate(names) if offsets[i] != 0.0},
        "sensors": counts,
    }
    if alterations.noise:
        record["noise"] = {"seed": alterations.noise_seed, "sigma": dict(alterations.noise),
                           "readings": {name: int(np.sum(sensor == names.index(name))) for name, _ in alterations.noise}}
    return record


def add_noise(alterations: Alterations, sensor_names, sensor, values, sigmas):
    """Add the ``--noise`` of ``alterations`` to converted readings, and raise their sigmas, in place.

    Parameters
    ----------
    alterations : Alterations
    sensor_names : sequence of str
        The configured sensors; ``sensor`` indexes them (names checked by :func:`apply_alterations`).
    sensor : numpy.ndarray of int, shape (n,)
        Sensor of each reading, readings in event order.
    values : numpy.ndarray, shape (n, 3)
        Converted and corrected readings (SI units, radians; NaN absent).
    sigmas : numpy.ndarray, shape (n, 3)
        Their sigmas, same units.
    """
    names = list(sensor_names)
    for name, sigma in alterations.noise:
        rows = np.flatnonzero(sensor == names.index(name))
        rng = np.random.default_rng([alterations.noise_seed, zlib.crc32(name.encode())])
        # z' = z + SIGMA n, n ~ N(0, 1) per component
        values[rows] += sigma * rng.standard_normal((rows.size, values.shape[1]))
        # sigma' = sqrt(sigma^2 + SIGMA^2): the filter is told of the added noise
        sigmas[rows] = np.hypot(sigmas[rows], sigma)


def _fail(option: str, text: str, problem: str):
    raise KalnavError(f"{option} {text!r}: {problem}")


def _sensor_and_value(option: str, text: str, value_name: str) -> tuple:
    name, colon, value = text.partition(":")
    if not colon or not name.strip() or not value.strip():
        _fail(option, text, f"expected SENSOR:{value_name}")
    return name.strip(), value


def parse_window(option: str, text: str) -> tuple:
    """``(t0, t1)`` (s) of a time window ``T0-T1`` given to ``option``, ``T0 <= T1``, both finite.

    Raises
    ------
    KalnavError
        A malformed window, naming the option and the text.
    """
    return _window(option, text, text, "T0-T1 with T0 and T1 in seconds, e.g. 100-220")


def _window(option: str, text: str, window: str, expected: str) -> tuple:
    match = _WINDOW.fullmatch(window)
    if match is None:
        _fail(option, text, f"expected {expected}")
    t0, t1 = float(match[1]), float(match[2])
    if not (np.isfinite(t0) and np.isfinite(t1)):
        _fail(option, text, "T0 and T1 must be finite")
    if t1 < t0:
        _fail(option, text, f"T1 ({_shortest(t1)}) is before T0 ({_shortest(t0)})")
    return t0, t1


def _outage(text: str) -> Outage:
    name, window = _sensor_and_value("--outage", text, "T0-T1")
    return Outage(name, *_window("--outage", text, window,
                                 "SENSOR:T0-T1 with T0 and T1 in seconds, e.g. gps:100-220"))


def _decimation(text: str, value: str) -> int:
    if not re.fullmatch(r"\s*[-+]?\d+\s*", value):
        _fail("--decimate", text, "N must be an integer")
    n = int(value)
    if n < 1:
        _fail("--decimate", text, f"N must be >= 1, got {n}")
    if n > MAX_DECIMATION:
        _fail("--decimate", text, f"N must be at most {MAX_DECIMATION:.0e}")
    return n


def _finite_number(option: str, text: str, value: str, value_name: str) -> float:
    if not re.fullmatch(rf"\s*{_NUMBER}\s*", value):
        _fail(option, text, f"{value_name} must be a number")
    number = float(value)
    if not np.isfinite(number):
        _fail(option, text, f"{value_name} must be finite")
    return number


def _offset(text: str, value: str) -> float:
    return _finite_number("--time-offset", text, value, "SECONDS")


def _noise_sigma(text: str, value: str) -> float:
    sigma = _finite_number("--noise", text, value, "SIGMA")
    if sigma < 0.0:
        _fail("--noise", text, f"SIGMA must be >= 0, got {_shortest(sigma)}")
    return sigma


def _noise_seed(seed, with_noise: bool) -> int:
    if seed is None:
        return 0
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise KalnavError(f"--noise-seed {seed!r}: expected an integer >= 0")
    if not with_noise:
        raise KalnavError(f"--noise-seed {seed}: given without --noise")
    return int(seed)


def _per_sensor(option: str, texts, parse_value, value_name: str) -> tuple:
    """``(sensor, value)`` pairs sorted by sensor; a sensor given twice is an error."""
    values = {}
    for text in texts:
        name, value = _sensor_and_value(option, text, value_name)
        if name in values:
            _fail(option, text, f"sensor {name!r} is given twice")
        values[name] = parse_value(text, value)
    return tuple(sorted(values.items()))


def _shortest(value: float) -> str:
    """A number (time, sigma) for messages and specs: ``10`` for 10.0, else the shortest round-trip form."""
    return str(int(value)) if value.is_integer() else repr(value)
