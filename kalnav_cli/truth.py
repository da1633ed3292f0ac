"""Scoring a state track against ground truth: errors, NEES, horizontal error.

Works on table columns (dicts or DataFrames of 1-D arrays) as written by ``kalnav replay``
(states, covariance) and ``kalnav simulate`` (truth); numpy only.
"""

import numpy as np

from kalnav_cli.core.angles import wrap
from kalnav_cli.core.state import IS_ANGLE, N_STATES, STATE_NAMES, UPPER_TRIANGLE, covariance_column


def truth_at(truth, t):
    """Truth states interpolated to times ``t``, shape (len(t), 8).

    Angles are unwrapped before interpolation, so no false +-pi jumps appear between samples.
    """
    t_truth = np.asarray(truth["t"], dtype=float)
    out = np.empty((len(t), N_STATES))
    for i, name in enumerate(STATE_NAMES):
        column = np.asarray(truth[name], dtype=float)
        if IS_ANGLE[i]:
            column = np.unwrap(column)
        out[:, i] = np.interp(t, t_truth, column)
    return out


def state_errors(states, truth):
    """Estimate minus truth at the state times, shape (n, 8); angle errors wrapped."""
    t = np.asarray(states["t"], dtype=float)
    estimate = np.column_stack([np.asarray(states[name], dtype=float) for name in STATE_NAMES])
    err = estimate - truth_at(truth, t)
    err[:, IS_ANGLE] = wrap(err[:, IS_ANGLE])
    return err


def covariance_matrices(covariance):
    """Full P at each row of a covariance table, shape (n, 8, 8)."""
    n = len(covariance["t"])
    P = np.empty((n, N_STATES, N_STATES))
    for i, j in UPPER_TRIANGLE:
        P[:, i, j] = P[:, j, i] = np.asarray(covariance[covariance_column(i, j)], dtype=float)
    return P


def nees(errors, P):
    """Normalised estimation error squared ``e^T P^-1 e`` per row, shape (n,); NaN where P is
    not positive definite (a state known exactly, as x, y, z at the start with
    ``filter.init = "relative"``), where it is undefined."""
    result = np.full(len(errors), np.nan)
    definite = np.linalg.eigvalsh(P)[:, 0] > 0.0
    e = errors[definite]
    result[definite] = np.einsum("ki,ki->k", e, np.linalg.solve(P[definite], e[:, :, None])[:, :, 0])
    return result


def horizontal_error(errors):
    """Horizontal position error ``hypot(e_x, e_y)`` (m), shape (n,)."""
    return np.hypot(errors[:, 0], errors[:, 1])
