"""EKF steps: prediction and the sequential scalar update (SPEC 2, 11.1-11.3).

Plain in-place functions over NumPy arrays and floats, compiled with the replay loop. Products
with F and H skip their zero entries: F has 16 non-zeros of 64, a measurement row one to four.
"""

import math

import numpy as np

from kalnav_cli.core.angles import wrap_scalar
from kalnav_cli.core.jit import jit
from kalnav_cli.core.kinematics import propagate_exact, system_jacobian
from kalnav_cli.core.process_noise import add_process_noise
from kalnav_cli.core.state import N_STATES, PITCH, ROLL, YAW


@jit
def _sparse_product(A, M, out):
    """``out = A @ M`` for (8, 8) arrays, skipping the zero entries of ``A``."""
    for i in range(N_STATES):
        for c in range(N_STATES):
            out[i, c] = 0.0
        for k in range(N_STATES):
            a = A[i, k]
            if a != 0.0:
                for c in range(N_STATES):
                    out[i, c] += a * M[k, c]


#: Shape of the work buffer of :func:`predict`: F, F P and F P F^T.
PREDICT_WORK_SHAPE = (3, N_STATES, N_STATES)


@jit
def predict(x, P, dt, q_body, work):
    """Predict state and covariance over ``dt`` seconds, in place.

    The state moves along the exact arc; the covariance is propagated with
    ``Phi = I + F(x_k) dt`` and gets ``Q = Gamma diag(q dt) Gamma^T`` at the prior state
    (SPEC 2, 3.4, 5)::

        P- = Phi P Phi^T + Q = P + dt (F P + (F P)^T) + dt^2 F P F^T + Q

    Parameters
    ----------
    x : numpy.ndarray, shape (8,)
        State, replaced by the predicted state.
    P : numpy.ndarray, shape (8, 8)
        Symmetric covariance, replaced by the predicted covariance (exactly symmetric).
    dt : float
        Step (s), > 0.
    q_body : numpy.ndarray, shape (8,)
        Body-frame noise spectral densities (:func:`~kalnav_cli.core.process_noise.body_noise_density`).
    work : numpy.ndarray, shape PREDICT_WORK_SHAPE
        Scratch space, overwritten.
    """
    F, FP, FPFt = work[0], work[1], work[2]
    system_jacobian(x, F)
    _sparse_product(F, P, FP)
    # F P F^T = F (F P)^T, P being symmetric
    _sparse_product(F, FP.T, FPFt)
    for i in range(N_STATES):
        for c in range(i, N_STATES):
            value = P[i, c] + dt * (FP[i, c] + FP[c, i]) + dt * dt * 0.5 * (FPFt[i, c] + FPFt[c, i])
            P[i, c] = value
            P[c, i] = value
    add_process_noise(P, x, q_body, dt)
    propagate_exact(x, dt)


@jit
def project(P, H, ph):
    """``ph = P H^T`` for a row ``H`` (zero entries skipped); returns ``H P H^T``.

    Parameters
    ----------
    P : numpy.ndarray, shape (8, 8)
    H : numpy.ndarray, shape (8,)
    ph : numpy.ndarray, shape (8,)
        Filled in place.
    """
    for i in range(N_STATES):
        ph[i] = 0.0
    for k in range(N_STATES):
        h = H[k]
        if h != 0.0:
            for i in range(N_STATES):
                ph[i] += P[i, k] * h
    hph = 0.0
    for k in range(N_STATES):
        hph += H[k] * ph[k]
    return hph


@jit
def scalar_update(x, P, H, innovation, r_var, ph):
    """Apply one scalar measurement in place; returns the innovation variance S.

    Short form with exact symmetry (SPEC 11.2)::

        S = H P H^T + R ;  K = P H^T / S ;  x += K nu ;  P -= (P H^T)(P H^T)^T / S

    Equal to the Joseph form for the optimal gain; ``P[i, c] -= ph_i ph_c / S`` keeps P
    exactly symmetric, and the replay loop checks that its diagonal stays positive.

    Parameters
    ----------
    x : numpy.ndarray, shape (8,)
        State; pitch, roll and yaw are wrapped after the update.
    P : numpy.ndarray, shape (8, 8)
    H : numpy.ndarray, shape (8,)
        Measurement Jacobian row at ``x``.
    innovation : float
        ``z - h(x)``, already wrapped for angular measurements.
    r_var : float
        Measurement variance R (> 0).
    ph : numpy.ndarray, shape (8,)
        Work buffer.
    """
    # S = H P H^T + R
    S = project(P, H, ph) + r_var
    gain = innovation / S
    for i in range(N_STATES):
        x[i] += ph[i] * gain
    x[PITCH] = wrap_scalar(x[PITCH])
    x[ROLL] = wrap_scalar(x[ROLL])
    x[YAW] = wrap_scalar(x[YAW])
    inv_S = 1.0 / S
    for i in range(N_STATES):
        for c in range(N_STATES):
            P[i, c] -= ph[i] * ph[c] * inv_S
    return S


@jit
def covariance_is_valid(P):
    """True when every entry of P is finite and its diagonal is positive or zero."""
    for i in range(N_STATES):
        if not P[i, i] >= 0.0:
            return False
        for j in range(N_STATES):
            if not math.isfinite(P[i, j]):
                return False
    return True
