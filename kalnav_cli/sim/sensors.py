"""Simulated sensor readings from the ground truth (SPEC 6.1-6.7, the sample vehicle).

True value of each sensor type at a grid index (body reference point = rear-axle centre):
encoder, doppler: V · steering: road-wheel angle alpha · gyro: w_b[2] · compass: psi ·
ahrs: (theta, phi, psi) · gps: r + R_b2n a (antenna at lever arm a) · survey: r.

A reading is ``z = (1 + scale_error) * truth + bias + n`` (:class:`~kalnav_cli.sim.scenario.SensorSpec`),
plus the optional cubic nonlinearity and compass deviation, plus an occasional outlier; angle
fields are wrapped to [-pi, pi). The Doppler radar reports the raw along-beam speed
``z' cos(slant)``, where ``z'`` is that corrected ground speed.
"""

from dataclasses import dataclass

import numpy as np

from kalnav_cli.core.angles import wrap
from kalnav_cli.models.correction import deviation
from kalnav_cli.models.registry import SENSOR_TYPES
from kalnav_cli.sim.kinematics import body_to_nav


@dataclass(frozen=True)
class Readings:
    """The readings of one sensor and what was done to them.

    Attributes
    ----------
    index : numpy.ndarray of int, shape (k,)
        Grid index of each kept reading (time = index / grid_rate_hz).
    values : numpy.ndarray, shape (k, dim)
        Readings in the order of the type's fields, SI units.
    scheduled, dropped, in_outage : int
        Readings scheduled, lost to random dropouts, and lost inside outage windows
        (a reading both dropped and in an outage counts as in_outage).
    outlier_index : numpy.ndarray of int
        Grid index of each kept reading that carries an outlier.
    """

    index: np.ndarray
    values: np.ndarray
    scheduled: int
    dropped: int
    in_outage: int
    outlier_index: np.ndarray


def schedule(scenario, spec, truth) -> np.ndarray:
    """Grid indices of the readings of ``spec``: periodic, or once mid-way through chosen stops."""
    last = len(truth.t_s) - 1
    if spec.rate_hz > 0:
        first = scenario.grid_steps(spec.offset_s, f"sensors.{spec.name}.offset_s")
        period = scenario.grid_steps(1.0 / spec.rate_hz, f"sensors.{spec.name}.rate_hz")
        return np.arange(first, last + 1, period)
    middles = [round((truth.stops_s[i][0] + truth.stops_s[i][1]) / 2.0 * scenario.grid_rate_hz) for i in spec.at_stops]
    return np.array([i for i in middles if i <= last], dtype=np.int64)


def true_values(name: str, truth, index: np.ndarray, vehicle) -> np.ndarray:
    """True value of sensor type ``name`` at grid indices ``index``, shape (k, dim), SI units."""
    if name in ("encoder", "doppler"):
        return truth.speed_mps[index, None]
    if name == "steering":
        return truth.steer_rad[index, None]
    if name == "gyro":
        return truth.angular_velocity_body_radps[index, 2:3]
    if name == "compass":
        return truth.yaw_rad[index, None]
    if name == "ahrs":
        return np.column_stack((truth.pitch_rad[index], truth.roll_rad[index], truth.yaw_rad[index]))
    position = truth.position_nav_m[index]
    if name == "gps":
        lever_arm = np.array(vehicle.gps_lever_arm_body_m)
        # z = r + R_b2n a
        return position + body_to_nav(truth.pitch_rad[index], truth.roll_rad[index], truth.yaw_rad[index], lever_arm)
    return position


def simulate_sensor(scenario, spec, truth, rng: np.random.Generator) -> Readings:
    """Readings of one sensor.

    The generator is consumed in a fixed order that depends only on the number of scheduled
    readings and the sensor's dimension: noise, dropout ranks, outlier ranks, outlier sizes,
    outlier directions. The dropped (outlier) readings are those whose random rank is below
    ``round(fraction * scheduled)``: a uniformly random subset of exactly that size.

    Parameters
    ----------
    scenario : Scenario
    spec : SensorSpec
    truth : TruthGrid
    rng : numpy.random.Generator
    """
    index = schedule(scenario, spec, truth)
    k, dim = len(index), spec.dim
    truth_values = true_values(spec.name, truth, index, scenario.vehicle)
    noise = rng.standard_normal((k, dim))
    dropout_rank = rng.permutation(k)
    outlier_rank = rng.permutation(k)
    outlier_size = rng.uniform(*spec.outlier_size_si, size=k)
    outlier_direction = rng.standard_normal((k, dim))

    # sigma = max(sigma_floor, SF |truth|)
    sigma = np.maximum(np.array(spec.sigma_si), spec.sigma_scale_factor * np.abs(truth_values))
    # z = (1 + scale_error) truth + bias + n
    values = (1.0 + spec.scale_error) * truth_values + np.array(spec.bias) + sigma * noise
    if spec.cubic_error:
        # z += c3 truth^3
        values += spec.cubic_error * truth_values**3
    if spec.deviation_si:
        yaw = SENSOR_TYPES[spec.name].fields.index("yaw")
        values[:, yaw] += deviation(truth_values[:, yaw], spec.deviation_si)[0]
    is_outlier = outlier_rank < round(spec.outlier_fraction * k)
    # gross error of the drawn size in a uniformly random direction of the field space
    unit = outlier_direction / np.linalg.norm(outlier_direction, axis=1, keepdims=True)
    values += np.where(is_outlier[:, None], outlier_size[:, None] * unit, 0.0)
    if spec.name == "doppler":
        # raw reading z = z' cos(slant) of the beam tilted down by the slant angle
        values *= np.cos(np.radians(scenario.vehicle.doppler_slant_deg))
    angle_fields = np.array(SENSOR_TYPES[spec.name].angle_fields)
    values[:, angle_fields] = wrap(values[:, angle_fields])

    t_s = index / scenario.grid_rate_hz
    in_outage = np.zeros(k, dtype=bool)
    for start, end in spec.outages_s:
        in_outage |= (t_s >= start) & (t_s < end)
    dropped = (dropout_rank < round(spec.dropout_fraction * k)) & ~in_outage
    keep = ~(in_outage | dropped)
    return Readings(
        index=index[keep],
        values=values[keep],
        scheduled=k,
        dropped=int(dropped.sum()),
        in_outage=int(in_outage.sum()),
        outlier_index=index[keep & is_outlier],
    )
