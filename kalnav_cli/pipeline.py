"""Library use case: replay logs through the filter and build the output tables.

``kalnav replay`` is a thin wrapper over :func:`replay` and :func:`write_outputs`::

    from kalnav_cli.pipeline import replay, write_outputs
    result = replay(["sample_logs/urban/log.parquet"])                    # built-in config
    result.tables["states"]["x"]                                          # numpy arrays
    result.summary["sensors"]["gps"]["accepted"]
    write_outputs(result, "runs/urban")
"""

import math
import platform
import sys
from dataclasses import dataclass

import numpy as np

import kalnav_cli
from kalnav_cli.config import Config, load_config
from kalnav_cli.core.chi2 import chi2_quantile
from kalnav_cli.core.process_noise import body_noise_density
from kalnav_cli.core.state import STATE_NAMES, UPPER_TRIANGLE, covariance_column
from kalnav_cli.errors import KalnavError
from kalnav_cli.health import assess_health
from kalnav_cli.io.logs import read_logs
from kalnav_cli.io.writers import write_run
from kalnav_cli.models.dispatch import MAX_PARAMS, MODEL_MODULES, sensor_parameters
from kalnav_cli.models.registry import MAX_FIELDS, SENSOR_TYPES
from kalnav_cli.replay import records
from kalnav_cli.replay.engine import run_filter
from kalnav_cli.replay.events import event_order, sensor_ranks
from kalnav_cli.summary import build_summary, summary_markdown

#: Version of the layout of the output tables and documents.
OUTPUT_SCHEMA_VERSION = 1


@dataclass(frozen=True)
class RunResult:
    """Everything a replay produced.

    Attributes
    ----------
    tables : dict
        ``states``, ``covariance`` and ``residuals``: each a dict column name -> numpy array.
    summary : dict
        Per-sensor statistics, track figures and warnings (``summary.json``).
    manifest : dict
        Provenance: versions, effective config and its hash, input hashes (``manifest.json``).
    config : Config
        The effective configuration.
    """

    tables: dict
    summary: dict
    manifest: dict
    config: Config


@dataclass(frozen=True)
class SensorTable:
    """The configured sensors as arrays for the loop, in sorted-name order."""

    names: tuple
    types: tuple
    code: np.ndarray
    dim: np.ndarray
    params: np.ndarray
    angle: np.ndarray
    gate: np.ndarray
    enabled: np.ndarray


def build_sensor_table(config: Config) -> SensorTable:
    """Loop parameters of every configured sensor (units converted to SI and radians)."""
    names = tuple(sorted(config.sensors))
    n = len(names)
    code = np.zeros(n, dtype=np.int64)
    dim = np.zeros(n, dtype=np.int64)
    params = np.zeros((n, MAX_PARAMS))
    angle = np.zeros((n, MAX_FIELDS), dtype=bool)
    gate = np.full((n, MAX_FIELDS + 1), np.inf)
    enabled = np.zeros(n, dtype=bool)
    for i, name in enumerate(names):
        sensor = config.sensors[name]
        st = SENSOR_TYPES[sensor.type]
        code[i], dim[i] = st.code, st.dim
        params[i] = sensor_parameters(sensor.type, sensor.params, config.vehicle.wheelbase_m)
        angle[i, : st.dim] = st.angle_fields
        enabled[i] = sensor.enabled
        if sensor.gate:
            # reject when nu^T S^-1 nu > chi2_inv(p, m) (SPEC 11.4)
            gate[i, 1:] = chi2_quantile(sensor.gate_probability, np.arange(1, MAX_FIELDS + 1))
    return SensorTable(names, tuple(config.sensors[n].type for n in names), code, dim, params, angle, gate, enabled)


def initial_state(config: Config):
    """Initial state and covariance from ``[filter.initial]`` (degrees converted to radians).

    Returns
    -------
    x0 : numpy.ndarray, shape (8,)
    P0 : numpy.ndarray, shape (8, 8), diagonal
    """
    init = config.filter.initial
    x0 = np.concatenate(
        [init.position_m, [init.speed_mps], np.radians(init.attitude_deg), [math.radians(init.yaw_rate_degps)]]
    )
    sigma = np.concatenate(
        [
            init.sigma_position_m,
            [init.sigma_speed_mps],
            np.radians(init.sigma_attitude_deg),
            [math.radians(init.sigma_yaw_rate_degps)],
        ]
    )
    return x0.astype(float), np.diag(sigma.astype(float) ** 2)


def process_noise_density(config: Config) -> np.ndarray:
    """Body-frame spectral densities q from ``[process_noise]``, shape (8,)."""
    pn = config.process_noise
    return body_noise_density(
        pn.a_max_mps2,
        pn.a_weights,
        math.radians(pn.omega_max_degps),
        pn.omega_weights,
        pn.tau_s,
        pn.sigma_step_s,
    )


def measurements(log, sensors: SensorTable, sensor_of_row):
    """Convert raw readings to measurements and attach their sigmas.

    Returns
    -------
    z : numpy.ndarray, shape (n, 3)
        Readings converted by each model (slant, heading convention, steering ratio), NaN absent.
    sigma : numpy.ndarray, shape (n, 3)
        Per-row override where given, else the model's noise model on the converted reading.
    """
    z = np.full_like(log.values, np.nan)
    sigma = np.full_like(log.values, np.nan)
    for i, type_name in enumerate(sensors.types):
        rows = sensor_of_row == i
        if not rows.any():
            continue
        module = MODEL_MODULES[type_name]
        z[rows] = module.convert(log.values[rows], sensors.params[i])
        for c in range(sensors.dim[i]):
            modelled = module.noise_sigma(z[rows, c], sensors.params[i], c)
            override = log.sigmas[rows, c]
            sigma[rows, c] = np.where(np.isnan(override), modelled, override)
    return z, sigma


@dataclass(frozen=True)
class PreparedReplay:
    """A log read and turned into the replay loop's inputs (see :func:`prepare_replay`).

    Attributes
    ----------
    log : LogData
        The readings as read (file order).
    sensors : SensorTable
        The configured sensors.
    sensor_index : numpy.ndarray of int, shape (n,)
        Sensor of each reading (file order).
    z : numpy.ndarray, shape (n, 3)
        Converted readings (file order).
    order : numpy.ndarray of int, shape (n,)
        The total order of events: reading indices in replay order.
    loop_arguments : tuple
        The positional arguments of :func:`~kalnav_cli.replay.engine.run_filter`.
    """

    log: object
    sensors: SensorTable
    sensor_index: np.ndarray
    z: np.ndarray
    order: np.ndarray
    loop_arguments: tuple


def prepare_replay(log_paths, config: Config, sort=False) -> PreparedReplay:
    """Read logs and build the replay loop's inputs: readings converted and given sigmas,
    skipped readings marked, events put in their total order, initial state and noise."""
    sensors = build_sensor_table(config)
    if not sensors.names:
        raise KalnavError(f"{config.source}: no sensors are configured")
    sensor_fields = {name: SENSOR_TYPES[t].fields for name, t in zip(sensors.names, sensors.types)}
    log = read_logs(log_paths, sensor_fields, tuple(config.inputs.values()), sort=sort)
    if log.t.size == 0:
        found = "; ".join(log.warnings)
        raise KalnavError("no readings in " + ", ".join(str(p) for p in log_paths) + (f" ({found})" if found else ""))

    sensor_index = np.array([sensors.names.index(n) for n in log.sensor_names])[log.sensor]
    z, sigma = measurements(log, sensors, sensor_index)
    skip = np.where(log.duplicate, records.DUPLICATE, 0)
    skip = np.where(sensors.enabled[sensor_index], skip, records.DISABLED)

    rank = sensor_ranks(list(sensors.code), list(sensors.names))
    order = event_order(log.t, rank[sensor_index], log.file_index, log.row_index)
    n_present = np.sum(~np.isnan(z), axis=1)
    ledger_size = int(np.sum(np.where(n_present == 0, sensors.dim[sensor_index], n_present)))

    x0, P0 = initial_state(config)
    step = config.filter.predict_step_s
    output_step = step if config.filter.output_rate_hz == 0 else 1.0 / config.filter.output_rate_hz
    arguments = (
        log.t[order],
        sensor_index[order],
        z[order],
        sigma[order],
        skip[order].astype(np.int64),
        sensors.code,
        sensors.dim,
        sensors.params,
        sensors.angle,
        sensors.gate,
        x0,
        P0,
        step,
        output_step,
        process_noise_density(config),
        ledger_size,
    )
    return PreparedReplay(log, sensors, sensor_index, z, order, arguments)


def replay(log_paths, config=None, overrides=(), sort=False, command_line=None, progress=None) -> RunResult:
    """Replay logs through the filter.

    Parameters
    ----------
    log_paths : sequence of str or Path
        CSV/Parquet logs (long format, or mapped by ``[inputs]`` of the config).
    config : Config, str, Path or None
        A loaded config, a TOML path, or None for the built-in default.
    overrides : sequence of str
        ``key.path=value`` overrides (``--set``), applied when ``config`` is a path or None.
    sort : bool
        Sort each file's rows by time instead of failing when time goes backwards.
    command_line : sequence of str, optional
        Recorded in the manifest.
    progress : callable, optional
        Called with the fraction of events replayed (for a progress indicator).

    Returns
    -------
    RunResult

    Raises
    ------
    KalnavError
        For bad config or input, or a filter whose covariance became invalid.
    """
    if not isinstance(config, Config):
        config = load_config(config, overrides)
    prepared = prepare_replay(log_paths, config, sort=sort)
    log, sensors, order = prepared.log, prepared.sensors, prepared.order
    out = run_filter(*prepared.loop_arguments, progress)
    if progress is not None:
        progress(1.0)
    if out["status"] != records.STATUS_OK:
        e = order[out["status_event"]]
        raise KalnavError(
            f"the filter covariance became invalid (non-finite or negative variance) at t = {log.t[e]:.6f} s "
            f"after a '{log.sensor_names[log.sensor[e]]}' reading from {log.files[log.file_index[e]].path} "
            f"row {log.row_index[e] + 1}; check the process noise and the sensor sigmas"
        )

    tables = {
        "states": state_table(out["state_t"], out["state_x"], out["state_P"]),
        "covariance": covariance_table(out["state_t"], out["state_P"]),
        "residuals": residual_table(out, log, order, prepared.z, sensors, prepared.sensor_index),
    }
    summary = build_summary(tables, out, log, sensors)
    summary["health"] = assess_health(summary, tables["residuals"], config.health)
    manifest = build_manifest(config, log, command_line)
    return RunResult(tables, summary, manifest, config)


def state_table(t, x, P):
    """``t``, each state, and ``sigma_<state>`` = sqrt(P_ii) (SI units, radians)."""
    table = {"t": t}
    for i, name in enumerate(STATE_NAMES):
        table[name] = x[:, i]
    diag = np.sqrt(np.clip(np.diagonal(P, axis1=1, axis2=2), 0.0, None))
    for i, name in enumerate(STATE_NAMES):
        table[f"sigma_{name}"] = diag[:, i]
    return table


def covariance_table(t, P):
    """``t`` and the upper triangle of P, columns ``P_<row state>_<column state>``."""
    table = {"t": t}
    for i, j in UPPER_TRIANGLE:
        table[covariance_column(i, j)] = P[:, i, j]
    return table


def residual_table(out, log, order, z, sensors, sensor_index):
    """One row per scalar measurement component: the residual ledger."""
    event = order[out["ledger_event"]]
    comp = out["ledger_component"]
    sensor = sensor_index[event]
    field_names = np.full((len(sensors.names), MAX_FIELDS), "", dtype=object)
    for i, type_name in enumerate(sensors.types):
        type_fields = SENSOR_TYPES[type_name].fields
        field_names[i, : len(type_fields)] = type_fields
    names = np.array(sensors.names, dtype=object)
    types = np.array(sensors.types, dtype=object)
    reason_names = np.array(records.REASON_NAMES, dtype=object)
    return {
        "t": log.t[event],
        "sensor": names[sensor],
        "type": types[sensor],
        "field": field_names[sensor, comp],
        "z": z[event, comp],
        "predicted": out["ledger_predicted"],
        "innovation": out["ledger_innovation"],
        "innovation_sigma": out["ledger_innovation_sigma"],
        "nis": out["ledger_nis"],
        "dof": out["ledger_dof"],
        "gate": out["ledger_gate"],
        "accepted": out["ledger_accepted"],
        "reason": reason_names[out["ledger_reason"]],
        "file_index": log.file_index[event],
        "source_row": log.row_index[event] + 1,
    }


def build_manifest(config: Config, log, command_line):
    """Provenance of a run: versions, effective config and hash, inputs with hashes and rows."""
    return {
        "kalnav_version": kalnav_cli.__version__,
        "output_schema_version": OUTPUT_SCHEMA_VERSION,
        "command_line": list(command_line) if command_line is not None else None,
        "python_version": platform.python_version(),
        "numpy_version": np.__version__,
        "platform": sys.platform,
        "config_source": config.source,
        "config_sha256": config.sha256,
        "config": config.to_dict(),
        "inputs": [
            {"path": f.path, "format": f.format, "sha256": f.sha256, "rows": f.rows, "mapping": f.mapping}
            for f in log.files
        ],
        "event_order": "time, then sensor type priority (encoder, doppler, steering, gyro, compass, ahrs, "
        "gps, survey), then sensor name, then input file position, then row",
    }


def write_outputs(result: RunResult, out_dir, fmt="parquet", force=False, input_paths=()):
    """Write a run folder atomically: the three tables, summary.json/.md and manifest.json."""
    documents = {
        "summary.json": result.summary,
        "summary.md": summary_markdown(result.summary),
        "manifest.json": result.manifest,
    }
    return write_run(out_dir, result.tables, documents, fmt=fmt, force=force, input_paths=input_paths)

