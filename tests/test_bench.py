"""The benchmark's workload is the one the performance issue specifies (no timing is asserted)."""

import numpy as np

from kalnav_cli.bench import BENCH_SENSORS, bench_config_text, build_workload
from kalnav_cli.config import load_config
from kalnav_cli.io.writers import read_table


def test_bench_config_keeps_the_workload_sensors_and_a_100_hz_predict(tmp_path):
    path = tmp_path / "bench.toml"
    path.write_text(bench_config_text())
    cfg = load_config(path)
    assert sorted(cfg.sensors) == sorted(BENCH_SENSORS)
    assert cfg.filter.predict_step_s == 0.01
    assert cfg.process_noise == load_config().process_noise  # same tuning as the sample vehicle


def test_workload_rates(tmp_path):
    log_path, _ = build_workload(tmp_path, hours=0.05)
    log = read_table(log_path)
    assert log["t"].max() <= 180.0
    counts = log["sensor"].value_counts()
    # encoder 100 Hz, AHRS 50 Hz, steering 20 Hz, GPS 1 Hz over 180 s (both ends included)
    assert abs(counts["encoder"] - 18000) <= 1 and abs(counts["ahrs"] - 9000) <= 1
    assert abs(counts["steering"] - 3600) <= 1 and abs(counts["gps"] - 180) <= 1
    assert np.all(np.diff(log["t"].to_numpy()) >= 0)
