"""Audit checks on the time stamps and the presence of readings, one sensor (or file) at a time.

``presence``
    A configured sensor without rows: warning. A sensor in the logs that the config lacks:
    blocker (replay refuses the log).
``rate``
    Info per sensor: readings, median interval (and rate), 5th and 95th percentile interval.
``gap``
    Intervals longer than ``max(GAP_FACTOR x median interval, GAP_MIN_S)`` (10 x, 1 s): warning
    with their start and end times. Survey sensors, sporadic by design, are not checked.
``time_backwards``
    Rows of a file earlier than a row above them: blocker with the row numbers (replay refuses
    the file unless ``--sort``; the other checks see the rows sorted, as ``--sort`` replays them).
``time_gap``
    Two consecutive readings of all the configured sensors so far apart that the replay refuses
    the gap (over 10^6 state rows at the output step): blocker naming both readings' rows.
``duplicates``
    Exact duplicate rows: warning with the count (replay ledgers them as ``duplicate``).
``repeated_time``
    Rows repeating a sensor's time stamp with other values: warning (the audit uses the first).
``absent``
    Rows lacking a field of their sensor (NaN; infinite values stop the read): warning with
    the count per field.
``stuck``
    A field repeating exactly the same non-zero value for at least ``STUCK_MIN_READINGS`` (10)
    readings and ``STUCK_MIN_S`` (1 s): warning (real sensors are noisy; zero is left out as
    the legitimate output of a quantised sensor at rest).
"""

import numpy as np

from kalnav_cli.audit.findings import display, finding, listed
from kalnav_cli.audit.readings import backward_rows
from kalnav_cli.audit.signals import GAP_FACTOR, GAP_MIN_S, gap_limit, intervals
from kalnav_cli.health import SPORADIC_TYPES
from kalnav_cli.replay.engine import MAX_CHUNK_OUTPUT_ROWS, largest_gap

STUCK_MIN_READINGS = 10
STUCK_MIN_S = 1.0

THRESHOLDS = {"gap_factor": GAP_FACTOR, "gap_min_s": GAP_MIN_S, "stuck_min_readings": STUCK_MIN_READINGS,
              "stuck_min_s": STUCK_MIN_S}


def timing_findings(audit) -> list:
    """Every finding of this module for an :class:`~kalnav_cli.audit.readings.AuditLog`."""
    findings = _presence(audit) + _time_backwards(audit.log)
    for stream in audit.streams.values():
        if stream.rows:
            for check in (_rate, _gap, _duplicates, _repeated_time, _absent, _stuck):
                findings += check(stream)
    return findings


def replay_gap_findings(audit, config) -> list:
    """A blocker where the replay refuses the log: two consecutive readings (of the configured
    sensors, with their time offsets) so far apart that the gap needs more state rows at the
    output step than one compiled call records (:data:`~kalnav_cli.replay.engine.MAX_CHUNK_OUTPUT_ROWS`).
    The message names both readings' files and rows."""
    log = audit.log
    offset = np.array([config.sensors[name].time_offset_s if name in config.sensors else np.nan
                       for name in log.sensor_names])
    t_all = log.t + offset[log.sensor]
    configured = np.flatnonzero(np.isfinite(t_all))
    if not configured.size:
        return []
    order = configured[np.argsort(t_all[configured], kind="stable")]
    t = t_all[order]
    i = largest_gap(t)
    step = config.filter.output_step_s
    gap = float(t[i + 1] - t[i]) if i >= 0 else 0.0
    if gap / step <= MAX_CHUNK_OUTPUT_ROWS:
        return []
    message = (f"readings {gap:.6g} s apart ({log.where(order[i])}, t = {t[i]:.6g} s, and {log.where(order[i + 1])}, "
               f"t = {t[i + 1]:.6g} s): {gap / step:.3g} state rows at the output step of {step:g} s, over the "
               f"{MAX_CHUNK_OUTPUT_ROWS:,} a replay takes in a gap (a time column in another unit, a jump in a "
               f"clock, a time offset): replay refuses the log")
    return [finding("blocker", None, "time_gap", message, value=gap, limit=MAX_CHUNK_OUTPUT_ROWS * step,
                    t_s=float(t[i]))]


def _presence(audit) -> list:
    findings = [
        finding("warning", name, "presence", "configured, but no rows in any input file")
        for name, stream in audit.streams.items()
        if not stream.rows
    ]
    findings += [
        finding("blocker", name, "presence",
                f"{rows} row(s) in the logs, but no [sensors.{name}] in the config: replay refuses the log",
                value=rows, limit=0)
        for name, rows in audit.unconfigured.items()
    ]
    return findings


def _rate(stream) -> list:
    stats = intervals(stream.t)
    disabled = " (disabled in the config)" if not stream.enabled else ""
    if stats["median_interval_s"] is None:
        message = f"{stats['readings']} reading(s) at {_times(stream.t)} s{disabled}"
        return [finding("info", stream.name, "rate", message, value=stats["readings"], t_s=stream.t[0])]
    median = stats["median_interval_s"]
    message = (f"{stats['readings']} readings from {stream.t[0]:.3f} to {stream.t[-1]:.3f} s; median interval "
               f"{median:.4g} s ({1.0 / median:.4g} Hz), 5% to 95% {stats['p5_interval_s']:.4g} to "
               f"{stats['p95_interval_s']:.4g} s{disabled}")
    return [finding("info", stream.name, "rate", message, value=median, t_s=stream.t[0])]


def _gap(stream) -> list:
    if stream.type in SPORADIC_TYPES or stream.t.size < 2:
        return []
    limit = gap_limit(stream.t)
    dt = np.diff(stream.t)
    starts = np.flatnonzero(dt > limit)
    if not starts.size:
        return []
    gaps = [f"{stream.t[i]:.3f} to {stream.t[i + 1]:.3f} s ({dt[i]:.1f} s)" for i in starts]
    message = (f"{starts.size} gap(s) longer than {limit:.3g} s (max of {GAP_FACTOR:g} x the median interval and "
               f"{GAP_MIN_S:g} s): {listed(gaps)}")
    return [finding("warning", stream.name, "gap", message, value=float(dt[starts].max()), limit=limit,
                    t_s=stream.t[starts[0]])]


def _time_backwards(log) -> list:
    findings = []
    for index, info in enumerate(log.files):
        rows, t, latest, sensor, moved = backward_rows(log, index)
        if not rows.size:
            continue
        names = sorted({log.sensor_names[s] for s in sensor})
        evidence = [f"row {r} (t = {ti:.3f} s after {tl:.3f} s)" for r, ti, tl in zip(rows, t, latest)]
        message = (f"{info.path}: time goes backwards at {rows.size} row(s) of {', '.join(names)}: "
                   f"{listed(evidence)}; replay refuses the file, --sort would move {moved} row(s)")
        findings.append(finding("blocker", names[0] if len(names) == 1 else None, "time_backwards", message,
                                value=int(rows.size), limit=0, t_s=float(t[0])))
    return findings


def _duplicates(stream) -> list:
    n = stream.duplicate_t.size
    if not n:
        return []
    message = (f"{n} exact duplicate row(s), at {_times(stream.duplicate_t)} s; replay ledgers them as "
               "duplicate and does not apply them")
    return [finding("warning", stream.name, "duplicates", message, value=n, limit=0, t_s=stream.duplicate_t[0])]


def _repeated_time(stream) -> list:
    n = stream.repeated_t.size
    if not n:
        return []
    message = (f"{n} row(s) repeat an earlier reading's time stamp with other values, at "
               f"{_times(stream.repeated_t)} s (zero intervals; the audit uses the first reading of each time)")
    return [finding("warning", stream.name, "repeated_time", message, value=n, limit=0, t_s=stream.repeated_t[0])]


def _absent(stream) -> list:
    if not stream.absent.any():
        return []
    counts = [f"{field} in {n} of {stream.rows}" for field, n in zip(stream.fields, stream.absent) if n]
    message = f"rows lacking a field value (empty or NaN): {', '.join(counts)}; replay ledgers them as missing"
    return [finding("warning", stream.name, "absent", message, value=int(stream.absent.sum()), limit=0)]


def _stuck(stream) -> list:
    runs = []
    for column, field in enumerate(stream.fields):
        values = stream.z[:, column]
        # a run starts wherever the value differs from the one before (NaN differs from all)
        starts = np.flatnonzero(np.r_[True, values[1:] != values[:-1]])
        ends = np.r_[starts[1:], values.size] - 1
        stuck = ((values[starts] != 0) & np.isfinite(values[starts]) & (ends - starts + 1 >= STUCK_MIN_READINGS)
                 & (stream.t[ends] - stream.t[starts] >= STUCK_MIN_S))
        runs += [(stream.t[a], stream.t[b], b - a + 1, field, values[a]) for a, b in zip(starts[stuck], ends[stuck])]
    if not runs:
        return []
    runs.sort()
    evidence = [f"{field} = {display(field, value)} from {t0:.3f} to {t1:.3f} s ({n} readings)"
                for t0, t1, n, field, value in runs]
    message = (f"the same value repeated exactly for at least {STUCK_MIN_READINGS} readings and {STUCK_MIN_S:g} s "
               f"(a stuck sensor?): {listed(evidence)}")
    longest = max(t1 - t0 for t0, t1, *_ in runs)
    return [finding("warning", stream.name, "stuck", message, value=longest, limit=STUCK_MIN_S, t_s=runs[0][0])]


def _times(t: np.ndarray) -> str:
    return listed([f"{ti:.3f}" for ti in t])
