"""Robust linear least squares with an honest covariance, and time offsets (seed 16.1).

The covariance of a fit is ``s^2 (A^T A)^-1`` with ``s^2 = RSS / (n - p)``: the fit's covariance
scaled by the residual misfit. Residuals of a calibration fit are often correlated in time (a
reference that drifts slowly), which that formula ignores; so it is inflated, when there are
enough blocks, to cover the clustered ("sandwich") covariance over blocks of
:data:`~kalnav_cli.calibration.observability.CLUSTER_S` seconds.
"""

from dataclasses import dataclass

import numpy as np

from kalnav_cli.calibration.observability import (
    CLUSTER_S,
    LAG_HALF_SPAN_S,
    LAG_TOLERANCE_S,
    MAX_OUTLIER_FRACTION,
    MAX_TIME_OFFSET_S,
    MIN_CLUSTERS,
    OUTLIER_SIGMAS,
)

#: Largest number of outlier-rejection passes.
_MAX_PASSES = 5
#: Largest number of Gauss-Newton steps of a time offset.
_MAX_LAG_ITERATIONS = 10


@dataclass(frozen=True)
class LinearFit:
    """A least-squares fit ``y = A p`` over the rows it kept.

    Attributes
    ----------
    params : numpy.ndarray, shape (p,)
    covariance : numpy.ndarray, shape (p, p)
        Scaled by the misfit (and inflated for clustered residuals, see the module docstring).
    residual_sigma : float
        ``sqrt(RSS / (n - p))`` over the kept rows, in the unit of ``y``.
    kept : numpy.ndarray of bool, shape (n,)
        Rows used; the others were outliers beyond OUTLIER_SIGMAS robust sigmas.
    """

    params: np.ndarray
    covariance: np.ndarray
    residual_sigma: float
    kept: np.ndarray

    @property
    def sigmas(self) -> np.ndarray:
        """Standard deviation of each parameter, shape (p,)."""
        return np.sqrt(np.diag(self.covariance))


def time_blocks(t_s: np.ndarray) -> np.ndarray:
    """Block number of each time (s, shape (n,)) in blocks of CLUSTER_S seconds."""
    return np.floor((t_s - t_s.min(initial=0.0)) / CLUSTER_S).astype(np.int64) if t_s.size else t_s.astype(int)


def fit_linear(design: np.ndarray, observed: np.ndarray, blocks: np.ndarray) -> LinearFit:
    """Least squares ``observed ~ design @ p`` with outlier rejection.

    Parameters
    ----------
    design : numpy.ndarray, shape (n, p)
    observed : numpy.ndarray, shape (n,)
    blocks : numpy.ndarray of int, shape (n,)
        Block of each row for the clustered covariance (e.g. :func:`time_blocks`).

    Returns
    -------
    LinearFit
        Rows beyond OUTLIER_SIGMAS times 1.4826 MAD of the residuals are dropped and the fit
        repeated, until no row changes (at most five passes); if that would drop more than
        MAX_OUTLIER_FRACTION of the rows, none is dropped. Needs n > p rows.
    """
    kept = np.ones(len(observed), dtype=bool)
    for _ in range(_MAX_PASSES):
        params = np.linalg.lstsq(design[kept], observed[kept], rcond=None)[0]
        residual = observed - design @ params
        # robust sigma = 1.4826 median(|r - median r|)
        center = np.median(residual[kept])
        robust = 1.4826 * np.median(np.abs(residual[kept] - center))
        again = np.abs(residual - center) <= OUTLIER_SIGMAS * robust if robust > 0 else kept
        if np.array_equal(again, kept):
            break
        if np.sum(~again) > MAX_OUTLIER_FRACTION * len(observed):
            kept = np.ones(len(observed), dtype=bool)
            break
        kept = again
    params = np.linalg.lstsq(design[kept], observed[kept], rcond=None)[0]
    return fit_covariance(design[kept], observed[kept] - design[kept] @ params, blocks[kept], params, kept)


def fit_covariance(design, residual, blocks, params, kept) -> LinearFit:
    """The :class:`LinearFit` of ``params`` with its misfit-scaled covariance, inflated by the
    largest clustered-to-plain variance ratio when the residuals of ``blocks`` (time blocks,
    shape (n,)) are correlated (module docstring). ``design`` (n, p) and ``residual`` (n,) are
    the kept rows; ``kept`` is stored as given."""
    n, p = design.shape
    # s^2 = RSS / (n - p);  C = s^2 (A^T A)^-1
    misfit = float(residual @ residual) / max(n - p, 1)
    normal_inverse = np.linalg.pinv(design.T @ design)
    covariance = misfit * normal_inverse
    labels, block = np.unique(blocks, return_inverse=True)
    if len(labels) >= MIN_CLUSTERS:
        scores = np.zeros((len(labels), p))
        np.add.at(scores, block, design * residual[:, None])
        # C_cl = G/(G-1) (A^T A)^-1 (sum_g s_g s_g^T) (A^T A)^-1,  s_g = A_g^T r_g
        clustered = len(labels) / (len(labels) - 1) * normal_inverse @ (scores.T @ scores) @ normal_inverse
        ratio = np.diag(clustered) / np.where(np.diag(covariance) > 0, np.diag(covariance), np.inf)
        covariance = covariance * max(1.0, float(ratio.max()))
    return LinearFit(params, covariance, float(np.sqrt(misfit)), kept)


def fit_time_offset(build, rows: np.ndarray) -> tuple:
    """The time shift of a linear fit's reference that best explains its residuals (Gauss-Newton).

    The reading at logged time ``t`` is compared with the reference at ``t + lag``: ``y(t + lag) =
    A(t + lag) p``. Linearised in the lag, ``y ~ A p + J d`` with ``J = d(A p - y)/dt`` (a central
    difference over +-LAG_HALF_SPAN_S); ``p`` and ``d`` are fitted together and ``lag += d`` until
    ``d`` is below LAG_TOLERANCE_S. Fitting ``d`` is regressing the residual on the reference's
    rate: the residual's cross-correlation with it. The central difference uses reference samples
    other than those interpolated at ``t``, so the interpolation noise (smaller between samples
    than at them) does not pull the lag, as it pulls a search for the least misfit.

    Parameters
    ----------
    build : callable
        ``build(lag_s) -> (design (n, p), observed (n,), valid (n,) bool)``.
    rows : numpy.ndarray of bool, shape (n,)
        Rows to use (e.g. those a fit at lag 0 kept); rows that are not valid are dropped.

    Returns
    -------
    lag_s, sigma_s : float
        The lag, whose sigma is from the joint fit's covariance scaled by the misfit; sigma is inf
        when the residual has no rate to correlate with, and lag is nan when it leaves
        +-MAX_TIME_OFFSET_S.
    """
    lag = 0.0
    for _ in range(_MAX_LAG_ITERATIONS):
        (design, observed, valid), ahead, behind = (build(lag + d) for d in (0.0, LAG_HALF_SPAN_S, -LAG_HALF_SPAN_S))
        use = rows & valid & ahead[2] & behind[2]
        if use.sum() <= design.shape[1] + 1:
            return 0.0, float("inf")
        params = np.linalg.lstsq(design[use], observed[use], rcond=None)[0]
        # J = d(A p - y)/dt, central difference (y may depend on the lag too)
        rate = ((ahead[0][use] - behind[0][use]) @ params - (ahead[1][use] - behind[1][use])) / (2.0 * LAG_HALF_SPAN_S)
        joint = np.column_stack((design[use], rate))
        joint_params = np.linalg.lstsq(joint, observed[use], rcond=None)[0]
        fit = fit_covariance(joint, observed[use] - joint @ joint_params, np.zeros(use.sum(), dtype=np.int64),
                               joint_params, use)
        step, sigma = float(fit.params[-1]), float(fit.sigmas[-1])
        if not np.isfinite(sigma) or sigma == 0.0:
            return lag, float("inf")
        lag += step
        if abs(lag) > MAX_TIME_OFFSET_S:
            return float("nan"), sigma
        if abs(step) < LAG_TOLERANCE_S:
            break
    return lag, sigma
