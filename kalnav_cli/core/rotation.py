"""Rotation matrix and Euler-rate matrix of Kelly's z-x-y Euler angles (seed 8.2.1; SPEC 1.2-1.4).

Angles: pitch ``theta`` about the once-rotated x axis (nose up positive), roll ``phi`` about
body y (right side down positive), yaw ``psi`` about nav z (counter-clockwise, 0 = north).
``R_nav_body = Rz(psi) @ Rx(theta) @ Ry(phi)`` maps body-frame vectors into the nav frame.
"""

import math

import numpy as np

from kalnav_cli.core.jit import jit


@jit
def rotation_nav_body(pitch: float, roll: float, yaw: float) -> np.ndarray:
    """Rotation matrix body -> nav, ``R_b2n = Rz(yaw) Rx(pitch) Ry(roll)`` (SPEC 1.2).

    Returns
    -------
    numpy.ndarray, shape (3, 3)
        Columns are the body x (right), y (forward) and z (up) axes in nav coordinates.
    """
    R = np.empty((3, 3))
    fill_rotation_nav_body(attitude_trig(pitch, roll, yaw), R)
    return R


@jit
def attitude_trig(pitch, roll, yaw):
    """``(cth, sth, cph, sph, cps, sps)``: cosine and sine of pitch, roll and yaw.

    The replay loop computes them once per step and hands them to every matrix of the step.
    """
    return math.cos(pitch), math.sin(pitch), math.cos(roll), math.sin(roll), math.cos(yaw), math.sin(yaw)


@jit
def rotation_entries(trig):
    """The nine entries of :func:`rotation_nav_body`, row by row, as a tuple, from
    :func:`attitude_trig` (no array: the replay loop allocates nothing)."""
    cth, sth, cph, sph, cps, sps = trig
    return (cps * cph - sps * sth * sph, -sps * cth, cps * sph + sps * sth * cph,
            sps * cph + cps * sth * sph, cps * cth, sps * sph - cps * sth * cph,
            -cth * sph, sth, cth * cph)


@jit
def fill_rotation_nav_body(trig, R):
    """Write :func:`rotation_nav_body` into ``R``, shape (3, 3), from :func:`attitude_trig`."""
    R[0, 0], R[0, 1], R[0, 2], R[1, 0], R[1, 1], R[1, 2], R[2, 0], R[2, 1], R[2, 2] = rotation_entries(trig)


@jit
def euler_from_entries(r20, r21, r22, r01, r11):
    """(pitch, roll, yaw) from the five entries of ``R_b2n`` they depend on (SPEC 1.2).

    ``theta = asin(R[2,1])``, ``phi = atan2(-R[2,0], R[2,2])``, ``psi = atan2(-R[0,1], R[1,1])``;
    valid for |pitch| < pi/2; roll and yaw in [-pi, pi].
    """
    pitch = math.asin(min(1.0, max(-1.0, r21)))
    roll = math.atan2(-r20, r22)
    yaw = math.atan2(-r01, r11)
    return pitch, roll, yaw


@jit
def euler_from_rotation(R_nav_body):
    """Recover (pitch, roll, yaw) from ``R_b2n``, shape (3, 3) (SPEC 1.2)."""
    R = R_nav_body
    return euler_from_entries(R[2, 0], R[2, 1], R[2, 2], R[0, 1], R[1, 1])


@jit
def euler_rate_matrix(pitch: float, roll: float) -> np.ndarray:
    """Omega: body angular velocity -> Euler-angle rates, ``[thetadot, phidot, psidot] = Omega w_b``.

    ``Omega = [[cph, 0, sph], [sph*tth, 1, -cph*tth], [-sph/cth, 0, cph/cth]]`` (SPEC 1.3),
    singular at |pitch| = pi/2.

    Returns
    -------
    numpy.ndarray, shape (3, 3)
    """
    Om = np.empty((3, 3))
    fill_euler_rate_matrix(attitude_trig(pitch, roll, 0.0), Om)
    return Om


@jit
def fill_euler_rate_matrix(trig, Om):
    """Write :func:`euler_rate_matrix` into ``Om``, shape (3, 3), from :func:`attitude_trig`."""
    cth, sth, cph, sph, _, _ = trig
    tth = sth / cth
    Om[0, 1] = 0.0
    Om[2, 1] = 0.0
    Om[0, 0] = cph
    Om[0, 2] = sph
    Om[1, 0] = sph * tth
    Om[1, 1] = 1.0
    Om[1, 2] = -cph * tth
    Om[2, 0] = -sph / cth
    Om[2, 2] = cph / cth


@jit
def euler_axes_nav(pitch: float, yaw: float):
    """The three Euler rotation axes in nav coordinates (SPEC 1.4).

    ``u_theta = [cps, sps, 0]``, ``u_phi = [-sps*cth, cps*cth, sth]``, ``u_psi = [0, 0, 1]``;
    for a fixed body vector a, ``d(R_b2n a)/d angle = u_angle x (R_b2n a)``.

    Returns
    -------
    tuple of numpy.ndarray, each shape (3,)
        u_theta, u_phi, u_psi.
    """
    u_theta, u_phi, u_psi = euler_axes_entries(math.cos(pitch), math.sin(pitch), math.cos(yaw), math.sin(yaw))
    return np.array(u_theta), np.array(u_phi), np.array(u_psi)


@jit
def euler_axes_entries(cth, sth, cps, sps):
    """:func:`euler_axes_nav` as three 3-tuples, from the cosine and sine of pitch and yaw (no
    array: the replay loop allocates nothing)."""
    return (cps, sps, 0.0), (-sps * cth, cps * cth, sth), (0.0, 0.0, 1.0)
