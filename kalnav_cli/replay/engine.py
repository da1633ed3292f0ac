"""The replay loop: the one place that owns time.

Events arrive already in the total order of :mod:`kalnav_cli.replay.events`. For each event the
filter predicts forward to its time stamp (in sub-steps no longer than the predict step, and
through every output time on the way, recording the state there), then applies the reading's
components as sequential scalar updates. A reading is gated as a whole on its joint NIS
``nu^T S^-1 nu`` against ``chi2_inv(p, m)`` (SPEC 11.4); the joint NIS is accumulated from the
sequential innovations, which is exact for linear models (SPEC 11.1).

Around that, as the options vector says (:mod:`kalnav_cli.replay.policy`): zero-velocity mode
(:mod:`kalnav_cli.replay.zupt`, SPEC 11.5), the failure check of sensors and the filter
(:mod:`kalnav_cli.replay.supervision`, SPEC 11.4), the controller track (SPEC 11.7) and the
pitch clamp. What they do is written into the ledger (reasons ``zupt``, ``sensor_failed``), the
state rows (``zupt``, the controller track) and the loop's event records
(:mod:`kalnav_cli.replay.filter_events`).

The loop is compiled as a whole (:mod:`kalnav_cli.core.jit`): :func:`replay_events` works on a
chunk of events with the filter's state carried between chunks. :func:`run_filter` hands each
chunk's state rows and ledger rows to a sink as they are made (so a long log's outputs can be
streamed to disk), and reports progress between chunks.
"""

import math

import numpy as np

from kalnav_cli.core.angles import wrap_scalar
from kalnav_cli.core.ekf import (
    apply_components, clamp_pitch, covariance_is_valid, decorrelate, predict_with, predict_work, project,
)
from kalnav_cli.core.correlation import BLOCK_WIDTH, propagate_blocks
from kalnav_cli.core.jit import is_cached, jit, jit_cold, jit_loop
from kalnav_cli.core.kinematics import TRANSITION_JACOBIAN
from kalnav_cli.core.linearised import linearised_prediction, linearised_work, predict_linearised, reference_at
from kalnav_cli.core.state import N_STATES, PITCH, WZ
from kalnav_cli.core.zupt import zero_velocity_update
from kalnav_cli.models.augment import measure_reading, no_augmentation
from kalnav_cli.models.dispatch import measure, usable
from kalnav_cli.models.registry import MAX_FIELDS
from kalnav_cli.replay import records
from kalnav_cli.replay.policy import (
    CONTROL_TAU_S, FAIL_CONSECUTIVE, FAIL_FRACTION, FAIL_MIN_GATED_S, FAIL_ON, FAIL_PROBATION_S, FAIL_WINDOW,
    PITCH_LIMIT_RAD, RATE_GAP_Q_WZ, RATE_GAP_S, ZUPT_DWELL_S, ZUPT_MAX_SILENCE_S, ZUPT_ON, ZUPT_VAR_V, ZUPT_VAR_WZ,
    loop_options,
)
from kalnav_cli.replay.supervision import (
    FAILED, G_FAILED_AT, G_RUN_START, G_STATUS, N_RECORD_F, N_RECORD_I, R_CAUSE, R_EVENT, R_KIND, R_OTHER, R_SENSOR,
    R_STATES, R_T, guard_width, handle_trip, note_outcome, note_output, probation_test,
)
from kalnav_cli.replay.zupt import (
    N_ZUPT, Z_LAST_VOTE, Z_ON, Z_QUIET_SINCE, ZUPT_ENTERED, end_silent, moving, zupt_vote,
)

#: Spans shorter than this are not propagated (1 ns: readings that fall on an output time but
#: for floating-point rounding of ``t0 + k * step``); the clock still moves to the target.
NEGLIGIBLE_SPAN_S = 1e-9

#: Events per compiled call (progress is reported between calls).
CHUNK_EVENTS = 50_000

#: Most state output rows a compiled call records: a chunk ends early where its events would
#: need more (10^6 rows of 8 states and 36 covariances are about 350 MB of buffers), and a gap
#: between two readings that needs more alone is refused (:func:`run_filter`).
MAX_CHUNK_OUTPUT_ROWS = 1_000_000

#: Rows of the event-record buffer; a call returns early to have it emptied when it is nearly
#: full (one event writes at most :data:`MAX_RECORDS_PER_EVENT`).
RECORD_CAPACITY = 256
MAX_RECORDS_PER_EVENT = 3

# Slots of the integer carry vector: next output row and ledger row (run-wide), the first of
# each held in the current chunk's buffers, the status and the event of a failure, the number
# of pitch clamps, the event records in the buffer, the event to resume from.
_K_OUT, _ROW, _K_BASE, _ROW_BASE, _STATUS, _STATUS_EVENT, _CLAMPS, _N_REC, _RESUME = range(9)

# Slots of the float ``clock`` vector: current filter time, first event time, time and pitch
# of the first pitch clamp, the time the controller track's offset was last brought up to date
# and the offset (3), the time of the last reading applied of a sensor measuring wz.
_T, _T0, _CLAMP_T, _CLAMP_PITCH, _CTRL_T, _CTRL = range(6)
_WZ_T = _CTRL + 3
_N_CLOCK = _WZ_T + 1

#: Columns of a state row in the loop's buffer after the n states: the zup flag (0 or 1) and
#: the controller track (x, y, z; written when it is on), at ``n + ROW_ZUPT`` and ``n + ROW_CTRL``.
ROW_ZUPT = 0
ROW_CTRL = 1
ROW_EXTRA = 4


def n_covariance(n_states: int) -> int:
    """Number of covariance entries recorded per output row: the upper triangle of P
    (:func:`~kalnav_cli.core.state.covariance_pairs` order)."""
    return n_states * (n_states + 1) // 2


@jit
def _count_clamp(x, limit_rad, t, carry, clock):
    """Clamp the pitch (:func:`~kalnav_cli.core.ekf.clamp_pitch`) and count the clamp, keeping
    the time and the pitch before it of the first. (Called only when the pitch is past the
    limit.)"""
    pitch = x[PITCH]
    if clamp_pitch(x, limit_rad):
        if carry[_CLAMPS] == 0:
            clock[_CLAMP_T] = t
            clock[_CLAMP_PITCH] = pitch
        carry[_CLAMPS] += 1


@jit
def _sub_steps(t, target, predict_step_s, hold):
    """Number and length of the equal sub-steps, no longer than the predict step, from ``t`` to
    ``target``; none when the span is not positive, negligible (time stamps equal but for
    rounding: a reading on an output time) or held (``hold``, zup mode)."""
    span = target - t
    if span < NEGLIGIBLE_SPAN_S or hold:
        return 0, 0.0
    n_steps = max(1, int(math.ceil(span / predict_step_s - 1e-9)))
    return n_steps, span / n_steps


@jit
def predict_to(x, P, t, target, predict_step_s, q_body, work, hold, transition, blocks):
    """Predict in place from time ``t`` to ``target`` in equal sub-steps no longer than the
    predict step (:func:`_sub_steps`); returns the new time (``t`` when ``target <= t``: only
    forward). ``work`` is the scratch space of :func:`~kalnav_cli.core.ekf.predict`,
    ``transition`` the covariance transition (:func:`~kalnav_cli.core.ekf.predict_with`),
    ``blocks`` the calibration states' correlation models, propagated over the whole span at
    once (:func:`~kalnav_cli.core.correlation.propagate_blocks`). With ``hold`` (zup mode) the
    state and P are held and only the time moves."""
    n_steps, dt = _sub_steps(t, target, predict_step_s, hold)
    for _ in range(n_steps):
        predict_with(x, P, dt, q_body, work, transition)
    if n_steps > 0 and blocks.shape[0] > 0:
        _propagate_blocks(P, n_steps * dt, blocks)
    return max(t, target)


@jit_cold
def _propagate_blocks(P, dt, blocks):
    """:func:`~kalnav_cli.core.correlation.propagate_blocks`, called, not inlined: only a filter
    with calibration states runs it, and inlined it made the loop larger at each call site."""
    propagate_blocks(P, dt, blocks)


@jit_cold
def _predict_to_output(x, P, t, target, predict_step_s, q_body, work, hold, transition, blocks):
    """:func:`predict_to` for the outputs (:func:`record_outputs_until`), called, not inlined:
    a second inlined copy of the prediction made the first-run compile 27 % longer (121 s
    against 95 s), and an output time between readings is predicted to once per output row at
    most (an output time on a reading's, already reached, makes no call)."""
    return predict_to(x, P, t, target, predict_step_s, q_body, work, hold, transition, blocks)


@jit_cold
def predict_to_reference(x, P, t, target, predict_step_s, q_body, work, hold, transition, ref_t, ref_x, lin):
    """:func:`predict_to` for the linearised filter: each sub-step about the reference track
    ``ref_t``, ``ref_x`` (:func:`~kalnav_cli.core.linearised.predict_linearised`, ``lin`` its
    scratch space). Called, not inlined (:func:`~kalnav_cli.core.jit.jit_cold`), like the other
    steps of the linearised filter, so that the extended filter's loop stays as small."""
    n_steps, dt = _sub_steps(t, target, predict_step_s, hold)
    for i in range(n_steps):
        predict_linearised(x, P, t + i * dt, dt, q_body, work, transition, ref_t, ref_x, lin)
    return max(t, target)


@jit_cold
def _reference_now(t, ref_t, ref_x, x_ref):
    """The reference at a reading's time into ``x_ref``, called, not inlined
    (:func:`~kalnav_cli.core.linearised.reference_at`)."""
    reference_at(t, ref_t, ref_x, x_ref)


@jit_cold
def _measure_about_reference(code, component, x, x_ref, params, H, angle):
    """The linearised filter's predicted measurement ``h(x_ref) + H(x_ref) dx``, with ``H`` at
    the reference written into ``H`` (:func:`~kalnav_cli.core.linearised.linearised_prediction`)."""
    return linearised_prediction(measure(code, component, x_ref, params, H), H, x, x_ref, angle)


@jit
def _leaves_zupt(e, event_sensor, event_z, event_skip, sensor_zupt_speed, guard, fail_on):
    """Whether event ``e``, in zup mode, is a speed reading that leaves it (:func:`zupt_vote`'s
    rule, known before the prediction to the reading)."""
    s = event_sensor[e]
    return (event_skip[e] == 0 and not (fail_on and guard[s, G_STATUS] == FAILED)
            and math.isfinite(event_z[e, 0]) and abs(event_z[e, 0]) >= sensor_zupt_speed[s])


@jit
def _updated(x, bx, by, bz, t, tau_s, pitch_limit_rad, carry, clock):
    """After an update was applied: clamp the pitch, and move the controller track's offset by
    the position jump from ``(bx, by, bz)`` (SPEC 11.7)::

        delta = delta exp(-(t - t_delta) / tau) + (r_after - r_before);  t_delta = t
    """
    if abs(x[PITCH]) > pitch_limit_rad:
        _count_clamp(x, pitch_limit_rad, t, carry, clock)
    if tau_s > 0.0:
        decay = math.exp(-(t - clock[_CTRL_T]) / tau_s)
        clock[_CTRL] = clock[_CTRL] * decay + (x[0] - bx)
        clock[_CTRL + 1] = clock[_CTRL + 1] * decay + (x[1] - by)
        clock[_CTRL + 2] = clock[_CTRL + 2] * decay + (x[2] - bz)
        clock[_CTRL_T] = t


@jit
def _unused_row(row, led_pred, led_innov, led_var, led_nis, led_dof, led_gate, led_accepted):
    """The ledger columns of row ``row`` of a component that is not used (its event, component
    and reason written by the caller): no prediction, innovation, sigma, NIS or gate, no
    degrees of freedom, not accepted (the values of :data:`LEDGER_COLUMNS`)."""
    led_pred[row] = np.nan
    led_innov[row] = np.nan
    led_var[row] = np.nan
    led_nis[row] = np.nan
    led_dof[row] = 0
    led_gate[row] = np.nan
    led_accepted[row] = False


@jit
def record_outputs_until(t_limit, inclusive, x, P, clock, carry, t0, output_step_s, predict_step_s, q_body, work,
                         state_t, state_rows, state_P, hold, pitch_limit_rad, tau_s, transition, ref_t, ref_x, lin,
                         blocks):
    """Predict through and record every output time before ``t_limit`` (or at it, if inclusive),
    about the reference track ``ref_t``, ``ref_x`` when it has rows (the linearised filter;
    ``lin``: :func:`~kalnav_cli.core.linearised.linearised_work`).

    Rows go into the chunk's buffers at ``k - carry[_K_BASE]``; ``state_rows`` gets the n
    states, whether the filter is in zup mode (``hold``) and, when the controller track is on,
    its position ``r - delta exp(-(t - t_delta) / tau)`` (n + :data:`ROW_EXTRA` columns);
    ``state_P`` the upper triangle of P (:func:`n_covariance` entries, in the order of
    :func:`~kalnav_cli.core.state.covariance_pairs`: the vehicle states' row-major, then each
    calibration state's column). Stops when the buffers are full.
    """
    n = x.shape[0]
    k = carry[_K_OUT]
    base = carry[_K_BASE]
    while k - base < state_t.shape[0]:
        t_out = t0 + k * output_step_s
        if t_out > t_limit or (t_out == t_limit and not inclusive):
            break
        if ref_t.shape[0] > 0:
            clock[_T] = predict_to_reference(x, P, clock[_T], t_out, predict_step_s, q_body, work, hold, transition,
                                             ref_t, ref_x, lin)
        elif t_out - clock[_T] >= NEGLIGIBLE_SPAN_S:
            clock[_T] = _predict_to_output(x, P, clock[_T], t_out, predict_step_s, q_body, work, hold, transition,
                                           blocks)
        else:
            clock[_T] = max(clock[_T], t_out)  # as predict_to would: nothing to propagate (no call)
        if abs(x[PITCH]) > pitch_limit_rad:
            _count_clamp(x, pitch_limit_rad, t_out, carry, clock)
        r = k - base
        state_t[r] = t_out
        m = 0
        for i in range(N_STATES):
            for j in range(i, N_STATES):
                state_P[r, m] = P[i, j]
                m += 1
        for j in range(N_STATES, n):
            for i in range(j + 1):
                state_P[r, m] = P[i, j]
                m += 1
        for i in range(n):
            state_rows[r, i] = x[i]
        state_rows[r, n + ROW_ZUPT] = 1.0 if hold else 0.0
        if tau_s > 0.0:
            decay = math.exp(-(t_out - clock[_CTRL_T]) / tau_s)
            for i in range(3):
                state_rows[r, n + ROW_CTRL + i] = x[i] - clock[_CTRL + i] * decay
        k += 1
    carry[_K_OUT] = k


@jit_loop
def replay_events(
    begin, end,
    event_t, event_sensor, event_z, event_sigma, event_skip,
    sensor_code, sensor_dim, sensor_params, sensor_angle, sensor_gate,
    predict_step_s, output_step_s, q_body,
    x, P, clock, carry,
    state_t, state_rows, state_P,
    led_event, led_comp, led_pred, led_innov, led_var, led_nis, led_dof, led_gate, led_accepted, led_reason,
    sensor_measured, sensor_zupt_speed, sensor_zupt_withheld, options, reset_variance,
    zupt, guard, rec_i, rec_f, transition, ref_t, ref_x, sensor_aug, blocks, scratch,
):
    """Replay events ``begin:end``; the filter state is carried in ``x``, ``P``, ``clock``,
    ``carry``, ``zupt`` and ``guard``.

    ``transition`` is the covariance transition (:func:`~kalnav_cli.core.ekf.predict_with`).
    With a reference track (``ref_t``, ``ref_x`` with rows) the filter is the linearised one
    (:mod:`~kalnav_cli.core.linearised`): predictions, measurement predictions and Jacobians are
    taken about the reference, and ``x`` is the estimate ``x_ref + dx``. ``sensor_aug`` and
    ``blocks`` are the calibration states (:mod:`kalnav_cli.augmentation`): each sensor's state
    indices (:func:`~kalnav_cli.models.augment.measure_reading`) and their correlation models.

    ``clock`` holds the current filter time, the first event time, the first pitch clamp, the
    controller track's offset and the time of the last reading applied of a sensor measuring wz
    (the yaw rate's gap rule: ``options`` ``RATE_GAP_S``, ``RATE_GAP_Q_WZ``); ``carry`` the next
    output and ledger rows, the first of each in this chunk's buffers, the status and the event of
    a failure, the pitch clamps, the records in ``rec_i``/``rec_f`` and, when the call returned
    early to have the records emptied, the event to resume from (else ``end``); ``zupt`` the zup mode
    (:mod:`~kalnav_cli.replay.zupt`); ``guard`` the failure check's counts
    (:mod:`~kalnav_cli.replay.supervision`). The chunk's output and ledger buffers are filled
    in place; see :func:`run_filter` for their meaning (``led_var`` gets each component's
    innovation variance, whose root :func:`_hand_over` takes). ``scratch`` is :func:`loop_scratch`:
    the loop is compiled without reference counting (:func:`~kalnav_cli.core.jit.jit_loop`),
    so it allocates nothing and copies arrays element by element.
    """
    t0 = clock[_T0]
    work, lin, H_rows, ph_rows, x_ref, comps, nu_prior, s_prior, r_var, nu_seq, s_seq, q_span = scratch
    for i in range(N_STATES):
        q_span[i] = q_body[i]
    rate_gap_s, rate_gap_q_wz = options[RATE_GAP_S], options[RATE_GAP_Q_WZ]
    linearised = ref_t.shape[0] > 0
    zupt_on = options[ZUPT_ON] > 0.0
    max_silence_s = options[ZUPT_MAX_SILENCE_S]
    fail_on = options[FAIL_ON] > 0.0
    tau_s = options[CONTROL_TAU_S]
    limit = options[PITCH_LIMIT_RAD]
    max_consecutive, min_gated_s = options[FAIL_CONSECUTIVE], options[FAIL_MIN_GATED_S]
    max_fraction, probation_s = options[FAIL_FRACTION], options[FAIL_PROBATION_S]
    row = carry[_ROW] - carry[_ROW_BASE]  # into this chunk's ledger buffers
    carry[_RESUME] = end
    for e in range(begin, end):
        if carry[_N_REC] + MAX_RECORDS_PER_EVENT > rec_i.shape[0]:
            carry[_RESUME] = e
            break
        t_e = event_t[e]
        hold = zupt[Z_ON] == 1.0
        # the car moved off after the last quiet reading: the span since then, held so far (the
        # outputs in it too), is propagated (with v and wz about 0 that adds its Q to P)
        leaving = hold and _leaves_zupt(e, event_sensor, event_z, event_skip, sensor_zupt_speed, guard, fail_on)
        # or no speed reading has come for too long: the car may have moved off unseen
        silent = (hold and not leaving and max_silence_s > 0.0 and t_e - zupt[Z_LAST_VOTE] > max_silence_s)
        if leaving or silent:
            hold = False
        if rate_gap_s > 0.0:
            # the span to this reading: the yaw rate unmeasured for longer than rate_gap_s, its
            # noise is the yaw-acceleration bound's (README: The filter, gaps in the yaw rate)
            q_span[WZ] = rate_gap_q_wz if t_e - clock[_WZ_T] > rate_gap_s else q_body[WZ]
        # Every output time strictly before this event (ties are recorded after the readings).
        # (checked here first: most events have no output time before them)
        if carry[_K_OUT] - carry[_K_BASE] < state_t.shape[0] and t0 + carry[_K_OUT] * output_step_s < t_e:
            record_outputs_until(t_e, False, x, P, clock, carry, t0, output_step_s, predict_step_s, q_span, work,
                                 state_t, state_rows, state_P, zupt[Z_ON] == 1.0, limit, tau_s, transition,
                                 ref_t, ref_x, lin, blocks)
        # from where the outputs left the filter (they predicted it to the last output time)
        t_from = zupt[Z_LAST_VOTE] if leaving or silent else clock[_T]
        if silent:
            end_silent(zupt, t_e, e, rec_i, rec_f, carry, _N_REC)
        if t_e - t_from >= NEGLIGIBLE_SPAN_S:
            if linearised:
                clock[_T] = predict_to_reference(x, P, t_from, t_e, predict_step_s, q_span, work, hold, transition,
                                                 ref_t, ref_x, lin)
            else:
                clock[_T] = predict_to(x, P, t_from, t_e, predict_step_s, q_span, work, hold, transition, blocks)
            if abs(x[PITCH]) > limit:
                _count_clamp(x, limit, t_e, carry, clock)
        else:
            clock[_T] = max(clock[_T], t_e)

        s = event_sensor[e]
        code = sensor_code[s]
        dim = sensor_dim[s]
        params = sensor_params[s]
        live = event_skip[e] == 0
        failed = fail_on and guard[s, G_STATUS] == FAILED
        if (zupt_on and live and not failed and not math.isnan(sensor_zupt_speed[s])
                and math.isfinite(event_z[e, 0])):
            speed = abs(event_z[e, 0])
            if speed >= sensor_zupt_speed[s] and zupt[Z_ON] == 0.0:
                moving(zupt, t_e)  # driving: the common case, kept out of the call below
            elif zupt_vote(zupt, speed, sensor_zupt_speed[s], t_e, s, e, options[ZUPT_DWELL_S], rec_i, rec_f, carry,
                           _N_REC) == ZUPT_ENTERED:
                bx, by, bz = x[0], x[1], x[2]
                zero_velocity_update(x, P, options[ZUPT_VAR_V], options[ZUPT_VAR_WZ], H_rows, ph_rows, nu_seq, r_var,
                                     s_seq)
                _updated(x, bx, by, bz, t_e, tau_s, limit, carry, clock)
                if not covariance_is_valid(P):
                    carry[_STATUS] = records.STATUS_COVARIANCE_INVALID
                    carry[_STATUS_EVENT] = e
                    break
        hold = zupt[Z_ON] == 1.0

        n_present = 0
        for c in range(dim):
            if not math.isnan(event_z[e, c]):
                n_present += 1
        if n_present == 0:
            for c in range(dim):
                led_event[row] = e
                led_comp[row] = c
                led_reason[row] = records.MISSING
                _unused_row(row, led_pred, led_innov, led_var, led_nis, led_dof, led_gate, led_accepted)
                row += 1
            continue

        # a failed sensor on probation: its readings are tested against the gate, not applied
        testing = failed and probation_s > 0.0 and t_e - guard[s, G_FAILED_AT] >= probation_s
        if fail_on and live:
            note_output(guard, s, t_e, event_z[e, 0], event_z[e, 1], event_z[e, 2])

        # Components that can be used; the rest get their reason now. The ledger shows the
        # marginal prior innovation of each component and its sigma. The linearised filter
        # takes the model, its Jacobian and the discard rule at the reference (``x_ref``).
        if linearised:
            _reference_now(t_e, ref_t, ref_x, x_ref)
        first_row = row
        # an int64 zero, not the literal 0: with a literal, numba also compiles every called
        # (cold) function that takes the count for the type Literal[int](0), once more each
        n_valid = np.int64(0)
        for c in range(dim):
            z_c = event_z[e, c]
            if math.isnan(z_c):
                continue
            reason = event_skip[e]
            if reason == 0 and not (math.isfinite(z_c) and math.isfinite(event_sigma[e, c])):
                reason = records.NOT_FINITE
            if reason == 0 and failed and not testing:
                reason = records.SENSOR_FAILED
            if reason == 0 and hold and not failed and sensor_zupt_withheld[s]:
                reason = records.ZUPT
            if reason == 0 and not (usable(code, x_ref, params) if linearised else usable(code, x, params)):
                reason = records.LOW_SPEED
            led_event[row] = e
            led_comp[row] = c
            led_reason[row] = reason
            if reason == 0:
                H_c = H_rows[n_valid]
                if linearised:
                    h = _measure_about_reference(code, c, x, x_ref, params, H_c, sensor_angle[s, c])
                else:
                    h = measure_reading(code, c, x, params, sensor_aug, s, H_c)
                nu = z_c - h
                if sensor_angle[s, c]:
                    nu = wrap_scalar(nu)
                r_var[n_valid] = event_sigma[e, c] ** 2
                s_c = project(P, H_c, ph_rows[n_valid]) + r_var[n_valid]
                led_pred[row] = h
                led_innov[row] = nu
                led_var[row] = s_c  # its square root is taken at the hand-over (_hand_over)
                comps[n_valid] = c
                nu_prior[n_valid] = nu
                nu_seq[n_valid] = nu
                s_prior[n_valid] = s_c
                n_valid += 1
            else:
                _unused_row(row, led_pred, led_innov, led_var, led_nis, led_dof, led_gate, led_accepted)
            row += 1
        if n_valid == 0:
            continue

        # The components in sequence, linearised once at the prior: the joint update of the
        # reading (SPEC 11.1), gated as a whole on its joint NIS before any of it is applied.
        nis = decorrelate(H_rows, ph_rows, nu_seq, r_var, s_seq, n_valid)
        valid = not math.isnan(nis)
        accepted = valid and nis <= sensor_gate[s, n_valid]
        bx, by, bz = x[0], x[1], x[2]
        if accepted and not failed:
            apply_components(x, P, ph_rows, nu_seq, s_seq, n_valid)
        if accepted and not failed and (tau_s > 0.0 or abs(x[PITCH]) > limit):
            _updated(x, bx, by, bz, t_e, tau_s, limit, carry, clock)
        if accepted and not failed and sensor_measured[s, WZ]:
            clock[_WZ_T] = t_e
        gate = sensor_gate[s, n_valid]
        for r in range(first_row, row):
            if led_reason[r] != 0:
                continue
            led_nis[r] = nis if valid else np.nan
            led_dof[r] = n_valid
            led_gate[r] = gate
            led_accepted[r] = accepted and not failed
            if not valid:
                led_reason[r] = records.INVALID
            elif failed:
                led_reason[r] = records.SENSOR_FAILED
            elif not accepted:
                led_reason[r] = records.GATED
        if fail_on and valid:
            if not failed:
                cause = note_outcome(guard, s, t_e, not accepted, nis, max_consecutive, min_gated_s, max_fraction)
                if cause != 0:
                    handle_trip(cause, s, e, t_e, nu_prior, s_prior, H_rows, sensor_gate[s, 1], event_sigma[e],
                                comps, n_valid, guard, sensor_measured, P, options, reset_variance, rec_i, rec_f, carry,
                                _N_REC)
            elif testing:
                probation_test(guard, s, e, t_e, accepted, options, rec_i, rec_f, carry, _N_REC)
        if accepted and not failed and not covariance_is_valid(P):
            carry[_STATUS] = records.STATUS_COVARIANCE_INVALID
            carry[_STATUS_EVENT] = e
            break
    carry[_ROW] = row + carry[_ROW_BASE]


def loop_is_cached() -> bool:
    """Whether the compiled replay loop is in the cache (:func:`~kalnav_cli.core.jit.is_cached`):
    False before the first replay after an install or upgrade, which compiles it (about two
    minutes on the bench machine; README: Performance)."""
    return is_cached(replay_events)


def run_filter(
    event_t, event_sensor, event_z, event_sigma, event_skip,
    sensor_code, sensor_dim, sensor_params, sensor_angle, sensor_gate,
    x0, P0, predict_step_s, output_step_s, q_body, event_rows,
    sensor_measured=None, sensor_zupt_speed=None, sensor_zupt_withheld=None, options=None, reset_variance=None,
    transition=TRANSITION_JACOBIAN, reference=None, augmentation=None, progress=None, sink=None,
):
    """Replay sorted events through the filter.

    Parameters
    ----------
    event_t : numpy.ndarray, shape (n,)
        Time stamps (s), non-decreasing.
    event_sensor : numpy.ndarray of int, shape (n,)
        Sensor index of each event.
    event_z : numpy.ndarray, shape (n, 3)
        Converted readings (SI units, rad); NaN = component absent.
    event_sigma : numpy.ndarray, shape (n, 3)
        Measurement standard deviation of each component.
    event_skip : numpy.ndarray of int, shape (n,)
        0 to process, else a reason code from :mod:`~kalnav_cli.replay.records` that applies to
        the whole reading (``DISABLED``, ``DUPLICATE``).
    sensor_code, sensor_dim : numpy.ndarray of int, shape (n_sensors,)
        Type code and number of components of each sensor.
    sensor_params : numpy.ndarray, shape (n_sensors, MAX_PARAMS)
        Model parameters (:func:`~kalnav_cli.models.dispatch.sensor_parameters`).
    sensor_angle : numpy.ndarray of bool, shape (n_sensors, 3)
        True where a component is an angle (innovation wrapped).
    sensor_gate : numpy.ndarray, shape (n_sensors, 4)
        Gate threshold on the joint NIS for 0..3 components (inf = no gate).
    x0 : numpy.ndarray, shape (n,)
        Initial state at ``event_t[0]``: the 8 vehicle states, then any calibration states.
    P0 : numpy.ndarray, shape (n, n)
        Initial covariance.
    predict_step_s, output_step_s : float
        Longest predict sub-step, and spacing of state output rows (s).
    q_body : numpy.ndarray, shape (8,)
        Process-noise spectral densities (:mod:`~kalnav_cli.core.process_noise`).
    event_rows : numpy.ndarray of int, shape (n,)
        Ledger rows of each event (one per component present; a reading with no component
        present takes one row per field of its type): :func:`ledger_rows`.
    sensor_measured, sensor_zupt_speed, sensor_zupt_withheld : numpy.ndarray, optional
        The states each sensor measures, shape (n_sensors, 8), its zero-velocity threshold
        (m/s, NaN: no vote) and whether zup mode withholds it, shape (n_sensors,)
        (:func:`~kalnav_cli.replay.policy.sensor_policy`); default: no peers, no votes.
    options : numpy.ndarray, shape (N_OPTIONS,), optional
        :func:`~kalnav_cli.replay.policy.loop_options`; default: zup mode, the failure check and
        the controller track off, pitch clamped at 89 deg.
    reset_variance : numpy.ndarray, shape (n,), optional
        Variances a ``reinitialise`` recovery gives the states it resets; default diag(P0).
    transition : int
        Covariance transition: :data:`~kalnav_cli.core.kinematics.TRANSITION_JACOBIAN`
        (``Phi = I + F dt``, the default) or ``TRANSITION_SEED`` (the seed's 6.3.3 ``A(x)``).
    reference : tuple or None
        None for the extended filter (the default); for the linearised filter (seed 4.1) the
        reference track ``(t (m,), x (m, 8))``, times strictly increasing, m >= 2, covering the
        events (:func:`~kalnav_cli.core.linearised.reference_at`). The states returned are
        then ``x_ref + dx``. Not with calibration states.
    augmentation : tuple or None
        The calibration states after the 8 vehicle states (:mod:`kalnav_cli.augmentation`):
        ``(sensor_aug (n_sensors, AUG_WIDTH) int, blocks (n_blocks, BLOCK_WIDTH))``
        (:func:`~kalnav_cli.models.augment.measure_reading`,
        :func:`~kalnav_cli.core.correlation.propagate_blocks`); None (the default): none.
    progress : callable, optional
        Called with the fraction of events done, between chunks of :data:`CHUNK_EVENTS`.
    sink : callable, optional
        Called after each chunk as ``sink(states, ledger)`` with that chunk's new rows:
        ``states`` = ``{"t": (k,), "x": (k, n), "P": (k, n (n + 1) / 2), "zupt": (k,) bool}``
        (P's upper triangle, :func:`~kalnav_cli.core.state.covariance_pairs` order; whether the
        filter was in zup mode), with ``"ctrl": (k, 3)`` (controller track x, y, z) when it is on, and
        ``ledger`` = the ledger columns below, each ``(m,)``. The arrays are reused for the next
        chunk: copy what is kept. Without a sink the rows are gathered and returned.

    Returns
    -------
    dict
        ``final_t``, ``final_x``, ``final_P`` after the last event, ``status``/
        ``status_event`` (:data:`~kalnav_cli.replay.records.STATUS_OK` or the event where P
        became invalid), ``filter_events`` (the loop's event records, columns ``t, kind,
        sensor, other, event, cause`` (m,) and ``values`` (m, 6), in time order:
        :mod:`kalnav_cli.replay.filter_events`), ``pitch_clamps``, ``sensor_failed``
        (bool per sensor: disabled by the failure check at the end), and the ``options`` and
        ``sensor_measured`` the run was made with; without a sink also
        ``state_t (k,)``, ``state_x (k, n)``, ``state_P (k, n (n + 1) / 2)``, ``state_zupt (k,)`` (and
        ``state_ctrl (k, 3)``) at the output times and the ledger columns ``ledger_event,
        ledger_component, ledger_predicted, ledger_innovation, ledger_innovation_sigma,
        ledger_nis, ledger_dof, ledger_gate, ledger_accepted, ledger_reason``.
    """
    n_events = event_t.shape[0]
    n_sensors = sensor_code.shape[0]
    t0 = float(event_t[0])
    t_end = float(event_t[-1])
    if not (t_end - t0) / output_step_s <= MAX_CHUNK_OUTPUT_ROWS * n_events:
        _refuse_gap(event_t, 0, n_events, output_step_s)
    n_out = int(math.floor((t_end - t0) / output_step_s + 1e-9)) + 1
    options = loop_options() if options is None else np.asarray(options, dtype=float)
    if sensor_measured is None:
        sensor_measured = np.zeros((n_sensors, N_STATES), dtype=bool)
    if sensor_zupt_speed is None:
        sensor_zupt_speed = np.full(n_sensors, np.nan)
    if sensor_zupt_withheld is None:
        sensor_zupt_withheld = np.zeros(n_sensors, dtype=bool)
    reset_variance = np.diag(P0).astype(float) if reset_variance is None else np.asarray(reset_variance, float)
    control = options[CONTROL_TAU_S] > 0.0
    n_states = len(x0)
    sensor_aug, blocks = augmentation_arrays(augmentation, n_sensors, n_states, reference)
    gathered = _Gatherer() if sink is None else None
    sink = gathered if sink is None else sink
    x = np.array(x0, dtype=float)
    P = np.array(P0, dtype=float)
    clock = np.zeros(_N_CLOCK)
    clock[_T] = clock[_T0] = clock[_CTRL_T] = clock[_WZ_T] = t0
    carry = np.zeros(9, dtype=np.int64)
    carry[_STATUS], carry[_STATUS_EVENT] = records.STATUS_OK, -1
    zupt = np.zeros(N_ZUPT)
    zupt[Z_QUIET_SINCE] = np.nan
    window = int(options[FAIL_WINDOW])
    guard = np.full((n_sensors, guard_width(window)), np.nan)
    guard[:, :G_RUN_START] = 0.0  # the counts; the times and values start unknown
    log = _EventLog()
    loop_tail = (sensor_measured, sensor_zupt_speed, sensor_zupt_withheld, options, reset_variance)
    ref_t, ref_x = _reference_arrays(reference)
    q_body = np.asarray(q_body, dtype=float)
    row_end = np.cumsum(event_rows)
    buffers = _ChunkBuffers(n_states)
    scratch = loop_scratch(n_states)
    begin = 0
    while begin < n_events:
        end = _chunk_end(event_t, begin, int(carry[_K_OUT]), t0, output_step_s)
        if progress is not None:
            progress(begin / n_events)
        out_rows = _outputs_before(float(event_t[end - 1]), int(carry[_K_OUT]), n_out, t0, output_step_s)
        states, ledger = buffers.get(out_rows, int(row_end[end - 1] - carry[_ROW]))
        carry[_K_BASE], carry[_ROW_BASE] = carry[_K_OUT], carry[_ROW]
        carry[_RESUME] = begin
        while carry[_RESUME] < end and carry[_STATUS] == records.STATUS_OK:
            replay_events(
                int(carry[_RESUME]), end,
                event_t, event_sensor, event_z, event_sigma, event_skip,
                sensor_code, sensor_dim, sensor_params, sensor_angle, sensor_gate,
                predict_step_s, output_step_s, q_body,
                x, P, clock, carry, states["t"], states["rows"], states["P"], *ledger.values(), *loop_tail,
                zupt, guard, log.rec_i, log.rec_f, int(transition), ref_t, ref_x, sensor_aug, blocks, scratch,
            )
            log.drain(carry)
        _hand_over(sink, states, ledger, carry, control)
        if carry[_STATUS] != records.STATUS_OK:
            break
        begin = end
    else:
        states, ledger = buffers.get(n_out - carry[_K_OUT], 0)
        carry[_K_BASE], carry[_ROW_BASE] = carry[_K_OUT], carry[_ROW]
        record_outputs_until(t_end, True, x, P, clock, carry, t0, output_step_s, predict_step_s, q_body,
                             scratch[0], states["t"], states["rows"], states["P"], zupt[Z_ON] == 1.0,
                             options[PITCH_LIMIT_RAD], options[CONTROL_TAU_S], int(transition), ref_t, ref_x,
                             scratch[1], blocks)
        _hand_over(sink, states, ledger, carry, control)
    if carry[_CLAMPS] > 0:
        log.add(records.PITCH_CLAMPED, -1, clock[_CLAMP_T], carry[_CLAMPS], clock[_CLAMP_PITCH],
                options[PITCH_LIMIT_RAD])
    out = gathered.result() if gathered is not None else {}
    out.update(final_t=float(clock[_T]), final_x=x, final_P=P, status=int(carry[_STATUS]),
               status_event=int(carry[_STATUS_EVENT]), filter_events=log.result(), pitch_clamps=int(carry[_CLAMPS]),
               sensor_failed=guard[:, G_STATUS] == FAILED, options=options, sensor_measured=sensor_measured)
    return out


def loop_scratch(n_states=N_STATES):
    """The scratch buffers of :func:`replay_events` for a filter of ``n_states`` states, made
    once per run: ``(work, lin, H_rows, ph_rows, x_ref, comps, nu_prior, s_prior, r_var, nu_seq,
    s_seq, q_span)`` = the prediction's (:func:`~kalnav_cli.core.ekf.predict_work`) and the linearised
    prediction's (:func:`~kalnav_cli.core.linearised.linearised_work`) work space, the Jacobian
    rows and ``P H^T`` of a reading's components ((MAX_FIELDS, n) each), the reference at a
    reading (8), and per valid component of a reading (MAX_FIELDS each): its component, its
    prior innovation and variance, its R, and its sequential innovation and variance
    (:func:`~kalnav_cli.core.ekf.decorrelate`), and the process-noise densities of the span
    being predicted (8: ``q_body``, wz's raised in a gap of the yaw rate's readings)."""
    rows = (MAX_FIELDS, n_states)
    return (predict_work(), linearised_work(), np.empty(rows), np.empty(rows), np.empty(N_STATES),
            np.empty(MAX_FIELDS, dtype=np.int64), np.empty(MAX_FIELDS), np.empty(MAX_FIELDS), np.empty(MAX_FIELDS),
            np.empty(MAX_FIELDS), np.empty(MAX_FIELDS), np.empty(N_STATES))


def augmentation_arrays(augmentation, n_sensors, n_states, reference):
    """The loop's calibration-state arrays ``(sensor_aug, blocks)``: none for ``None``; checked
    against the state size and the filter mode (ValueError)."""
    if augmentation is None:
        if n_states != N_STATES:
            raise ValueError(f"x0 has {n_states} states but no calibration states are given")
        return no_augmentation(n_sensors), np.zeros((0, BLOCK_WIDTH))
    sensor_aug = np.ascontiguousarray(augmentation[0], dtype=np.int64)
    blocks = np.ascontiguousarray(augmentation[1], dtype=float)
    if sensor_aug.shape[0] != n_sensors or sensor_aug.max(initial=-1) >= n_states:
        raise ValueError(f"augmentation: state indices of {sensor_aug.shape[0]} sensors up to "
                         f"{sensor_aug.max(initial=-1)} for {n_sensors} sensors and {n_states} states")
    if reference is not None and n_states > N_STATES:
        raise ValueError("the linearised filter has no calibration states")
    return sensor_aug, blocks


def _reference_arrays(reference):
    """The loop's reference arrays: none (no rows) for the extended filter, else the track as
    contiguous floats of its own, checked for shape and order (ValueError). A copy: a read-only
    array (a table's column read zero-copy) would be another signature of the loop, compiled
    again from scratch (75-90 s) and cached beside the first."""
    if reference is None:
        return np.zeros(0), np.zeros((0, N_STATES))
    ref_t = np.array(reference[0], dtype=float, order="C")
    ref_x = np.array(reference[1], dtype=float, order="C")
    if ref_t.ndim != 1 or ref_t.shape[0] < 2 or ref_x.shape != (ref_t.shape[0], N_STATES):
        raise ValueError(f"reference: expected times (m,) and states (m, 8) with m >= 2, got {ref_t.shape} "
                         f"and {ref_x.shape}")
    if not np.all(np.diff(ref_t) > 0):
        raise ValueError("reference: times must increase strictly")
    return ref_t, ref_x


def _outputs_before(t_last, k_out, n_out, t0, output_step_s):
    """Number of output rows from ``k_out`` whose time is before ``t_last``: the rows a chunk
    ending with an event at ``t_last`` records (the loop's own test, ``t0 + k step < t``).

    The output times increase with k, so the rows are those up to the first k that fails the
    test: found down from an upper bound, with no array of the rows' times."""
    k = min(n_out, max(k_out, int((t_last - t0) / output_step_s)) + 3)
    while k > k_out and not t0 + (k - 1) * output_step_s < t_last:
        k -= 1
    return max(k - k_out, 0)


def _chunk_end(event_t, begin, k_out, t0, output_step_s):
    """End of the chunk of events from ``begin``: at most :data:`CHUNK_EVENTS` events, ended
    early where the output rows before an event, counted from ``k_out``, would be more than
    :data:`MAX_CHUNK_OUTPUT_ROWS` (the count to within a row or two; at least one event, and a
    gap before it that alone needs more is refused: ValueError)."""
    end = min(begin + CHUNK_EVENTS, event_t.shape[0])
    # output rows before each of the chunk's events, about (non-decreasing)
    rows = (event_t[begin:end] - t0) / output_step_s - k_out
    fits = int(np.searchsorted(rows, MAX_CHUNK_OUTPUT_ROWS, side="right"))
    if fits == 0:
        _refuse_gap(event_t, max(begin - 1, 0), begin + 1, output_step_s)
    return begin + fits


def largest_gap(t, block=1 << 20) -> int:
    """Index i of the largest ``t[i + 1] - t[i]`` of a time-ordered array (-1 for fewer than two
    times), over blocks of ``block`` differences (no array of them all)."""
    best_i, best = -1, -math.inf
    for start in range(0, t.shape[0] - 1, block):
        gaps = np.diff(t[start:start + block + 1])
        j = int(np.argmax(gaps))
        if gaps[j] > best:
            best_i, best = start + j, gaps[j]
    return best_i


def _refuse_gap(event_t, begin, end, output_step_s):
    """Raise ValueError naming the longest gap between the events ``begin:end`` and the output
    rows it needs (more than :data:`MAX_CHUNK_OUTPUT_ROWS` for one call)."""
    i = begin + largest_gap(event_t[begin:end])
    raise ValueError(f"a gap of {event_t[i + 1] - event_t[i]:.6g} s between events {i} and {i + 1} "
                     f"(t = {event_t[i]:.6g} and {event_t[i + 1]:.6g} s) needs "
                     f"{(event_t[i + 1] - event_t[i]) / output_step_s:.3g} state output rows at the output "
                     f"step of {output_step_s:g} s (at most {MAX_CHUNK_OUTPUT_ROWS:,})")


def ledger_rows(event_z, event_sensor, sensor_dim):
    """Ledger rows of each event: its components present, or every field of its type when none is.

    Parameters
    ----------
    event_z : numpy.ndarray, shape (n, 3)
    event_sensor : numpy.ndarray of int, shape (n,)
    sensor_dim : numpy.ndarray of int, shape (n_sensors,)

    Returns
    -------
    numpy.ndarray of int64, shape (n,)
    """
    n_present = np.sum(~np.isnan(event_z), axis=1)
    return np.where(n_present == 0, sensor_dim[event_sensor], n_present).astype(np.int64)


#: The ledger columns and the value of a column where it does not apply (dtype from the value).
#: The loop writes every column of every row (:func:`_unused_row` for a component not used),
#: so the buffers are not filled beforehand.
LEDGER_COLUMNS = {
    "ledger_event": np.int64(-1),
    "ledger_component": np.int64(-1),
    "ledger_predicted": np.nan,
    "ledger_innovation": np.nan,
    "ledger_innovation_sigma": np.nan,
    "ledger_nis": np.nan,
    "ledger_dof": np.int64(0),
    "ledger_gate": np.nan,
    "ledger_accepted": np.False_,
    "ledger_reason": np.int64(-1),
}


class _ChunkBuffers:
    """Output and ledger buffers of one chunk, grown when a chunk needs more and reused after."""

    def __init__(self, n_states):
        self.n_states = n_states
        self.states = _state_buffers(0, n_states)
        self.ledger = {name: np.empty(0, dtype=np.asarray(fill).dtype) for name, fill in LEDGER_COLUMNS.items()}

    def get(self, n_states, n_ledger):
        """Buffers of ``n_states`` state rows and ``n_ledger`` ledger rows (not filled: the loop
        writes every row). A buffer grows to at least twice its size, so that chunks of slowly
        growing needs reuse memory instead of touching fresh pages."""
        if self.states["t"].shape[0] < n_states:
            self.states = _state_buffers(max(n_states, 2 * self.states["t"].shape[0]), self.n_states)
        if self.ledger["ledger_event"].shape[0] < n_ledger:
            size = max(n_ledger, 2 * self.ledger["ledger_event"].shape[0])
            self.ledger = {name: np.empty(size, dtype=column.dtype) for name, column in self.ledger.items()}
        states = {name: column[:n_states] for name, column in self.states.items()}
        ledger = {name: column[:n_ledger] for name, column in self.ledger.items()}
        return states, ledger


def _state_buffers(size, n_states):
    """Empty state-row buffers of ``size`` rows of a filter of ``n_states`` states
    (``n_states`` + :data:`ROW_EXTRA` columns per state row)."""
    return {"t": np.empty(size), "rows": np.empty((size, n_states + ROW_EXTRA)),
            "P": np.empty((size, n_covariance(n_states)))}


def _hand_over(sink, states, ledger, carry, control):
    """Give the sink the rows the chunk filled (the buffers hold the chunk's rows from the
    start): ``t``, ``x``, ``P``, ``zupt`` and, when it is on, the controller track ``ctrl``.

    The loop writes each component's innovation variance ``S`` into the ``ledger_innovation_sigma``
    buffer; its square root ``sqrt(max(S, 0))`` (NaN stays NaN) is taken here, for the chunk at
    once, in place: taken in the loop, on every component, it cost 1-2 % of the loop's time.
    """
    k = int(carry[_K_OUT] - carry[_K_BASE])
    m = int(carry[_ROW] - carry[_ROW_BASE])
    sigma = ledger["ledger_innovation_sigma"][:m]
    np.sqrt(np.maximum(sigma, 0.0, out=sigma), out=sigma)
    rows = states["rows"][:k]
    n = rows.shape[1] - ROW_EXTRA
    chunk = {"t": states["t"][:k], "x": rows[:, :n], "P": states["P"][:k], "zupt": rows[:, n + ROW_ZUPT] == 1.0}
    if control:
        chunk["ctrl"] = rows[:, n + ROW_CTRL:n + ROW_CTRL + 3]
    sink(chunk, {name: column[:m] for name, column in ledger.items()})


class _Gatherer:
    """The default sink: copies every chunk's rows and joins them at the end."""

    def __init__(self):
        self.states, self.ledger = [], []

    def __call__(self, states, ledger):
        self.states.append({name: column.copy() for name, column in states.items()})
        self.ledger.append({name: column.copy() for name, column in ledger.items()})

    def result(self):
        out = {f"state_{name}": np.concatenate([chunk[name] for chunk in self.states]) for name in self.states[0]}
        out.update({name: np.concatenate([chunk[name] for chunk in self.ledger]) for name in LEDGER_COLUMNS})
        return out


class _EventLog:
    """The loop's event records: the buffers the loop writes into, emptied after every call."""

    def __init__(self):
        self.rec_i = np.zeros((RECORD_CAPACITY, N_RECORD_I), dtype=np.int64)
        self.rec_f = np.zeros((RECORD_CAPACITY, N_RECORD_F))
        self.rows_i, self.rows_f = [], []

    def drain(self, carry):
        """Keep the records of the last call and empty the buffers."""
        n = int(carry[_N_REC])
        self.rows_i.append(self.rec_i[:n].copy())
        self.rows_f.append(self.rec_f[:n].copy())
        carry[_N_REC] = 0

    def add(self, kind, sensor, t, *values):
        """One record made outside the loop (no event, no other sensor, no cause)."""
        row_i = np.array([[kind, sensor, -1, -1, 0, 0]], dtype=np.int64)
        row_f = np.full((1, N_RECORD_F), np.nan)
        row_f[0, R_T] = t
        row_f[0, 1:1 + len(values)] = values
        self.rows_i.append(row_i)
        self.rows_f.append(row_f)

    def result(self):
        """The records as columns, in time order (stable: the loop's order within a time)."""
        rec_i = np.concatenate(self.rows_i + [np.zeros((0, N_RECORD_I), dtype=np.int64)])
        rec_f = np.concatenate(self.rows_f + [np.zeros((0, N_RECORD_F))])
        order = np.argsort(rec_f[:, R_T], kind="stable")
        rec_i, rec_f = rec_i[order], rec_f[order]
        return {"t": rec_f[:, R_T], "kind": rec_i[:, R_KIND], "sensor": rec_i[:, R_SENSOR], "other": rec_i[:, R_OTHER],
                "event": rec_i[:, R_EVENT], "cause": rec_i[:, R_CAUSE], "states": rec_i[:, R_STATES],
                "values": rec_f[:, 1:]}
