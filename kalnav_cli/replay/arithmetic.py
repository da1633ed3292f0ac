"""The replay loop's filter arithmetic alone: the benchmark's account of where the loop's time goes.

:func:`filter_arithmetic` runs the extended filter over a replay's events with the loop's own
prediction and update functions (:func:`~kalnav_cli.replay.engine.predict_to`,
:func:`~kalnav_cli.models.augment.measure_reading`, :func:`~kalnav_cli.core.ekf.project`,
:func:`~kalnav_cli.core.ekf.decorrelate`, :func:`~kalnav_cli.core.ekf.apply_components`) and
nothing else: no ledger, no state output rows, no failure check, zero-velocity votes, rate-gap
rule, pitch clamp or covariance check. Where none of those acts it ends in the loop's state and
covariance bit for bit (tests/test_arithmetic.py: the benchmark's workload without its one stop,
in the first 10 s, and with outputs at the ends only; with the bench's 100 Hz outputs the loop
ends 2e-10 m away after 180 s, as rounding puts some output times just before a reading's and
they split its span). So its time is the loop's arithmetic, and the rest of the loop's time is
its bookkeeping. ``part`` times the predictions or the updates alone, as the
reference C loop's kind mask does (``shared/bench/ekf.c``); the filter is then meaningless.

It is a measuring instrument for ``kalnav bench``, never used by a replay.
"""

import inspect
import math

import numpy as np

from kalnav_cli.core.angles import wrap_scalar
from kalnav_cli.core.ekf import apply_components, decorrelate, project
from kalnav_cli.core.jit import jit_loop
from kalnav_cli.models.augment import measure_reading
from kalnav_cli.models.dispatch import usable
from kalnav_cli.replay.engine import NEGLIGIBLE_SPAN_S, augmentation_arrays, loop_scratch, predict_to, run_filter

#: ``part`` of :func:`filter_arithmetic`: the whole filter, its predictions alone, its updates alone.
WHOLE, PREDICTIONS, UPDATES = 0, 1, 2


@jit_loop
def filter_arithmetic(event_t, event_sensor, event_z, event_sigma, event_skip, sensor_code, sensor_dim, sensor_params,
                      sensor_angle, sensor_gate, predict_step_s, q_body, transition, x, P, sensor_aug, blocks, scratch,
                      part):
    """Predict to each event and apply its reading, gated on its joint NIS, as the replay loop
    does, in place on ``x`` and ``P``; returns the number of spans predicted.

    The arguments are :func:`~kalnav_cli.replay.engine.replay_events`' of the same names;
    ``part`` is :data:`WHOLE`, :data:`PREDICTIONS` (no reading applied) or :data:`UPDATES` (no
    prediction). A reading skipped as a whole (``event_skip``), a missing component and a
    component its model cannot use (:func:`~kalnav_cli.models.dispatch.usable`) are left out.
    """
    work, H_rows, ph_rows, r_var, nu_seq, s_seq = scratch[0], scratch[2], scratch[3], scratch[8], scratch[9], scratch[10]
    t = event_t[0]
    spans = 0
    for e in range(event_t.shape[0]):
        t_e = event_t[e]
        if part != UPDATES and t_e - t >= NEGLIGIBLE_SPAN_S:
            t = predict_to(x, P, t, t_e, predict_step_s, q_body, work, False, transition, blocks)
            spans += 1
        if part == PREDICTIONS or event_skip[e] != 0:
            continue
        s = event_sensor[e]
        code = sensor_code[s]
        params = sensor_params[s]
        n_valid = np.int64(0)
        for c in range(sensor_dim[s]):
            z_c = event_z[e, c]
            if math.isnan(z_c) or not usable(code, x, params):
                continue
            H_c = H_rows[n_valid]
            # nu = z - h(x), wrapped for an angle; R; P H^T
            nu = z_c - measure_reading(code, c, x, params, sensor_aug, s, H_c)
            nu_seq[n_valid] = wrap_scalar(nu) if sensor_angle[s, c] else nu
            r_var[n_valid] = event_sigma[e, c] ** 2
            project(P, H_c, ph_rows[n_valid])
            n_valid += 1
        if n_valid == 0:
            continue
        nis = decorrelate(H_rows, ph_rows, nu_seq, r_var, s_seq, n_valid)
        if not math.isnan(nis) and nis <= sensor_gate[s, n_valid]:
            apply_components(x, P, ph_rows, nu_seq, s_seq, n_valid)
    return spans


def run_arithmetic(loop_arguments, part=WHOLE):
    """:func:`filter_arithmetic` over a prepared replay's events
    (:class:`~kalnav_cli.pipeline.PreparedReplay` ``loop_arguments``, which must be the extended
    filter's) from its initial state; returns ``(x, P, spans)``."""
    bound = inspect.signature(run_filter).bind(*loop_arguments)
    bound.apply_defaults()
    given = bound.arguments
    if given["reference"] is not None:
        raise ValueError("the filter arithmetic is the extended filter's; this replay is the linearised one")
    x = np.array(given["x0"], dtype=float)
    P = np.array(given["P0"], dtype=float)
    sensor_code = given["sensor_code"]
    sensor_aug, blocks = augmentation_arrays(given["augmentation"], sensor_code.shape[0], x.shape[0], None)
    spans = filter_arithmetic(
        given["event_t"], given["event_sensor"], given["event_z"], given["event_sigma"], given["event_skip"],
        sensor_code, given["sensor_dim"], given["sensor_params"], given["sensor_angle"], given["sensor_gate"],
        float(given["predict_step_s"]), np.asarray(given["q_body"], dtype=float), int(given["transition"]), x, P,
        sensor_aug, blocks, loop_scratch(x.shape[0]), part)
    return x, P, int(spans)
