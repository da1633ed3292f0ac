"""Calibration states (seed 5; SPEC 7): the augmented measurement model against central
differences over the whole registry, the augmented covariance propagation against the dense
``Phi P Phi^T + Qd``, sequential against joint updates with calibration states; the config's
state tables, the output tables and summary, and the consistency of the estimates over seeded
drives."""

import dataclasses
import math

import numpy as np
import pytest
from numdiff import central_jacobian
from test_core_kinematics import random_states
from test_correlation import PARAMS
from test_models import EXAMPLE_PARAMS, WHEELBASE_M

from kalnav_cli.augmentation import PRIOR_Z_WARNING, build_augmentation
from kalnav_cli.config import load_config
from kalnav_cli.core.angles import wrap
from kalnav_cli.core.chi2 import chi2_quantile
from kalnav_cli.core.correlation import (
    BLOCK_WIDTH,
    GAUSS_MARKOV,
    MODEL_NAMES,
    MODEL_STATES,
    RANDOM_CONSTANT,
    RANDOM_RAMP,
    RANDOM_WALK,
    WALK_CONSTANT_RAMP,
    block_row,
    fill_noise,
    fill_transition,
    propagate_blocks,
)
from kalnav_cli.core.ekf import sequential_update
from kalnav_cli.core.state import (
    IS_ANGLE,
    N_STATES,
    STATE_NAMES,
    V,
    covariance_column,
    covariance_pairs,
)
from kalnav_cli.errors import ConfigError, KalnavError
from kalnav_cli.io.writers import write_table
from kalnav_cli.models.augment import (
    AUG_BIAS,
    AUG_SCALE,
    measure_reading,
    no_augmentation,
)
from kalnav_cli.models.dispatch import measure, sensor_parameters, usable
from kalnav_cli.models.registry import SENSOR_TYPES
from kalnav_cli.pipeline import prepare_replay, replay
from kalnav_cli.sim import simulate

#: Sensor types with a scale-error state (the config schema's SCALED_TYPES).
SCALED = ("encoder", "doppler", "steering", "gyro")


def augmented_state(x8, type_name, k=0.03, biases=(0.02, -0.01, 0.015)):
    """The 8 states, then a scale error (scaled types) and one bias per field; the index row."""
    dim = SENSOR_TYPES[type_name].dim
    aug = no_augmentation(1)[0]
    extra = []
    if type_name in SCALED:
        aug[AUG_SCALE] = N_STATES + len(extra)
        extra.append(k)
    for c in range(dim):
        aug[AUG_BIAS + c] = N_STATES + len(extra)
        extra.append(biases[c])
    return np.concatenate([x8, extra]), aug


def reading(type_name, x, aug, params):
    st = SENSOR_TYPES[type_name]
    H = np.empty((st.dim, x.size))
    h = np.array([measure_reading(st.code, c, x, params, aug[None, :], 0, H[c]) for c in range(st.dim)])
    return h, H


@pytest.mark.parametrize("type_name", sorted(SENSOR_TYPES))
@pytest.mark.parametrize("x8", random_states(6, seed=11))
def test_augmented_jacobian_matches_central_differences(type_name, x8):
    st = SENSOR_TYPES[type_name]
    params = sensor_parameters(type_name, EXAMPLE_PARAMS[type_name], WHEELBASE_M)
    if not usable(st.code, x8, params):
        x8 = x8.copy()
        x8[V] = 5.0
    x, aug = augmented_state(x8, type_name)
    numeric = central_jacobian(lambda xx: reading(type_name, xx, aug, params)[0], x, step=1e-6,
                               angle_output=st.angle_fields)
    h, analytic = reading(type_name, x, aug, params)
    scale = max(1.0, np.abs(numeric).max())
    assert np.abs(analytic - numeric).max() < 1e-6 * scale, type_name
    # the bias columns are exactly 1 and the scale column is h(x) of the plain model
    H8 = np.empty(x.size)
    for c in range(st.dim):
        plain = measure(st.code, c, x, params, H8)
        assert analytic[c, aug[AUG_BIAS + c]] == 1.0
        if aug[AUG_SCALE] >= 0:
            assert analytic[c, aug[AUG_SCALE]] == plain
            assert h[c] == pytest.approx((1 + x[aug[AUG_SCALE]]) * plain + x[aug[AUG_BIAS + c]], abs=1e-15)


@pytest.mark.parametrize("type_name", sorted(SENSOR_TYPES))
def test_without_calibration_states_the_model_is_the_plain_one_bit_for_bit(type_name):
    st = SENSOR_TYPES[type_name]
    params = sensor_parameters(type_name, EXAMPLE_PARAMS[type_name], WHEELBASE_M)
    x = random_states(1, seed=3)[0]
    x[V] = 5.0
    H_plain, H_aug = np.empty(8), np.empty(8)
    for c in range(st.dim):
        assert measure_reading(st.code, c, x, params, no_augmentation(1), 0, H_aug) == measure(st.code, c, x, params,
                                                                                              H_plain)
        assert np.array_equal(H_aug, H_plain)


def random_covariance(n, seed):
    A = np.random.default_rng(seed).normal(size=(n, n))
    return A @ A.T + n * np.eye(n)


def dense_transition(models, n, dt):
    """``Phi`` and ``Qd`` of the whole state: identity on the 8 vehicle states, then the blocks."""
    Phi, Qd = np.eye(n), np.zeros((n, n))
    start = N_STATES
    for model in models:
        m = MODEL_STATES[model]
        block = slice(start, start + m)
        Phi_b, Qd_b = np.zeros((m, m)), np.zeros((m, m))
        fill_transition(model, PARAMS[model], dt, Phi_b)
        fill_noise(model, PARAMS[model], dt, Qd_b)
        Phi[block, block], Qd[block, block] = Phi_b, Qd_b
        start += m
    return Phi, Qd


def blocks_of(models):
    rows, start = [], N_STATES
    for model in models:
        rows.append(block_row(model, start, PARAMS[model]))
        start += MODEL_STATES[model]
    return np.array(rows).reshape(len(rows), BLOCK_WIDTH), start


@pytest.mark.parametrize("models", [
    (RANDOM_CONSTANT,), (RANDOM_WALK,), (GAUSS_MARKOV,), (RANDOM_RAMP,), (WALK_CONSTANT_RAMP,),
    (RANDOM_WALK, WALK_CONSTANT_RAMP, GAUSS_MARKOV, RANDOM_CONSTANT, RANDOM_RAMP),
], ids=lambda models: "+".join(MODEL_NAMES[m] for m in models))
def test_block_propagation_equals_the_dense_phi_p_phi_t_plus_qd(models):
    blocks, n = blocks_of(models)
    P = random_covariance(n, seed=len(models))
    Phi, Qd = dense_transition(models, n, 0.7)
    expected = Phi @ P @ Phi.T + Qd
    propagate_blocks(P, 0.7, blocks)
    np.testing.assert_allclose(P, expected, rtol=1e-13, atol=1e-13)
    assert np.array_equal(P, P.T)


def test_one_propagation_over_a_span_equals_its_sub_steps():
    models = (RANDOM_WALK, WALK_CONSTANT_RAMP, GAUSS_MARKOV, RANDOM_RAMP)
    blocks, n = blocks_of(models)
    P_once = random_covariance(n, seed=5)
    P_steps = P_once.copy()
    propagate_blocks(P_once, 1.0, blocks)
    for _ in range(10):
        propagate_blocks(P_steps, 0.1, blocks)
    np.testing.assert_allclose(P_steps, P_once, rtol=1e-12, atol=1e-12)


def test_sequential_scalar_updates_with_calibration_states_equal_the_joint_update():
    # no lever arm: the model is linear (position plus bias), so the two are equal to rounding
    params = sensor_parameters("gps", {**EXAMPLE_PARAMS["gps"], "lever_arm_body_m": (0.0, 0.0, 0.0)}, WHEELBASE_M)
    x8 = random_states(1, seed=9)[0]
    x, aug = augmented_state(x8, "gps", biases=(0.5, -0.3, 1.0))
    n = x.size
    P = random_covariance(n, seed=9) * 0.01
    z = reading("gps", x, aug, params)[0] + np.array([0.3, -0.2, 0.5])
    R = np.diag([1.5, 1.5, 3.0]) ** 2
    h, H = reading("gps", x, aug, params)
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    x_joint = x + K @ (z - h)
    P_joint = (np.eye(n) - K @ H) @ P
    x_seq, P_seq, H_rows, nu = x.copy(), P.copy(), np.empty((3, n)), np.empty(3)
    code = SENSOR_TYPES["gps"].code
    for c in range(3):
        nu[c] = z[c] - measure_reading(code, c, x_seq, params, aug[None, :], 0, H_rows[c])
    nis = sequential_update(x_seq, P_seq, H_rows, nu, np.diag(R).copy(), 3, np.empty((3, n)), np.empty(3))
    assert nis == pytest.approx((z - h) @ np.linalg.solve(S, z - h), rel=1e-10)
    x_joint[:N_STATES][IS_ANGLE] = wrap(x_joint[:N_STATES][IS_ANGLE])
    np.testing.assert_allclose(x_seq, x_joint, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(P_seq, P_joint, rtol=1e-10, atol=1e-12)
    # the bias states moved and their variances fell
    assert np.all(np.diag(P_seq)[N_STATES:] < np.diag(P)[N_STATES:])


def test_gauss_markov_block_holds_its_stationary_variance():
    blocks, n = blocks_of((GAUSS_MARKOV,))
    P = np.zeros((n, n))
    P[N_STATES, N_STATES] = 0.01**2  # the stationary variance of PARAMS[GAUSS_MARKOV]
    for _ in range(100):
        propagate_blocks(P, 10.0, blocks)
    assert math.isclose(P[N_STATES, N_STATES], 0.01**2, rel_tol=1e-12)



@pytest.mark.parametrize("overrides,message", [
    (["sensors.compass.states.scale_error.sigma=1"],
     "sensors.compass.states.scale_error: unknown table (known for compass: bias, bias_yaw)"),
    (["sensors.gyro.states.bias.sigma=1", "sensors.gyro.states.bias.psd=1"],
     "sensors.gyro.states.bias.psd: does not apply to model 'random_constant' (it applies to random_walk, "
     "walk_constant_ramp)"),
    (["sensors.gyro.states.bias.sigma=1", "sensors.gyro.states.bias.model=\"gauss_markov\""],
     "sensors.gyro.states.bias.tau_s: gauss_markov needs a time constant > 0 s"),
    (["sensors.gyro.states.bias.sigma=1", "sensors.gyro.states.bias.model=\"random_ramp\""],
     "sensors.gyro.states.bias.rate_sigma: random_ramp needs a rate_sigma > 0"),
    (["sensors.compass.states.bias.sigma=1", "sensors.compass.states.bias.unit=\"rad\""],
     "sensors.compass.states.bias.unit: this state is in 'deg', got 'rad'"),
    (["sensors.ahrs.states.bias.sigma=1", "sensors.ahrs.states.bias_yaw.sigma=1"],
     "sensors.ahrs.states.bias_yaw: 'bias' already gives every field a bias state"),
    (["sensors.encoder.states.scale_error.initial=0.01"], "sensors.encoder.states.scale_error.sigma: missing required key"),
    (["sensors.encoder.states.scale_error.sigma=0.1", "sensors.encoder.states.scale_error.model=\"walk\""],
     "sensors.encoder.states.scale_error.model: unknown correlation model 'walk' (known: random_constant, "
     "random_walk, gauss_markov, random_ramp, walk_constant_ramp)"),
])
def test_bad_calibration_state_tables_are_refused_naming_the_key(overrides, message):
    with pytest.raises(ConfigError) as err:
        load_config(None, overrides)
    assert str(err.value).endswith(message)


@pytest.fixture(scope="module")
def short_log(tmp_path_factory):
    sim = simulate("calibration", 3)
    keep = sim.log["t"] <= 120.0
    path = tmp_path_factory.mktemp("aug") / "log.parquet"
    write_table(path, {k: np.asarray(v)[keep] for k, v in sim.log.items()}, "parquet")
    return path


STATES = ("sensors.encoder.states.scale_error.sigma=0.1", "sensors.ahrs.states.bias.sigma=5",
          "sensors.gps.states.bias_z.model=\"walk_constant_ramp\"", "sensors.gps.states.bias_z.sigma=1",
          "sensors.gps.states.bias_z.psd=0.01", "sensors.gps.states.bias_z.rate_sigma=0.01",
          "sensors.gps.states.bias_z.rate_psd=1e-6")


def test_tables_and_summary_carry_the_calibration_states_under_their_names(short_log):
    result = replay([short_log], overrides=STATES)
    names = ("ahrs.bias_pitch", "ahrs.bias_roll", "ahrs.bias_yaw", "encoder.scale_error", "gps.bias_z",
             "gps.bias_z_rate")
    states, covariance = result.tables["states"], result.tables["covariance"]
    assert list(states)[:1 + 8 + 6] == ["t", *STATE_NAMES, *names]
    assert all(f"sigma_{name}" in states for name in names)
    all_names = STATE_NAMES + names
    columns = [covariance_column(i, j, all_names) for i, j in covariance_pairs(14)]
    assert list(covariance)[1:] == columns and len(columns) == 14 * 15 // 2
    # the first 36 covariance columns are the 8-state run's, in the same order
    assert list(covariance)[1:37] == list(replay([short_log]).tables["covariance"])[1:]
    np.testing.assert_allclose(states["sigma_encoder.scale_error"] ** 2,
                               covariance["P_encoder.scale_error_encoder.scale_error"], rtol=1e-14)
    entry = result.summary["calibration_states"]["encoder.scale_error"]
    assert entry["unit"] == "%" and entry["initial_sigma"] == pytest.approx(10.0) and entry["sigma_ratio"] < 0.1
    assert entry["value"] == pytest.approx(states["encoder.scale_error"][-1] * 100.0)
    assert result.summary["calibration_states"]["gps.bias_z_rate"]["unit"] == "m/s"
    assert result.summary["calibration_states"]["ahrs.bias_yaw"]["unit"] == "deg"


def test_the_linearised_filter_refuses_calibration_states(short_log):
    with pytest.raises(KalnavError, match=r"filter.mode: the linearised filter \(lkf\) has no calibration states"):
        prepare_replay([short_log], load_config(None, ["filter.mode=\"lkf\"", *STATES]))


#: Calibration states whose models match the simulated errors (steering and compass left out:
#: the simulator gives the steering a cubic term and the compass a heading-dependent deviation).
CONSISTENCY_STATES = ("sensors.steering.enabled=false", "sensors.compass.enabled=false",
                      "sensors.encoder.states.scale_error.sigma=0.1", "sensors.doppler.states.scale_error.sigma=0.1",
                      "sensors.gyro.states.bias.sigma=2", "sensors.ahrs.states.bias.sigma=5")
CONSISTENCY_TRUTH = {"encoder.scale_error": 3.0, "doppler.scale_error": -2.0, "gyro.bias_wz": 0.5,
                     "ahrs.bias_pitch": 0.3, "ahrs.bias_roll": -0.2, "ahrs.bias_yaw": 1.0}


def test_calibration_estimates_are_consistent_over_seeded_drives(tmp_path):
    """Over 4 seeded calibration drives the final errors of 6 calibration states, normalised by
    their sigmas, have a sum of squares inside the two-sided 99% chi-square band of 24 dof
    (measured: 26.1), and no single one beyond 3 sigma."""
    normalised = []
    for seed in range(4):
        path = tmp_path / f"log{seed}.parquet"
        write_table(path, simulate("calibration", seed).log, "parquet")
        estimates = replay([path], overrides=CONSISTENCY_STATES).summary["calibration_states"]
        normalised += [(estimates[n]["value"] - v) / estimates[n]["sigma"] for n, v in CONSISTENCY_TRUTH.items()]
    assert np.all(np.abs(normalised) < 3.0)
    total = float(np.sum(np.square(normalised)))
    assert chi2_quantile(0.005, 24) < total < chi2_quantile(0.995, 24)


def test_the_effective_config_with_calibration_states_loads_back_equal(tmp_path):
    config = load_config(None, list(STATES) + ["sensors.compass.states.bias.model=\"gauss_markov\"",
                                               "sensors.compass.states.bias.sigma=5",
                                               "sensors.compass.states.bias.tau_s=60"])
    path = tmp_path / "effective.toml"
    path.write_text(config.to_toml())
    assert load_config(path) == config
    assert dict(config.sensors["encoder"].states["scale_error"]) == {"model": "random_constant", "initial": 0.0,
                                                                     "sigma": 0.1}
    assert dict(config.sensors["compass"].states["bias"]) == {"model": "gauss_markov", "initial": 0.0, "sigma": 5.0,
                                                              "tau_s": 60.0}


def test_open_loop_is_each_models_own_spread_over_the_span():
    config = load_config(None, ["sensors.encoder.states.scale_error.sigma=0.02",
                                "sensors.compass.states.bias.model=\"random_walk\"", "sensors.compass.states.bias.sigma=1",
                                "sensors.compass.states.bias.psd=0.5",
                                "sensors.gyro.states.bias.model=\"gauss_markov\"", "sensors.gyro.states.bias.sigma=0.3",
                                "sensors.gyro.states.bias.tau_s=50"])
    augmentation = build_augmentation(config.sensors, tuple(config.sensors))
    x0 = augmentation.x0.copy()
    names = augmentation.names
    augmentation = dataclasses.replace(augmentation, x0=np.where(np.array(names) == "gyro.bias_wz", 0.004, x0))
    mean, cov = augmentation.open_loop(100.0)
    sigma = {name: math.sqrt(cov[i, i]) for i, name in enumerate(names)}
    at = {name: mean[i] for i, name in enumerate(names)}
    assert sigma["encoder.scale_error"] == pytest.approx(0.02)  # a random constant keeps its prior
    # random walk: sigma^2 + psd T (deg^2, deg^2/s as typed)
    assert math.degrees(sigma["compass.bias_yaw"]) == pytest.approx(math.sqrt(1.0 + 0.5 * 100.0))
    # Gauss-Markov from its stationary sigma: the sigma stays, the mean decays by exp(-T / tau)
    assert math.degrees(sigma["gyro.bias_wz"]) == pytest.approx(0.3)
    assert at["gyro.bias_wz"] == pytest.approx(0.004 * math.exp(-100.0 / 50.0))


def test_a_calibration_state_far_from_what_its_model_allows_is_warned_about(short_log):
    # the simulated encoder reads 3 % high: a prior of 0.1 % is wrong, 10 % is not
    tight = replay([short_log], overrides=["sensors.encoder.states.scale_error.sigma=0.001"]).summary
    loose = replay([short_log], overrides=["sensors.encoder.states.scale_error.sigma=0.1"]).summary
    z = tight["calibration_states"]["encoder.scale_error"]["prior_z"]
    assert z > PRIOR_Z_WARNING
    assert [w for w in tight["warnings"] if w.startswith("calibration state encoder.scale_error ended at")] == [
        f"calibration state encoder.scale_error ended at {tight['calibration_states']['encoder.scale_error']['value']:.4g}"
        f" %, {z:+.1f} sigmas of its random_constant model from its prior 0 %: check the prior and the model, or "
        "whether the log determines it"]
    assert abs(loose["calibration_states"]["encoder.scale_error"]["prior_z"]) < 1.0
    assert not any(w.startswith("calibration state") for w in loose["warnings"])
