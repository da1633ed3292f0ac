"""Calibration states: the config's ``[sensors.<name>.states.<state>]`` tables as the loop's
arrays (seed 5 "state vector augmentation", 15; SPEC 7).

Each state is appended after the 8 vehicle states, sensors in name order, and within a sensor
its scale error first, then the bias of each field in field order; a ramp model appends the
value and then its rate (``<state>_rate``). A state is named ``<sensor>.scale_error`` or
``<sensor>.bias_<field>`` in the output tables. Inside, values are SI and radians: a scale
error is a fraction, a bias is in the unit of its field (m/s, rad, rad/s, m). The measurement
model is ``z = (1 + k) h(x) + b`` (:mod:`kalnav_cli.models.augment`); the correlation models are
:mod:`kalnav_cli.core.correlation`'s.
"""

import math
from dataclasses import dataclass

import numpy as np

from kalnav_cli.config.schema import calibration_states
from kalnav_cli.core.correlation import (
    BLOCK_MODEL, BLOCK_PARAMS, BLOCK_START, BLOCK_WIDTH, MODEL_NAMES, MODEL_STATES, block_row, model_parameters,
    propagate_blocks, transition_terms,
)
from kalnav_cli.core.state import N_STATES
from kalnav_cli.models.augment import AUG_BIAS, AUG_SCALE, no_augmentation
from kalnav_cli.models.registry import SENSOR_TYPES

#: Factor from the user's unit of a state (the config's, :data:`~kalnav_cli.config.schema.BIAS_UNITS`)
#: to SI, and the SI unit.
_TO_SI = {"fraction": (1.0, "1"), "m/s": (1.0, "m/s"), "m": (1.0, "m"), "deg": (math.pi / 180.0, "rad"),
          "deg/s": (math.pi / 180.0, "rad/s")}

#: How a state of each user unit is shown in summaries and plots: factor from SI and unit.
#: A calibration state that ends more than this many of its model's sigmas from its prior gets a
#: warning (the two-sided 0.997 point of a normal, as the gates'): :meth:`Augmentation.warnings`.
PRIOR_Z_WARNING = 3.0

_DISPLAY = {"fraction": (100.0, "%"), "m/s": (1.0, "m/s"), "m": (1.0, "m"), "deg": (180.0 / math.pi, "deg"),
            "deg/s": (180.0 / math.pi, "deg/s")}


@dataclass(frozen=True)
class CalibrationState:
    """One appended state.

    Attributes
    ----------
    name : str
        Column name in the output tables, ``<sensor>.<state>`` (``encoder.scale_error``,
        ``compass.bias_yaw``, ``gyro.bias_wz_rate``).
    sensor : str
        The sensor it belongs to.
    unit : str
        SI unit (``"1"`` for a scale error; a rate state's is per second).
    display_factor : float
        Factor from SI to the unit it is shown in (100 for %, 180/pi for degrees).
    display_unit : str
        That unit (``"%"``, ``"deg"``, ``"deg/s"``, ``"m/s"``, ``"m"``; ``"/s"`` appended for a rate).
    model : str
        Its correlation model (:data:`~kalnav_cli.core.correlation.MODEL_NAMES`).
    """

    name: str
    sensor: str
    unit: str
    display_factor: float
    display_unit: str
    model: str


@dataclass(frozen=True)
class Augmentation:
    """The calibration states of a run and the loop's arrays for them.

    Attributes
    ----------
    states : tuple of CalibrationState
        In state-vector order (index ``8 + i``).
    x0 : numpy.ndarray, shape (m,)
        Initial values (SI).
    P0 : numpy.ndarray, shape (m, m)
        Initial covariance (diagonal).
    sensor_aug : numpy.ndarray of int64, shape (n_sensors, AUG_WIDTH)
        Each sensor's state indices (:func:`~kalnav_cli.models.augment.measure_reading`).
    blocks : numpy.ndarray, shape (n_blocks, BLOCK_WIDTH)
        The correlation model of each state or state pair
        (:func:`~kalnav_cli.core.correlation.propagate_blocks`).
    """

    states: tuple
    x0: np.ndarray
    P0: np.ndarray
    sensor_aug: np.ndarray
    blocks: np.ndarray

    @property
    def names(self) -> tuple:
        """The appended states' names, in state-vector order."""
        return tuple(state.name for state in self.states)

    def loop_arrays(self):
        """``(sensor_aug, blocks)`` for :func:`~kalnav_cli.replay.engine.run_filter`, or None
        when there are no calibration states."""
        return (self.sensor_aug, self.blocks) if self.states else None

    def extend(self, x0, P0):
        """The vehicle's initial state (8,) and covariance (8, 8) with the calibration states
        appended: (n,) and (n, n), uncorrelated."""
        m = len(self.states)
        P = np.zeros((N_STATES + m, N_STATES + m))
        P[:N_STATES, :N_STATES] = P0
        P[N_STATES:, N_STATES:] = self.P0
        return np.concatenate([x0, self.x0]), P

    def open_loop(self, span_s: float):
        """Mean (m,) and covariance (m, m) of the calibration states after ``span_s`` seconds
        without a reading: where their correlation models alone let them go from the prior
        (SPEC 7; ``x <- Phi x``, ``P <- Phi P Phi^T + Qd`` per block)."""
        n = N_STATES + len(self.states)
        P = np.zeros((n, n))
        P[N_STATES:, N_STATES:] = self.P0
        propagate_blocks(P, span_s, self.blocks)
        x = self.x0.copy()
        for row in self.blocks:
            model, a = int(row[BLOCK_MODEL]), int(row[BLOCK_START]) - N_STATES
            phi00, phi01, phi11 = transition_terms(model, row[BLOCK_PARAMS:], span_s)
            if MODEL_STATES[model] == 2:
                x[a], x[a + 1] = phi00 * x[a] + phi01 * x[a + 1], phi11 * x[a + 1]
            else:
                x[a] = phi00 * x[a]
        return x, P[N_STATES:, N_STATES:]

    def estimates(self, x, P, span_s: float) -> dict:
        """The calibration states of a state ``x`` (n,) with covariance ``P`` (n, n) at the end
        of a run of ``span_s`` seconds, in their display units: name -> ``value``, ``sigma``,
        ``initial``, ``initial_sigma``, ``unit``, ``scale_from_si`` (the factor from the tables'
        SI values to ``unit``), ``model``, ``sigma_ratio`` (final over initial sigma: near 1
        when the log did not determine the state) and ``prior_z``: how many of the model's own
        sigmas the value ended from where the model alone would have it
        (:meth:`open_loop`; beyond :data:`PRIOR_Z_WARNING` a warning, :meth:`warnings`)."""
        mean, cov = self.open_loop(span_s)
        out = {}
        for i, state in enumerate(self.states):
            k = N_STATES + i
            sigma = math.sqrt(max(P[k, k], 0.0))
            sigma0 = math.sqrt(self.P0[i, i])
            f = state.display_factor
            # z = (x - x_open) / sigma_open
            prior_z = (x[k] - mean[i]) / math.sqrt(cov[i, i]) if cov[i, i] > 0.0 else 0.0
            out[state.name] = {"value": float(x[k] * f), "sigma": sigma * f, "initial": float(self.x0[i] * f),
                               "initial_sigma": sigma0 * f, "unit": state.display_unit, "scale_from_si": f,
                               "model": state.model,
                               "sigma_ratio": sigma / sigma0, "prior_z": float(prior_z)}
        return out

    @staticmethod
    def warnings(estimates: dict) -> list:
        """A warning for each state of ``estimates`` (:meth:`estimates`) that ended beyond
        :data:`PRIOR_Z_WARNING` of its model's sigmas from its prior: the prior or the model is
        wrong, or the log does not determine the state and the extended filter walked it (a
        state no reading ties down can drift as the linearisation turns with the vehicle)."""
        return [f"calibration state {name} ended at {e['value']:.4g} {e['unit']}, {e['prior_z']:+.1f} sigmas of its "
                f"{e['model']} model from its prior {e['initial']:.4g} {e['unit']}: check the prior and the model, "
                "or whether the log determines it"
                for name, e in estimates.items() if abs(e["prior_z"]) > PRIOR_Z_WARNING]


def build_augmentation(sensors, sensor_names) -> Augmentation:
    """The calibration states of the configured sensors.

    Parameters
    ----------
    sensors : Mapping
        Sensor name -> :class:`~kalnav_cli.config.SensorConfig` (its ``states``, in the user's units).
    sensor_names : tuple of str
        The loop's sensor order (row order of ``sensor_aug``).

    Returns
    -------
    Augmentation
    """
    states, x0, variances, rows = [], [], [], []
    sensor_aug = no_augmentation(len(sensor_names))
    for s, name in enumerate(sensor_names):
        sensor = sensors[name]
        fields = SENSOR_TYPES[sensor.type].fields
        for state_name, spec in sensor.states.items():
            unit = calibration_states(sensor.type)[state_name]
            targets = _targets(state_name, fields)
            for slot, label in targets:
                start = N_STATES + len(states)
                sensor_aug[s, slot] = start
                model = MODEL_NAMES.index(spec["model"])
                to_si = _TO_SI[unit][0]
                params = model_parameters(model, q_value=spec.get("psd", 0.0) * to_si**2,
                                          q_rate=spec.get("rate_psd", 0.0) * to_si**2, sigma=spec["sigma"] * to_si,
                                          tau_s=spec.get("tau_s", math.inf))
                rows.append(block_row(model, start, params))
                states.append(_state(f"{name}.{label}", name, unit, "", spec["model"]))
                x0.append(spec["initial"] * to_si)
                variances.append((spec["sigma"] * to_si) ** 2)
                if MODEL_STATES[model] == 2:
                    states.append(_state(f"{name}.{label}_rate", name, unit, "/s", spec["model"]))
                    x0.append(0.0)
                    variances.append((spec["rate_sigma"] * to_si) ** 2)  # a ramp has it
    blocks = np.array(rows, dtype=float).reshape(len(rows), BLOCK_WIDTH)
    return Augmentation(tuple(states), np.array(x0, dtype=float), np.diag(np.array(variances, dtype=float)),
                        sensor_aug, blocks)


def _targets(state_name: str, fields: tuple) -> tuple:
    """``(slot in the sensor's index row, state label)`` of each state a config table makes:
    one for ``scale_error`` and ``bias_<field>``, one per field for ``bias``."""
    if state_name == "scale_error":
        return ((AUG_SCALE, "scale_error"),)
    if state_name == "bias":
        return tuple((AUG_BIAS + c, f"bias_{field}") for c, field in enumerate(fields))
    field = state_name[len("bias_"):]
    return ((AUG_BIAS + fields.index(field), state_name),)


def _state(name, sensor, unit, per, model) -> CalibrationState:
    factor, display = _DISPLAY[unit]
    return CalibrationState(name, sensor, _TO_SI[unit][1] + per, factor, display + per, model)
