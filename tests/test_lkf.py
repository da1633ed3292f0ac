"""Linearised (LKF) and extended (EKF) mode (seed 4.1, 4.2, 17) and the seed's uncoupled
covariance transition of 6.3.3 (SPEC 3.4 / E2)."""

import math
import os
import subprocess
import sys

import numpy as np
import pytest
from numdiff import central_jacobian
from scipy.stats import chi2
from test_core_kinematics import random_states
from test_engine import sensor_table

from kalnav_cli.config import load_config
from kalnav_cli.core.ekf import predict_with, predict_work
from kalnav_cli.core.kinematics import (
    F_NONZEROS,
    TRANSITION_JACOBIAN,
    TRANSITION_SEED,
    drop_coupling_partials,
    state_derivative,
    system_jacobian,
)
from kalnav_cli.core.linearised import (
    linearised_prediction,
    linearised_work,
    predict_linearised,
    reference_at,
)
from kalnav_cli.core.state import (
    IS_ANGLE,
    N_STATES,
    PITCH,
    ROLL,
    UPPER_TRIANGLE,
    WZ,
    YAW,
    V,
    X,
    Y,
    Z,
)
from kalnav_cli.errors import KalnavError, LogFormatError
from kalnav_cli.io.writers import read_table, write_table
from kalnav_cli.models.dispatch import measure
from kalnav_cli.pipeline import prepare_replay, replay, write_outputs
from kalnav_cli.plots.ellipse import ellipse_axes
from kalnav_cli.replay.engine import ledger_rows, run_filter
from kalnav_cli.sim import simulate
from kalnav_cli.summary import summary_markdown
from kalnav_cli.truth import covariance_matrices, nees, state_errors

#: The ten coupling partials of I + F dt that the seed's A(x) lacks (SPEC 3.4).
DROPPED = {(X, PITCH), (X, YAW), (Y, PITCH), (Y, YAW), (Z, PITCH), (PITCH, ROLL), (ROLL, PITCH), (ROLL, ROLL),
           (YAW, PITCH), (YAW, ROLL)}


# --- core -----------------------------------------------------------------------------------

def test_seed_transition_is_the_euler_state_propagator_without_the_ten_partials():
    """A(x) x = x + f(x) dt (SPEC 3.4), and A differs from I + F dt in the ten partials only."""
    dt = 0.1
    for x in random_states(8, seed=3):
        F = np.zeros((8, 8))
        system_jacobian(x, F)
        F_seed = F.copy()
        drop_coupling_partials(F_seed)
        A = np.eye(8) + F_seed * dt
        np.testing.assert_allclose(A @ x, x + state_derivative(x) * dt, rtol=1e-12, atol=1e-12)
        differs = set(zip(*np.nonzero(F_seed != F), strict=True))
        assert differs == {ij for ij in DROPPED if F[ij] != 0.0}
        assert set(F_NONZEROS) - DROPPED == {(X, V), (Y, V), (Z, V), (PITCH, WZ), (ROLL, WZ), (YAW, WZ)}


def test_seed_transition_gives_no_cross_track_growth_from_heading():
    """SPEC 3.4's check: 100 m north with 5 deg of heading sigma gives 8.73 m across with
    I + F dt and none with the seed's A(x); the states move identically."""
    sigmas = {}
    for transition in (TRANSITION_JACOBIAN, TRANSITION_SEED):
        x = np.array([0, 0, 0, 10.0, 0, 0, 0, 0])
        P = np.zeros((8, 8))
        P[YAW, YAW] = math.radians(5) ** 2
        work = predict_work()
        for _ in range(1000):
            predict_with(x, P, 0.01, np.zeros(8), work, transition)
        sigmas[transition] = (math.sqrt(P[X, X]), x.copy())
    assert sigmas[TRANSITION_JACOBIAN][0] == pytest.approx(8.73, abs=0.02)
    assert sigmas[TRANSITION_SEED][0] == 0.0
    np.testing.assert_array_equal(sigmas[TRANSITION_JACOBIAN][1], sigmas[TRANSITION_SEED][1])


def test_reference_is_interpolated_linearly_with_angles_on_the_circle():
    ref_t = np.array([0.0, 1.0, 3.0])
    ref_x = np.zeros((3, 8))
    ref_x[:, X] = [0.0, 10.0, 30.0]
    ref_x[:, YAW] = [3.0, -3.0, -2.0]  # crosses +-pi between the first two rows
    out = np.empty(8)
    reference_at(0.5, ref_t, ref_x, out)
    assert out[X] == pytest.approx(5.0)
    assert abs(out[YAW]) == pytest.approx(math.pi, abs=1e-12)  # not 0, the mean of 3 and -3
    reference_at(2.0, ref_t, ref_x, out)
    assert out[X] == pytest.approx(20.0) and out[YAW] == pytest.approx(-2.5)
    reference_at(3.0, ref_t, ref_x, out)
    np.testing.assert_array_equal(out, ref_x[2])


def _straight_reference(t, v=10.0, yaw=0.4):
    """A track that obeys the model exactly: constant speed and heading, level."""
    x = np.zeros((t.size, 8))
    x[:, X] = -v * math.sin(yaw) * t
    x[:, Y] = v * math.cos(yaw) * t
    x[:, V] = v
    x[:, YAW] = yaw
    return x


def test_linearised_step_moves_the_deviation_with_phi_at_the_reference():
    """Central differences: the step x -> predict_linearised(x) has Jacobian I + F(x_ref) dt
    (for either transition), and at dx = 0 it follows the reference."""
    ref_t = np.arange(0.0, 2.0, 0.1)
    ref_x = _straight_reference(ref_t)
    ref_x[:, PITCH], ref_x[:, ROLL], ref_x[:, WZ] = 0.05, -0.03, 0.1  # every partial non-zero
    t, dt = 0.35, 0.1
    x_ref = np.empty(8)
    reference_at(t, ref_t, ref_x, x_ref)
    for transition in (TRANSITION_JACOBIAN, TRANSITION_SEED):
        def step(x, transition=transition):
            x = np.array(x, dtype=float)
            predict_linearised(x, np.eye(8), t, dt, np.zeros(8), predict_work(), transition, ref_t, ref_x,
                               linearised_work())
            return x
        F = np.zeros((8, 8))
        system_jacobian(x_ref, F)
        if transition == TRANSITION_SEED:
            drop_coupling_partials(F)
        J = central_jacobian(step, x_ref + 0.01, step=1e-5, angle_output=IS_ANGLE)
        np.testing.assert_allclose(J, np.eye(8) + F * dt, atol=1e-8)
        expected = np.empty(8)
        reference_at(t + dt, ref_t, ref_x, expected)
        np.testing.assert_allclose(step(x_ref), expected, atol=1e-12)


@pytest.mark.parametrize("type_name,params,component", [
    ("gps", {"sigma_m": (1.5, 1.5, 3.0), "lever_arm_body_m": (0.3, 1.0, 1.5)}, 0),
    ("gps", {"sigma_m": (1.5, 1.5, 3.0), "lever_arm_body_m": (0.3, 1.0, 1.5)}, 2),
    ("compass", {"sigma_deg": 2.0, "convention": "yaw_rad", "declination_deg": 0.0}, 0),
    ("steering", {"sigma_deg": 0.5, "steering_ratio": 1.0, "min_speed_mps": 0.3}, 0),
    ("doppler", {"sigma_min_mps": 0.05, "scale_factor": 0.02, "zupt_speed_mps": 0.2, "slant_deg": 30.0}, 0),
])
def test_linearised_prediction_is_h_at_the_reference_plus_h_times_the_deviation(type_name, params, component):
    """Central differences: d/dx [h(x_ref) + H(x_ref) dx] = H(x_ref); equal to h at x_ref."""
    code, _, sensor_params, angle, _ = sensor_table([(type_name, params, None)])
    x_ref = np.array([3.0, -2.0, 1.0, 8.0, 0.05, -0.02, math.pi - 0.01, 0.2])
    H = np.zeros(8)
    h_ref = measure(code[0], component, x_ref, sensor_params[0], H)

    def predicted(x):
        return np.array([linearised_prediction(h_ref, H, x, x_ref, angle[0, component])])

    assert predicted(x_ref)[0] == pytest.approx(h_ref)  # (angles here are inside [-pi, pi))
    J = central_jacobian(predicted, x_ref + np.array([0.2, -0.1, 0.1, 0.3, 0.01, 0.01, 0.02, 0.01]), step=1e-6,
                         angle_output=[bool(angle[0, component])])
    np.testing.assert_allclose(J[0], H, atol=1e-7)


# --- the loop -------------------------------------------------------------------------------

def _straight_events(seed=2, duration_s=30.0):
    """A constant-speed straight drive (10 m/s, yaw 0.4 rad): encoder 20 Hz, compass 5 Hz,
    GPS 1 Hz without lever arm, seeded noise; events in time order."""
    rng = np.random.default_rng(seed)
    specs = [("encoder", {"sigma_min_mps": 0.05, "scale_factor": 0.0}, None),
             ("compass", {"sigma_deg": 2.0, "convention": "yaw_rad", "declination_deg": 0.0}, None),
             ("gps", {"sigma_m": (1.0, 1.0, 1.0), "lever_arm_body_m": (0, 0, 0)}, None)]
    streams = [(0, np.arange(0.0, duration_s, 0.05), 0.05), (1, np.arange(0.02, duration_s, 0.2), math.radians(2.0)),
               (2, np.arange(0.5, duration_s, 1.0), 1.0)]
    t = np.concatenate([times for _, times, _ in streams])
    s = np.concatenate([np.full(times.size, i) for i, times, _ in streams])
    sigma = np.full((t.size, 3), np.nan)
    z = np.full((t.size, 3), np.nan)
    truth = _straight_reference(t)
    for i, _, sig in streams:
        rows = s == i
        field = {0: [V], 1: [YAW], 2: [X, Y, Z]}[i]
        z[rows, :len(field)] = truth[np.ix_(rows, field)] + sig * rng.standard_normal((rows.sum(), len(field)))
        sigma[rows, :len(field)] = sig
    order = np.lexsort((s, t))
    return (t[order], s[order], z[order], sigma[order]), sensor_table(specs)


def _run_straight(reference=None, transition=TRANSITION_JACOBIAN):
    (t, s, z, sigma), (code, dim, params, angle, gate) = _straight_events()
    x0 = np.array([2.0, -1.5, 0.0, 9.7, 0.0, 0.0, 0.42, 0.0])  # off the truth by about 1 sigma
    P0 = np.diag([4.0, 4.0, 1.0, 0.25, 1e-4, 1e-4, 1e-3, 1e-4])
    q = np.array([1e-3, 1e-3, 1e-4, 1e-2, 1e-6, 1e-6, 1e-5, 1e-5])
    return run_filter(t, s, z, sigma, np.zeros(t.size, dtype=np.int64), code, dim, params, angle, gate, x0, P0,
                      0.1, 0.1, q, ledger_rows(z, s, dim), transition=transition, reference=reference)


def test_lkf_equals_ekf_on_a_straight_drive_about_an_exact_reference():
    """About a reference that obeys the model (the true constant-speed line), the LKF differs
    from the EKF only by the second-order terms the EKF's relinearisation keeps. The estimate
    starts about 1 sigma off (2 m, 0.3 m/s, 0.02 rad): F and H about the reference differ from
    those about the estimate by that much (3% in V at first, then about the yaw sigma), so the
    sigmas differ by under 1% (measured 0.5%), and the model's curvature in yaw,
    V |d_yaw|^2 / 2 ~ 2e-3 m/s, moves the states by millimetres (measured 4 mm, 3.5e-5 rad).
    """
    ekf = _run_straight()
    ref_t = np.arange(0.0, 30.0 + 1e-9, 0.1)
    lkf = _run_straight(reference=(ref_t, _straight_reference(ref_t)))
    states = ekf["state_x"], lkf["state_x"]
    assert np.abs(states[0][:, :3] - states[1][:, :3]).max() < 0.02
    assert np.abs(states[0][:, V] - states[1][:, V]).max() < 1e-3
    assert np.abs(states[0][:, YAW] - states[1][:, YAW]).max() < 1e-4
    diagonal = [UPPER_TRIANGLE.index((i, i)) for i in range(N_STATES)]
    np.testing.assert_allclose(np.sqrt(lkf["state_P"][:, diagonal]), np.sqrt(ekf["state_P"][:, diagonal]), rtol=1e-2)
    np.testing.assert_allclose(lkf["ledger_innovation"], ekf["ledger_innovation"], atol=0.01)
    # and the LKF is not simply the EKF: the predicted measurements are taken about the reference
    assert np.abs(states[0] - states[1]).max() > 1e-6


def test_run_filter_checks_the_reference():
    with pytest.raises(ValueError, match=r"reference: expected times \(m,\) and states \(m, 8\) with m >= 2"):
        _run_straight(reference=(np.array([0.0]), np.zeros((1, 8))))
    with pytest.raises(ValueError, match="reference: times must increase strictly"):
        _run_straight(reference=(np.array([0.0, 0.0, 40.0]), np.zeros((3, 8))))


def test_a_read_only_reference_reaches_the_loop_as_writable_arrays():
    """A reference read zero-copy from a table is read-only; the loop gets a copy of its own,
    so that it runs with the loop's one compiled signature instead of compiling another."""
    from kalnav_cli.replay.engine import _reference_arrays

    t, x = np.array([0.0, 1.0, 2.0]), np.zeros((3, 8))
    t.flags.writeable = x.flags.writeable = False
    ref_t, ref_x = _reference_arrays((t, x))
    assert ref_t.flags.writeable and ref_x.flags.writeable and ref_x.flags.c_contiguous
    np.testing.assert_array_equal(ref_t, t)


# --- the pipeline ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def short_drives(tmp_path_factory):
    """The first 60 s of three clean drives (seeds 0-2), written as logs, with their truth."""
    folder = tmp_path_factory.mktemp("lkf")
    drives = []
    for seed in range(3):
        sim = simulate("clean", seed)
        keep = sim.log["t"] <= 60.0
        path = folder / f"clean_{seed}.parquet"
        write_table(path, {k: np.asarray(v)[keep] for k, v in sim.log.items()}, "parquet")
        drives.append((path, sim.truth))
    return folder, drives


def test_default_run_is_the_ekf_and_records_no_filter_mode(short_drives):
    path = short_drives[1][0][0]
    prepared = prepare_replay([path], load_config())
    assert prepared.loop_arguments[-3:] == (TRANSITION_JACOBIAN, None, None)
    assert prepared.linearisation is None
    seeded = prepare_replay([path], load_config(None, ["filter.covariance_transition=seed-6.3.3"]))
    assert seeded.loop_arguments[-3:] == (TRANSITION_SEED, None, None)
    assert seeded.linearisation == {"mode": "ekf", "covariance_transition": "seed-6.3.3"}


def test_dead_reckoned_lkf_stays_consistent(short_drives):
    """Over three seeded 60 s drives the LKF about the dead-reckoned track has its mean NEES
    inside the 95% band of a 3-run Monte Carlo, as the EKF does, and GPS's mean NIS too.

    Not in band (and not asserted): the speed sensors' NIS is about half the EKF's (encoder
    0.4 against 0.9). The dead-reckoned reference is an EKF pass that used the same encoder
    readings, and the loop interpolates it between output rows, so the reference at a reading's
    time already carries part of that reading: the LKF's speed innovations are too small."""
    _, drives = short_drives
    runs = {"ekf": [], "lkf": []}
    for path, truth in drives:
        for mode in runs:
            result = replay([path], overrides=[f"filter.mode={mode}"])
            errors = state_errors(result.tables["states"], truth)
            runs[mode].append((result, nees(errors, covariance_matrices(result.tables["covariance"])).mean()))
    lo, hi = chi2.ppf([0.025, 0.975], 3 * 8) / 3
    for mode, results in runs.items():
        mean_nees = np.mean([value for _, value in results])
        assert lo <= mean_nees <= hi, f"{mode}: mean NEES {mean_nees:.2f} outside {lo:.2f} to {hi:.2f}"
    gps_lo, gps_hi = chi2.ppf([0.025, 0.975], 3 * 3) / 3
    gps_nis = np.mean([result.summary["sensors"]["gps"]["mean_nis"] for result, _ in runs["lkf"]])
    assert gps_lo <= gps_nis <= gps_hi
    note = runs["lkf"][0][0].summary["filter_mode"]
    assert note["mode"] == "lkf" and note["reference"] == "dead-reckoned"
    assert "position fixes (gps, survey) withheld" in note["reference_source"]
    assert note["reference_span_s"] == [0.0, 60.0]
    assert runs["lkf"][0][0].manifest["filter_mode"] == note


def test_reference_run_folder_is_read_and_must_cover_the_log(short_drives, tmp_path):
    folder, drives = short_drives
    path = drives[0][0]
    ekf = replay([path])
    write_outputs(ekf, tmp_path / "ekf")
    lkf = replay([path], overrides=["filter.mode=lkf", f"filter.reference={tmp_path / 'ekf'}"])
    note = lkf.summary["filter_mode"]
    assert note["reference_rows"] == ekf.tables["states"]["t"].size
    assert len(note["reference_states_sha256"]) == 64
    markdown = summary_markdown(lkf.summary)
    assert "## Filter mode: lkf\n\n- covariance transition: jacobian\n" in markdown
    assert (f"- reference: the states table {tmp_path / 'ekf' / 'states.parquet'} of a previous run "
            f"({note['reference_rows']} rows, 0.000 to 60.000 s)") in markdown
    assert "## Filter mode" not in summary_markdown(ekf.summary)
    # the states table reports x = x_ref + dx: close to the EKF whose track is the reference
    assert np.abs(lkf.tables["states"]["x"] - ekf.tables["states"]["x"]).max() < 1.0
    # a reference that ends 30 s before the log does not cover it
    short = folder / "short.parquet"
    sim = simulate("clean", 0)
    keep = sim.log["t"] <= 30.0
    write_table(short, {k: np.asarray(v)[keep] for k, v in sim.log.items()}, "parquet")
    write_outputs(replay([short]), tmp_path / "short")
    with pytest.raises(KalnavError, match=(rf"filter.reference: {tmp_path / 'short'}: the reference covers t = 0.000 "
                                           r"to 30.000 s, but the log's events span t = 0.000 to 60.000 s")):
        prepare_replay([path], load_config(None, ["filter.mode=lkf", f"filter.reference={tmp_path / 'short'}"]))
    with pytest.raises(LogFormatError, match=rf"filter.reference: {tmp_path / 'none'}: no such run folder"):
        prepare_replay([path], load_config(None, ["filter.mode=lkf", f"filter.reference={tmp_path / 'none'}"]))


def final_ellipse(states, covariance):
    """1-sigma semi-axes (m) of the final position error ellipse and its major axis' angle to
    the direction of travel (deg, in [-90, 90))."""
    C = np.array([[covariance["P_x_x"][-1], covariance["P_x_y"][-1]],
                  [covariance["P_x_y"][-1], covariance["P_y_y"][-1]]])
    major, minor, angle = ellipse_axes(C, chi2.cdf(1.0, 2))
    travel = states["yaw"][-1] + math.pi / 2  # forward (body y) in the nav frame, from east
    return major, minor, math.degrees(math.remainder(angle - travel, math.pi))


def test_heading_uncertainty_grows_across_the_track_with_jacobian_and_along_it_with_seed(tmp_path):
    """The report's finding (seed 17): in EKF mode (Phi = I + F dt) the position ellipse's
    major axis grows across the direction of travel; with the seed's A(x) along it."""
    path = tmp_path / "poor_heading.parquet"
    write_table(path, simulate("poor_heading", 1).log, "parquet")
    found = {}
    for transition in ("jacobian", "seed-6.3.3"):
        result = replay([path], overrides=["sensors.compass.sigma_deg=20", "filter.init=relative",
                                           f"filter.covariance_transition={transition}"])
        found[transition] = final_ellipse(result.tables["states"], result.tables["covariance"])
    major, minor, angle = found["jacobian"]
    assert abs(angle) > 80.0 and major > 5.0 * minor and major > 5.0
    major, minor, angle = found["seed-6.3.3"]
    assert abs(angle) < 10.0 and major > 2.0 * minor and major < 1.0


def test_compiled_and_uncompiled_lkf_runs_agree(tmp_path):
    """The linearised loop (its steps compiled on their own, jit_cold) equals the same source run
    as plain Python (NUMBA_DISABLE_JIT=1), as tests/test_compiled.py checks for the EKF."""
    sim = simulate("clean", 5)
    keep = sim.log["t"] <= 20.0
    log = tmp_path / "log.parquet"
    write_table(log, {k: np.asarray(v)[keep] for k, v in sim.log.items()}, "parquet")
    overrides = ["filter.mode=lkf", "filter.covariance_transition=seed-6.3.3"]
    script = ("import sys\nfrom kalnav_cli.pipeline import replay, write_outputs\n"
              f"write_outputs(replay([sys.argv[1]], overrides={overrides!r}), sys.argv[2])\n")
    write_outputs(replay([log], overrides=overrides), tmp_path / "compiled")
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    subprocess.run([sys.executable, "-c", script, str(log), str(tmp_path / "python")], env=env, check=True)
    for table in ("states", "covariance", "residuals"):
        a = read_table(tmp_path / "compiled" / f"{table}.parquet")
        b = read_table(tmp_path / "python" / f"{table}.parquet")
        for column in a.columns:
            if a[column].dtype.kind == "f":
                np.testing.assert_allclose(a[column], b[column], rtol=1e-10, atol=1e-12, err_msg=f"{table}.{column}")
            else:
                assert (a[column] == b[column]).all(), f"{table}.{column}"
