"""The replay loop: the one place that owns time.

Events arrive already in the total order of :mod:`kalnav_cli.replay.events`. For each event the
filter predicts forward to its time stamp (in sub-steps no longer than the predict step, and
through every output time on the way, recording the state there), then applies the reading's
components as sequential scalar updates. A reading is gated as a whole on its joint NIS
``nu^T S^-1 nu`` against ``chi2_inv(p, m)`` (SPEC 11.4); the joint NIS is accumulated from the
sequential innovations, which is exact for linear models (SPEC 11.1).

The loop is compiled as a whole (:mod:`kalnav_cli.core.jit`): :func:`replay_events` works on a
chunk of events with the filter's state carried between chunks. :func:`run_filter` hands each
chunk's state rows and ledger rows to a sink as they are made (so a long log's outputs can be
streamed to disk), and reports progress between chunks.
"""

import math

import numpy as np

from kalnav_cli.core.angles import wrap_scalar
from kalnav_cli.core.ekf import apply_update, covariance_is_valid, predict, predict_work, project, scalar_update
from kalnav_cli.core.jit import jit
from kalnav_cli.core.state import N_STATES
from kalnav_cli.models.dispatch import measure, usable
from kalnav_cli.replay import records

#: Spans shorter than this are not propagated (1 ns: readings that fall on an output time but
#: for floating-point rounding of ``t0 + k * step``); the clock still moves to the target.
NEGLIGIBLE_SPAN_S = 1e-9

#: Events per compiled call (progress is reported between calls).
CHUNK_EVENTS = 50_000

# Slots of the integer carry vector: next output row and ledger row (run-wide), the first of
# each held in the current chunk's buffers, the status and the event of a failure.
_K_OUT, _ROW, _K_BASE, _ROW_BASE, _STATUS, _STATUS_EVENT = range(6)

#: Number of covariance entries recorded per output row (the upper triangle of P, row-major).
N_COVARIANCE = N_STATES * (N_STATES + 1) // 2


@jit
def predict_to(x, P, t, target, predict_step_s, q_body, work):
    """Predict in place from time ``t`` to ``target`` in equal sub-steps no longer than the
    predict step; returns the new time (``t`` when ``target <= t``: only forward).
    ``work`` is the scratch space of :func:`~kalnav_cli.core.ekf.predict`."""
    span = target - t
    if span <= 0.0:
        return t
    if span < NEGLIGIBLE_SPAN_S:
        return target  # time stamps equal but for rounding (a reading on an output time)
    n_steps = max(1, int(math.ceil(span / predict_step_s - 1e-9)))
    dt = span / n_steps
    for _ in range(n_steps):
        predict(x, P, dt, q_body, work)
    return target


@jit
def record_outputs_until(t_limit, inclusive, x, P, clock, carry, t0, output_step_s, predict_step_s, q_body, work,
                         state_t, state_x, state_P):
    """Predict through and record every output time before ``t_limit`` (or at it, if inclusive).

    Rows go into the chunk's buffers at ``k - carry[_K_BASE]``; ``state_P`` gets the upper
    triangle of P (:data:`N_COVARIANCE` entries, row-major, the order of
    :data:`~kalnav_cli.core.state.UPPER_TRIANGLE`). Stops when the buffers are full.
    """
    k = carry[_K_OUT]
    base = carry[_K_BASE]
    while k - base < state_t.shape[0]:
        t_out = t0 + k * output_step_s
        if t_out > t_limit or (t_out == t_limit and not inclusive):
            break
        clock[0] = predict_to(x, P, clock[0], t_out, predict_step_s, q_body, work)
        r = k - base
        state_t[r] = t_out
        m = 0
        for i in range(N_STATES):
            state_x[r, i] = x[i]
            for j in range(i, N_STATES):
                state_P[r, m] = P[i, j]
                m += 1
        k += 1
    carry[_K_OUT] = k


@jit
def replay_events(
    begin, end,
    event_t, event_sensor, event_z, event_sigma, event_skip,
    sensor_code, sensor_dim, sensor_params, sensor_angle, sensor_gate,
    predict_step_s, output_step_s, q_body,
    x, P, clock, carry,
    state_t, state_x, state_P,
    led_event, led_comp, led_pred, led_innov, led_sigma, led_nis, led_dof, led_gate, led_accepted, led_reason,
):
    """Replay events ``begin:end``; the filter state is carried in ``x``, ``P``, ``clock`` and ``carry``.

    ``clock = [t, t0]`` (current filter time, first event time); ``carry`` holds the next
    output and ledger rows, the first of each in this chunk's buffers, the status and the event
    of a failure. The chunk's output and ledger buffers are filled in place; see
    :func:`run_filter` for their meaning.
    """
    t0 = clock[1]
    work = predict_work()
    H = np.empty(N_STATES)
    ph = np.empty(N_STATES)
    x_w = np.empty(N_STATES)
    P_w = np.empty((N_STATES, N_STATES))
    comps = np.empty(3, dtype=np.int64)
    nu_prior = np.empty(3)
    s_prior = np.empty(3)
    row = carry[_ROW] - carry[_ROW_BASE]  # into this chunk's ledger buffers
    for e in range(begin, end):
        t_e = event_t[e]
        # Every output time strictly before this event (ties are recorded after the readings).
        # (checked here first: a call with this many arrays costs more than the check)
        if carry[_K_OUT] - carry[_K_BASE] < state_t.shape[0] and t0 + carry[_K_OUT] * output_step_s < t_e:
            record_outputs_until(t_e, False, x, P, clock, carry, t0, output_step_s, predict_step_s, q_body, work,
                                 state_t, state_x, state_P)
        if t_e - clock[0] >= NEGLIGIBLE_SPAN_S:
            clock[0] = predict_to(x, P, clock[0], t_e, predict_step_s, q_body, work)
        else:
            clock[0] = max(clock[0], t_e)

        s = event_sensor[e]
        code = sensor_code[s]
        dim = sensor_dim[s]
        params = sensor_params[s]

        n_present = 0
        for c in range(dim):
            if not math.isnan(event_z[e, c]):
                n_present += 1
        if n_present == 0:
            for c in range(dim):
                led_event[row] = e
                led_comp[row] = c
                led_reason[row] = records.MISSING
                row += 1
            continue

        # Components that can be used; the rest get their reason now. The ledger shows the
        # marginal prior innovation of each component and its sigma.
        first_row = row
        n_valid = 0
        for c in range(dim):
            z_c = event_z[e, c]
            if math.isnan(z_c):
                continue
            reason = event_skip[e]
            if reason == 0 and not (math.isfinite(z_c) and math.isfinite(event_sigma[e, c])):
                reason = records.NOT_FINITE
            if reason == 0 and not usable(code, x, params):
                reason = records.LOW_SPEED
            led_event[row] = e
            led_comp[row] = c
            led_reason[row] = reason
            if reason == 0:
                h = measure(code, c, x, params, H)
                nu = z_c - h
                if sensor_angle[s, c]:
                    nu = wrap_scalar(nu)
                s_c = project(P, H, ph) + event_sigma[e, c] ** 2
                led_pred[row] = h
                led_innov[row] = nu
                led_sigma[row] = math.sqrt(max(s_c, 0.0))
                comps[n_valid] = c
                nu_prior[n_valid] = nu
                s_prior[n_valid] = s_c
                n_valid += 1
            row += 1
        if n_valid == 0:
            continue

        nis = 0.0
        valid = True
        if n_valid == 1:
            # One component: its prior innovation is the sequential one, so the reading is gated
            # before it is applied, with the P H^T already formed (``ph``, for the last measure).
            nu = nu_prior[0]
            S = s_prior[0]
            valid = S > 0.0 and math.isfinite(S) and math.isfinite(nu)
            nis = nu * nu / S if valid else np.nan
            accepted = valid and nis <= sensor_gate[s, 1]
            if accepted:
                apply_update(x, P, ph, nu, S)
        else:
            # Sequential scalar updates on a working copy; the reading is kept or gated as a whole.
            x_w[:] = x
            P_w[:] = P
            for i in range(n_valid):
                c = comps[i]
                h = measure(code, c, x_w, params, H)
                nu = event_z[e, c] - h
                if sensor_angle[s, c]:
                    nu = wrap_scalar(nu)
                S = scalar_update(x_w, P_w, H, nu, event_sigma[e, c] ** 2, ph)
                if not (S > 0.0 and math.isfinite(S) and math.isfinite(nu)):
                    valid = False
                    break
                # joint NIS = sum of sequential nu_i^2 / S_i
                nis += nu * nu / S
            accepted = valid and nis <= sensor_gate[s, n_valid]
            if accepted:
                x[:] = x_w
                P[:] = P_w
        gate = sensor_gate[s, n_valid]
        for r in range(first_row, row):
            if led_reason[r] != 0:
                continue
            led_nis[r] = nis if valid else np.nan
            led_dof[r] = n_valid
            led_gate[r] = gate
            led_accepted[r] = accepted
            if not valid:
                led_reason[r] = records.INVALID
            elif not accepted:
                led_reason[r] = records.GATED
        if accepted and not covariance_is_valid(P):
            carry[_STATUS] = records.STATUS_COVARIANCE_INVALID
            carry[_STATUS_EVENT] = e
            break
    carry[_ROW] = row + carry[_ROW_BASE]


def run_filter(
    event_t, event_sensor, event_z, event_sigma, event_skip,
    sensor_code, sensor_dim, sensor_params, sensor_angle, sensor_gate,
    x0, P0, predict_step_s, output_step_s, q_body, event_rows, progress=None, sink=None,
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
    x0 : numpy.ndarray, shape (8,)
        Initial state at ``event_t[0]``.
    P0 : numpy.ndarray, shape (8, 8)
        Initial covariance.
    predict_step_s, output_step_s : float
        Longest predict sub-step, and spacing of state output rows (s).
    q_body : numpy.ndarray, shape (8,)
        Process-noise spectral densities (:mod:`~kalnav_cli.core.process_noise`).
    event_rows : numpy.ndarray of int, shape (n,)
        Ledger rows of each event (one per component present; a reading with no component
        present takes one row per field of its type): :func:`ledger_rows`.
    progress : callable, optional
        Called with the fraction of events done, between chunks of :data:`CHUNK_EVENTS`.
    sink : callable, optional
        Called after each chunk as ``sink(states, ledger)`` with that chunk's new rows:
        ``states`` = ``{"t": (k,), "x": (k, 8), "P": (k, 36)}`` (P's upper triangle,
        :data:`~kalnav_cli.core.state.UPPER_TRIANGLE` order) and ``ledger`` = the ledger
        columns below, each ``(m,)``. The arrays are reused for the next chunk: copy what is
        kept. Without a sink the rows are gathered and returned.

    Returns
    -------
    dict
        ``final_t``, ``final_x``, ``final_P`` after the last event and ``status``/
        ``status_event`` (:data:`~kalnav_cli.replay.records.STATUS_OK` or the event where P
        became invalid); without a sink also ``state_t (k,)``, ``state_x (k, 8)``,
        ``state_P (k, 36)`` at the output times and the ledger columns ``ledger_event,
        ledger_component, ledger_predicted, ledger_innovation, ledger_innovation_sigma,
        ledger_nis, ledger_dof, ledger_gate, ledger_accepted, ledger_reason``.
    """
    n_events = event_t.shape[0]
    t0 = float(event_t[0])
    t_end = float(event_t[-1])
    n_out = int(math.floor((t_end - t0) / output_step_s + 1e-9)) + 1
    gathered = _Gatherer() if sink is None else None
    sink = gathered if sink is None else sink
    x = np.array(x0, dtype=float)
    P = np.array(P0, dtype=float)
    clock = np.array([t0, t0])
    carry = np.zeros(6, dtype=np.int64)
    carry[_STATUS], carry[_STATUS_EVENT] = records.STATUS_OK, -1
    q_body = np.asarray(q_body, dtype=float)
    row_end = np.cumsum(event_rows)
    buffers = _ChunkBuffers()
    for begin in range(0, n_events, CHUNK_EVENTS):
        end = min(begin + CHUNK_EVENTS, n_events)
        if progress is not None:
            progress(begin / n_events)
        out_rows = _outputs_before(float(event_t[end - 1]), int(carry[_K_OUT]), n_out, t0, output_step_s)
        states, ledger = buffers.get(out_rows, int(row_end[end - 1] - carry[_ROW]))
        carry[_K_BASE], carry[_ROW_BASE] = carry[_K_OUT], carry[_ROW]
        replay_events(
            begin, end,
            event_t, event_sensor, event_z, event_sigma, event_skip,
            sensor_code, sensor_dim, sensor_params, sensor_angle, sensor_gate,
            predict_step_s, output_step_s, q_body,
            x, P, clock, carry, states["t"], states["x"], states["P"], *ledger.values(),
        )
        _hand_over(sink, states, ledger, carry)
        if carry[_STATUS] != records.STATUS_OK:
            break
    else:
        states, ledger = buffers.get(n_out - carry[_K_OUT], 0)
        carry[_K_BASE], carry[_ROW_BASE] = carry[_K_OUT], carry[_ROW]
        record_outputs_until(t_end, True, x, P, clock, carry, t0, output_step_s, predict_step_s, q_body,
                             predict_work(), states["t"], states["x"], states["P"])
        _hand_over(sink, states, ledger, carry)
    out = gathered.result() if gathered is not None else {}
    out.update(final_t=float(clock[0]), final_x=x, final_P=P, status=int(carry[_STATUS]),
               status_event=int(carry[_STATUS_EVENT]))
    return out


def _outputs_before(t_last, k_out, n_out, t0, output_step_s):
    """Number of output rows from ``k_out`` whose time is before ``t_last``: the rows a chunk
    ending with an event at ``t_last`` records (the loop's own test, ``t0 + k step < t``)."""
    k_last = min(n_out, k_out + max(0, int((t_last - t0) / output_step_s) - k_out) + 3)
    k = np.arange(k_out, k_last)
    return int(np.sum(t0 + k * output_step_s < t_last))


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


#: The ledger columns and their fill value before the loop writes a row (dtype from the value).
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

    def __init__(self):
        self.states = {"t": np.empty(0), "x": np.empty((0, N_STATES)), "P": np.empty((0, N_COVARIANCE))}
        self.ledger = {name: np.empty(0, dtype=np.asarray(fill).dtype) for name, fill in LEDGER_COLUMNS.items()}

    def get(self, n_states, n_ledger):
        if self.states["t"].shape[0] < n_states:
            self.states = {"t": np.empty(n_states), "x": np.empty((n_states, N_STATES)),
                           "P": np.empty((n_states, N_COVARIANCE))}
        if self.ledger["ledger_event"].shape[0] < n_ledger:
            self.ledger = {name: np.empty(n_ledger, dtype=column.dtype) for name, column in self.ledger.items()}
        states = {name: column[:n_states] for name, column in self.states.items()}
        ledger = {name: column[:n_ledger] for name, column in self.ledger.items()}
        for name, column in ledger.items():
            column.fill(LEDGER_COLUMNS[name])
        return states, ledger


def _hand_over(sink, states, ledger, carry):
    """Give the sink the rows the chunk filled (the buffers hold the chunk's rows from the start)."""
    k = int(carry[_K_OUT] - carry[_K_BASE])
    m = int(carry[_ROW] - carry[_ROW_BASE])
    sink({name: column[:k] for name, column in states.items()}, {name: column[:m] for name, column in ledger.items()})


class _Gatherer:
    """The default sink: copies every chunk's rows and joins them at the end."""

    def __init__(self):
        self.states, self.ledger = [], []

    def __call__(self, states, ledger):
        self.states.append({name: column.copy() for name, column in states.items()})
        self.ledger.append({name: column.copy() for name, column in ledger.items()})

    def result(self):
        out = {f"state_{name}": np.concatenate([chunk[name] for chunk in self.states]) for name in ("t", "x", "P")}
        out.update({name: np.concatenate([chunk[name] for chunk in self.ledger]) for name in LEDGER_COLUMNS})
        return out
