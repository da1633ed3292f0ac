"""Chi-square quantiles used by gates and bands agree with scipy.stats."""

import numpy as np
from scipy.stats import chi2

from kalnav_cli.core.chi2 import chi2_band, chi2_quantile


def test_quantiles_match_scipy_stats():
    for dof in (1, 2, 3, 8, 160, 3000):
        for p in (0.025, 0.5, 0.95, 0.997):
            assert np.isclose(chi2_quantile(p, dof), chi2.ppf(p, dof), rtol=1e-10)


def test_gate_thresholds_of_spec():
    """SPEC 11.4: 8.81, 11.62 and 13.93 for m = 1, 2, 3 at 0.997."""
    np.testing.assert_allclose(chi2_quantile(0.997, [1, 2, 3]), [8.81, 11.62, 13.93], atol=0.005)


def test_band_is_two_sided():
    lo, hi = chi2_band(8, 0.95)
    assert np.isclose(lo, chi2.ppf(0.025, 8)) and np.isclose(hi, chi2.ppf(0.975, 8))
