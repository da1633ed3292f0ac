"""EKF steps: prediction and the sequential scalar update in Joseph form (SPEC 2, 11.1-11.3).

Plain functions over NumPy arrays and floats, so the replay loop can be compiled as a whole.
"""

import math

import numpy as np

from kalnav_cli.core.angles import wrap_scalar
from kalnav_cli.core.kinematics import propagate_exact, system_jacobian
from kalnav_cli.core.process_noise import discrete_process_noise
from kalnav_cli.core.state import N_STATES, PITCH, ROLL, YAW


def predict(x: np.ndarray, P: np.ndarray, dt: float, q_body: np.ndarray):
    """Predict state and covariance over ``dt`` seconds.

    The state moves along the exact arc; the covariance uses ``Phi = I + F(x_k) dt`` and
    ``Q = Gamma diag(q dt) Gamma^T`` evaluated at the prior state (SPEC 2, 3.4, 5).

    Parameters
    ----------
    x : numpy.ndarray, shape (8,)
    P : numpy.ndarray, shape (8, 8)
    dt : float
        Step (s), > 0.
    q_body : numpy.ndarray, shape (8,)
        Body-frame noise spectral densities (:func:`~kalnav_cli.core.process_noise.body_noise_density`).

    Returns
    -------
    x_pred : numpy.ndarray, shape (8,)
    P_pred : numpy.ndarray, shape (8, 8)
    """
    # Phi = I + F dt
    Phi = np.eye(N_STATES) + system_jacobian(x) * dt
    Q = discrete_process_noise(x, q_body, dt)
    x_pred = propagate_exact(x, dt)
    # P- = Phi P Phi^T + Q
    P_pred = Phi @ P @ Phi.T + Q
    return x_pred, 0.5 * (P_pred + P_pred.T)


def innovation_variance(P: np.ndarray, H: np.ndarray, r_var: float) -> float:
    """Scalar innovation variance ``S = H P H^T + R`` for a row ``H`` of shape (8,)."""
    return float(H @ (P @ H)) + r_var


def scalar_update(x: np.ndarray, P: np.ndarray, H: np.ndarray, innovation: float, r_var: float):
    """Apply one scalar measurement in Joseph form (SPEC 2, 11.2).

    Parameters
    ----------
    x : numpy.ndarray, shape (8,)
        Prior state.
    P : numpy.ndarray, shape (8, 8)
        Prior covariance.
    H : numpy.ndarray, shape (8,)
        Measurement Jacobian row at ``x``.
    innovation : float
        ``z - h(x)``, already wrapped for angular measurements.
    r_var : float
        Measurement variance R (> 0).

    Returns
    -------
    x_post : numpy.ndarray, shape (8,)
        Posterior state with pitch, roll and yaw wrapped.
    P_post : numpy.ndarray, shape (8, 8)
        Posterior covariance, exactly symmetric.
    S : float
        Innovation variance used.
    """
    PHt = P @ H
    # S = H P H^T + R
    S = float(H @ PHt) + r_var
    # K = P H^T / S
    K = PHt / S
    x_post = x + K * innovation
    x_post[PITCH] = wrap_scalar(x_post[PITCH])
    x_post[ROLL] = wrap_scalar(x_post[ROLL])
    x_post[YAW] = wrap_scalar(x_post[YAW])
    # P+ = (I - K H) P (I - K H)^T + K R K^T
    A = np.eye(N_STATES) - np.outer(K, H)
    P_post = A @ P @ A.T + r_var * np.outer(K, K)
    return x_post, 0.5 * (P_post + P_post.T), S


def covariance_is_valid(P: np.ndarray) -> bool:
    """True when every entry of P is finite and its diagonal is positive or zero."""
    for i in range(N_STATES):
        if not P[i, i] >= 0.0:
            return False
    for i in range(N_STATES):
        for j in range(N_STATES):
            if not math.isfinite(P[i, j]):
                return False
    return True
