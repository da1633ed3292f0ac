"""Batch least-squares calibration of a log's sensors, in the spirit of seed 16.1: a reference
against each raw reading, bias and scale (and a curve) fitted, the residual misfit becoming the
sensor's sigma, and what the log cannot determine reported instead of guessed.

``calibrate_readings(readings, sensors, wheelbase_m, reference=None)`` returns a
:class:`Calibration`. The references, raw sensors first:

=================  =====================================================  ========================
sensor             reference                                              falls back to
=================  =====================================================  ========================
gyro bias          zero rate at rest (rest from the first speed sensor)   reference speed for rest
encoder scale      GPS (else >= 3 survey) positions vs the track dead-   reference yaw for the
                   reckoned from the encoder and the gyro heading;        heading
                   without a gyro, with the steering (odometry fit)
doppler scale      encoder speed (times the encoder's scale)              GPS/survey as an encoder
steering           atan(L wz / v): gyro wz, scale-corrected speed;        reference wz and v
                   without a gyro, the odometry fit
compass, AHRS yaw  gyro heading turned to absolute yaw by the GPS         reference yaw
                   alignment
AHRS pitch, roll   the reference attitude at rest                         none: not determined
time offsets       the fits above over time shifts (encoder and gyro      -
                   are the reference clocks)
speed time offset  the gyro's IMU: forward acceleration and pitch rate    -
                   (``imu``; :mod:`~kalnav_cli.calibration.acceleration`)
=================  =====================================================  ========================

With the gyro's IMU columns, each absolute speed sensor's time offset is fitted against the
accelerometer first; when it is significant (MIN_OFFSET_SIGMAS) the sensor's readings are moved
by it before every other fit, so the dead reckoning, and the GPS time offset fitted against it,
are on the gyro's clock rather than the speed sensor's.

Without a gyro, the first speed sensor's scale error and the first steering sensor's bias,
scale and cubic come from the gyro-free odometry fit
(:func:`~kalnav_cli.calibration.odometry.odometry_fit`: the bicycle model dead-reckoned against
the GPS fixes, jointly); its estimates' ``method`` says so. With a gyro the fits above are used.
A speed sensor mounted off the centreline (``SensorInfo.lateral_offset_m``) reads ``V + wz l``:
the fits take it to the reference point with the gyro's (or the reference's) yaw rate, the
odometry fit with the bicycle model's.

numpy and scipy only; no files.
"""

from dataclasses import dataclass

import numpy as np

from kalnav_cli.calibration.acceleration import speed_offset_vs_accelerometer
from kalnav_cli.calibration.alignment import align
from kalnav_cli.calibration.estimates import Calibration, Estimate, undetermined
from kalnav_cli.calibration.heading import HARMONICS, deviation_fit
from kalnav_cli.calibration.lsq import time_blocks
from kalnav_cli.calibration.motion import (
    Series,
    dead_reckon,
    field_series,
    gyro_heading,
    rest_intervals,
)
from kalnav_cli.calibration.observability import (
    ALIGN_WINDOW_S,
    MIN_OFFSET_SIGMAS,
    MIN_SURVEY_POINTS,
    ODOMETRY_WINDOW_S,
    MIN_WINDOW_FIXES,
)
from kalnav_cli.calibration.odometry import OdometryInputs, odometry_fit
from kalnav_cli.calibration.rest import no_attitude_reference, rest_bias
from kalnav_cli.calibration.speed import scale_from_fixes, scale_vs_speed
from kalnav_cli.calibration.steering import PARAMETERS as STEERING_PARAMETERS
from kalnav_cli.calibration.steering import steering_fit
from kalnav_cli.calibration.timing import NAME as TIME_OFFSET
from kalnav_cli.calibration.timing import offset_of_fit
from kalnav_cli.core.state import N_STATES, PITCH, ROLL, WZ, YAW, V
from kalnav_cli.errors import KalnavError, ModelError
from kalnav_cli.models.registry import MAX_FIELDS, SENSOR_TYPES

__all__ = ["Calibration", "Estimate", "SensorInfo", "calibrate_readings"]


@dataclass(frozen=True)
class SensorInfo:
    """What the fits need of a configured sensor.

    Attributes
    ----------
    type : str
        Sensor type name (:data:`~kalnav_cli.models.registry.SENSOR_TYPES`).
    lever_arm_body_m : tuple of 3 float
        Position of a GPS antenna or survey mark in the body frame (m; x right, y forward, z up).
    lateral_offset_m : float
        Position of a speed sensor on body x (m, right positive; a rear-left wheel encoder is
        negative): under the principal motion assumption it reads ``V + wz * lateral_offset_m``.
    """

    type: str
    lever_arm_body_m: tuple = (0.0, 0.0, 0.0)
    lateral_offset_m: float = 0.0


def calibrate_readings(readings: dict, sensors: dict, wheelbase_m: float, reference=None,
                       odometry_window_s: float = ODOMETRY_WINDOW_S, imu=None) -> Calibration:
    """Fit every sensor's calibration the readings support.

    Parameters
    ----------
    readings : dict of str -> (numpy.ndarray (n,), numpy.ndarray (n, 3))
        Per sensor name: time (s) and converted readings (SI units, rad; the model's ``convert``
        applied), fields in the type's order, NaN-padded to 3 columns.
    sensors : dict of str -> SensorInfo
        Every sensor that may appear in ``readings``, in config order; the first sensor of a
        type is the reference of that type (speed sensor, gyro, GPS).
    wheelbase_m : float
        Vehicle wheelbase (m), for the steering model.
    reference : (numpy.ndarray (m,), numpy.ndarray (m, 8)) or None
        An independent track (time, states in :mod:`kalnav_cli.core.state` order), e.g. a
        simulator's truth: the fallback where no raw sensor gives speed, yaw rate or heading,
        and the only source for AHRS pitch and roll biases. A replay of the same sensors is not
        independent of them.
    odometry_window_s : float
        Window length of the gyro-free odometry fit (s; :class:`~kalnav_cli.calibration.odometry.
        OdometryInputs` ``window_s``): the dead-reckoning horizon it is fitted for.
    imu : dict of str -> ImuSeries, optional
        Gyro name -> its IMU's forward acceleration and pitch rate
        (:class:`~kalnav_cli.calibration.acceleration.ImuSeries`, on the gyro's clock). The first
        gyro's times the absolute speed sensors (module docstring).

    Returns
    -------
    Calibration

    Raises
    ------
    KalnavError
        A sensor of ``readings`` is not in ``sensors``, arrays of the wrong shape, or an
        ``odometry_window_s`` that is not positive.
    ModelError
        An unknown sensor type.
    """
    if not odometry_window_s > 0:
        raise KalnavError(f"odometry_window_s (--odometry-window-s): must be > 0 s, got {odometry_window_s:g}")
    signals = _Signals(_checked(readings, sensors), sensors, reference, wheelbase_m, odometry_window_s, imu or {})
    estimates = tuple(estimate for name in sensors for estimate in signals.fit(name))
    return Calibration(estimates, signals.fitted)


def _checked(readings: dict, sensors: dict) -> dict:
    for name, info in sensors.items():
        if info.type not in SENSOR_TYPES:
            raise ModelError(f"sensors.{name}.type: unknown sensor type {info.type!r}")
    for name, (t, values) in readings.items():
        if name not in sensors:
            raise KalnavError(f"readings of sensor {name!r}, which is not configured (configured: {', '.join(sensors)})")
        if np.ndim(t) != 1 or np.shape(values) != (len(t), MAX_FIELDS):
            raise KalnavError(f"readings of sensor {name!r}: expected t (n,) and values (n, {MAX_FIELDS}), "
                              f"got {np.shape(t)} and {np.shape(values)}")
    return readings


class _Signals:
    """The shared signals of a log (rest periods, heading, dead reckoning) and the fits."""

    def __init__(self, readings: dict, sensors: dict, reference, wheelbase_m: float, odometry_window_s: float,
                 imu: dict):
        self.readings, self.sensors, self.wheelbase_m = readings, sensors, wheelbase_m
        self.odometry_window_s = odometry_window_s
        self.reference = _reference_series(reference)
        self.first = {}
        for name, info in sensors.items():
            if len(readings.get(name, ((),))[0]) and info.type not in self.first:
                self.first[info.type] = name
        self.speed_name = self.first.get("encoder", self.first.get("doppler"))
        self.speed_offsets = self._speed_offsets(imu.get(self.first.get("gyro")))
        speed = self.series(self.speed_name, "v") if self.speed_name else self.reference.get("v")
        self.rest = rest_intervals(speed) if speed is not None else np.zeros((0, 2))
        self.rest_source = self.speed_name or "the reference speed"
        self.scales = {}
        self.fitted = {"steering": {}, "speed_windows": {}}
        self._heading()
        self.odometry = self._odometry()
        self._align()

    def series(self, name: str, field: str) -> Series:
        t, values = self.readings[name]
        return field_series(np.asarray(t, float), np.asarray(values, float), self.sensors[name].type, field)

    def _heading(self):
        """Dead-reckoning heading and yaw rate: the first gyro (bias removed) or the reference."""
        gyro = self.first.get("gyro")
        self.gyro_bias = rest_bias(gyro, "bias", self.series(gyro, "wz"), self.rest, self.rest_source, None,
                                   "gyro bias") if gyro else None
        if gyro:
            bias = self.gyro_bias.value if self.gyro_bias.determined else 0.0
            wz = self.series(gyro, "wz")
            self.heading = gyro_heading(wz, bias)
            self.yaw_rate = Series(wz.t, wz.values - bias)
            self.yaw_rate_text = f"{gyro} ({'bias removed' if self.gyro_bias.determined else 'bias not removed'})"
            self.heading_text = f"from {self.yaw_rate_text}"
        else:
            self.heading, self.heading_text = self.reference.get("yaw"), "the reference yaw"
            self.yaw_rate, self.yaw_rate_text = self.reference.get("wz"), "the reference yaw rate"
        ahrs = self.first.get("ahrs")
        self.pitch = self.series(ahrs, "pitch") if ahrs else self.reference.get("pitch")

    def _speed_offsets(self, imu) -> dict:
        """Absolute speed sensor -> its time offset against the first gyro's IMU ({} without one)."""
        if imu is None:
            return {}
        return {name: speed_offset_vs_accelerometer(name, self.series(name, "v"), imu, self.first["gyro"])
                for name, info in self.sensors.items() if self._absolute(name, info)}

    def _absolute(self, name: str, info: SensorInfo) -> bool:
        """Whether ``name`` has readings and is an absolute speed sensor (an encoder; a Doppler
        without an encoder)."""
        absolute = info.type == "encoder" or (info.type == "doppler" and "encoder" not in self.first)
        return absolute and bool(len(self.readings.get(name, ((),))[0]))

    def _timed(self, name: str) -> Series:
        """Speed sensor ``name``'s readings, at times moved by its offset against the
        accelerometer when that is significant (MIN_OFFSET_SIGMAS)."""
        speed, timing = self.series(name, "v"), self.speed_offsets.get(name)
        if timing is not None and timing.determined and abs(timing.value) >= MIN_OFFSET_SIGMAS * timing.sigma:
            return Series(speed.t + timing.value, speed.values)
        return speed

    def _speed(self, name: str) -> Series:
        """The speed of the reference point from speed sensor ``name`` (:meth:`_timed`): ``v = z -
        wz l`` at its lateral offset ``l``, with the yaw rate (readings without a yaw rate left out)."""
        speed, offset = self._timed(name), self.sensors[name].lateral_offset_m
        if not offset or self.yaw_rate is None:
            return speed
        wz, valid = self.yaw_rate.at(speed.t)
        # z = V + wz l
        return Series(speed.t[valid], speed.values[valid] - wz[valid] * offset)

    def _odometry(self) -> dict:
        """Without a gyro: the odometry fit's estimates of the first speed and steering sensors
        by ``(sensor, name)``, or {} (a gyro, or no speed or steering readings)."""
        steering = self.first.get("steering")
        if "gyro" in self.first or steering is None or self.speed_name is None:
            return {}
        self.fixes_name, reason = self._fixes()
        fixes_text = self.fixes_name or "GPS or survey"
        if reason:
            method = f"bicycle model (no gyro) from {self.speed_name} and {steering} vs {fixes_text} positions"
            # the reason's first part names what is missing: "no GPS or survey points: ..."
            note = f"no gyro, and {reason.split(':')[0]}: {steering} not calibrated"
            estimates = [undetermined(self.speed_name, "scale_error", "1", method, reason.format(self.speed_name))] + [
                undetermined(steering, p, unit, method, note) for p, unit in (*STEERING_PARAMETERS, (TIME_OFFSET, "s"))]
        else:
            x, y = self.series(self.fixes_name, "x"), self.series(self.fixes_name, "y")
            inputs = OdometryInputs(self.series(self.speed_name, "v"), self.series(steering, "steer"), x.t,
                                    np.column_stack((x.values, y.values)),
                                    self.sensors[self.fixes_name].lever_arm_body_m[:2],
                                    self.sensors[self.speed_name].lateral_offset_m, self.wheelbase_m,
                                    self.odometry_window_s)
            estimates = odometry_fit(self.speed_name, steering, inputs, fixes_text)
        return {(e.sensor, e.name): e for e in estimates}

    def _fixes(self) -> tuple:
        """``(name, reason)``: the position fixes to align to, or why there are none usable."""
        gps, survey = self.first.get("gps"), self.first.get("survey")
        if gps is None and survey is None:
            return None, "no GPS or survey points: {} scale not determined"
        n_survey = len(self.series(survey, "x").t) if gps is None else 0
        if gps is None and n_survey < MIN_SURVEY_POINTS:
            return survey, f"no GPS and {n_survey} survey points (need {MIN_SURVEY_POINTS}): {{}} scale not determined"
        return gps or survey, None

    def _align(self):
        """Dead reckoning of every absolute speed sensor (encoders; Doppler without an encoder)
        aligned to the GPS fixes in windows, or to the survey points in one window."""
        self.fixes_name, reason = self._fixes()
        if reason is None and self.heading is None:
            reason = "no heading (gyro or reference yaw) to dead-reckon with: {} scale not determined"
        self.alignments, self.missing = {}, {}
        window, min_fixes = (ALIGN_WINDOW_S, MIN_WINDOW_FIXES) if "gps" in self.first else (np.inf, MIN_SURVEY_POINTS)
        for name, info in self.sensors.items():
            if not self._absolute(name, info) or (self.odometry and name == self.speed_name):
                continue
            if reason:
                self.missing[name] = reason.format(name)
                continue
            dr = dead_reckon(self._speed(name), self.heading, self.pitch)
            x, y = self.series(self.fixes_name, "x"), self.series(self.fixes_name, "y")
            lever_arm = self.sensors[self.fixes_name].lever_arm_body_m[:2]
            self.alignments[name] = (dr, align(x.t, np.column_stack((x.values, y.values)), dr, lever_arm,
                                               window, min_fixes))

    def scale(self, name: str) -> Estimate:
        """The scale error of an absolute speed sensor (computed once)."""
        if self.odometry and name == self.speed_name:
            return self.odometry[(name, "scale_error")]
        if name not in self.scales:
            alignment = self.alignments.get(name, (None, None))[1]
            self.scales[name] = scale_from_fixes(name, alignment, self.fixes_name or "GPS or survey",
                                                 self.heading_text, self.missing.get(name))
            if alignment is not None and self.scales[name].determined:
                # k = 1/s - 1 per window;  sigma_k = sigma_s / s^2
                self.fitted["speed_windows"][name] = {
                    "start_s": alignment.start_s, "end_s": alignment.end_s, "scale_error": 1.0 / alignment.scale - 1.0,
                    "sigma": alignment.scale_sigma / alignment.scale**2}
        return self.scales[name]

    def fit(self, name: str) -> list:
        """The estimates of sensor ``name`` (none for a sensor without readings or a survey)."""
        kind = self.sensors[name].type
        if not len(self.readings.get(name, ((),))[0]):
            return []
        if kind == "gyro":
            return [rest_bias(name, "bias", self.series(name, "wz"), self.rest, self.rest_source, None, "gyro bias")]
        timing = [self.speed_offsets[name]] if name in self.speed_offsets else []
        if name in self.alignments or name in self.missing or (self.odometry and name == self.speed_name):
            return [self.scale(name)] + timing
        if kind == "doppler":
            encoder = self.first["encoder"]
            return scale_vs_speed(name, self.series(name, "v"), self._timed(encoder), encoder, self.scale(encoder))
        if kind == "steering":
            return self._steering(name)
        if kind == "compass":
            return self._yaw(name, "")
        if kind == "ahrs":
            return self._attitude(name) + self._yaw(name, "yaw_")
        if (name, TIME_OFFSET) in self.odometry:
            return [self.odometry[(name, TIME_OFFSET)]]
        alignment = self.alignments.get(self.speed_name, (None, None))[1]
        if kind == "gps" and name == self.fixes_name and alignment is not None:
            return [offset_of_fit(name, alignment.build, alignment.kept, f"the track dead-reckoned from {self.speed_name}")]
        return []

    def _true_speed(self) -> tuple:
        """``(Series, text)``: the first speed sensor over ``1 + k`` when k is known, or the reference."""
        if self.speed_name is None:
            return self.reference.get("v"), "the reference speed"
        speed, scale = self._speed(self.speed_name), self.scale(self.speed_name)
        if scale.determined:
            return Series(speed.t, speed.values / (1.0 + scale.value)), f"{self.speed_name} (scale corrected)"
        return speed, f"{self.speed_name} (scale not corrected)"

    def _steering(self, name: str) -> list:
        if (name, "bias") in self.odometry:
            return [self.odometry[(name, p)] for p, _ in (*STEERING_PARAMETERS, (TIME_OFFSET, "s"))]
        speed, speed_text = self._true_speed()
        if self.yaw_rate is None or speed is None:
            note = "no yaw rate (gyro or reference) or no speed: steering not calibrated"
            return [undetermined(name, p, unit, "steering angle vs atan(L wz / v)", note)
                    for p, unit in (*STEERING_PARAMETERS, (TIME_OFFSET, "s"))]
        estimates, fitted = steering_fit(name, self.series(name, "steer"), self.yaw_rate, speed, self.wheelbase_m,
                                         f"{self.yaw_rate_text} and {speed_text}")
        if fitted is not None:
            self.fitted["steering"][name] = fitted
        return estimates

    def _heading_reference(self) -> "tuple | None":
        """``(heading_at, blocks_of, text)`` of the absolute heading, or None.

        The gyro heading turned by the GPS alignment of each window (blocks: the windows), else
        the reference yaw (blocks of CLUSTER_S). A heading dead-reckoned from the reference yaw
        is not used: the reference yaw itself is better.
        """
        dr, alignment = self.alignments.get(self.speed_name, (None, None))
        if alignment is not None and "gyro" in self.first:
            return ((lambda t: alignment.heading_at(t, dr)), (lambda t: np.searchsorted(alignment.end_s, t)),
                    f"heading {self.heading_text} aligned to {self.fixes_name}")
        if "yaw" in self.reference:
            return self.reference["yaw"].at, time_blocks, "the reference yaw"
        return None

    def _yaw(self, name: str, prefix: str) -> list:
        reference = self._heading_reference()
        if reference is None:
            note = "no absolute heading (gyro with GPS, or a reference yaw): yaw bias and deviation not determined"
            method = f"{name} yaw vs an absolute heading"
            return [undetermined(name, prefix + p, "rad", method, note) for p in ("bias", *HARMONICS)] + [
                undetermined(name, TIME_OFFSET, "s", method, note)]
        return deviation_fit(name, prefix, self.series(name, "yaw"), *reference)

    def _attitude(self, name: str) -> list:
        """Pitch and roll bias of an AHRS at rest against the reference attitude."""
        return [rest_bias(name, f"{field}_bias", self.series(name, field), self.rest, self.rest_source,
                          self.reference[field], f"{name} {field} bias") if field in self.reference
                else no_attitude_reference(name, f"{field}_bias") for field in ("pitch", "roll")]


def _reference_series(reference) -> dict:
    """Series ``v, wz, pitch, roll, yaw`` (yaw unwrapped) of a reference track, or {}."""
    if reference is None:
        return {}
    t, states = (np.asarray(a, float) for a in reference)
    if t.ndim != 1 or states.shape != (len(t), N_STATES):
        raise KalnavError(f"reference: expected t (m,) and states (m, {N_STATES}), got {t.shape} and {states.shape}")
    order = np.argsort(t, kind="stable")
    t, states = t[order], states[order]
    columns = {"v": states[:, V], "wz": states[:, WZ], "pitch": states[:, PITCH], "roll": states[:, ROLL],
               "yaw": np.unwrap(states[:, YAW])}
    return {key: Series(t, values) for key, values in columns.items()}
