"""Zero-velocity updates (SPEC 11.5): entered and left on measurements, state held, readings
withheld with reason ``zupt``, the pseudo-measurement, the ``zupt`` state column."""

import numpy as np
import pytest

from filter_runs import clean_drive, replay_log
from kalnav_cli.core.state import UPPER_TRIANGLE, V, WZ, X, Y, Z, covariance_column
from kalnav_cli.replay import records
from kalnav_cli.replay.engine import ledger_rows, run_filter
from kalnav_cli.replay.filter_events import filter_event_records
from kalnav_cli.replay.policy import loop_options, sensor_policy
from kalnav_cli.truth import truth_at
from test_engine import sensor_table

#: The clean drive's stop in the middle (s), from the scenario's route.
STOP = tuple(clean_drive().metadata["route"]["stops_s"][1])
NO_FIXES = ("sensors.gps.enabled=false", "sensors.survey.enabled=false")


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The clean drive with zero-velocity updates (default) and without; with and without fixes."""
    log = clean_drive().log
    folder = tmp_path_factory.mktemp("zupt")
    return {
        "on": replay_log(folder / "on", log),
        "off": replay_log(folder / "off", log, ["filter.zupt.enabled=false"]),
        "on_no_fixes": replay_log(folder / "on_nf", log, NO_FIXES),
        "off_no_fixes": replay_log(folder / "off_nf", log, NO_FIXES + ("filter.zupt.enabled=false",)),
    }


def stop_interval(run):
    """The zupt record of the middle stop."""
    (record,) = [r for r in run.kinds("zupt") if STOP[0] - 1 < r["t"] < STOP[1]]
    return record


def test_entered_after_the_dwell_once_the_car_stops_and_left_when_it_drives_off(runs):
    run = runs["on"]
    record = stop_interval(run)
    # measured speed falls below 0.1 m/s just before the stop; then 1 s of dwell
    assert STOP[0] < record["t"] < STOP[0] + 1.5
    assert record["entered_by"] in ("encoder", "doppler")
    truth = clean_drive().truth
    # left by the first speed reading above its threshold: after the car moves, before 0.3 m/s
    moving = truth["t"][(truth["t"] > STOP[0]) & (truth["v"] > 0.3)][0]
    assert STOP[1] < record["t_end"] < moving
    assert record["left_by"] in ("encoder", "doppler")
    assert record["duration_s"] == pytest.approx(record["t_end"] - record["t"])
    assert "zero-velocity mode from t = " in record["message"]
    # the state rows say so
    t, zupt = run.states["t"], run.states["zupt"]
    inside = (t >= record["t"]) & (t < record["t_end"])
    assert zupt[inside].all() and not zupt[(t > record["t_end"] + 0.1) & (t < record["t_end"] + 10)].any()
    # the drive starts at rest, and the last record is still open when the run ends at rest
    first, last = run.kinds("zupt")[0], run.kinds("zupt")[-1]
    assert first["t"] == pytest.approx(1.0) and first["t_end"] < 6.0
    assert last["left_by"] is None and last["t_end"] == run.out["final_t"]


def test_position_covariance_does_not_grow_while_stopped(runs):
    """Without fixes: the position variances are held in zup mode (only the attitude updates
    touch P), and grow over the same stop without zero-velocity updates."""
    on, off = runs["on_no_fixes"], runs["off_no_fixes"]
    record = stop_interval(on)
    t = on.states["t"]
    inside = (t >= record["t"]) & (t < record["t_end"])
    columns = [UPPER_TRIANGLE.index((i, i)) for i in (X, Y, Z)]
    for i, column in zip((X, Y, Z), columns):
        assert np.all(np.diff(on.out["state_P"][inside, column]) <= 1e-15), covariance_column(i, i)
    # without: the position variance (trace) grows while the car stands still
    trace_off = off.out["state_P"][inside][:, columns].sum(axis=1)
    assert trace_off[-1] - trace_off[0] > 3e-3  # m^2 over 15 s


def test_speed_error_at_rest_below_two_centimetres_per_second(runs):
    truth = clean_drive().truth
    on, off = runs["on"], runs["off"]
    at_rest = np.abs(truth_at(truth, on.states["t"])[:, V]) == 0.0
    in_zupt = at_rest & on.states["zupt"]
    assert at_rest.sum() > 150 and in_zupt.sum() > 0.9 * at_rest.sum()
    assert np.abs(on.states["v"][in_zupt]).max() < 0.02
    # the same rows without zero-velocity updates: the speed follows the encoder's noise
    assert np.abs(off.states["v"][in_zupt]).max() > 0.02


def test_speed_readings_and_steering_are_withheld_in_zup_mode_attitude_and_fixes_kept(runs):
    run = runs["on"]
    zupts = run.kinds("zupt")
    for sensor in ("encoder", "doppler", "steering"):
        t, reason = run.ledger(sensor)
        inside = np.zeros(t.size, dtype=bool)
        for record in zupts:
            inside |= (t >= record["t"]) & (t < record["t_end"])
        inside[-1] |= zupts[-1]["left_by"] is None and t[-1] >= zupts[-1]["t"]
        assert (reason[inside] == "zupt").all(), sensor
        assert not (reason[~inside] == "zupt").any(), sensor
        assert inside.sum() > 100
    for sensor in ("ahrs", "compass", "gyro", "gps", "survey"):
        assert "zupt" not in run.reasons(sensor), sensor
    # the survey point is taken during the stop, and applied
    assert run.reasons("survey") == {"accepted": 3}
    assert "zupt" not in runs["off"].reasons("encoder")
    assert not runs["off"].states["zupt"].any() and not runs["off"].kinds("zupt")


def test_a_speed_spike_leaves_zup_mode_and_the_dwell_enters_it_again():
    """Synthetic: an encoder at rest with one 2 m/s spike; zupt dwell 0.5 s."""
    specs = [("encoder", {"sigma_min_mps": 0.02, "scale_factor": 0.01}, 0.997)]
    n = 60
    t = np.arange(n) * 0.1
    z = np.full((n, 3), np.nan)
    z[:, 0] = 0.01
    z[30, 0] = 2.0
    sigma = np.full((n, 3), np.nan)
    sigma[:, 0] = 0.02
    s = np.zeros(n, dtype=np.int64)
    code, dim, params, angle, gate = sensor_table(specs)
    options = loop_options(zupt={"dwell_s": 0.5, "sigma_speed_mps": 0.01, "sigma_yaw_rate_degps": 0.05,
                                 "max_silence_s": 2.0})
    P0 = np.eye(8)
    out = run_filter(t, s, z, sigma, np.zeros(n, dtype=np.int64), code, dim, params, angle, gate, np.zeros(8), P0,
                     0.1, 0.1, np.full(8, 1e-2), ledger_rows(z, s, dim), *sensor_policy(["encoder"], [0.1]), options)
    zupts = filter_event_records(out, ["encoder"])
    assert [(r["t"], r["t_end"]) for r in zupts] == [(pytest.approx(0.5), pytest.approx(3.0)),
                                                     (pytest.approx(3.6), pytest.approx(5.9))]
    reasons = np.array(records.REASON_NAMES)[out["ledger_reason"]]
    assert list(reasons[:5]) == ["accepted"] * 5 and (reasons[5:30] == "zupt").all()
    assert reasons[30] == "gated"  # the spike is applied normally: the gate rejects it
    assert (reasons[31:36] == "accepted").all() and (reasons[36:] == "zupt").all()
    # the reading that enters applies v = 0, wz = 0 once (sigma 0.01 m/s and 0.05 deg/s); the state
    # and P are then held: no propagation, no Q, no second pseudo-measurement
    vv, ww = UPPER_TRIANGLE.index((V, V)), UPPER_TRIANGLE.index((WZ, WZ))
    for record in zupts:
        held = (out["state_t"] >= record["t"]) & (out["state_t"] < record["t_end"])
        assert out["state_zupt"][held].all() and held.sum() >= 20
        for column in range(out["state_P"].shape[1]):
            assert np.ptp(out["state_P"][held, column]) == 0.0
        assert np.ptp(out["state_x"][held], axis=0).max() == 0.0
        assert out["state_P"][held][0, vv] < 1e-4 and out["state_P"][held][0, ww] < np.radians(0.05) ** 2
        assert abs(out["state_x"][held][0, V]) < 0.01 and abs(out["state_x"][held][0, WZ]) < 1e-3


@pytest.mark.parametrize("max_silence_s", [2.0, 0.0])
def test_zup_mode_ends_when_the_speed_sensors_fall_silent(max_silence_s):
    """Synthetic: an encoder at rest until 1.9 s, then silent (the car may drive off unseen),
    while a gyro reads on to 6 s: zup mode ends at the first reading more than max_silence_s
    after the last speed reading, and the span since it is propagated; 0 keeps it to the end."""
    specs = [("encoder", {"sigma_min_mps": 0.02, "scale_factor": 0.01}, 0.997), ("gyro", {"sigma_degps": 0.5}, None)]
    t_enc, t_gyro = np.arange(20) * 0.1, np.arange(61) * 0.1 + 0.05
    t = np.concatenate([t_enc, t_gyro])
    s = np.concatenate([np.zeros(20, dtype=np.int64), np.ones(61, dtype=np.int64)])
    order = np.argsort(t, kind="stable")
    t, s = t[order], s[order]
    z = np.full((len(t), 3), np.nan)
    z[:, 0] = np.where(s == 0, 0.01, 0.0)
    sigma = np.full((len(t), 3), np.nan)
    sigma[:, 0] = np.where(s == 0, 0.02, np.radians(0.5))
    code, dim, params, angle, gate = sensor_table(specs)
    options = loop_options(zupt={"dwell_s": 0.5, "sigma_speed_mps": 0.01, "sigma_yaw_rate_degps": 0.05,
                                 "max_silence_s": max_silence_s})
    out = run_filter(t, s, z, sigma, np.zeros(len(t), dtype=np.int64), code, dim, params, angle, gate, np.zeros(8),
                     np.eye(8), 0.1, 0.1, np.full(8, 1e-2), ledger_rows(z, s, dim),
                     *sensor_policy(["encoder", "gyro"], [0.1, np.nan]), options)
    (record,) = filter_event_records(out, ["encoder", "gyro"])
    assert record["t"] == pytest.approx(0.5) and record["left_by"] is None
    held = (out["state_t"] >= record["t"]) & (out["state_t"] < record["t_end"])
    assert out["state_zupt"][held].all() and not out["state_zupt"][out["state_t"] >= record["t_end"]].any()
    vv = UPPER_TRIANGLE.index((V, V))
    if max_silence_s:
        # the first gyro reading more than 2 s after the encoder's last (1.9 s)
        assert record["t_end"] == pytest.approx(3.95) and record["left_because"] == "speed_silent"
        assert record["message"].endswith("until t = 3.95 s (no speed reading since t = 1.90 s)")
        # propagated from the last speed reading: P_vv grows again after the stop
        after = out["state_t"] > 4.0
        assert out["state_P"][after, vv].min() > out["state_P"][held, vv].max()
    else:
        assert record["t_end"] == out["final_t"] and record["left_because"] == "end_of_run"
