"""The linearised Kalman filter's steps (LKF, seed 4.1): the filter estimates the deviation
``dx = x - x_ref`` from a reference trajectory that it never corrects.

The replay loop keeps the whole estimate ``x = x_ref + dx`` (so that the update, the gate and
the outputs are the EKF's), and forms the deviation where it is needed: the prediction moves it
with ``Phi(x_ref)``, a measurement is predicted as ``h(x_ref) + H(x_ref) dx``. Angles of the
deviation are wrapped (SPEC 11.3).

The reference is a track of states at increasing times (a dead-reckoned pass or a previous
run's states table, :mod:`kalnav_cli.reference`), interpolated at any time: linearly, the
angles on the circle (``a + w wrap(b - a)``).
"""

import numpy as np

from kalnav_cli.core.angles import wrap_scalar
from kalnav_cli.core.ekf import propagate_covariance_called
from kalnav_cli.core.jit import jit
from kalnav_cli.core.state import N_STATES, PITCH, YAW


@jit
def linearised_work():
    """Scratch space of :func:`predict_linearised`, shape (3, 8): the reference at the start
    and at the end of a step, and the deviation."""
    return np.empty((3, N_STATES))


@jit
def reference_at(t, ref_t, ref_x, out):
    """The reference state at time ``t``, interpolated between its rows, into ``out``.

    Between rows ``k`` and ``k + 1``, with ``w = (t - t_k) / (t_k+1 - t_k)``::

        x_ref = x_k + w (x_k+1 - x_k)        (angles: wrap(a_k + w wrap(a_k+1 - a_k)))

    Outside the track the first or last interval is extended (the pipeline makes the track
    cover the log, :func:`kalnav_cli.reference.covering_track`).

    Parameters
    ----------
    t : float
        Time (s).
    ref_t : numpy.ndarray, shape (m,)
        Reference times (s), strictly increasing, m >= 2.
    ref_x : numpy.ndarray, shape (m, 8)
        Reference states (angles in [-pi, pi)).
    out : numpy.ndarray, shape (8,)
        Filled with the interpolated state.
    """
    k = np.searchsorted(ref_t, t, side="right") - 1
    k = min(max(k, 0), ref_t.shape[0] - 2)
    w = (t - ref_t[k]) / (ref_t[k + 1] - ref_t[k])
    for i in range(N_STATES):
        a = ref_x[k, i]
        b = ref_x[k + 1, i]
        if PITCH <= i <= YAW:
            out[i] = wrap_scalar(a + w * wrap_scalar(b - a))
        else:
            out[i] = a + w * (b - a)


@jit
def deviation(x, x_ref, dx):
    """``dx = x - x_ref`` into ``dx``, angle components wrapped."""
    for i in range(N_STATES):
        d = x[i] - x_ref[i]
        dx[i] = wrap_scalar(d) if PITCH <= i <= YAW else d


@jit
def predict_linearised(x, P, t, dt, q_body, work, transition, ref_t, ref_x, lin):
    """Predict the estimate ``x = x_ref + dx`` and P from ``t`` to ``t + dt`` about the
    reference, in place (seed 4.1)::

        Phi = I + F(x_ref(t)) dt ;  P- = Phi P Phi^T + Q(x_ref(t))
        dx- = Phi dx ;  x- = x_ref(t + dt) + dx-

    F is the system Jacobian or, with ``transition`` = ``TRANSITION_SEED``, the seed's
    uncoupled form (:func:`~kalnav_cli.core.ekf.propagate_covariance`); the deviation moves with
    the same Phi as P.

    Parameters
    ----------
    x : numpy.ndarray, shape (8,)
        Estimate at ``t``, replaced by the estimate at ``t + dt`` (angles wrapped).
    P : numpy.ndarray, shape (8, 8)
    t, dt : float
        Start time and step (s), dt > 0.
    q_body : numpy.ndarray, shape (8,)
    work : tuple
        :func:`~kalnav_cli.core.ekf.predict_work`.
    transition : int
    ref_t, ref_x : numpy.ndarray
        The reference track (:func:`reference_at`).
    lin : numpy.ndarray, shape (3, 8)
        :func:`linearised_work`, overwritten.
    """
    x_ref, x_next, dx = lin[0], lin[1], lin[2]
    reference_at(t, ref_t, ref_x, x_ref)
    reference_at(t + dt, ref_t, ref_x, x_next)
    deviation(x, x_ref, dx)
    propagate_covariance_called(x_ref, P, dt, q_body, work, transition)
    F = work[0]
    # x- = x_ref(t + dt) + (I + F dt) dx
    for i in range(N_STATES):
        moved = dx[i]
        for j in range(N_STATES):
            moved += dt * F[i, j] * dx[j]
        x[i] = x_next[i] + moved
    for i in range(PITCH, YAW + 1):
        x[i] = wrap_scalar(x[i])


@jit
def linearised_prediction(h_ref, H, x, x_ref, angle):
    """Predicted measurement of the linearised filter: ``h(x_ref) + H(x_ref) (x - x_ref)``
    (seed 4.2: the "predictive measurement" of the reference plus the deviation), with the
    angle components of the deviation wrapped, and the result wrapped when the measured
    quantity is an ``angle``.

    Parameters
    ----------
    h_ref : float
        ``h(x_ref)``.
    H : numpy.ndarray, shape (8,)
        Jacobian row at ``x_ref``.
    x, x_ref : numpy.ndarray, shape (8,)
        Estimate and reference at the reading's time.
    angle : bool
    """
    h = h_ref
    for k in range(N_STATES):
        if H[k] != 0.0:
            d = x[k] - x_ref[k]
            h += H[k] * (wrap_scalar(d) if PITCH <= k <= YAW else d)
    return wrap_scalar(h) if angle else h
