"""How a tripped sensor is judged (replay.supervision.handle_trip, README: Failing sensors and
divergence): on the states its tripping reading is off in, with a peer gated as well counting
against the jump rule, and the jump rule only after a lock."""

import dataclasses

import numpy as np
import pytest

from kalnav_cli.config import load_config
from kalnav_cli.core.state import N_STATES, PITCH, ROLL, WZ, X, Y, YAW, Z
from kalnav_cli.replay import records
from kalnav_cli.replay.filter_events import filter_event_records
from kalnav_cli.replay.policy import loop_options, sensor_policy
from kalnav_cli.replay.supervision import (
    G_ACCEPTS, G_FILLED, G_LAST_ACCEPT, G_RING_POS, G_RUN, G_RUN_NIS, G_RUN_START, G_STATUS, N_GUARD, N_RECORD_F,
    N_RECORD_I, R_CAUSE, R_KIND, R_OTHER, R_SENSOR, R_STATES, guard_width, handle_trip, off_states,
)

FAILURE = dataclasses.asdict(load_config(None).filter.failure)
GATE_1 = 10.8  # chi-square, 1 dof, p = 0.999


def bits(*states) -> int:
    return sum(1 << i for i in states)


def test_off_states_are_those_of_the_components_gated_on_their_own():
    measured, _, _ = sensor_policy(["ahrs", "compass", "gps"], [np.nan] * 3)
    H = np.zeros((3, N_STATES))
    H[0, PITCH], H[1, ROLL], H[2, YAW] = 1.0, 1.0, 1.0
    S = np.full(3, 1e-4)
    # pitch 10 sigma off, roll and yaw within 1 sigma: the AHRS is off in pitch only
    assert off_states(np.array([1e-1, 1e-2, -1e-2]), S, H, GATE_1, 3, measured, 0) == bits(PITCH)
    assert off_states(np.array([1e-1, 1e-2, 5e-2]), S, H, GATE_1, 3, measured, 0) == bits(PITCH, YAW)
    # none off on its own (only the joint NIS over the gate): every state the sensor measures
    assert off_states(np.array([3e-2, 3e-2, 3e-2]), S, H, GATE_1, 3, measured, 0) == bits(PITCH, ROLL, YAW)
    # a GPS with a lever arm: its x row depends on the yaw too, but the GPS measures position
    H_gps = np.zeros((3, N_STATES))
    H_gps[0, X], H_gps[0, YAW], H_gps[1, Y], H_gps[2, Z] = 1.0, 0.5, 1.0, 1.0
    S_gps = np.ones(3)
    assert off_states(np.array([50.0, 0.5, 0.1]), S_gps, H_gps, GATE_1, 3, measured, 2) == bits(X)


def trip(peer_run=0.0, peer_read_at=10.0, peer_accepted_at=5.0, accepts=20.0, types=("gyro", "steering"), state=WZ):
    """handle_trip of sensor 0, whose 5th gated reading in a row since t = 9 s (first NIS 500,
    1 s after an accepted one, its first component off in ``state``) trips it at t = 10 s, with
    sensor 1 as its peer; the record."""
    measured, _, _ = sensor_policy(list(types), [np.nan] * len(types))
    window = FAILURE["window_readings"]
    guard = np.full((len(types), guard_width(window)), np.nan)
    guard[:, :G_RUN_START] = 0.0
    guard[0, G_RUN], guard[0, G_RUN_START], guard[0, G_RUN_NIS] = 5.0, 9.0, 500.0
    guard[0, G_LAST_ACCEPT], guard[0, G_ACCEPTS], guard[0, G_FILLED], guard[0, G_RING_POS] = 8.0, accepts, 25.0, 25.0
    guard[1, G_RUN], guard[1, G_LAST_ACCEPT] = peer_run, peer_accepted_at
    guard[1, G_FILLED], guard[1, G_RING_POS] = 3, 3
    guard[1, N_GUARD + 2] = peer_read_at  # its newest reading's time
    assert guard[1, G_STATUS] == 0.0
    H = np.zeros((3, N_STATES))
    H[0, state] = 1.0
    P = np.eye(N_STATES) * 1e-4
    rec_i, rec_f = np.zeros((4, N_RECORD_I), dtype=np.int64), np.zeros((4, N_RECORD_F))
    carry = np.zeros(1, dtype=np.int64)
    handle_trip(records.CAUSE_CONSECUTIVE, 0, 7, 10.0, np.array([0.5, 0.0, 0.0]), np.array([1e-3, 1.0, 1.0]), H,
                GATE_1, np.array([0.01, np.nan, np.nan]), np.zeros(3, dtype=np.int64), 1, guard, measured, P,
                loop_options(failure=FAILURE), np.ones(N_STATES), rec_i, rec_f, carry, 0)
    assert carry[0] == 1
    return rec_i[0], guard


def test_a_lone_jump_after_a_lock_disables_the_sensor():
    record, guard = trip()  # 20 readings accepted since a recovery
    assert (record[R_KIND], record[R_SENSOR], record[R_OTHER], record[R_CAUSE]) == (
        records.SENSOR_DISABLED, 0, -1, records.CAUSE_JUMP)
    assert record[R_STATES] == bits(WZ)


def test_a_peer_gated_as_well_makes_it_a_divergence_naming_the_peer():
    record, guard = trip(peer_run=3.0)
    assert (record[R_KIND], record[R_SENSOR], record[R_OTHER]) == (records.DIVERGENCE, 0, 1)
    assert guard[0, G_STATUS] == 0.0  # nothing disabled
    assert (guard[:, G_ACCEPTS] == 0.0).all()  # the lock counts start again


def test_a_peer_whose_gated_run_is_older_than_the_span_does_not_count():
    record, _ = trip(peer_run=3.0, peer_read_at=2.0)  # its latest reading, gated, was before 9 s
    assert (record[R_KIND], record[R_CAUSE]) == (records.SENSOR_DISABLED, records.CAUSE_JUMP)


def test_a_peer_that_passed_disables_the_sensor():
    record, _ = trip(peer_accepted_at=9.5)
    assert (record[R_KIND], record[R_OTHER], record[R_CAUSE]) == (records.SENSOR_DISABLED, 1,
                                                                  records.CAUSE_CONSECUTIVE)


@pytest.mark.parametrize("accepts", [0.0, 4.0])
def test_after_a_recovery_no_jump_before_a_lock_of_max_consecutive_gated_accepted_readings(accepts):
    record, _ = trip(accepts=accepts)  # 0 or 4 readings accepted since the last recovery
    assert record[R_KIND] == records.DIVERGENCE and record[R_OTHER] == -1


def test_before_any_recovery_a_jump_needs_no_lock():
    # a multipath step at start-up, 2 fixes in: the GPS is disabled, not followed (followed, the
    # good fixes after the step would be the ones judged to jump)
    record, _ = trip(accepts=np.nan)
    assert (record[R_KIND], record[R_CAUSE]) == (records.SENSOR_DISABLED, records.CAUSE_JUMP)


def test_a_peer_agreeing_on_other_states_does_not_judge():
    # an AHRS off in pitch alone, with a compass (yaw) that passed: not disabled for the
    # compass's agreement on yaw (it was), but judged alone: here a jump
    record, _ = trip(peer_accepted_at=9.5, types=("ahrs", "compass"), state=PITCH)
    assert record[R_STATES] == bits(PITCH)
    assert (record[R_KIND], record[R_OTHER], record[R_CAUSE]) == (records.SENSOR_DISABLED, -1, records.CAUSE_JUMP)


def test_the_divergence_record_names_the_states_judged_and_the_peer_gated_with_it():
    record, _ = trip(peer_run=3.0)
    measured, _, _ = sensor_policy(["gyro", "steering"], [np.nan, np.nan])
    values = np.array([[5.0, 5.0, 25.0, 500.0, 9.0, 12.0]])
    events = {"t": np.array([10.0]), "kind": record[None, R_KIND], "sensor": record[None, R_SENSOR],
              "other": record[None, R_OTHER], "event": np.array([7]), "cause": record[None, R_CAUSE],
              "states": record[None, R_STATES], "values": values}
    out = {"filter_events": events, "final_t": 20.0, "options": loop_options(failure=FAILURE),
           "sensor_measured": measured}
    (divergence,) = filter_event_records(out, ["gyro", "steering"])
    assert (divergence["off_states"], divergence["states"], divergence["gated_with"]) == (["wz"], ["wz"], "steering")
    assert divergence["message"] == (
        "divergence at t = 10.00 s: 'gyro' 5 readings in a row gated since t = 9.00 s (last NIS 500.0) and no other "
        "sensor measuring wz passed ('steering' was gated with it); P inflated x12 on wz")
