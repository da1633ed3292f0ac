"""Central-difference Jacobians for the tests (angle-aware for angular outputs)."""

import numpy as np

from kalnav_cli.core.angles import wrap


def central_jacobian(func, x, step=1e-6, angle_output=None):
    """Jacobian of ``func`` at ``x`` by central differences.

    Parameters
    ----------
    func : callable
        Maps shape (n,) to shape (m,).
    x : numpy.ndarray, shape (n,)
    step : float
        Perturbation of each component.
    angle_output : sequence of bool, optional
        True where an output is an angle; its difference is wrapped.

    Returns
    -------
    numpy.ndarray, shape (m, n)
    """
    x = np.asarray(x, dtype=float)
    columns = []
    for i in range(x.size):
        dx = np.zeros_like(x)
        dx[i] = step
        diff = np.asarray(func(x + dx)) - np.asarray(func(x - dx))
        if angle_output is not None:
            diff = np.where(angle_output, wrap(diff), diff)
        columns.append(diff / (2 * step))
    return np.array(columns).T
