"""Run summary: per-sensor acceptance, innovation statistics and NIS against its chi-square band.

Built from the loop's output arrays, its filter events and the ledger's statistics
(:mod:`kalnav_cli.ledger_stats`; numpy/scipy only); rendered as
``summary.json`` (SI units, radians) and ``summary.md`` (angles in degrees).
"""

import math

import numpy as np

from kalnav_cli.core.chi2 import chi2_band
from kalnav_cli.core.state import IS_ANGLE, STATE_NAMES, STATE_UNITS
from kalnav_cli.replay import records
from kalnav_cli.replay.filter_events import filter_event_records, filter_event_warnings

_DEG = math.degrees(1.0)

#: Unit and scale from SI of each measurement field as shown in summary.md.
FIELD_DISPLAY = {
    "v": ("m/s", 1.0),
    "steer": ("deg", _DEG),
    "wz": ("deg/s", _DEG),
    "yaw": ("deg", _DEG),
    "pitch": ("deg", _DEG),
    "roll": ("deg", _DEG),
    "x": ("m", 1.0),
    "y": ("m", 1.0),
    "z": ("m", 1.0),
}

#: Scale from SI and unit of each state as shown in summary.md (angles and rates in degrees).
STATE_DISPLAY = {
    name: (_DEG, {"rad": "deg", "rad/s": "deg/s"}[unit]) if is_angle or name == "wz" else (1.0, unit)
    for name, unit, is_angle in zip(STATE_NAMES, STATE_UNITS, IS_ANGLE)
}

#: Two-sided probability of the NIS band reported for each sensor.
NIS_BAND_PROBABILITY = 0.95


def nis_band(total_dof: int, n_readings: int, probability: float = NIS_BAND_PROBABILITY):
    """Band of the mean NIS of ``n_readings`` consistent readings with ``total_dof`` in all.

    The sum of the NIS is chi-square with ``total_dof`` degrees of freedom, so the mean lies in
    ``chi2_band(total_dof, probability) / n_readings``.
    """
    lo, hi = chi2_band(total_dof, probability)
    return [float(lo / n_readings), float(hi / n_readings)]


def _sensor_summary(type_name, enabled, stats, n_rows):
    """The ``sensors`` entry of one sensor from its :class:`~kalnav_cli.ledger_stats.SensorStats`."""
    summary = {
        "type": type_name,
        "enabled": bool(enabled),
        "rows": int(n_rows),
        "components": stats.components,
        "accepted": stats.accepted(),
        "rejected": {r: n for r in records.REASON_NAMES[1:] if (n := stats.count(r))},
        "fields": {},
    }
    for field in stats.fields:
        n = stats.accepted(field)
        summary["fields"][field] = {
            "accepted": n,
            "innovation_mean": stats.innovation_mean(field) if n else None,
            "innovation_rms": stats.innovation_rms(field) if n else None,
        }
    # one NIS per accepted reading (the ledger repeats it on each component of the reading)
    n_readings = stats.readings_accepted
    summary["readings_accepted"] = n_readings
    if n_readings:
        band = nis_band(stats.dof_sum, n_readings)
        mean_nis = stats.nis_sum / n_readings
        summary["mean_nis"] = mean_nis
        summary["mean_dof"] = stats.dof_sum / n_readings
        summary["nis_band_95"] = band
        summary["nis_in_band"] = bool(band[0] <= mean_nis <= band[1])
    else:
        summary["mean_nis"] = summary["mean_dof"] = summary["nis_band_95"] = summary["nis_in_band"] = None
    return summary


def build_summary(stats, track, out, log, sensors):
    """Summary document of a run (see module docstring); deterministic, JSON-serialisable.

    Parameters
    ----------
    stats : LedgerStats
        The residual ledger's statistics (:class:`~kalnav_cli.ledger_stats.LedgerStats`).
    track
        ``rows`` and ``distance_m`` of the state track (:class:`kalnav_cli.pipeline.Track`).
    out : dict
        The loop's ``final_t``, ``final_x``, ``final_P``.
    log : LogData
    sensors : SensorTable
    """
    rows_per_sensor = np.bincount(
        np.array([sensors.names.index(n) for n in log.sensor_names], dtype=np.int64)[log.sensor]
        if log.t.size
        else np.zeros(0, dtype=np.int64),
        minlength=len(sensors.names),
    )
    warnings = list(log.warnings)
    for name, enabled in zip(sensors.names, sensors.enabled):
        if not enabled:
            warnings.append(f"sensor '{name}' is disabled in the config; its readings are ledgered, not applied")
    events = filter_event_records(out, sensors.names)
    warnings += filter_event_warnings(events)
    final_sigma = np.sqrt(np.clip(np.diag(out["final_P"]), 0.0, None))
    accepted = int(stats.accepted.sum())
    return {
        "t_start_s": float(log.t.min()),
        "t_end_s": float(out["final_t"]),
        "duration_s": float(out["final_t"] - log.t.min()),
        "distance_m": track.distance_m,
        "rows_read": int(log.t.size),
        "state_rows": int(track.rows),
        "measurement_components": stats.rows,
        "accepted": accepted,
        "rejected": stats.rows - accepted,
        "duplicates": int(log.n_duplicates),
        "sorted_rows_moved": int(log.n_sorted_moved),
        "silent_sensors": list(log.silent_sensors),
        "final_state": {n: float(v) for n, v in zip(STATE_NAMES, out["final_x"])},
        "final_sigma": {n: float(v) for n, v in zip(STATE_NAMES, final_sigma)},
        "sensors": {
            name: _sensor_summary(type_name, enabled, stats.sensor(name), rows_per_sensor[i])
            for i, (name, type_name, enabled) in enumerate(zip(sensors.names, sensors.types, sensors.enabled))
        },
        "filter_events": events,
        "warnings": warnings,
    }


def _fmt(value, digits=3):
    if value is None:
        return "-"
    return f"{value:.{digits}g}" if abs(value) < 1e-3 or abs(value) >= 1e5 else f"{value:.{digits}f}"


def _health_markdown(health) -> list:
    """The Health section: overall verdict and one row per finding (or per sensor without any)."""
    if health is None:
        return []
    lines = [
        f"## Health: {health['overall']}",
        "",
        "| sensor | verdict | check | level | finding |",
        "| --- | --- | --- | --- | --- |",
    ]
    for name, sensor in health["sensors"].items():
        verdict = sensor["verdict"] if sensor["verdict"] != "fail" else "**fail**"
        lines += [f"| {name} | {verdict} | {f['check']} | {f['level']} | {f['message']} |" for f in sensor["findings"]]
        if not sensor["findings"]:
            lines.append(f"| {name} | {verdict} | - | - | - |")
    thresholds = ", ".join(f"{key} = {value:g}" for key, value in health["thresholds"].items())
    return lines + ["", f"Thresholds ([health]): {thresholds}.", ""]


def _run_notes_markdown(summary) -> list:
    """The Filter mode, Alterations and Initialisation sections, for the runs that have them."""
    lines = []
    mode = summary.get("filter_mode")
    if mode is not None:
        lines += [f"## Filter mode: {mode['mode']}", "", f"- covariance transition: {mode['covariance_transition']}"]
        if mode["mode"] == "lkf":
            span = mode["reference_span_s"]
            lines.append(f"- reference: {mode['reference_source']} ({mode['reference_rows']} rows, "
                         f"{span[0]:.3f} to {span[1]:.3f} s)")
        lines.append("")
    altered = summary.get("alterations")
    if altered is not None:
        lines += _alterations_markdown(altered, summary["sensors"])
    init = summary.get("initialisation")
    if init is not None:
        lines += [f"## Initialisation: {init['mode']}", "", "| state | from | t (s) | value | sigma | unit |",
                  "| --- | --- | --- | --- | --- | --- |"]
        for name, (scale, unit) in STATE_DISPLAY.items():
            state = init["states"][name]
            lines.append(f"| {name} | {state['from']} | {state['t']:.3f} | {_fmt(state['value'] * scale)} | "
                         f"{_fmt(state['sigma'] * scale)} | {unit} |")
        lines.append("")
    return lines


def _alterations_markdown(altered, sensors) -> list:
    """The Alterations section: the options, then one row per sensor they touched (readings
    withheld or time-shifted, or ``--noise`` added), in the order of ``sensors``."""
    specs = " ".join(f"`{spec}`" for spec in altered["specs"]) or "none (time offsets of the config)"
    noise = altered.get("noise", {"sigma": {}, "readings": {}})
    touched = [name for name in sensors if name in altered["sensors"] or name in noise["sigma"]]
    lines = ["## Alterations (what-if run)", "", f"Options: {specs}.", "",
             "| sensor | time offset | readings withheld | readings shifted | noise added (sigma) |",
             "| --- | --- | --- | --- | --- |"]
    for name in touched:
        counts = altered["sensors"].get(name, {"withheld": 0, "shifted": 0})
        offset = altered["time_offsets_s"].get(name)
        shown = "-" if offset is None else f"{offset['seconds']:+g} s ({offset['from']})"
        lines.append(f"| {name} | {shown} | {counts['withheld']} | {counts['shifted']} | "
                     f"{_noise_cell(noise, name, sensors[name]['fields'])} |")
    return lines + [""]


def _noise_cell(noise, name, fields) -> str:
    """A sensor's ``--noise`` sigma in the display unit of its fields (angles in degrees), and
    the number of its readings it was added to; SI units for a sensor without ledger rows."""
    if name not in noise["sigma"]:
        return "-"
    unit, scale = FIELD_DISPLAY[next(iter(fields))] if fields else ("(SI units)", 1.0)
    return f"{_fmt(noise['sigma'][name] * scale)} {unit} on {noise['readings'][name]} readings"


def _calibration_markdown(summary) -> list:
    """The Calibration states section: each appended state's final estimate and sigma against
    its prior, for the runs that have them (:mod:`kalnav_cli.augmentation`)."""
    states = summary.get("calibration_states")
    if not states:
        return []
    lines = ["## Calibration states", "",
             "| state | model | final | sigma | initial | initial sigma | unit | sigma / initial |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, state in states.items():
        lines.append(f"| {name} | {state['model']} | {_fmt(state['value'], 4)} | {_fmt(state['sigma'], 3)} | "
                     f"{_fmt(state['initial'])} | {_fmt(state['initial_sigma'])} | {state['unit']} | "
                     f"{state['sigma_ratio']:.3f} |")
    return lines + ["", "A sigma ratio near 1 means the log did not determine the state.", ""]


def _events_markdown(events) -> list:
    """The Filter events section: zero-velocity intervals, disabled and re-enabled sensors,
    divergences and pitch clamps, in time order."""
    lines = ["", "## Filter events", ""]
    if not events:
        return lines + ["- none"]
    lines += ["| t (s) | kind | event |", "| --- | --- | --- |"]
    return lines + [f"| {e['t']:.3f} | {e['kind']} | {e['message'].replace('|', '/')} |" for e in events]


def summary_markdown(summary) -> str:
    """Render the summary as Markdown (angles in degrees)."""
    lines = [
        "# kalnav replay summary",
        "",
        f"- duration: {summary['duration_s']:.1f} s ({summary['t_start_s']:.3f} to {summary['t_end_s']:.3f} s)",
        f"- distance travelled (estimated): {summary['distance_m']:.1f} m",
        f"- rows read: {summary['rows_read']}; measurement components: {summary['measurement_components']} "
        f"({summary['accepted']} accepted, {summary['rejected']} rejected)",
        f"- duplicates: {summary['duplicates']}; rows moved by --sort: {summary['sorted_rows_moved']}",
        "",
        *_run_notes_markdown(summary),
        *_calibration_markdown(summary),
        *_health_markdown(summary.get("health")),
        "## Sensors",
        "",
        "| sensor | type | rows | accepted | rejected (reason: count) | mean NIS | 95% band | in band |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, s in summary["sensors"].items():
        rejected = ", ".join(f"{r}: {n}" for r, n in s["rejected"].items()) or "-"
        band = "-" if s["nis_band_95"] is None else f"{s['nis_band_95'][0]:.2f} to {s['nis_band_95'][1]:.2f}"
        in_band = "-" if s["nis_in_band"] is None else ("yes" if s["nis_in_band"] else "**no**")
        mean = "-" if s["mean_nis"] is None else f"{s['mean_nis']:.2f} (dof {s['mean_dof']:.2f})"
        lines.append(
            f"| {name} | {s['type']}{'' if s['enabled'] else ' (disabled)'} | {s['rows']} | {s['accepted']} | "
            f"{rejected} | {mean} | {band} | {in_band} |"
        )
    lines += ["", "## Innovations (accepted readings)", "", "| sensor | field | mean | RMS | unit |", "| --- | --- | --- | --- | --- |"]
    for name, s in summary["sensors"].items():
        for field, f in s["fields"].items():
            unit, scale = FIELD_DISPLAY[field]
            mean = None if f["innovation_mean"] is None else f["innovation_mean"] * scale
            rms = None if f["innovation_rms"] is None else f["innovation_rms"] * scale
            lines.append(f"| {name} | {field} | {_fmt(mean)} | {_fmt(rms)} | {unit} |")
    lines += ["", "## Final state", "", "| state | value | sigma | unit |", "| --- | --- | --- | --- |"]
    for name, (scale, unit) in STATE_DISPLAY.items():
        lines.append(
            f"| {name} | {_fmt(summary['final_state'][name] * scale)} | {_fmt(summary['final_sigma'][name] * scale)} | {unit} |"
        )
    lines += _events_markdown(summary.get("filter_events", []))
    lines += ["", "## Warnings", ""]
    lines += [f"- {w}" for w in summary["warnings"]] or ["- none"]
    return "\n".join(lines) + "\n"
