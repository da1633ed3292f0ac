"""Accuracy against ground truth on the committed sample logs.

Asserted: where GPS is present (outside outages) the horizontal RMS error is below 1.5x the GPS
sigma; through a GPS outage, and dead reckoning with GPS dropped, the error as % of the distance
travelled is below a bound about twice the measured figure (README: Sample logs and validation),
so that a regression of the dead reckoning fails. The figures are printed too.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from kalnav_cli.io.writers import read_table
from kalnav_cli.pipeline import replay
from kalnav_cli.truth import horizontal_error, state_errors

SAMPLE_LOGS = Path(__file__).resolve().parent.parent / "sample_logs"
GPS_SIGMA_M = 1.5
#: Bounds on the error as % of the distance travelled: in a GPS outage (its max; measured on
#: hilly's 2-minute outage 0.38 %), and dead reckoning with GPS dropped (final and max error;
#: measured urban 0.10 % and 0.15 %, hilly 0.27 % and 0.27 %).
OUTAGE_MAX_PERCENT = 0.8
DEAD_RECKONING_PERCENT = 0.5


def load(name):
    folder = SAMPLE_LOGS / name
    truth = read_table(folder / "truth.parquet")
    scenario = json.loads((folder / "scenario.json").read_text())
    gps = {s["name"]: s for s in scenario["parameters"]["sensors"]}["gps"]
    return folder / "log.parquet", truth, [tuple(w) for w in gps["outages_s"]]


def in_windows(t, windows):
    mask = np.zeros(len(t), dtype=bool)
    for t0, t1 in windows:
        mask |= (t >= t0) & (t <= t1)
    return mask


def distance_between(truth, t0, t1):
    d = np.interp([t0, t1], truth["t"], truth["distance_m"])
    return d[1] - d[0]


@pytest.mark.parametrize("name", ["urban", "hilly"])
def test_horizontal_rms_with_gps_below_one_and_a_half_gps_sigma(name):
    log, truth, outages = load(name)
    result = replay([log])
    t = result.tables["states"]["t"]
    err = horizontal_error(state_errors(result.tables["states"], truth))
    outside = ~in_windows(t, outages)
    rms = float(np.sqrt(np.mean(err[outside] ** 2)))
    print(f"{name}: horizontal RMS with GPS {rms:.2f} m (limit {1.5 * GPS_SIGMA_M:.2f} m)")
    for t0, t1 in outages:
        inside = in_windows(t, [(t0, t1)])
        dist = distance_between(truth, t0, t1)
        print(f"{name}: GPS outage {t0:.0f}-{t1:.0f} s: max error {err[inside].max():.2f} m over {dist:.0f} m "
              f"({100 * err[inside].max() / dist:.2f}% of distance)")
        assert 100 * err[inside].max() / dist < OUTAGE_MAX_PERCENT
    assert rms < 1.5 * GPS_SIGMA_M


@pytest.mark.parametrize("name", ["urban", "hilly"])
def test_dead_reckoning_without_gps_stays_within_half_a_percent_of_the_distance(name):
    log, truth, _ = load(name)
    result = replay([log], overrides=["sensors.gps.enabled=false", "sensors.survey.enabled=false"])
    err = horizontal_error(state_errors(result.tables["states"], truth))
    dist = float(truth["distance_m"].iloc[-1])
    print(f"{name}: dead reckoning without GPS: final error {err[-1]:.1f} m, max {err.max():.1f} m over "
          f"{dist:.0f} m ({100 * err[-1] / dist:.2f}% of distance at the end)")
    assert result.summary["sensors"]["gps"]["accepted"] == 0
    assert result.summary["sensors"]["gps"]["rejected"] == {"disabled": 3 * result.summary["sensors"]["gps"]["rows"]}
    assert np.isfinite(err).all()
    assert 100 * err[-1] / dist < DEAD_RECKONING_PERCENT and 100 * err.max() / dist < DEAD_RECKONING_PERCENT
