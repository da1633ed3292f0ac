"""Registry of the built-in measurement models: sensor type names, codes and fields.

The order of :data:`SENSOR_TYPES` is the fixed tie-break priority of events that share a time
stamp (see :mod:`kalnav_cli.replay.events`): speed sensors first, so that the steering model
sees the speed measured at the same instant, then rates, attitude and finally position fixes.
"""

from dataclasses import dataclass


@dataclass(frozen=True)
class SensorType:
    """Static description of a sensor type.

    Attributes
    ----------
    name : str
        Type name as written in the config (``type = "gps"``).
    code : int
        Integer code used by the replay loop.
    fields : tuple of str
        Measurement components in order; the log columns holding them.
    angle_fields : tuple of bool
        True where the component is an angle (innovation wrapped to [-pi, pi)).
    reference : str
        Where the model comes from (seed section / SPEC section).
    """

    name: str
    code: int
    fields: tuple
    angle_fields: tuple
    reference: str

    @property
    def dim(self) -> int:
        """Number of scalar components."""
        return len(self.fields)


ENCODER, DOPPLER, STEERING, GYRO, COMPASS, AHRS, GPS, SURVEY = range(8)

SENSOR_TYPES = {
    t.name: t
    for t in (
        SensorType("encoder", ENCODER, ("v",), (False,), "seed 7.1, 8.3.1; SPEC 6.1"),
        SensorType("doppler", DOPPLER, ("v",), (False,), "seed 7.2, 8.3.2; SPEC 6.2"),
        SensorType("steering", STEERING, ("steer",), (True,), "seed 7.5, 8.3.4; SPEC 6.5"),
        SensorType("gyro", GYRO, ("wz",), (False,), "seed 7.4 (rate gyro about body z); SPEC 1.3"),
        SensorType("compass", COMPASS, ("yaw",), (True,), "seed 7.3; SPEC 6.3"),
        SensorType("ahrs", AHRS, ("pitch", "roll", "yaw"), (True, True, True), "seed 7.4, 8.3.3; SPEC 6.4"),
        SensorType("gps", GPS, ("x", "y", "z"), (False, False, False), "seed 9.2; SPEC 6.7"),
        SensorType("survey", SURVEY, ("x", "y", "z"), (False, False, False), "seed 9.1; SPEC 6.6"),
    )
}

#: Largest number of components of any sensor type (width of the event value arrays).
MAX_FIELDS = max(t.dim for t in SENSOR_TYPES.values())

#: Union of all field names, in first-seen order: the field columns of a long-format log.
ALL_FIELDS = tuple(dict.fromkeys(f for t in SENSOR_TYPES.values() for f in t.fields))
