"""Position fix in the nav frame with an antenna lever arm (seed 9.2 extended; SPEC 6.7, E17).

The antenna sits at body offset ``a = lever_arm_body_m``; the fix is the antenna position::

    h(x) = r + R_b2n a
    H    = [ I_3 | 0 | u_theta x (R_b2n a) | u_phi x (R_b2n a) | u_psi x (R_b2n a) | 0 ]

(columns x y z | v | pitch | roll | yaw | wz; SPEC 1.4 for the Euler axes). Each component
is one row. Per-axis constant sigmas.

Calibration (``bias_m`` b, nav frame): the fix reads ``h(x) + b``; a reading is corrected to
``z - b``.
"""

import numpy as np

from kalnav_cli.core.jit import jit
from kalnav_cli.core.rotation import attitude_trig, euler_axes_entries, rotation_entries
from kalnav_cli.core.state import PITCH, ROLL, X, YAW
from kalnav_cli.models.rows import clear_row

SIGMA_X, SIGMA_Y, SIGMA_Z, LEVER_X, LEVER_Y, LEVER_Z, BIAS_X, BIAS_Y, BIAS_Z = range(9)


def from_config(params, wheelbase_m):
    """Parameters from ``sigma_m`` (3), ``lever_arm_body_m`` (3) and ``bias_m`` (3; absent:
    zeros, no correction)."""
    bias_m = params.get("bias_m", (0.0, 0.0, 0.0))
    return np.array(list(params["sigma_m"]) + list(params["lever_arm_body_m"]) + list(bias_m), dtype=float)


def convert(values, params):
    """Nav-frame coordinates (m) are used as they are, shape (n, 3)."""
    return values


def correct(values, params):
    """Calibrated fix ``z - bias`` (m, nav frame), shape (n, 3)."""
    return values - params[BIAS_X:BIAS_Z + 1]


def noise_sigma(z, params, component):
    """Constant sigma of axis ``component`` (m), broadcast over ``z``."""
    return np.full(np.shape(z), params[SIGMA_X + component])


@jit
def _lever_arm_nav(trig, params):
    """``R_b2n a``: the lever arm in nav coordinates (m), a 3-tuple (the replay loop allocates
    no arrays), from :func:`~kalnav_cli.core.rotation.attitude_trig`."""
    r = rotation_entries(trig)
    a_x, a_y, a_z = params[LEVER_X], params[LEVER_Y], params[LEVER_Z]
    return (r[0] * a_x + r[1] * a_y + r[2] * a_z,
            r[3] * a_x + r[4] * a_y + r[5] * a_z,
            r[6] * a_x + r[7] * a_y + r[8] * a_z)


@jit
def _cross(u, w):
    """``u x w`` of two 3-tuples, a 3-tuple."""
    return (u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0])


@jit
def predict(x, params, component):
    """``h_i(x) = (r + R_b2n a)_i`` (m)."""
    return x[X + component] + _lever_arm_nav(attitude_trig(x[PITCH], x[ROLL], x[YAW]), params)[component]


@jit
def jacobian(x, params, component, H):
    """Row ``component`` of ``H`` above; fills ``H``, shape (8,)."""
    trig = attitude_trig(x[PITCH], x[ROLL], x[YAW])
    lever_nav = _lever_arm_nav(trig, params)
    cth, sth, _, _, cps, sps = trig
    u_theta, u_phi, u_psi = euler_axes_entries(cth, sth, cps, sps)
    clear_row(H)
    H[X + component] = 1.0
    H[PITCH] = _cross(u_theta, lever_nav)[component]
    H[ROLL] = _cross(u_phi, lever_nav)[component]
    H[YAW] = _cross(u_psi, lever_nav)[component]
