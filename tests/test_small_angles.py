"""The prediction's libm-free paths: small-angle series, the attitude memo, the Euler step.

Each is checked against the libm functions it stands in for, at and inside its limit, on the
fallback outside it, and over a long chain of predictions (no drift from the memo).
"""

import math

import numpy as np
import pytest

from kalnav_cli.core.angles import SERIES_LIMIT_RAD, asin_small, sin_cos, sin_cos_small, wrap
from kalnav_cli.core.ekf import predict, predict_work
from kalnav_cli.core.rotation import (
    UNIT_SCALE_TOLERANCE, _unit_scale, attitude_memo, attitude_trig, attitude_trig_near, euler_after_turn,
    euler_from_entries, remember_attitude, rotation_nav_body,
)
from kalnav_cli.core.state import PITCH, ROLL, YAW

SMALL = np.concatenate([np.linspace(-SERIES_LIMIT_RAD, SERIES_LIMIT_RAD, 2001), [1e-300, -5e-9, 0.0]])


def test_series_equal_libm_to_rounding_within_their_limit():
    for d in SMALL:
        s, c = sin_cos_small(d)
        assert s == pytest.approx(math.sin(d), rel=4e-16, abs=1e-300)
        assert c == pytest.approx(math.cos(d), rel=4e-16)
        assert asin_small(d) == pytest.approx(math.asin(d), rel=4e-16, abs=1e-300)


@pytest.mark.parametrize("a", [0.0, 3e-3, -SERIES_LIMIT_RAD, 1.5 * SERIES_LIMIT_RAD, -2.0, 3.1])
def test_sin_cos_takes_the_series_inside_the_limit_and_libm_outside(a):
    want = (math.sin(a), math.cos(a))
    if abs(a) <= SERIES_LIMIT_RAD:
        assert sin_cos(a) == sin_cos_small(a)
        np.testing.assert_allclose(sin_cos(a), want, rtol=4e-16)
    else:
        assert sin_cos(a) == want


@pytest.mark.parametrize("q", [1.0, 1.0 + 2e-16, 1.0 - 5e-9, 1.0 + 1e-8, 1.0 + 1.0001e-8, 0.81, 1.44])
def test_unit_scale_is_one_over_the_root_to_rounding(q):
    # the Newton step from 1 within the tolerance, libm beyond
    assert _unit_scale(q) == pytest.approx(1.0 / math.sqrt(q), rel=1.2e-16)
    if abs(q - 1.0) > UNIT_SCALE_TOLERANCE:
        assert _unit_scale(q) == 1.0 / math.sqrt(q)


def random_attitudes(n, seed):
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-1.4, 1.4, n), rng.uniform(-math.pi, math.pi, n),
                            rng.uniform(-math.pi, math.pi, n)])


def test_trig_near_the_memo_equals_libm_and_leaves_the_memo():
    rng = np.random.default_rng(1)
    for pitch, roll, yaw in random_attitudes(200, 2):
        memo = attitude_memo()
        remember_attitude(memo, pitch, roll, yaw, attitude_trig(pitch, roll, yaw))
        kept = memo.copy()
        moved = np.array([pitch, roll, yaw]) + rng.uniform(-SERIES_LIMIT_RAD, SERIES_LIMIT_RAD, 3)
        got = attitude_trig_near(*moved, memo)
        np.testing.assert_allclose(got, attitude_trig(*moved), rtol=0, atol=3e-16)
        assert np.array_equal(memo, kept)


def test_trig_far_from_the_memo_is_libm_and_is_kept():
    memo = attitude_memo()
    got = attitude_trig_near(0.1, -0.2, 3.0, memo)  # empty memo
    assert got == attitude_trig(0.1, -0.2, 3.0)
    assert list(memo[:3]) == [0.1, -0.2, 3.0]
    got = attitude_trig_near(0.1, -0.2, 3.0 + 2 * SERIES_LIMIT_RAD, memo)
    assert got == attitude_trig(0.1, -0.2, 3.0 + 2 * SERIES_LIMIT_RAD)
    assert memo[2] == 3.0 + 2 * SERIES_LIMIT_RAD


def turned_entries(pitch, roll, yaw, a):
    """The five entries euler_from_entries reads of R_b2n Rz(a)."""
    R = rotation_nav_body(pitch, roll, yaw)
    c, s = math.cos(a), math.sin(a)
    return (c * R[2, 0] + s * R[2, 1], -s * R[2, 0] + c * R[2, 1], R[2, 2], -s * R[0, 0] + c * R[0, 1],
            -s * R[1, 0] + c * R[1, 1])


@pytest.mark.parametrize("turn", [0.0, 1e-7, -3e-4, 4e-3, -9e-3])
def test_euler_step_equals_the_extraction_for_small_turns(turn):
    for pitch, roll, yaw in random_attitudes(300, 3):
        entries = turned_entries(pitch, roll, yaw, turn)
        memo = attitude_memo()
        got = euler_after_turn(*entries, pitch, roll, yaw, attitude_trig(pitch, roll, yaw), memo)
        want = euler_from_entries(*entries)
        np.testing.assert_allclose(wrap(np.subtract(got, want)), 0.0, atol=2e-15)
        assert -math.pi <= got[1] < math.pi and -math.pi <= got[2] < math.pi
        if not math.isnan(memo[0]):  # the series path: the new attitude and its trig are kept
            np.testing.assert_array_equal(memo[:3], got)
            np.testing.assert_allclose(memo[3:], attitude_trig(*got), atol=3e-16)


def test_euler_step_takes_the_extraction_for_large_turns_and_empties_the_memo():
    pitch, roll, yaw = 0.3, -0.4, math.pi - 0.1
    entries = turned_entries(pitch, roll, yaw, 0.5)
    memo = attitude_memo()
    remember_attitude(memo, pitch, roll, yaw, attitude_trig(pitch, roll, yaw))
    got = euler_after_turn(*entries, pitch, roll, yaw, attitude_trig(pitch, roll, yaw), memo)
    want = euler_from_entries(*entries)
    assert got == (want[0], want[1], wrap(want[2]))
    assert math.isnan(memo[0])


def test_a_long_chain_of_predictions_does_not_drift_from_the_libm_one():
    # 20,000 steps of 10 ms through turns, rolls and across yaw = +-pi, with small "updates" in
    # between: the memo path against a memo emptied before every step (libm each time)
    x0 = np.array([0.0, 0.0, 0.0, 10.0, 0.05, -0.1, 3.1, 0.8])
    q = np.full(8, 1e-4)
    rng = np.random.default_rng(4)
    kicks = rng.normal(0, 2e-4, (20_000, 3))
    x_memo, P_memo, work_memo = x0.copy(), np.eye(8), predict_work()
    x_libm, P_libm, work_libm = x0.copy(), np.eye(8), predict_work()
    for k in range(20_000):
        predict(x_memo, P_memo, 0.01, q, work_memo)
        work_libm[3][0] = np.nan
        predict(x_libm, P_libm, 0.01, q, work_libm)
        for x in (x_memo, x_libm):
            x[PITCH:YAW + 1] = wrap(x[PITCH:YAW + 1] + kicks[k])
            x[7] = 0.8 * math.sin(k / 500)
    assert not math.isnan(work_memo[3][0])  # the memo was in use
    # (measured: 1.4e-14 rad and 1e-11 m; 1.3e-12 rad and 1.5e-10 m if the memo's sine-cosine
    # pairs were not scaled to unit length)
    np.testing.assert_allclose(wrap(x_memo[PITCH:YAW + 1] - x_libm[PITCH:YAW + 1]), 0.0, atol=2e-13)
    np.testing.assert_allclose(x_memo[:3], x_libm[:3], rtol=0, atol=5e-11)
    np.testing.assert_allclose(P_memo, P_libm, rtol=1e-10, atol=1e-12)
    assert x_memo[ROLL] != x0[ROLL]
