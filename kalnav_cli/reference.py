"""The linearised filter's reference trajectory (``filter.mode = "lkf"``, seed 4.1).

The reference is a track of states at increasing times, which the loop interpolates
(:func:`kalnav_cli.core.linearised.reference_at`). It is either

- ``"dead-reckoned"``: an extended-filter pass over the same log (same config, same
  covariance transition) with every position fix (sensor types :data:`POSITION_FIX_TYPES`)
  withheld, i.e. the dead-reckoned track, at the run's output times; or
- the path of a previous run folder: its states table (``t`` and the eight states).

Either must cover the events' time span. A track whose last row falls short of the last event
by less than its own last row spacing (a run's last output time is at or before its last
reading) is extended to it along the exact arc of its last row (constant speed and yaw rate,
SPEC 3.4); a larger gap, or a track that starts after the first event, is an error.
"""

from pathlib import Path

import numpy as np

from kalnav_cli.core.kinematics import TRANSITION_NAMES, propagate_exact
from kalnav_cli.core.rotation import attitude_memo, attitude_trig, rotation_nav_body
from kalnav_cli.core.state import N_STATES, PITCH, ROLL, STATE_NAMES, YAW
from kalnav_cli.errors import KalnavError, LogFormatError
from kalnav_cli.io import file_sha256, read_table
from kalnav_cli.io.writers import TABLE_EXTENSIONS
from kalnav_cli.replay import records
from kalnav_cli.replay.engine import run_filter

#: Sensor types whose readings the dead-reckoned reference pass withholds.
POSITION_FIX_TYPES = ("gps", "survey")

#: ``filter.reference`` value of the dead-reckoned track.
DEAD_RECKONED = "dead-reckoned"

#: How the manifest and summary describe the dead-reckoned reference.
DEAD_RECKONED_TEXT = ("an extended-filter pass over the same log with the position fixes (gps, survey) withheld: "
                      "the dead-reckoned track, at the run's output times")

#: Slack on the start of the span (s): output times are formed as t0 + k step.
_SPAN_SLACK_S = 1e-9


def linearisation(filter_config, loop_arguments, sensor_types):
    """The loop's covariance transition and reference, and what the manifest and summary
    record of them.

    Parameters
    ----------
    filter_config : FilterConfig
        ``[filter]`` (``mode``, ``reference``, ``covariance_transition``).
    loop_arguments : tuple
        :func:`~kalnav_cli.replay.engine.run_filter`'s positional arguments up to
        ``reset_variance`` (the extended filter's run).
    sensor_types : sequence of str
        Type of each sensor, in the loop's sensor order.

    Returns
    -------
    transition : int
        Index into :data:`~kalnav_cli.core.kinematics.TRANSITION_NAMES`.
    reference : tuple or None
        ``(t (m,), x (m, 8))`` for mode ``lkf``, else None.
    note : dict or None
        ``mode``, ``covariance_transition`` and, for ``lkf``, ``reference``,
        ``reference_source``, ``reference_rows``, ``reference_span_s`` (and for a run folder
        ``reference_states_sha256``); None for the default (``ekf`` with ``jacobian``).

    Raises
    ------
    KalnavError
        A reference run folder that cannot be read or does not cover the events, or a
        dead-reckoned pass whose covariance became invalid.
    """
    transition = TRANSITION_NAMES.index(filter_config.covariance_transition)
    if filter_config.mode == "ekf":
        default = filter_config.covariance_transition == TRANSITION_NAMES[0]
        return transition, None, None if default else {"mode": "ekf",
                                                       "covariance_transition": filter_config.covariance_transition}
    event_t = loop_arguments[0]
    if filter_config.reference == DEAD_RECKONED:
        ref_t, ref_x = dead_reckoned_track(loop_arguments, sensor_types, transition)
        source, extra = DEAD_RECKONED_TEXT, {}
    else:
        states_path = states_table_path(filter_config.reference)
        ref_t, ref_x = run_folder_track(states_path)
        source = f"the states table {states_path} of a previous run"
        extra = {"reference_states_sha256": file_sha256(states_path)}
    ref_t, ref_x = covering_track(ref_t, ref_x, float(event_t[0]), float(event_t[-1]), filter_config.reference)
    note = {"mode": "lkf", "covariance_transition": filter_config.covariance_transition,
            "reference": filter_config.reference, "reference_source": source, "reference_rows": int(ref_t.size),
            "reference_span_s": [float(ref_t[0]), float(ref_t[-1])], **extra}
    return transition, (ref_t, ref_x), note


def dead_reckoned_track(loop_arguments, sensor_types, transition):
    """The states at the output times of an extended-filter pass with the position fixes withheld.

    Parameters
    ----------
    loop_arguments : tuple
        As for :func:`linearisation`; ``loop_arguments[4]`` (the skip codes) is not changed.
    sensor_types : sequence of str
    transition : int

    Returns
    -------
    t : numpy.ndarray, shape (k,)
    x : numpy.ndarray, shape (k, 8)
    """
    event_sensor, event_skip = loop_arguments[1], loop_arguments[4]
    fix = np.isin(np.asarray(sensor_types, dtype=object), POSITION_FIX_TYPES)[event_sensor]
    withheld = np.where(fix & (event_skip == 0), records.WITHHELD, event_skip)
    arguments = loop_arguments[:4] + (withheld,) + loop_arguments[5:]
    rows_t, rows_x = [], []

    def keep(states, _ledger):
        rows_t.append(states["t"].copy())
        rows_x.append(states["x"].copy())

    out = run_filter(*arguments, transition, None, sink=keep)
    if out["status"] != records.STATUS_OK:
        raise KalnavError("filter.reference = \"dead-reckoned\": the covariance of the dead-reckoned pass (position "
                          f"fixes withheld) became invalid at t = {loop_arguments[0][out['status_event']]:.6f} s; "
                          "give a previous run folder as the reference")
    return np.concatenate(rows_t), np.concatenate(rows_x)


def states_table_path(run_dir) -> Path:
    """The states table of a run folder (``states.parquet`` or ``states.csv``).

    Raises
    ------
    LogFormatError
        No such folder, no states table, or both formats.
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise LogFormatError(f"filter.reference: {run_dir}: no such run folder")
    found = [run_dir / f"states{ext}" for ext in TABLE_EXTENSIONS.values() if (run_dir / f"states{ext}").is_file()]
    if len(found) != 1:
        problem = "no states table" if not found else "both " + " and ".join(p.name for p in found)
        raise LogFormatError(f"filter.reference: {run_dir}: {problem}; is it a kalnav replay output folder?")
    return found[0]


def run_folder_track(states_path):
    """``t`` and the eight states of a run's states table.

    Raises
    ------
    LogFormatError
        A missing column, fewer than two rows, a non-finite value or times that do not
        increase strictly; the message names the file (and row).
    """
    frame = read_table(states_path)
    missing = [name for name in ("t", *STATE_NAMES) if name not in frame.columns]
    if missing:
        raise LogFormatError(f"{states_path}: missing column(s) {', '.join(repr(c) for c in missing)}")
    t = frame["t"].to_numpy(dtype=float)
    x = np.column_stack([frame[name].to_numpy(dtype=float) for name in STATE_NAMES])
    if t.size < 2:
        raise LogFormatError(f"{states_path}: a reference needs at least 2 rows, has {t.size}")
    bad = np.flatnonzero(~np.isfinite(np.column_stack([t, x])).all(axis=1))
    if bad.size:
        raise LogFormatError(f"{states_path}: row {bad[0] + 1}: a non-finite time or state")
    bad = np.flatnonzero(~(np.diff(t) > 0))
    if bad.size:
        raise LogFormatError(f"{states_path}: row {bad[0] + 2}: column 't' does not increase")
    return t, x


def covering_track(t, x, t_first, t_last, name):
    """The track, checked to cover ``[t_first, t_last]`` and extended to ``t_last`` along the
    exact arc of its last row when it ends short by less than its last row spacing.

    Raises
    ------
    KalnavError
        Naming the reference (``name``: a folder or "dead-reckoned") and both spans.
    """
    short = t_last - t[-1]
    if t[0] > t_first + _SPAN_SLACK_S or short > t[-1] - t[-2]:
        raise KalnavError(f"filter.reference: {name}: the reference covers t = {t[0]:.3f} to {t[-1]:.3f} s, but "
                          f"the log's events span t = {t_first:.3f} to {t_last:.3f} s")
    if short <= 0.0:
        return t, x
    last = x[-1].copy()
    propagate_exact(last, short, rotation_nav_body(last[PITCH], last[ROLL], last[YAW]),
                    attitude_trig(last[PITCH], last[ROLL], last[YAW]), attitude_memo())
    return np.append(t, t_last), np.vstack([x, last.reshape(1, N_STATES)])
