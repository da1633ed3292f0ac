"""Model functions by sensor type: the module of each type and the replay loop's dispatch.

Every model module defines the same functions (see :mod:`kalnav_cli.models.encoder`):
``from_config, convert, noise_sigma`` (vectorised, used before the loop) and
``predict, jacobian`` (one reading, used inside the loop); steering adds ``applicable``.
"""

import numpy as np

from kalnav_cli.models import ahrs, compass, doppler, encoder, gps, gyro, steering, survey
from kalnav_cli.models.registry import AHRS, COMPASS, DOPPLER, ENCODER, GPS, GYRO, STEERING, SURVEY, SENSOR_TYPES

#: Model module of each sensor type name.
MODEL_MODULES = {
    "encoder": encoder,
    "doppler": doppler,
    "steering": steering,
    "gyro": gyro,
    "compass": compass,
    "ahrs": ahrs,
    "gps": gps,
    "survey": survey,
}

#: Width of the per-sensor parameter vectors handed to the loop.
MAX_PARAMS = 8

assert set(MODEL_MODULES) == set(SENSOR_TYPES)


def sensor_parameters(type_name: str, params: dict, wheelbase_m: float) -> np.ndarray:
    """Parameter vector of a sensor, padded to :data:`MAX_PARAMS`, shape (MAX_PARAMS,)."""
    values = MODEL_MODULES[type_name].from_config(params, wheelbase_m)
    out = np.zeros(MAX_PARAMS)
    out[: len(values)] = values
    return out


def measure(code: int, component: int, x: np.ndarray, params: np.ndarray):
    """Predicted measurement and Jacobian row of one component.

    Parameters
    ----------
    code : int
        Sensor type code (:mod:`kalnav_cli.models.registry`).
    component : int
        Index into the type's fields.
    x : numpy.ndarray, shape (8,)
    params : numpy.ndarray, shape (MAX_PARAMS,)

    Returns
    -------
    h : float
    H : numpy.ndarray, shape (8,)
    """
    # A plain if-chain on the integer code, so that the replay loop compiles without a rewrite.
    if code == ENCODER:
        return encoder.predict(x, params, component), encoder.jacobian(x, params, component)
    if code == DOPPLER:
        return doppler.predict(x, params, component), doppler.jacobian(x, params, component)
    if code == STEERING:
        return steering.predict(x, params, component), steering.jacobian(x, params, component)
    if code == GYRO:
        return gyro.predict(x, params, component), gyro.jacobian(x, params, component)
    if code == COMPASS:
        return compass.predict(x, params, component), compass.jacobian(x, params, component)
    if code == AHRS:
        return ahrs.predict(x, params, component), ahrs.jacobian(x, params, component)
    if code == GPS:
        return gps.predict(x, params, component), gps.jacobian(x, params, component)
    if code == SURVEY:
        return survey.predict(x, params, component), survey.jacobian(x, params, component)
    raise ValueError("unknown sensor type code")


def usable(code: int, x: np.ndarray, params: np.ndarray) -> bool:
    """Whether a reading can be used at state ``x``; only steering has a discard rule (SPEC 6.5)."""
    if code == STEERING:
        return steering.applicable(x, params)
    return True
