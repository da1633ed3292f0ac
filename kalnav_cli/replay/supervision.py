"""The failure check of the replay loop: failing sensors and divergence (seed 16.4; SPEC 11.4).

Each sensor's processed readings (accepted or gated) feed a consecutive-gated count and a
window of its last ``W`` outcomes. A sensor *trips* when ``max_consecutive_gated`` readings in
a row spanning at least ``min_gated_s`` (so that a fast sensor is not judged on a fraction of a
second), or more than ``max_gated_fraction`` of its last ``W``, were gated. Its *evidence span*
starts at the first reading of that run (or of the window). Then, among its *peers* (sensors
measuring one of the same states, :data:`~kalnav_cli.replay.policy.MEASURED_STATES`):

* a peer that *passed* during the span (an accepted reading at or after its start, and its
  latest reading accepted) shows that the filter is right about those states, so the tripped
  sensor is disabled (``sensor_failed``) -- unless that peer's output was *frozen* through the
  span (the same value, bit for bit, for at least :data:`MIN_FROZEN_REPEATS` readings, since
  before the span began): then the frozen peer is the one disabled, because a filter that
  follows a stuck sensor gates the healthy one, and the states it corrupted are recovered;
* no peer passed: the filter has diverged in those states (a lone sensor cannot be judged
  against the filter it pulls), and it recovers as configured, by inflating P or by
  re-initialising those states; no sensor is disabled.

A recovery works on the states the tripped sensor measures, with a factor large enough for the
tripping reading to be one sigma off (:func:`matching_factor`), at least ``inflate_factor``;
after it every sensor's counts start again.

A disabled sensor's readings are ledgered ``sensor_failed``. After ``probation_s`` they are
tested against the gate without being applied, and ``probation_passes`` passes in a row
(a repeat of the previous value does not count) bring the sensor back.

The state lives in two per-sensor arrays with named slots (``guard_i``, ``guard_f``) and the
window buffers; everything is compiled into the loop.
"""

import math

from kalnav_cli.core.jit import jit, jit_cold
from kalnav_cli.core.state import N_STATES
from kalnav_cli.replay import records
from kalnav_cli.replay.policy import (
    FAIL_CONSECUTIVE, FAIL_FRACTION, FAIL_INFLATE, FAIL_MIN_GATED_S, FAIL_PROBATION_PASSES, FAIL_RECOVERY,
    RECOVERY_INFLATE,
)

#: A peer counts as frozen after this many bit-identical repeats of its reading.
MIN_FROZEN_REPEATS = 5

#: Integer slots per sensor: status (0 active, 1 failed), gated readings in a row, readings in
#: the window, gated readings in the window, next window slot, probation passes in a row,
#: repeats of the same output, whether an output has been seen.
G_STATUS, G_RUN, G_FILLED, G_WINDOW_GATED, G_RING_POS, G_PASSES, G_REPEATS, G_SEEN = range(8)
N_GUARD_I = 8

#: Float slots per sensor: time of the first gated reading of the current run, of the last
#: accepted reading, last NIS, time the sensor was disabled, time its output last changed, and
#: its last output (3 components).
F_RUN_START, F_LAST_ACCEPT, F_LAST_NIS, F_FAILED_AT, F_CHANGED_AT, F_VALUE = range(6)
N_GUARD_F = F_VALUE + 3

ACTIVE, FAILED = range(2)

#: Integer and float columns of the loop's event records.
R_KIND, R_SENSOR, R_OTHER, R_EVENT, R_CAUSE = range(5)
N_RECORD_I = 5
R_T = 0
N_RECORD_F = 7  # t and six values


@jit_cold
def add_record(rec_i, rec_f, carry, slot, kind, sensor, other, event, cause, t, v0, v1, v2, v3, v4, v5):
    """Write one event record at row ``carry[slot]`` and advance it (the caller keeps room)."""
    n = carry[slot]
    rec_i[n, R_KIND] = kind
    rec_i[n, R_SENSOR] = sensor
    rec_i[n, R_OTHER] = other
    rec_i[n, R_EVENT] = event
    rec_i[n, R_CAUSE] = cause
    rec_f[n, R_T] = t
    rec_f[n, 1] = v0
    rec_f[n, 2] = v1
    rec_f[n, 3] = v2
    rec_f[n, 4] = v3
    rec_f[n, 5] = v4
    rec_f[n, 6] = v5
    carry[slot] = n + 1


@jit
def note_output(guard_i, guard_f, s, z, t):
    """Track a reading's values ``z`` (shape (3,), NaN absent): count bit-identical repeats and
    remember when the output last changed."""
    same = guard_i[s, G_SEEN] == 1
    for c in range(z.shape[0]):
        old = guard_f[s, F_VALUE + c]
        if not (z[c] == old or (math.isnan(z[c]) and math.isnan(old))):
            same = False
        guard_f[s, F_VALUE + c] = z[c]
    if same:
        guard_i[s, G_REPEATS] += 1
    else:
        guard_i[s, G_REPEATS] = 0
        guard_f[s, F_CHANGED_AT] = t
    guard_i[s, G_SEEN] = 1


@jit
def note_outcome(guard_i, guard_f, ring_t, ring_gated, s, t, gated, nis, options):
    """Add a processed reading of an active sensor; returns the trip cause, 0 when none."""
    window = ring_t.shape[1]
    pos = guard_i[s, G_RING_POS]
    if guard_i[s, G_FILLED] == window:
        if ring_gated[s, pos]:
            guard_i[s, G_WINDOW_GATED] -= 1
    else:
        guard_i[s, G_FILLED] += 1
    ring_gated[s, pos] = gated
    ring_t[s, pos] = t
    guard_i[s, G_RING_POS] = (pos + 1) % window
    guard_f[s, F_LAST_NIS] = nis
    if not gated:
        guard_i[s, G_RUN] = 0
        guard_f[s, F_LAST_ACCEPT] = t
        return 0
    guard_i[s, G_WINDOW_GATED] += 1
    if guard_i[s, G_RUN] == 0:
        guard_f[s, F_RUN_START] = t
    guard_i[s, G_RUN] += 1
    if (options[FAIL_CONSECUTIVE] > 0 and guard_i[s, G_RUN] >= options[FAIL_CONSECUTIVE]
            and t - guard_f[s, F_RUN_START] >= options[FAIL_MIN_GATED_S]):
        return records.CAUSE_CONSECUTIVE
    if guard_i[s, G_FILLED] == window and guard_i[s, G_WINDOW_GATED] > options[FAIL_FRACTION] * window:
        return records.CAUSE_FRACTION
    return 0


@jit
def _span_start(guard_i, guard_f, ring_t, s, cause):
    """Start of the evidence of a trip: the run's first gated reading, or the window's oldest."""
    if cause == records.CAUSE_CONSECUTIVE:
        return guard_f[s, F_RUN_START]
    return ring_t[s, guard_i[s, G_RING_POS]]  # the next slot to be written holds the oldest


@jit
def _reset_counts(guard_i, s):
    guard_i[s, G_RUN] = 0
    guard_i[s, G_FILLED] = 0
    guard_i[s, G_WINDOW_GATED] = 0
    guard_i[s, G_RING_POS] = 0


@jit_cold
def matching_factor(nu, S, r_var, n):
    """The factor on P that makes each of a reading's ``n`` components one sigma off: the
    largest ``(nu_c^2 - R_c) / (H P H^T)_c`` over its components with ``H P H^T > 0`` (1 when
    none). ``nu``, ``S`` and ``r_var`` hold the marginal prior innovations, their variances and
    the components' R."""
    k = 1.0
    for c in range(n):
        hph = S[c] - r_var[c]
        if hph > 0.0:
            k = max(k, (nu[c] * nu[c] - r_var[c]) / hph)
    return k


@jit
def _recover(P, measured_s, k_match, options, reset_variance):
    """Recover the states ``measured_s`` of P from a divergence; returns the factor k.

    ``k = max(inflate_factor, k_match)``. inflate: ``P <- D P D`` with ``D = diag(sqrt k)`` on
    those states and 1 elsewhere (their variances times k, correlations kept; P stays positive
    semi-definite). reinitialise: their rows and columns zeroed and their variances set to
    ``max(initial variance, k P_ii)``.
    """
    k = max(options[FAIL_INFLATE], k_match)
    if options[FAIL_RECOVERY] == RECOVERY_INFLATE:
        root = math.sqrt(k)
        for i in range(N_STATES):
            if measured_s[i]:
                for j in range(N_STATES):
                    P[i, j] *= root
        for j in range(N_STATES):
            if measured_s[j]:
                for i in range(N_STATES):
                    P[i, j] *= root
        return k
    for i in range(N_STATES):
        if measured_s[i]:
            variance = max(reset_variance[i], k * P[i, i])
            for j in range(N_STATES):
                P[i, j] = 0.0
                P[j, i] = 0.0
            P[i, i] = variance
    return k


@jit_cold
def handle_trip(cause, s, e, t, k_match, guard_i, guard_f, ring_t, measured, P, options, reset_variance,
                rec_i, rec_f, carry, slot):
    """Judge a tripped sensor ``s`` against its peers (module docstring): disable it, or disable
    a frozen peer and recover the states ``s`` measures, or recover from a divergence; one event
    record either way. ``k_match`` is :func:`matching_factor` of the tripping reading."""
    since = _span_start(guard_i, guard_f, ring_t, s, cause)
    witness = -1
    frozen = -1
    for g in range(measured.shape[0]):
        if g == s or guard_i[g, G_STATUS] != ACTIVE:
            continue
        shared = False
        for i in range(N_STATES):
            if measured[s, i] and measured[g, i]:
                shared = True
        if not shared or guard_i[g, G_RUN] != 0 or not guard_f[g, F_LAST_ACCEPT] >= since:
            continue
        if guard_i[g, G_REPEATS] >= MIN_FROZEN_REPEATS and guard_f[g, F_CHANGED_AT] <= since:
            if frozen < 0:
                frozen = g
        elif witness < 0:
            witness = g
    run, in_window, filled = float(guard_i[s, G_RUN]), float(guard_i[s, G_WINDOW_GATED]), float(guard_i[s, G_FILLED])
    if frozen >= 0:
        # the filter followed the frozen sensor: the states s measures are off
        k = _recover(P, measured[s], k_match, options, reset_variance)
        add_record(rec_i, rec_f, carry, slot, records.SENSOR_DISABLED, frozen, s, e, records.CAUSE_FROZEN, t,
                   float(guard_i[frozen, G_REPEATS]), guard_f[frozen, F_VALUE], guard_f[frozen, F_CHANGED_AT], run,
                   since, k)
        _disable(guard_i, guard_f, frozen, t)
        for g in range(measured.shape[0]):
            _reset_counts(guard_i, g)
    elif witness >= 0:
        add_record(rec_i, rec_f, carry, slot, records.SENSOR_DISABLED, s, witness, e, cause, t,
                   run, in_window, filled, guard_f[s, F_LAST_NIS], since, math.nan)
        _disable(guard_i, guard_f, s, t)
    else:
        k = _recover(P, measured[s], k_match, options, reset_variance)
        add_record(rec_i, rec_f, carry, slot, records.DIVERGENCE, s, -1, e, cause, t,
                   run, in_window, filled, guard_f[s, F_LAST_NIS], since, k)
        for g in range(measured.shape[0]):
            _reset_counts(guard_i, g)


@jit
def _disable(guard_i, guard_f, s, t):
    guard_i[s, G_STATUS] = FAILED
    guard_i[s, G_PASSES] = 0
    guard_f[s, F_FAILED_AT] = t
    _reset_counts(guard_i, s)


@jit_cold
def probation_passed(guard_i, s, passed, options):
    """Count a probation test of failed sensor ``s``; True (and the sensor active again, its
    counts cleared) after ``probation_passes`` passes in a row. A reading that repeats the
    previous one bit for bit is not a pass."""
    if passed and guard_i[s, G_REPEATS] == 0:
        guard_i[s, G_PASSES] += 1
    else:
        guard_i[s, G_PASSES] = 0
    if guard_i[s, G_PASSES] < options[FAIL_PROBATION_PASSES]:
        return False
    guard_i[s, G_STATUS] = ACTIVE
    _reset_counts(guard_i, s)
    return True
