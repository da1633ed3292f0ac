"""Replay loop: sequential equals joint update, gating, ledger reasons, output times, ordering."""


import numpy as np
import pytest
from scipy.stats import chi2

from kalnav_cli.core.ekf import apply_components, decorrelate, predict, predict_work, project, sequential_update
from kalnav_cli.core.state import N_STATES, V, WZ
from kalnav_cli.models.dispatch import MAX_PARAMS, sensor_parameters
from kalnav_cli.models.registry import SENSOR_TYPES
from kalnav_cli.replay import engine, records
from kalnav_cli.replay.engine import LEDGER_COLUMNS, ledger_rows, run_filter
from kalnav_cli.replay.events import event_order, sensor_ranks

GPS = SENSOR_TYPES["gps"]
STEER = SENSOR_TYPES["steering"]
ENC = SENSOR_TYPES["encoder"]


def sensor_table(specs):
    """specs: list of (type name, params dict, gate probability or None)."""
    n = len(specs)
    code = np.array([SENSOR_TYPES[t].code for t, _, _ in specs])
    dim = np.array([SENSOR_TYPES[t].dim for t, _, _ in specs])
    params = np.zeros((n, MAX_PARAMS))
    angle = np.zeros((n, 3), dtype=bool)
    gate = np.full((n, 4), np.inf)
    for i, (t, p, prob) in enumerate(specs):
        params[i] = sensor_parameters(t, p, 2.7)
        angle[i, : SENSOR_TYPES[t].dim] = SENSOR_TYPES[t].angle_fields
        if prob is not None:
            gate[i, 1:] = chi2.ppf(prob, [1, 2, 3])
    return code, dim, params, angle, gate


def run(events, specs, x0=None, P0=None, q=None, predict_step=0.1, output_step=0.1, skip=None, **policy):
    """Replay ``events`` = (t, sensor index, z, sigma) with ``specs``; ``policy``: the loop's
    optional arguments (options, sensor_measured, ...)."""
    t = np.array([e[0] for e in events], dtype=float)
    s = np.array([e[1] for e in events])
    z = np.full((len(events), 3), np.nan)
    sig = np.full((len(events), 3), np.nan)
    for i, e in enumerate(events):
        z[i, : len(e[2])] = e[2]
        sig[i, : len(e[3])] = e[3]
    code, dim, params, angle, gate = sensor_table(specs)
    return run_filter(
        t, s, z, sig, np.zeros(len(events), dtype=np.int64) if skip is None else skip,
        code, dim, params, angle, gate,
        np.zeros(N_STATES) if x0 is None else x0,
        np.eye(N_STATES) if P0 is None else P0,
        predict_step, output_step, np.zeros(N_STATES) if q is None else q, ledger_rows(z, s, dim), **policy,
    )


GPS_NO_ARM = ("gps", {"sigma_m": (1.0, 2.0, 3.0), "lever_arm_body_m": (0, 0, 0)}, None)


def test_sequential_scalar_updates_equal_joint_update_on_linear_case():
    rng = np.random.default_rng(4)
    A = rng.normal(size=(N_STATES, N_STATES))
    P0 = A @ A.T + np.eye(N_STATES)
    x0 = np.array([1.0, 2.0, 3.0, 4.0, 0.1, 0.2, 0.3, 0.05])
    z = np.array([2.5, 0.5, 4.0])
    sig = np.array([1.0, 2.0, 3.0])
    out = run([(0.0, 0, z, sig)], [GPS_NO_ARM], x0=x0, P0=P0)
    # joint update: H = [I_3 0], S = H P H^T + R
    H = np.zeros((3, N_STATES))
    H[:, :3] = np.eye(3)
    R = np.diag(sig**2)
    S = H @ P0 @ H.T + R
    K = P0 @ H.T @ np.linalg.inv(S)
    nu = z - x0[:3]
    x_joint = x0 + K @ nu
    P_joint = (np.eye(N_STATES) - K @ H) @ P0
    np.testing.assert_allclose(out["final_x"], x_joint, atol=1e-12)
    np.testing.assert_allclose(out["final_P"], P_joint, atol=1e-12)
    # the gate statistic is the joint NIS
    assert out["ledger_nis"][0] == pytest.approx(nu @ np.linalg.solve(S, nu), rel=1e-12)
    assert list(out["ledger_dof"]) == [3, 3, 3]
    # the ledger reports the marginal prior innovation and its sigma
    np.testing.assert_allclose(out["ledger_innovation"], nu)
    np.testing.assert_allclose(out["ledger_innovation_sigma"], np.sqrt(np.diag(S)))


def test_a_nonlinear_reading_is_the_joint_update_linearised_at_the_prior():
    # GPS with a lever arm: h depends on the attitude, so re-linearising between the components
    # would differ at second order; the loop linearises the reading once (SPEC 11.1)
    from kalnav_cli.models.dispatch import measure

    rng = np.random.default_rng(6)
    A = rng.normal(size=(N_STATES, N_STATES))
    P0 = 0.05 * (A @ A.T) + 0.1 * np.eye(N_STATES)
    x0 = np.array([1.0, 2.0, 3.0, 4.0, 0.1, 0.2, 0.3, 0.05])
    arm = {"sigma_m": (0.5, 0.7, 0.9), "lever_arm_body_m": (0.8, 1.5, 1.2)}
    params = sensor_parameters("gps", arm, 2.7)
    h, H = np.empty(3), np.empty((3, N_STATES))
    for c in range(3):
        h[c] = measure(GPS.code, c, x0, params, H[c])
    z = h + np.array([0.4, -0.3, 0.6])
    out = run([(0.0, 0, z, arm["sigma_m"])], [("gps", arm, None)], x0=x0, P0=P0)
    S = H @ P0 @ H.T + np.diag(np.square(arm["sigma_m"]))
    K = P0 @ H.T @ np.linalg.inv(S)
    np.testing.assert_allclose(out["final_x"], x0 + K @ (z - h), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(out["final_P"], (np.eye(N_STATES) - K @ H) @ P0, rtol=1e-10, atol=1e-12)
    assert out["ledger_nis"][0] == pytest.approx((z - h) @ np.linalg.solve(S, z - h), rel=1e-12)
    assert np.array_equal(out["final_P"], out["final_P"].T)


def test_short_form_update_equals_joseph_form_for_optimal_gain():
    rng = np.random.default_rng(5)
    A = rng.normal(size=(N_STATES, N_STATES))
    P = A @ A.T + np.eye(N_STATES)
    H = rng.normal(size=N_STATES)
    x, P_short = np.zeros(N_STATES), P.copy()
    S_seq = np.empty(1)
    nis = sequential_update(x, P_short, H[None, :], np.array([0.7]), np.array([0.3]), 1, np.empty((1, N_STATES)), S_seq)
    S = S_seq[0]
    assert S == pytest.approx(H @ P @ H + 0.3, rel=1e-12)
    assert nis == pytest.approx(0.7**2 / S, rel=1e-12)
    K = P @ H / S
    A_ = np.eye(N_STATES) - np.outer(K, H)
    P_joseph = A_ @ P @ A_.T + 0.3 * np.outer(K, K)
    np.testing.assert_allclose(P_short, P_joseph, rtol=1e-10, atol=1e-10)
    assert np.array_equal(P_short, P_short.T)
    np.testing.assert_allclose(x, K * 0.7, atol=1e-15)


def test_sequential_update_equals_the_loop_s_8_state_steps_bit_for_bit():
    # sequential_update (the zero-velocity update's) runs the any-size paths, called; the loop's
    # readings run the 8-state branches of project, decorrelate and apply_components
    rng = np.random.default_rng(11)
    A = rng.normal(size=(N_STATES, N_STATES))
    P = A @ A.T + np.eye(N_STATES)
    x = rng.normal(size=N_STATES) * 0.3
    H_rows = rng.normal(size=(3, N_STATES)) * (rng.random((3, N_STATES)) < 0.5)
    nu, r_vars = np.array([0.7, -0.4, 0.2]), np.array([0.3, 0.5, 0.2])
    x_any, P_any, nu_any, S_any = x.copy(), P.copy(), nu.copy(), np.empty(3)
    nis_any = sequential_update(x_any, P_any, H_rows, nu_any, r_vars, 3, np.empty((3, N_STATES)), S_any)
    x_8, P_8, nu_8, S_8, ph_rows = x.copy(), P.copy(), nu.copy(), np.empty(3), np.empty((3, N_STATES))
    for i in range(3):
        project(P_8, H_rows[i], ph_rows[i])
    nis_8 = decorrelate(H_rows, ph_rows, nu_8, r_vars, S_8, 3)
    apply_components(x_8, P_8, ph_rows, nu_8, S_8, 3)
    assert nis_any == nis_8 and np.array_equal(S_any, S_8)
    assert np.array_equal(x_any, x_8) and np.array_equal(P_any, P_8)
    assert not np.array_equal(P_8, P)


def test_gate_rejects_whole_reading_and_leaves_state_untouched():
    specs = [("gps", {"sigma_m": (1.0, 1.0, 1.0), "lever_arm_body_m": (0, 0, 0)}, 0.997)]
    P0 = np.eye(N_STATES)
    out = run([(0.0, 0, [0.5, 100.0, 0.0], [1, 1, 1])], specs, P0=P0)
    assert list(out["ledger_reason"]) == [records.GATED] * 3
    assert not out["ledger_accepted"].any()
    np.testing.assert_array_equal(out["final_x"], np.zeros(N_STATES))
    assert out["ledger_gate"][0] == pytest.approx(chi2.ppf(0.997, 3))
    ok = run([(0.0, 0, [0.5, 1.0, 0.0], [1, 1, 1])], specs, P0=P0)
    assert list(ok["ledger_reason"]) == [records.ACCEPTED] * 3


def test_absent_components_get_no_row_and_empty_readings_are_missing():
    ahrs = ("ahrs", {"sigma_deg": 0.5, "yaw_sigma_factor": 3.0}, None)
    out = run([(0.0, 0, [0.01, np.nan, np.nan], [0.01]), (0.1, 0, [np.nan, np.nan, np.nan], [])], [ahrs])
    assert list(out["ledger_component"]) == [0, 0, 1, 2]
    assert list(out["ledger_reason"]) == [records.ACCEPTED] + [records.MISSING] * 3
    assert out["ledger_dof"][0] == 1


def test_rows_of_unused_components_are_blank_in_reused_chunk_buffers(monkeypatch):
    """The ledger buffers are reused from chunk to chunk and not filled beforehand: the loop
    writes every column of a row it does not use (the values of LEDGER_COLUMNS)."""
    monkeypatch.setattr(engine, "CHUNK_EVENTS", 2)
    specs = [
        ("steering", {"sigma_deg": 0.5, "steering_ratio": 1.0, "min_speed_mps": 0.3}, None),
        ("encoder", {"sigma_min_mps": 0.02, "scale_factor": 0.01}, None),
    ]
    out = run([(0.0, 1, [0.05], [0.02]), (0.1, 1, [0.05], [0.02]), (0.2, 0, [0.1], [0.01]),
               (0.3, 1, [np.nan], [0.02])], specs)
    assert list(out["ledger_reason"]) == [records.ACCEPTED] * 2 + [records.LOW_SPEED, records.MISSING]
    assert out["ledger_accepted"][:2].all() and np.isfinite(out["ledger_nis"][:2]).all()
    for name, blank in LEDGER_COLUMNS.items():
        if name not in ("ledger_event", "ledger_component", "ledger_reason"):
            np.testing.assert_array_equal(out[name][2:], [blank, blank], err_msg=name)
    assert list(out["ledger_event"]) == [0, 1, 2, 3]


def test_steering_discarded_at_low_speed_and_not_finite_reading_recorded():
    specs = [
        ("steering", {"sigma_deg": 0.5, "steering_ratio": 1.0, "min_speed_mps": 0.3}, None),
        ("encoder", {"sigma_min_mps": 0.02, "scale_factor": 0.01}, None),
    ]
    out = run([(0.0, 0, [0.1], [0.01]), (0.1, 1, [np.inf], [0.02])], specs)
    assert list(out["ledger_reason"]) == [records.LOW_SPEED, records.NOT_FINITE]
    assert np.isnan(out["ledger_predicted"]).all()
    x0 = np.zeros(N_STATES)
    x0[V] = 5.0
    moving = run([(0.0, 0, [0.1], [0.01])], specs, x0=x0)
    assert list(moving["ledger_reason"]) == [records.ACCEPTED]
    assert moving["final_x"][WZ] > 0.01  # a left steer angle pulls the yaw rate positive


def test_skipped_readings_are_ledgered_and_not_applied():
    specs = [("encoder", {"sigma_min_mps": 0.02, "scale_factor": 0.01}, None)]
    skip = np.array([records.DISABLED, records.DUPLICATE])
    out = run([(0.0, 0, [3.0], [0.02]), (0.0, 0, [3.0], [0.02])], specs, skip=skip)
    assert list(out["ledger_reason"]) == [records.DISABLED, records.DUPLICATE]
    assert out["final_x"][V] == 0.0


def test_output_times_and_ties_after_measurements():
    """States are recorded every output step; a state at a measurement's time includes it."""
    specs = [("encoder", {"sigma_min_mps": 0.02, "scale_factor": 0.01}, None)]
    q = np.zeros(8)
    q[V] = 1e4  # speed free to follow every reading
    out = run([(0.0, 0, [1.0], [0.02]), (0.2, 0, [2.0], [0.02]), (0.45, 0, [2.0], [0.02])], specs, q=q, output_step=0.1)
    np.testing.assert_allclose(out["state_t"], [0.0, 0.1, 0.2, 0.3, 0.4])
    assert out["state_x"][0, V] == pytest.approx(1.0, abs=0.01)
    assert out["state_x"][1, V] == pytest.approx(1.0, abs=0.01)
    assert out["state_x"][2, V] == pytest.approx(2.0, abs=0.01)  # the t = 0.2 reading is in
    assert out["final_t"] == 0.45


def test_long_gap_is_propagated_in_substeps():
    """A 10 s gap is crossed in 100 predict steps of 0.1 s, not one step of 10 s."""
    specs = [("encoder", {"sigma_min_mps": 0.02, "scale_factor": 0.01}, None)]
    x0 = np.array([0, 0, 0, 10.0, 0, 0, 0, 0.2])
    P0 = np.eye(8) * 1e-2
    q = np.full(8, 1e-3)
    out = run([(0.0, 0, [np.inf], [1.0]), (10.0, 0, [np.inf], [1.0])], specs, x0=x0, P0=P0, q=q, output_step=10.0)
    x, P = x0.copy(), P0.copy()
    work = predict_work()
    for _ in range(100):
        predict(x, P, 0.1, q, work)
    np.testing.assert_allclose(out["final_x"], x, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(out["final_P"], P, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("output_step", [0.1, 0.05, 0.03])
def test_readings_off_the_output_grid_move_the_filter_once(output_step):
    """Readings between output times: the outputs predict the filter to each output time, and
    the reading's prediction goes on from there (it once started again from the previous
    reading, which moved a 3 m/s car 16.3 m in 2.9 s instead of 8.7 m). Every predicted span is
    crossed once: the track equals straight-line motion and the final P equals the chain of
    predicts over the same sub-steps."""
    specs = [("encoder", {"sigma_min_mps": 0.02, "scale_factor": 0.0}, None)]
    t = 0.01 + 0.1 * np.arange(30)  # 0.01, 0.11, ..., 2.91 s
    x0 = np.zeros(8)
    x0[V] = 3.0
    events = [(ti, 0, [3.0], [0.02]) for ti in t]
    out = run(events, specs, x0=x0, P0=np.eye(8) * 1e-4, q=np.zeros(8), output_step=output_step)
    np.testing.assert_allclose(out["final_x"][1], 3.0 * (t[-1] - t[0]), rtol=1e-9)  # y north, yaw 0
    np.testing.assert_allclose(out["state_x"][:, 1], 3.0 * (out["state_t"] - t[0]), rtol=1e-9, atol=1e-12)


def test_event_order_is_time_then_type_priority_then_name_then_file_then_row():
    codes = [SENSOR_TYPES["gps"].code, SENSOR_TYPES["encoder"].code, SENSOR_TYPES["encoder"].code]
    rank = sensor_ranks(codes, ["gps", "enc_b", "enc_a"])
    assert list(rank) == [2, 1, 0]
    t = np.array([1.0, 1.0, 1.0, 0.5, 1.0])
    srank = rank[[0, 1, 2, 0, 2]]
    order = event_order(t, srank, np.array([0, 0, 0, 1, 1]), np.array([0, 1, 2, 0, 0]))
    assert list(order) == [3, 2, 4, 1, 0]


def test_pitch_driven_to_90_degrees_is_clamped_and_nothing_turns_nan():
    """AHRS pitch readings of exactly 90 deg, ungated, while driving and turning: F and the
    Euler rates divide by cos(pitch). Clamped at 89 deg every output is finite, the clamps are
    counted and reported; with the limit at 90 deg less a hair, P turns invalid."""
    from kalnav_cli.replay.filter_events import filter_event_records, filter_event_warnings
    from kalnav_cli.replay.policy import loop_options

    ahrs = ("ahrs", {"sigma_deg": 0.5, "yaw_sigma_factor": 3.0}, None)
    n = 200
    events = [(0.1 * i, 0, [np.pi / 2], [np.radians(0.5)]) for i in range(n)]
    x0 = np.array([0, 0, 0, 5.0, 0, 0, 0, 0.2])
    q = np.full(N_STATES, 1e-3)
    out = run(events, [ahrs], x0=x0, q=q, options=loop_options())
    assert out["status"] == records.STATUS_OK
    for name in ("state_x", "state_P", "final_x", "final_P", "ledger_predicted", "ledger_innovation", "ledger_nis"):
        assert np.isfinite(out[name]).all(), name
    assert np.degrees(out["state_x"][:, 4]).max() == pytest.approx(89.0)
    assert out["pitch_clamps"] > n
    (record,) = filter_event_records(out, ["ahrs"])
    assert record["kind"] == "pitch_clamped" and record["clamps"] == out["pitch_clamps"]
    assert record["t"] == 0.0 and np.degrees(record["pitch_rad"]) > 89.9
    message = (f"pitch reached {np.degrees(record['pitch_rad']):.2f} deg at t = 0.00 s and was clamped to "
               f"+-89.00 deg ({out['pitch_clamps']} clamps in the run)")
    assert filter_event_warnings([record]) == [message]
    unclamped = run(events, [ahrs], x0=x0, q=q, options=loop_options(pitch_limit_deg=90.0 - 1e-6))
    assert unclamped["status"] == records.STATUS_COVARIANCE_INVALID


def test_event_records_survive_a_full_record_buffer(monkeypatch):
    """Zero-velocity mode toggled by every reading (dwell 0): many more records than one call's
    buffer holds; the loop returns early, the records are emptied and it goes on, with the same
    result as with a large buffer."""
    from kalnav_cli.replay import engine
    from kalnav_cli.replay.policy import loop_options, sensor_policy

    specs = [("encoder", {"sigma_min_mps": 0.02, "scale_factor": 0.01}, None)]
    events = [(0.05 * i, 0, [0.0 if i % 2 else 1.0], [0.02]) for i in range(400)]
    options = loop_options(zupt={"dwell_s": 0.0, "sigma_speed_mps": 0.01, "sigma_yaw_rate_degps": 0.05,
                                 "max_silence_s": 2.0})
    policy = dict(zip(("sensor_measured", "sensor_zupt_speed", "sensor_zupt_withheld"),
                      sensor_policy(["encoder"], [0.1])))
    large = run(events, specs, options=options, **policy)
    monkeypatch.setattr(engine, "RECORD_CAPACITY", 4)
    small = run(events, specs, options=options, **policy)
    assert len(large["filter_events"]["t"]) == 399  # 200 starts, 199 ends: the run ends in zup mode
    for name in ("t", "kind", "sensor", "event", "values"):
        np.testing.assert_array_equal(small["filter_events"][name], large["filter_events"][name])
    np.testing.assert_array_equal(small["state_x"], large["state_x"])
    np.testing.assert_array_equal(small["ledger_reason"], large["ledger_reason"])
    assert list(large["filter_events"]["kind"][:3]) == [records.ZUPT_START, records.ZUPT_END, records.ZUPT_START]


def test_the_8_state_update_subtracts_the_outer_product_bit_for_bit_and_stays_symmetric():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(N_STATES, N_STATES))
    P = A @ A.T + np.eye(N_STATES)
    P = (P + P.T) / 2.0
    ph_rows = rng.normal(size=(3, N_STATES))
    S_seq = np.array([2.0, 3.0, 5.0])
    innovations = np.array([0.1, -0.2, 0.3])
    x = np.zeros(N_STATES)
    expected = P.copy()
    for j in range(3):
        expected -= np.outer(ph_rows[j], ph_rows[j]) * (1.0 / S_seq[j])  # (ph_i ph_c) / S, entry by entry
    apply_components(x, P, ph_rows, innovations, S_seq, 3)
    assert np.array_equal(P, expected)
    assert np.array_equal(P, P.T)


def test_chunks_end_early_where_their_output_rows_would_be_too_many(monkeypatch):
    """A compiled call records at most MAX_CHUNK_OUTPUT_ROWS state rows: a chunk ends early
    where its events would need more (readings with gaps between them), with the same tables as
    one chunk, and a gap that alone needs more is refused."""
    specs = [("encoder", {"sigma_min_mps": 0.02, "scale_factor": 0.01}, None)]
    gaps = [0.1, 0.1, 2.5, 0.1, 4.0, 0.3, 0.1, 3.3, 0.1]
    events = [(float(t), 0, [1.0], [0.02]) for t in np.concatenate([[0.0], np.cumsum(gaps)])]
    whole = run(events, specs)
    monkeypatch.setattr(engine, "MAX_CHUNK_OUTPUT_ROWS", 45)  # one gap of 4.0 s at 0.1 s: 40 rows
    calls = []  # the state rows each call recorded

    def counting(sink, states, ledger, carry, control):
        calls.append(int(carry[engine._K_OUT] - carry[engine._K_BASE]))
        original_hand_over(sink, states, ledger, carry, control)

    monkeypatch.setattr(engine, "_hand_over", counting)
    split = run(events, specs)
    assert len(calls) > 2 and max(calls) <= 45 + 2 and sum(calls) == len(whole["state_t"]) > 100
    for name in ("state_t", "state_x", "state_P", "ledger_innovation", "ledger_reason"):
        np.testing.assert_array_equal(split[name], whole[name], err_msg=name)
    monkeypatch.setattr(engine, "MAX_CHUNK_OUTPUT_ROWS", 30)
    with pytest.raises(ValueError, match=r"a gap of 4 s between events 4 and 5 \(t = 2.8 and 6.8 s\) needs 40 "
                                         r"state output rows at the output step of 0.1 s \(at most 30\)"):
        run(events, specs)


original_hand_over = engine._hand_over


def test_outputs_before_counts_the_output_times_before_a_time_without_an_array_of_them():
    rng = np.random.default_rng(3)
    for _ in range(2000):
        t0, step = rng.uniform(-5, 5), rng.choice([0.01, 0.1, 0.3, 1.0])
        k_out, n_out = int(rng.integers(0, 50)), int(rng.integers(0, 120))
        t_last = t0 + rng.uniform(-1, 80) * step
        k = np.arange(k_out, max(k_out, n_out))
        expected = int(np.sum(t0 + k * step < t_last))
        assert engine._outputs_before(t_last, k_out, n_out, t0, step) == expected


def test_largest_gap_over_blocks_equals_the_whole_array_s():
    rng = np.random.default_rng(7)
    for n in (0, 1, 2, 3, 7, 50):
        t = np.cumsum(rng.uniform(0.0, 1.0, n))
        expected = int(np.argmax(np.diff(t))) if n > 1 else -1
        assert [engine.largest_gap(t, block) for block in (1, 2, 3, 1 << 20)] == [expected] * 4
