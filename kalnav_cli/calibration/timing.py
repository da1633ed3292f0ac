"""A sensor's time offset against a reference, from the cross-correlation of its calibration
fit's residual with the reference's rate (see :func:`~kalnav_cli.calibration.lsq.fit_time_offset`).

Sign convention: that of ``sensors.<name>.time_offset_s`` and ``kalnav replay --time-offset``:
a reading's event time is its logged time plus the offset. A sensor whose clock runs 0.2 s late
(its stamps 0.2 s after the instants it measured) gets ``time_offset_s = -0.2``. The estimate is
relative to the reference sensor's clock and to the times given: with readings at event times
it is the correction to add to the configured offset.
"""

from kalnav_cli.calibration.estimates import Estimate, undetermined
from kalnav_cli.calibration.lsq import fit_time_offset
from kalnav_cli.calibration.observability import check_time_offset

NAME = "time_offset_s"


def offset_of_fit(sensor: str, build, rows, against: str) -> Estimate:
    """The time offset of the linear fit ``build(lag) -> (design, observed, valid)`` on ``rows``
    (bool mask), against the reference named ``against``."""
    method = f"{sensor} residual correlated with the rate of {against}"
    lag, sigma = fit_time_offset(build, rows)
    note = check_time_offset(lag, sigma)
    data = {"residuals": int(rows.sum())}
    if note:
        return undetermined(sensor, NAME, "s", method, note, data)
    return Estimate(sensor, NAME, "s", lag, sigma, method, data)
