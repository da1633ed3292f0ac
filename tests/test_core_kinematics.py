"""System model: F against central differences, exact arc against a fine ODE integration."""

import math

import numpy as np
import pytest
from numdiff import central_jacobian
from scipy.integrate import solve_ivp

from kalnav_cli.core.angles import wrap
from kalnav_cli.core.ekf import predict_work
from kalnav_cli.core.ekf import predict as predict_in_place
from kalnav_cli.core.kinematics import F_NONZEROS, propagate_exact, state_derivative, system_jacobian
from kalnav_cli.core.process_noise import body_noise_density, discrete_process_noise, noise_input_matrix
from kalnav_cli.core.rotation import (
    attitude_memo, attitude_trig, euler_from_rotation, euler_rate_matrix, rotation_nav_body,
)
from kalnav_cli.core.state import IS_ANGLE, PITCH, ROLL, V, WZ, X, Y, YAW


def predict(x, P, dt, q):
    """Functional form of the in-place predict: returns the predicted (x, P)."""
    x, P = x.copy(), P.copy()
    predict_in_place(x, P, dt, q, predict_work())
    return x, P


def random_states(n, seed=0, max_pitch_deg=80.0):
    """States with every angle region covered: yaw near +-pi, pitch up to +-80 deg."""
    rng = np.random.default_rng(seed)
    xs = []
    for i in range(n):
        x = np.empty(8)
        x[0:3] = rng.uniform(-100, 100, 3)
        x[V] = rng.uniform(-20, 20)
        x[PITCH] = math.radians(rng.uniform(-max_pitch_deg, max_pitch_deg))
        x[ROLL] = rng.uniform(-math.pi, math.pi)
        x[YAW] = math.pi - 1e-3 if i % 4 == 0 else (-math.pi + 1e-3 if i % 4 == 1 else rng.uniform(-math.pi, math.pi))
        x[WZ] = rng.uniform(-1, 1)
        xs.append(x)
    return xs


@pytest.mark.parametrize("x", random_states(24))
def test_system_jacobian_matches_central_differences(x):
    numeric = central_jacobian(state_derivative, x, step=1e-7)
    analytic = np.empty((8, 8))
    system_jacobian(x, analytic)
    scale = max(1.0, np.abs(numeric).max())
    assert np.abs(analytic - numeric).max() < 1e-6 * scale


def test_system_jacobian_non_zeros_are_the_declared_pattern():
    """The predict step multiplies only over F_NONZEROS; no other entry may ever be non-zero."""
    allowed = np.zeros((8, 8), dtype=bool)
    for i, k in F_NONZEROS:
        allowed[i, k] = True
    F = np.empty((8, 8))
    for x in random_states(40, seed=12):
        system_jacobian(x, F)
        assert not np.any(F[~allowed])


def test_rotation_matches_spec_product_and_round_trips():
    for x in random_states(20, seed=1, max_pitch_deg=85):
        th, ph, ps = x[PITCH], x[ROLL], x[YAW]
        c, s = math.cos, math.sin
        Rx = np.array([[1, 0, 0], [0, c(th), -s(th)], [0, s(th), c(th)]])
        Ry = np.array([[c(ph), 0, s(ph)], [0, 1, 0], [-s(ph), 0, c(ph)]])
        Rz = np.array([[c(ps), -s(ps), 0], [s(ps), c(ps), 0], [0, 0, 1]])
        R = rotation_nav_body(th, ph, ps)
        np.testing.assert_allclose(R, Rz @ Rx @ Ry, atol=1e-14)
        back = euler_from_rotation(R)
        np.testing.assert_allclose(wrap(np.array(back) - [th, ph, ps]), 0, atol=1e-9)


def test_euler_rate_matrix_inverts_body_rates():
    for x in random_states(10, seed=2):
        th, ph = x[PITCH], x[ROLL]
        E = np.array(
            [[math.cos(ph), 0, -math.sin(ph) * math.cos(th)], [0, 1, math.sin(th)], [math.sin(ph), 0, math.cos(ph) * math.cos(th)]]
        )
        np.testing.assert_allclose(euler_rate_matrix(th, ph) @ E, np.eye(3), atol=1e-9)


@pytest.mark.parametrize("dt", [0.01, 0.1, 1.0])
@pytest.mark.parametrize("wz", [0.35, -0.2, 1e-9, 0.0])
def test_exact_arc_matches_fine_ode(dt, wz):
    x0 = np.array([3.0, -2.0, 1.0, 8.0, math.radians(5), math.radians(-3), math.pi - 0.05, wz])
    sol = solve_ivp(lambda t, y: state_derivative(y), (0, dt), x0, method="DOP853", rtol=1e-12, atol=1e-12)
    expected = sol.y[:, -1]
    got = x0.copy()
    propagate_exact(got, dt, rotation_nav_body(x0[PITCH], x0[ROLL], x0[YAW]), attitude_trig(x0[PITCH], x0[ROLL], x0[YAW]),
                    attitude_memo())
    diff = np.where(IS_ANGLE, wrap(got - expected), got - expected)
    assert np.abs(diff).max() < 1e-9


def test_exact_arc_beats_euler_on_a_turn():
    """SPEC 3.4: V = 8 m/s, beta = 0.35 rad/s; Euler is off by ~1.2 m after 1 s."""
    x0 = np.array([0, 0, 0, 8.0, 0, 0, 0, 0.35])
    exact = x0.copy()
    propagate_exact(exact, 1.0, rotation_nav_body(0.0, 0.0, 0.0), attitude_trig(0.0, 0.0, 0.0), attitude_memo())
    euler = x0 + state_derivative(x0) * 1.0
    sol = solve_ivp(lambda t, y: state_derivative(y), (0, 1.0), x0, rtol=1e-12, atol=1e-12).y[:, -1]
    assert np.hypot(*(exact[X:Y + 1] - sol[X:Y + 1])) < 1e-8
    assert 1.0 < np.hypot(*(euler[X:Y + 1] - sol[X:Y + 1])) < 1.5


def test_noise_input_matrix_blocks_and_blockwise_q():
    x = random_states(1, seed=3)[0]
    G = noise_input_matrix(x)
    np.testing.assert_allclose(G[0:3, 0:3], rotation_nav_body(x[PITCH], x[ROLL], x[YAW]))
    np.testing.assert_allclose(G[4:7, 4:7], euler_rate_matrix(x[PITCH], x[ROLL]))
    assert G[V, V] == 1 and G[WZ, WZ] == 1
    q = np.arange(1.0, 9.0)
    # the block-by-block sum equals Gamma diag(q dt) Gamma^T
    np.testing.assert_allclose(discrete_process_noise(x, q, 0.1), G @ np.diag(q * 0.1) @ G.T, rtol=1e-12, atol=1e-15)


def test_predict_covariance_equals_dense_phi_form():
    """The sparse products give Phi P Phi^T + Q with Phi = I + F dt."""
    rng = np.random.default_rng(8)
    A = rng.normal(size=(8, 8))
    P = A @ A.T
    q = np.abs(rng.normal(size=8))
    for x in random_states(6, seed=9):
        F = np.empty((8, 8))
        system_jacobian(x, F)
        Phi = np.eye(8) + F * 0.05
        expected = Phi @ P @ Phi.T + discrete_process_noise(x, q, 0.05)
        _, P_pred = predict(x, P, 0.05, q)
        np.testing.assert_allclose(P_pred, expected, rtol=1e-10, atol=1e-12)
        assert np.array_equal(P_pred, P_pred.T)


def test_body_noise_density_reproduces_kelly_sigmas_at_nominal_step():
    """At dt = T, Q_body = sigma(T)^2 exactly as SPEC 5 specifies the per-step sigmas."""
    T = 0.1
    q = body_noise_density(3.0, [0.1, 1.0, 0.3], math.radians(15), [0.3, 0.3, 1.0], 1.0, T)
    sigma = np.sqrt(q * T)
    w = math.radians(15)
    np.testing.assert_allclose(sigma[:3], np.array([0.1, 1.0, 0.3]) * 3.0 * T**2 / 2)
    np.testing.assert_allclose(sigma[3], 3.0 * T)
    np.testing.assert_allclose(sigma[4:7], np.array([0.3, 0.3, 1.0]) * w * T)
    np.testing.assert_allclose(sigma[7], w / 1.0 * T)


def test_process_noise_does_not_depend_on_time_slicing():
    """One step of 2 dt and two steps of dt give the same covariance to first order in dt."""
    q = body_noise_density(3.0, [0.1, 1.0, 0.3], math.radians(15), [0.3, 0.3, 1.0], 1.0, 0.1)
    x = np.array([0, 0, 0, 10.0, 0.05, -0.02, 0.7, 0.1])
    P = np.diag([1.0, 1.0, 1.0, 0.1, 1e-3, 1e-3, 1e-2, 1e-3])
    for dt in (0.02, 0.01, 0.005):
        _, P_one = predict(x, P, 2 * dt, q)
        xa, Pa = predict(x, P, dt, q)
        _, P_two = predict(xa, Pa, dt, q)
        growth = np.abs(P_one - P).max()
        # the difference is second order: it shrinks 4x when dt halves
        rel = np.abs(P_one - P_two).max() / growth
        assert rel < 0.05 * dt / 0.02 + 1e-12
    # per-step noise of the seed would double the added Q; here it is the same
    Q_one = discrete_process_noise(x, q, 0.02)
    Q_two = 2 * discrete_process_noise(x, q, 0.01)
    np.testing.assert_allclose(Q_one, Q_two, rtol=1e-12)


def test_predict_keeps_covariance_symmetric_and_positive():
    q = body_noise_density(3.0, [0.1, 1.0, 0.3], math.radians(15), [0.3, 0.3, 1.0], 1.0, 0.1)
    x = np.array([0, 0, 0, 10.0, 0.05, -0.02, 3.1, 0.3])
    P = np.diag([1.0, 1.0, 1.0, 0.1, 1e-3, 1e-3, 1e-2, 1e-3])
    for _ in range(200):
        x, P = predict(x, P, 0.05, q)
    assert np.array_equal(P, P.T)
    assert np.linalg.eigvalsh(P).min() > 0
    assert -math.pi <= x[YAW] < math.pi


def test_heading_uncertainty_becomes_cross_track_uncertainty():
    """SPEC 3.4: after 100 m straight with 5 deg heading sigma, I + F dt gives ~8.73 m across."""
    x = np.array([0, 0, 0, 10.0, 0, 0, 0, 0])  # heading north
    P = np.zeros((8, 8))
    P[YAW, YAW] = math.radians(5) ** 2
    q = np.zeros(8)
    for _ in range(1000):
        x, P = predict(x, P, 0.01, q)
    assert math.sqrt(P[X, X]) == pytest.approx(8.73, abs=0.02)
    assert math.sqrt(P[Y, Y]) < 1e-9
