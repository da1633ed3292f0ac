"""The one table of configuration keys: kind, range, default, unit and documentation of each.

Validation (:mod:`kalnav_cli.config.validate`), the defaults, :func:`reference_toml` and
:func:`starter_toml` all read these tables, so every key is described in exactly one place.
Values stay in the user's units (degrees where a key ends in ``_deg``); the pipeline converts.
"""

from dataclasses import dataclass
from types import MappingProxyType

from kalnav_cli.models.registry import SENSOR_TYPES

#: Value kinds of a key.
NUMBER, INTEGER, VECTOR3, BOOL, STRING, CHOICE, MAPPING, FOURIER, INTEGERS = (
    "number", "integer", "vector3", "bool", "string", "choice", "mapping", "fourier", "integers")


class _Required:
    """Sentinel default of a key that must be given."""

    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED = _Required()


@dataclass(frozen=True)
class Range:
    """An interval of allowed numbers; ``None`` bounds are unbounded.

    Attributes
    ----------
    low, high : float or None
        Bounds.
    low_open, high_open : bool
        True where the bound itself is excluded.
    """

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False

    def contains(self, value: float) -> bool:
        """True if ``value`` lies in the interval."""
        above = self.low is None or value > self.low or (not self.low_open and value == self.low)
        below = self.high is None or value < self.high or (not self.high_open and value == self.high)
        return above and below

    def describe(self) -> str:
        """Text such as ``> 0``, ``>= 0`` or ``in (0, 10]``."""
        if self.high is None:
            return f"{'>' if self.low_open else '>='} {self.low:g}"
        left = "(" if self.low_open else "["
        right = ")" if self.high_open else "]"
        return f"in {left}{self.low:g}, {self.high:g}{right}"


def gt(low: float) -> Range:
    """The numbers greater than ``low``."""
    return Range(low=low, low_open=True)


def ge(low: float) -> Range:
    """The numbers greater than or equal to ``low``."""
    return Range(low=low)


@dataclass(frozen=True)
class Key:
    """Specification of one configuration key.

    Attributes
    ----------
    name : str
        Key name as written in TOML.
    kind : str
        One of NUMBER, INTEGER (a TOML integer), VECTOR3 (array of 3 numbers), BOOL, STRING (non-empty), CHOICE (one of
        ``choices``), MAPPING (a table whose entries the validator checks itself), FOURIER (array of 0, 2 or 4
        numbers: Fourier coefficients a1, b1, a2, b2) or INTEGERS (array of TOML integers, possibly empty).
    default : object
        Default value in the user's units (tuple for VECTOR3), or :data:`REQUIRED`.
    doc : str
        One or two sentences for the reference comments.
    unit : str
        Unit of the value ("" for none).
    range : Range or None
        Allowed numbers (each element for VECTOR3).
    choices : tuple of str
        Allowed strings of a CHOICE key.
    label : str
        What a CHOICE value is called in errors ("unknown sensor type 'x'").
    """

    name: str
    kind: str
    default: object
    doc: str
    unit: str = ""
    range: Range | None = None
    choices: tuple = ()
    label: str = "value"


@dataclass(frozen=True)
class Table:
    """A fixed table of the config: dotted name, documentation and keys."""

    name: str
    doc: str
    keys: tuple

    @property
    def parts(self) -> tuple:
        """The key path of the table as a tuple of names."""
        return tuple(self.name.split("."))


FILTER = Table("filter", "The estimator and its time base.", (
    Key("model", CHOICE, "kelly8", "State-space model of the filter (SPEC 3).",
        choices=("kelly8",), label="filter model"),
    Key("predict_step_s", NUMBER, 0.1,
        "Longest predict step: gaps between measurements are propagated in sub-steps no longer "
        "than this, and state rows are written at this step unless output_rate_hz is set.",
        "s", Range(0, 10, low_open=True)),
    Key("output_rate_hz", NUMBER, 0.0,
        "Rate of the output state rows; 0 writes a state row every predict step.", "Hz", ge(0)),
    Key("init", CHOICE, "absolute",
        "Initial state (SPEC 11.6). absolute: the [filter.initial] values and sigmas. relative: "
        "position zero with zero uncertainty, the rest as absolute. first-readings: each state "
        "from its first usable reading with that reading's sigma, the rest as absolute (README: "
        "Initialisation).",
        choices=("absolute", "relative", "first-readings"), label="initialisation mode"),
    Key("control_tau_s", NUMBER, 0.0,
        "Time constant of the smoothed position track for controllers (SPEC 11.7): the state rows "
        "get x_ctrl, y_ctrl, z_ctrl, the position with every update's jump absorbed and let out "
        "with this time constant; the filter state is untouched. 0: no track.", "s", ge(0)),
    Key("pitch_limit_deg", NUMBER, 89.0,
        "|pitch| is clamped to this after every prediction and update: the Euler rates divide by "
        "cos(pitch). Each clamp is counted and reported.", "deg", Range(0, 90, low_open=True, high_open=True)),
    Key("mode", CHOICE, "ekf",
        "ekf: the extended filter, linearised about its own estimate. lkf: the linearised filter of "
        "seed 4.1, whose Jacobians and predicted measurements are taken about the reference "
        "trajectory, which it never corrects (README: Linearised and extended mode).",
        choices=("ekf", "lkf"), label="filter mode"),
    Key("reference", STRING, "dead-reckoned",
        "Reference trajectory of mode = lkf: dead-reckoned (an extended pass over the same log with "
        "the position fixes, gps and survey, withheld) or the path of a previous run folder, whose "
        "states table is used; it must cover the log's time span. Unused in mode = ekf."),
    Key("covariance_transition", CHOICE, "jacobian",
        "Transition P is propagated with: jacobian, Phi = I + F dt (SPEC 3.4); seed-6.3.3, the "
        "seed's A(x), which lacks the ten coupling partials, so heading uncertainty never becomes "
        "position uncertainty across the track (SPEC E2). The state moves along the exact arc either way.",
        choices=("jacobian", "seed-6.3.3"), label="covariance transition"),
))

FILTER_ZUPT = Table("filter.zupt", "Zero-velocity updates (SPEC 11.5; README: Zero-velocity updates). "
                    "The speed sensors' zupt_speed_mps keys are the thresholds.", (
    Key("enabled", BOOL, True,
        "Enter zero-velocity mode when every speed reading stays below its sensor's zupt_speed_mps "
        "for dwell_s, applying v = 0, wz = 0: the state is then held and encoder, Doppler and steering "
        "readings are withheld; leave at the first faster reading."),
    Key("dwell_s", NUMBER, 1.0, "How long the speed readings must stay below their thresholds.", "s", ge(0)),
    Key("sigma_speed_mps", NUMBER, 0.01, "Standard deviation of the v = 0 pseudo-measurement.", "m/s", gt(0)),
    Key("sigma_yaw_rate_degps", NUMBER, 0.05, "Standard deviation of the wz = 0 pseudo-measurement.",
        "deg/s", gt(0)),
    Key("max_silence_s", NUMBER, 0.0,
        "Leave zero-velocity mode when no speed reading has come for longer than this (the speed "
        "sensors went silent, or were disabled, while stopped: the car may have moved off unseen). "
        "0 (default): never, for speed sensors that report only on change; for sensors that report "
        "at a steady rate, set a few of their intervals.", "s", ge(0)),
))

FILTER_FAILURE = Table("filter.failure", "Failing sensors and divergence (SPEC 11.4; README: Failing sensors "
                       "and divergence).", (
    Key("enabled", BOOL, True,
        "Watch every sensor's gated readings: disable a sensor that keeps failing the gate while "
        "a sensor measuring the same state passes; recover when none passes (divergence)."),
    Key("max_consecutive_gated", INTEGER, 5,
        "A sensor trips when this many of its readings in a row are gated, over at least min_gated_s; "
        "0 turns this test off.", "", ge(0)),
    Key("min_gated_s", NUMBER, 2.0,
        "The shortest run of gated readings that trips a sensor (from the first to the last), so that "
        "a fast sensor is not judged on a fraction of a second.", "s", ge(0)),
    Key("window_readings", INTEGER, 50, "Number of a sensor's last readings the gated fraction is taken over.",
        "", ge(1)),
    Key("max_gated_fraction", NUMBER, 0.5,
        "A sensor trips when more than this fraction of its last window_readings were gated; 1 turns "
        "this test off.", "", Range(0, 1, low_open=True)),
    Key("jump_nis", NUMBER, 100.0,
        "A lone sensor (no peer passed) whose run of gated readings began with a NIS of at least this, "
        "within jump_gap_s of its last accepted reading, jumped: it is disabled, not followed (a filter "
        "cannot drift that far between two readings); 0 turns this test off.", "", ge(0)),
    Key("jump_gap_s", NUMBER, 3.0,
        "The longest time from a sensor's last accepted reading to its first gated one that can show a "
        "jump (a reading interval or two; after a longer gap the filter may have drifted).", "s", ge(0)),
    Key("recovery", CHOICE, "inflate",
        "What a divergence does: inflate multiplies P by inflate_factor; reinitialise gives the states "
        "the tripped sensor measures their [filter.initial] variances (cross-covariances zero), so "
        "that its next readings set them.", choices=("inflate", "reinitialise"), label="recovery"),
    Key("inflate_factor", NUMBER, 10.0, "P is multiplied by this on a divergence (recovery = inflate).", "", gt(1)),
    Key("probation_s", NUMBER, 30.0,
        "A disabled sensor's readings are tested against the gate, not applied, from this long after it "
        "was disabled; 0: a disabled sensor stays disabled.", "s", ge(0)),
    Key("probation_passes", INTEGER, 10,
        "Passes in a row (a repeat of the previous value does not count) that bring a sensor on "
        "probation back.", "", ge(1)),
))

FILTER_INITIAL = Table("filter.initial", "Initial state and its standard deviations (SPEC 11.6).", (
    Key("position_m", VECTOR3, (0.0, 0.0, 0.0), "Initial nav-frame position (x east, y north, z up).", "m"),
    Key("speed_mps", NUMBER, 0.0, "Initial forward speed along body y.", "m/s"),
    Key("attitude_deg", VECTOR3, (0.0, 0.0, 0.0),
        "Initial (pitch, roll, yaw); yaw 0 = north, counter-clockwise positive.", "deg"),
    Key("yaw_rate_degps", NUMBER, 0.0, "Initial angular rate about body z.", "deg/s"),
    Key("sigma_position_m", VECTOR3, (10.0, 10.0, 10.0), "Standard deviation of x, y, z.", "m", ge(0)),
    Key("sigma_speed_mps", NUMBER, 1.0, "Standard deviation of the speed.", "m/s", ge(0)),
    Key("sigma_attitude_deg", VECTOR3, (5.0, 5.0, 10.0),
        "Standard deviation of pitch, roll and yaw.", "deg", ge(0)),
    Key("sigma_yaw_rate_degps", NUMBER, 5.0, "Standard deviation of the yaw rate.", "deg/s", ge(0)),
    Key("course_baseline_m", NUMBER, 20.0,
        "init = first-readings without a compass or AHRS yaw: the yaw and position at the start are fitted to the "
        "first position fixes over at least this distance (README: Initialisation).", "m", gt(0)),
))

PROCESS_NOISE = Table("process_noise", "Per-step process noise of the body-frame model (SPEC 5).", (
    Key("sigma_step_s", NUMBER, 0.1,
        "The cycle T at which Kelly's per-step sigmas below are specified. They are read as "
        "spectral densities q = sigma(T)^2 / T and integrated over each real step, so the "
        "tuning does not depend on how finely time is sliced.", "s", Range(0, 10, low_open=True)),
    Key("a_max_mps2", NUMBER, 1.0,
        "Kelly's largest acceleration of the vehicle, read as white noise: the velocity's sigma grows "
        "as a_max sqrt(t T) (T = sigma_step_s), so an acceleration held near a_max for seconds, with "
        "no speed sensor to follow it, outruns the filter; set it well above the sustained "
        "accelerations, not at them (README: The filter).", "m/s^2", gt(0)),
    Key("a_weights", VECTOR3, (0.1, 1.0, 0.3),
        "Weights of a_max along body x, y, z.", "", ge(0)),
    Key("omega_max_degps", NUMBER, 15.0, "Largest angular rate of the vehicle.", "deg/s", gt(0)),
    Key("omega_weights", VECTOR3, (0.07, 0.07, 0.25),
        "Weights of omega_max about body x, y, z.", "", ge(0)),
    Key("tau_s", NUMBER, 0.7, "Time to go from zero to the largest angular rate.", "s", gt(0)),
    Key("rate_gap_s", NUMBER, 0.0,
        "A gap in the yaw rate's readings: a span predicted more than this after the last reading "
        "applied of a sensor measuring wz (gyro, steering) has the yaw-acceleration noise of "
        "rate_gap_alpha_degps2 instead of omega_weights[2] omega_max / tau_s (README: The filter). "
        "Set it above the sensors' usual interval; 0: no gap rule.", "s", ge(0)),
    Key("rate_gap_alpha_degps2", NUMBER, 50.0,
        "The bound on the yaw acceleration |dwz/dt| of the real motion, used in a gap of the yaw "
        "rate's readings (rate_gap_s).", "deg/s^2", gt(0)),
))

VEHICLE = Table("vehicle", "Vehicle geometry.", (
    Key("wheelbase_m", NUMBER, 2.7, "Distance between the axles (steering model, SPEC 6.5).", "m", gt(0)),
))

HEALTH = Table("health", "Thresholds of the health verdict in summary.json (README: Health verdict). "
               "A sensor's used components are those accepted, gated, not_finite or "
               "innovation_invalid.", (
    Key("max_rejection_rate_warn", NUMBER, 0.02,
        "Warn when more than this fraction of a sensor's used components was rejected (gated, "
        "not_finite or innovation_invalid).", "", Range(0, 1)),
    Key("max_rejection_rate_fail", NUMBER, 0.10,
        "Fail when more than this fraction was rejected; at least max_rejection_rate_warn.", "", Range(0, 1)),
    Key("nis_ratio_warn", NUMBER, 1.5,
        "Warn when a sensor's mean NIS is outside its 95% chi-square band and the ratio mean NIS / "
        "dof is above this or below its inverse; 1 warns whenever the mean NIS leaves the band.", "", ge(1)),
    Key("nis_ratio_fail", NUMBER, 3.0,
        "Fail when mean NIS / dof is above this or below its inverse; at least nis_ratio_warn.",
        "", ge(1)),
    Key("bias_sigma_multiple", NUMBER, 3.0,
        "Warn of an innovation bias when a field's |mean innovation| exceeds this many standard "
        "errors (RMS / sqrt(n)) and bias_fraction_of_sigma of its mean innovation sigma.", "", gt(0)),
    Key("bias_fraction_of_sigma", NUMBER, 0.1,
        "The second bias limit, as a fraction of the field's mean innovation sigma.", "", ge(0)),
    Key("max_silence_s", NUMBER, 10.0,
        "Warn when a sensor gives no reading for longer than this between the start and the end "
        "of the run (survey sensors, whose readings are sporadic, are not checked).", "s", gt(0)),
    Key("inert_gate_ratio", NUMBER, 0.1,
        "Warn that a sensor's gate is nearly inert when in every field the RMS innovation is below "
        "this fraction of the mean innovation sigma; 0 turns the check off.", "", Range(0, 1, high_open=True)),
))

NAV_FRAME = Table("nav_frame", "The nav frame that gps fixes given as geodetic, ECEF or UTM coordinates are "
                  "converted into (SPEC 10; README: Geodesy); it is recorded in the run's manifest.", (
    Key("kind", CHOICE, "enu",
        "enu: local tangent plane at the origin (x east, y north, z up, m). utm: the UTM grid of utm_zone "
        "(x easting, y northing, z ellipsoidal height, m); fixes outside the zone are counted in a warning.",
        choices=("enu", "utm"), label="nav frame kind"),
    Key("origin", CHOICE, "first-fix",
        "first-fix: the first converted gps fix of the logs in time order (origin_* unused); configured: "
        "origin_lat_deg and origin_lon_deg, which must then be given, and origin_height_m.",
        choices=("first-fix", "configured"), label="nav frame origin"),
    Key("origin_lat_deg", NUMBER, 0.0, "WGS-84 latitude of the origin (origin = configured).", "deg",
        Range(-90, 90)),
    Key("origin_lon_deg", NUMBER, 0.0, "WGS-84 longitude of the origin (origin = configured).", "deg",
        Range(-180, 180)),
    Key("origin_height_m", NUMBER, 0.0, "Ellipsoidal height of the origin (origin = configured).", "m"),
    Key("utm_zone", INTEGER, 0,
        "Zone of kind = utm; 0: the origin's zone (Norway and Svalbard exceptions included).", "", Range(0, 60)),
    Key("write_geodetic", BOOL, False,
        "Add lat, lon (WGS-84 deg) and height (ellipsoidal m) of the state position to the states table; "
        "needs a georeferenced frame (origin = configured, or a gps sensor with coordinates other than nav)."),
))

#: The fixed tables, in the order they are written.
FIXED_TABLES = (FILTER, FILTER_INITIAL, FILTER_ZUPT, FILTER_FAILURE, PROCESS_NOISE, VEHICLE, HEALTH, NAV_FRAME)

#: Top-level table names, in the order they are written.
TOP_LEVEL = ("filter", "process_noise", "vehicle", "sensors", "inputs", "health", "nav_frame")

SENSORS_DOC = (
    "One table [sensors.<name>] per sensor; <name> uses letters, digits, '_' and '-' and is the "
    "value of the 'sensor' column of a log. 'type' selects the keys that follow it."
)

#: The key that selects the other keys of a sensor table.
TYPE_KEY = Key("type", CHOICE, REQUIRED, "Sensor type (SPEC 6).", choices=tuple(sorted(SENSOR_TYPES)),
               label="sensor type")

#: Keys of every sensor table, in the order they are written.
SENSOR_COMMON_KEYS = (
    TYPE_KEY,
    Key("enabled", BOOL, True, "false: the sensor's readings are not applied to the filter."),
    Key("gate", BOOL, True, "Reject readings whose innovation fails the chi-square gate."),
    Key("gate_probability", NUMBER, 0.997,
        "Gate probability: a reading is rejected when its NIS exceeds the chi-square quantile "
        "of this probability with as many degrees of freedom as the sensor has fields.",
        "", Range(0, 1, low_open=True, high_open=True)),
    Key("time_offset_s", NUMBER, 0.0,
        "Latency correction: a reading's event time is its logged time plus this; events are "
        "ordered by event time. kalnav replay --time-offset overrides it.", "s"),
)


def _speed_noise(sigma_min_mps: float, scale_factor: float, zupt_speed_mps: float) -> tuple:
    """Keys of a speed sensor whose sigma is max(sigma_min, scale_factor*|v|) (SPEC 6.1, 6.2),
    with its zero-velocity threshold (SPEC 11.5)."""
    return (
        Key("sigma_min_mps", NUMBER, sigma_min_mps, "Floor of the speed standard deviation.", "m/s", gt(0)),
        Key("scale_factor", NUMBER, scale_factor,
            "Standard deviation per unit speed: sigma = max(sigma_min_mps, scale_factor*|v|).",
            "", Range(0, 1, high_open=True)),
        Key("zupt_speed_mps", NUMBER, zupt_speed_mps,
            "Zero-velocity threshold: a reading below this |speed| votes 'stopped' ([filter.zupt]).",
            "m/s", gt(0)),
        Key("lateral_offset_m", NUMBER, 0.0,
            "Mounting: body x (right positive) of the wheel or radar from the reference point; it reads "
            "v + wz * lateral_offset_m along body y (a rear-left wheel 0.76 m left: -0.76).", "m"),
    )


#: Calibration keys (``kalnav calibrate`` writes them; README: Calibration). Their defaults
#: correct nothing. The models undo ``z = (1 + scale_error) truth + bias (+ cubic truth^3)
#: (+ dev(psi))`` before the filter sees a reading.
_SCALE_ERROR = Key("scale_error", NUMBER, 0.0,
                   "Calibration: the sensor reads (1 + scale_error) times the true value; readings are "
                   "divided by (1 + scale_error) before the filter.", "", Range(-0.5, 0.5))


def _deviation(name: str) -> Key:
    """The Fourier deviation of a yaw reading at the true yaw (compass, AHRS yaw)."""
    return Key(name, FOURIER, (),
               "Calibration: deviation of the yaw reading, dev(psi) = a1 cos psi + b1 sin psi + a2 cos 2psi + "
               "b2 sin 2psi at the true yaw psi, as [a1, b1] or [a1, b1, a2, b2]; [] for none. Readings are "
               "corrected to the psi with psi + bias + dev(psi) = reading.", "deg")


def _position_fix(sigma_m: tuple) -> tuple:
    """Keys of a position fix of a point at a body-frame lever arm (SPEC 6.6, 6.7)."""
    return (
        Key("sigma_m", VECTOR3, sigma_m, "Standard deviation of the nav x, y, z fix.", "m", gt(0)),
        Key("lever_arm_body_m", VECTOR3, (0.0, 0.0, 0.0),
            "Position of the fixed point in the body frame (x right, y forward, z up).", "m"),
        Key("bias_m", VECTOR3, (0.0, 0.0, 0.0),
            "Calibration: bias of the nav x, y, z fix, subtracted from each reading.", "m"),
    )


#: The log fields of a gps sensor by its ``coordinates`` key (README: Geodesy).
GPS_COORDINATE_FIELDS = MappingProxyType({
    "nav": ("x", "y", "z"),
    "geodetic": ("lat", "lon", "height"),
    "ecef": ("ecef_x", "ecef_y", "ecef_z"),
    "utm": ("easting", "northing", "height"),
})

_GPS_COORDINATES = (
    Key("coordinates", CHOICE, "nav",
        "What the log gives: nav: x, y, z in the nav frame (m); geodetic: lat, lon (WGS-84 deg), height "
        "(ellipsoidal m); ecef: ecef_x, ecef_y, ecef_z (m); utm: easting, northing (m, utm_zone and "
        "hemisphere), height (m). Converted into [nav_frame] once, before the replay; an empty height "
        "is a horizontal fix.", choices=tuple(GPS_COORDINATE_FIELDS), label="gps coordinates"),
    Key("utm_zone", INTEGER, 0, "UTM zone of coordinates = utm (1..60, required then).", "", Range(0, 60)),
    Key("hemisphere", CHOICE, "north", "Hemisphere of coordinates = utm (south: false northing 10,000 km).",
        choices=("north", "south"), label="hemisphere"),
)

#: Quality columns a gps reading may carry (long format, or "gps.<name>" in [inputs.<name>.columns]).
GPS_QUALITY_FIELDS = ("hdop", "fix_type", "satellites")

_GPS_QUALITY = (
    Key("sigma_per_hdop_m", NUMBER, 0.0,
        "Horizontal sigma per unit HDOP: a reading with an hdop value gets sigma x = sigma y = hdop * this "
        "(z keeps sigma_m; per-row sigma columns take precedence). 0: hdop does not set the sigma.", "m", ge(0)),
    Key("max_hdop", NUMBER, 0.0,
        "Readings with an hdop above this (or without one) are not applied (ledger reason low_quality); 0: no limit.",
        "", ge(0)),
    Key("min_satellites", INTEGER, 0,
        "Readings with fewer satellites than this (or without a satellites value) are not applied (ledger reason "
        "low_quality); 0: no limit.", "", ge(0)),
    Key("accept_fix_types", INTEGERS, (),
        "The fix_type values applied; readings with another fix_type (or none) are not (ledger reason "
        "low_quality). []: every reading, whatever its fix_type."),
)


#: Columns a gyro reading may carry from its IMU ("gyro.<name>" in [inputs.<name>.columns]): the
#: accelerometer's forward specific force (m/s^2, body y) and the pitch rate (rad/s, about body x,
#: nose up positive). The filter does not use them; kalnav calibrate times the speed sensors
#: against them (kalnav_cli.calibration.acceleration). They ride on the gyro's rows, so they are on
#: the gyro's clock.
GYRO_IMU_FIELDS = ("acc_forward", "pitch_rate")


def quality_fields(type_name: str) -> tuple:
    """The extra columns a sensor's readings may carry: a gps sensor's quality columns, a gyro's
    IMU columns (:data:`GYRO_IMU_FIELDS`), else none."""
    return {"gps": GPS_QUALITY_FIELDS, "gyro": GYRO_IMU_FIELDS}.get(type_name, ())


def logged_fields(type_name: str, params) -> tuple:
    """The field names a log gives for a sensor: its type's, or those of a gps sensor's coordinates."""
    if type_name == "gps":
        return GPS_COORDINATE_FIELDS[params["coordinates"]]
    return SENSOR_TYPES[type_name].fields


#: Type-specific keys of each sensor type, in the order they are written.
SENSOR_PARAM_KEYS = MappingProxyType({
    "encoder": _speed_noise(0.02, 0.01, 0.1) + (_SCALE_ERROR,),
    "doppler": _speed_noise(0.05, 0.02, 0.2) + (
        Key("slant_deg", NUMBER, 0.0, "Beam depression angle; the reading is v*cos(slant).", "deg",
            Range(0, 85)),
        _SCALE_ERROR,
    ),
    "steering": (
        Key("sigma_deg", NUMBER, 0.5, "Standard deviation of the road-wheel angle.", "deg", gt(0)),
        Key("steering_ratio", NUMBER, 1.0, "Road-wheel angle = reading / steering_ratio.", "", gt(0)),
        Key("min_speed_mps", NUMBER, 0.3,
            "Readings are discarded while |v| is below this speed (SPEC 6.5).", "m/s", ge(0)),
        Key("bias_deg", NUMBER, 0.0, "Calibration: bias b of the road-wheel angle reading "
            "b + (1 + scale_error) alpha + cubic_per_rad2 alpha^3.", "deg", Range(-45, 45)),
        _SCALE_ERROR,
        Key("cubic_per_rad2", NUMBER, 0.0, "Calibration: cubic term of the road-wheel angle reading; readings "
            "are corrected to the alpha solving the cubic.", "1/rad^2"),
    ),
    "gyro": (
        Key("sigma_degps", NUMBER, 0.3, "Standard deviation of the rate about body z.", "deg/s", gt(0)),
        Key("bias_degps", NUMBER, 0.0, "Calibration: bias of the rate, subtracted from each reading.", "deg/s"),
    ),
    "compass": (
        Key("sigma_deg", NUMBER, 2.0, "Standard deviation of the yaw.", "deg", gt(0)),
        Key("convention", CHOICE, "yaw_rad",
            "yaw_rad: the yaw column is Kelly's yaw in radians; heading_deg: it holds the heading "
            "in degrees clockwise from magnetic north (SPEC 1.6).",
            choices=("yaw_rad", "heading_deg"), label="compass convention"),
        Key("declination_deg", NUMBER, 0.0,
            "Magnetic declination, east positive; used with heading_deg.", "deg", Range(-180, 180)),
        Key("bias_deg", NUMBER, 0.0, "Calibration: bias of the yaw (after the convention), counter-clockwise "
            "positive.", "deg", Range(-180, 180)),
        _deviation("deviation_deg"),
    ),
    "ahrs": (
        Key("sigma_deg", NUMBER, 0.5, "Standard deviation of pitch and roll.", "deg", gt(0)),
        Key("yaw_sigma_factor", NUMBER, 3.0, "Yaw standard deviation = yaw_sigma_factor*sigma_deg.",
            "", ge(1)),
        Key("bias_deg", VECTOR3, (0.0, 0.0, 0.0), "Calibration: biases of pitch, roll and yaw, subtracted "
            "(the yaw's with its deviation).", "deg", Range(-180, 180)),
        _deviation("yaw_deviation_deg"),
    ),
    "gps": _position_fix((1.5, 1.5, 3.0)) + _GPS_COORDINATES + _GPS_QUALITY,
    "survey": _position_fix((0.05, 0.05, 0.05)),
})

INPUTS_DOC = (
    "One table [inputs.<name>] per file layout that is not kalnav's long format. A log file "
    "whose basename matches 'match' is read with this mapping."
)

#: Keys of every input mapping table, in the order they are written.
INPUT_KEYS = (
    Key("match", STRING, REQUIRED, "fnmatch glob on the file's basename, e.g. \"dr*.csv\"."),
    Key("time_column", STRING, REQUIRED, "Column holding the time stamps."),
    Key("time_scale", NUMBER, 1.0,
        "Seconds per unit of the time column (0.001 for milliseconds).", "s/unit", gt(0)),
    Key("time_offset_s", NUMBER, 0.0,
        "Added to the scaled time: t = time*time_scale + time_offset_s.", "s"),
    Key("columns", MAPPING, REQUIRED,
        "Non-empty table \"sensor.field\" = \"column name\": the column feeding each field of a "
        "configured sensor (keys quoted, since they contain a dot)."),
    Key("scale", MAPPING, MappingProxyType({}),
        "Table \"sensor.field\" = multiplier applied to that column (keys of 'columns'; not 0)."),
    Key("unusable_rows", MAPPING, MappingProxyType({}),
        "Table \"column name\" = [values]: a row whose cell in that column is one of the values is "
        "unusable, and every reading of it (all its sensors) is ledgered low_quality, counted and "
        "warned about (README: Input logs)."),
)


STATES_DOC = (
    "Calibration states appended to the filter's state vector (seed 5; SPEC 7; README: "
    "Calibration states): one table [sensors.<name>.states.<state>] per state, <state> being "
    "scale_error (encoder, doppler, steering, gyro: the sensor reads (1 + k) times the truth), "
    "bias (every field of the sensor) or bias_<field> (one field). Values are in the state's "
    "unit: a fraction for scale_error; for a bias m/s (encoder, doppler), deg (steering, "
    "compass, ahrs), deg/s (gyro) or m (gps, survey)."
)

#: Correlation models of a calibration state (the names of kalnav_cli.core.correlation.MODEL_NAMES).
STATE_MODELS = ("random_constant", "random_walk", "gauss_markov", "random_ramp", "walk_constant_ramp")

#: Keys of a calibration-state table and the models each optional key applies to.
STATE_KEYS = (
    Key("model", CHOICE, "random_constant",
        "Correlation model (SPEC 7): random_constant, random_walk (psd), gauss_markov (tau_s; "
        "sigma is also its stationary sigma), random_ramp (rate_sigma) or walk_constant_ramp "
        "(psd, rate_sigma, rate_psd); the ramps add a rate state '<state>_rate'.",
        choices=STATE_MODELS, label="correlation model"),
    Key("initial", NUMBER, 0.0, "Value at the start, in the state's unit."),
    Key("sigma", NUMBER, REQUIRED, "Standard deviation of the initial value, in the state's unit.", "", gt(0)),
    Key("psd", NUMBER, 0.0, "Power spectral density of the value's random walk (unit^2/s).", "", ge(0)),
    Key("tau_s", NUMBER, 0.0, "Time constant of the Gauss-Markov process.", "s", ge(0)),
    Key("rate_sigma", NUMBER, 0.0, "Standard deviation of the initial rate (unit/s).", "", ge(0)),
    Key("rate_psd", NUMBER, 0.0, "Power spectral density of the rate's random walk (unit^2/s^3).", "", ge(0)),
    Key("unit", STRING, "", "Optional: the state's unit as you mean it; an error when it is not the state's."),
)
STATE_KEY_MODELS = MappingProxyType({
    "psd": ("random_walk", "walk_constant_ramp"),
    "tau_s": ("gauss_markov",),
    "rate_sigma": ("random_ramp", "walk_constant_ramp"),
    "rate_psd": ("walk_constant_ramp",),
})

#: Sensor types that may have a scale-error state.
SCALED_TYPES = ("encoder", "doppler", "steering", "gyro")

#: Unit of the bias of each sensor type, as the user writes it.
BIAS_UNITS = MappingProxyType({
    "encoder": "m/s", "doppler": "m/s", "steering": "deg", "gyro": "deg/s", "compass": "deg", "ahrs": "deg",
    "gps": "m", "survey": "m",
})


def calibration_states(type_name: str) -> MappingProxyType:
    """The calibration-state tables a sensor of type ``type_name`` may have -> their unit
    (``"fraction"`` for a scale error)."""
    names = {"scale_error": "fraction"} if type_name in SCALED_TYPES else {}
    names["bias"] = BIAS_UNITS[type_name]
    for field in SENSOR_TYPES[type_name].fields:
        names[f"bias_{field}"] = BIAS_UNITS[type_name]
    return MappingProxyType(names)


def sensor_keys(type_name: str) -> tuple:
    """All keys of a sensor table of type ``type_name`` (common keys first)."""
    return SENSOR_COMMON_KEYS + SENSOR_PARAM_KEYS[type_name]
