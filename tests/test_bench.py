"""The benchmark's workload is the one the performance issue specifies (no timing is asserted)."""

from pathlib import Path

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


def test_the_ratio_to_the_c_loop_compares_best_passes_on_measurement_events():
    from kalnav_cli.bench import compare_to_reference

    loop = {"events_per_s": 615_600 / 0.2}  # kalnav's best pass: 0.2 s
    reference = {"loop_s": [0.111, 0.066, 0.08], "loop_median_s": 0.08, "n_update": 615_600}
    c_best_s, c_rate, ratio = compare_to_reference(loop, reference)
    assert c_best_s == 0.066
    assert c_rate == 615_600 / 0.066
    assert abs(ratio - 0.2 / 0.066) < 1e-12  # not 0.2 / 0.08, the median's flattering 2.5x


def test_the_c_loop_is_timed_between_the_loop_passes_and_its_passes_gathered(tmp_path):
    from kalnav_cli.bench import _Interleaved

    script = tmp_path / "run-reference.sh"
    # a stand-in reference: each run reports the passes it was asked for, slower each run
    script.write_text('n=$(cat "$BENCH_WORK/n" 2>/dev/null || echo 0); n=$((n+1)); mkdir -p "$BENCH_WORK"; '
                      'echo $n > "$BENCH_WORK/n"\n'
                      'echo "{\\"loop_s\\": [0.0$n, 0.0$((n+1))], \\"n_update\\": 10, \\"n_events\\": 20}"\n')
    between = _Interleaved(tmp_path, tmp_path / "work", passes_per_run=2)
    for _ in range(3):
        between()
    assert between.reference["loop_s"] == [0.01, 0.02, 0.02, 0.03, 0.03, 0.04]
    assert between.reference["loop_median_s"] == 0.025
    assert between.runs == [[0.01, 0.02], [0.02, 0.03], [0.03, 0.04]]  # run by run, for the pairing
    absent = _Interleaved(tmp_path / "absent", tmp_path / "work2")
    absent()
    assert absent.reference is None


def test_the_pass_by_pass_ratio_takes_the_c_passes_just_before_and_after_each_pass():
    from kalnav_cli.bench import paired_ratios

    # C runs before pass 0, between the passes and after the last; the load doubles from pass 1 on
    runs = [[0.07, 0.066], [0.14, 0.13], [0.132, 0.15], [0.14, 0.135]]
    passes = [0.17, 0.33, 0.32]
    ratios = paired_ratios(passes, 1000, runs, 1000)
    np.testing.assert_allclose(ratios, [0.17 / 0.066, 0.33 / 0.13, 0.32 / 0.132], rtol=1e-15)
    # compared per measurement event: a 10-hour loop against the C loop's one hour
    np.testing.assert_allclose(paired_ratios([10 * t for t in passes], 10_000, runs, 1000), ratios, rtol=1e-15)
    assert paired_ratios(passes, 1000, runs[:-1], 1000) == []  # runs missing: no pairing


def test_the_loop_passes_are_bracketed_by_the_reference_runs(tmp_path):
    from kalnav_cli.bench import time_loop

    log_path, config_path = build_workload(tmp_path, hours=0.01)
    calls = []
    loop = time_loop(log_path, config_path, passes=2, between=lambda: calls.append(len(calls)))
    assert len(calls) == 3  # before the first timed pass and after each
    assert len(loop["pass_s"]) == 2 and loop["loop_s"] == min(loop["pass_s"])



def test_the_arithmetic_is_timed_whole_and_in_its_parts(tmp_path):
    from kalnav_cli.bench import time_arithmetic
    from kalnav_cli.pipeline import prepare_replay

    log_path, config_path = build_workload(tmp_path, hours=0.01)
    figures = time_arithmetic(log_path, config_path, passes=2)
    assert set(figures) == {"whole_s", "predictions_s", "updates_s", "spans"}
    assert all(figures[name] > 0 for name in ("whole_s", "predictions_s", "updates_s"))
    event_t = prepare_replay([log_path], load_config(config_path)).loop_arguments[0]
    assert figures["spans"] == np.unique(event_t).size - 1


def test_the_c_loop_s_split_runs_its_kind_masks(tmp_path):
    from kalnav_cli.bench import reference_c_parts

    assert reference_c_parts(tmp_path) is None  # nothing built
    reference = tmp_path / "reference"
    (reference / "data").mkdir(parents=True)
    binary = reference / "ekf_c"
    # a stand-in for the built C loop: DATA_DIR REPS OUT KIND_MASK; its passes tell the mask
    binary.write_text('#!/bin/sh\necho "$1 $2 $3 $4" >> "$(dirname "$0")/calls"\n'
                      'echo "{\\"loop_s\\": [0.0$4, 0.00$4, 0.0$4]}"\n')
    binary.chmod(0o755)
    parts = reference_c_parts(tmp_path, passes=3)
    assert parts == {"predictions_s": 0.001, "updates_s": 0.0030}
    data = reference / "data"
    assert (reference / "calls").read_text().splitlines() == [f"{data} 3 - 1", f"{data} 3 - 30"]


def test_the_time_account_splits_the_loop_s_best_pass():
    from kalnav_cli.bench import _time_account

    loop = {"loop_s": 0.167, "events": 615_600}
    arithmetic = {"whole_s": 0.103, "predictions_s": 0.052, "updates_s": 0.029, "spans": 432000}
    reference = {"loop_s": [0.07, 0.064], "n_predict": 360000, "n_update": 615_600}
    c_parts = {"predictions_s": 0.028, "updates_s": 0.031}
    line = _time_account(loop, arithmetic, reference, c_parts)
    assert "alone (the loop's prediction and update functions over the same events, no ledger, output rows or " \
           "checks) 0.103 s, 1.6x the C loop's best pass;" in line
    assert "predictions alone 0.052 s (432000 spans; C 0.028 s over the 360000 ticks of its 1-hour workload)" in line
    assert "updates alone 0.029 s (C 0.031 s); the loop's bookkeeping the other 0.064 s of its best pass" in line
    # a 10-hour log: the ratio per measurement event, against the C loop's one hour
    ten = _time_account({"loop_s": 1.67, "events": 6_156_000}, arithmetic | {"whole_s": 1.03}, reference, c_parts)
    assert "checks) 1.030 s, 1.6x the C loop's best pass;" in ten
    alone = _time_account(loop, arithmetic, None, None)
    assert "checks) 0.103 s; its predictions alone 0.052 s (432000 spans), its updates alone 0.029 s; the" in alone


def test_whole_replay_runs_the_command_in_a_child_and_reports_its_peak(tmp_path):
    from kalnav_cli.bench import whole_replay
    from kalnav_cli.pipeline import replay

    log = Path(__file__).resolve().parents[1] / "sample_logs" / "urban" / "log.parquet"
    config = tmp_path / "config.toml"
    config.write_text(load_config().to_toml(), encoding="utf-8")
    figures = whole_replay(log, config, tmp_path / "run", "csv")
    assert set(figures) == {"wall_s", "peak_mib"}
    assert 0 < figures["wall_s"] and 50 < figures["peak_mib"] < 4096
    written = read_table(tmp_path / "run" / "states.csv")
    expected = replay([log], config).tables["states"]
    assert list(written.columns) == list(expected)
    np.testing.assert_allclose(written["sigma_yaw"], expected["sigma_yaw"], rtol=1e-12)
    np.testing.assert_allclose(written["x"], expected["x"], rtol=1e-12)
