"""``kalnav audit``: a pre-run look at logs, with no ground truth and no filter run.

:func:`audit_logs` reads the logs as ``kalnav replay --sort`` would (the config's sensors and
inputs) and returns a JSON-ready dict; :func:`audit_markdown` renders it. Findings are dicts
``{"level": "blocker" | "warning" | "info", "sensor": name or None, "check", "message",
"value", "limit", "t_s"}`` (values in SI units and radians, ``t_s`` the time of the first
evidence), ranked blocker > warning > info, then by sensor name, then by time.

The checks and their thresholds (module constants, listed in the result's ``thresholds``):
:mod:`~kalnav_cli.audit.timing` (presence, rate, gap, time_backwards, time_gap, duplicates,
repeated_time, absent, stuck), :mod:`~kalnav_cli.audit.motion` (clock_skew, yaw_rate,
yaw_step, stationary), :mod:`~kalnav_cli.audit.positions` (position_jump) and
:mod:`~kalnav_cli.audit.quality` (quality: readings marked low_quality). A file that
cannot be read at all (format errors, unknown sensor names) gives a single ``read`` blocker
with the reader's message, and logs without any reading a ``read`` blocker too.
"""

from kalnav_cli.audit.findings import LEVELS, finding, ranked
from kalnav_cli.audit.motion import THRESHOLDS as MOTION_THRESHOLDS
from kalnav_cli.audit.motion import motion_findings
from kalnav_cli.audit.positions import THRESHOLDS as POSITION_THRESHOLDS
from kalnav_cli.audit.positions import position_findings
from kalnav_cli.audit.quality import quality_findings
from kalnav_cli.audit.readings import read_audit_log
from kalnav_cli.audit.report import audit_markdown
from kalnav_cli.audit.signals import intervals
from kalnav_cli.audit.timing import THRESHOLDS as TIMING_THRESHOLDS
from kalnav_cli.audit.timing import replay_gap_findings, timing_findings
from kalnav_cli.config import Config, load_config
from kalnav_cli.errors import LogFormatError

__all__ = ["LEVELS", "THRESHOLDS", "audit_logs", "audit_markdown"]

#: Every threshold of the checks, by name (SI units and radians).
THRESHOLDS = {**TIMING_THRESHOLDS, **MOTION_THRESHOLDS, **POSITION_THRESHOLDS}


def audit_logs(log_paths, config=None, overrides=()) -> dict:
    """Audit logs before a run.

    Parameters
    ----------
    log_paths : sequence of str or Path
        CSV/Parquet logs (long format, or mapped by the config's ``[inputs]``).
    config : Config, str, Path or None
        A loaded config, a TOML path, or None for the built-in default.
    overrides : sequence of str
        ``key.path=value`` overrides (``--set``), applied when ``config`` is a path or None.

    Returns
    -------
    dict
        ``logs`` (the paths), ``config_source``, ``config_overrides`` (the ``--set`` strings),
        ``inputs`` (path, format, rows, mapping of each file read), ``sensors`` (name -> type,
        enabled, rows, readings and the median, 5th and 95th percentile interval in s),
        ``counts`` (findings per level), ``findings`` (ranked) and ``thresholds``.

    Raises
    ------
    ConfigError
        A bad config or override (a bad log is a ``read`` finding, not an error).
    """
    if not isinstance(config, Config):
        config = load_config(config, overrides)
    try:
        audit = read_audit_log(log_paths, config)
    except LogFormatError as error:
        return _result(log_paths, config, [], {}, [finding("blocker", None, "read", str(error))])
    inputs = [{"path": f.path, "format": f.format, "rows": f.rows, "mapping": f.mapping} for f in audit.log.files]
    sensors = {
        name: {"type": s.type, "enabled": s.enabled, "rows": s.rows, **intervals(s.t)}
        for name, s in audit.streams.items()
    }
    if not audit.log.t.size:
        empty = finding("blocker", None, "read", "no readings in any input file: there is nothing to replay")
        return _result(log_paths, config, inputs, sensors, [empty] + timing_findings(audit))
    findings = timing_findings(audit) + replay_gap_findings(audit, config)
    findings += motion_findings(audit) + position_findings(audit) + quality_findings(audit, config)
    return _result(log_paths, config, inputs, sensors, findings)


def _result(log_paths, config, inputs, sensors, findings) -> dict:
    findings = ranked(findings)
    return {
        "logs": [str(path) for path in log_paths],
        "config_source": config.source,
        "config_overrides": [text for _, text in config.overrides],
        "inputs": inputs,
        "sensors": sensors,
        "counts": {level: sum(f["level"] == level for f in findings) for level in LEVELS},
        "findings": findings,
        "thresholds": dict(THRESHOLDS),
    }
