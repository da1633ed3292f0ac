"""Biases from rest periods: gyro bias (the true rate is zero) and AHRS pitch and roll bias
(against an attitude reference only: at rest an inclinometer reads the ground slope plus its
bias, and without a reference the two cannot be told apart)."""

import numpy as np

from kalnav_cli.calibration.estimates import Estimate, undetermined
from kalnav_cli.calibration.lsq import fit_linear, time_blocks
from kalnav_cli.calibration.motion import Series, within
from kalnav_cli.calibration.observability import check_rest


def rest_time_s(intervals: np.ndarray) -> float:
    """Total duration of the rest ``intervals`` (s), shape (k, 2)."""
    return float(np.sum(intervals[:, 1] - intervals[:, 0])) if len(intervals) else 0.0


def rest_bias(sensor: str, name: str, series: Series, intervals: np.ndarray, rest_source: str,
              reference: "Series | None", what: str) -> Estimate:
    """``bias = mean(z - reference)`` over the readings at rest (robust, outliers left out).

    Parameters
    ----------
    sensor, name : str
        The estimate's sensor and parameter name.
    series : Series
        The readings (rad or rad/s).
    intervals : numpy.ndarray, shape (k, 2)
        Rest periods (s), from :func:`~kalnav_cli.calibration.motion.rest_intervals`.
    rest_source : str
        What found the rest periods (for the method text).
    reference : Series or None
        The true value over time; None means it is zero at rest (a rate).
    what : str
        The parameter in messages, e.g. ``"gyro bias"``.
    """
    unit = "rad/s" if reference is None else "rad"
    against = "zero rate" if reference is None else "the reference attitude"
    method = f"mean {sensor} reading at rest ({rest_source} below the rest speed) against {against}"
    note = check_rest(rest_time_s(intervals), what)
    if note:
        return undetermined(sensor, name, unit, method, note, {"rest_s": rest_time_s(intervals)})
    at_rest = within(series.t, intervals)
    truth, valid = (np.zeros(series.t.shape), np.ones(series.t.shape, bool)) if reference is None \
        else reference.at(series.t)
    rows = at_rest & valid
    if rows.sum() < 2:
        return undetermined(sensor, name, unit, method, f"no {sensor} readings at rest: {what} not determined",
                            {"rest_s": rest_time_s(intervals)})
    t = series.t[rows]
    fit = fit_linear(np.ones((rows.sum(), 1)), series.values[rows] - truth[rows], time_blocks(t))
    data = {"readings": int(fit.kept.sum()), "outliers": int((~fit.kept).sum()), "stops": len(intervals),
            "rest_s": rest_time_s(intervals)}
    return Estimate(sensor, name, unit, float(fit.params[0]), float(fit.sigmas[0]),
                    f"{method}: {data['readings']} readings over {data['rest_s']:.0f} s in {len(intervals)} stops",
                    data, fit.residual_sigma)


def no_attitude_reference(sensor: str, name: str) -> Estimate:
    """The AHRS pitch or roll bias when there is no reference attitude."""
    return undetermined(
        sensor, name, "rad", "mean AHRS reading at rest against a reference attitude",
        "no attitude reference: at rest the reading is the ground slope plus the bias, which cannot be "
        f"told apart; {name.replace('_', ' ')} not determined")
