"""Failing sensors and divergence (SPEC 11.4): simulated faults are caught, logged and survived;
a clean run has no such event."""

import dataclasses
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from filter_runs import clean_drive, replay_log
from kalnav_cli.alterations import parse_alterations
from kalnav_cli.config import load_config
from kalnav_cli.core.angles import wrap
from kalnav_cli.core.state import N_STATES, STATE_NAMES, V, YAW
from kalnav_cli.replay import records
from kalnav_cli.replay.engine import ledger_rows, run_filter
from kalnav_cli.replay.filter_events import filter_event_records, filter_event_warnings
from kalnav_cli.replay.policy import FAIL_RECOVERY, RECOVERY_REINITIALISE, loop_options, sensor_policy
from kalnav_cli.replay.supervision import _recover, matching_factor, recovered_states
from kalnav_cli.sim import faults
from kalnav_cli.truth import state_errors, truth_at
from test_engine import sensor_table

SAMPLE_LOGS = Path(__file__).resolve().parent.parent / "sample_logs"
#: The ``[filter.failure]`` defaults as loop_options takes them.
DEFAULT_FAILURE = dataclasses.asdict(load_config(None).filter.failure)
FAILURE_KINDS = ("sensor_failed", "sensor_reenabled", "divergence", "pitch_clamped")


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return tmp_path_factory.mktemp("failures")


def test_a_clean_drive_has_no_failure_events(folder):
    for seed in (0, 1):
        run = replay_log(folder / f"clean{seed}", clean_drive(seed).log)
        assert run.kinds(*FAILURE_KINDS) == [], seed
        assert not run.out["sensor_failed"].any()
        assert filter_event_warnings(run.records) == []
        assert run.horizontal_error(clean_drive(seed).truth).max() < 3.0


def test_a_stuck_encoder_is_disabled_and_the_speed_recovered(folder):
    """Frozen at 11.5 m/s from 40 s while the car brakes to its stop at 59 s: the filter follows
    the more precise encoder and gates the Doppler; the frozen output decides which is wrong."""
    truth = clean_drive().truth
    run = replay_log(folder / "stuck", faults.stuck_sensor(clean_drive().log, "encoder", "v", 40.0))
    assert json.loads(json.dumps(run.records)) == run.records  # JSON-ready
    (failed,) = run.kinds(*FAILURE_KINDS[:2])
    assert failed["sensor"] == "encoder" and failed["cause"] == "frozen_output" and failed["other"] == "doppler"
    assert 50.0 < failed["t"] < 56.0
    assert failed["evidence"]["frozen_since_t"] == pytest.approx(40.0)
    assert failed["evidence"]["frozen_value"] == pytest.approx(11.5, abs=0.1)
    assert failed["evidence"]["repeats"] > 200
    assert "sensor 'encoder' disabled at t = " in failed["message"] and "frozen at 11.4995 since t = 40.00 s" in failed["message"]
    # every later encoder reading is ledgered sensor_failed, none applied (no probation pass:
    # a frozen output never passes)
    t, reason = run.ledger("encoder")
    assert (reason[t > failed["t"]] == "sensor_failed").all()
    assert run.out["sensor_failed"].tolist() == [name == "encoder" for name in run.prepared.sensors.names]
    # survived: the Doppler alone brakes the speed state into the stop (zero-velocity mode holds
    # it at rest), and the track stays within 6 m of the truth
    assert run.horizontal_error(truth).max() < 6.0
    t = run.states["t"]
    at_rest = run.states["zupt"] & (truth_at(truth, t)[:, V] == 0.0) & (t > 59) & (t < 75)
    assert at_rest.sum() > 140 and np.abs(run.states["v"][at_rest]).max() < 0.02


def test_a_compass_stepping_30_degrees_is_disabled_and_the_ahrs_keeps_the_heading(folder):
    truth = clean_drive().truth
    run = replay_log(folder / "compass", faults.step_bias(clean_drive().log, "compass", "yaw", 60.0,
                                                          math.radians(30.0)))
    (failed,) = run.kinds(*FAILURE_KINDS)
    assert failed["sensor"] == "compass" and failed["cause"] == "consecutive_gated" and failed["other"] == "ahrs"
    assert 61.5 < failed["t"] < 63.0  # 5 readings and 2 s of gated readings at 5 Hz
    assert failed["evidence"]["gated_in_a_row"] >= 5 and failed["evidence"]["last_nis"] > 100
    assert failed["evidence"]["since_t"] == pytest.approx(60.0, abs=0.3)
    t, reason = run.ledger("compass")
    assert set(reason[t > failed["t"]]) == {"sensor_failed"}
    assert set(reason[(t >= 60.0) & (t <= failed["t"])]) == {"gated"}
    # probation readings stay 30 deg off: never re-enabled; the ledger shows their NIS
    nis = run.out["ledger_nis"][run.prepared.loop_arguments[1][run.out["ledger_event"]] ==
                                run.prepared.sensors.names.index("compass")]
    assert np.all(nis[t > failed["t"] + 30.5] > 100)
    yaw_error = np.abs(wrap(state_errors(run.states, truth)[:, YAW]))
    assert math.degrees(yaw_error[run.states["t"] > 60].max()) < 2.0
    assert run.horizontal_error(truth).max() < 3.0


def test_a_compass_fault_that_ends_is_taken_back_after_probation(folder):
    """+30 deg from 60 s to 100 s: disabled at about 62 s, tested from 92 s, back once ten
    readings in a row pass the gate."""
    log = faults.step_bias(faults.step_bias(clean_drive().log, "compass", "yaw", 60.0, math.radians(30.0)),
                           "compass", "yaw", 100.0, math.radians(-30.0))
    run = replay_log(folder / "compass_back", log)
    failed, back = run.kinds(*FAILURE_KINDS)
    assert (failed["kind"], back["kind"]) == ("sensor_failed", "sensor_reenabled")
    assert back["sensor"] == "compass" and back["passes"] == 10
    assert back["disabled_at_t"] == pytest.approx(failed["t"])
    assert 101.5 < back["t"] < 103.0  # the 10th pass at 5 Hz
    t, reason = run.ledger("compass")
    assert set(reason[(t > failed["t"]) & (t <= back["t"])]) == {"sensor_failed"}
    assert (reason[t > back["t"]] == "accepted").mean() > 0.98
    assert not run.out["sensor_failed"].any()


def test_single_gps_jumps_of_100_m_are_gated_and_nothing_is_disabled(folder):
    truth = clean_drive().truth
    times = [30.0, 50.0, 90.0, 120.0, 150.0]
    run = replay_log(folder / "jumps", faults.position_jumps(clean_drive().log, "gps", times, (100.0, 0.0, 0.0)))
    t, reason = run.ledger("gps")
    for jump in times:
        assert list(reason[t == jump]) == ["gated"] * 3, jump
    assert run.kinds(*FAILURE_KINDS) == []
    assert run.horizontal_error(truth).max() < 3.0


def test_a_lone_gps_that_jumps_100_m_for_12_s_is_disabled_and_taken_back(folder):
    """A 12 s step of 100 m (a multipath episode) right after accepted fixes: the one position
    sensor has no peer to judge it, but a filter cannot drift 100 m in the 1 s between two fixes,
    so after 5 gated fixes the GPS is disabled as a jump; from 30 s later its fixes, back on the
    truth, are tested and it returns. The track never follows the step."""
    truth = clean_drive().truth
    log = faults.step_bias(faults.step_bias(clean_drive().log, "gps", "x", 100.0, 100.0), "gps", "x", 112.0, -100.0)
    run = replay_log(folder / "step", log)
    failed, back = run.kinds(*FAILURE_KINDS)
    assert (failed["kind"], failed["sensor"], failed["cause"], failed["t"]) == ("sensor_failed", "gps", "jump", 104.0)
    assert failed["other"] is None and failed["evidence"]["since_t"] == 100.0
    assert failed["evidence"]["last_accepted_t"] == 99.0 and failed["evidence"]["first_nis"] > 1000
    assert "it jumped; 5 readings in a row gated since t = 100.00 s" in failed["message"]
    assert "only 1.00 s after an accepted reading" in failed["message"]
    assert (back["kind"], back["sensor"], back["t"]) == ("sensor_reenabled", "gps", 143.0)
    t, reason = run.ledger("gps")
    assert set(reason[(t > 104) & (t <= 143)]) == {"sensor_failed"}
    assert run.horizontal_error(truth).max() < 3.0


def test_a_lone_gps_step_is_followed_when_the_jump_test_is_off(folder):
    """``jump_nis = 0``: the lone sensor cannot be judged, so the filter yields to it after 5
    fixes (divergence) and yields back when the step ends."""
    truth = clean_drive().truth
    log = faults.step_bias(faults.step_bias(clean_drive().log, "gps", "x", 100.0, 100.0), "gps", "x", 112.0, -100.0)
    run = replay_log(folder / "step_followed", log, ["filter.failure.jump_nis=0"])
    first, second = run.kinds(*FAILURE_KINDS)
    assert (first["kind"], first["sensor"], first["t"]) == ("divergence", "gps", 104.0)
    assert first["states"] == ["x", "y", "z", "yaw"] and first["recovery"] == "inflate" and first["factor"] > 100
    assert (second["kind"], second["t"]) == ("divergence", 116.0)
    error = run.horizontal_error(truth)
    t = run.states["t"]
    assert error[(t > 106) & (t < 112)].min() > 90.0
    assert error[t > 120].max() < 3.0


def test_the_doppler_alone_no_longer_locks_itself_out(folder):
    """The helper's case: with the encoder dropped, the Doppler cannot follow the braking with
    the sample tuning and is gated; without zero-velocity updates and the failure check the
    speed state stays high through the stop and the track ends more than 100 m off (zero-
    velocity updates alone still leave 30 m). With the failure check every lock-out is a
    divergence, recovered on the speed, and the track stays within 6 m."""
    truth = clean_drive().truth
    drop = parse_alterations(drop=["encoder"])
    log = clean_drive().log
    neither = replay_log(folder / "drop_neither", log, ["filter.failure.enabled=false", "filter.zupt.enabled=false"],
                         drop)
    assert neither.horizontal_error(truth).max() > 100.0 and neither.reasons("gps")["gated"] > 300
    assert replay_log(folder / "drop_zupt", log, ["filter.failure.enabled=false"], drop).horizontal_error(
        truth).max() > 20.0
    for recovery in ("inflate", "reinitialise"):
        for zupt in ("true", "false"):
            run = replay_log(folder / f"drop_{recovery}_{zupt}", log,
                             [f'filter.failure.recovery="{recovery}"', f"filter.zupt.enabled={zupt}"], drop)
            events = run.kinds(*FAILURE_KINDS)
            assert len(events) == 4 and {e["kind"] for e in events} == {"divergence"}
            assert {e["sensor"] for e in events} == {"doppler"} and {e["recovery"] for e in events} == {recovery}
            assert all(e["states"] == ["v"] for e in events)
            assert 54.0 < events[1]["t"] < 58.0  # braking into the stop at 59 s
            assert run.horizontal_error(truth).max() < 6.0, (recovery, zupt)
            assert run.reasons("gps")["gated"] < 30


def test_the_hilly_sample_recovers_from_its_post_outage_gps_lock_out():
    """GPS is out from 600 s to 720 s; afterwards the filter is too sure of its position and
    gated the first fixes. The lock-out is a divergence of the position."""
    from kalnav_cli.pipeline import prepare_replay

    log = [SAMPLE_LOGS / "hilly" / "log.parquet"]
    counts = {}
    for enabled in (True, False):
        prepared = prepare_replay(log, load_config(None, [f"filter.failure.enabled={str(enabled).lower()}"]))
        out = run_filter(*prepared.loop_arguments)
        events = [r for r in filter_event_records(out, prepared.sensors.names) if r["kind"] in FAILURE_KINDS]
        gps = prepared.sensors.names.index("gps")
        after = (prepared.loop_arguments[0][out["ledger_event"]] > 720) & (
            prepared.loop_arguments[1][out["ledger_event"]] == gps) & (out["ledger_reason"] == records.GATED)
        counts[enabled] = int(after.sum())
        if enabled:
            (divergence,) = events
            assert divergence["kind"] == "divergence" and divergence["sensor"] == "gps"
            assert 722.0 <= divergence["t"] <= 730.0 and divergence["evidence"]["since_t"] >= 720.0
        else:
            assert events == []
    assert counts[True] < counts[False]


def test_a_sensor_gated_half_the_time_trips_on_the_fraction():
    """Two noisy encoders (noise-free ones would look frozen); b is 1 m/s off every other reading
    (never two in a row): b trips on the gated fraction of its last 10 readings while a passes."""
    specs = [("encoder", {"sigma_min_mps": 0.02, "scale_factor": 0.0}, 0.997)] * 2
    n = 80
    t = np.repeat(np.arange(n // 2) * 0.1, 2)
    s = np.tile([0, 1], n // 2)
    z = np.full((n, 3), np.nan)
    z[:, 0] = 5.0 + np.random.default_rng(3).normal(0.0, 0.01, n)
    z[(s == 1) & (np.arange(n) % 4 == 1), 0] = 6.0
    sigma = np.where(np.isnan(z), np.nan, 0.02)
    failure = {**DEFAULT_FAILURE, "min_gated_s": 0.0, "window_readings": 10, "max_gated_fraction": 0.4,
               "probation_s": 0.0, "probation_passes": 1}
    out = _run_encoders(t, s, z, sigma, specs, failure)
    (failed,) = filter_event_records(out, ["a", "b"])
    assert (failed["sensor"], failed["other"], failed["cause"]) == ("b", "a", "gated_fraction")
    assert failed["evidence"]["gated_in_window"] == 5 and failed["evidence"]["window_readings"] == 10
    assert failed["evidence"]["gated_in_a_row"] == 1
    assert "5 of its last 10 readings gated" in failed["message"]
    reasons = np.array(records.REASON_NAMES)[out["ledger_reason"]]
    assert set(reasons[(s == 1) & (t > failed["t"])]) == {"sensor_failed"}
    assert set(reasons[s == 0]) == {"accepted"}


def _run_encoders(t, s, z, sigma, specs, failure):
    code, dim, params, angle, gate = sensor_table(specs)
    P0 = np.eye(N_STATES)
    P0[V, V] = 0.01
    x0 = np.zeros(N_STATES)
    x0[V] = 5.0
    policy = sensor_policy(["encoder"] * len(specs), [np.nan] * len(specs))
    return run_filter(t, s, z, sigma, np.zeros(len(t), dtype=np.int64), code, dim, params, angle, gate, x0, P0,
                      0.1, 0.1, np.full(N_STATES, 1e-3), ledger_rows(z, s, dim), *policy,
                      loop_options(failure=failure))


def test_recoveries_scale_only_the_measured_states_and_keep_p_positive_semi_definite():
    rng = np.random.default_rng(7)
    A = rng.normal(size=(N_STATES, N_STATES))
    P = A @ A.T + np.eye(N_STATES)
    measured = np.zeros(N_STATES, dtype=bool)
    measured[:3] = True
    states = 0b111  # bits of x, y, z
    options = loop_options(failure=DEFAULT_FAILURE)
    inflated = P.copy()
    assert _recover(inflated, states, 4.0, options, np.ones(N_STATES)) == 10.0  # the floor
    D = np.diag(np.where(measured, math.sqrt(10.0), 1.0))
    np.testing.assert_allclose(inflated, D @ P @ D, rtol=1e-14)
    assert _recover(P.copy(), states, 250.0, options, np.ones(N_STATES)) == 250.0
    options[FAIL_RECOVERY] = RECOVERY_REINITIALISE
    reset = P.copy()
    _recover(reset, states, 2.0, options, np.full(N_STATES, 100.0))
    np.testing.assert_array_equal(reset[:3, 3:], 0.0)
    # the larger of the initial variance and k P_ii (k = the floor 10 here)
    np.testing.assert_array_equal(reset[:3, :3], np.diag(np.maximum(100.0, 10.0 * np.diag(P)[:3])))
    assert 10.0 * P[2, 2] > 100.0 > 10.0 * P[0, 0]  # both cases
    np.testing.assert_array_equal(reset[3:, 3:], P[3:, 3:])
    for M in (inflated, reset):
        assert np.linalg.eigvalsh(M).min() > 0.0
    # one sigma: (nu^2 - R) / HPH for each component, the largest
    comps = np.array([0, 2])  # the reading's fields 0 and 2; R = sigma^2 = 1 and 0.5
    sigma = np.array([1.0, np.nan, math.sqrt(0.5)])
    assert matching_factor(np.array([3.0, 1.0]), np.array([2.0, 1.0]), sigma, comps, 2) == pytest.approx(8.0)
    assert matching_factor(np.array([0.1]), np.array([1.0]), sigma[2:], np.array([0]), 1) == 1.0


def test_a_recovery_covers_the_states_off_and_with_a_horizontal_position_the_yaw():
    # a position off after dead reckoning is the integral of a heading off
    measured, _, _ = sensor_policy(["gps", "ahrs"], [np.nan] * 2)

    def names(sensor, *states):
        bits = recovered_states(sum(1 << STATE_NAMES.index(name) for name in states), measured, sensor)
        return [name for i, name in enumerate(STATE_NAMES) if (bits >> i) & 1]

    assert names(0, "x") == names(0, "y") == ["x", "y", "z", "yaw"]
    assert names(0, "z") == ["z"]  # a height off says nothing of the heading
    assert names(1, "pitch") == ["pitch"] and names(1, "roll", "yaw") == ["roll", "yaw"]


def test_compiled_and_uncompiled_loops_agree_through_zupt_failures_and_the_control_track(tmp_path):
    """The supervision code paths (frozen output, divergence, probation) and the controller
    track, compiled and as plain Python (NUMBA_DISABLE_JIT=1), on 75 s of the stuck encoder."""
    log = faults.stuck_sensor(clean_drive().log, "encoder", "v", 40.0)
    keep = log["t"] <= 75.0
    from kalnav_cli.io.writers import write_table

    write_table(tmp_path / "log.parquet", {k: np.asarray(v)[keep] for k, v in log.items()}, "parquet")
    script = (
        "import sys, numpy as np\n"
        "from kalnav_cli.config import load_config\n"
        "from kalnav_cli.pipeline import prepare_replay\n"
        "from kalnav_cli.replay.engine import run_filter\n"
        "p = prepare_replay([sys.argv[1]], load_config(None, ['filter.control_tau_s=2.0',"
        " 'filter.failure.probation_s=5.0']))\n"
        "out = run_filter(*p.loop_arguments)\n"
        "np.savez(sys.argv[2], x=out['state_x'], P=out['state_P'], ctrl=out['state_ctrl'], zupt=out['state_zupt'],"
        " reason=out['ledger_reason'], nis=out['ledger_nis'], t=out['filter_events']['t'],"
        " kind=out['filter_events']['kind'], values=out['filter_events']['values'])\n"
    )
    for name, env in (("compiled", {}), ("python", {"NUMBA_DISABLE_JIT": "1"})):
        subprocess.run([sys.executable, "-c", script, str(tmp_path / "log.parquet"), str(tmp_path / f"{name}.npz")],
                       env=dict(os.environ, **env), check=True)
    a, b = np.load(tmp_path / "compiled.npz"), np.load(tmp_path / "python.npz")
    assert records.SENSOR_DISABLED in a["kind"] and records.DIVERGENCE in a["kind"]
    for name in a.files:
        if a[name].dtype.kind == "f":
            np.testing.assert_allclose(a[name], b[name], rtol=1e-10, atol=1e-12, err_msg=name)
        else:
            np.testing.assert_array_equal(a[name], b[name], err_msg=name)


def test_the_run_summary_carries_the_filter_events_and_their_warnings(folder):
    """What the failure check did reaches the user: summary.json's filter_events and warnings,
    and the Filter events section of summary.md."""
    from kalnav_cli.io.writers import write_table
    from kalnav_cli.pipeline import replay
    from kalnav_cli.summary import summary_markdown

    path = folder / "stuck_summary.parquet"
    write_table(path, faults.stuck_sensor(clean_drive().log, "encoder", "v", 40.0), "parquet")
    summary = replay([path]).summary
    (failed,) = [e for e in summary["filter_events"] if e["kind"] == "sensor_failed"]
    assert failed["sensor"] == "encoder" and failed["cause"] == "frozen_output"
    assert failed["message"] in summary["warnings"]
    assert [e["kind"] for e in summary["filter_events"]].count("zupt") >= 2  # the stops, not warnings
    assert not any(w.startswith("zero-velocity mode") for w in summary["warnings"])
    text = summary_markdown(summary)
    assert f"| {failed['t']:.3f} | sensor_failed | {failed['message']} |" in text
