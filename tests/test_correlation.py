"""Correlation models of augmented states (SPEC 7): closed-form Phi and Qd against Van Loan, Van
Loan against brute-force integration, and the variance facts of each model."""

import math

import numpy as np
import pytest
from scipy.integrate import quad_vec
from scipy.linalg import expm

from kalnav_cli.core.correlation import (
    GAUSS_MARKOV, MODEL_NAMES, MODEL_STATES, RANDOM_CONSTANT, RANDOM_RAMP, RANDOM_WALK, WALK_CONSTANT_RAMP,
    continuous_form, fill_noise, fill_transition, model_parameters, van_loan,
)

#: Parameters of each model for the checks (SI-like magnitudes of a gyro bias and a scale error).
PARAMS = {
    RANDOM_CONSTANT: model_parameters(RANDOM_CONSTANT),
    RANDOM_WALK: model_parameters(RANDOM_WALK, q_value=2.5e-7),
    GAUSS_MARKOV: model_parameters(GAUSS_MARKOV, sigma=0.01, tau_s=300.0),
    RANDOM_RAMP: model_parameters(RANDOM_RAMP),
    WALK_CONSTANT_RAMP: model_parameters(WALK_CONSTANT_RAMP, q_value=1e-6, q_rate=4e-9),
}


def closed_form(model, dt):
    m = MODEL_STATES[model]
    Phi, Qd = np.full((m, m), np.nan), np.full((m, m), np.nan)
    fill_transition(model, PARAMS[model], dt, Phi)
    fill_noise(model, PARAMS[model], dt, Qd)
    return Phi, Qd


@pytest.mark.parametrize("model", range(len(MODEL_NAMES)), ids=MODEL_NAMES)
@pytest.mark.parametrize("dt", [0.001, 0.01, 0.1, 1.0, 30.0])
def test_closed_forms_equal_van_loan(model, dt):
    Phi, Qd = closed_form(model, dt)
    Phi_vl, Qd_vl = van_loan(*continuous_form(model, PARAMS[model]), dt)
    np.testing.assert_allclose(Phi, Phi_vl, rtol=1e-12, atol=1e-15)
    scale = max(np.abs(Qd_vl).max(), 1e-300)
    np.testing.assert_allclose(Qd, Qd_vl, rtol=1e-9, atol=1e-12 * scale)
    assert np.array_equal(Qd, Qd.T)


def test_van_loan_equals_the_integral_of_the_noise_over_the_step():
    """``Qd = int_0^dt Phi(s) G Qc G^T Phi(s)^T ds`` for a coupled 2-state system."""
    F = np.array([[-0.2, 1.0], [-0.5, -0.1]])
    G = np.array([[0.3], [1.0]])
    Qc = np.array([[0.7]])
    dt = 1.7
    Phi, Qd = van_loan(F, G, Qc, dt)
    np.testing.assert_allclose(Phi, expm(F * dt), rtol=1e-12)
    integral, _ = quad_vec(lambda s: expm(F * s) @ G @ Qc @ G.T @ expm(F * s).T, 0.0, dt, epsabs=1e-13)
    np.testing.assert_allclose(Qd, integral, rtol=1e-9)


def propagate(model, dt, steps, P0):
    Phi, Qd = closed_form(model, dt)
    P = np.array(P0, dtype=float)
    for _ in range(steps):
        P = Phi @ P @ Phi.T + Qd
    return P


def test_a_random_walk_grows_as_q_t_and_an_integrated_walk_as_q_t_cubed_over_3():
    q = PARAMS[RANDOM_WALK][0]
    assert propagate(RANDOM_WALK, 0.1, 1000, [[0.0]])[0, 0] == pytest.approx(q * 100.0, rel=1e-12)
    q_rate = PARAMS[WALK_CONSTANT_RAMP][1]
    P0 = np.zeros((2, 2))
    # the value's own walk (q1 t) plus the integrated walk of its rate (q2 t^3 / 3), not t^2 (SPEC E24)
    P = propagate(WALK_CONSTANT_RAMP, 0.1, 1000, P0)
    assert P[0, 0] == pytest.approx(PARAMS[WALK_CONSTANT_RAMP][0] * 100.0 + q_rate * 100.0**3 / 3.0, rel=1e-9)
    assert P[1, 1] == pytest.approx(q_rate * 100.0, rel=1e-12)


def test_a_constant_and_a_ramp_only_carry_their_initial_uncertainty():
    assert propagate(RANDOM_CONSTANT, 0.1, 500, [[4.0]])[0, 0] == 4.0
    # a ramp's value variance: s0^2 + s_rate^2 t^2, correlated with its rate
    P = propagate(RANDOM_RAMP, 0.5, 20, np.diag([1.0, 0.01]))
    np.testing.assert_allclose(P, [[1.0 + 0.01 * 100.0, 0.01 * 10.0], [0.01 * 10.0, 0.01]], rtol=1e-12)


def test_a_gauss_markov_process_keeps_its_stationary_variance_and_has_q_dt_for_short_steps():
    sigma, tau = PARAMS[GAUSS_MARKOV][2], PARAMS[GAUSS_MARKOV][3]
    assert propagate(GAUSS_MARKOV, 0.37, 2000, [[sigma**2]])[0, 0] == pytest.approx(sigma**2, rel=1e-12)
    # from zero it approaches sigma^2 as 1 - exp(-2 t / tau)
    t = 600.0
    assert propagate(GAUSS_MARKOV, 0.5, 1200, [[0.0]])[0, 0] == pytest.approx(
        sigma**2 * (1.0 - math.exp(-2.0 * t / tau)), rel=1e-9)
    _, Qd = closed_form(GAUSS_MARKOV, 1e-3)
    assert Qd[0, 0] == pytest.approx(2.0 * sigma**2 / tau * 1e-3, rel=1e-5)


def test_a_gauss_markov_model_needs_a_positive_time_constant():
    with pytest.raises(ValueError, match="gauss_markov: the time constant must be > 0 s, got 0.0"):
        model_parameters(GAUSS_MARKOV, sigma=1.0, tau_s=0.0)
