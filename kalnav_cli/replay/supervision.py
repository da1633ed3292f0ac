"""The failure check of the replay loop: failing sensors and divergence (seed 16.4; SPEC 11.4).

Each sensor's processed readings (accepted or gated) feed a consecutive-gated count and a
window of its last ``W`` outcomes. A sensor *trips* when ``max_consecutive_gated`` readings in
a row spanning at least ``min_gated_s`` (so that a fast sensor is not judged on a fraction of a
second), or more than ``max_gated_fraction`` of its last ``W``, were gated. Its *evidence span*
starts at the first reading of that run (or of the window). Then, among its *peers* (sensors
measuring one of the states the tripping reading is off in, :func:`off_states`, of those
:data:`~kalnav_cli.replay.policy.MEASURED_STATES` gives it):

* a peer that *passed* during the span (an accepted reading at or after its start, and its
  latest reading accepted) shows that the filter is right about those states, so the tripped
  sensor is disabled (``sensor_failed``) -- unless that peer's output was *frozen* through the
  span (the same value, bit for bit, for at least :data:`MIN_FROZEN_REPEATS` readings, since
  before the span began): then the frozen peer is the one disabled, because a filter that
  follows a stuck sensor gates the healthy one, and the states it corrupted are recovered;
* no peer passed and none is being gated as well (its latest reading, in the span, gated), but
  the sensor *jumped*: its run of gated readings began within ``jump_gap_s`` of an accepted
  reading, with a NIS of at least ``jump_nis`` (after a recovery, only once
  ``max_consecutive_gated`` readings have been accepted since). The filter cannot have drifted
  that far between two readings, so the sensor is disabled (cause ``jump``), not followed. A
  peer gated at the same time says the filter did (a manoeuvre the process noise did not allow
  for): that is a divergence;
* no peer passed otherwise: the filter has diverged in those states (a lone sensor cannot be
  judged against the filter it pulls, for example after an outage), and it recovers as
  configured, by inflating P or by re-initialising those states; no sensor is disabled.

A recovery works on the states the tripping reading is off in, and with a horizontal position
among them on all the sensor measures and the yaw (:func:`recovered_states`), with a factor
large enough for the tripping reading to be one sigma off (:func:`matching_factor`), at least
``inflate_factor``; after it every sensor's counts start again.

A disabled sensor's readings are ledgered ``sensor_failed``. After ``probation_s`` they are
tested against the gate without being applied, and ``probation_passes`` passes in a row
(a repeat of the previous value does not count) bring the sensor back.

The state lives in one per-sensor array, ``guard`` (counts held as floats), with named slots
and the window's buffers; everything is compiled into the loop, which runs without numba's
reference counting (:func:`~kalnav_cli.core.jit.jit_loop`): nothing here may allocate an array.
"""

import math

from kalnav_cli.core.jit import jit, jit_cold
from kalnav_cli.core.state import N_STATES, X, Y, YAW
from kalnav_cli.replay import records
from kalnav_cli.replay.policy import (
    FAIL_CONSECUTIVE, FAIL_INFLATE, FAIL_JUMP_GAP_S, FAIL_JUMP_NIS, FAIL_PROBATION_PASSES, FAIL_RECOVERY,
    RECOVERY_INFLATE,
)

#: A peer counts as frozen after this many bit-identical repeats of its reading.
MIN_FROZEN_REPEATS = 5

#: Slots of a sensor's row of ``guard``: the counts (start 0): status (:data:`ACTIVE` or
#: :data:`FAILED`), gated readings in a row, readings in the window, gated readings in the
#: window, next window slot, probation passes in a row, repeats of the same output, whether an
#: output has been seen; then (start NaN) time of the first gated reading of the current run
#: and its NIS, time of the last accepted reading, last NIS, time the sensor was disabled, time
#: its output last changed, accepted readings since the last recovery (NaN before any: NaN
#: stays NaN), its last output (3 components). The window's times and gated flags (0 or 1)
#: follow, ``window_readings`` columns each.
(G_STATUS, G_RUN, G_FILLED, G_WINDOW_GATED, G_RING_POS, G_PASSES, G_REPEATS, G_SEEN,
 G_RUN_START, G_RUN_NIS, G_LAST_ACCEPT, G_LAST_NIS, G_FAILED_AT, G_CHANGED_AT, G_ACCEPTS, G_VALUE) = range(16)
N_GUARD = G_VALUE + 3

ACTIVE, FAILED = 0.0, 1.0

#: Integer and float columns of the loop's event records (R_STATES: bits of the states a
#: tripped sensor was judged on, :func:`off_states`; 0 for other records).
R_KIND, R_SENSOR, R_OTHER, R_EVENT, R_CAUSE, R_STATES = range(6)
N_RECORD_I = 6
R_T = 0
N_RECORD_F = 7  # t and six values


def guard_width(window):
    """Columns of ``guard`` for a window of ``window`` readings."""
    return N_GUARD + 2 * window


@jit
def add_record(rec_i, rec_f, carry, slot, kind, sensor, other, event, cause, states, t, v0, v1, v2, v3, v4, v5):
    """Write one event record at row ``carry[slot]`` and advance it (the caller keeps room)."""
    n = carry[slot]
    rec_i[n, R_KIND] = kind
    rec_i[n, R_SENSOR] = sensor
    rec_i[n, R_OTHER] = other
    rec_i[n, R_EVENT] = event
    rec_i[n, R_CAUSE] = cause
    rec_i[n, R_STATES] = states
    rec_f[n, R_T] = t
    rec_f[n, 1] = v0
    rec_f[n, 2] = v1
    rec_f[n, 3] = v2
    rec_f[n, 4] = v3
    rec_f[n, 5] = v4
    rec_f[n, 6] = v5
    carry[slot] = n + 1


@jit
def note_output(guard, s, t, z0, z1, z2):
    """Track a reading's values (NaN absent): count bit-identical repeats of the last output
    and remember when it last changed."""
    same = guard[s, G_SEEN] == 1.0
    for c, z in enumerate((z0, z1, z2)):
        old = guard[s, G_VALUE + c]
        if not (z == old or (math.isnan(z) and math.isnan(old))):
            same = False
        guard[s, G_VALUE + c] = z
    if same:
        guard[s, G_REPEATS] += 1.0
    else:
        guard[s, G_REPEATS] = 0.0
        guard[s, G_CHANGED_AT] = t
    guard[s, G_SEEN] = 1.0


@jit
def note_outcome(guard, s, t, gated, nis, max_consecutive, min_gated_s, max_fraction):
    """Add a processed reading of an active sensor; returns the trip cause, 0 when none."""
    window = (guard.shape[1] - N_GUARD) // 2
    pos = int(guard[s, G_RING_POS])
    if guard[s, G_FILLED] == window:
        guard[s, G_WINDOW_GATED] -= guard[s, N_GUARD + window + pos]
    else:
        guard[s, G_FILLED] += 1.0
    guard[s, N_GUARD + pos] = t
    guard[s, N_GUARD + window + pos] = 1.0 if gated else 0.0
    guard[s, G_RING_POS] = pos + 1.0 if pos + 1 < window else 0.0
    guard[s, G_LAST_NIS] = nis
    if not gated:
        guard[s, G_RUN] = 0.0
        guard[s, G_LAST_ACCEPT] = t
        guard[s, G_ACCEPTS] += 1.0
        return 0
    guard[s, G_WINDOW_GATED] += 1.0
    if guard[s, G_RUN] == 0.0:
        guard[s, G_RUN_START] = t
        guard[s, G_RUN_NIS] = nis
    guard[s, G_RUN] += 1.0
    if max_consecutive > 0 and guard[s, G_RUN] >= max_consecutive and t - guard[s, G_RUN_START] >= min_gated_s:
        return records.CAUSE_CONSECUTIVE
    if guard[s, G_FILLED] == window and guard[s, G_WINDOW_GATED] > max_fraction * window:
        return records.CAUSE_FRACTION
    return 0


@jit
def _span_start(guard, s, cause):
    """Start of the evidence of a trip: the run's first gated reading, or the window's oldest."""
    if cause == records.CAUSE_CONSECUTIVE:
        return guard[s, G_RUN_START]
    return guard[s, N_GUARD + int(guard[s, G_RING_POS])]  # the next slot to be written holds the oldest


@jit
def _after_recovery(guard):
    """Every sensor's counts start again, and so does its count of accepted readings (the jump
    rule waits for a lock: :func:`_jumped`)."""
    for g in range(guard.shape[0]):
        _reset_counts(guard, g)
        guard[g, G_ACCEPTS] = 0.0


@jit
def _last_reading_t(guard, s):
    """Time of sensor ``s``'s last processed reading (the window's newest; NaN before any)."""
    if guard[s, G_FILLED] == 0.0:
        return math.nan
    window = (guard.shape[1] - N_GUARD) // 2
    newest = int(guard[s, G_RING_POS]) - 1
    return guard[s, N_GUARD + (newest if newest >= 0 else window - 1)]


@jit
def _reset_counts(guard, s):
    guard[s, G_RUN] = 0.0
    guard[s, G_FILLED] = 0.0
    guard[s, G_WINDOW_GATED] = 0.0
    guard[s, G_RING_POS] = 0.0


@jit
def matching_factor(nu, S, sigma, comps, n):
    """The factor on P that makes each of a reading's ``n`` components one sigma off: the
    largest ``(nu_c^2 - R_c) / (H P H^T)_c`` over its components with ``H P H^T > 0`` (1 when
    none). ``nu`` and ``S`` hold the marginal prior innovations and their variances, ``sigma``
    the reading's standard deviations by field, ``comps`` the fields."""
    k = 1.0
    for i in range(n):
        r_var = sigma[comps[i]] ** 2
        hph = S[i] - r_var
        if hph > 0.0:
            k = max(k, (nu[i] * nu[i] - r_var) / hph)
    return k


@jit
def _recover(P, states, k_match, options, reset_variance):
    """Recover the states ``states`` (bits, :func:`recovered_states`) of P from a divergence;
    returns the factor k.

    ``k = max(inflate_factor, k_match)``. inflate: ``P <- D P D`` with ``D = diag(sqrt k)`` on
    those states and 1 elsewhere (their variances times k, correlations kept; P stays positive
    semi-definite; the calibration states' covariances with them scaled alike). reinitialise:
    their rows and columns zeroed and their variances set to
    ``max(initial variance, k P_ii)``.
    """
    k = max(options[FAIL_INFLATE], k_match)
    if options[FAIL_RECOVERY] == RECOVERY_INFLATE:
        root = math.sqrt(k)
        for i in range(N_STATES):
            if (states >> i) & 1:
                for j in range(P.shape[0]):
                    P[i, j] *= root
        for j in range(N_STATES):
            if (states >> j) & 1:
                for i in range(P.shape[0]):
                    P[i, j] *= root
        return k
    for i in range(N_STATES):
        if (states >> i) & 1:
            variance = max(reset_variance[i], k * P[i, i])
            for j in range(P.shape[0]):
                P[i, j] = 0.0
                P[j, i] = 0.0
            P[i, i] = variance
    return k


@jit_cold
def handle_trip(cause, s, e, t, nu, S, H_rows, gate_1, sigma, comps, n, guard, measured, P, options, reset_variance,
                rec_i, rec_f, carry, slot):
    """Judge a tripped sensor ``s`` against its peers (module docstring): disable it, or disable
    a frozen peer and recover the states ``s`` is off in, or disable a lone sensor that jumped,
    or recover from a divergence; one event record either way. ``nu``, ``S``, ``H_rows``,
    ``sigma``, ``comps`` and ``n`` describe the tripping reading (:func:`matching_factor`,
    :func:`off_states`), ``gate_1`` is the sensor's gate for one component. Called, not inlined
    (it is rare)."""
    k_match = matching_factor(nu, S, sigma, comps, n)
    off = off_states(nu, S, H_rows, gate_1, n, measured, s)
    since = _span_start(guard, s, cause)
    witness = -1
    frozen = -1
    corroborator = -1
    for g in range(measured.shape[0]):
        if g == s or guard[g, G_STATUS] != ACTIVE:
            continue
        shared = False
        for i in range(N_STATES):
            if (off >> i) & 1 and measured[g, i]:
                shared = True
        if not shared:
            continue
        if guard[g, G_RUN] != 0.0:
            if corroborator < 0 and _last_reading_t(guard, g) >= since:
                corroborator = g  # a peer gated as well: the filter is off, not (only) the sensor
            continue
        if not guard[g, G_LAST_ACCEPT] >= since:
            continue
        if guard[g, G_REPEATS] >= MIN_FROZEN_REPEATS and guard[g, G_CHANGED_AT] <= since:
            if frozen < 0:
                frozen = g
        elif witness < 0:
            witness = g
    run, in_window, filled = guard[s, G_RUN], guard[s, G_WINDOW_GATED], guard[s, G_FILLED]
    if frozen >= 0:
        # the filter followed the frozen sensor: the states s is off in are off
        k = _recover(P, recovered_states(off, measured, s), k_match, options, reset_variance)
        add_record(rec_i, rec_f, carry, slot, records.SENSOR_DISABLED, frozen, s, e, records.CAUSE_FROZEN, off, t,
                   guard[frozen, G_REPEATS], guard[frozen, G_VALUE], guard[frozen, G_CHANGED_AT], run, since, k)
        _disable(guard, frozen, t)
        _after_recovery(guard)
    elif witness >= 0:
        add_record(rec_i, rec_f, carry, slot, records.SENSOR_DISABLED, s, witness, e, cause, off, t,
                   run, in_window, filled, guard[s, G_LAST_NIS], since, math.nan)
        _disable(guard, s, t)
    elif corroborator < 0 and _jumped(guard, s, options):
        add_record(rec_i, rec_f, carry, slot, records.SENSOR_DISABLED, s, -1, e, records.CAUSE_JUMP, off, t,
                   run, guard[s, G_RUN_NIS], guard[s, G_LAST_ACCEPT], guard[s, G_LAST_NIS], guard[s, G_RUN_START],
                   math.nan)
        _disable(guard, s, t)
    else:
        k = _recover(P, recovered_states(off, measured, s), k_match, options, reset_variance)
        add_record(rec_i, rec_f, carry, slot, records.DIVERGENCE, s, corroborator, e, cause, off, t,
                   run, in_window, filled, guard[s, G_LAST_NIS], since, k)
        _after_recovery(guard)


@jit
def recovered_states(off, measured, s):
    """The states a recovery from sensor ``s``'s divergence covers, as bits: those its tripping
    reading is off in (:func:`off_states`); with a horizontal position among them, every state
    the sensor measures and the yaw (a position off after dead reckoning is the integral of a
    heading off: recovering the position alone leaves the wrong heading confident, and the fixes
    are gated again and again; and one axis over the gate alone means the other is off too)."""
    if (off >> X) & 1 or (off >> Y) & 1:
        for i in range(N_STATES):
            if measured[s, i]:
                off |= 1 << i
        return off | (1 << YAW)
    return off


@jit
def off_states(nu, S, H_rows, gate_1, n, measured, s):
    """The states a tripping reading of sensor ``s`` is off in, as bits (bit i: state i): those
    of its measured states (``measured[s]``) that the Jacobian row of a component the gate
    turns away on its own (``nu_c^2 > gate_1 S_c``) depends on. All its measured states when no
    component is off on its own (the joint NIS alone was over the gate). An AHRS gated on its
    pitch is judged by the sensors measuring pitch, not by a compass that agrees on yaw."""
    off = 0
    for c in range(n):
        if nu[c] * nu[c] > gate_1 * S[c]:
            for i in range(N_STATES):
                if measured[s, i] and H_rows[c, i] != 0.0:
                    off |= 1 << i
    if off == 0:
        for i in range(N_STATES):
            if measured[s, i]:
                off |= 1 << i
    return off


@jit
def _jumped(guard, s, options):
    """Whether tripped sensor ``s`` jumped: its run of gated readings began with a NIS of at
    least ``jump_nis`` (when that is > 0) at most ``jump_gap_s`` after its last accepted
    reading (NaN, never, compares false), and, after a recovery, that acceptance came after a
    lock: at least ``max_consecutive_gated`` accepted readings since. Right after a recovery the
    filter has only just been pulled to the sensor, and readings gated again say that the
    filter is still off, not that the sensor jumped."""
    gap = guard[s, G_RUN_START] - guard[s, G_LAST_ACCEPT]
    locked = not guard[s, G_ACCEPTS] < options[FAIL_CONSECUTIVE]  # NaN: no recovery yet
    return (options[FAIL_JUMP_NIS] > 0.0 and guard[s, G_RUN] > 0.0 and guard[s, G_RUN_NIS] >= options[FAIL_JUMP_NIS]
            and gap <= options[FAIL_JUMP_GAP_S] and locked)


@jit
def _disable(guard, s, t):
    guard[s, G_STATUS] = FAILED
    guard[s, G_PASSES] = 0.0
    guard[s, G_FAILED_AT] = t
    _reset_counts(guard, s)


@jit_cold
def probation_test(guard, s, e, t, passed, options, rec_i, rec_f, carry, slot):
    """Count a probation test of failed sensor ``s`` (event ``e``): after ``probation_passes``
    passes in a row the sensor is active again, its counts cleared, with a ``sensor_reenabled``
    record. A reading that repeats the previous one bit for bit is not a pass. Called, not
    inlined (only failed sensors are tested)."""
    if passed and guard[s, G_REPEATS] == 0.0:
        guard[s, G_PASSES] += 1.0
    else:
        guard[s, G_PASSES] = 0.0
    if guard[s, G_PASSES] < options[FAIL_PROBATION_PASSES]:
        return
    guard[s, G_STATUS] = ACTIVE
    _reset_counts(guard, s)
    add_record(rec_i, rec_f, carry, slot, records.SENSOR_REENABLED, s, -1, e, 0, 0, t, guard[s, G_PASSES],
               guard[s, G_FAILED_AT], math.nan, math.nan, math.nan, math.nan)
