"""Survey point: the surveyed nav position of a marked point on the vehicle (seed 9.1; SPEC 6.6).

``h(x) = r`` when the marked point is the body origin; otherwise the lever-arm model of the
position fix (SPEC 6.7 with ``R_n2g = I, t = 0``), which is what this module reuses, its
calibration ``bias_m`` (a reading is corrected to ``z - bias``) included.
"""

from kalnav_cli.models.gps import convert, correct, from_config, jacobian, noise_sigma, predict

__all__ = ["convert", "correct", "from_config", "jacobian", "noise_sigma", "predict"]
