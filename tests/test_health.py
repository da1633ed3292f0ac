"""Health verdict: each check fires on a ledger built to trip it, and a clean run stays quiet."""

import json
import math

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.stats import chi2

from kalnav_cli.cli.main import cli
from kalnav_cli.coded import Coded
from kalnav_cli.config import load_config
from kalnav_cli.errors import ConfigError
from kalnav_cli.health import assess_health, failures
from kalnav_cli.io.writers import write_table
from kalnav_cli.ledger_stats import LedgerStats
from kalnav_cli.models.registry import ALL_FIELDS
from kalnav_cli.pipeline import replay
from kalnav_cli.replay.records import REASON_NAMES
from kalnav_cli.sim import simulate
from kalnav_cli.summary import nis_band, summary_markdown

THRESHOLDS = load_config().health
GATE_1DOF = float(chi2.ppf(0.997, 1))
RATE_HZ = 10.0
DURATION_S = 60.0


def ledger(innovation, sigma=0.1, reasons=None, t=None, gate=GATE_1DOF, sensor="enc", field="v"):
    """Residual rows of a one-field sensor: one row per innovation (reason 'accepted' by default)."""
    innovation = np.asarray(innovation, dtype=float)
    n = innovation.size
    return {
        "t": np.arange(n) / RATE_HZ if t is None else np.asarray(t, dtype=float),
        "sensor": np.full(n, sensor, dtype=object),
        "field": np.full(n, field, dtype=object),
        "innovation": innovation,
        "innovation_sigma": np.full(n, sigma),
        "gate": np.full(n, gate),
        "reason": np.full(n, "accepted", dtype=object) if reasons is None else np.asarray(reasons, dtype=object),
    }


def sensor_summary(res, type_name="encoder", enabled=True):
    """The summary entry build_summary would give these rows (one component per reading)."""
    accepted = res["reason"] == "accepted"
    nu = res["innovation"][accepted]
    nis = (nu / res["innovation_sigma"][accepted]) ** 2
    reasons, counts = np.unique(res["reason"][~accepted], return_counts=True)
    n = int(accepted.sum())
    return {
        "type": type_name,
        "enabled": enabled,
        "components": int(res["t"].size),
        "accepted": n,
        "rejected": dict(zip(reasons.tolist(), counts.tolist())),
        "fields": {res["field"][0]: {
            "accepted": n,
            "innovation_mean": float(nu.mean()) if n else None,
            "innovation_rms": float(math.sqrt(np.mean(nu**2))) if n else None,
        }} if res["field"].size else {},
        "mean_nis": float(nis.mean()) if n else None,
        "mean_dof": 1.0 if n else None,
        "nis_band_95": nis_band(n, n) if n else None,
    }


def health_of(*ledgers, names=None, types=None, enabled=None, thresholds=THRESHOLDS):
    """assess_health over sensors given by their ledgers (run from 0 to DURATION_S)."""
    names = names or [res["sensor"][0] for res in ledgers]
    types = types or ["encoder"] * len(ledgers)
    enabled = enabled or [True] * len(ledgers)
    summary = {
        "t_start_s": 0.0,
        "t_end_s": DURATION_S,
        "sensors": {n: sensor_summary(r, t, e) for n, r, t, e in zip(names, ledgers, types, enabled)},
    }
    residuals = {key: np.concatenate([res[key] for res in ledgers]) for key in ledgers[0]}
    return assess_health(summary, stats_of(residuals, names), thresholds)


def stats_of(residuals, names):
    """The LedgerStats of a test ledger (text columns as str; every component its own reading)."""
    stats = LedgerStats(names, ALL_FIELDS)
    coded = {key: Coded(np.array([labels.index(text) for text in residuals[key]], dtype=np.int64), labels)
             for key, labels in (("sensor", tuple(names)), ("field", ALL_FIELDS), ("reason", REASON_NAMES))}
    accepted = residuals["reason"] == "accepted"
    stats.add(residuals | coded | {
        "accepted": accepted, "nis": (residuals["innovation"] / residuals["innovation_sigma"]) ** 2,
        "dof": np.ones(accepted.size, np.int64), "first_of_reading": np.ones(accepted.size, bool)})
    return stats


def normal(n=600, scale=1.0, seed=0):
    """n standard-normal innovations of a sensor whose sigma is 0.1, times ``scale``, exactly zero-mean."""
    draws = np.random.default_rng(seed).standard_normal(n)
    draws = (draws - draws.mean()) / draws.std()
    return 0.1 * scale * draws


def checks(health, sensor="enc"):
    return [(f["check"], f["level"]) for f in health["sensors"][sensor]["findings"]]


# --------------------------------------------------------------------------- each check


def test_a_consistent_sensor_passes():
    health = health_of(ledger(normal()))
    assert health["overall"] == "pass"
    assert health["sensors"]["enc"] == {"verdict": "pass", "findings": []}
    assert health["thresholds"]["max_rejection_rate_warn"] == 0.02 and health["thresholds"]["max_silence_s"] == 10.0


@pytest.mark.parametrize("n_gated,level", [(6, None), (18, "warn"), (72, "fail")])
def test_rejection_rate_warns_above_2_and_fails_above_10_percent(n_gated, level):
    reasons = np.full(600, "accepted", dtype=object)
    reasons[:n_gated] = "gated"
    health = health_of(ledger(normal(), reasons=reasons))
    found = [f for f in health["sensors"]["enc"]["findings"] if f["check"] == "rejection_rate"]
    if level is None:
        assert found == []
        return
    [finding] = found
    assert finding["level"] == level and finding["value"] == pytest.approx(n_gated / 600)
    assert finding["limit"] == {"warn": 0.02, "fail": 0.10}[level]
    assert finding["message"].startswith(f"{n_gated} of 600 used components rejected ({n_gated / 6:.1f}%; gated: {n_gated})")


def test_rejection_rate_counts_only_used_components():
    """Readings discarded at low speed, disabled or missing are not rejections of used data."""
    reasons = np.array(["accepted"] * 500 + ["discarded_low_speed"] * 83 + ["not_finite"] * 11 + ["missing"] * 6,
                       dtype=object)
    innovation = normal()
    innovation[500:] = np.nan
    [finding] = health_of(ledger(innovation, reasons=reasons))["sensors"]["enc"]["findings"]
    assert (finding["check"], finding["level"]) == ("rejection_rate", "warn")
    assert finding["value"] == pytest.approx(11 / 511)      # 11 / 594 would be below 2%
    assert finding["message"].startswith("11 of 511 used components rejected (2.2%; not_finite: 11)")


@pytest.mark.parametrize("scale,level", [(1.0, None), (1.1, None), (math.sqrt(2.0), "warn"),
                                         (2.0, "fail"), (math.sqrt(0.5), "warn"), (0.5, "fail")])
def test_nis_warns_outside_band_and_warn_ratio_and_fails_beyond_ratio_3(scale, level):
    """Mean NIS = scale^2 for 1 dof: 1.21 is outside the band of 600 readings but inside the
    warn ratio 1.5 (quiet); 2 and 0.5 warn; 4 and 0.25 are beyond the fail ratio 3 (or 1/3)."""
    health = health_of(ledger(normal(scale=scale)))
    found = [f for f in health["sensors"]["enc"]["findings"] if f["check"] == "nis"]
    if level is None:
        assert found == []
        return
    [finding] = found
    assert finding["level"] == level and finding["value"] == pytest.approx(scale**2)
    if level == "fail":
        assert finding["limit"] == pytest.approx([1 / 3, 3.0])
        assert "beyond the fail ratio 3 (or 1/3)" in finding["message"]
    else:
        assert finding["limit"] == pytest.approx([1 / 1.5, 1.5])
        assert "outside its 95% band" in finding["message"]
    hint = "larger than the filter expects" if scale > 1 else "smaller than the filter expects"
    assert hint in finding["message"]


def test_nis_ratio_warn_1_warns_on_every_departure_from_the_band():
    strict = load_config(None, ["health.nis_ratio_warn=1"]).health
    assert checks(health_of(ledger(normal(scale=1.1)), thresholds=strict)) == [("nis", "warn")]


def test_bias_needs_both_significance_and_size():
    """A mean of 0.3 sigma over 600 readings is 7 standard errors: warn. A mean of 0.05 sigma
    is 1.2 standard errors and below 0.1 sigma: quiet. Over 60000 readings 0.05 sigma is 12
    standard errors, still quiet: too small to matter."""
    shifted = normal() + 0.03
    [finding] = health_of(ledger(shifted))["sensors"]["enc"]["findings"]
    assert (finding["check"], finding["level"], finding["value"]) == ("bias", "warn", pytest.approx(0.03))
    rms = math.sqrt(np.mean(shifted**2))
    assert finding["limit"] == pytest.approx(max(3 * rms / math.sqrt(600), 0.1 * 0.1))
    assert finding["message"].startswith("v innovations have mean 0.03 m/s, ")
    assert "0.3 innovation sigmas from zero (limits 3 and 0.1)" in finding["message"]
    assert checks(health_of(ledger(normal() + 0.005))) == []
    many = np.tile(normal(), 100) + 0.005
    assert checks(health_of(ledger(many, t=np.linspace(0, DURATION_S, many.size)))) == []


def test_bias_message_shows_angles_in_degrees():
    res = ledger(normal() * 0.1 + 0.005, sigma=0.01, field="yaw")
    [finding] = health_of(res, types=["compass"])["sensors"]["enc"]["findings"]
    assert finding["check"] == "bias" and finding["message"].startswith("yaw innovations have mean 0.286 deg")


def test_silence_warns_on_the_longest_gap_including_start_and_end():
    t = np.arange(600) / RATE_HZ
    gap = (t > 20.0) & (t < 35.5)
    res = ledger(normal()[~gap], t=t[~gap])
    [finding] = health_of(res)["sensors"]["enc"]["findings"]
    assert (finding["check"], finding["value"], finding["limit"]) == ("silence", pytest.approx(15.5), 10.0)
    assert finding["message"] == "no readings for 15.5 s (20.000 to 35.500 s), longer than 10 s"
    late = ledger(normal(), t=np.linspace(12.0, DURATION_S, 600))
    assert health_of(late)["sensors"]["enc"]["findings"][0]["message"] == (
        "no readings for 12.0 s (0.000 to 12.000 s), longer than 10 s")


def test_silence_with_repeated_times_and_a_ledger_out_of_time_order():
    # a reading's components share its time (gaps of 0); a ledger out of time order is refused
    t = np.arange(600) / RATE_HZ
    t = np.repeat(t[(t <= 20.0) | (t >= 35.5)], 2)
    res = ledger(np.resize(normal(), t.size), t=t)
    [finding] = health_of(res)["sensors"]["enc"]["findings"]
    assert finding["message"] == "no readings for 15.5 s (20.000 to 35.500 s), longer than 10 s"
    shuffled = {key: column[np.random.default_rng(3).permutation(t.size)] for key, column in res.items()}
    with pytest.raises(ValueError, match="the times of sensor 'enc' go backwards"):
        health_of(shuffled)


def test_silence_of_a_sensor_without_readings_and_of_rows_without_values():
    empty = ledger([], sensor="gyro")
    health = health_of(ledger(normal()), empty, names=["enc", "gyro"])
    assert health["sensors"]["gyro"]["findings"][0]["message"] == (
        "no readings in the run (0.000 to 60.000 s), longer than 10 s")
    assert health["overall"] == "warn"
    hollow = ledger(np.full(600, np.nan), reasons=np.full(600, "missing", dtype=object))
    assert checks(health_of(hollow)) == [("silence", "warn")]


def test_survey_sensors_are_not_checked_for_silence_and_disabled_sensors_are_not_judged():
    survey = ledger([0.1], t=[30.0], sensor="survey", field="x")
    off = ledger(np.full(10, np.nan), t=np.arange(10.0), reasons=np.full(10, "disabled", dtype=object), sensor="off")
    health = health_of(ledger(normal()), survey, off, types=["encoder", "survey", "gyro"], enabled=[True, True, False])
    assert health["sensors"]["survey"] == {"verdict": "pass", "findings": []}
    assert health["sensors"]["off"] == {"verdict": "disabled", "findings": []}
    assert health["overall"] == "pass"


def test_a_sensor_a_what_if_run_withheld_entirely_is_not_judged():
    """--drop gps: its readings are ledgered 'withheld'; judged, it would pass with no used
    reading (misleading) and warn of silence after t = 9 s."""
    dropped = ledger(np.full(10, np.nan), t=np.arange(10.0), reasons=np.full(10, "withheld", dtype=object),
                     sensor="gps")
    health = health_of(ledger(normal()), dropped, types=["encoder", "gps"])
    assert health["sensors"]["gps"] == {"verdict": "withheld", "findings": []}
    assert health["overall"] == "pass"
    # a sensor withheld only in part (an --outage) is judged as usual
    partly = ledger(np.r_[normal(n=20), np.full(5, np.nan)], t=np.arange(25.0),
                    reasons=np.r_[np.full(20, "accepted", dtype=object), np.full(5, "withheld", dtype=object)],
                    sensor="gps")
    assert health_of(ledger(normal()), partly, types=["encoder", "gps"])["sensors"]["gps"]["verdict"] != "withheld"


def test_inert_gate_warns_when_innovations_are_tiny_against_their_sigma():
    """sigma 20x the innovation spread: the ratio is 0.05, so a reading must be sqrt(8.81)/0.05
    = 59 RMS innovations off to be gated."""
    health = health_of(ledger(normal(scale=0.05)))
    [inert] = [f for f in health["sensors"]["enc"]["findings"] if f["check"] == "inert_gate"]
    assert inert["value"] == pytest.approx(0.05) and inert["limit"] == 0.1 and inert["level"] == "warn"
    assert "a reading must be about 59 RMS innovations off to be gated" in inert["message"]
    assert ("nis", "fail") in checks(health)
    gate_off = ledger(normal(scale=0.05), gate=np.inf)
    assert "inert_gate" not in [c for c, _ in checks(health_of(gate_off))]
    assert "inert_gate" not in [c for c, _ in checks(health_of(ledger(normal(scale=0.15))))]


def test_inert_gate_needs_every_field_inert():
    x = ledger(normal(scale=0.05), field="x", sensor="gps")
    y = ledger(normal(scale=1.0), field="y", sensor="gps")
    both = {key: np.concatenate([x[key], y[key]]) for key in x}
    in_time_order = np.argsort(both["t"], kind="stable")  # as a ledger is
    both = {key: column[in_time_order] for key, column in both.items()}
    summary = {"t_start_s": 0.0, "t_end_s": DURATION_S, "sensors": {"gps": {
        **sensor_summary(x, "gps"), "fields": {}, "mean_nis": None}}}
    assert assess_health(summary, stats_of(both, ["gps"]), THRESHOLDS)["sensors"]["gps"]["findings"] == []


def test_overall_is_the_worst_verdict_and_failures_names_sensor_and_check():
    reasons = np.full(600, "accepted", dtype=object)
    reasons[:120] = "gated"
    health = health_of(ledger(normal()), ledger(normal(), reasons=reasons, sensor="gps"),
                       ledger(normal() + 0.03, sensor="odo"))
    assert [health["sensors"][n]["verdict"] for n in ("enc", "gps", "odo")] == ["pass", "fail", "warn"]
    assert health["overall"] == "fail"
    assert failures(health) == ("gps rejection_rate: 120 of 600 used components rejected (20.0%; gated: 120), "
                                "above the fail limit 10.0%")
    assert failures(health_of(ledger(normal()))) == ""


def test_health_thresholds_are_validated_like_the_rest_of_the_config():
    with pytest.raises(ConfigError, match=r"^--set: health.max_rejection_rate_fail: must be >= "
                                          r"max_rejection_rate_warn \(0.02\), got 0.01$"):
        load_config(None, ["health.max_rejection_rate_fail=0.01"])
    with pytest.raises(ConfigError, match=r"^--set: health.nis_ratio_warn: must be >= 1, got 0.5$"):
        load_config(None, ["health.nis_ratio_warn=0.5"])
    with pytest.raises(ConfigError, match=r"^--set: health.silence_s: unknown key \(known in health: "):
        load_config(None, ["health.silence_s=5"])


# --------------------------------------------------------------------------- whole runs


@pytest.fixture(scope="module")
def clean_log(tmp_path_factory):
    """The first 60 s of the clean simulated drive (noise only), as Parquet."""
    sim = simulate("clean", 11)
    keep = sim.log["t"] <= DURATION_S
    path = tmp_path_factory.mktemp("clean") / "log.parquet"
    write_table(path, {k: np.asarray(v)[keep] for k, v in sim.log.items()}, "parquet")
    return path


def test_a_clean_simulated_run_is_healthy(clean_log):
    """Nothing fails on a clean run. The one finding is the gyro's NIS below its band: the
    white-noise yaw acceleration of Kelly's model, sized for corner entries (so the gyro is not
    gated there), is larger than a straight road needs; the verdict says so, as it should."""
    result = replay([clean_log])
    health = result.summary["health"]
    assert health["overall"] == "warn"
    findings = {name: s["findings"] for name, s in health["sensors"].items() if s["findings"]}
    assert list(findings) == ["gyro"]
    (gyro,) = findings["gyro"]
    assert gyro["check"] == "nis" and gyro["level"] == "warn" and gyro["value"] < 1.0
    text = summary_markdown(result.summary)
    assert "## Health: warn\n" in text and "| encoder | pass | - | - | - |" in text


def test_a_badly_tuned_run_fails_and_says_why(clean_log):
    """GPS sigma 30x too small: most fixes are gated and the NIS of the rest is far too large."""
    result = replay([clean_log], overrides=["sensors.gps.sigma_m=[0.05,0.05,0.1]"])
    health = result.summary["health"]
    assert health["overall"] == "fail" and health["sensors"]["gps"]["verdict"] == "fail"
    assert ("rejection_rate", "fail") in checks(health, "gps")
    assert "| gps | **fail** | rejection_rate | fail | " in summary_markdown(result.summary)


def test_replay_strict_exits_1_on_fail_after_writing_the_outputs(clean_log, tmp_path):
    runner = CliRunner()
    ok = runner.invoke(cli, ["replay", str(clean_log), "--out", str(tmp_path / "ok"), "--strict", "-q"])
    summary = json.loads((tmp_path / "ok" / "summary.json").read_text())
    assert summary["health"]["overall"] != "fail"
    assert ok.exit_code == 0 and ok.stderr == "".join(f"kalnav: warning: {w}\n" for w in summary["warnings"])
    bad = runner.invoke(cli, ["replay", str(clean_log), "--out", str(tmp_path / "bad"), "--strict", "-q",
                              "--set", "sensors.gps.sigma_m=[0.05,0.05,0.1]"])
    assert bad.exit_code == 1
    *warnings, error = bad.stderr.splitlines()  # the run's warnings, then the verdict's error
    assert warnings and all(line.startswith("kalnav: warning: ") for line in warnings)
    assert error.startswith("kalnav: error: health verdict fail (--strict): gps rejection_rate: ")
    assert error.endswith(f"(details in {tmp_path / 'bad'}/summary.md)")
    assert (tmp_path / "bad" / "summary.json").is_file() and (tmp_path / "bad" / "states.parquet").is_file()
    lenient = runner.invoke(cli, ["replay", str(clean_log), "--out", str(tmp_path / "lenient"), "-q",
                                  "--set", "sensors.gps.sigma_m=[0.05,0.05,0.1]"])
    # the same verdict without --strict: written, and not an error
    assert lenient.exit_code == 0 and "error" not in lenient.stderr
    assert json.loads((tmp_path / "lenient" / "summary.json").read_text())["health"]["overall"] == "fail"
    assert (tmp_path / "lenient" / "states.parquet").is_file()
