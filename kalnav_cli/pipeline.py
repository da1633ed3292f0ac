"""Library use case: replay logs through the filter and build the output tables.

``kalnav replay`` is a thin wrapper over :func:`replay` and :func:`write_outputs`::

    from kalnav_cli.pipeline import replay, write_outputs
    result = replay(["sample_logs/urban/log.parquet"])                    # built-in config
    result.tables["states"]["x"]                                          # numpy arrays
    result.summary["sensors"]["gps"]["accepted"]
    write_outputs(result, "runs/urban")
"""

import dataclasses
import math
import platform
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import kalnav_cli
from kalnav_cli.alterations import NO_ALTERATIONS, add_noise, apply_alterations
from kalnav_cli.augmentation import Augmentation, build_augmentation
from kalnav_cli.config import Config, load_config
from kalnav_cli.core.chi2 import chi2_quantile
from kalnav_cli.core.process_noise import body_noise_density, yaw_acceleration_density
from kalnav_cli.coded import Coded
from kalnav_cli.coded import concatenate as coded_concatenate
from kalnav_cli.core.state import STATE_NAMES, X, Z, covariance_column, covariance_pairs
from kalnav_cli.errors import ConfigError, KalnavError, LogFormatError
from kalnav_cli.geodesy import NavFrame
from kalnav_cli.georef import geodetic_state_columns, logged_fields, quality_fields, to_nav_frame
from kalnav_cli.gps_quality import apply_quality
from kalnav_cli.health import assess_health
from kalnav_cli.initialisation import initial_estimate
from kalnav_cli.io.logs import read_logs
from kalnav_cli.io.tables import return_freed_memory
from kalnav_cli.io.writers import RunWriter, write_run
from kalnav_cli.ledger_stats import LedgerStats
from kalnav_cli.models.dispatch import MAX_PARAMS, MODEL_MODULES, filter_readings, sensor_parameters
from kalnav_cli.models.registry import ALL_FIELDS, MAX_FIELDS, SENSOR_TYPES
from kalnav_cli.reference import DEAD_RECKONED, linearisation
from kalnav_cli.replay import records
from kalnav_cli.replay.engine import (
    LEDGER_COLUMNS, MAX_CHUNK_OUTPUT_ROWS, largest_gap, ledger_rows, n_covariance, run_filter,
)
from kalnav_cli.replay.events import event_order, sensor_ranks
from kalnav_cli.replay.policy import loop_options, sensor_policy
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
    field_codes: np.ndarray  # (n_sensors, MAX_FIELDS): index into ALL_FIELDS of each component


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
    field_codes = np.zeros((n, MAX_FIELDS), dtype=np.int64)
    for i, name in enumerate(names):
        sensor = config.sensors[name]
        st = SENSOR_TYPES[sensor.type]
        code[i], dim[i] = st.code, st.dim
        field_codes[i, : st.dim] = [ALL_FIELDS.index(f) for f in st.fields]
        params[i] = sensor_parameters(sensor.type, sensor.params, config.vehicle.wheelbase_m)
        angle[i, : st.dim] = st.angle_fields
        enabled[i] = sensor.enabled
        if sensor.gate:
            # reject when nu^T S^-1 nu > chi2_inv(p, m) (SPEC 11.4)
            gate[i, 1:] = chi2_quantile(sensor.gate_probability, np.arange(1, MAX_FIELDS + 1))
    types = tuple(config.sensors[n].type for n in names)
    return SensorTable(names, types, code, dim, params, angle, gate, enabled, field_codes)


def initial_state(config: Config):
    """The ``[filter.initial]`` state and covariance (degrees converted to radians), which
    ``filter.init`` starts from (:mod:`kalnav_cli.initialisation`).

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
    """Body-frame spectral densities q from ``[process_noise]``, shape (8,).

    Raises
    ------
    ConfigError
        Bounds so large that a density overflows to infinity.
    """
    pn = config.process_noise
    with np.errstate(over="ignore"):  # an overflow is the error below, not a warning
        q = body_noise_density(
            pn.a_max_mps2,
            pn.a_weights,
            math.radians(pn.omega_max_degps),
            pn.omega_weights,
            pn.tau_s,
            pn.sigma_step_s,
        )
    if not np.all(np.isfinite(q)):
        source = config.source_of(*(("process_noise", key) for key in ("a_max_mps2", "omega_max_degps", "tau_s")))
        raise ConfigError(f"{source}: process_noise: a_max_mps2 = {pn.a_max_mps2:g}, omega_max_degps = "
                          f"{pn.omega_max_degps:g}, tau_s = {pn.tau_s:g} give an infinite noise density; "
                          f"the bounds are physical rates, a few m/s^2 and deg/s")
    return q


def rate_gap_density(config: Config) -> float:
    """The yaw-acceleration spectral density of a gap in the yaw rate's readings (rad^2/s^3),
    from ``process_noise.rate_gap_alpha_degps2`` at the cycle ``sigma_step_s``."""
    pn = config.process_noise
    return yaw_acceleration_density(math.radians(pn.rate_gap_alpha_degps2), pn.sigma_step_s)


def measurements(values, sigmas, sensors: SensorTable, sensor_of_row):
    """Convert raw readings to measurements and attach their sigmas, in place.

    Parameters
    ----------
    values : numpy.ndarray, shape (n, 3)
        Raw readings (NaN absent); replaced by the readings converted by each model (slant,
        heading convention, steering ratio), then corrected by its calibration keys (``correct``).
    sigmas : numpy.ndarray, shape (n, 3)
        Per-row sigma overrides (NaN where none); NaNs replaced by the model's noise model on
        the corrected reading.
    sensors : SensorTable
    sensor_of_row : numpy.ndarray of int, shape (n,)
    """
    for i, type_name in enumerate(sensors.types):
        rows = np.flatnonzero(sensor_of_row == i)  # indices: each selection below without a scan of every row
        if rows.size == 0:
            continue
        module = MODEL_MODULES[type_name]
        values[rows] = filter_readings(type_name, sensors.names[i], values[rows], sensors.params[i])
        for c in range(sensors.dim[i]):
            modelled = module.noise_sigma(values[rows, c], sensors.params[i], c)
            override = sigmas[rows, c]
            sigmas[rows, c] = np.where(np.isnan(override), modelled, override)


@dataclass(frozen=True)
class PreparedReplay:
    """A log read and turned into the replay loop's inputs (see :func:`prepare_replay`).

    Attributes
    ----------
    log : LogData
        The readings as read (file order), ``t`` being the event times (logged time plus the
        sensor's time offset); its ``values`` and ``sigmas`` are dropped (None) once converted
        into ``event_z`` and the loop's sigmas, so that a long log's readings are held once.
    sensors : SensorTable
        The configured sensors.
    sensor_index : numpy.ndarray of int, shape (n,)
        Sensor of each reading (file order).
    event_z : numpy.ndarray, shape (n, 3)
        Converted readings in replay order (``event_z[i]`` is reading ``order[i]``).
    order : numpy.ndarray of int, shape (n,)
        The total order of events: reading indices in replay order.
    loop_arguments : tuple
        The positional arguments of :func:`~kalnav_cli.replay.engine.run_filter`.
    alterations : dict or None
        What the what-if alterations changed (:class:`~kalnav_cli.alterations.AppliedAlterations`
        ``record``), None when the log is replayed as it is.
    initialisation : dict or None
        Where each initial state came from (:class:`~kalnav_cli.initialisation.Initialisation`
        ``record``), None for ``filter.init = "absolute"`` (the ``[filter.initial]`` values).
    linearisation : dict or None
        The filter mode, its reference and the covariance transition
        (:func:`~kalnav_cli.reference.linearisation` ``note``), None for the default extended
        filter with ``Phi = I + F dt``.
    augmentation : Augmentation or None
        The calibration states appended to the state (:mod:`kalnav_cli.augmentation`).
    nav_frame : NavFrame or None
        The georeferenced nav frame (:func:`~kalnav_cli.georef.to_nav_frame`), None for none.
    geodetic_states : bool
        Whether the states table gets ``lat, lon, height`` (``nav_frame.write_geodetic``).
    """

    log: object
    sensors: SensorTable
    sensor_index: np.ndarray
    event_z: np.ndarray
    order: np.ndarray
    loop_arguments: tuple
    alterations: "dict | None"
    initialisation: "dict | None"
    linearisation: "dict | None" = None
    augmentation: "Augmentation | None" = None
    nav_frame: "NavFrame | None" = None
    geodetic_states: bool = False

    @property
    def state_names(self) -> tuple:
        """Names of the filter's states: the 8 vehicle states, then the calibration states."""
        return STATE_NAMES + (self.augmentation.names if self.augmentation is not None else ())


@dataclass(frozen=True)
class ReadLogs:
    """Logs read as a replay reads them (:func:`read_replay_logs`).

    Attributes
    ----------
    log : LogData
        The readings in file order, converted gps fixes in nav-frame metres and gps sigmas from
        the hdop (:func:`~kalnav_cli.gps_quality.apply_quality`); logged times (no time offset).
    nav_frame : NavFrame or None
        The georeferenced nav frame (:func:`~kalnav_cli.georef.to_nav_frame`), None for none.
    low_quality : numpy.ndarray of bool, shape (n,)
        The readings the GPS quality rules drop.
    """

    log: object
    nav_frame: "NavFrame | None"
    low_quality: np.ndarray


def read_replay_logs(log_paths, config: Config, sort=False) -> ReadLogs:
    """Read logs with the config's sensors and inputs, put converted gps fixes into the nav frame
    and apply the GPS quality rules; nothing is modified in place, so the result can be handed to
    more than one :func:`prepare_replay` (or :func:`replay`) of configs that read alike (the same
    ``[inputs]``, ``[nav_frame]`` and sensors with the same types, coordinates and quality keys).

    Raises
    ------
    LogFormatError
        Unreadable or malformed logs (naming the file, row and column).
    """
    log = read_logs(log_paths, logged_fields(config), tuple(config.inputs.values()), sort=sort,
                    quality_fields=quality_fields(config))
    log, nav_frame = to_nav_frame(log, config)  # converted gps fixes into the nav frame
    log, low_quality = apply_quality(log, config)  # gps sigmas from hdop; readings the quality rules drop
    return ReadLogs(log, nav_frame, low_quality)


def prepare_replay(log_paths, config: Config, sort=False, alterations=NO_ALTERATIONS, read=None) -> PreparedReplay:
    """Read logs (unless ``read``, a :class:`ReadLogs` of them, is given) and build the replay
    loop's inputs: readings converted and given sigmas, sensor clocks shifted and skipped
    readings marked (what-if ``alterations`` included), events put in their total order, initial
    state (``filter.init``) and noise."""
    sensors = build_sensor_table(config)
    if not sensors.names:
        raise KalnavError(f"{config.source_of(('sensors',))}: no sensors are configured")
    read = read_replay_logs(log_paths, config, sort) if read is None else read
    log, nav_frame, low_quality = read.log, read.nav_frame, read.low_quality
    # no reference left here to the file-order readings, which are dropped below once in event
    # order (a 10-hour log's readings held twice were 190 MiB more at the peak)
    del read
    return_freed_memory()  # what reading freed, before the ordering's copies
    if log.t.size == 0:
        found = "; ".join(log.warnings)
        raise KalnavError("no readings in " + ", ".join(str(p) for p in log_paths) + (f" ({found})" if found else ""))

    sensor_index = np.array([sensors.names.index(n) for n in log.sensor_names])[log.sensor]
    skip = np.where(log.duplicate, records.DUPLICATE, 0)
    skip = np.where(sensors.enabled[sensor_index], skip, records.DISABLED)
    # gps quality rules, and every reading of a row its mapping marks unusable (unusable_rows)
    skip = np.where((low_quality | log.unusable) & (skip == 0), records.LOW_QUALITY, skip)
    offsets_s = [config.sensors[name].time_offset_s for name in sensors.names]
    altered = apply_alterations(alterations, sensors.names, offsets_s, log.t, sensor_index, skip == 0)
    skip[altered.withheld] = records.WITHHELD
    log = dataclasses.replace(log, t=altered.t)

    rank = sensor_ranks(list(sensors.code), list(sensors.names))
    order = event_order(log.t, rank[sensor_index], log.file_index, log.row_index)
    # the events in replay order, converted in place; the file-order readings are not kept (a
    # long log's readings are held once)
    event_t, event_sensor, event_skip = log.t[order], sensor_index[order], skip[order].astype(np.int64)
    step, output_step = config.filter.predict_step_s, config.filter.output_step_s
    check_gaps(event_t, order, log, output_step)
    event_z = log.values[order]
    log = dataclasses.replace(log, values=None)
    event_sigma = log.sigmas[order]
    log = dataclasses.replace(log, sigmas=None)
    measurements(event_z, event_sigma, sensors, event_sensor)
    add_noise(alterations, sensors.names, event_sensor, event_z, event_sigma)
    event_rows = ledger_rows(event_z, event_sensor, sensors.dim)

    init = initial_estimate(config.filter.init, *initial_state(config), event_t, event_sensor, event_z,
                            event_sigma, event_skip == 0, sensors, config.process_noise.a_max_mps2,
                            config.filter.initial.course_baseline_m)
    event_skip[init.used] = records.INITIALISATION
    zupt, failure = config.filter.zupt, config.filter.failure
    options = loop_options(dataclasses.asdict(zupt) if zupt.enabled else None,
                           dataclasses.asdict(failure) if failure.enabled else None,
                           config.filter.control_tau_s, config.filter.pitch_limit_deg,
                           config.process_noise.rate_gap_s, rate_gap_density(config))
    zupt_speed = [config.sensors[name].params.get("zupt_speed_mps", np.nan) for name in sensors.names]
    augmentation = build_augmentation(config.sensors, sensors.names)
    if augmentation.states and config.filter.mode == "lkf":
        source = config.source_of(("filter", "mode"), *(("sensors", name, "states") for name in config.sensors))
        raise ConfigError(f"{source}: filter.mode: the linearised filter (lkf) has no calibration states; "
                          f"remove the [sensors.<name>.states] tables ({', '.join(augmentation.names)}) or use ekf")
    x0, P0 = augmentation.extend(init.x0, init.P0)
    reset_variance = np.concatenate([np.diag(initial_state(config)[1]), np.diag(augmentation.P0)])
    arguments = (
        event_t,
        event_sensor,
        event_z,
        event_sigma,
        event_skip,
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
        event_rows,
        *sensor_policy(sensors.types, zupt_speed),
        options,
        reset_variance,
    )
    # the covariance transition and, for the linearised filter, its reference track (seed 4.1)
    transition, reference, linearised = linearisation(config.filter, arguments, sensors.types)
    arguments += (transition, reference, augmentation.loop_arrays())
    recorded_init = None if config.filter.init == "absolute" else init.record
    return_freed_memory()  # what reading and ordering freed
    return PreparedReplay(log, sensors, sensor_index, event_z, order, arguments, altered.record, recorded_init,
                          linearised, augmentation, nav_frame, config.nav_frame.write_geodetic)


def replay(log_paths, config=None, overrides=(), sort=False, command_line=None, progress=None,
           alterations=NO_ALTERATIONS, read=None) -> RunResult:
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
    alterations : Alterations
        What-if changes (:func:`kalnav_cli.alterations.parse_alterations`): readings withheld
        (ledgered ``withheld``) and sensor clocks shifted; recorded in the manifest and summary.
    read : ReadLogs, optional
        ``log_paths`` already read (:func:`read_replay_logs`, with ``sort``) by a caller that
        uses them too; they are not read again.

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
    prepared = prepare_replay(log_paths, config, sort=sort, alterations=alterations, read=read)
    gathered = _GatheredTables()
    summary, manifest = _run(prepared, config, command_line, progress, gathered.add)
    return RunResult(gathered.tables(), summary, manifest, config)


def replay_to_folder(log_paths, out_dir, config=None, overrides=(), sort=False, command_line=None, progress=None,
                     alterations=NO_ALTERATIONS, fmt="parquet", force=False) -> RunResult:
    """Replay logs and write the run folder as the replay goes (:func:`replay` and
    :func:`write_outputs` in one, with the tables streamed to disk chunk by chunk).

    Memory stays bounded by the log and the ledger columns the summary needs, however long the
    log: states and covariance rows are never held. The folder appears, atomically, only when
    everything is written. Parameters as for :func:`replay` and :func:`write_outputs`.

    Returns
    -------
    RunResult
        With ``tables`` empty (they are in the folder).
    """
    if not isinstance(config, Config):
        config = load_config(config, overrides)
    prepared = prepare_replay(log_paths, config, sort=sort, alterations=alterations)
    with RunWriter(out_dir, fmt, force, input_paths=replay_inputs(log_paths, config)) as run:
        summary, manifest = _run(prepared, config, command_line, progress,
                                 run.append)
        run.finish(_documents(summary, manifest))
    return RunResult({}, summary, manifest, config)


def check_gaps(event_t, order, log, output_step_s):
    """Refuse a gap between two consecutive readings (in replay order) that needs more state
    output rows than one compiled call records (:data:`~kalnav_cli.replay.engine.MAX_CHUNK_OUTPUT_ROWS`):
    a time column in another unit than the config says, a jump in a logger's clock or a time
    offset far too large. LogFormatError naming both readings' files and rows."""
    i = largest_gap(event_t)
    if i < 0 or (event_t[i + 1] - event_t[i]) / output_step_s <= MAX_CHUNK_OUTPUT_ROWS:
        return
    a, b = order[i], order[i + 1]
    gap = event_t[i + 1] - event_t[i]
    raise LogFormatError(
        f"{log.where(a)}, t = {event_t[i]:.6g} s, and {log.where(b)}, t = {event_t[i + 1]:.6g} s: "
        f"consecutive readings {gap:.6g} s apart: {gap / output_step_s:.3g} state rows at the output step of "
        f"{output_step_s:g} s (at most {MAX_CHUNK_OUTPUT_ROWS:,} in a gap); check the time column's unit "
        f"(time_scale), the time offsets, or set a lower filter.output_rate_hz"
    )


def replay_inputs(log_paths, config) -> list:
    """Every file and folder a replay reads, which its run folder may neither be nor hold: the
    logs, the config file and a reference run folder (``filter.reference``), :func:`input_files`."""
    return input_files(log_paths, config.source, None if config.filter.reference == DEAD_RECKONED
                       else config.filter.reference)


def input_files(log_paths, config_source, reference=None) -> list:
    """The logs, the config file (not the built-in default) and a reference (a table or a run
    folder; None or absent: none), as paths: what an output may neither be nor hold."""
    inputs = [Path(path) for path in log_paths]
    for path in (config_source, reference):
        if path is not None and Path(path).exists():
            inputs.append(Path(path))
    return inputs


def _run(prepared, config, command_line, progress, emit):
    """Run the loop, hand every chunk's table rows to ``emit(table name, columns)``, and build
    the summary (with its health verdict) and the manifest."""
    log = prepared.log
    sink = _TableSink(prepared, emit)
    out = run_filter(*prepared.loop_arguments, progress, sink=sink)
    return_freed_memory()  # the loop's chunk buffers and table rows
    if progress is not None:
        progress(1.0)
    if out["status"] != records.STATUS_OK:
        e = prepared.order[out["status_event"]]
        raise KalnavError(
            f"the filter covariance became invalid (non-finite or negative variance) at t = {log.t[e]:.6f} s "
            f"after a '{log.sensor_names[log.sensor[e]]}' reading ({log.where(e)}); check the process noise and "
            f"the sensor sigmas"
        )
    sink.close()
    summary = build_summary(sink.stats, sink.track, out, log, prepared.sensors)
    notes = run_notes(prepared)
    summary.update(notes)
    if prepared.augmentation.states:
        summary["calibration_states"] = prepared.augmentation.estimates(out["final_x"], out["final_P"],
                                                                        summary["duration_s"])
        summary["warnings"] += Augmentation.warnings(summary["calibration_states"])
    summary["health"] = assess_health(summary, sink.stats, config.health)
    manifest = build_manifest(config, log, command_line, prepared.nav_frame) | notes
    return summary, manifest


#: The tables of a run folder, in writing order.
TABLE_NAMES = ("states", "covariance", "residuals")


class _TableSink:
    """The loop's sink: turns each chunk's rows into table rows for ``emit``, and gathers the
    ledger's statistics (:class:`~kalnav_cli.ledger_stats.LedgerStats`) and the track's length
    (:class:`Track`) for the summary: no ledger row is kept."""

    def __init__(self, prepared, emit):
        self.prepared, self.emit = prepared, emit
        self.stats = LedgerStats(prepared.sensors.names, ALL_FIELDS)
        self.track = Track()
        self.emitted = set()

    def __call__(self, states, ledger):
        names = self.prepared.state_names
        tables = {"states": state_table(states["t"], states["x"], states["P"], states["zupt"], states.get("ctrl"),
                                        names=names),
                  "covariance": covariance_table(states["t"], states["P"], names),
                  "residuals": residual_table(ledger, self.prepared)}
        self.track.add(states["x"])
        for name in TABLE_NAMES:
            if len(tables[name]["t"]):
                self._emit(name, tables[name])
        residuals = tables["residuals"]
        first = np.ones(len(residuals["t"]), dtype=bool)
        first[1:] = ledger["ledger_event"][1:] != ledger["ledger_event"][:-1]
        self.stats.add(residuals | {"first_of_reading": first})

    def _emit(self, name, columns):
        if name == "states" and self.prepared.geodetic_states:
            columns = geodetic_state_columns(columns, self.prepared.nav_frame)
        self.emitted.add(name)
        self.emit(name, columns)

    def close(self):
        """Emit an empty table for any table that got no rows (every run folder has all three)."""
        names = self.prepared.state_names
        chunk = {"t": np.zeros(0), "x": np.zeros((0, len(names))), "P": np.zeros((0, n_covariance(len(names)))),
                 "zupt": np.zeros(0, dtype=bool)}
        ledger = {name: np.zeros(0, dtype=np.asarray(fill).dtype) for name, fill in LEDGER_COLUMNS.items()}
        tables = {"states": state_table(chunk["t"], chunk["x"], chunk["P"], chunk["zupt"], names=names),
                  "covariance": covariance_table(chunk["t"], chunk["P"], names),
                  "residuals": residual_table(ledger, self.prepared)}
        for name in TABLE_NAMES:
            if name not in self.emitted:
                self._emit(name, tables[name])


class Track:
    """Length of the state track, accumulated chunk by chunk: ``rows`` and ``distance_m``
    (sum of the straight segments between consecutive output positions)."""

    def __init__(self):
        self.rows = 0
        self.distance_m = 0.0
        self._last = None

    def add(self, x):
        """Add the output states ``x``, shape (k, n) (the vehicle states first)."""
        if len(x) == 0:
            return
        position = x[:, X:Z + 1]
        if self._last is not None:
            position = np.vstack([self._last, position])
        self.distance_m += float(np.sum(np.linalg.norm(np.diff(position, axis=0), axis=1)))
        self._last = position[-1:].copy()
        self.rows += len(x)


class _GatheredTables:
    """``emit`` target of :func:`replay`: joins the chunks of each table, text as str."""

    def __init__(self):
        self.chunks = {name: [] for name in TABLE_NAMES}

    def add(self, name, columns):
        self.chunks[name].append({key: _compact_copy(column) for key, column in columns.items()})

    def tables(self) -> dict:
        tables = {name: _join(chunks) for name, chunks in self.chunks.items()}
        for columns in tables.values():
            for key, column in columns.items():
                if isinstance(column, Coded):
                    columns[key] = column.strings()
        return tables


def _compact_copy(column):
    """A copy of a table column; the codes of a Coded column as int16 (a run has few sensors,
    fields and reasons)."""
    if isinstance(column, Coded):
        return Coded(column.codes.astype(np.int16), column.labels)
    return column.copy()


def _join(chunks) -> dict:
    """Column-wise concatenation of table chunks (Coded columns joined by their codes)."""
    return {
        name: coded_concatenate([c[name] for c in chunks]) if isinstance(first, Coded)
        else np.concatenate([c[name] for c in chunks])
        for name, first in chunks[0].items()
    }


def run_notes(prepared: PreparedReplay) -> dict:
    """``alterations``, ``initialisation`` and ``filter_mode`` entries of the summary and
    manifest, for the runs that have them (a log replayed as it is, with the absolute
    initialisation and the default extended filter, has none)."""
    notes = {"alterations": prepared.alterations, "initialisation": prepared.initialisation,
             "filter_mode": prepared.linearisation}
    return {key: value for key, value in notes.items() if value is not None}


def state_table(t, x, P_upper, zupt=None, ctrl=None, names=STATE_NAMES):
    """``t``, each state, ``sigma_<state>`` = sqrt(P_ii) (SI units, radians), then ``zupt`` and
    ``x_ctrl, y_ctrl, z_ctrl`` when given.

    ``x`` (k, n) holds the states ``names`` (the 8 vehicle states, then any calibration
    states, :mod:`kalnav_cli.augmentation`); ``P_upper`` is P's upper triangle per row, shape
    (k, n (n + 1) / 2), in :func:`~kalnav_cli.core.state.covariance_pairs` order; ``zupt`` (k,)
    whether the filter was in zero-velocity mode; ``ctrl`` (k, 3) the controller track (the
    loop's state rows ``"zupt"`` and ``"ctrl"``, :func:`~kalnav_cli.replay.engine.run_filter`).
    """
    table = {"t": t}
    for i, name in enumerate(names):
        table[name] = x[:, i]
    pairs = covariance_pairs(len(names))
    for i, name in enumerate(names):
        table[f"sigma_{name}"] = np.sqrt(np.clip(P_upper[:, pairs.index((i, i))], 0.0, None))
    if zupt is not None:
        table["zupt"] = zupt
    if ctrl is not None:
        for i, name in enumerate(STATE_NAMES[X:Z + 1]):
            table[f"{name}_ctrl"] = ctrl[:, i]
    return table


def covariance_table(t, P_upper, names=STATE_NAMES):
    """``t`` and the upper triangle of P, columns ``P_<row state>_<column state>`` of the states
    ``names``, in :func:`~kalnav_cli.core.state.covariance_pairs` order."""
    table = {"t": t}
    for m, (i, j) in enumerate(covariance_pairs(len(names))):
        table[covariance_column(i, j, names)] = P_upper[:, m]
    return table


def residual_table(ledger, prepared):
    """One row per scalar measurement component: the residual ledger rows of one chunk.

    ``ledger`` holds the loop's ledger columns (:data:`~kalnav_cli.replay.engine.LEDGER_COLUMNS`);
    the text columns (sensor, type, field, reason) are :class:`~kalnav_cli.coded.Coded`.
    """
    log, sensors = prepared.log, prepared.sensors
    event = prepared.order[ledger["ledger_event"]]
    comp = ledger["ledger_component"]
    sensor = prepared.sensor_index[event]
    return {
        "t": log.t[event],
        "sensor": Coded(sensor, sensors.names),
        "type": Coded(sensor, sensors.types),
        "field": Coded(sensors.field_codes[sensor, comp], ALL_FIELDS),
        "z": prepared.event_z[ledger["ledger_event"], comp],
        "predicted": ledger["ledger_predicted"],
        "innovation": ledger["ledger_innovation"],
        "innovation_sigma": ledger["ledger_innovation_sigma"],
        "nis": ledger["ledger_nis"],
        "dof": ledger["ledger_dof"],
        "gate": ledger["ledger_gate"],
        "accepted": ledger["ledger_accepted"],
        "reason": Coded(ledger["ledger_reason"], records.REASON_NAMES),
        "file_index": log.file_index[event],
        "source_row": log.row_index[event] + 1,
    }


def build_manifest(config: Config, log, command_line, nav_frame=None):
    """Provenance of a run: versions, effective config and hash, inputs with hashes and rows, and
    the georeferenced nav frame when there is one (``NavFrame.to_dict``, key ``nav_frame``)."""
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
    } | ({} if nav_frame is None else {"nav_frame": nav_frame.to_dict()})


def write_outputs(result: RunResult, out_dir, fmt="parquet", force=False, input_paths=()):
    """Write a run folder atomically: the three tables, summary.json/.md and manifest.json."""
    return write_run(out_dir, result.tables, _documents(result.summary, result.manifest), fmt=fmt, force=force,
                     input_paths=input_paths)


def _documents(summary, manifest) -> dict:
    return {"summary.json": summary, "summary.md": summary_markdown(summary), "manifest.json": manifest}

