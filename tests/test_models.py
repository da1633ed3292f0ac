"""Measurement models: every Jacobian in the registry against central differences, known values."""

import math

import numpy as np
import pytest
from numdiff import central_jacobian
from test_core_kinematics import random_states

from kalnav_cli.core.angles import wrap
from kalnav_cli.core.state import N_STATES, V, WZ, YAW
from kalnav_cli.models import compass, doppler, encoder, steering
from kalnav_cli.models.dispatch import MODEL_MODULES, filter_readings, measure, sensor_parameters, usable
from kalnav_cli.models.registry import SENSOR_TYPES
from kalnav_cli.errors import ModelError

#: A config-like parameter set per type, exercising every parameter (lever arms non-zero).
EXAMPLE_PARAMS = {
    "encoder": {"sigma_min_mps": 0.02, "scale_factor": 0.01, "lateral_offset_m": -0.76},
    "doppler": {"sigma_min_mps": 0.05, "scale_factor": 0.02, "slant_deg": 30.0, "lateral_offset_m": 0.3},
    "steering": {"sigma_deg": 0.5, "steering_ratio": 15.0, "min_speed_mps": 0.3},
    "gyro": {"sigma_degps": 0.3},
    "compass": {"sigma_deg": 2.0, "convention": "heading_deg", "declination_deg": -11.0},
    "ahrs": {"sigma_deg": 0.5, "yaw_sigma_factor": 3.0},
    "gps": {"sigma_m": (1.5, 1.5, 3.0), "lever_arm_body_m": (0.4, 1.0, 1.5)},
    "survey": {"sigma_m": (0.05, 0.05, 0.05), "lever_arm_body_m": (-0.3, 2.0, 0.5)},
}
WHEELBASE_M = 2.7


def test_every_registered_type_has_a_model_and_example():
    assert set(MODEL_MODULES) == set(SENSOR_TYPES) == set(EXAMPLE_PARAMS)


def measured(code, component, x, params):
    """``(h, H)`` of one component."""
    H = np.empty(8)
    h = measure(code, component, x, params, H)
    return h, H


def model_vector(type_name, params):
    code = SENSOR_TYPES[type_name].code
    dim = SENSOR_TYPES[type_name].dim
    return lambda x: np.array([measured(code, c, x, params)[0] for c in range(dim)])


@pytest.mark.parametrize("type_name", sorted(SENSOR_TYPES))
@pytest.mark.parametrize("n", [N_STATES, N_STATES + 3])
def test_every_model_clears_a_used_row_of_any_length(type_name, n):
    # the loop reuses its Jacobian rows: a model must overwrite every entry, 8 states or more
    # (models/rows.py: constant-length stores for 8, the slice beyond)
    st = SENSOR_TYPES[type_name]
    params = sensor_parameters(type_name, EXAMPLE_PARAMS[type_name], WHEELBASE_M)
    x = random_states(1, seed=3)[0]
    x[V] = 5.0
    for c in range(st.dim):
        clean, dirty = np.zeros(N_STATES), np.full(n, np.nan)
        assert measure(st.code, c, x, params, dirty) == measure(st.code, c, x, params, clean)
        np.testing.assert_array_equal(dirty[:N_STATES], clean)
        np.testing.assert_array_equal(dirty[N_STATES:], 0.0)


@pytest.mark.parametrize("type_name", sorted(SENSOR_TYPES))
@pytest.mark.parametrize("x", random_states(16, seed=7))
def test_measurement_jacobian_matches_central_differences(type_name, x):
    st = SENSOR_TYPES[type_name]
    params = sensor_parameters(type_name, EXAMPLE_PARAMS[type_name], WHEELBASE_M)
    if not usable(st.code, x, params):
        x = x.copy()
        x[V] = 5.0
    numeric = central_jacobian(model_vector(type_name, params), x, step=1e-6, angle_output=st.angle_fields)
    analytic = np.array([measured(st.code, c, x, params)[1] for c in range(st.dim)])
    scale = max(1.0, np.abs(numeric).max())
    assert np.abs(analytic - numeric).max() < 1e-6 * scale, type_name


def test_gps_lever_arm_known_value():
    """Heading west (yaw +90 deg), antenna 1 m forward, 1.5 m up: the fix is 1 m west of r."""
    params = sensor_parameters("gps", {"sigma_m": (1, 1, 1), "lever_arm_body_m": (0, 1.0, 1.5)}, WHEELBASE_M)
    x = np.array([10.0, 20.0, 5.0, 3.0, 0, 0, math.pi / 2, 0])
    h = [measured(SENSOR_TYPES["gps"].code, c, x, params)[0] for c in range(3)]
    np.testing.assert_allclose(h, [9.0, 20.0, 6.5], atol=1e-12)
    # d h_x / d yaw: turning the antenna arm (pointing west) counter-clockwise moves it south
    H_x = measured(SENSOR_TYPES["gps"].code, 1, x, params)[1]
    assert H_x[YAW] == pytest.approx(-1.0) and H_x[1] == 1.0


def test_steering_prediction_sign_and_reverse():
    params = sensor_parameters("steering", EXAMPLE_PARAMS["steering"], WHEELBASE_M)
    x = np.zeros(8)
    x[V], x[WZ] = 10.0, 0.2  # turning left
    h = steering.predict(x, params, 0)
    assert h == pytest.approx(math.atan(2.7 * 0.2 / 10.0))
    x[V] = -10.0  # reversing with the same yaw rate: the wheels point right (atan, not atan2)
    assert steering.predict(x, params, 0) == pytest.approx(-math.atan(2.7 * 0.2 / 10.0))


def test_steering_discard_rule():
    params = sensor_parameters("steering", EXAMPLE_PARAMS["steering"], WHEELBASE_M)
    x = np.zeros(8)
    code = SENSOR_TYPES["steering"].code
    assert not usable(code, x, params)
    x[V] = 0.29
    assert not usable(code, x, params)
    x[V] = 0.31
    assert usable(code, x, params)
    assert usable(SENSOR_TYPES["encoder"].code, np.zeros(8), params)


def test_steering_ratio_converts_hand_wheel_to_road_wheel():
    params = sensor_parameters("steering", EXAMPLE_PARAMS["steering"], WHEELBASE_M)
    z = steering.convert(np.array([[math.radians(150.0), np.nan, np.nan]]), params)
    assert z[0, 0] == pytest.approx(math.radians(10.0))


def test_encoder_noise_has_a_floor():
    params = sensor_parameters("encoder", EXAMPLE_PARAMS["encoder"], WHEELBASE_M)
    np.testing.assert_allclose(encoder.noise_sigma(np.array([0.0, 1.0, -10.0]), params, 0), [0.02, 0.02, 0.1])


def test_doppler_slant_correction():
    params = sensor_parameters("doppler", EXAMPLE_PARAMS["doppler"], WHEELBASE_M)
    z = doppler.convert(np.array([[10.0 * math.cos(math.radians(30)), np.nan, np.nan]]), params)
    assert z[0, 0] == pytest.approx(10.0)


def test_compass_heading_convention():
    """Heading 90 deg (east, clockwise) with declination -11 deg is yaw -(90 - 11) deg."""
    params = sensor_parameters("compass", EXAMPLE_PARAMS["compass"], WHEELBASE_M)
    z = compass.convert(np.array([[90.0, np.nan, np.nan], [190.0, np.nan, np.nan]]), params)
    assert z[0, 0] == pytest.approx(math.radians(-79.0))
    assert z[1, 0] == pytest.approx(wrap(math.radians(-179.0)))


def test_angle_innovation_wraps_across_pi():
    """A +179 deg state with a -179 deg reading gives a +2 deg residual (SPEC 11.3)."""
    x = np.zeros(8)
    x[YAW] = math.radians(179)
    params = sensor_parameters("ahrs", EXAMPLE_PARAMS["ahrs"], WHEELBASE_M)
    h, _ = measured(SENSOR_TYPES["ahrs"].code, 2, x, params)
    assert math.degrees(wrap(math.radians(-179) - h)) == pytest.approx(2.0)


def test_registry_angle_fields_are_exactly_the_angular_fields():
    """Innovations are wrapped for, and only for, the angle fields of every type."""
    angular = {"yaw", "pitch", "roll", "steer"}
    for st in SENSOR_TYPES.values():
        assert st.angle_fields == tuple(f in angular for f in st.fields), st.name


# --- calibration corrections -------------------------------------------------------------------

#: Calibration keys of every type, non-zero (the calibration scenario's errors and more).
CALIBRATION_PARAMS = {
    "encoder": {"scale_error": 0.03},
    "doppler": {"scale_error": -0.02},
    "steering": {"bias_deg": 1.5, "scale_error": -0.05, "cubic_per_rad2": -1.0},
    "gyro": {"bias_degps": 0.5},
    "compass": {"bias_deg": 4.0, "deviation_deg": (2.0, -1.5, 1.0, 0.8)},
    "ahrs": {"bias_deg": (0.3, -0.2, 1.0), "yaw_deviation_deg": (1.2, 0.4)},
    "gps": {"bias_m": (0.5, -1.0, 2.0)},
    "survey": {"bias_m": (0.01, 0.02, -0.03)},
}


def error_model(type_name, truth, calibration):
    """The simulator's ``z = (1 + k) truth + b + c3 truth^3 + dev(psi)`` of the keys (SI, rad)."""
    from kalnav_cli.models.correction import deviation

    c = {key: np.radians(v) if key.endswith("_deg") or key.endswith("_degps") else np.asarray(v, float)
         for key, v in calibration.items()}
    z = truth * (1.0 + c.get("scale_error", 0.0))
    z = z + c.get("bias_deg", c.get("bias_degps", c.get("bias_m", 0.0))) + c.get("cubic_per_rad2", 0.0) * truth**3
    for key, column in (("deviation_deg", 0), ("yaw_deviation_deg", 2)):
        if key in c:
            z[:, column] += deviation(truth[:, column], c[key])[0]
    return wrap(z) if any(SENSOR_TYPES[type_name].angle_fields) else z


@pytest.mark.parametrize("type_name", sorted(SENSOR_TYPES))
def test_correct_inverts_the_error_model(type_name):
    rng = np.random.default_rng(3)
    st = SENSOR_TYPES[type_name]
    scale = {"steering": 0.4, "gyro": 0.5}.get(type_name, math.pi if any(st.angle_fields) else 20.0)
    truth = np.full((400, 3), np.nan)
    truth[:, : st.dim] = rng.uniform(-scale, scale, (400, st.dim))
    params = sensor_parameters(type_name, {**EXAMPLE_PARAMS[type_name], **CALIBRATION_PARAMS[type_name]}, WHEELBASE_M)
    corrected = MODEL_MODULES[type_name].correct(error_model(type_name, truth, CALIBRATION_PARAMS[type_name]), params)
    error = corrected - truth
    error[:, st.angle_fields + (False,) * (3 - st.dim)] = wrap(error[:, st.angle_fields + (False,) * (3 - st.dim)])
    assert np.abs(error[:, : st.dim]).max() < 1e-12
    assert np.isnan(corrected[:, st.dim:]).all()


@pytest.mark.parametrize("type_name", sorted(SENSOR_TYPES))
def test_default_corrections_return_the_readings_bit_for_bit(type_name):
    from kalnav_cli.config import load_config

    sensor = load_config().sensors[type_name]
    params = sensor_parameters(type_name, sensor.params, WHEELBASE_M)
    z = np.random.default_rng(4).uniform(-3.0, 3.0, (200, 3))
    z[:, SENSOR_TYPES[type_name].dim:] = np.nan
    np.testing.assert_array_equal(MODEL_MODULES[type_name].correct(z, params), z)


def test_steering_correction_refuses_a_cubic_without_an_inverse():
    params = sensor_parameters("steering", {**EXAMPLE_PARAMS["steering"], "cubic_per_rad2": -3.0}, WHEELBASE_M)
    with pytest.raises(ModelError, match="steering: the correction does not converge at the reading 0.6"):
        steering.correct(np.array([[0.6, np.nan, np.nan]]), params)
    # the readings as the filter sees them: converted (hand wheel / ratio 15), then corrected,
    # a failure naming the configured sensor
    hand_wheel = np.array([[9.0, np.nan, np.nan]])  # road wheel 0.6 rad
    with pytest.raises(ModelError, match=r"^sensors\.front: steering: the correction does not converge at the reading 0.6"):
        filter_readings("steering", "front", hand_wheel, params)
    plain = sensor_parameters("steering", EXAMPLE_PARAMS["steering"], WHEELBASE_M)
    np.testing.assert_array_equal(filter_readings("steering", "front", hand_wheel, plain),
                                  steering.convert(hand_wheel, plain))
    assert filter_readings("steering", "front", hand_wheel, plain)[0, 0] == pytest.approx(0.6, rel=1e-15)


@pytest.mark.parametrize("type_name", ["encoder", "doppler"])
def test_a_speed_sensor_off_the_centreline_reads_v_plus_wz_times_its_lateral_offset(type_name):
    """A rigid body without side slip: a wheel at body x = l moves at (v + wz l) along body y; a
    left wheel (l < 0) reads low in a left turn (wz > 0)."""
    x = np.zeros(N_STATES)
    x[V], x[WZ] = 10.0, 0.5
    params = sensor_parameters(type_name, EXAMPLE_PARAMS[type_name], WHEELBASE_M)
    offset = EXAMPLE_PARAMS[type_name]["lateral_offset_m"]
    H = np.empty(N_STATES)
    assert measure(SENSOR_TYPES[type_name].code, 0, x, params, H) == pytest.approx(10.0 + 0.5 * offset, rel=1e-15)
    assert (H[V], H[WZ]) == (1.0, offset) and np.count_nonzero(H) == 2
    centred = sensor_parameters(type_name, {**EXAMPLE_PARAMS[type_name], "lateral_offset_m": 0.0}, WHEELBASE_M)
    assert measure(SENSOR_TYPES[type_name].code, 0, x, centred, H) == 10.0 and H[WZ] == 0.0
