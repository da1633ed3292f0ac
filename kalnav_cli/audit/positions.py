"""Audit check of position fixes (GPS, survey): jumps no vehicle could make.

``position_jump``
    Consecutive fixes (horizontal x, y) further apart than ``v_lim dt + allowance``:
    ``v_lim = JUMP_SPEED_FACTOR x`` (3 x) the fastest measured speed (the
    ``JUMP_SPEED_PERCENTILE`` (99.5th) percentile of |v| over the encoder and Doppler readings,
    so that a speed outlier does not blind the check), or ``JUMP_SPEED_NO_SENSOR_MPS``
    (70 m/s) without speed sensors; ``allowance = JUMP_NOISE_SIGMAS x sqrt(2) x sigma``
    (5 sigma of the difference of two fixes; sigma the larger horizontal sigma of the sensor's
    noise model), so that noise at walking pace is no jump. A fix off from both of its
    neighbours is reported as an outlier fix, a lone implausible interval as a jump that
    stays. Warning listing times and distances.
"""

import math

import numpy as np

from kalnav_cli.audit.findings import finding, listed
from kalnav_cli.audit.motion import SPEED_TYPES
from kalnav_cli.models.dispatch import MODEL_MODULES

POSITION_TYPES = ("gps", "survey")

JUMP_SPEED_FACTOR = 3.0
JUMP_SPEED_PERCENTILE = 99.5
JUMP_SPEED_NO_SENSOR_MPS = 70.0
JUMP_NOISE_SIGMAS = 5.0

THRESHOLDS = {"jump_speed_factor": JUMP_SPEED_FACTOR, "jump_speed_percentile": JUMP_SPEED_PERCENTILE,
              "jump_speed_no_sensor_mps": JUMP_SPEED_NO_SENSOR_MPS, "jump_noise_sigmas": JUMP_NOISE_SIGMAS}


def position_findings(audit) -> list:
    """Every finding of this module for an :class:`~kalnav_cli.audit.readings.AuditLog`."""
    speeds = [np.abs(s.z[:, 0][np.isfinite(s.z[:, 0])]) for s in audit.of_types(SPEED_TYPES, min_readings=1)]
    speeds = np.concatenate(speeds) if speeds else np.zeros(0)
    if speeds.size:
        v_max = float(np.percentile(speeds, JUMP_SPEED_PERCENTILE))
        v_lim = JUMP_SPEED_FACTOR * v_max
        basis = (f"{JUMP_SPEED_FACTOR:g} x the fastest measured speed {v_max:.1f} m/s "
                 f"({JUMP_SPEED_PERCENTILE:g}th percentile)")
    else:
        v_lim = JUMP_SPEED_NO_SENSOR_MPS
        basis = "no speed sensor"
    return [f for stream in audit.of_types(POSITION_TYPES) for f in _jumps(stream, v_lim, basis)]


def _jumps(stream, v_lim: float, basis: str) -> list:
    ok = np.isfinite(stream.z[:, 0]) & np.isfinite(stream.z[:, 1])
    t, x, y = stream.t[ok], stream.z[ok, 0], stream.z[ok, 1]
    if t.size < 2:
        return []
    model = MODEL_MODULES[stream.type]
    sigma = max(float(np.max(model.noise_sigma(x, stream.params, component))) for component in (0, 1))
    # the difference of two fixes has sigma sqrt(2) sigma per axis
    allowance = JUMP_NOISE_SIGMAS * math.sqrt(2.0) * sigma
    distance = np.hypot(np.diff(x), np.diff(y))
    dt = np.diff(t)
    bad = distance > v_lim * dt + allowance
    evidence, first, i = [], None, 0
    while i < bad.size:
        if bad[i]:
            outlier = i + 1 < bad.size and bad[i + 1]
            kind = "an outlier fix, back at the next" if outlier else "a jump that stays"
            evidence.append(f"{t[i + 1]:.3f} s: {distance[i]:.1f} m from the fix {dt[i]:.3g} s before ({kind})")
            first = t[i + 1] if first is None else first
            i += 1 if outlier else 0
        i += 1
    if not evidence:
        return []
    message = (f"{len(evidence)} fix(es) moved more than plausible (limit {v_lim:.1f} m/s: {basis}; plus "
               f"{allowance:.1f} m of noise): {listed(evidence)}")
    return [finding("warning", stream.name, "position_jump", message, float(np.max(distance / dt)), v_lim, first)]
