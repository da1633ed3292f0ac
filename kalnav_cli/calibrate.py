"""Library use case of ``kalnav calibrate``: the batch calibration fits of logs, written as a new
config and a report.

::

    from kalnav_cli.calibrate import calibrate, write_calibrated_config
    run = calibrate(["drive.parquet"], load_config("car.toml"))
    run.calibration.get("encoder", "scale_error").value
    write_calibrated_config(run, "car-calibrated.toml")

The readings are converted by each model (slant, heading convention, steering ratio) but NOT
corrected by the config's calibration keys, so the fits find absolute values that replace the
config's. Event times are the logged times plus the configured ``time_offset_s``, so a fitted
time offset is a correction added to the configured one. The readings a replay would not apply
for what they are (exact repeats, fixes the GPS quality rules drop, rows an input marks
unusable) are left out of the fits.
"""

import math
import os
import textwrap
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kalnav_cli.calibration import Calibration, SensorInfo, calibrate_readings
from kalnav_cli.calibration.motion import Series, field_series
from kalnav_cli.calibration.acceleration import ImuSeries
from kalnav_cli.calibration.observability import MIN_OFFSET_SIGMAS, ODOMETRY_WINDOW_S
from kalnav_cli.config import Config
from kalnav_cli.config.schema import GYRO_IMU_FIELDS
from kalnav_cli.config.toml_text import dump_toml
from kalnav_cli.config.validate import build_config
from kalnav_cli.core.angles import wrap
from kalnav_cli.core.state import STATE_NAMES
from kalnav_cli.errors import ConfigError, OutputError
from kalnav_cli.io.writers import write_run, write_text_atomically
from kalnav_cli.run_folder import read_truth
from kalnav_cli.models.correction import deviation
from kalnav_cli.models.dispatch import MODEL_MODULES
from kalnav_cli.pipeline import build_sensor_table, input_files, read_replay_logs, replay

_DEG = 180.0 / math.pi

#: Where an estimate goes: (sensor type, estimate name) -> (config key, list index or None,
#: factor from the estimate's SI unit to the key's unit).
CONFIG_KEYS = {
    ("encoder", "scale_error"): ("scale_error", None, 1.0),
    ("doppler", "scale_error"): ("scale_error", None, 1.0),
    ("steering", "bias"): ("bias_deg", None, _DEG),
    ("steering", "scale_error"): ("scale_error", None, 1.0),
    ("steering", "cubic"): ("cubic_per_rad2", None, 1.0),
    ("gyro", "bias"): ("bias_degps", None, _DEG),
    ("compass", "bias"): ("bias_deg", None, _DEG),
    **{("compass", f"deviation_{c}"): ("deviation_deg", i, _DEG) for i, c in enumerate(("a1", "b1", "a2", "b2"))},
    **{("ahrs", f"{a}_bias"): ("bias_deg", i, _DEG) for i, a in enumerate(("pitch", "roll", "yaw"))},
    **{("ahrs", f"yaw_deviation_{c}"): ("yaw_deviation_deg", i, _DEG) for i, c in enumerate(("a1", "b1", "a2", "b2"))},
}

#: The config key whose sigma a fit's residual misfit suggests: (type, estimate) -> (text, factor).
SUGGESTED_SIGMA = {
    ("steering", "bias"): ("sigma_deg = {:.2g}", _DEG),
    ("gyro", "bias"): ("sigma_degps = {:.2g}", _DEG),
    ("compass", "bias"): ("sigma_deg = {:.2g}", _DEG),
    ("ahrs", "pitch_bias"): ("sigma_deg = {:.2g}", _DEG),
    ("ahrs", "roll_bias"): ("sigma_deg = {:.2g}", _DEG),
    ("ahrs", "yaw_bias"): ("yaw sigma = {:.2g} deg (sigma_deg * yaw_sigma_factor)", _DEG),
    ("doppler", "scale_error"): ("speed sigma = {:.2g} m/s (noise model max(sigma_min_mps, scale_factor |v|))", 1.0),
}


#: The yaw deviations fitted with a bias: (sensor type, bias estimate, deviation estimates'
#: prefix, config key). A bias fitted without its deviation (less than a full turn) absorbed
#: the deviation at the headings driven, so an older deviation is cleared, not kept beside it.
DEVIATIONS = (
    ("compass", "bias", "deviation_", "deviation_deg"),
    ("ahrs", "yaw_bias", "yaw_deviation_", "yaw_deviation_deg"),
)

#: Why a suggested sigma is only a comment.
SIGMA_NOT_APPLIED = (
    "Suggested sigmas are the fits' residual misfits: they hold the reference's own errors (GPS, "
    "gyro, speed) and any model misfit besides the sensor's noise, and a filter's sigma is a "
    "tuning that also covers time-correlated errors the fit does not see; they are comments, "
    "not applied.")


#: The calibration states the augmented filter gives each enabled sensor when the config declares
#: none (``[sensors.<name>.states]``): random constants with wide priors, in each state's unit
#: (a fraction; deg, deg/s), but for the compass bias a random walk of 0.01 deg^2/s, since a
#: compass's deviation changes with heading (seed 8.3.3.3) and a constant would hold the filter
#: to the mean of the headings driven (measured on the simulated calibration drive: the encoder
#: scale 5.1 sigma off its truth with a constant compass bias, 1.8 sigma with the walk). GPS and
#: survey position biases are left out: with no other absolute position they are not observable.
DEFAULT_STATES = {
    "encoder": {"scale_error": {"sigma": 0.1}},
    "doppler": {"scale_error": {"sigma": 0.1}},
    "steering": {"scale_error": {"sigma": 0.2}, "bias": {"sigma": 5.0}},
    "gyro": {"bias": {"sigma": 2.0}},
    "compass": {"bias": {"model": "random_walk", "sigma": 20.0, "psd": 0.01}},
    "ahrs": {"bias": {"sigma": 5.0}},
}


@dataclass(frozen=True)
class FilterEstimates:
    """The augmented filter's calibration states (seed 5): a replay with them appended.

    Attributes
    ----------
    config_source : str
        Where the states came from: the config's own tables, or :data:`DEFAULT_STATES`.
    estimates : dict
        The summary's ``calibration_states`` (:meth:`~kalnav_cli.augmentation.Augmentation.estimates`):
        final values and sigmas in display units, relative to the config's calibration keys.
    t : numpy.ndarray, shape (k,)
        Output times (s).
    tracks : dict
        State name -> ``(value, sigma)`` over ``t``, each (k,), SI units.
    """

    config_source: str
    estimates: dict
    t: np.ndarray
    tracks: dict


@dataclass(frozen=True)
class CalibrationRun:
    """The fits of a set of logs and what they were made from.

    Attributes
    ----------
    calibration : Calibration
        The estimates and their observability notes.
    config : Config
        The config the logs were read with.
    log_paths : tuple of str
    reference_path : str or None
        The truth/states table used as the fits' reference.
    figures : dict
        Arrays for the report's plots (:mod:`kalnav_cli.plots.calibration`): ``steering`` and
        ``heading`` (sensor -> dict of arrays) and ``speed_windows`` (sensor -> dict).
    filter : FilterEstimates or None
        The augmented filter's estimates (None when not asked for).
    """

    calibration: Calibration
    config: Config
    log_paths: tuple
    reference_path: "str | None"
    figures: dict
    filter: "FilterEstimates | None" = None


def calibrate(log_paths, config: Config, reference_path=None, sort=False, augmented=True,
              odometry_window_s: float = ODOMETRY_WINDOW_S) -> CalibrationRun:
    """Read logs with ``config`` and fit every calibration the readings support; with
    ``augmented``, also replay them through the filter with calibration states
    (:func:`filter_estimates`, handed the logs as read here: they are read once).

    Parameters
    ----------
    log_paths : sequence of str or Path
    config : Config
    reference_path : str or Path or None
        A truth or states table (columns ``t`` and the 8 states, SI units, radians): the fits'
        independent reference (:func:`~kalnav_cli.calibration.calibrate_readings`).
    sort : bool
        Sort out-of-order rows by time (as ``kalnav replay --sort``).
    augmented : bool
        Run the augmented filter too.
    odometry_window_s : float
        Window length of the gyro-free odometry fit (s; :func:`~kalnav_cli.calibration.calibrate_readings`).

    Raises
    ------
    KalnavError
        Unreadable logs or reference, a reference without a state column, an odometry window
        that is not positive.
    """
    sensors = build_sensor_table(config)
    read = read_replay_logs(log_paths, config, sort)  # georeferenced gps fixes in the nav frame
    log, low_quality = read.log, read.low_quality
    # the readings a replay would not apply for what they are: repeats, fixes the quality rules
    # drop, rows the input marks unusable
    left_out = log.duplicate | low_quality | log.unusable
    sensor_index = np.array([sensors.names.index(n) for n in log.sensor_names], dtype=np.int64)[log.sensor]
    readings = {}
    for i, name in enumerate(sensors.names):
        rows = np.flatnonzero((sensor_index == i) & ~left_out)
        if rows.size:
            t = log.t[rows] + config.sensors[name].time_offset_s
            order = np.argsort(t, kind="stable")
            readings[name] = (t[order], MODEL_MODULES[sensors.types[i]].convert(log.values[rows[order]],
                                                                                 sensors.params[i]))
    reference = None if reference_path is None else read_reference(reference_path)
    imu = _imu_series(log, sensor_index, left_out, sensors.names, config)
    infos = {name: SensorInfo(sensor.type, tuple(sensor.params.get("lever_arm_body_m", (0.0, 0.0, 0.0))),
                              sensor.params.get("lateral_offset_m", 0.0))
             for name, sensor in config.sensors.items()}
    calibration = calibrate_readings(readings, infos, config.vehicle.wheelbase_m, reference, odometry_window_s, imu)
    figures = _figures(calibration, readings, infos, reference)
    estimates = filter_estimates(log_paths, config, sort, read) if augmented else None
    return CalibrationRun(calibration, config, tuple(str(p) for p in log_paths),
                          None if reference_path is None else str(reference_path), figures, estimates)


def _imu_series(log, sensor_index: np.ndarray, left_out: np.ndarray, names: tuple, config: Config) -> dict:
    """Gyro name -> :class:`~kalnav_cli.calibration.acceleration.ImuSeries` of the rows that carry
    both IMU columns (``acc_forward``, ``pitch_rate``; :data:`~kalnav_cli.config.schema.GYRO_IMU_FIELDS`),
    at the gyro's event times; gyros without them are left out."""
    imu = {}
    for i, name in enumerate(names):
        if config.sensors[name].type != "gyro" or log.quality is None:
            continue
        rows = np.flatnonzero((sensor_index == i) & ~left_out)
        columns = log.quality[rows][:, [GYRO_IMU_FIELDS.index("acc_forward"), GYRO_IMU_FIELDS.index("pitch_rate")]]
        both = np.all(np.isfinite(columns), axis=1)
        rows, columns = rows[both], columns[both]
        if rows.size:
            t = log.t[rows] + config.sensors[name].time_offset_s
            order = np.argsort(t, kind="stable")
            imu[name] = ImuSeries(Series(t[order], columns[order, 0]), Series(t[order], columns[order, 1]))
    return imu


def augmented_config(config: Config) -> Config:
    """``config`` itself when it declares calibration states, else ``config`` with
    :data:`DEFAULT_STATES` for each enabled sensor of a type listed there."""
    if any(sensor.states for sensor in config.sensors.values()):
        return config
    document = config.to_dict()
    for name, sensor in config.sensors.items():
        if sensor.enabled and sensor.type in DEFAULT_STATES:
            document["sensors"][name]["states"] = DEFAULT_STATES[sensor.type]
    return build_config(document, f"{config.source} with kalnav calibrate's default calibration states")


def filter_estimates(log_paths, config: Config, sort=False, read=None) -> "FilterEstimates | None":
    """Replay the logs with calibration states (:func:`augmented_config`): each state's final
    value and sigma, and its track over the run; None when no sensor can have one.

    ``read``: the logs as :func:`~kalnav_cli.pipeline.read_replay_logs` read them with ``config``,
    so that they are not read again (the augmented config only adds calibration states, so it
    reads them alike)."""
    augmented = augmented_config(config)
    if not any(sensor.states for sensor in augmented.sensors.values()):
        return None
    result = replay(log_paths, augmented, sort=sort, read=read)
    states = result.tables["states"]
    estimates = result.summary["calibration_states"]
    tracks = {name: (states[name], states[f"sigma_{name}"]) for name in estimates}
    return FilterEstimates(augmented.source, estimates, states["t"], tracks)


def read_reference(path) -> tuple:
    """``(t (m,), states (m, 8))`` of a truth or states table (:func:`~kalnav_cli.run_folder.read_truth`:
    LogFormatError naming a missing column, a row whose time does not increase or a value that
    is not a finite number)."""
    table = read_truth(path)
    return (np.asarray(table["t"], float), np.column_stack([np.asarray(table[n], float) for n in STATE_NAMES]))


def _figures(calibration: Calibration, readings: dict, infos: dict, reference) -> dict:
    """The arrays of the report's plots: the fits' own (:attr:`Calibration.fitted`: the steering
    curve, the speed scale per window) and the yaw error curve of each compass and AHRS."""
    truth = {} if reference is None else {"yaw": Series(reference[0], np.unwrap(reference[1][:, STATE_NAMES.index("yaw")]))}
    figures = {"steering": {name: arrays for name, arrays in calibration.fitted["steering"].items()
                            if calibration.get(name, "bias").determined},
               "heading": {}, "speed_windows": dict(calibration.fitted["speed_windows"])}
    for name, info in infos.items():
        if name in readings and info.type in ("compass", "ahrs"):
            prefix = "yaw_" if info.type == "ahrs" else ""
            if calibration.get(name, prefix + "bias").determined:
                yaw = field_series(*readings[name], info.type, "yaw")
                figures["heading"][name] = _heading_figure(calibration, name, prefix, yaw, truth)
    return figures


def _heading_figure(calibration: Calibration, name: str, prefix: str, yaw: Series, truth: dict) -> dict:
    """The fitted yaw error ``bias + dev(psi)`` over a full turn and, against a reference yaw, the
    readings' errors."""
    coefficients = [calibration.get(name, f"{prefix}deviation_{c}") for c in ("a1", "b1", "a2", "b2")]
    coefficients = [c.value if c.determined else 0.0 for c in coefficients]
    bias = calibration.get(name, prefix + "bias").value
    psi = np.linspace(-math.pi, math.pi, 361)
    figure = {"curve_psi_rad": psi, "curve_rad": bias + deviation(psi, coefficients)[0],
              "psi_rad": np.zeros(0), "error_rad": np.zeros(0)}
    if "yaw" in truth:
        psi_ref, valid = truth["yaw"].at(yaw.t)
        figure["psi_rad"] = wrap(psi_ref[valid])
        figure["error_rad"] = wrap(yaw.values[valid] - psi_ref[valid])
    return figure


def calibrated_document(run: CalibrationRun) -> tuple:
    """The input config's effective document with every determined value set.

    Returns
    -------
    document : dict
        Nested plain dict (:meth:`Config.to_dict`), values in the keys' units (deg for ``_deg``).
    comments : dict
        Key path (tuple) -> comment lines above it: value, sigma, method and data of each estimate.
    header : list of str
        The comment block at the top: provenance, the undetermined items and their reasons.
    """
    document, comments = run.config.to_dict(), {}
    for estimate in run.calibration.estimates:
        if not estimate.determined or _insignificant_offset(estimate):
            continue
        sensor = run.config.sensors[estimate.sensor]
        table = document["sensors"][estimate.sensor]
        if estimate.name == "time_offset_s":
            # the fit's offset is a correction to the configured one (event times used it)
            key, index, factor, value = "time_offset_s", None, 1.0, sensor.time_offset_s + estimate.value
        else:
            key, index, factor = CONFIG_KEYS[(sensor.type, estimate.name)]
            value = estimate.value * factor
        if index is None:
            table[key] = value
        else:
            table[key] = list(table[key]) + [0.0] * (index + 1 - len(table[key]))
            table[key][index] = value
        comments.setdefault(("sensors", estimate.sensor, key), []).extend(_estimate_comment(sensor.type, estimate,
                                                                                               factor))
    _clear_stale_deviations(run, document, comments)
    return document, comments, _header(run)


def _determined(calibration: Calibration, sensor: str, name: str) -> bool:
    """Whether the calibration has a determined estimate ``sensor.name``."""
    return any(e.determined for e in calibration.estimates if (e.sensor, e.name) == (sensor, name))


def _insignificant_offset(estimate) -> bool:
    """A determined time offset within :data:`MIN_OFFSET_SIGMAS` sigmas of zero."""
    return estimate.name == "time_offset_s" and abs(estimate.value) < MIN_OFFSET_SIGMAS * estimate.sigma


def _clear_stale_deviations(run: CalibrationRun, document: dict, comments: dict) -> None:
    """Empty a configured yaw deviation whose bias was refitted without a deviation (:data:`DEVIATIONS`)."""
    for name, sensor in run.config.sensors.items():
        for type_name, bias, prefix, key in DEVIATIONS:
            table = document["sensors"][name]
            if sensor.type != type_name or not table.get(key):
                continue
            if _determined(run.calibration, name, bias) and not _determined(run.calibration, name, f"{prefix}a1"):
                old = ", ".join(f"{v:g}" for v in table[key])
                table[key] = []
                comments.setdefault(("sensors", name, key), []).append(
                    f"cleared (was [{old}]): the deviation was not fitted and the {bias} above was fitted "
                    "without one, so it holds the deviation at the headings driven")


def _estimate_comment(type_name: str, estimate, factor: float) -> list:
    unit = {1.0: estimate.unit, _DEG: estimate.unit.replace("rad", "deg")}[factor].replace("1", "").strip()
    data = ", ".join(f"{k} {v:.6g}" if isinstance(v, float) else f"{k} {v}" for k, v in estimate.data.items())
    lines = [f"{estimate.name} = {estimate.value * factor:.6g} +- {estimate.sigma * factor:.2g} {unit} "
             f"(1 sigma): {estimate.method}" + (f"; data: {data}" if data else "")]
    if estimate.note:
        lines.append(f"caution: {estimate.note}")
    if estimate.suggested_sigma is not None and (type_name, estimate.name) in SUGGESTED_SIGMA:
        template, to_unit = SUGGESTED_SIGMA[(type_name, estimate.name)]
        lines.append(f"suggested {template.format(estimate.suggested_sigma * to_unit)} from the fit's misfit "
                     "(not applied; see the top of this file)")
    return [line for text in lines for line in textwrap.wrap(text, 98, break_long_words=False)]


def _header(run: CalibrationRun) -> list:
    reference = f", reference {run.reference_path}" if run.reference_path else ""
    lines = [f"Calibrated by kalnav calibrate from {', '.join(run.log_paths)} with the config "
             f"{run.config.provenance}{reference}.",
             "The fits used the readings converted but without the input config's calibration keys, so "
             "the values below are absolute and replace them; a time_offset_s is the configured offset "
             "plus the fitted correction. Each value written has its sigma, method and data in a comment "
             "above it.", SIGMA_NOT_APPLIED]
    missing = [e for e in run.calibration.estimates if not e.determined]
    if missing:
        lines.append("Not determined, not written (the input's values are kept):")
        lines += [f"- {e.sensor}.{e.name}: {e.note}" for e in missing]
    offsets = [e for e in run.calibration.estimates if e.determined and _insignificant_offset(e)]
    if offsets:
        lines.append(f"Time offsets within {MIN_OFFSET_SIGMAS:g} sigma of zero, not written:")
        lines += [f"- {e.sensor}.time_offset_s: {e.value * 1e3:+.1f} +- {e.sigma * 1e3:.1f} ms" for e in offsets]
    cautions = [e for e in run.calibration.estimates if e.determined and e.note]
    if cautions:
        lines.append("Written with a caution:")
        lines += [f"- {e.sensor}.{e.name}: {e.note}" for e in cautions]
    return [line for text in lines for line in (textwrap.wrap(text, 98, break_long_words=False,
                                                              subsequent_indent="  " if text[0] == "-" else "")
                                                or [""])]


def check_config_output(out_path, input_paths, force=False):
    """Raise :class:`OutputError` if :func:`write_calibrated_config` would refuse ``out_path``: it
    is one of ``input_paths``, or exists and ``force`` is not set."""
    out = Path(out_path)
    for path in input_paths:
        if out.exists() and Path(path).exists() and os.path.samefile(out, path):
            raise OutputError(f"{out}: is an input ({path}); the calibrated config is never written over an input")
    if out.exists() and not force:
        raise OutputError(f"{out}: exists (use --force to replace it)")


def write_calibrated_config(run: CalibrationRun, out_path, force=False, protected=()) -> Path:
    """Write the calibrated config (:func:`calibrated_document`) atomically.

    Parameters
    ----------
    run : CalibrationRun
    out_path : str or Path
    force : bool
        Replace an existing file (never an input).
    protected : sequence of str or Path
        Input files that must not be written over, besides the run's config, logs and reference.

    Raises
    ------
    OutputError
        ``out_path`` is an input file, or exists without ``force``.
    ConfigError
        A calibrated value outside its key's range (the message names the key).
    """
    out = Path(out_path)
    check_config_output(out, input_files(run.log_paths, run.config.source, run.reference_path) + list(protected),
                        force)
    document, comments, header = calibrated_document(run)
    text = dump_toml(document, lambda parts: comments.get(parts, ()), header)
    try:
        build_config(tomllib.loads(text), str(out))
    except ConfigError as err:
        raise ConfigError(f"calibrated value not accepted: {err}") from None
    return write_text_atomically(out, text)


def report_markdown(run: CalibrationRun, figures=()) -> str:
    """report.md: every estimate (value, sigma, method, data, note), the observability warnings
    and the figures (file names ``figures``)."""
    lines = ["# kalnav calibrate", "", f"Logs: {', '.join(run.log_paths)}; config: {run.config.provenance}"
             + (f"; reference: {run.reference_path}" if run.reference_path else "") + ".", "",
             "The readings were converted (slant, heading convention, steering ratio) but not corrected by the "
             "config's calibration keys: the values are absolute. Values in SI units and radians, as fitted.", "",
             "| sensor | parameter | value | sigma | unit | method | data | note |", "|---|---|---|---|---|---|---|---|"]
    for e in run.calibration.estimates:
        data = ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in e.data.items())
        value = "not determined" if not e.determined else f"{e.value:.6g}"
        sigma = "" if e.sigma is None else f"{e.sigma:.2g}"
        cells = (e.sensor, e.name, value, sigma, e.unit, e.method, data, e.note or "")
        lines.append("| " + " | ".join(str(c).replace("|", "/") for c in cells) + " |")
    lines += ["", "## Observability warnings", ""]
    lines += [f"- {w}" for w in run.calibration.warnings] or ["None."]
    lines += ["", "## Suggested sigmas", "", SIGMA_NOT_APPLIED, ""]
    for e in run.calibration.estimates:
        if e.suggested_sigma is not None:
            lines.append(f"- {e.sensor}.{e.name}: residual misfit {e.suggested_sigma:.3g} (SI unit of the reading)")
    lines += _filter_markdown(run.filter)
    if figures:
        lines += ["", "## Figures", ""] + [f"![{name}]({name})" for name in figures]
    return "\n".join(lines) + "\n"


def _filter_markdown(estimates: "FilterEstimates | None") -> list:
    """The augmented filter's section of report.md."""
    if estimates is None:
        return []
    lines = ["", "## Augmented filter (seed 5)", "",
             f"A replay with calibration states appended to the state ({estimates.config_source}). Its estimates "
             "are corrections on top of the config's calibration keys (the fits above are absolute), and are "
             "not written to the config: use them to cross-check the fits, or declare the states in the config "
             "to estimate them in every replay. A sigma ratio (final over prior) near 1 means the log did not "
             "determine the state.", "",
             "| state | model | final | sigma | unit | sigma / prior |", "|---|---|---|---|---|---|"]
    for name, e in estimates.estimates.items():
        lines.append(f"| {name} | {e['model']} | {e['value']:.4g} | {e['sigma']:.2g} | {e['unit']} | "
                     f"{e['sigma_ratio']:.3f} |")
    return lines


def write_report(run: CalibrationRun, report_dir, images: dict, force=False, protected=()) -> Path:
    """report.md and the PNG ``images`` (file name -> PNG bytes, drawn from :attr:`CalibrationRun.figures`
    and the filter pass by :func:`kalnav_cli.plots.calibration.report_images`) into ``report_dir``
    (:func:`~kalnav_cli.io.write_run`: atomic, an existing non-empty folder only with ``force``,
    never one that is or holds an input of the run, :func:`~kalnav_cli.pipeline.input_files`, or a file of
    ``protected``: the calibrated config)."""
    documents = {"report.md": report_markdown(run, tuple(images)), **images}
    inputs = input_files(run.log_paths, run.config.source, run.reference_path) + list(protected)
    return write_run(report_dir, {}, documents, force=force, input_paths=inputs)

