"""``simulate(scenario, seed)``: a long-format sensor log, its ground truth and metadata."""

from dataclasses import asdict, dataclass

import numpy as np

from kalnav_cli import __version__
from kalnav_cli.core.angles import wrap
from kalnav_cli.errors import ModelError
from kalnav_cli.models.registry import ALL_FIELDS, SENSOR_TYPES
from kalnav_cli.sim.kinematics import truth_on_grid
from kalnav_cli.sim.scenario import FIELD_UNITS, Scenario
from kalnav_cli.sim.scenarios import SCENARIOS
from kalnav_cli.sim.sensors import simulate_sensor

#: Columns of the ground-truth table, in order.
TRUTH_COLUMNS = ("t", "x", "y", "z", "v", "pitch", "roll", "yaw", "wz", "distance_m")


@dataclass(frozen=True)
class SimResult:
    """Output of :func:`simulate`.

    Attributes
    ----------
    log : dict of str -> numpy.ndarray, each shape (k,)
        Long-format log sorted by time, then sensor-type order of the registry, then sensor
        name: ``t`` (float64 s), ``sensor`` (str) and every field of
        :data:`~kalnav_cli.models.registry.ALL_FIELDS` (float64, SI units, NaN where the row's
        sensor lacks the field).
    truth : dict of str -> numpy.ndarray, each shape (m,)
        Ground truth every ``1 / truth_rate_hz`` s, columns :data:`TRUTH_COLUMNS`: time (s),
        rear-axle position in nav (m), speed (m/s), pitch, roll, yaw (rad; roll and yaw wrapped
        to [-pi, pi)), yaw rate about body z (rad/s) and distance travelled (m).
    metadata : dict
        JSON-serialisable description: scenario name, seed, every scenario parameter, field
        units, the stops, per-sensor counts and outlier times, kalnav version.
    """

    log: dict
    truth: dict
    metadata: dict


def simulate(scenario, seed: int) -> SimResult:
    """Simulate a drive and its sensor log.

    Parameters
    ----------
    scenario : str or Scenario
        A name in :data:`~kalnav_cli.sim.scenarios.SCENARIOS` or a scenario.
    seed : int
        Seed (>= 0) of the one ``numpy.random.default_rng`` generator; it is consumed sensor by
        sensor in registry order, so the same seed gives identical output.

    Raises
    ------
    ModelError
        Unknown scenario name, or a seed that is not a non-negative integer.
    """
    if isinstance(scenario, str):
        if scenario not in SCENARIOS:
            raise ModelError(f"unknown scenario {scenario!r} (known: {', '.join(sorted(SCENARIOS))})")
        scenario = SCENARIOS[scenario]
    if not isinstance(scenario, Scenario):
        raise ModelError(f"scenario: expected a scenario name or a Scenario, got {type(scenario).__name__}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ModelError(f"seed (--seed): expected an integer >= 0, got {seed!r}")

    truth = truth_on_grid(scenario)
    rng = np.random.default_rng(int(seed))
    specs = sorted(scenario.sensors, key=lambda spec: SENSOR_TYPES[spec.name].code)
    readings = {spec.name: simulate_sensor(scenario, spec, truth, rng) for spec in specs}
    return SimResult(
        log=long_format(readings, scenario.grid_rate_hz),
        truth=truth_table(truth, scenario),
        metadata=metadata(scenario, int(seed), truth, readings),
    )


def long_format(readings: dict, grid_rate_hz: float) -> dict:
    """Merge per-sensor readings into one long-format log (see :class:`SimResult`)."""
    names = list(readings)
    index = np.concatenate([readings[name].index for name in names])
    sensor = np.concatenate([np.full(len(readings[name].index), name) for name in names]).astype(str)
    code = np.concatenate([np.full(len(readings[name].index), SENSOR_TYPES[name].code) for name in names])
    order = np.lexsort((sensor, code, index))
    log = {"t": index[order] / grid_rate_hz, "sensor": sensor[order]}
    for field_name in ALL_FIELDS:
        column = np.full(len(index), np.nan)
        start = 0
        for name in names:
            count = len(readings[name].index)
            fields = SENSOR_TYPES[name].fields
            if field_name in fields:
                column[start : start + count] = readings[name].values[:, fields.index(field_name)]
            start += count
        log[field_name] = column[order]
    return log


def truth_table(truth, scenario: Scenario) -> dict:
    """The ground truth sampled at ``truth_rate_hz`` (columns :data:`TRUTH_COLUMNS`)."""
    step = scenario.grid_steps(1.0 / scenario.truth_rate_hz, "truth_rate_hz")
    k = np.arange(0, len(truth.t_s), step)
    columns = (
        truth.t_s[k],
        *truth.position_nav_m[k].T,
        truth.speed_mps[k],
        truth.pitch_rad[k],
        wrap(truth.roll_rad[k]),
        wrap(truth.yaw_rad[k]),
        truth.angular_velocity_body_radps[k, 2],
        truth.distance_m[k],
    )
    return {name: np.ascontiguousarray(values) for name, values in zip(TRUTH_COLUMNS, columns)}


def metadata(scenario: Scenario, seed: int, truth, readings: dict) -> dict:
    """JSON-serialisable description of the run (plain dicts, lists, str, float, int)."""
    return {
        "generator": "kalnav simulate",
        "kalnav_version": __version__,
        "scenario": scenario.name,
        "seed": seed,
        "time_base": "seconds from the start of the drive; every time is a multiple of 1 / grid_rate_hz",
        "field_units": dict(FIELD_UNITS),
        "parameters": _plain(asdict(scenario)),
        "route": {
            "length_m": float(truth.distance_m[-1]),
            "end_s": truth.route_end_s,
            "stops_s": [list(window) for window in truth.stops_s],
        },
        "sensors": {
            name: {
                "rows": len(r.index),
                "scheduled": r.scheduled,
                "dropped": r.dropped,
                "in_outage": r.in_outage,
                "outlier_t_s": (r.outlier_index / scenario.grid_rate_hz).tolist(),
            }
            for name, r in readings.items()
        },
    }


def _plain(value):
    """``value`` with tuples turned into lists, recursively (as JSON reads it back)."""
    if isinstance(value, dict):
        return {key: _plain(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(item) for item in value]
    return value
