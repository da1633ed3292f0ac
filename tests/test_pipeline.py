"""Pipeline behaviour that needs whole replays: time slicing, event order, initial state."""

import numpy as np
import pytest

from kalnav_cli.io.writers import write_table
from kalnav_cli.pipeline import replay
from kalnav_cli.sim import simulate


@pytest.fixture(scope="module")
def clean_log(tmp_path_factory):
    """The first 60 s of a clean simulated drive, in long format."""
    sim = simulate("clean", 11)
    keep = sim.log["t"] <= 60.0
    return {k: np.asarray(v)[keep] for k, v in sim.log.items()}


def with_fast_stream(log, rate_hz):
    """The log plus a `gyro2` stream at ``rate_hz`` (readings of the true-ish rate, any value)."""
    t_fast = np.arange(0.0, 60.0, 1.0 / rate_hz) + 0.0007
    fast = {k: np.full(t_fast.size, np.nan) for k in log if k not in ("t", "sensor")}
    fast["wz"] = np.zeros(t_fast.size)
    merged = {"t": np.concatenate([log["t"], t_fast]), "sensor": np.concatenate([log["sensor"], np.full(t_fast.size, "gyro2")])}
    for k in fast:
        merged[k] = np.concatenate([log[k], fast[k]])
    order = np.argsort(merged["t"], kind="stable")
    return {k: v[order] for k, v in merged.items()}


def test_a_200_hz_sensor_does_not_change_the_tuning(clean_log, tmp_path):
    """Slicing time 40x more finely (a disabled 200 Hz stream forces a predict to each of its
    stamps) leaves states and sigmas as they were: Q is integrated over dt, not added per step."""
    base = tmp_path / "base.parquet"
    fast = tmp_path / "fast.parquet"
    write_table(base, clean_log, "parquet")
    write_table(fast, with_fast_stream(clean_log, 200.0), "parquet")
    extra = ["sensors.gyro2.type=gyro", "sensors.gyro2.enabled=false"]
    a = replay([base], overrides=extra)
    b = replay([fast], overrides=extra)
    assert b.summary["sensors"]["gyro2"]["rejected"] == {"disabled": 12000}
    for name in ("x", "y", "v", "yaw", "wz"):
        np.testing.assert_allclose(b.tables["states"][f"sigma_{name}"], a.tables["states"][f"sigma_{name}"], rtol=0.03)
    for name in ("x", "y", "yaw"):
        moved = np.abs(b.tables["states"][name] - a.tables["states"][name])
        assert np.all(moved < 0.5 * a.tables["states"][f"sigma_{name}"]), name


def test_per_step_noise_would_have_changed_the_tuning(clean_log, tmp_path):
    """The control for the test above: per-step variances added at every 5 ms predict would
    scale the densities by T/dt = 20; a 20x larger speed density (a_max x sqrt(20)) visibly
    changes sigma_v, so the tolerance above is tight enough to catch it."""
    base = tmp_path / "base.parquet"
    write_table(base, clean_log, "parquet")
    a = replay([base])
    inflated = replay([base], overrides=["process_noise.a_max_mps2=4.47"])  # q_V scales with a_max^2: 20x
    ratio = inflated.tables["states"]["sigma_v"][100:].mean() / a.tables["states"]["sigma_v"][100:].mean()
    assert ratio > 1.3


def test_initial_state_and_sigmas_come_from_the_config(clean_log, tmp_path):
    path = tmp_path / "log.parquet"
    write_table(path, clean_log, "parquet")
    result = replay(
        [path],
        overrides=["filter.initial.position_m=[100,200,3]", "filter.initial.sigma_position_m=[1e-6,1e-6,1e-6]",
                   "sensors.gps.enabled=false", "sensors.survey.enabled=false"],
    )
    states = result.tables["states"]
    assert states["x"][0] == pytest.approx(100.0, abs=1e-3) and states["y"][0] == pytest.approx(200.0, abs=1e-3)
    assert states["sigma_x"][0] < 1e-3
