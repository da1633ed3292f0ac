"""What the replay loop is told besides the readings: zero-velocity updates, the failure check,
the controller track, the pitch clamp and the yaw rate's gap noise, as plain arrays (SPEC 11.4,
11.5, 11.7).

The loop takes these as NumPy arrays with named slots, built here from plain values (the
pipeline reads them from the config); nothing in this module is compiled.
"""

import math

import numpy as np

from kalnav_cli.core.state import N_STATES, PITCH, ROLL, V, WZ, X, Y, YAW, Z

#: The states a reading of each sensor type measures directly. Two sensors that share one of
#: them are *peers*: the failure check judges a sensor against its peers, and ``reinitialise``
#: resets these states of the sensor that showed a divergence.
MEASURED_STATES = {
    "encoder": (V,),
    "doppler": (V,),
    "steering": (WZ,),
    "gyro": (WZ,),
    "compass": (YAW,),
    "ahrs": (PITCH, ROLL, YAW),
    "gps": (X, Y, Z),
    "survey": (X, Y, Z),
}

#: Sensor types whose readings are withheld in zero-velocity mode (SPEC 11.5); of these, the
#: speed sensors (those given a ``zupt_speed_mps`` threshold) also decide the mode.
ZUPT_WITHHELD_TYPES = ("encoder", "doppler", "steering")

#: Slots of the options vector.
(ZUPT_ON, ZUPT_DWELL_S, ZUPT_VAR_V, ZUPT_VAR_WZ, ZUPT_MAX_SILENCE_S,
 FAIL_ON, FAIL_CONSECUTIVE, FAIL_MIN_GATED_S, FAIL_WINDOW, FAIL_FRACTION, FAIL_RECOVERY, FAIL_INFLATE,
 FAIL_PROBATION_S, FAIL_PROBATION_PASSES, FAIL_JUMP_NIS, FAIL_JUMP_GAP_S, CONTROL_TAU_S, PITCH_LIMIT_RAD,
 RATE_GAP_S, RATE_GAP_Q_WZ) = range(20)
N_OPTIONS = 20

#: Divergence recoveries (``filter.failure.recovery``).
RECOVERY_INFLATE, RECOVERY_REINITIALISE = range(2)
RECOVERY_NAMES = ("inflate", "reinitialise")

#: Default pitch clamp (deg): the Euler rates and F divide by cos(pitch).
PITCH_LIMIT_DEG = 89.0


def loop_options(zupt=None, failure=None, control_tau_s=0.0, pitch_limit_deg=PITCH_LIMIT_DEG, rate_gap_s=0.0,
                 rate_gap_q_wz=0.0):
    """The options vector of the replay loop, shape (N_OPTIONS,).

    Parameters
    ----------
    zupt : mapping or None
        ``dwell_s``, ``sigma_speed_mps``, ``sigma_yaw_rate_degps``, ``max_silence_s``
        (``[filter.zupt]``); None
        turns zero-velocity updates off.
    failure : mapping or None
        ``max_consecutive_gated``, ``min_gated_s``, ``window_readings``, ``max_gated_fraction``,
        ``jump_nis``, ``jump_gap_s``, ``recovery``
        (a name of :data:`RECOVERY_NAMES`), ``inflate_factor``, ``probation_s``,
        ``probation_passes`` (``[filter.failure]``); None turns the failure check off.
    control_tau_s : float
        Time constant of the controller track (s); 0 = no track.
    pitch_limit_deg : float
        |pitch| is clamped to this after every prediction and update.
    rate_gap_s, rate_gap_q_wz : float
        A span predicted more than ``rate_gap_s`` (s) after the last reading applied of a sensor
        that measures wz gets the yaw-acceleration spectral density ``rate_gap_q_wz``
        (rad^2/s^3, :func:`~kalnav_cli.core.process_noise.yaw_acceleration_density`) instead of
        the process noise's; ``rate_gap_s`` = 0: never.
    """
    options = np.zeros(N_OPTIONS)
    if zupt is not None:
        options[ZUPT_ON] = 1.0
        options[ZUPT_DWELL_S] = zupt["dwell_s"]
        options[ZUPT_VAR_V] = zupt["sigma_speed_mps"] ** 2
        options[ZUPT_VAR_WZ] = math.radians(zupt["sigma_yaw_rate_degps"]) ** 2
        options[ZUPT_MAX_SILENCE_S] = zupt["max_silence_s"]
    if failure is not None:
        options[FAIL_ON] = 1.0
        options[FAIL_CONSECUTIVE] = failure["max_consecutive_gated"]
        options[FAIL_MIN_GATED_S] = failure["min_gated_s"]
        options[FAIL_WINDOW] = failure["window_readings"]
        options[FAIL_FRACTION] = failure["max_gated_fraction"]
        options[FAIL_RECOVERY] = RECOVERY_NAMES.index(failure["recovery"])
        options[FAIL_INFLATE] = failure["inflate_factor"]
        options[FAIL_PROBATION_S] = failure["probation_s"]
        options[FAIL_PROBATION_PASSES] = failure["probation_passes"]
        options[FAIL_JUMP_NIS] = failure["jump_nis"]
        options[FAIL_JUMP_GAP_S] = failure["jump_gap_s"]
    else:
        options[FAIL_WINDOW] = 1.0  # the loop's window buffers keep one column
    options[CONTROL_TAU_S] = control_tau_s
    options[PITCH_LIMIT_RAD] = math.radians(pitch_limit_deg)
    options[RATE_GAP_S] = rate_gap_s
    options[RATE_GAP_Q_WZ] = rate_gap_q_wz
    return options


def sensor_policy(types, zupt_speed_mps):
    """Per-sensor arrays of the loop for sensors of the given types.

    Parameters
    ----------
    types : sequence of str
        Sensor type of each sensor (the loop's sensor order).
    zupt_speed_mps : sequence of float
        Zero-velocity threshold of each sensor (m/s): a speed sensor votes "stopped" while
        |reading| is below it; NaN for sensors that are not speed sensors.

    Returns
    -------
    measured : numpy.ndarray of bool, shape (n_sensors, 8)
        The states each sensor measures (:data:`MEASURED_STATES`).
    zupt_speed : numpy.ndarray, shape (n_sensors,)
        The thresholds (NaN: no vote).
    zupt_withheld : numpy.ndarray of bool, shape (n_sensors,)
        Readings withheld in zero-velocity mode (:data:`ZUPT_WITHHELD_TYPES`).
    """
    measured = np.zeros((len(types), N_STATES), dtype=bool)
    for i, type_name in enumerate(types):
        measured[i, list(MEASURED_STATES[type_name])] = True
    zupt_speed = np.asarray(zupt_speed_mps, dtype=float).reshape(len(types))
    zupt_withheld = np.array([t in ZUPT_WITHHELD_TYPES for t in types], dtype=bool)
    return measured, zupt_speed, zupt_withheld
