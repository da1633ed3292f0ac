"""Scenario description of a simulated drive: route, terrain, vehicle and sensors with their errors.

Every class is a frozen dataclass, so variants are made with :func:`dataclasses.replace`
(:meth:`Scenario.with_sensor` does it for one sensor). A scenario checks itself when it is built
and raises :class:`~kalnav_cli.errors.ModelError` naming the offending parameter.

Sensor errors are in the SI unit of the reading's field (m, m/s, rad, rad/s; see
:data:`FIELD_UNITS`); route and mounting angles are in degrees, in keys ending ``_deg``.
"""

from dataclasses import dataclass, field, replace

from kalnav_cli.errors import ModelError
from kalnav_cli.models.registry import SENSOR_TYPES
from kalnav_cli.sim.route import DriveLimits, check_legs, plan_speed

#: SI unit of each log field.
FIELD_UNITS = {
    "v": "m/s",
    "steer": "rad",
    "wz": "rad/s",
    "yaw": "rad",
    "pitch": "rad",
    "roll": "rad",
    "x": "m",
    "y": "m",
    "z": "m",
}


@dataclass(frozen=True)
class SensorSpec:
    """One simulated sensor: schedule, noise and injected errors.

    A reading is ``z = (1 + scale_error) * truth + bias_si + cubic_error * truth^3 + dev(psi) + n``
    (``dev`` on a yaw field only; both extra terms zero by default) with ``n`` Gaussian of
    standard deviation ``max(sigma_si, sigma_scale_factor * |truth|)`` per field; a random subset of
    ``round(outlier_fraction * scheduled)`` readings carries a gross error (size uniform in
    ``outlier_size_si``, direction uniform); angle fields are wrapped to [-pi, pi). A random
    subset of ``round(dropout_fraction * scheduled)`` readings is dropped, and every reading
    inside an outage window.

    Attributes
    ----------
    name : str
        Sensor name, which is also its type name in :data:`kalnav_cli.models.registry.SENSOR_TYPES`.
    rate_hz : float
        Reading rate (Hz); its period must be a whole number of simulation grid steps.
        0 means "only at the stops listed in ``at_stops``".
    offset_s : float
        Time of the first reading (s), a whole number of grid steps.
    sigma_si : tuple of float
        Noise standard deviation (floor) per field, SI units.
    sigma_scale_factor : float
        Noise proportional to the true value (speed sensors), dimensionless.
    scale_error : float
        Scale-factor error, dimensionless (0.005 = reads 0.5% high).
    bias_si : tuple of float
        Constant bias per field, SI units.
    cubic_error : float
        Odd nonlinearity ``cubic_error * truth^3`` added to every field (1 / SI unit^2; a
        steering linkage: 1/rad^2). 0 adds nothing.
    deviation_si : tuple of float
        Compass deviation of the yaw field (compass, ahrs) as Fourier coefficients
        ``(a1, b1, a2, b2, ...)`` (rad): ``dev(psi) = sum_k a_k cos(k psi) + b_k sin(k psi)`` at the
        true yaw psi (the constant term is ``bias_si``). Empty adds nothing.
    dropout_fraction : float
        Fraction of the scheduled readings that are missing, in [0, 1].
    outlier_fraction : float
        Fraction of the scheduled readings that carry a gross error, in [0, 1].
    outlier_size_si : tuple of (float, float)
        Smallest and largest gross error (norm over the fields), SI units.
    outages_s : tuple of (float, float)
        Windows [start, end) in seconds without any reading.
    at_stops : tuple of int
        With ``rate_hz = 0``: indices (0-based, in route order, the initial rest included) of
        the stops in the middle of which the sensor reads once; a stop whose middle falls after
        the end of the log gives no reading.
    """

    name: str
    rate_hz: float
    sigma_si: tuple
    offset_s: float = 0.0
    sigma_scale_factor: float = 0.0
    scale_error: float = 0.0
    bias_si: tuple = ()
    cubic_error: float = 0.0
    deviation_si: tuple = ()
    dropout_fraction: float = 0.0
    outlier_fraction: float = 0.0
    outlier_size_si: tuple = (0.0, 0.0)
    outages_s: tuple = ()
    at_stops: tuple = ()

    @property
    def dim(self) -> int:
        """Number of fields of the sensor's type."""
        return SENSOR_TYPES[self.name].dim

    @property
    def bias(self) -> tuple:
        """Bias per field (zeros when ``bias_si`` is empty)."""
        return self.bias_si or (0.0,) * self.dim


@dataclass(frozen=True)
class Vehicle:
    """The simulated car (rear-axle reference point) and its sensor mounting.

    Attributes
    ----------
    wheelbase_m : float
        Distance from the rear axle to the front axle (m).
    gps_lever_arm_body_m : tuple of 3 float
        GPS antenna position in the body frame (m; x right, y forward, z up).
    doppler_slant_deg : float
        Depression angle of the Doppler radar beam (deg).
    """

    wheelbase_m: float = 2.7
    gps_lever_arm_body_m: tuple = (0.0, 1.0, 1.5)
    doppler_slant_deg: float = 30.0


@dataclass(frozen=True)
class Scenario:
    """A simulated drive.

    Attributes
    ----------
    name : str
        Scenario name (recorded in the metadata).
    duration_s : float
        Length of the log (s). The route is cut off there, or the car rests after it.
    legs : tuple of Leg
        The route; the car starts at rest at the origin, heading north, level.
    pitch_waves, roll_waves : tuple of Wave
        Terrain pitch (hills) and roll (crossfall) undulations over distance.
    sensors : tuple of SensorSpec
        The sensors, at most one of each type.
    vehicle : Vehicle
        Wheelbase and sensor mounting.
    limits : DriveLimits
        Acceleration and jerk limits of the driver.
    grid_rate_hz : float
        Rate of the fine simulation grid (Hz); every sensor time is a grid point.
    truth_rate_hz : float
        Rate of the ground-truth table (Hz); a divisor of ``grid_rate_hz``.
    """

    name: str
    duration_s: float
    legs: tuple
    sensors: tuple
    pitch_waves: tuple = ()
    roll_waves: tuple = ()
    vehicle: Vehicle = field(default_factory=Vehicle)
    limits: DriveLimits = field(default_factory=DriveLimits)
    grid_rate_hz: float = 1000.0
    truth_rate_hz: float = 10.0

    def __post_init__(self):
        try:
            self._check()
        except ModelError as error:
            raise ModelError(f"scenario {self.name!r}: {error}") from None

    def sensor(self, name: str) -> SensorSpec:
        """The sensor called ``name``."""
        for spec in self.sensors:
            if spec.name == name:
                return spec
        raise ModelError(f"scenario {self.name!r}: no sensor {name!r} (has: {', '.join(s.name for s in self.sensors)})")

    def with_sensor(self, name: str, **changes) -> "Scenario":
        """A copy with the sensor ``name`` changed by ``dataclasses.replace(spec, **changes)``."""
        self.sensor(name)
        sensors = tuple(replace(s, **changes) if s.name == name else s for s in self.sensors)
        return replace(self, sensors=sensors)

    def grid_steps(self, seconds: float, key: str) -> int:
        """``seconds`` as a whole number of grid steps; ModelError naming ``key`` otherwise."""
        steps = round(seconds * self.grid_rate_hz)
        if abs(steps - seconds * self.grid_rate_hz) > 1e-6:
            raise ModelError(f"{key}: {seconds} s is not a whole number of {1.0 / self.grid_rate_hz} s grid steps")
        return steps

    def _check(self) -> None:
        for key in ("duration_s", "grid_rate_hz", "truth_rate_hz"):
            if not getattr(self, key) > 0:
                raise ModelError(f"{key}: must be > 0, got {getattr(self, key)}")
        self.grid_steps(self.duration_s, "duration_s")
        self.grid_steps(1.0 / self.truth_rate_hz, "truth_rate_hz")
        check_legs(self.legs)
        n_stops = len(plan_speed(self.legs, self.limits, self.duration_s).stops_s)
        names = [spec.name for spec in self.sensors]
        if not names:
            raise ModelError("sensors: the scenario needs at least one sensor")
        if len(set(names)) != len(names):
            raise ModelError(f"sensors: duplicate sensor names in {names}")
        for spec in self.sensors:
            _check_sensor(self, spec, n_stops)


def _check_sensor(scenario: Scenario, spec: SensorSpec, n_stops: int) -> None:
    """Raise ModelError naming ``sensors.<name>.<key>`` for an invalid sensor spec."""
    key = f"sensors.{spec.name}"
    if spec.name not in SENSOR_TYPES:
        raise ModelError(f"{key}: unknown sensor type {spec.name!r} (known: {', '.join(sorted(SENSOR_TYPES))})")
    fields = ", ".join(SENSOR_TYPES[spec.name].fields)
    for attr, values in (("sigma_si", spec.sigma_si), ("bias_si", spec.bias)):
        if len(values) != spec.dim:
            raise ModelError(f"{key}.{attr}: expected one value per field ({fields}), got {len(values)}")
    if spec.deviation_si and ("yaw" not in SENSOR_TYPES[spec.name].fields or len(spec.deviation_si) % 2):
        raise ModelError(f"{key}.deviation_si: only for a sensor with a yaw field, as pairs (a1, b1, a2, b2, ...)")
    if not all(s > 0 for s in spec.sigma_si):
        raise ModelError(f"{key}.sigma_si: must be > 0, got {spec.sigma_si}")
    for attr in ("dropout_fraction", "outlier_fraction"):
        if not 0.0 <= getattr(spec, attr) <= 1.0:
            raise ModelError(f"{key}.{attr}: must be in [0, 1], got {getattr(spec, attr)}")
    low, high = spec.outlier_size_si
    if not 0.0 <= low <= high:
        raise ModelError(f"{key}.outlier_size_si: expected 0 <= min <= max, got {spec.outlier_size_si}")
    for start, end in spec.outages_s:
        if not start < end:
            raise ModelError(f"{key}.outages_s: window ({start}, {end}) must have start < end")
    if spec.rate_hz > 0:
        scenario.grid_steps(1.0 / spec.rate_hz, f"{key}.rate_hz")
        scenario.grid_steps(spec.offset_s, f"{key}.offset_s")
        if spec.at_stops:
            raise ModelError(f"{key}.at_stops: only for a sensor with rate_hz = 0")
    elif spec.rate_hz == 0:
        if not spec.at_stops:
            raise ModelError(f"{key}.at_stops: rate_hz is 0, so at_stops must list the stops where it reads")
        bad = [i for i in spec.at_stops if not 0 <= i < n_stops]
        if bad:
            raise ModelError(f"{key}.at_stops: no stop {bad} (the route has {n_stops} stops)")
    else:
        raise ModelError(f"{key}.rate_hz: must be >= 0, got {spec.rate_hz}")
