"""Chi-square quantiles for gates and consistency bands (SPEC 11.4).

``scipy.special.gammaincinv`` gives the quantile directly, ``chi2.ppf(p, k) = 2 gammaincinv(k/2, p)``;
it spares every run the import of ``scipy.stats`` (about a second).
"""

import numpy as np
from scipy.special import gammaincinv


def chi2_quantile(probability, dof):
    """Quantile of the chi-square distribution: ``P(X <= q) = probability`` for ``dof`` degrees."""
    return 2.0 * gammaincinv(np.asarray(dof, dtype=float) / 2.0, probability)


def chi2_band(dof, probability=0.95):
    """Two-sided band ``(q(a), q(1 - a))``, ``a = (1 - probability) / 2``, holding a chi-square
    variable with ``dof`` degrees of freedom with the given probability."""
    a = (1.0 - probability) / 2.0
    return chi2_quantile(a, dof), chi2_quantile(1.0 - a, dof)
