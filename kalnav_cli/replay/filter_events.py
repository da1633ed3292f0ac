"""The replay loop's event log as JSON-ready records: zero-velocity intervals, disabled and
re-enabled sensors, divergences and pitch clamps (SPEC 11.4, 11.5; README: Zero-velocity
updates, Failing sensors and divergence, Pitch near +-90 deg).

:func:`filter_event_records` reads ``run_filter``'s ``filter_events`` columns. The numbers each
event kind carries in ``values[0..5]``:

=================  ===========================================================================
``zupt_start``     first quiet reading's time, |speed| of the entering reading
``zupt_end``       time zup mode was entered, |speed| of the leaving reading
``sensor_failed``  gated readings in a row, gated in the window, window readings, last NIS,
                   start of the evidence (s); cause ``frozen_output``: repeats, frozen value
                   (first component), time the output last changed, the other sensor's gated
                   readings in a row, start of its run, recovery factor; cause ``jump``: gated
                   readings in a row, NIS of the first, time of the last accepted reading, last
                   NIS, start of the run
``sensor_reenabled`` probation passes in a row, time the sensor was disabled
``divergence``     as ``sensor_failed``, then the recovery factor k
``pitch_clamped``  clamps in the run, pitch before the first clamp (rad), limit (rad)
=================  ===========================================================================
"""

import math

from kalnav_cli.core.state import STATE_NAMES
from kalnav_cli.replay import records
from kalnav_cli.replay.policy import FAIL_RECOVERY, RECOVERY_NAMES
from kalnav_cli.replay.supervision import recovered_states

#: Record kinds that are warnings (:func:`filter_event_warnings`); ``zupt`` records are not.
WARNING_KINDS = ("sensor_failed", "sensor_reenabled", "divergence", "pitch_clamped")


def filter_event_records(out, sensor_names) -> list:
    """The loop's events as a list of JSON-ready dicts in time order.

    Parameters
    ----------
    out : dict
        :func:`~kalnav_cli.replay.engine.run_filter`'s result (``filter_events``, ``final_t``,
        ``options``, ``sensor_measured``).
    sensor_names : sequence of str
        Sensor names in the loop's sensor order.

    Returns
    -------
    list of dict
        Each with ``kind``, ``t`` (s) and ``message``, plus by kind:
        ``zupt`` (one per interval): ``t_end``, ``duration_s``, ``entered_by``, ``left_by``
        (None when the run ended in zup mode, ``t_end`` then being the end of the run, or when
        the speed sensors fell silent), ``left_because`` (``moving``, ``speed_silent``,
        ``end_of_run``);
        ``sensor_failed``: ``sensor``, ``cause``, ``other`` (the sensor that passed, or for
        ``frozen_output`` the one that was gated) and ``evidence``; ``sensor_reenabled``:
        ``sensor``, ``passes``, ``disabled_at_t``; ``divergence``: ``sensor``, ``cause``,
        ``states`` (recovered), ``off_states`` (those the tripping reading was off in, which
        no peer passed), ``gated_with`` (a peer gated as well, or None), ``recovery``,
        ``factor`` and ``evidence``; ``pitch_clamped``: ``clamps``,
        ``pitch_rad``, ``limit_rad``. Times in s, angles in radians.
    """
    events = out["filter_events"]
    names = list(sensor_names)
    recovery = RECOVERY_NAMES[int(out["options"][FAIL_RECOVERY])]
    result = []
    open_zupt = None
    for k in range(len(events["t"])):
        kind = int(events["kind"][k])
        t = float(events["t"][k])
        v = [float(value) for value in events["values"][k]]
        sensor = names[events["sensor"][k]] if events["sensor"][k] >= 0 else None
        other = names[events["other"][k]] if events["other"][k] >= 0 else None
        cause = records.CAUSE_NAMES[events["cause"][k]]
        if kind == records.ZUPT_START:
            open_zupt = {"kind": "zupt", "t": t, "entered_by": sensor}
            result.append(open_zupt)
        elif kind == records.ZUPT_END:
            _close_zupt(open_zupt, t, sensor, silent_since=v[2] if cause == "speed_silent" else None)
            open_zupt = None
        elif kind == records.SENSOR_DISABLED:
            # frozen_output: the states recovered, those the gated sensor measures; jump: those
            # it was judged on
            states = (_recovered(out, events, k, events["other"][k]) if cause == "frozen_output"
                      else _state_names(events["states"][k]))
            result.append(_failed(t, sensor, other, cause, v, states))
        elif kind == records.SENSOR_REENABLED:
            result.append({"kind": "sensor_reenabled", "t": t, "sensor": sensor, "passes": int(v[0]),
                           "disabled_at_t": v[1],
                           "message": f"sensor '{sensor}' re-enabled at t = {t:.2f} s: {int(v[0])} probation "
                                      f"readings in a row passed the gate (disabled at t = {v[1]:.2f} s)"})
        elif kind == records.DIVERGENCE:
            result.append(_divergence(t, sensor, other, cause, v, _recovered(out, events, k, events["sensor"][k]),
                                      _state_names(events["states"][k]), recovery))
        elif kind == records.PITCH_CLAMPED:
            result.append({"kind": "pitch_clamped", "t": t, "clamps": int(v[0]), "pitch_rad": v[1], "limit_rad": v[2],
                           "message": f"pitch reached {math.degrees(v[1]):.2f} deg at t = {t:.2f} s and was clamped "
                                      f"to +-{math.degrees(v[2]):.2f} deg ({int(v[0])} clamps in the run)"})
    if open_zupt is not None:
        _close_zupt(open_zupt, float(out["final_t"]), None)
    return result


def filter_event_warnings(event_records) -> list:
    """The messages of the records that are warnings (:data:`WARNING_KINDS`), in order."""
    return [record["message"] for record in event_records if record["kind"] in WARNING_KINDS]


def _recovered(out, events, k, judged) -> list:
    """Names of the states the recovery of record ``k`` covered (:func:`recovered_states`), the
    tripped sensor being ``judged``."""
    return _state_names(recovered_states(int(events["states"][k]), out["sensor_measured"], int(judged)))


def _state_names(bits) -> list:
    """Names of the states of a record's state bits (:func:`~kalnav_cli.replay.supervision.off_states`)."""
    return [name for i, name in enumerate(STATE_NAMES) if (int(bits) >> i) & 1]


def _close_zupt(record, t_end, left_by, silent_since=None):
    """End a ``zupt`` record: left by a speed reading (``left_by``), by the speed sensors'
    silence since ``silent_since``, or at the end of the run."""
    record.update(t_end=t_end, duration_s=t_end - record["t"], left_by=left_by,
                  left_because="speed_silent" if silent_since is not None else "moving" if left_by else "end_of_run")
    if silent_since is not None:
        until = f"until t = {t_end:.2f} s (no speed reading since t = {silent_since:.2f} s)"
    else:
        cause = f" ('{left_by}' rose above its threshold)" if left_by else " (end of run)"
        until = f"until t = {t_end:.2f} s{cause}"
    record["message"] = (f"zero-velocity mode from t = {record['t']:.2f} s ('{record['entered_by']}' completed the "
                         f"dwell) {until}")


def _evidence(v) -> dict:
    return {"gated_in_a_row": int(v[0]), "gated_in_window": int(v[1]), "window_readings": int(v[2]),
            "last_nis": v[3], "since_t": v[4]}


def _gate_text(v, cause) -> str:
    if cause == "gated_fraction":
        return f"{int(v[1])} of its last {int(v[2])} readings gated since t = {v[4]:.2f} s (last NIS {v[3]:.1f})"
    return f"{int(v[0])} readings in a row gated since t = {v[4]:.2f} s (last NIS {v[3]:.1f})"


def _failed(t, sensor, other, cause, v, states) -> dict:
    """A ``sensor_failed`` record; ``states``: those of the other sensor (``frozen_output``: the
    ones recovered) or, with no other sensor (``jump``), those the sensor was judged on."""
    record = {"kind": "sensor_failed", "t": t, "sensor": sensor, "cause": cause, "other": other}
    if cause == "frozen_output":
        record["evidence"] = {"repeats": int(v[0]), "frozen_value": v[1], "frozen_since_t": v[2],
                              "other_gated_in_a_row": int(v[3]), "other_gated_since_t": v[4], "recovery_factor": v[5]}
        record["message"] = (f"sensor '{sensor}' disabled at t = {t:.2f} s: its output has been frozen at {v[1]:.6g} "
                             f"since t = {v[2]:.2f} s ({int(v[0])} repeats) while '{other}' was gated {int(v[3])} "
                             f"times in a row since t = {v[4]:.2f} s; {', '.join(states)} recovered "
                             f"(variance x{v[5]:.3g})")
    elif cause == "jump":
        record["evidence"] = {"gated_in_a_row": int(v[0]), "first_nis": v[1], "last_accepted_t": v[2],
                              "last_nis": v[3], "since_t": v[4]}
        record["message"] = (f"sensor '{sensor}' disabled at t = {t:.2f} s: it jumped; {int(v[0])} readings in a "
                             f"row gated since t = {v[4]:.2f} s, the first with NIS {v[1]:.1f} only "
                             f"{v[4] - v[2]:.2f} s after an accepted reading (last NIS {v[3]:.1f}), and no other "
                             f"sensor measuring {', '.join(states)} passed")
    else:
        record["evidence"] = _evidence(v)
        record["message"] = f"sensor '{sensor}' disabled at t = {t:.2f} s: {_gate_text(v, cause)} while '{other}' passed"
    return record


def _divergence(t, sensor, other, cause, v, states, judged, recovery) -> dict:
    """A ``divergence`` record: ``states`` recovered (:func:`recovered_states`), ``judged`` the
    ones its tripping reading was off in, ``other`` a peer gated with it (or None)."""
    done = (f"P inflated x{v[5]:.3g} on {', '.join(states)}" if recovery == "inflate"
            else f"{', '.join(states)} re-initialised (variance x{v[5]:.3g}, at least the initial variance)")
    with_it = f" ('{other}' was gated with it)" if other else ""
    return {"kind": "divergence", "t": t, "sensor": sensor, "cause": cause, "states": states, "off_states": judged,
            "gated_with": other, "recovery": recovery, "factor": v[5], "evidence": _evidence(v),
            "message": f"divergence at t = {t:.2f} s: '{sensor}' {_gate_text(v, cause)} and no other sensor "
                       f"measuring {', '.join(judged)} passed{with_it}; {done}"}
