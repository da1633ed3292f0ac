"""EKF steps: prediction and the sequential scalar update (SPEC 2, 11.1-11.3).

Plain in-place functions over NumPy arrays and floats, compiled with the replay loop. Products
with F and H skip their zero entries: F has 16 non-zeros of 64, a measurement row one to four.

Each step has a branch for the 8-state filter that tests every dimension its arrays are indexed
by (``P.shape[1]`` too, not only ``P.shape[0]``): inside it the compiler knows the row strides
are the constant 8, so every ``P[i, j]`` is a fixed offset from one base address and the
unrolled loops need no stride arithmetic (measured on the bench log with the row-wise
:func:`project`: the loop about 10 % faster, together with the loop's ``noalias``,
:func:`~kalnav_cli.core.jit.jit_loop`).
"""

import math

import numpy as np

from kalnav_cli.core.angles import wrap_scalar
from kalnav_cli.core.jit import jit, jit_cold
from kalnav_cli.core.kinematics import (
    TRANSITION_JACOBIAN, TRANSITION_SEED, drop_coupling_partials, fill_system_jacobian, propagate_exact,
)
from kalnav_cli.core.process_noise import add_process_noise
from kalnav_cli.core.rotation import attitude_memo, attitude_trig_near, fill_euler_rate_matrix, fill_rotation_nav_body
from kalnav_cli.core.state import N_STATES, PITCH, ROLL, V, WZ, X, Y, YAW, Z


@jit
def predict_work():
    """Scratch space of :func:`predict`: F ((8, 8), zero outside its non-zero pattern), R_b2n and
    Omega ((3, 3) each), and the attitude memo of the last prediction
    (:func:`~kalnav_cli.core.rotation.attitude_trig_near`)."""
    return np.zeros((N_STATES, N_STATES)), np.empty((3, 3)), np.empty((3, 3)), attitude_memo()


@jit
def _phi_times(F, M, dt, lower_only, n_cols):
    """``M <- (I + F dt) M`` in place, over the possible non-zeros of F only (SPEC 3.3).

    Column by column: the five rows F reads (v, pitch, roll, yaw, wz) are taken before any row
    is written; rows v and wz of F are zero, so those rows of M are unchanged. ``M`` may be a
    transposed view, which makes the same pass ``M <- M (I + F dt)^T``. ``M`` has the 8 vehicle
    states' rows first and ``n_cols`` columns (the calibration states' after the vehicle's:
    ``Phi`` is block-diagonal, :func:`~kalnav_cli.core.correlation.propagate_blocks`). With ``lower_only``
    only the entries on and below M's diagonal are formed (the others keep their values): on
    the transposed view, the upper triangle.
    """
    # the 16 terms as locals: M may share memory with F as far as the compiler knows, so terms
    # read from F would be reloaded after every store into M
    x_v, x_pitch, x_yaw = dt * F[X, V], dt * F[X, PITCH], dt * F[X, YAW]
    y_v, y_pitch, y_yaw = dt * F[Y, V], dt * F[Y, PITCH], dt * F[Y, YAW]
    z_v, z_pitch = dt * F[Z, V], dt * F[Z, PITCH]
    pitch_roll, pitch_wz = dt * F[PITCH, ROLL], dt * F[PITCH, WZ]
    roll_pitch, roll_roll, roll_wz = dt * F[ROLL, PITCH], dt * F[ROLL, ROLL], dt * F[ROLL, WZ]
    yaw_pitch, yaw_roll, yaw_wz = dt * F[YAW, PITCH], dt * F[YAW, ROLL], dt * F[YAW, WZ]
    for c in range(n_cols):
        m_v, m_pitch, m_roll, m_yaw, m_wz = M[V, c], M[PITCH, c], M[ROLL, c], M[YAW, c], M[WZ, c]
        if not lower_only or c <= X:
            M[X, c] += x_v * m_v + x_pitch * m_pitch + x_yaw * m_yaw
        if not lower_only or c <= Y:
            M[Y, c] += y_v * m_v + y_pitch * m_pitch + y_yaw * m_yaw
        if not lower_only or c <= Z:
            M[Z, c] += z_v * m_v + z_pitch * m_pitch
        if not lower_only or c <= PITCH:
            M[PITCH, c] += pitch_roll * m_roll + pitch_wz * m_wz
        if not lower_only or c <= ROLL:
            M[ROLL, c] += roll_pitch * m_pitch + roll_roll * m_roll + roll_wz * m_wz
        if not lower_only or c <= YAW:
            M[YAW, c] += yaw_pitch * m_pitch + yaw_roll * m_roll + yaw_wz * m_wz


@jit
def predict(x, P, dt, q_body, work):
    """Predict state and covariance over ``dt`` seconds, in place.

    The state moves along the exact arc; the covariance is propagated with
    ``Phi = I + F(x_k) dt`` and gets ``Q = Gamma diag(q dt) Gamma^T`` at the prior state
    (SPEC 2, 3.4, 5)::

        P- = Phi P Phi^T + Q

    Parameters
    ----------
    x : numpy.ndarray, shape (n,)
        State (the 8 vehicle states first), replaced by the predicted state.
    P : numpy.ndarray, shape (n, n)
        Symmetric covariance, replaced by the predicted covariance (exactly symmetric); the
        calibration states' part is propagated by the caller
        (:func:`~kalnav_cli.core.correlation.propagate_blocks`).
    dt : float
        Step (s), > 0.
    q_body : numpy.ndarray, shape (8,)
        Body-frame noise spectral densities (:func:`~kalnav_cli.core.process_noise.body_noise_density`).
    work : tuple
        Scratch space from :func:`predict_work`, overwritten.
    """
    predict_with(x, P, dt, q_body, work, TRANSITION_JACOBIAN)


@jit
def predict_with(x, P, dt, q_body, work, transition):
    """:func:`predict` with the covariance transition ``transition``: :data:`TRANSITION_JACOBIAN`
    (``Phi = I + F dt``) or :data:`TRANSITION_SEED` (the seed's ``A(x)`` of 6.3.3, SPEC 3.4 / E2:
    :func:`~kalnav_cli.core.kinematics.drop_coupling_partials`). The state moves along the
    exact arc either way."""
    trig = propagate_covariance(x, P, dt, q_body, work, transition)
    propagate_exact(x, dt, work[1], trig, work[3])


@jit
def propagate_covariance(x_lin, P, dt, q_body, work, transition):
    """``P <- Phi P Phi^T + Q`` in place, with Phi and Q evaluated at ``x_lin`` (SPEC 2, 3.4, 5).

    ``Phi = I + F dt`` with F the system Jacobian (``transition`` = :data:`TRANSITION_JACOBIAN`)
    or its seed-6.3.3 form (:data:`TRANSITION_SEED`); ``Q = Gamma diag(q dt) Gamma^T``.
    ``Phi P Phi^T`` is formed as two in-place passes over the 16 possible non-zeros of F
    (:data:`~kalnav_cli.core.kinematics.F_NONZEROS`, :func:`_phi_times`): ``P <- Phi P``, then
    the upper triangle of ``P <- P Phi^T``, mirrored, so P stays exactly symmetric.
    Afterwards ``work`` holds that F (not ``F dt``), ``R_b2n`` and Omega at ``x_lin``; returns
    the :func:`~kalnav_cli.core.rotation.attitude_trig` of ``x_lin`` they were made of.

    Parameters
    ----------
    x_lin : numpy.ndarray, shape (8,)
        The state the transition and the noise are evaluated at (not changed).
    P : numpy.ndarray, shape (n, n)
        Symmetric covariance, replaced by the predicted covariance (vehicle part).
    dt : float
        Step (s), > 0.
    q_body : numpy.ndarray, shape (8,)
    work : tuple
        Scratch space from :func:`predict_work`, overwritten.
    transition : int
        :data:`TRANSITION_JACOBIAN` or :data:`TRANSITION_SEED`.
    """
    trig = fill_transition(x_lin, work, transition)
    F, R, Om = work[0], work[1], work[2]
    # P <- Phi P, then the upper triangle of P <- (Phi P) Phi^T (the same pass on the
    # transposed view), mirrored; on the calibration states' rows and columns (after the 8
    # vehicle states) Phi is the identity here
    if P.shape[0] == N_STATES and P.shape[1] == N_STATES:
        # constant shapes: the 8-state filter's loops unrolled (module docstring)
        _phi_p_phi_t(F, P, dt, N_STATES)
        add_process_noise(P, R, Om, q_body, dt)
    else:
        _propagate_any_size(F, P, dt, R, Om, q_body)
    return trig


@jit
def propagate_covariance_called(x_lin, P, dt, q_body, work, transition):
    """:func:`propagate_covariance` through its any-size pass, called, for the 8-state filter too
    (the same operations in the same order, so the same results): for the linearised filter's
    prediction (:func:`~kalnav_cli.core.linearised.predict_linearised`), so that the compile
    carries no third copy of the 8-state pass. Measured: the first-run compile 9-11 s less CPU
    time (two pairs of runs with empty caches, 85 / 94 s against 74 / 85 s); the linearised
    filter's loop on the bench log 5-10 % slower (0.36 s against 0.33-0.35 s); its results
    bit-identical."""
    trig = fill_transition(x_lin, work, transition)
    _propagate_any_size(work[0], P, dt, work[1], work[2], q_body)
    return trig


@jit
def fill_transition(x_lin, work, transition):
    """F (``transition``: the system Jacobian or the seed's form), ``R_b2n`` and Omega at
    ``x_lin`` into ``work`` (:func:`predict_work`); returns the
    :func:`~kalnav_cli.core.rotation.attitude_trig` of ``x_lin`` they were made of."""
    F, R, Om, memo = work
    trig = attitude_trig_near(x_lin[PITCH], x_lin[ROLL], x_lin[YAW], memo)
    fill_system_jacobian(x_lin[V], x_lin[WZ], trig, F)
    if transition == TRANSITION_SEED:
        drop_coupling_partials(F)
    fill_rotation_nav_body(trig, R)
    fill_euler_rate_matrix(trig, Om)
    return trig


@jit_cold
def _propagate_any_size(F, P, dt, R, Om, q_body):
    """:func:`propagate_covariance`'s pass for a P of any size: called, not inlined, so that the
    8-state filter's loop does not carry this copy of the code. The filter with calibration
    states runs it, and so does the linearised prediction (:func:`propagate_covariance_called`)."""
    _phi_p_phi_t(F, P, dt, P.shape[0])
    add_process_noise(P, R, Om, q_body, dt)


@jit
def _phi_p_phi_t(F, P, dt, n):
    """``P <- Phi P Phi^T`` of an ``n``-state P in place (:func:`propagate_covariance`)."""
    _phi_times(F, P, dt, False, n)
    _phi_times(F, P.T, dt, True, n)
    for i in range(N_STATES):
        for c in range(i + 1, n):
            P[c, i] = P[i, c]


@jit
def project(P, H, ph):
    """``ph = P H^T`` for a row ``H`` (zero entries skipped); returns ``H P H^T``.

    Parameters
    ----------
    P : numpy.ndarray, shape (n, n)
    H : numpy.ndarray, shape (n,)
    ph : numpy.ndarray, shape (n,)
        Filled in place.
    """
    if P.shape[0] == N_STATES and P.shape[1] == N_STATES:
        return _project(P, H, ph, N_STATES)  # constant shapes: loops unrolled (module docstring)
    return _project_any_size(P, H, ph)


@jit_cold
def _project_any_size(P, H, ph):
    """:func:`project` of any size, called, not inlined (:func:`_propagate_any_size`)."""
    return _project(P, H, ph, P.shape[0])


@jit
def _project(P, H, ph, n):
    """:func:`project` over the first ``n`` states."""
    for i in range(n):
        ph[i] = 0.0
    # ph = sum_k H_k P[k, :]: P is exactly symmetric, so its rows serve for its columns, and a
    # row is contiguous (the products and their order are those of P[:, k])
    for k in range(n):
        h = H[k]
        if h != 0.0:
            for i in range(n):
                ph[i] += P[k, i] * h
    hph = 0.0
    for k in range(n):
        hph += H[k] * ph[k]
    return hph


@jit
def decorrelate(H_rows, ph_rows, innovations, r_vars, S_seq, m):
    """Sequential scalar processing of the ``m`` components of one reading, linearised once at
    the prior: the joint update of the reading (SPEC 11.1, pseudo-code of section 2), as scalars,
    without changing x or P (so the reading can be gated as a whole before it is applied).

    With ``P_i`` the covariance after components ``0 .. i-1`` were applied and
    ``ph_i = P_i H_i^T``::

        ph_i = P H_i^T - sum_{j<i} ph_j (H_i ph_j) / S_j
        nu_i = (z_i - h_i(x)) - sum_{j<i} (H_i ph_j) / S_j nu_j
        S_i  = H_i ph_i + R_i

    Parameters
    ----------
    H_rows : numpy.ndarray, shape (>= m, n)
        The components' Jacobian rows at the prior.
    ph_rows : numpy.ndarray, shape (>= m, n)
        On entry ``P H_i^T`` at the prior (:func:`project`), on return ``ph_i``.
    innovations : numpy.ndarray, shape (>= m,)
        On entry ``z_i - h_i(x)`` at the prior (wrapped for angles), on return ``nu_i``.
    r_vars : numpy.ndarray, shape (>= m,)
        Measurement variances ``R_i`` (R diagonal within the reading).
    S_seq : numpy.ndarray, shape (>= m,)
        Filled with ``S_i``.
    m : int
        Number of components.

    Returns
    -------
    float
        The joint NIS ``sum nu_i^2 / S_i = nu^T (H P H^T + R)^-1 nu``; NaN when an ``S_i`` is not
        positive and finite or an innovation is not finite (nothing can be applied).
    """
    if H_rows.shape[1] == N_STATES and ph_rows.shape[1] == N_STATES:
        return _decorrelate(H_rows, ph_rows, innovations, r_vars, S_seq, m, N_STATES)  # constant shapes
    return _decorrelate_any_size(H_rows, ph_rows, innovations, r_vars, S_seq, m)


@jit_cold
def _decorrelate_any_size(H_rows, ph_rows, innovations, r_vars, S_seq, m):
    """:func:`decorrelate` of any size, called, not inlined (:func:`_propagate_any_size`)."""
    return _decorrelate(H_rows, ph_rows, innovations, r_vars, S_seq, m, H_rows.shape[1])


@jit
def _decorrelate(H_rows, ph_rows, innovations, r_vars, S_seq, m, n):
    """:func:`decorrelate` over ``n`` states."""
    nis = 0.0
    for i in range(m):
        for j in range(i):
            # f = (H_i ph_j) / S_j
            h_ph = 0.0
            for k in range(n):
                h_ph += H_rows[i, k] * ph_rows[j, k]
            f = h_ph / S_seq[j]
            for k in range(n):
                ph_rows[i, k] -= f * ph_rows[j, k]
            innovations[i] -= f * innovations[j]
        # S_i = H_i ph_i + R_i
        hph = 0.0
        for k in range(n):
            hph += H_rows[i, k] * ph_rows[i, k]
        S = hph + r_vars[i]
        nu = innovations[i]
        if not (S > 0.0 and math.isfinite(S) and math.isfinite(nu)):
            return np.nan
        S_seq[i] = S
        # joint NIS = sum of sequential nu_i^2 / S_i
        nis += nu * nu / S
    return nis


@jit
def apply_components(x, P, ph_rows, innovations, S_seq, m):
    """Apply the ``m`` components :func:`decorrelate` prepared, in place (SPEC 11.2, short form
    with exact symmetry)::

        K_i = ph_i / S_i ;  x += sum_i K_i nu_i ;  P -= sum_i ph_i ph_i^T / S_i

    The components are applied one after the other; P stays exactly symmetric (the replay loop
    checks that its diagonal stays positive; the short form equals the Joseph form for the
    optimal gain). Pitch, roll and yaw are wrapped afterwards.

    Parameters
    ----------
    x : numpy.ndarray, shape (n,)
    P : numpy.ndarray, shape (n, n)
    ph_rows, innovations, S_seq : numpy.ndarray
        As :func:`decorrelate` left them.
    m : int
    """
    if x.shape[0] == N_STATES and P.shape[1] == N_STATES and ph_rows.shape[1] == N_STATES:
        _apply_components(x, P, ph_rows, innovations, S_seq, m, N_STATES)  # constant shapes
    else:
        _apply_any_size(x, P, ph_rows, innovations, S_seq, m)


@jit_cold
def _apply_any_size(x, P, ph_rows, innovations, S_seq, m):
    """:func:`apply_components` of any size, called, not inlined (:func:`_propagate_any_size`)."""
    _apply_components(x, P, ph_rows, innovations, S_seq, m, x.shape[0])


@jit
def _apply_components(x, P, ph_rows, innovations, S_seq, m, n):
    """:func:`apply_components` over ``n`` states."""
    for j in range(m):
        # x += K_j nu_j,  K_j = ph_j / S_j
        gain = innovations[j] / S_seq[j]
        for i in range(n):
            x[i] += ph_rows[j, i] * gain
    x[PITCH] = wrap_scalar(x[PITCH])
    x[ROLL] = wrap_scalar(x[ROLL])
    x[YAW] = wrap_scalar(x[YAW])
    # P -= ph_j ph_j^T / S_j for each j, entry by entry as (ph_i ph_c) / S: the product is the
    # same both ways round, so P stays exactly symmetric, and the rows are contiguous
    for j in range(m):
        inv_S = 1.0 / S_seq[j]
        if n == N_STATES:
            _subtract_outer_8(P, ph_rows[j], inv_S)
        else:
            for i in range(n):
                ph_i = ph_rows[j, i]
                for c in range(n):
                    P[i, c] -= (ph_i * ph_rows[j, c]) * inv_S


@jit
def _subtract_outer_8(P, ph, inv_S):
    """``P[i, c] -= (ph_i ph_c) inv_S`` over the 8 x 8 states (:func:`_apply_components`).

    Every entry is written out as a statement (a row per call of :func:`_subtract_row_8`, the
    calls inlined), so that LLVM's SLP vectorizer (:mod:`~kalnav_cli.core.jit`) packs each
    row's eight entries into vector operations. As loops, the row loop was left to LLVM's loop
    vectorizer, which ran it across four rows at a time with gathers and shuffles: measured on
    an update kernel with the columns written out, 107-146 ns a reading against 77 ns; in the
    whole replay loop the row loop was still vectorised that way (perf: 13 % of its samples).
    """
    ph_row = (ph[0], ph[1], ph[2], ph[3], ph[4], ph[5], ph[6], ph[7])
    _subtract_row_8(P, 0, ph_row, inv_S)
    _subtract_row_8(P, 1, ph_row, inv_S)
    _subtract_row_8(P, 2, ph_row, inv_S)
    _subtract_row_8(P, 3, ph_row, inv_S)
    _subtract_row_8(P, 4, ph_row, inv_S)
    _subtract_row_8(P, 5, ph_row, inv_S)
    _subtract_row_8(P, 6, ph_row, inv_S)
    _subtract_row_8(P, 7, ph_row, inv_S)


@jit
def _subtract_row_8(P, i, ph_row, inv_S):
    """Row ``i`` of :func:`_subtract_outer_8`: ``P[i, c] -= (ph_i ph_c) inv_S``, ``ph_row``
    the 8 entries of ``ph`` as a tuple."""
    p0, p1, p2, p3, p4, p5, p6, p7 = ph_row
    ph_i = ph_row[i]
    P[i, 0] -= (ph_i * p0) * inv_S
    P[i, 1] -= (ph_i * p1) * inv_S
    P[i, 2] -= (ph_i * p2) * inv_S
    P[i, 3] -= (ph_i * p3) * inv_S
    P[i, 4] -= (ph_i * p4) * inv_S
    P[i, 5] -= (ph_i * p5) * inv_S
    P[i, 6] -= (ph_i * p6) * inv_S
    P[i, 7] -= (ph_i * p7) * inv_S


@jit
def sequential_update(x, P, H_rows, innovations, r_vars, m, ph_rows, S_seq):
    """Apply the ``m`` components of one reading in place, ungated (:func:`project`,
    :func:`decorrelate`, :func:`apply_components`); nothing is applied when the NIS is NaN.

    ``H_rows`` (m, n) holds the Jacobian rows at ``x``, ``innovations`` the ``z_i - h_i(x)``
    (overwritten), ``r_vars`` the variances; ``ph_rows`` and ``S_seq`` are work space. Returns
    the joint NIS.

    For the rare updates outside the loop's readings (the zero-velocity update): each step is
    the any-size path, called, for the 8-state filter too (the same operations in the same
    order, so the same results: tests/test_engine.py), so that inlined here it adds no copy of
    the 8-state code. With the 8-state steps inlined, the zero-velocity update took 12-20 s of
    the first-run compile (90-120 s); without them the compile took 15-22 s less CPU time (two
    pairs of runs with empty caches; 20 s less wall time in a third).
    """
    for i in range(m):
        _project_any_size(P, H_rows[i], ph_rows[i])
    nis = _decorrelate_any_size(H_rows, ph_rows, innovations, r_vars, S_seq, m)
    if not math.isnan(nis):
        _apply_any_size(x, P, ph_rows, innovations, S_seq, m)
    return nis


@jit
def covariance_is_valid(P):
    """True when the diagonal of P is finite and non-negative.

    Every update and prediction mixes the off-diagonal terms into the diagonal, so a non-finite
    entry anywhere shows on the diagonal by the next step; checking n numbers, not n^2, keeps the
    check cheap enough for every update.
    """
    n = N_STATES if P.shape[0] == N_STATES else P.shape[0]  # a constant for the 8-state filter
    for i in range(n):
        if not (P[i, i] >= 0.0 and math.isfinite(P[i, i])):
            return False
    return True


@jit
def clamp_pitch(x, limit_rad):
    """Clamp the pitch of ``x`` to ``[-limit_rad, limit_rad]`` in place; True when it was outside.

    The Euler-rate matrix and F divide by cos(pitch) (SPEC 1.3, 3.3): at +-90 deg they are
    infinite and P turns NaN. The replay loop clamps after every prediction and update and
    counts the clamps; P is left as it is.
    """
    if x[PITCH] > limit_rad:
        x[PITCH] = limit_rad
        return True
    if x[PITCH] < -limit_rad:
        x[PITCH] = -limit_rad
        return True
    return False
