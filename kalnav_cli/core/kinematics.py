"""System model of the 8-state body-frame filter: f, F, exact-arc propagation (seed 6.3; SPEC 3).

Principal motion assumption: the vehicle translates only along body y (speed ``v``) and rotates
only about body z (rate ``wz``); both are constant over a step.
"""

import math

import numpy as np

from kalnav_cli.core.angles import sin_cos
from kalnav_cli.core.jit import jit
from kalnav_cli.core.rotation import attitude_trig, euler_after_turn
from kalnav_cli.core.state import N_STATES, PITCH, ROLL, V, WZ, X, Y, YAW, Z

#: Below this turn angle (rad) over a step, the arc uses its Taylor series (SPEC 3.4).
SMALL_TURN_RAD = 1e-6

#: Covariance transitions (``filter.covariance_transition``): ``Phi = I + F dt`` with the system
#: Jacobian, or the seed's uncoupled ``A(x)`` of 6.3.3 (SPEC 3.4 / E2).
TRANSITION_JACOBIAN, TRANSITION_SEED = range(2)
TRANSITION_NAMES = ("jacobian", "seed-6.3.3")


@jit
def state_derivative(x: np.ndarray) -> np.ndarray:
    """Continuous dynamics ``xdot = f(x)`` (SPEC 3.2).

    Parameters
    ----------
    x : numpy.ndarray, shape (8,)
        State ``[x, y, z, v, pitch, roll, yaw, wz]``.

    Returns
    -------
    numpy.ndarray, shape (8,)
    """
    cth, sth, tth = math.cos(x[PITCH]), math.sin(x[PITCH]), math.tan(x[PITCH])
    cph, sph = math.cos(x[ROLL]), math.sin(x[ROLL])
    cps, sps = math.cos(x[YAW]), math.sin(x[YAW])
    v, wz = x[V], x[WZ]
    xdot = np.zeros(N_STATES)
    # r' = v * R_b2n e_y = v [-sps cth, cps cth, sth]
    xdot[X] = -v * sps * cth
    xdot[Y] = v * cps * cth
    xdot[Z] = v * sth
    # [theta', phi', psi'] = Omega [0, 0, wz] = wz [sph, -tth cph, cph/cth]
    xdot[PITCH] = wz * sph
    xdot[ROLL] = -wz * tth * cph
    xdot[YAW] = wz * cph / cth
    return xdot


#: The entries of F that can be non-zero (row, column); rows v and wz are zero (SPEC 3.3).
F_NONZEROS = (
    (X, V), (X, PITCH), (X, YAW),
    (Y, V), (Y, PITCH), (Y, YAW),
    (Z, V), (Z, PITCH),
    (PITCH, ROLL), (PITCH, WZ),
    (ROLL, PITCH), (ROLL, ROLL), (ROLL, WZ),
    (YAW, PITCH), (YAW, ROLL), (YAW, WZ),
)


@jit
def system_jacobian(x, F):
    """System Jacobian ``F = df/dx`` (seed 6.3.2 with the z row corrected, SPEC 3.3 / E1).

    Parameters
    ----------
    x : numpy.ndarray, shape (8,)
    F : numpy.ndarray, shape (8, 8)
        Filled with the Jacobian (every entry written).
    """
    F[:, :] = 0.0
    fill_system_jacobian(x[V], x[WZ], attitude_trig(x[PITCH], x[ROLL], x[YAW]), F)


@jit
def fill_system_jacobian(v, wz, trig, F):
    """Write the entries of :data:`F_NONZEROS` of :func:`system_jacobian` into ``F`` from the
    speed, the yaw rate and :func:`~kalnav_cli.core.rotation.attitude_trig`; the other entries
    are left as they are (zero them once)."""
    cth, sth, cph, sph, cps, sps = trig
    tth = sth / cth
    F[X, V] = -sps * cth
    F[X, PITCH] = v * sps * sth
    F[X, YAW] = -v * cps * cth
    F[Y, V] = cps * cth
    F[Y, PITCH] = -v * cps * sth
    F[Y, YAW] = -v * sps * cth
    F[Z, V] = sth
    F[Z, PITCH] = v * cth
    F[PITCH, ROLL] = wz * cph
    F[PITCH, WZ] = sph
    F[ROLL, PITCH] = -wz * cph / (cth * cth)
    F[ROLL, ROLL] = wz * tth * sph
    F[ROLL, WZ] = -tth * cph
    F[YAW, PITCH] = wz * sth * cph / (cth * cth)
    F[YAW, ROLL] = -wz * sph / cth
    F[YAW, WZ] = cph / cth


@jit
def drop_coupling_partials(F):
    """Turn the system Jacobian ``F`` (:func:`fill_system_jacobian`) into the rates of the seed's
    "transition matrix" of 6.3.3, in place: ``A(x) = I + F_seed dt`` (SPEC 3.4 / E2).

    ``F_seed`` keeps only the v and wz columns of F::

        A[x,v] = -sps cth dt   A[y,v] = cps cth dt   A[z,v] = sth dt
        A[theta,wz] = sph dt   A[phi,wz] = -tth cph dt   A[psi,wz] = cph/cth dt

    ``A(x) x = x + f(x) dt``: it is the Euler state propagator, not the derivative of the step
    map. The ten coupling partials it lacks (the pitch and yaw columns of the x and y rows, the
    pitch column of the z row, the roll column of the pitch row, the pitch and roll columns of
    the roll and yaw rows) are set to zero, so heading uncertainty never reaches the position
    across the track: the report's "LKF mode" (seed 17).
    """
    F[X, PITCH] = 0.0
    F[X, YAW] = 0.0
    F[Y, PITCH] = 0.0
    F[Y, YAW] = 0.0
    F[Z, PITCH] = 0.0
    F[PITCH, ROLL] = 0.0
    F[ROLL, PITCH] = 0.0
    F[ROLL, ROLL] = 0.0
    F[YAW, PITCH] = 0.0
    F[YAW, ROLL] = 0.0


@jit
def propagate_exact(x, dt, R_nav_body, trig, memo):
    """Propagate the state in place over ``dt`` along the exact circular arc about body z (SPEC 3.4).

    With ``a = wz dt`` and body displacement per unit speed
    ``u = [(cos a - 1)/wz, sin a / wz, 0]`` (Taylor series when |a| is tiny):
    ``r+ = r + v R_b2n u`` and ``R+ = R_b2n Rz(a)``, from which the Euler angles are
    extracted (SPEC 1.2); ``v`` and ``wz`` are unchanged. Roll and yaw come out wrapped.

    Parameters
    ----------
    x : numpy.ndarray, shape (8,)
        State, replaced by the propagated state.
    dt : float
        Step in seconds (>= 0).
    R_nav_body : numpy.ndarray, shape (3, 3)
        ``R_b2n`` at ``x`` (:func:`~kalnav_cli.core.rotation.rotation_nav_body`).
    trig : tuple of 6 float
        :func:`~kalnav_cli.core.rotation.attitude_trig` of ``x``, which ``R_nav_body`` is made of.
    memo : numpy.ndarray, shape (MEMO_SIZE,)
        Attitude memo (:func:`~kalnav_cli.core.rotation.attitude_memo`): gets the new attitude
        (:func:`~kalnav_cli.core.rotation.euler_after_turn`).
    """
    R = R_nav_body
    v, wz = x[V], x[WZ]
    turn = wz * dt
    if abs(turn) > SMALL_TURN_RAD:
        s, c = sin_cos(turn)
        u_right = (c - 1.0) / wz
        u_forward = s / wz
    else:
        c, s = 1.0, turn
        u_right = -wz * dt * dt / 2.0 + wz**3 * dt**4 / 24.0
        u_forward = dt - wz * wz * dt**3 / 6.0
    # r_k+1 = r_k + V R_k u  (u has no z component)
    for i in range(3):
        x[X + i] += v * (R[i, 0] * u_right + R[i, 1] * u_forward)
    # R_k+1 = R_k Rz(a): column 0 -> c R_0 + s R_1, column 1 -> -s R_0 + c R_1, column 2 kept;
    # only the five entries the Euler extraction reads are formed (SPEC 1.2).
    r20 = c * R[2, 0] + s * R[2, 1]
    r21 = -s * R[2, 0] + c * R[2, 1]
    r01 = -s * R[0, 0] + c * R[0, 1]
    r11 = -s * R[1, 0] + c * R[1, 1]
    x[PITCH], x[ROLL], x[YAW] = euler_after_turn(r20, r21, R[2, 2], r01, r11, x[PITCH], x[ROLL], x[YAW], trig, memo)
