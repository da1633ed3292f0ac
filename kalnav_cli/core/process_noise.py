"""Process noise: Kelly's per-step body-frame sigmas read as spectral densities (seed 8.2; SPEC 5).

Kelly specifies the noise as standard deviations per step of a fixed cycle ``T`` (Taylor
remainders of the constant-velocity assumption). kalnav predicts to every time stamp of an
asynchronous log, so per-step variances would vanish as steps shrink. Instead the sigmas at the
nominal step ``T`` define white-noise spectral densities ``q = sigma(T)^2 / T`` (SPEC 5 notes),
integrated over the actual step: ``Q_body(dt) = diag(q) dt``. The filter's tuning is then the
same however finely time is sliced.

Body noise vector order (8): position along body x, y, z; forward speed; rotation about body
x, y, z; yaw acceleration (``wz``).
"""

import numpy as np

from kalnav_cli.core.jit import jit
from kalnav_cli.core.rotation import euler_rate_matrix, rotation_nav_body
from kalnav_cli.core.state import N_STATES, PITCH, ROLL, V, WZ, X, YAW


def body_noise_density(a_max_mps2, a_weights, omega_max_radps, omega_weights, tau_s, step_s):
    """Spectral densities of the body-frame process noise (SPEC 5).

    Per-step sigmas at the nominal step T (``step_s``)::

        sigma_pos_i  = w_lin[i] * a_max * T^2 / 2        (body x, y, z)
        sigma_v      = w_lin[1] * a_max * T
        sigma_rot_i  = w_ang[i] * omega_max * T          (about body x, y, z)
        sigma_wz     = alpha_max * T,   alpha_max = w_ang[2] * omega_max / tau

    Parameters
    ----------
    a_max_mps2 : float
        Bound on linear acceleration (m/s^2).
    a_weights : sequence of 3 float
        Body x, y, z weights of ``a_max``.
    omega_max_radps : float
        Bound on angular rate (rad/s).
    omega_weights : sequence of 3 float
        Weights about body x, y, z.
    tau_s : float
        Time to go from zero to maximum angular rate (s).
    step_s : float
        Nominal predict step T (s) at which the sigmas are specified.

    Returns
    -------
    numpy.ndarray, shape (8,)
        ``q = sigma(T)^2 / T`` in (unit^2 / s) of each body noise component.
    """
    T = step_s
    w_lin = np.asarray(a_weights, dtype=float)
    w_ang = np.asarray(omega_weights, dtype=float)
    alpha_max = w_ang[2] * omega_max_radps / tau_s
    sigma = np.zeros(N_STATES)
    sigma[0:3] = w_lin * a_max_mps2 * T * T / 2.0
    sigma[3] = w_lin[1] * a_max_mps2 * T
    sigma[4:7] = w_ang * omega_max_radps * T
    # q = sigma^2 / T
    q = sigma * sigma / T
    q[7] = yaw_acceleration_density(alpha_max, T)
    return q


def yaw_acceleration_density(alpha_max_radps2, step_s):
    """Spectral density of the yaw-acceleration noise for a bound ``alpha_max`` (rad/s^2) whose
    per-step sigma is specified at the nominal step T (``step_s``, s), as in
    :func:`body_noise_density`: ``q = (alpha_max T)^2 / T`` (rad^2/s^3)."""
    sigma = alpha_max_radps2 * step_s
    return sigma * sigma / step_s


@jit
def noise_input_matrix(x):
    """Gamma(x) = blockdiag(R_b2n, 1, Omega(pitch, roll), 1), shape (8, 8) (seed 8.2.1; SPEC 5)."""
    G = np.zeros((N_STATES, N_STATES))
    G[X:X + 3, X:X + 3] = rotation_nav_body(x[PITCH], x[ROLL], x[YAW])
    G[V, V] = 1.0
    G[PITCH:PITCH + 3, PITCH:PITCH + 3] = euler_rate_matrix(x[PITCH], x[ROLL])
    G[WZ, WZ] = 1.0
    return G


@jit
def add_process_noise(P, R_nav_body, Omega, q_body, dt):
    """``P += Gamma diag(q dt) Gamma^T`` in place, block by block (Gamma is block-diagonal).

    Parameters
    ----------
    P : numpy.ndarray, shape (8, 8)
        Covariance, updated in place (stays exactly symmetric).
    R_nav_body, Omega : numpy.ndarray, shape (3, 3)
        The position and attitude blocks of Gamma at the prior state (:func:`noise_input_matrix`).
    q_body : numpy.ndarray, shape (8,)
        Spectral densities (:func:`body_noise_density`).
    dt : float
        Step (s).
    """
    for i in range(3):
        for j in range(i, 3):
            q_pos = 0.0
            q_att = 0.0
            for k in range(3):
                q_pos += R_nav_body[i, k] * R_nav_body[j, k] * q_body[X + k]
                q_att += Omega[i, k] * Omega[j, k] * q_body[PITCH + k]
            P[X + i, X + j] += q_pos * dt
            P[PITCH + i, PITCH + j] += q_att * dt
            if j != i:
                P[X + j, X + i] += q_pos * dt
                P[PITCH + j, PITCH + i] += q_att * dt
    P[V, V] += q_body[V] * dt
    P[WZ, WZ] += q_body[WZ] * dt


@jit
def discrete_process_noise(x, q_body, dt):
    """Process noise covariance over a step, ``Q = Gamma(x) diag(q dt) Gamma(x)^T``, shape (8, 8)."""
    Q = np.zeros((N_STATES, N_STATES))
    add_process_noise(Q, rotation_nav_body(x[PITCH], x[ROLL], x[YAW]), euler_rate_matrix(x[PITCH], x[ROLL]), q_body, dt)
    return Q
