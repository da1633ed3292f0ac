"""The initial state and covariance of a replay by ``filter.init`` (SPEC 11.6).

The filter starts at the first event time ``t0`` with ``x0``, ``P0``:

``absolute``
    The ``[filter.initial]`` values and sigmas (``x_config``, ``P_config``).
``relative``
    Relative navigation: position ``r = 0`` with ``P_rr = 0`` (its rows and columns zero), the
    rest as configured; the position uncertainty grows from zero as the speed and heading
    uncertainties propagate into it.
``first-readings``
    Each state from its first usable reading (in event order, not withheld, disabled or a
    duplicate, the component and its sigma finite) of a sensor type with a field of the
    state's name: position ``x, y, z`` from ``gps`` or ``survey``, ``pitch`` and ``roll`` from
    ``ahrs``, ``yaw`` from ``compass`` or ``ahrs``, ``v`` from ``encoder`` or ``doppler``,
    ``wz`` from ``gyro``. Each of these models measures its state with unit slope,
    ``h(x) = x_k + c(x)`` (``c`` = the lever arm term ``R_b2n a`` of a fix, else 0), so the state
    is ``x_k = z - c(x0)`` with variance ``sigma_z^2 + sum_j H_j^2 P_jj`` (j != k: the lever arm's
    share of the attitude uncertainty), ``h`` and ``H`` being the model's own. Speed, attitude and
    rate are set first, so a fix's lever arm is turned by the initialised attitude. States with
    no such reading keep the configured value and sigma. The readings used are consumed: the
    replay ledgers them ``initialisation`` instead of applying them a second time.

    A fix later than ``t0`` (GPS that starts late, rows before it unusable, an ``--outage`` at
    the start): the run still starts at ``t0``, so the position at ``t0`` is the fix minus the
    displacement dead-reckoned from ``t0`` to the fix time ``t_f``, ``r0 = r_f - D``, with
    ``D = integral of v(t) u(t) dt`` over ``[t0, t_f]``, ``u = (-sin psi cos theta,
    cos psi cos theta, sin theta)`` the forward axis, ``psi(t) = psi0 + integral of wz`` and
    ``theta = theta0``. ``v(t)`` and ``wz(t)`` are the usable ``encoder``/``doppler`` and
    ``gyro`` readings in ``[t0, t_f]``, interpolated linearly and held before the first and
    after the last (the initial ``v0``, ``wz0`` without any), integrated by trapezoids on a grid
    of at most :data:`DEAD_RECKONING_STEP_S` through the readings; the encoder's lateral offset
    is neglected. Its covariance is the linearisation of ``r0 = r_f - D(x0)`` in the initial
    speed, pitch, yaw and rate, each error taken as common to the whole interval (a speed or rate
    error of one sigma throughout): ``P_rr += J P J^T``, ``P_rs = -J P_ss``, with
    ``J = dD/d(v, theta, psi, wz)``, plus, per axis, ``(a_max g^2 / 2)^2`` for the unmodelled
    acceleration over ``g``, the time of ``[t0, t_f]`` that no speed reading spans (all of it
    without one). The record of such a position component adds ``dead_reckoned_m`` (that
    component of ``D``). Speed, attitude and rate readings are taken as they are, whenever
    they come.

    Without a yaw reading (no compass, no AHRS yaw), the yaw and the position come from the
    **course** of the first position fixes (``gps``, then ``survey``): the usable fixes from the
    first one ``a`` to the first one ``b`` at least ``course_baseline_m`` from it are fitted along
    the path dead-reckoned from ``t0`` (as above, at yaw 0, with the antenna's lever arm turned by
    the path's yaw, ``d_i``): ``f_i = r0 + R(psi0) d_i + n_i``, ``R`` the rotation about the
    vertical, by weighted least squares (the closed-form Procrustes solution, then Gauss-Newton
    steps with each fix's per-axis variance). The fit's covariance ``N^-1`` (``N = sum J_i^T W_i
    J_i``) gives ``x, y, yaw`` and their correlations; a common error of the speed, pitch or rate
    moves the path and the fit with it (``d theta / d q = N^-1 sum J_i^T W_i R d(d_i)/dq``), kept
    as correlations with those states. The unmodelled acceleration over time no speed reading
    spans is, for the part every fix shares (a gap at the start), the start's own position
    variance and, for the rest, each fix's. When fixes have a height, ``z`` at ``t0`` is the
    weighted mean of their ``f_z - d_z``. Without a gyro the path does not turn (the configured rate,
    with its sigma). Without a speed reading up to fix ``b`` there is no path: the yaw is the
    chord's, ``atan2(-dx, dy)`` from ``a`` to ``b``, less the rate's turn from ``t0`` to the middle
    of the two, with variance ``(s_a^2 + s_b^2) / L^2 + P_wz (t_m - t0)^2``; only ``b`` is consumed,
    and the position comes from the first fix as above (``method`` ``"chord"``, else ``"fit"``). Every fitted fix is consumed; the records of the fitted states name their
    source ``"<sensor> course"``, the yaw's adds ``baseline_m`` (from ``a`` to ``b``),
    ``t_last`` (of ``b``), ``n_fixes`` and ``rms_m`` (the fit's horizontal residual).

numpy only; the readings are converted and given sigmas by the models' ``convert`` and
``noise_sigma`` before they get here (:func:`kalnav_cli.pipeline.measurements`).
"""

from dataclasses import dataclass

import numpy as np

from kalnav_cli.core.state import N_STATES, PITCH, POSITION, ROLL, STATE_NAMES, V, WZ, X, Y, YAW, Z
from kalnav_cli.models.dispatch import measure
from kalnav_cli.models.registry import SENSOR_TYPES

#: The values of ``filter.init``.
MODES = ("absolute", "relative", "first-readings")

#: Order in which "first-readings" sets the states: directly measured ones before the position,
#: whose fixes depend on the attitude through the lever arm.
FIRST_READINGS_ORDER = (V, PITCH, ROLL, YAW, WZ, X, Y, Z)

#: Longest step (s) of the grid on which the displacement before a late first fix is integrated.
DEAD_RECKONING_STEP_S = 0.05


@dataclass(frozen=True)
class Initialisation:
    """The filter's start.

    Attributes
    ----------
    x0 : numpy.ndarray, shape (8,)
        Initial state (SI units, radians).
    P0 : numpy.ndarray, shape (8, 8)
        Initial covariance.
    used : numpy.ndarray of int
        Indices (into the readings given) of the readings that set states, sorted.
    record : dict
        ``{"mode": ..., "states": {name: {"from", "t", "value", "sigma"}}}`` for the manifest and
        summary: ``from`` is ``"config"``, ``"relative"`` or the name of the sensor whose reading
        set the state, ``t`` the time of that reading (``t0`` otherwise), ``value`` and ``sigma``
        in SI units and radians.
    """

    x0: np.ndarray
    P0: np.ndarray
    used: np.ndarray
    record: dict


def initial_estimate(mode, x_config, P_config, t, sensor, z, sigma, usable, sensors, a_max_mps2,
                     course_baseline_m=20.0) -> Initialisation:
    """Initial state and covariance of a replay (see the module docstring).

    Parameters
    ----------
    mode : str
        One of :data:`MODES`.
    x_config : numpy.ndarray, shape (8,)
        ``[filter.initial]`` state.
    P_config : numpy.ndarray, shape (8, 8)
        ``[filter.initial]`` covariance (diagonal).
    t : numpy.ndarray, shape (n,)
        Event times (s), in event order; ``t[0]`` is the start of the run.
    sensor : numpy.ndarray of int, shape (n,)
        Sensor index of each reading.
    z, sigma : numpy.ndarray, shape (n, 3)
        Converted readings and their sigmas (NaN absent).
    usable : numpy.ndarray of bool, shape (n,)
        Readings the replay would apply (not withheld, disabled or duplicate).
    sensors : SensorTable
        The configured sensors (``names``, ``types``, ``code``, ``params``;
        :class:`kalnav_cli.pipeline.SensorTable`).
    a_max_mps2 : float
        Largest acceleration of the vehicle (m/s^2), for a fix later than ``t[0]``.
    course_baseline_m : float
        Shortest chord (m) of the fixes whose course gives the yaw when no reading measures it.

    Returns
    -------
    Initialisation
    """
    t0 = float(t[0])
    x0 = np.array(x_config, dtype=float)
    P0 = np.array(P_config, dtype=float)
    source = ["config"] * N_STATES
    t_set = [t0] * N_STATES
    used = []
    course = None
    dead_reckoned = {}
    if mode == "relative":
        x0[POSITION] = 0.0
        P0[POSITION, :] = 0.0
        P0[:, POSITION] = 0.0
        source[POSITION] = ["relative"] * 3
    elif mode == "first-readings":
        course_wanted = False
        for k in FIRST_READINGS_ORDER:
            if k == X and course_wanted:
                # speed, attitude and rate are set: the first fixes' course gives the yaw, and
                # the same fit the horizontal position (and z when they have it)
                course = _course_fit(t, sensor, z, sigma, usable, sensors, x0, P0, a_max_mps2, course_baseline_m)
                if course is not None:
                    for j in course["states"]:
                        source[j], t_set[j] = f"{course['sensor']} course", course["t_first"]
                    used.extend(course["fixes"])
            if course is not None and k in course["states"]:
                continue
            found = _first_reading(STATE_NAMES[k], sensor, z, sigma, usable, sensors)
            if found is None and k == YAW:
                course_wanted = True
                continue
            if found is None:
                continue
            e, c = found
            s = sensor[e]
            H = np.zeros(N_STATES)
            h = measure(sensors.code[s], c, x0, sensors.params[s], H)
            # h(x) = x_k + c(x) with unit slope: x_k = z - c(x0) = z - (h(x0) - x_k)
            x0[k] = z[e, c] - (h - x0[k])
            others = np.arange(N_STATES) != k
            # var = sigma_z^2 + sum_{j != k} H_j^2 P_jj
            variance = sigma[e, c] ** 2 + np.sum(H[others] ** 2 * np.diag(P0)[others])
            P0[k, :] = P0[:, k] = 0.0
            P0[k, k] = variance
            source[k], t_set[k] = sensors.names[s], float(t[e])
            used.append(e)
        fitted = course["states"] if course is not None else []
        late = [k for k in range(X, Z + 1) if source[k] != "config" and t_set[k] > t0 and k not in fitted]
        dead_reckoned = _back_to_start(x0, P0, late, [t_set[k] for k in late], t, sensor, z, usable, sensors,
                                       a_max_mps2)
    states = {
        name: {"from": source[k], "t": t_set[k], "value": float(x0[k]), "sigma": float(np.sqrt(P0[k, k]))}
        for k, name in enumerate(STATE_NAMES)
    }
    if course is not None:
        states["yaw"] |= {key: course[key] for key in ("method", "baseline_m", "t_last", "n_fixes", "rms_m")}
    for k, moved_m in dead_reckoned.items():
        states[STATE_NAMES[k]]["dead_reckoned_m"] = moved_m
    return Initialisation(x0, P0, np.unique(np.array(used, dtype=np.int64)), {"mode": mode, "states": states})


def _first_reading(state_name, sensor, z, sigma, usable, sensors):
    """``(reading, component)`` of the first usable reading measuring ``state_name``, or None."""
    component = np.array([
        SENSOR_TYPES[type_name].fields.index(state_name) if state_name in SENSOR_TYPES[type_name].fields else -1
        for type_name in sensors.types
    ])
    c = component[sensor]
    rows = np.arange(sensor.size)
    measured = c >= 0
    value = np.where(measured, z[rows, c], np.nan)
    value_sigma = np.where(measured, sigma[rows, c], np.nan)
    candidates = usable & measured & np.isfinite(value) & np.isfinite(value_sigma)
    if not candidates.any():
        return None
    e = int(np.argmax(candidates))
    return e, int(c[e])


def _course_fit(t, sensor, z, sigma, usable, sensors, x0, P0, a_max_mps2, baseline_m):
    """Yaw and position at ``t[0]`` fitted to the first fixes (module docstring), set in ``x0``
    and ``P0`` in place; the fit's account, or None when no two usable fixes of one sensor (gps
    first, then survey) are ``baseline_m`` apart."""
    for type_name in ("gps", "survey"):
        for s in (i for i, name in enumerate(sensors.types) if name == type_name):
            fixes = np.flatnonzero(usable & (sensor == s) & np.isfinite(z[:, :2]).all(axis=1)
                                   & np.isfinite(sigma[:, :2]).all(axis=1))
            if fixes.size < 2:
                continue
            a = fixes[0]
            far = np.flatnonzero(np.hypot(z[fixes, 0] - z[a, 0], z[fixes, 1] - z[a, 1]) >= baseline_m)
            if far.size:
                chosen = fixes[:far[0] + 1]
                fitted = _fit_start(t, sensor, z, sigma, usable, sensors, x0, P0, a_max_mps2, chosen, s)
                if fitted is not None:
                    return fitted
                # no path to fit along: the chord of the first and the last fix
                return _chord_start(t, sensor, z, sigma, usable, sensors, x0, P0, chosen[0], chosen[-1], s)
    return None


def _chord_start(t, sensor, z, sigma, usable, sensors, x0, P0, a, b, s):
    """Yaw at ``t[0]`` from the chord of fixes ``a`` and ``b`` of sensor ``s`` (no speed reading
    to dead-reckon a path by; module docstring), set in ``x0`` and ``P0``; the account."""
    dx, dy = z[b, 0] - z[a, 0], z[b, 1] - z[a, 1]
    length = float(np.hypot(dx, dy))
    # Kelly's yaw of the direction (dx, dy): (-sin psi, cos psi) = (dx, dy) / L
    psi_chord = np.arctan2(-dx, dy)
    across = np.array([-dy, dx]) / length
    # variance of the chord's direction: the fixes' variances across it over L^2
    chord_variance = (np.sum((across * sigma[a, :2]) ** 2) + np.sum((across * sigma[b, :2]) ** 2)) / length**2
    t0, t_mid = float(t[0]), 0.5 * (float(t[a]) + float(t[b]))
    rates = _readings(("gyro",), sensor, z, usable, sensors)
    grid = np.concatenate(([t0], t[rates][(t[rates] > t0) & (t[rates] < t_mid)], [t_mid]))
    # turn = integral of wz from t0 to t_m (through the gyro readings; the initial rate without)
    turn = float(np.trapezoid(np.interp(grid, t[rates], z[rates, 0]) if rates.size else np.full(grid.size, x0[WZ]),
                              grid))
    # yaw(t0) = psi_chord - turn;  sigma^2 = (s_a^2 + s_b^2) / L^2 + (sigma_w (t_m - t0))^2
    x0[YAW] = float(np.angle(np.exp(1j * (psi_chord - turn))))
    P0[YAW, :] = P0[:, YAW] = 0.0
    P0[YAW, YAW] = chord_variance + P0[WZ, WZ] * (t_mid - t0) ** 2
    return {"sensor": sensors.names[s], "states": [YAW], "fixes": [int(b)], "method": "chord",
            "t_first": float(t[a]), "t_last": float(t[b]), "n_fixes": 2, "baseline_m": length, "rms_m": None}


def _fit_start(t, sensor, z, sigma, usable, sensors, x0, P0, a_max_mps2, fixes, s):
    """Fit ``(x, y, yaw)`` at ``t[0]`` (and ``z`` when fixes have it) to ``fixes`` of sensor
    ``s`` along the dead-reckoned path; set them and their covariance in ``x0``, ``P0`` and
    return the account. None, changing nothing, when there is no path to fit along: no speed
    reading up to the last fix, or a path from the first fix to the last under half the fixes'
    own distance (speeds that do not show the motion the fixes do).

    With ``d_i`` the path from ``t0`` to fix ``i`` at yaw 0 plus the antenna's lever arm there,
    fix ``i`` is ``f_i = r0 + R(psi0) d_i + n_i`` (``R`` the rotation about the vertical);
    weighted least squares (Procrustes, then Gauss-Newton with each fix's per-axis variance plus
    the unmodelled acceleration over the time no speed reading spans) gives ``r0, psi0`` and
    their covariance ``N^-1``, ``N = sum J_i^T W_i J_i``, ``J_i = [-I, -R'(psi0) d_i]``. A common
    error of the speed, pitch or rate moves the path, and the fit with it:
    ``d theta / d q = N^-1 sum J_i^T W_i R d(d_i)/dq``, kept as correlations with those states.
    """
    t0 = float(t[0])
    speeds = _readings(("encoder", "doppler"), sensor, z, usable, sensors)
    if not np.any(t[speeds] <= t[fixes[-1]]):
        return None
    rates = _readings(("gyro",), sensor, z, usable, sensors)
    at_zero = x0.copy()
    at_zero[YAW] = 0.0
    D, J_path, turn, uncovered_s = _path(t0, t[fixes], at_zero, t[speeds], z[speeds, 0], t[rates], z[rates, 0])
    has_z = np.isfinite(z[fixes, 2]) & np.isfinite(sigma[fixes, 2])
    # the antenna's offset from the state point at each fix, at yaw 0 (the model's own h at r = 0)
    d = D.copy()
    H = np.zeros(N_STATES)
    for i in range(fixes.size):
        pose = at_zero.copy()
        pose[POSITION] = 0.0
        pose[YAW] = turn[i]
        for c in range(3):
            d[i, c] += measure(sensors.code[s], c, pose, sensors.params[s], H)
    f = z[fixes]
    if np.hypot(*(d[-1, :2] - d[0, :2])) < 0.5 * np.hypot(*(f[-1, :2] - f[0, :2])):
        return None
    # the unmodelled acceleration a_max g^2 / 2 over the time g no speed reading spans: the part
    # every fix shares (a gap at the start) moves the whole path, so it goes onto the start; the
    # rest onto each fix's variance per axis
    shared_s = float(uncovered_s.min())
    variance = sigma[fixes] ** 2 + (0.5 * a_max_mps2 * (uncovered_s[:, None] - shared_s) ** 2) ** 2
    weight = 1.0 / variance
    psi0, r0, N = _procrustes(f[:, :2], d[:, :2], weight[:, :2])
    cov = np.linalg.inv(N)
    R = _rotation(psi0)
    # sensitivities of (x, y, psi0) to a common error of the speed, the pitch and the rate
    states = [X, Y, YAW]
    A = np.eye(N_STATES)
    A[states, :] = 0.0
    for q in (V, PITCH, WZ):
        moved = np.zeros(3)
        for i in range(fixes.size):
            moved += _fit_jacobian(d[i, :2], psi0).T @ (weight[i, :2] * (R @ J_path[i, :2, q]))
        A[states, q] = cov @ moved
    x0[X], x0[Y], x0[YAW] = r0[0], r0[1], float(np.angle(np.exp(1j * psi0)))
    blocks = [(states, cov)]
    if has_z.any():
        # z0 = weighted mean of f_z - d_z over the fixes with a height: d z0 / d q = -sum w d(d_z)/dq / sum w
        w_z = np.where(has_z, weight[:, 2], 0.0)
        x0[Z] = float(np.sum(w_z * np.where(has_z, f[:, 2] - d[:, 2], 0.0)) / np.sum(w_z))
        A[Z, :] = 0.0
        for q in (V, PITCH, WZ):
            A[Z, q] = -float(np.sum(w_z * J_path[:, 2, q]) / np.sum(w_z))
        blocks.append(([Z], np.array([[1.0 / np.sum(w_z)]])))
        states = states + [Z]
    # P0 <- A P0 A^T + the fit's own covariance on the fitted states
    P0[:, :] = A @ P0 @ A.T
    for rows, block in blocks:
        P0[np.ix_(rows, rows)] += block
    for k in states:
        if k != YAW:
            P0[k, k] += (0.5 * a_max_mps2 * shared_s**2) ** 2
    P0[:, :] = 0.5 * (P0 + P0.T)  # exactly symmetric
    residual = f[:, :2] - (r0 + d[:, :2] @ R.T)
    return {"sensor": sensors.names[s], "states": states, "fixes": [int(e) for e in fixes], "method": "fit",
            "t_first": float(t[fixes[0]]), "t_last": float(t[fixes[-1]]), "n_fixes": int(fixes.size),
            "baseline_m": float(np.hypot(*(f[-1, :2] - f[0, :2]))),
            "rms_m": float(np.sqrt(np.mean(np.sum(residual**2, axis=1))))}


def _rotation(psi):
    """Rotation about the vertical by ``psi`` (2, 2): Kelly's forward axis at yaw ``a`` to that at ``a + psi``."""
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, -s], [s, c]])


def _fit_jacobian(d_i, psi):
    """``J_i = d r_i / d(r0, psi) = [-I, -R'(psi) d_i]`` (2, 3) of the residual
    ``r_i = f_i - r0 - R(psi) d_i``; ``R' = d R / d psi``."""
    c, s = np.cos(psi), np.sin(psi)
    dR = np.array([[-s, -c], [c, -s]])
    return np.column_stack((-np.eye(2), -dR @ d_i))


def _procrustes(f, d, weight, iterations=3):
    """Weighted fit of ``f_i = r0 + R(psi) d_i`` (points (m, 2), per-axis weights (m, 2)):
    ``(psi, r0, N)`` with ``N`` the information of ``(r0, psi)`` (3, 3). Start: the closed form
    with each point's mean weight; then Gauss-Newton steps with the per-axis weights."""
    w = weight.mean(axis=1)
    f_mean, d_mean = (np.sum(w[:, None] * p, axis=0) / np.sum(w) for p in (f, d))
    fc, dc = f - f_mean, d - d_mean
    # psi = atan2(sum w (d x f), sum w (d . f)) of the centred points
    psi = float(np.arctan2(np.sum(w * (dc[:, 0] * fc[:, 1] - dc[:, 1] * fc[:, 0])), np.sum(w * np.sum(dc * fc, axis=1))))
    r0 = f_mean - _rotation(psi) @ d_mean
    N, g = _normal_equations(f, d, weight, r0, psi)
    for _ in range(iterations):
        # Gauss-Newton: minimise sum r_i^T W_i r_i, r_i = f_i - r0 - R(psi) d_i
        step = -np.linalg.solve(N, g)
        r0, psi = r0 + step[:2], psi + step[2]
        N, g = _normal_equations(f, d, weight, r0, psi)
    return psi, r0, N


def _normal_equations(f, d, weight, r0, psi):
    """``N = sum J_i^T W_i J_i`` and ``g = sum J_i^T W_i r_i`` of :func:`_procrustes` at
    ``(r0, psi)`` (:func:`_fit_jacobian`)."""
    R = _rotation(psi)
    N, g = np.zeros((3, 3)), np.zeros(3)
    for i in range(f.shape[0]):
        J_i = _fit_jacobian(d[i], psi)
        r_i = f[i] - r0 - R @ d[i]
        N += J_i.T @ (weight[i][:, None] * J_i)
        g += J_i.T @ (weight[i] * r_i)
    return N, g


def _back_to_start(x0, P0, late, t_fix, t, sensor, z, usable, sensors, a_max_mps2) -> dict:
    """Move the position components ``late``, set by fixes at ``t_fix`` after ``t[0]``, back to
    ``t[0]`` along the dead-reckoned displacement, with its covariance (module docstring); in
    place. Returns ``{component: displacement (m)}``."""
    t0 = float(t[0])
    speeds = _readings(("encoder", "doppler"), sensor, z, usable, sensors)
    rates = _readings(("gyro",), sensor, z, usable, sensors)
    A = np.eye(N_STATES)
    added = np.zeros(N_STATES)
    moved = {}
    for k, t_f in zip(late, t_fix):
        D, J, _, uncovered = _path(t0, [t_f], x0, t[speeds], z[speeds, 0], t[rates], z[rates, 0])
        D, J, uncovered_s = D[0], J[0], uncovered[0]
        # r0 = r_f - D(x0): the component's row of the map from (r_f, x0) to (r0, x0)
        x0[k] -= D[k - X]
        A[k] -= J[k - X]
        # unmodelled acceleration over the time no speed reading spans: a_max g^2 / 2
        added[k] = (0.5 * a_max_mps2 * uncovered_s**2) ** 2
        moved[k] = float(D[k - X])
    # P0 <- A P0 A^T + diag(added): P_rr + J P_ss J^T, P_rs = -J P_ss
    P0[:, :] = A @ P0 @ A.T + np.diag(added)
    P0[:, :] = 0.5 * (P0 + P0.T)  # exactly symmetric
    return moved


def _readings(type_names, sensor, z, usable, sensors) -> np.ndarray:
    """Indices of the usable readings with a finite first component of sensors of ``type_names``."""
    chosen = [i for i, name in enumerate(sensors.types) if name in type_names]
    return np.flatnonzero(usable & np.isin(sensor, chosen) & np.isfinite(z[:, 0]))


def _path(t0, t_ends, x0, t_speed, speed, t_rate, rate) -> tuple:
    """Dead-reckoned displacement from ``t0`` to each of ``t_ends``, and its Jacobian.

    Parameters
    ----------
    t0 : float
        Start (s).
    t_ends : numpy.ndarray, shape (m,)
        Ends (s), each >= ``t0``.
    x0 : numpy.ndarray, shape (8,)
        Initial state (speed, pitch, yaw and rate used where readings are absent).
    t_speed, speed : numpy.ndarray, shape (k,)
        Speed readings (s, m/s), in time order.
    t_rate, rate : numpy.ndarray, shape (q,)
        Rate readings (s, rad/s), in time order.

    Returns
    -------
    D : numpy.ndarray, shape (m, 3)
        Nav-frame displacement (m).
    J : numpy.ndarray, shape (m, 3, 8)
        ``dD/dx0``: columns v, pitch, yaw, wz (a common speed error, the pitch, the initial yaw,
        a common rate error); the others zero.
    psi : numpy.ndarray, shape (m,)
        Yaw at each end (rad, not wrapped).
    uncovered_s : numpy.ndarray, shape (m,)
        Time of ``[t0, t_end]`` outside the span of the speed readings in it (s).
    """
    t_ends = np.asarray(t_ends, dtype=float)
    t_max = float(t_ends.max())
    inside_speed = (t_speed >= t0) & (t_speed <= t_max)
    inside_rate = (t_rate >= t0) & (t_rate <= t_max)
    n = int(np.ceil((t_max - t0) / DEAD_RECKONING_STEP_S)) + 1
    grid = np.unique(np.concatenate((np.linspace(t0, t_max, n), t_ends, t_speed[inside_speed], t_rate[inside_rate])))
    ends = np.searchsorted(grid, t_ends)
    v = np.interp(grid, t_speed, speed) if t_speed.size else np.full(grid.size, x0[V])
    wz = np.interp(grid, t_rate, rate) if t_rate.size else np.full(grid.size, x0[WZ])
    # psi(t) = psi0 + integral of wz from t0 to t (trapezoids)
    psi = x0[YAW] + _integral(wz, grid)
    heading = np.stack((-np.sin(psi), np.cos(psi)))              # horizontal forward axis at pitch 0
    across = np.stack((-np.cos(psi), -np.sin(psi)))              # its derivative in psi
    cth, sth = np.cos(x0[PITCH]), np.sin(x0[PITCH])
    # D_h = cos(theta) integral of v (-sin psi, cos psi) dt; D_z = sin(theta) integral of v dt
    path_h = _integral(v * heading, grid)[:, ends]
    path = _integral(v, grid)[ends]
    D = np.column_stack((cth * path_h[0], cth * path_h[1], sth * path))
    J = np.zeros((t_ends.size, 3, N_STATES))
    # dD/dv (common speed error) = integral of u dt
    J[:, :2, V] = cth * _integral(heading, grid)[:, ends].T
    J[:, 2, V] = sth * (t_ends - t0)
    J[:, :, PITCH] = np.column_stack((-sth * path_h[0], -sth * path_h[1], cth * path))
    # dD/dpsi0 = cos(theta) integral of v (-cos psi, -sin psi) dt
    J[:, :2, YAW] = cth * _integral(v * across, grid)[:, ends].T
    # dD/dwz (common rate error, psi shifted by dw (t - t0)) = cos(theta) integral of v (t - t0) (-cos psi, -sin psi) dt
    J[:, :2, WZ] = cth * _integral(v * (grid - t0) * across, grid)[:, ends].T
    uncovered_s = np.empty(t_ends.size)
    for i, t_end in enumerate(t_ends):
        spanned = t_speed[(t_speed >= t0) & (t_speed <= t_end)]
        uncovered_s[i] = (t_end - t0) - (float(spanned[-1] - spanned[0]) if spanned.size else 0.0)
    return D, J, psi[ends], uncovered_s


def _integral(y, grid):
    """Trapezoid integral of ``y`` (..., g) from ``grid[0]`` to each grid point, shape (..., g)."""
    steps = 0.5 * (y[..., 1:] + y[..., :-1]) * np.diff(grid)
    return np.concatenate((np.zeros(y.shape[:-1] + (1,)), np.cumsum(steps, axis=-1)), axis=-1)
