"""Codes the replay loop writes into the residual ledger, and their names in output tables.

Every scalar measurement component gets one ledger row with one of these reasons; nothing is
dropped without a row (modelled on PX4 EKF2's aid-source status record).
"""

ACCEPTED = 0      # used by the filter
GATED = 1         # failed the chi-square innovation gate on S = H P H^T + R (SPEC 11.4)
LOW_SPEED = 2     # steering discard rule: |v| < v_min or v^2 + L^2 wz^2 < eps (SPEC 6.5)
DISABLED = 3      # the sensor is disabled in the config
NOT_FINITE = 4    # the reading (or its sigma) is +-inf
MISSING = 5       # the row carries none of its sensor's fields
DUPLICATE = 6     # exact repeat of an earlier row of the same file
INVALID = 7       # the innovation or its variance came out non-finite or non-positive
WITHHELD = 8      # withheld by a what-if alteration of the run (--drop, --only, --outage, --decimate)
INITIALISATION = 9  # consumed by filter.init = "first-readings": it set initial states, not applied again
ZUPT = 10         # withheld in zero-velocity mode: encoder, Doppler and steering while stopped (SPEC 11.5)
SENSOR_FAILED = 11  # the failure check disabled the sensor (SPEC 11.4); on probation it is tested, not applied
LOW_QUALITY = 12  # dropped by a gps quality rule (gps_quality) or an unusable row (inputs.<name>.unusable_rows)

#: Name of each reason code, as written in ``residuals.reason``.
REASON_NAMES = (
    "accepted",
    "gated",
    "discarded_low_speed",
    "disabled",
    "not_finite",
    "missing",
    "duplicate",
    "innovation_invalid",
    "withheld",
    "initialisation",
    "zupt",
    "sensor_failed",
    "low_quality",
)

#: Loop status codes.
STATUS_OK = 0
STATUS_COVARIANCE_INVALID = 1

#: Kinds of the loop's filter events; :mod:`kalnav_cli.replay.filter_events` says what each
#: carries and turns them into records.
ZUPT_START, ZUPT_END, SENSOR_DISABLED, SENSOR_REENABLED, DIVERGENCE, PITCH_CLAMPED = range(6)

#: Name of each event kind, as written in the ``filter_events`` records.
EVENT_NAMES = ("zupt_start", "zupt_end", "sensor_failed", "sensor_reenabled", "divergence", "pitch_clamped")

#: What the failure check saw (the ``cause`` of a ``sensor_failed`` or ``divergence`` event).
CAUSE_CONSECUTIVE = 1  # max_consecutive_gated readings in a row were gated
CAUSE_FRACTION = 2     # more than max_gated_fraction of the last window_readings were gated
CAUSE_FROZEN = 3       # the sensor's output was frozen while a sensor measuring the same state was gated
CAUSE_JUMP = 4         # a lone sensor's readings jumped away from the filter right after an accepted one
CAUSE_SILENT = 5       # zero-velocity mode ended: no speed reading for longer than max_silence_s

#: Name of each cause (index = code; 0 = none).
CAUSE_NAMES = ("", "consecutive_gated", "gated_fraction", "frozen_output", "jump", "speed_silent")

