"""The replay loop: the one place that owns time.

Events arrive already in the total order of :mod:`kalnav_cli.replay.events`. For each event the
filter predicts forward to its time stamp (in sub-steps no longer than the predict step, and
through every output time on the way, recording the state there), then applies the reading's
components as sequential scalar updates. A reading is gated as a whole on its joint NIS
``nu^T S^-1 nu`` against ``chi2_inv(p, m)`` (SPEC 11.4); the joint NIS is accumulated from the
sequential innovations, which is exact for linear models (SPEC 11.1).

Written as plain functions over NumPy arrays and floats, with no Python objects in the loop,
so that the whole loop can be compiled without a rewrite.
"""

import math

import numpy as np

from kalnav_cli.core.angles import wrap_scalar
from kalnav_cli.core.ekf import covariance_is_valid, innovation_variance, predict, scalar_update
from kalnav_cli.core.state import N_STATES
from kalnav_cli.models.dispatch import measure, usable
from kalnav_cli.replay import records

#: Events between two progress reports.
PROGRESS_EVERY = 20000


def predict_to(x, P, t, target, predict_step_s, q_body):
    """Predict from time ``t`` to ``target`` in equal sub-steps no longer than the predict step.

    Returns
    -------
    x, P : numpy.ndarray, shapes (8,), (8, 8)
        The state at ``target`` (unchanged when ``target <= t``: the filter only predicts forward).
    """
    span = target - t
    if span <= 0.0:
        return x, P
    n_steps = max(1, int(math.ceil(span / predict_step_s - 1e-9)))
    dt = span / n_steps
    for _ in range(n_steps):
        x, P = predict(x, P, dt, q_body)
    return x, P


def run_filter(
    event_t,
    event_sensor,
    event_z,
    event_sigma,
    event_skip,
    sensor_code,
    sensor_dim,
    sensor_params,
    sensor_angle,
    sensor_gate,
    x0,
    P0,
    predict_step_s,
    output_step_s,
    q_body,
    ledger_size,
    progress=None,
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
    ledger_size : int
        Number of ledger rows the events need (one per component; a reading with no component
        present takes one row per field of its type).

    Returns
    -------
    dict of numpy.ndarray
        ``state_t (k,)``, ``state_x (k, 8)``, ``state_P (k, 8, 8)`` at output times, then
        ``final_t``, ``final_x``, ``final_P`` after the last event, ledger columns
        ``ledger_event, ledger_component, ledger_predicted, ledger_innovation,
        ledger_innovation_sigma, ledger_nis, ledger_dof, ledger_gate, ledger_accepted,
        ledger_reason`` (each ``(ledger_size,)``), and ``status``/``status_event``
        (:data:`~kalnav_cli.replay.records.STATUS_OK` or the event where P became invalid).
    """
    n_events = event_t.shape[0]
    t0 = event_t[0]
    t_end = event_t[n_events - 1]
    n_out = int(math.floor((t_end - t0) / output_step_s + 1e-9)) + 1
    state_t = np.empty(n_out)
    state_x = np.empty((n_out, N_STATES))
    state_P = np.empty((n_out, N_STATES, N_STATES))

    led_event = np.empty(ledger_size, dtype=np.int64)
    led_comp = np.empty(ledger_size, dtype=np.int64)
    led_pred = np.full(ledger_size, np.nan)
    led_innov = np.full(ledger_size, np.nan)
    led_sigma = np.full(ledger_size, np.nan)
    led_nis = np.full(ledger_size, np.nan)
    led_dof = np.zeros(ledger_size, dtype=np.int64)
    led_gate = np.full(ledger_size, np.nan)
    led_accepted = np.zeros(ledger_size, dtype=np.bool_)
    led_reason = np.empty(ledger_size, dtype=np.int64)

    x = x0.copy()
    P = P0.copy()
    t = t0
    k_out = 0
    row = 0
    status = records.STATUS_OK
    status_event = -1
    comps = np.empty(3, dtype=np.int64)

    for e in range(n_events):
        if progress is not None and e % PROGRESS_EVERY == 0:
            progress(e / n_events)
        t_e = event_t[e]
        # Record every output time strictly before this event (ties go after the measurements).
        while k_out < n_out and t0 + k_out * output_step_s < t_e:
            t_out = t0 + k_out * output_step_s
            x, P = predict_to(x, P, t, t_out, predict_step_s, q_body)
            t = max(t, t_out)
            state_t[k_out] = t_out
            state_x[k_out] = x
            state_P[k_out] = P
            k_out += 1
        x, P = predict_to(x, P, t, t_e, predict_step_s, q_body)
        t = max(t, t_e)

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

        # Components that can be used; the rest get their reason now.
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
                # Marginal prior innovation and its sigma, for the ledger.
                h, H = measure(code, c, x, params)
                nu = z_c - h
                if sensor_angle[s, c]:
                    nu = wrap_scalar(nu)
                led_pred[row] = h
                led_innov[row] = nu
                led_sigma[row] = math.sqrt(max(innovation_variance(P, H, event_sigma[e, c] ** 2), 0.0))
                comps[n_valid] = c
                n_valid += 1
            row += 1
        if n_valid == 0:
            continue
        first_row = row - n_present

        # Sequential scalar updates on a working copy; the reading is kept or gated as a whole.
        x_w = x
        P_w = P
        nis = 0.0
        valid = True
        for i in range(n_valid):
            c = comps[i]
            h, H = measure(code, c, x_w, params)
            nu = event_z[e, c] - h
            if sensor_angle[s, c]:
                nu = wrap_scalar(nu)
            x_w, P_w, S = scalar_update(x_w, P_w, H, nu, event_sigma[e, c] ** 2)
            if not (S > 0.0 and math.isfinite(S) and math.isfinite(nu)):
                valid = False
                break
            # joint NIS = sum of sequential nu_i^2 / S_i
            nis += nu * nu / S
        gate = sensor_gate[s, n_valid]
        accepted = valid and nis <= gate
        if accepted:
            x = x_w
            P = P_w
            if not covariance_is_valid(P):
                status = records.STATUS_COVARIANCE_INVALID
                status_event = e
                break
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

    if status == records.STATUS_OK:
        while k_out < n_out:
            t_out = t0 + k_out * output_step_s
            x, P = predict_to(x, P, t, t_out, predict_step_s, q_body)
            t = max(t, t_out)
            state_t[k_out] = t_out
            state_x[k_out] = x
            state_P[k_out] = P
            k_out += 1

    return {
        "state_t": state_t[:k_out],
        "state_x": state_x[:k_out],
        "state_P": state_P[:k_out],
        "final_t": t,
        "final_x": x,
        "final_P": P,
        "ledger_event": led_event[:row],
        "ledger_component": led_comp[:row],
        "ledger_predicted": led_pred[:row],
        "ledger_innovation": led_innov[:row],
        "ledger_innovation_sigma": led_sigma[:row],
        "ledger_nis": led_nis[:row],
        "ledger_dof": led_dof[:row],
        "ledger_gate": led_gate[:row],
        "ledger_accepted": led_accepted[:row],
        "ledger_reason": led_reason[:row],
        "status": status,
        "status_event": status_event,
    }
