"""The ledger statistics' sums: one compiled pass over a chunk of ledger rows
(:class:`~kalnav_cli.ledger_stats.LedgerStats` holds them and says what they are).

One pass instead of about forty NumPy operations a chunk: the 1-hour bench replay's statistics
took 0.17-0.22 s of the replay's main thread as NumPy, 0.028 s compiled (CPU time, best of 7,
alternating runs). The sums run row by row, in ledger order.
"""

import math

from kalnav_cli.core.jit import jit_cold
from kalnav_cli.replay import records


@jit_cold
def accumulate_ledger(
    sensor, field, reason, accepted, innovation, sigma, nis, gate, dof, first_of_reading, t, row0, never,
    by_reason, field_first_row, n_accepted, innovation_sum, innovation_sq_sum, sigma_sum,
    readings_accepted, nis_sum, dof_sum, gate_met, gate_sq_sum, gate_sigma_sum, gate_min,
    first_t, last_t, gap_s, gap_from_t, gap_to_t,
):
    """Add ledger rows to the statistics, in place; 0, or ``1 + s`` when sensor ``s``'s times
    go backwards (the rows after it are then not added).

    Parameters
    ----------
    sensor, field, reason : numpy.ndarray of int64, shape (m,)
        Each row's sensor index, field index and reason code (:mod:`~kalnav_cli.replay.records`).
    accepted, first_of_reading : numpy.ndarray of bool, shape (m,)
    innovation, sigma, nis, gate, t : numpy.ndarray of float, shape (m,)
        Innovation (SI units, rad), innovation sigma, the reading's NIS and gate, time (s).
    dof : numpy.ndarray of int64, shape (m,)
    row0 : int
        Ledger row number of the first row.
    never : int
        ``field_first_row``'s value for a field not seen yet.
    by_reason : numpy.ndarray of int64, shape (n_sensors, n_reasons)
        Components by sensor and reason.
    field_first_row, n_accepted, gate_met : numpy.ndarray of int64, shape (n_sensors, n_fields)
        Row where the field first appears; accepted components; components that met a finite
        gate (accepted or gated).
    innovation_sum, innovation_sq_sum, sigma_sum : numpy.ndarray, shape (n_sensors, n_fields)
        Over the accepted components.
    gate_sq_sum, gate_sigma_sum : numpy.ndarray, shape (n_sensors, n_fields)
        Squared innovations and sigmas over the components that met a finite gate.
    readings_accepted, dof_sum : numpy.ndarray of int64, shape (n_sensors,)
        The accepted readings (their first components), and their dof summed.
    nis_sum, gate_min : numpy.ndarray, shape (n_sensors,)
        Their NIS summed; the smallest finite gate met (inf: none).
    first_t, last_t, gap_s, gap_from_t, gap_to_t : numpy.ndarray, shape (n_sensors,)
        Over the components but ``missing``: first and last time, the longest gap between two
        and its ends (the first of equal gaps; NaN times: none yet).
    """
    for i in range(sensor.shape[0]):
        s, f, r = sensor[i], field[i], reason[i]
        by_reason[s, r] += 1
        if field_first_row[s, f] == never:
            field_first_row[s, f] = row0 + i
        nu = innovation[i]
        if accepted[i]:
            n_accepted[s, f] += 1
            innovation_sum[s, f] += nu
            innovation_sq_sum[s, f] += nu * nu
            sigma_sum[s, f] += sigma[i]
            # one NIS per reading: the ledger repeats it on each of the reading's components
            if first_of_reading[i]:
                readings_accepted[s] += 1
                dof_sum[s] += dof[i]
                nis_sum[s] += nis[i]
        if (r == records.ACCEPTED or r == records.GATED) and math.isfinite(gate[i]):
            gate_met[s, f] += 1
            gate_sq_sum[s, f] += nu * nu
            gate_sigma_sum[s, f] += sigma[i]
            gate_min[s] = min(gate_min[s], gate[i])
        if r != records.MISSING:
            if math.isnan(first_t[s]):
                first_t[s] = t[i]
            else:
                if t[i] < last_t[s]:
                    return 1 + s
                gap = t[i] - last_t[s]
                # strictly longer: the first of equal gaps is kept
                if gap > gap_s[s]:
                    gap_s[s], gap_from_t[s], gap_to_t[s] = gap, last_t[s], t[i]
            last_t[s] = t[i]
    return 0
