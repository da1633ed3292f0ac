"""The validated configuration: frozen dataclasses mirroring the TOML tables.

Field names are the TOML key names (units in the names); values are in the user's units, so
angles are in degrees where a name ends in ``_deg`` or ``_degps``. Mappings are read-only.
"""

import dataclasses
import hashlib
from collections.abc import Mapping
from dataclasses import dataclass, field

from kalnav_cli.config import schema
from kalnav_cli.config.toml_text import dump_toml

_BANNER = (
    "Effective kalnav configuration, every default filled in (written by kalnav_cli.config).",
)

#: Source named in errors caused by an override.
OVERRIDE_SOURCE = "--set"


@dataclass(frozen=True)
class InitialConfig:
    """``[filter.initial]``: initial state and standard deviations (nav frame, degrees)."""

    position_m: tuple
    speed_mps: float
    attitude_deg: tuple
    yaw_rate_degps: float
    sigma_position_m: tuple
    sigma_speed_mps: float
    sigma_attitude_deg: tuple
    sigma_yaw_rate_degps: float
    course_baseline_m: float


@dataclass(frozen=True)
class ZuptConfig:
    """``[filter.zupt]``: zero-velocity updates (SPEC 11.5); the thresholds are the speed
    sensors' ``zupt_speed_mps``."""

    enabled: bool
    dwell_s: float
    sigma_speed_mps: float
    sigma_yaw_rate_degps: float
    max_silence_s: float


@dataclass(frozen=True)
class FailureConfig:
    """``[filter.failure]``: the failure check of sensors and the filter (SPEC 11.4)."""

    enabled: bool
    max_consecutive_gated: int
    min_gated_s: float
    window_readings: int
    max_gated_fraction: float
    jump_nis: float
    jump_gap_s: float
    recovery: str
    inflate_factor: float
    probation_s: float
    probation_passes: int


@dataclass(frozen=True)
class FilterConfig:
    """``[filter]``: model name, nominal predict step T (s), output rate (Hz, 0 = every step),
    initialisation mode (``"absolute"``, ``"relative"`` or ``"first-readings"``, SPEC 11.6),
    controller-track time constant (s, 0 = none, SPEC 11.7), pitch clamp (deg), filter mode
    (``"ekf"`` or ``"lkf"``, seed 4.1), the LKF's reference (``"dead-reckoned"`` or a run
    folder's path), covariance transition (``"jacobian"`` or ``"seed-6.3.3"``), and the
    ``initial``, ``zupt`` and ``failure`` tables."""

    model: str
    predict_step_s: float
    output_rate_hz: float
    init: str
    control_tau_s: float
    pitch_limit_deg: float
    mode: str
    reference: str
    covariance_transition: str
    initial: InitialConfig
    zupt: ZuptConfig
    failure: FailureConfig

    @property
    def output_step_s(self) -> float:
        """Spacing of the state output rows (s): the predict step when ``output_rate_hz`` is 0."""
        return self.predict_step_s if self.output_rate_hz == 0 else 1.0 / self.output_rate_hz


@dataclass(frozen=True)
class ProcessNoiseConfig:
    """``[process_noise]``: the per-step process noise parameters of SPEC 5."""

    sigma_step_s: float
    a_max_mps2: float
    a_weights: tuple
    omega_max_degps: float
    omega_weights: tuple
    tau_s: float
    rate_gap_s: float
    rate_gap_alpha_degps2: float


@dataclass(frozen=True)
class VehicleConfig:
    """``[vehicle]``: vehicle geometry."""

    wheelbase_m: float


@dataclass(frozen=True)
class HealthConfig:
    """``[health]``: thresholds of the run's health verdict (:mod:`kalnav_cli.health`).

    Rates are fractions of a sensor's used measurement components, ratios are of the mean NIS
    to its degrees of freedom (applied both ways: above r or below 1/r), silence is in seconds.
    """

    max_rejection_rate_warn: float
    max_rejection_rate_fail: float
    nis_ratio_warn: float
    nis_ratio_fail: float
    bias_sigma_multiple: float
    bias_fraction_of_sigma: float
    max_silence_s: float
    inert_gate_ratio: float


@dataclass(frozen=True)
class NavFrameConfig:
    """``[nav_frame]``: the frame converted gps fixes are put in (:mod:`kalnav_cli.georef`):
    kind (``"enu"`` or ``"utm"``), origin (``"first-fix"`` or ``"configured"``, then
    ``origin_lat_deg``, ``origin_lon_deg``, ``origin_height_m``), UTM zone (0 = the origin's),
    and whether the states table gets ``lat, lon, height`` columns."""

    kind: str
    origin: str
    origin_lat_deg: float
    origin_lon_deg: float
    origin_height_m: float
    utm_zone: int
    write_geodetic: bool


@dataclass(frozen=True)
class SensorConfig:
    """``[sensors.<name>]``: one sensor.

    Attributes
    ----------
    name : str
        Sensor name (the table name; the ``sensor`` column of a log).
    type : str
        Key of :data:`kalnav_cli.models.registry.SENSOR_TYPES`.
    enabled, gate : bool
        Use the readings; apply the chi-square gate.
    gate_probability : float
        Gate probability in (0, 1).
    time_offset_s : float
        Added to the logged time of each reading to give its event time (s).
    params : Mapping
        Type-specific keys -> value (float, tuple of 3 floats or str), in schema order.
    states : Mapping
        Calibration states (``[sensors.<name>.states.<state>]``): state name -> key -> value
        (``model``, ``initial``, ``sigma`` and the keys of the model of
        :data:`~kalnav_cli.config.schema.STATE_KEYS`, in the state's unit), empty for none.
    """

    name: str
    type: str
    enabled: bool
    gate: bool
    gate_probability: float
    time_offset_s: float
    params: Mapping
    states: Mapping = field(default_factory=dict)

    def to_dict(self) -> dict:
        """The sensor table as plain TOML data (name excluded: it is the table's key); the
        ``states`` sub-tables only when there are some."""
        common = {key.name: getattr(self, key.name) for key in schema.SENSOR_COMMON_KEYS}
        states = {"states": self.states} if self.states else {}
        return _plain({**common, **self.params, **states})


@dataclass(frozen=True)
class InputConfig:
    """``[inputs.<name>]``: how to read a log file in its own layout.

    Attributes
    ----------
    name : str
        Mapping name (the table name).
    match : str
        fnmatch glob on the file's basename.
    time_column : str
        Column of the time stamps; ``t_s = column*time_scale + time_offset_s``.
    time_scale : float
        Seconds per unit of the time column.
    time_offset_s : float
        Offset added after scaling (s).
    columns : Mapping
        ``"sensor.field"`` -> column name, sorted by key.
    scale : Mapping
        ``"sensor.field"`` -> multiplier of the column (a subset of the keys of ``columns``).
    unusable_rows : Mapping
        Column name -> tuple of floats, sorted by column: a row whose cell in the column is one
        of the values is unusable (every reading of it is ledgered ``low_quality``).
    """

    name: str
    match: str
    time_column: str
    time_scale: float
    time_offset_s: float
    columns: Mapping
    scale: Mapping
    unusable_rows: Mapping

    def to_dict(self) -> dict:
        """The mapping table as plain TOML data (name excluded: it is the table's key)."""
        names = (f.name for f in dataclasses.fields(self) if f.name != "name")
        return _plain({name: getattr(self, name) for name in names})


def provenance(source: str, overrides) -> str:
    """A config's source and its ``--set`` overrides: ``"car.toml with --set a.b=1 --set c=2"``."""
    return source + "".join((" with" if i == 0 else "") + f" --set {text}" for i, text in enumerate(overrides))


@dataclass(frozen=True)
class Config:
    """The whole validated configuration.

    Equality compares the effective configuration only, not ``source`` or ``overrides``.

    Attributes
    ----------
    source : str
        The path as given to :func:`load_config`, or ``"<built-in default>"``.
    filter, process_noise, vehicle
        The fixed tables.
    sensors : Mapping
        Sensor name -> :class:`SensorConfig`, in sorted-name order.
    inputs : Mapping
        Mapping name -> :class:`InputConfig`, in sorted-name order.
    health : HealthConfig
        Thresholds of the health verdict.
    nav_frame : NavFrameConfig
        The nav frame of georeferenced gps fixes.
    overrides : tuple of (tuple of str, str)
        The ``--set`` overrides applied after the file, in order: each one's key path (a tuple of
        names) and its text as given.
    """

    source: str = field(compare=False)
    filter: FilterConfig
    process_noise: ProcessNoiseConfig
    vehicle: VehicleConfig
    sensors: Mapping
    inputs: Mapping
    health: HealthConfig
    nav_frame: NavFrameConfig
    overrides: tuple = field(default=(), compare=False)

    @property
    def provenance(self) -> str:
        """The source and the overrides, :func:`provenance`."""
        return provenance(self.source, [text for _, text in self.overrides])

    def source_of(self, *key_paths) -> str:
        """What an error about the keys ``key_paths`` (tuples of names) names as its source.

        ``--set`` when an override set one of them, a table holding one, or a key inside one;
        else :attr:`source`.
        """
        for key in key_paths:
            for done, _ in self.overrides:
                if done[:len(key)] == key or key[:len(done)] == done:
                    return OVERRIDE_SOURCE
        return self.source

    def to_dict(self) -> dict:
        """The effective configuration as a nested plain dict in a fixed key order."""
        return {
            "filter": _plain(self.filter),
            "process_noise": _plain(self.process_noise),
            "vehicle": _plain(self.vehicle),
            "sensors": {name: sensor.to_dict() for name, sensor in self.sensors.items()},
            "inputs": {name: mapping.to_dict() for name, mapping in self.inputs.items()},
            "health": _plain(self.health),
            "nav_frame": _plain(self.nav_frame),
        }

    def to_toml(self) -> str:
        """The effective configuration as TOML text; loading it gives an equal config."""
        return dump_toml(self.to_dict(), header=_BANNER)

    @property
    def sha256(self) -> str:
        """Hex SHA-256 of :meth:`to_toml` (UTF-8)."""
        return hashlib.sha256(self.to_toml().encode("utf-8")).hexdigest()


def _plain(value):
    """Dataclasses and mappings -> dicts, tuples -> lists, recursively."""
    if dataclasses.is_dataclass(value):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, Mapping):
        return {name: _plain(item) for name, item in value.items()}
    if isinstance(value, tuple):
        return [_plain(item) for item in value]
    return value
