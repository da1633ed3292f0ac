"""Compass deviation as a short Fourier series in heading (seed 8.3.3.3), against an absolute
heading reference::

    wrap(z - psi) = c0 + a1 cos psi + b1 sin psi + a2 cos 2psi + b2 sin 2psi

``c0`` is the bias. The harmonics need the log to turn through a full circle; with less, only
``c0`` is fitted and it holds the deviation averaged over the headings driven.
"""

import numpy as np

from kalnav_cli.calibration.estimates import Estimate, undetermined
from kalnav_cli.calibration.lsq import fit_linear
from kalnav_cli.calibration.motion import Series
from kalnav_cli.calibration.observability import (
    check_heading_coverage,
    heading_coverage_deg,
)
from kalnav_cli.calibration.timing import NAME as TIME_OFFSET
from kalnav_cli.calibration.timing import offset_of_fit
from kalnav_cli.core.angles import wrap

#: Names of the harmonic coefficients, in the order of the design columns after c0.
HARMONICS = ("deviation_a1", "deviation_b1", "deviation_a2", "deviation_b2")


def _design(psi: np.ndarray, columns: int) -> np.ndarray:
    return np.column_stack((np.ones_like(psi), np.cos(psi), np.sin(psi), np.cos(2 * psi), np.sin(2 * psi))[:columns])


def deviation_fit(sensor: str, prefix: str, yaw: Series, heading_at, blocks_of, reference_text: str) -> list:
    """Bias, deviation harmonics and time offset of a yaw reading.

    Parameters
    ----------
    sensor : str
    prefix : str
        Prefix of the parameter names (``""`` for a compass: ``bias``, ``deviation_a1`` ...;
        ``"yaw_"`` for an AHRS: ``yaw_bias``, ``yaw_deviation_a1`` ...).
    yaw : Series
        The readings (rad).
    heading_at : callable
        ``heading_at(t_s) -> (psi (n,), valid (n,))``: the absolute heading reference (rad).
    blocks_of : callable
        ``blocks_of(t_s) -> block (n,)`` for the clustered covariance (the reference's windows).
    reference_text : str
        What the heading reference is, for the method text.
    """
    names = [prefix + "bias"] + [prefix + name for name in HARMONICS]
    method = f"{sensor} yaw vs {reference_text}"
    psi, valid = heading_at(yaw.t)
    coverage = heading_coverage_deg(psi[valid])
    note = check_heading_coverage(coverage, f"{sensor} deviation")
    columns = 1 if note else 5
    if valid.sum() <= columns:
        missing = f"no {sensor} readings with a heading reference: {sensor} yaw not calibrated"
        return [undetermined(sensor, name, "rad", method, missing) for name in names] + [
            undetermined(sensor, TIME_OFFSET, "s", method, missing)]

    def build(lag):
        psi_lag, valid_lag = heading_at(yaw.t + lag)
        return _design(psi_lag, columns), wrap(yaw.values - psi_lag), valid_lag

    design, observed, _ = build(0.0)
    fit = fit_linear(design[valid], observed[valid], blocks_of(yaw.t[valid]))
    data = {"readings": int(fit.kept.sum()), "outliers": int((~fit.kept).sum()), "coverage_deg": coverage,
            "span_s": float(np.ptp(yaw.t[valid]))}
    method = f"{method}: {data['readings']} readings over {data['span_s']:.0f} s, heading coverage {coverage:.0f} deg"
    out = [Estimate(sensor, names[0], "rad", float(fit.params[0]), float(fit.sigmas[0]), method, data,
                    fit.residual_sigma, note and f"{note}; the bias includes the deviation at the headings driven")]
    for i, name in enumerate(names[1:], start=1):
        out.append(undetermined(sensor, name, "rad", method, note, data) if note else
                   Estimate(sensor, name, "rad", float(fit.params[i]), float(fit.sigmas[i]), method, data))
    used = valid.copy()
    used[valid] = fit.kept
    return out + [offset_of_fit(sensor, build, used, reference_text)]
