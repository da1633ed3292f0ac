"""Health verdict of a run: per-sensor checks of rejections, NIS, innovation bias, silence, gate.

:func:`assess_health` reads the run summary (:func:`kalnav_cli.summary.build_summary`) and the
residual ledger's statistics (:mod:`kalnav_cli.ledger_stats`), and returns the ``health`` entry of ``summary.json``::

    {"overall": "pass" | "warn" | "fail",
     "thresholds": {<the [health] config values>},
     "sensors": {name: {"verdict": "pass" | "warn" | "fail" | "disabled" | "withheld",
                        "findings": [{"check", "level", "message", "value", "limit"}, ...]}}}

Checks, each on one sensor (thresholds are the ``[health]`` keys):

``rejection_rate``
    rejected / used components, where used = accepted, gated, not_finite, innovation_invalid and
    rejected = the used ones not accepted; warn above ``max_rejection_rate_warn``, fail above
    ``max_rejection_rate_fail``. Value: the rate; limit: the rate exceeded.
``nis``
    r = mean NIS / mean dof of the accepted readings. Fail when r > ``nis_ratio_fail`` or
    r < 1 / ``nis_ratio_fail``; warn when the mean NIS is outside its 95% chi-square band and
    r > ``nis_ratio_warn`` or r < 1 / ``nis_ratio_warn``. Value: the mean NIS; limit: the
    interval of mean NIS that passes (at fail level: dof / r_fail to dof * r_fail).
``bias``
    per field, over accepted components: warn when ``|mean| > bias_sigma_multiple * RMS / sqrt(n)``
    (the mean is not noise) and ``|mean| > bias_fraction_of_sigma * mean(innovation_sigma)`` (it
    matters). Value: the mean innovation; limit: the larger of the two bounds (SI units, rad).
``silence``
    the longest interval without a reading (any reason but ``missing``), the run's start and end
    included; warn above ``max_silence_s``. Survey sensors (sporadic by design) are not checked.
``inert_gate``
    with the gate on: a reading is gated when its NIS exceeds g = chi2_inv(p, m), i.e. roughly
    when a component is off by more than sqrt(g) innovation sigmas. With
    ``ratio = max over fields of RMS(innovation) / mean(innovation_sigma)`` over the gated and
    accepted components, a reading must be about sqrt(g) / ratio RMS innovations off to be
    gated; warn when ``ratio < inert_gate_ratio`` (default 0.1: about 30 RMS innovations for
    p = 0.997, 1 dof), which means the gate cannot fire on any plausible error.

A disabled sensor is reported with verdict ``disabled`` and no findings, and so is a sensor whose
every reading a what-if run withheld (``--drop``, ``--only``), with verdict ``withheld``: there
is nothing to judge. Overall is the worst verdict of the other sensors. Values and limits are
in SI units and radians; messages use the units of ``summary.md`` (degrees).
"""

import dataclasses
import math

from kalnav_cli.summary import FIELD_DISPLAY

#: Verdicts from best to worst.
LEVELS = ("pass", "warn", "fail")

#: Ledger reasons of a component the filter tried to use, and those of them that were rejected.
USED_REASONS = ("accepted", "gated", "not_finite", "innovation_invalid")
REJECTED_REASONS = USED_REASONS[1:]

#: Sensor types whose readings come when they come (a surveyed point at a stop): no silence check.
SPORADIC_TYPES = ("survey",)


def assess_health(summary: dict, stats, thresholds) -> dict:
    """The health verdict of a run.

    Parameters
    ----------
    summary : dict
        As built by :func:`kalnav_cli.summary.build_summary` (``t_start_s``, ``t_end_s`` and
        ``sensors`` with ``type``, ``enabled``, ``components``, ``rejected``, ``mean_nis``,
        ``mean_dof``, ``nis_band_95`` and ``fields`` statistics are used).
    stats : LedgerStats
        The residual ledger's statistics (:class:`~kalnav_cli.ledger_stats.LedgerStats`).
    thresholds : HealthConfig
        The ``[health]`` config section.

    Returns
    -------
    dict
        ``{"overall", "thresholds", "sensors"}`` (see the module docstring); sensors in the
        order of ``summary["sensors"]``.
    """
    span = (summary["t_start_s"], summary["t_end_s"])
    sensors = {}
    for name, sensor in summary["sensors"].items():
        if not sensor["enabled"]:
            sensors[name] = {"verdict": "disabled", "findings": []}
            continue
        if sensor["components"] and _all_withheld(sensor):
            sensors[name] = {"verdict": "withheld", "findings": []}
            continue
        mine = stats.sensor(name)
        findings = [
            finding
            for check in (_rejection_rate, _nis, _bias, _silence, _inert_gate)
            for finding in check(sensor, mine, span, thresholds)
        ]
        sensors[name] = {"verdict": _worst(f["level"] for f in findings), "findings": findings}
    judged = (s["verdict"] for s in sensors.values() if s["verdict"] not in ("disabled", "withheld"))
    return {"overall": _worst(judged), "thresholds": dataclasses.asdict(thresholds), "sensors": sensors}


def _all_withheld(sensor) -> bool:
    """Every component of the sensor's readings was withheld (or absent) by a what-if run."""
    rejected = sensor["rejected"]
    return rejected.get("withheld", 0) > 0 and rejected.get("withheld", 0) + rejected.get("missing", 0) == sensor["components"]


def failures(health: dict) -> str:
    """One line naming each failing sensor, check and finding (empty when nothing fails)."""
    return "; ".join(
        f"{name} {finding['check']}: {finding['message']}"
        for name, sensor in health["sensors"].items()
        for finding in sensor["findings"]
        if finding["level"] == "fail"
    )


def _worst(levels) -> str:
    return LEVELS[max((LEVELS.index(level) for level in levels), default=0)]


def _finding(check: str, level: str, message: str, value, limit) -> dict:
    return {"check": check, "level": level, "message": message, "value": value, "limit": limit}


def _display(field: str, value_si: float) -> str:
    """A value of a measurement field in the units of summary.md: ``'0.58 deg'``."""
    unit, scale = FIELD_DISPLAY[field]
    return f"{value_si * scale:.3g} {unit}"


def _rejection_rate(sensor, stats, span, thresholds):
    n_used = sum(stats.count(r) for r in USED_REASONS)
    if n_used == 0:
        return []
    counts = {r: n for r in REJECTED_REASONS if (n := stats.count(r))}
    rate = sum(counts.values()) / n_used
    for level, limit in (("fail", thresholds.max_rejection_rate_fail), ("warn", thresholds.max_rejection_rate_warn)):
        if rate > limit:
            reasons = ", ".join(f"{r}: {n}" for r, n in counts.items())
            message = (f"{sum(counts.values())} of {n_used} used components rejected ({rate:.1%}; {reasons}), "
                       f"above the {level} limit {limit:.1%}")
            return [_finding("rejection_rate", level, message, rate, limit)]
    return []


def _nis(sensor, stats, span, thresholds):
    if sensor["mean_nis"] is None:
        return []
    mean, dof = sensor["mean_nis"], sensor["mean_dof"]
    low, high = sensor["nis_band_95"]
    ratio = mean / dof
    if ratio > 1.0:
        hint = "innovations larger than the filter expects (noise set too low, or unmodelled errors)"
    else:
        hint = "innovations smaller than the filter expects (noise or process noise set too high)"
    r_fail, r_warn = thresholds.nis_ratio_fail, thresholds.nis_ratio_warn
    if ratio > r_fail or ratio < 1.0 / r_fail:
        limit = [dof / r_fail, dof * r_fail]
        message = (f"mean NIS {mean:.3g} for {dof:.3g} dof is {ratio:.3g} times its expected value, beyond "
                   f"the fail ratio {r_fail:g} (or 1/{r_fail:g}): {hint}")
        return [_finding("nis", "fail", message, mean, limit)]
    limit = [min(low, dof / r_warn), max(high, dof * r_warn)]
    if not limit[0] <= mean <= limit[1]:
        message = (f"mean NIS {mean:.3g} for {dof:.3g} dof is outside its 95% band {low:.3g} to {high:.3g} and "
                   f"{ratio:.3g} times its expected value, beyond the warn ratio {r_warn:g} (or 1/{r_warn:g}): {hint}")
        return [_finding("nis", "warn", message, mean, limit)]
    return []


def _bias(sensor, stats, span, thresholds):
    findings = []
    for field, field_stats in sensor["fields"].items():
        n = field_stats["accepted"]
        if n == 0:
            continue
        mean, rms = field_stats["innovation_mean"], field_stats["innovation_rms"]
        # standard error of the mean innovation: RMS / sqrt(n)
        standard_error = rms / math.sqrt(n)
        mean_sigma = stats.sigma_mean(field)
        limit = max(thresholds.bias_sigma_multiple * standard_error, thresholds.bias_fraction_of_sigma * mean_sigma)
        if abs(mean) > limit:
            message = (f"{field} innovations have mean {_display(field, mean)}, {abs(mean) / standard_error:.3g} "
                       f"standard errors and {abs(mean) / mean_sigma:.3g} innovation sigmas from zero (limits "
                       f"{thresholds.bias_sigma_multiple:g} and {thresholds.bias_fraction_of_sigma:g}): a bias or "
                       f"scale error the filter does not model")
            findings.append(_finding("bias", "warn", message, mean, limit))
    return findings


def _silence(sensor, stats, span, thresholds):
    if sensor["type"] in SPORADIC_TYPES:
        return []
    gap, start, end, heard = stats.longest_silence(span)
    if gap <= thresholds.max_silence_s:
        return []
    if not heard:
        message = f"no readings in the run ({span[0]:.3f} to {span[1]:.3f} s)"
    else:
        message = f"no readings for {gap:.1f} s ({start:.3f} to {end:.3f} s)"
    message += f", longer than {thresholds.max_silence_s:g} s"
    return [_finding("silence", "warn", message, gap, thresholds.max_silence_s)]


def _inert_gate(sensor, stats, span, thresholds):
    # per field: RMS innovation over mean innovation sigma, over the components that met the gate
    ratios = stats.gate_ratios()
    if not ratios:
        return []
    ratio = float(max(ratios))
    if ratio >= thresholds.inert_gate_ratio:
        return []
    # a reading is gated once a component is about sqrt(g) sigmas, i.e. sqrt(g) / ratio RMS innovations, off
    off = math.sqrt(stats.gate_min) / ratio if ratio > 0 else math.inf
    message = (f"gate nearly inert: the RMS innovation is {ratio:.3g} of the mean innovation sigma in every field "
               f"(limit {thresholds.inert_gate_ratio:g}), so a reading must be about {off:.0f} RMS innovations "
               f"off to be gated: the sensor's sigma is far too large")
    return [_finding("inert_gate", "warn", message, ratio, thresholds.inert_gate_ratio)]
