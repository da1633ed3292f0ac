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
)

#: Loop status codes.
STATUS_OK = 0
STATUS_COVARIANCE_INVALID = 1
