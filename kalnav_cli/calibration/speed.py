"""Speed scale errors ``z = (1 + k) v``: against position fixes (encoder distance vs GPS or
survey; see :mod:`~kalnav_cli.calibration.alignment`) or against another speed sensor (Doppler
vs encoder)."""

import numpy as np

from kalnav_cli.calibration.alignment import Alignment, combined_scale
from kalnav_cli.calibration.estimates import Estimate, undetermined
from kalnav_cli.calibration.lsq import fit_linear, time_blocks
from kalnav_cli.calibration.motion import Series
from kalnav_cli.calibration.observability import (
    ALIGN_WINDOW_S,
    MIN_SPEED_MPS,
    check_distance,
)
from kalnav_cli.calibration.timing import offset_of_fit

NAME = "scale_error"


def scale_from_fixes(sensor: str, alignment: "Alignment | None", fixes_text: str, heading_text: str,
                     missing: "str | None") -> Estimate:
    """``k = 1/s - 1`` from the combined window scale ``s`` of ``alignment``.

    ``missing`` is the reason when there are no usable fixes or no heading (then ``alignment``
    is None).
    """
    method = f"{sensor} distance vs {fixes_text} positions in windows of {ALIGN_WINDOW_S:g} s, heading {heading_text}"
    if missing:
        return undetermined(sensor, NAME, "1", method, missing)
    distance = float(np.sum(alignment.distance_m)) if alignment is not None else 0.0
    note = check_distance(distance, f"{sensor} scale")
    if note:
        return undetermined(sensor, NAME, "1", method, note, {"distance_m": distance})
    s, sigma_s = combined_scale(alignment)
    motion_s = float(np.sum(alignment.end_s - alignment.start_s))
    data = {"windows": len(alignment.scale), "fixes": alignment.fixes, "rejected_coordinates": alignment.rejected,
            "distance_m": distance, "span_s": motion_s}
    # k = 1/s - 1;  sigma_k = sigma_s / s^2
    return Estimate(sensor, NAME, "1", 1.0 / s - 1.0, sigma_s / s**2,
                    f"{method}: {distance:.0f} m over {motion_s:.0f} s of motion in {data['windows']} windows", data)


def scale_vs_speed(sensor: str, speed: Series, reference: Series, reference_name: str,
                   reference_scale: Estimate) -> list:
    """Scale error and time offset of ``speed`` against another speed sensor.

    Fits the ratio ``z = r z_ref`` over readings where the reference moves (``|z_ref| >=
    MIN_SPEED_MPS``); with the reference's own scale error ``k_ref``,
    ``1 + k = r (1 + k_ref)``. Without ``k_ref`` the ratio is reported in the note only.

    Returns
    -------
    list of Estimate
        ``scale_error`` and ``time_offset_s`` (against the reference's clock).
    """
    def build(lag):
        z_ref, valid = reference.at(speed.t + lag)
        return z_ref[:, None], speed.values, valid

    design, observed, valid = build(0.0)
    rows = valid & (np.abs(design[:, 0]) >= MIN_SPEED_MPS)
    method = f"{sensor} speed vs {reference_name} speed"
    if rows.sum() < 2:
        note = f"no moving readings shared with {reference_name}: {sensor} scale not determined"
        return [undetermined(sensor, NAME, "1", method, note), undetermined(sensor, "time_offset_s", "s", method, note)]
    fit = fit_linear(design[rows], observed[rows], time_blocks(speed.t[rows]))
    ratio, sigma_ratio = float(fit.params[0]), float(fit.sigmas[0])
    data = {"readings": int(fit.kept.sum()), "outliers": int((~fit.kept).sum()),
            "span_s": float(np.ptp(speed.t[rows])), "ratio": ratio, "ratio_sigma": sigma_ratio}
    method = f"{method}: {data['readings']} moving readings over {data['span_s']:.0f} s"
    used = rows.copy()
    used[rows] = fit.kept
    offset = offset_of_fit(sensor, build, used, f"{reference_name} speed")
    if not reference_scale.determined:
        note = (f"{reference_name} scale not determined: {sensor} known only relative to it "
                f"((1 + k) / (1 + k_{reference_name}) = {ratio:.5f} +- {sigma_ratio:.5f})")
        return [undetermined(sensor, NAME, "1", method, note, data), offset]
    k_ref, sigma_ref = reference_scale.value, reference_scale.sigma
    # 1 + k = r (1 + k_ref);  sigma^2 = (1 + k_ref)^2 sigma_r^2 + r^2 sigma_ref^2
    sigma = float(np.hypot((1.0 + k_ref) * sigma_ratio, ratio * sigma_ref))
    method = f"{method}; 1 + k = ratio (1 + k_{reference_name})"
    return [Estimate(sensor, NAME, "1", ratio * (1.0 + k_ref) - 1.0, sigma, method, data, fit.residual_sigma), offset]
