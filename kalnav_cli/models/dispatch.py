"""Model functions by sensor type: the module of each type and the replay loop's dispatch.

Every model module defines the same functions (see :mod:`kalnav_cli.models.encoder`):
``from_config, convert, correct, noise_sigma`` (vectorised, used before the loop) and
``predict, jacobian`` (one reading, used inside the loop); steering adds ``applicable``.
"""

import numpy as np

from kalnav_cli.core.jit import jit
from kalnav_cli.errors import ModelError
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
MAX_PARAMS = 9

assert set(MODEL_MODULES) == set(SENSOR_TYPES)


def filter_readings(type_name: str, sensor_name: str, raw, params) -> np.ndarray:
    """Raw readings (n, 3) as the filter sees them: the model's ``convert`` (units, slant,
    heading convention, steering ratio), then its ``correct`` (the calibration keys).

    Raises
    ------
    ModelError
        A reading the calibration cannot invert, its message prefixed with ``sensors.<name>``.
    """
    module = MODEL_MODULES[type_name]
    try:
        return module.correct(module.convert(raw, params), params)
    except ModelError as err:
        raise ModelError(f"sensors.{sensor_name}: {err}") from None


def sensor_parameters(type_name: str, params: dict, wheelbase_m: float) -> np.ndarray:
    """Parameter vector of a sensor, padded to :data:`MAX_PARAMS`, shape (MAX_PARAMS,)."""
    values = MODEL_MODULES[type_name].from_config(params, wheelbase_m)
    out = np.zeros(MAX_PARAMS)
    out[: len(values)] = values
    return out


@jit
def measure(code, component, x, params, H):
    """Predicted measurement of one component, with its Jacobian row written into ``H``.

    Parameters
    ----------
    code : int
        Sensor type code (:mod:`kalnav_cli.models.registry`).
    component : int
        Index into the type's fields.
    x : numpy.ndarray, shape (8,)
    params : numpy.ndarray, shape (MAX_PARAMS,)
    H : numpy.ndarray, shape (8,)
        Filled with the Jacobian row.

    Returns
    -------
    float
        ``h(x)`` of that component.
    """
    # A plain if-chain on the integer code: it compiles into the replay loop as it is.
    if code == ENCODER:
        encoder.jacobian(x, params, component, H)
        return encoder.predict(x, params, component)
    if code == DOPPLER:
        doppler.jacobian(x, params, component, H)
        return doppler.predict(x, params, component)
    if code == STEERING:
        steering.jacobian(x, params, component, H)
        return steering.predict(x, params, component)
    if code == GYRO:
        gyro.jacobian(x, params, component, H)
        return gyro.predict(x, params, component)
    if code == COMPASS:
        compass.jacobian(x, params, component, H)
        return compass.predict(x, params, component)
    if code == AHRS:
        ahrs.jacobian(x, params, component, H)
        return ahrs.predict(x, params, component)
    if code == GPS:
        gps.jacobian(x, params, component, H)
        return gps.predict(x, params, component)
    if code == SURVEY:
        survey.jacobian(x, params, component, H)
        return survey.predict(x, params, component)
    raise ValueError("unknown sensor type code")


@jit
def usable(code, x, params):
    """Whether a reading can be used at state ``x``; only steering has a discard rule (SPEC 6.5)."""
    if code == STEERING:
        return steering.applicable(x, params)
    return True
