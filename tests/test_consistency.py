"""Filter consistency on seeded simulations (NEES and NIS inside chi-square bounds).

Monte Carlo over ``N_RUNS`` seeds of the ``clean`` scenario (noise only, no biases), replayed with
the built-in default config. The test is the classical one (Bar-Shalom): averaged over the runs,
NEES is chi-square with ``N_RUNS * 8`` degrees of freedom divided by ``N_RUNS``, and each
sensor's NIS chi-square with ``N_RUNS * m`` over ``N_RUNS``; the grand means over runs and time
must lie inside those two-sided 95% bands.

That band takes each run's time-averaged NIS as one draw, so it is wide (about 0.59 to 1.48 for
one dof). Pooled over every reading of the 20 runs, the band is about +-1-2 %, and there the
built-in tuning is conservative for every sensor (measured 2026-12-24: gyro 0.62, encoder 0.88,
steering 0.91, Doppler 0.94, compass 0.94, AHRS 2.74 of 3, GPS 2.93 of 3): its process noise is
Kelly's bound on the vehicle's accelerations, not the clean drive's actual ones, and the mean is
over accepted readings (the gate cuts the tail). The pooled test below asserts the direction that
matters, no sensor over-confident, and a floor of half the dof against a tuning gone slack.
"""

import numpy as np
import pytest
from scipy.stats import chi2

from kalnav_cli.io.writers import write_table
from kalnav_cli.pipeline import replay
from kalnav_cli.sim import simulate
from kalnav_cli.truth import covariance_matrices, nees, state_errors

N_RUNS = 20


def mc_band(dof_per_run, n_runs=N_RUNS, probability=0.95):
    a = (1 - probability) / 2
    return chi2.ppf([a, 1 - a], n_runs * dof_per_run) / n_runs


@pytest.fixture(scope="module")
def monte_carlo(tmp_path_factory):
    folder = tmp_path_factory.mktemp("mc")
    runs = []
    for seed in range(N_RUNS):
        sim = simulate("clean", seed)
        path = folder / f"clean_{seed}.parquet"
        write_table(path, sim.log, "parquet")
        result = replay([path])
        errors = state_errors(result.tables["states"], sim.truth)
        runs.append((result, errors, nees(errors, covariance_matrices(result.tables["covariance"]))))
    return runs


def test_mean_nees_inside_band(monte_carlo):
    mean_nees = np.mean([run_nees.mean() for _, _, run_nees in monte_carlo])
    lo, hi = mc_band(8)
    print(f"mean NEES over {N_RUNS} runs: {mean_nees:.2f} (95% band {lo:.2f} to {hi:.2f})")
    assert lo <= mean_nees <= hi


@pytest.mark.parametrize("sensor", ["encoder", "doppler", "steering", "gyro", "compass", "ahrs", "gps"])
def test_mean_nis_of_each_sensor_inside_band(monte_carlo, sensor):
    per_run = [result.summary["sensors"][sensor] for result, _, _ in monte_carlo]
    mean_nis = np.mean([s["mean_nis"] for s in per_run])
    dof = np.mean([s["mean_dof"] for s in per_run])
    lo, hi = mc_band(dof)
    print(f"{sensor}: mean NIS {mean_nis:.2f} for {dof:.2f} dof (95% band {lo:.2f} to {hi:.2f})")
    assert lo <= mean_nis <= hi


def test_gate_rejects_about_its_nominal_rate_on_clean_data(monte_carlo):
    """With no outliers, a 0.997 gate rejects about 0.3% of readings, not a flood and not none."""
    res = [result.tables["residuals"] for result, _, _ in monte_carlo]
    gated = sum(int(np.sum(r["reason"] == "gated")) for r in res)
    used = sum(int(np.sum(np.isin(r["reason"], ["accepted", "gated"]))) for r in res)
    assert 0.0 < gated / used < 0.01


def test_errors_are_explained_by_sigma(monte_carlo):
    """RMS of error/sigma per state stays below 1.5 (the pyins habit) for every state."""
    ratios = []
    for result, errors, _ in monte_carlo:
        states = result.tables["states"]
        sigma = np.column_stack([states[f"sigma_{n}"] for n in ("x", "y", "z", "v", "pitch", "roll", "yaw", "wz")])
        ratios.append(np.sqrt(np.mean((errors / sigma) ** 2, axis=0)))
    worst = np.max(np.mean(ratios, axis=0))
    assert worst < 1.5


@pytest.mark.parametrize("sensor", ["encoder", "doppler", "steering", "gyro", "compass", "ahrs", "gps"])
def test_pooled_nis_of_each_sensor_is_not_over_confident(monte_carlo, sensor):
    per_run = [result.summary["sensors"][sensor] for result, _, _ in monte_carlo]
    n = sum(s["readings_accepted"] for s in per_run)
    nis = sum(s["mean_nis"] * s["readings_accepted"] for s in per_run) / n
    dof = sum(s["mean_dof"] * s["readings_accepted"] for s in per_run)
    upper = chi2.ppf(0.975, dof) / n
    print(f"{sensor}: pooled mean NIS {nis:.3f} over {n} readings (upper 97.5% bound {upper:.3f})")
    assert 0.5 * dof / n <= nis <= upper
