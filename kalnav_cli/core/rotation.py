"""Rotation matrix and Euler-rate matrix of Kelly's z-x-y Euler angles (seed 8.2.1; SPEC 1.2-1.4).

Angles: pitch ``theta`` about the once-rotated x axis (nose up positive), roll ``phi`` about
body y (right side down positive), yaw ``psi`` about nav z (counter-clockwise, 0 = north).
``R_nav_body = Rz(psi) @ Rx(theta) @ Ry(phi)`` maps body-frame vectors into the nav frame.
"""

import math

import numpy as np

from kalnav_cli.core.angles import SERIES_LIMIT_RAD, asin_small, sin_cos_small, wrap_scalar
from kalnav_cli.core.jit import jit

#: Size of an attitude memo (:func:`attitude_trig_near`): pitch, roll, yaw, then their
#: :func:`attitude_trig`; NaN angles when it holds nothing.
MEMO_SIZE = 9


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
def attitude_memo():
    """An empty attitude memo, shape (MEMO_SIZE,)."""
    return np.full(MEMO_SIZE, np.nan)


@jit
def remember_attitude(memo, pitch, roll, yaw, trig):
    """Keep the attitude ``(pitch, roll, yaw)`` and its :func:`attitude_trig` in ``memo``."""
    memo[0], memo[1], memo[2] = pitch, roll, yaw
    memo[3], memo[4], memo[5], memo[6], memo[7], memo[8] = trig


@jit
def attitude_trig_near(pitch, roll, yaw, memo):
    """:func:`attitude_trig`, by angle addition from the attitude in ``memo`` when each angle is
    within ``SERIES_LIMIT_RAD`` of it, else from libm (and then kept in ``memo``).

    The replay loop's predictions start where the last one ended (kept by
    :func:`euler_after_turn`), moved by the updates in between: the common case needs no libm
    call. With ``d`` the angle's distance from the memo's::

        cos(a + d) = cos a cos d - sin a sin d,  sin(a + d) = sin a cos d + cos a sin d
    """
    d_pitch = pitch - memo[0]
    d_roll = roll - memo[1]
    d_yaw = yaw - memo[2]
    if abs(d_pitch) <= SERIES_LIMIT_RAD and abs(d_roll) <= SERIES_LIMIT_RAD and abs(d_yaw) <= SERIES_LIMIT_RAD:
        cth, sth = _turned(memo[3], memo[4], d_pitch)
        cph, sph = _turned(memo[5], memo[6], d_roll)
        cps, sps = _turned(memo[7], memo[8], d_yaw)
        return cth, sth, cph, sph, cps, sps
    trig = attitude_trig(pitch, roll, yaw)
    remember_attitude(memo, pitch, roll, yaw, trig)
    return trig


@jit
def _turned(c, s, d):
    """``(cos(a + d), sin(a + d))`` from ``c = cos a``, ``s = sin a`` and a small ``d``."""
    sin_d, cos_d = sin_cos_small(d)
    return c * cos_d - s * sin_d, s * cos_d + c * sin_d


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


#: Largest ``|q - 1|`` for which :func:`_unit_scale` takes the Newton step: its error
#: ``3/8 (q - 1)^2`` is then below 4e-17, under half a unit in the last place of 1.
UNIT_SCALE_TOLERANCE = 1e-8


@jit
def _unit_scale(q):
    """``1 / sqrt(q)`` of a squared length ``q`` that is 1 but for rounding: one Newton step
    from 1, ``(3 - q) / 2``, within :data:`UNIT_SCALE_TOLERANCE`; libm beyond."""
    if abs(q - 1.0) <= UNIT_SCALE_TOLERANCE:
        return 0.5 * (3.0 - q)
    return 1.0 / math.sqrt(q)


@jit
def euler_after_turn(r20, r21, r22, r01, r11, pitch, roll, yaw, trig, memo):
    """(pitch, roll, yaw) of a rotation a small turn away from the attitude ``(pitch, roll,
    yaw)``, whose :func:`attitude_trig` is ``trig``, from the five entries of its ``R_b2n``: the
    angles of :func:`euler_from_entries` (roll and yaw wrapped), found without libm.

    The cosines and sines of the new angles follow from the entries
    (``R = Rz(psi) Rx(theta) Ry(phi)``, SPEC 1.2), each pair scaled to unit length (else its
    rounding would build up over the chain of predictions through the memo)::

        (cth, sth) ~ (sqrt(R[0,1]^2 + R[1,1]^2), R[2,1]),  (cps, sps) ~ (R[1,1], -R[0,1]),
        (cph, sph) ~ (R[2,2], -R[2,0])

    The pitch pair is column 1 of R and the roll pair ``cth`` times row 2 without its middle
    entry, so their squared lengths are 1 and ``cth^2`` but for rounding: their scales are one
    Newton step of ``1/sqrt(q)`` from 1 (:func:`_unit_scale`), and the only division and root
    left are ``1 / cth`` and ``cth`` itself. Each angle then moves by ``asin(s1 c0 - c1 s0)``
    (the sine of the difference of two unit pairs), its series when that is within
    ``SERIES_LIMIT_RAD`` for all three (with ``c1 c0 + s1 s0 > 0``); the new attitude and its
    trig go into ``memo`` (:func:`attitude_trig_near`). Larger turns (or a pitch at +-90 deg)
    take :func:`euler_from_entries` and empty the memo.
    """
    # each pair scaled to unit length, so that rounding cannot build up in the memo
    cth_sq = r01 * r01 + r11 * r11
    cth_r = math.sqrt(cth_sq)
    inv_pitch = _unit_scale(cth_sq + r21 * r21)
    cth_new, sth_new = cth_r * inv_pitch, r21 * inv_pitch
    inv_yaw = 1.0 / cth_r
    sps_new, cps_new = -r01 * inv_yaw, r11 * inv_yaw
    inv_roll = inv_yaw * _unit_scale((r20 * r20 + r22 * r22) * inv_yaw * inv_yaw)
    sph_new, cph_new = -r20 * inv_roll, r22 * inv_roll
    cth, sth, cph, sph, cps, sps = trig
    # sin and cos of (new - old), each angle
    num_pitch, den_pitch = sth_new * cth - cth_new * sth, cth_new * cth + sth_new * sth
    num_roll, den_roll = sph_new * cph - cph_new * sph, cph_new * cph + sph_new * sph
    num_yaw, den_yaw = sps_new * cps - cps_new * sps, cps_new * cps + sps_new * sps
    if (abs(num_pitch) <= SERIES_LIMIT_RAD * den_pitch and abs(num_roll) <= SERIES_LIMIT_RAD * den_roll
            and abs(num_yaw) <= SERIES_LIMIT_RAD * den_yaw):
        pitch_new = pitch + asin_small(num_pitch)
        roll_new = wrap_scalar(roll + asin_small(num_roll))
        yaw_new = wrap_scalar(yaw + asin_small(num_yaw))
        remember_attitude(memo, pitch_new, roll_new, yaw_new, (cth_new, sth_new, cph_new, sph_new, cps_new, sps_new))
        return pitch_new, roll_new, yaw_new
    memo[0] = np.nan
    pitch_new, roll_new, yaw_new = euler_from_entries(r20, r21, r22, r01, r11)
    return pitch_new, wrap_scalar(roll_new), wrap_scalar(yaw_new)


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
