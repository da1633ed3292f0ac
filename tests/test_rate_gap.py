"""The yaw rate's gap rule (``process_noise.rate_gap_s``, ``rate_gap_alpha_degps2``): a span
predicted more than rate_gap_s after the last reading applied of a sensor measuring wz gets the
yaw-acceleration noise of the real bound instead of the tuned one."""

import math

import numpy as np
import pytest

from kalnav_cli.config import load_config
from kalnav_cli.core.process_noise import body_noise_density, yaw_acceleration_density
from kalnav_cli.core.state import N_STATES, WZ
from kalnav_cli.pipeline import prepare_replay, rate_gap_density
from kalnav_cli.replay import records
from kalnav_cli.replay.engine import ledger_rows, run_filter
from kalnav_cli.replay.policy import RATE_GAP_Q_WZ, RATE_GAP_S, loop_options, sensor_policy
from test_engine import sensor_table

GYRO = ("gyro", {"sigma_degps": 0.5}, None)
ENCODER = ("encoder", {"sigma_min_mps": 0.05, "scale_factor": 0.0}, None)
Q_WZ = 1e-4          # the tuned yaw-acceleration density (rad^2/s^3)
Q_GAP_WZ = 0.02      # the gap's (rad^2/s^3)
GAP_S = 0.25
P0_WZ = 1e-3


def replay_with_a_gap(rate_gap_s):
    """Gyro and encoder readings every 0.1 s from 0 to 3 s; the gyro's from 1.1 to 2.4 s are
    ledgered low_quality (the encoder's are applied). Returns the run and the readings."""
    t = np.round(np.arange(0.0, 3.05, 0.1), 10)
    events = [(ti, s) for ti in t for s in (0, 1)]  # encoder (0) before gyro (1) at each time
    n = len(events)
    event_t = np.array([e[0] for e in events])
    event_sensor = np.array([e[1] for e in events])
    z = np.full((n, 3), np.nan)
    sigma = np.full((n, 3), np.nan)
    z[:, 0] = np.where(event_sensor == 0, 5.0, 0.1)
    sigma[:, 0] = np.where(event_sensor == 0, 0.05, math.radians(0.5))
    skip = np.where((event_sensor == 1) & (event_t > 1.05) & (event_t < 2.45), records.LOW_QUALITY, 0)
    code, dim, params, angle, gate = sensor_table([ENCODER, GYRO])
    q = np.zeros(N_STATES)
    q[WZ] = Q_WZ
    P0 = np.eye(N_STATES) * 0.01
    P0[WZ, WZ] = P0_WZ
    measured, zupt_speed, withheld = sensor_policy(["encoder", "gyro"], [np.nan, np.nan])
    out = run_filter(event_t, event_sensor, z, sigma, skip.astype(np.int64), code, dim, params, angle, gate,
                     np.zeros(N_STATES), P0, 0.1, 0.1, q, ledger_rows(z, event_sensor, dim),
                     sensor_measured=measured, sensor_zupt_speed=zupt_speed, sensor_zupt_withheld=withheld,
                     options=loop_options(rate_gap_s=rate_gap_s, rate_gap_q_wz=Q_GAP_WZ))
    return out, event_t, event_sensor, sigma[:, 0], skip


def expected_wz_variances(rate_gap_s, event_t, event_sensor, r, skip):
    """P[wz, wz] before each gyro reading, by the scalar recursion the filter must follow (wz's
    row of Phi is the identity, and neither the encoder nor the other states couple into it):
    ``P += q dt`` over each span, q = Q_GAP_WZ when the span ends more than rate_gap_s after the
    last gyro reading applied; ``P <- P r^2 / (P + r^2)`` at each gyro reading applied."""
    p, t_prev, t_wz, prior = P0_WZ, event_t[0], event_t[0], []
    for t_e, s, r_e, sk in zip(event_t, event_sensor, r, skip):
        in_gap = rate_gap_s > 0 and t_e - t_wz > rate_gap_s
        p += (Q_GAP_WZ if in_gap else Q_WZ) * (t_e - t_prev)
        t_prev = t_e
        if s == 1:
            prior.append(p)
            if sk == 0:
                p = p * r_e**2 / (p + r_e**2)
                t_wz = t_e
    return np.array(prior)


@pytest.mark.parametrize("rate_gap_s", [0.0, GAP_S])
def test_the_rate_variance_follows_the_gap_rule_exactly(rate_gap_s):
    out, event_t, event_sensor, r, skip = replay_with_a_gap(rate_gap_s)
    event = out["ledger_event"]
    applied = (event_sensor[event] == 1) & (out["ledger_reason"] == records.ACCEPTED)
    # each gyro reading applied: innovation sigma^2 = P[wz, wz] + r^2 (the encoder applied through
    # the gap does not end it: it does not measure wz)
    expected = expected_wz_variances(rate_gap_s, event_t, event_sensor, r, skip)[skip[event_sensor == 1] == 0]
    np.testing.assert_allclose(out["ledger_innovation_sigma"][applied] ** 2 - r[event[applied]] ** 2, expected,
                               rtol=1e-9)
    # the known answer across the gap: from the update at 1.0 s to the reading at 2.5 s, the spans
    # ending at 1.1 and 1.2 s have the tuned density, the 13 ending at 1.3 to 2.5 s the gap's
    r2 = math.radians(0.5) ** 2
    s_before, s_after = (out["ledger_innovation_sigma"][applied & np.isclose(event_t[event], t_s)][0] ** 2
                         for t_s in (1.0, 2.5))
    p_updated = (s_before - r2) * r2 / s_before
    want = 0.2 * Q_WZ + 1.3 * Q_GAP_WZ if rate_gap_s > 0 else 1.5 * Q_WZ
    assert s_after - r2 - p_updated == pytest.approx(want, rel=1e-9)


def test_the_config_keys_reach_the_loop(tmp_path):
    config = tmp_path / "c.toml"
    config.write_text("[process_noise]\nsigma_step_s = 0.1\nrate_gap_s = 0.3\nrate_gap_alpha_degps2 = 40.0\n\n"
                      "[sensors.gyro]\ntype = \"gyro\"\n")
    loaded = load_config(config)
    # q = (alpha T)^2 / T, the density body_noise_density gives wz for alpha = w_z omega_max / tau
    assert rate_gap_density(loaded) == pytest.approx(math.radians(40.0) ** 2 * 0.1, rel=1e-12)
    assert yaw_acceleration_density(math.radians(40.0), 0.1) == pytest.approx(
        body_noise_density(1.0, (0, 0, 0), math.radians(40.0), (0, 0, 1.0), 1.0, 0.1)[WZ], rel=1e-12)
    log = tmp_path / "log.csv"
    log.write_text("t,sensor,field,value\n0.0,gyro,wz,0.0\n0.1,gyro,wz,0.0\n")
    options = prepare_replay([log], loaded).loop_arguments[-5]
    assert (options[RATE_GAP_S], options[RATE_GAP_Q_WZ]) == (0.3, pytest.approx(rate_gap_density(loaded)))
    assert load_config(None).process_noise.rate_gap_s == 0.0  # off unless configured
