"""The zero-velocity pseudo-measurement (seed 16.1.2; SPEC 11.5).

While the vehicle is stopped the filter applies ``z = [v, wz] = [0, 0]`` with a small R and no
gate: a gated zup locks itself out (SPEC 11.4).
"""

import numpy as np

from kalnav_cli.core.ekf import sequential_update
from kalnav_cli.core.jit import jit_cold
from kalnav_cli.core.state import V, WZ


@jit_cold
def zero_velocity_update(x, P, var_v, var_wz, H_rows, ph_rows, innovations, r_vars, S_seq):
    """Apply ``v = 0`` and ``wz = 0`` as one ungated two-component reading, in place.

    Parameters
    ----------
    x : numpy.ndarray, shape (n,)
    P : numpy.ndarray, shape (n, n)
    var_v : float
        Variance of the zero-speed pseudo-measurement ((m/s)^2).
    var_wz : float
        Variance of the zero-rate pseudo-measurement ((rad/s)^2).
    H_rows, ph_rows : numpy.ndarray, shape (>= 2, n)
        Work buffers.
    innovations, r_vars, S_seq : numpy.ndarray, shape (>= 2,)
        Work buffers.
    """
    for i in range(H_rows.shape[1]):
        H_rows[0, i] = 0.0
        H_rows[1, i] = 0.0
    # nu = 0 - v,  H = e_v;  nu = 0 - wz,  H = e_wz
    H_rows[0, V] = 1.0
    H_rows[1, WZ] = 1.0
    innovations[0] = -x[V]
    innovations[1] = -x[WZ]
    r_vars[0] = var_v
    r_vars[1] = var_wz
    # two components, as an int64: with the literal 2 the steps it calls are compiled once more
    # each, for the type Literal[int](2)
    sequential_update(x, P, H_rows, innovations, r_vars, np.int64(2), ph_rows, S_seq)
