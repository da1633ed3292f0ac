"""kalnav evaluate (kalnav_cli.evaluate): a run's track scored against a reference trajectory."""

import json
import math
import shutil

import numpy as np
import pytest
from click.testing import CliRunner

from kalnav_cli.cli.main import cli
from kalnav_cli.errors import KalnavError
from kalnav_cli.evaluate import evaluate, markdown
from kalnav_cli.io import read_table
from kalnav_cli.io.writers import write_table
from kalnav_cli.pipeline import replay, write_outputs
from kalnav_cli.sim import simulate

#: Seconds of the clean drive replayed (the truth, 180 s, reaches past the track).
CUT_S = 90.0


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    """The first 90 s of the clean drive (seed 0) replayed into a run folder, and its whole truth."""
    folder = tmp_path_factory.mktemp("evaluate")
    sim = simulate("clean", 0)
    keep = sim.log["t"] <= CUT_S
    write_table(folder / "log.parquet", {k: np.asarray(v)[keep] for k, v in sim.log.items()}, "parquet")
    write_table(folder / "truth.parquet", sim.truth, "parquet")
    write_outputs(replay([folder / "log.parquet"]), folder / "run")
    return folder


@pytest.fixture(scope="module")
def track(drive):
    """The run's states and covariance tables as dicts of arrays."""
    tables = {name: read_table(drive / "run" / f"{name}.parquet") for name in ("states", "covariance")}
    return {name: {c: frame[c].to_numpy() for c in frame.columns} for name, frame in tables.items()}


@pytest.fixture(scope="module")
def truth(drive):
    frame = read_table(drive / "truth.parquet")
    return {c: frame[c].to_numpy() for c in frame.columns}


def write_reference(folder, name, columns):
    path = folder / name
    write_table(path, columns, path.suffix.lstrip("."))
    return path


def test_metrics_equal_a_hand_computation_on_the_interpolated_track(drive, track, truth):
    report = evaluate(drive / "run", drive / "truth.parquet")
    states = track["states"]
    inside = truth["t"] <= states["t"][-1]
    t = truth["t"][inside]
    ex = np.interp(t, states["t"], states["x"]) - truth["x"][inside]
    ey = np.interp(t, states["t"], states["y"]) - truth["y"][inside]
    error = np.sqrt(ex ** 2 + ey ** 2)
    h = report["horizontal"]
    assert report["rows"] == {"total": 1801, "invalid": 0, "outside_window": 0, "outside_span": 900, "scored": 901}
    assert h["rms_m"] == pytest.approx(math.sqrt(np.sum(error ** 2) / error.size), rel=1e-12)
    assert h["max_m"] == pytest.approx(error.max(), rel=1e-12) and h["max_t_s"] == t[np.argmax(error)]
    assert h["final_m"] == pytest.approx(error[-1], rel=1e-12) and h["final_t_s"] == CUT_S
    # horizontal chords of the 10 Hz truth: its (3-D) arc length less the hills' share (pitch <= 3 deg)
    chords = np.sum(np.hypot(np.diff(truth["x"][inside]), np.diff(truth["y"][inside])))
    travelled = truth["distance_m"][inside][-1]
    assert h["distance_m"] == pytest.approx(chords, rel=1e-12)
    assert travelled * math.cos(math.radians(3.0)) < h["distance_m"] < travelled and 500.0 < travelled
    assert h["final_percent_of_distance"] == pytest.approx(100.0 * error[-1] / h["distance_m"], rel=1e-12)
    assert report["track_span_s"] == [0.0, CUT_S] and report["scored_span_s"] == [0.0, CUT_S]
    assert report["reference_coordinates"] == "x, y"

    points = report["checkpoints"]["points"]
    assert [p["distance_m"] for p in points] == [100.0, 200.0, 300.0, 400.0, 500.0]
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(truth["x"][inside]), np.diff(truth["y"][inside])))])
    for point in points:
        k = np.flatnonzero(s >= point["distance_m"])[0]
        assert (point["t_s"], point["error_m"]) == (t[k], pytest.approx(error[k], rel=1e-12))
        assert point["percent_of_distance"] == pytest.approx(100.0 * error[k] / point["distance_m"], rel=1e-12)


def offset_reference(track, offset_m):
    """Reference rows midway between the state rows, at the track's interpolated position plus
    ``offset_m`` (x, y)."""
    states = track["states"]
    t = 0.5 * (states["t"][1:] + states["t"][:-1])
    return {"t": t, "x": 0.5 * (states["x"][1:] + states["x"][:-1]) + offset_m[0],
            "y": 0.5 * (states["y"][1:] + states["y"][:-1]) + offset_m[1]}


def test_a_constant_offset_is_reported_as_it_is(drive, track):
    path = write_reference(drive, "offset.csv", offset_reference(track, (-3.0, 4.0)))
    h = evaluate(drive / "run", path)["horizontal"]
    for key in ("rms_m", "max_m", "final_m"):
        assert h[key] == pytest.approx(5.0, abs=1e-9), key
    assert h["final_percent_of_distance"] == pytest.approx(500.0 / h["distance_m"], rel=1e-9)
    far = write_reference(drive, "far.csv", offset_reference(track, (0.0, 1000.0)))
    assert evaluate(drive / "run", far)["horizontal"]["coverage"] == 0.0


def test_coverage_of_the_consistent_filter_is_near_its_probability(drive):
    at_95 = evaluate(drive / "run", drive / "truth.parquet")["horizontal"]
    at_50 = evaluate(drive / "run", drive / "truth.parquet", probability=0.5)["horizontal"]
    assert 0.85 <= at_95["coverage"] <= 0.99
    assert 0.3 <= at_50["coverage"] <= 0.7
    assert at_95["coverage_rows"] == 901
    assert at_95["coverage_d2_limit"] == pytest.approx(-2.0 * math.log(0.05), rel=1e-12)


@pytest.mark.parametrize("scale, expected", [(0.999, 1.0), (1.001, 0.0)])
def test_coverage_counts_the_correlated_ellipse_exactly(drive, track, tmp_path, scale, expected):
    """Errors e = c L u (L the Cholesky factor of P_xy, |u| = 1) have d^2 = c^2: just inside or
    just outside the 95% ellipse when c is a hair below or above sqrt(chi2inv(0.95, 2)). The
    run's P_x_y is replaced by 0.8 sqrt(P_x_x P_y_y), so that the ellipses are tilted."""
    run = tmp_path / "run"
    shutil.copytree(drive / "run", run)
    states, cov = track["states"], dict(track["covariance"])
    cov["P_x_y"] = 0.8 * np.sqrt(cov["P_x_x"] * cov["P_y_y"])
    write_table(run / "covariance.parquet", cov, "parquet")
    P = np.stack([np.stack([cov["P_x_x"], cov["P_x_y"]], -1), np.stack([cov["P_x_y"], cov["P_y_y"]], -1)], -2)
    angle = np.linspace(0.0, 2.0 * np.pi, len(P))
    u = np.column_stack([np.cos(angle), np.sin(angle)])
    e = scale * math.sqrt(-2.0 * math.log(0.05)) * np.einsum("kij,kj->ki", np.linalg.cholesky(P), u)
    path = write_reference(tmp_path, "ellipse.parquet", {"t": states["t"], "x": states["x"] - e[:, 0],
                                                         "y": states["y"] - e[:, 1]})
    h = evaluate(run, path)["horizontal"]
    assert (h["coverage"], h["coverage_rows"]) == (expected, len(P))


def test_invalid_rows_are_skipped_and_counted(drive, truth):
    valid = np.ones(truth["t"].size, bool)
    valid[100:150] = False
    bad = {"t": truth["t"], "x": np.where(valid, truth["x"], np.nan), "y": np.where(valid, truth["y"], truth["y"] + 1e6),
           "valid": valid.astype(np.int64)}
    skipped = evaluate(drive / "run", write_reference(drive, "invalid.csv", bad))
    kept = evaluate(drive / "run", write_reference(drive, "kept.csv", {k: truth[k][valid] for k in ("t", "x", "y")}))
    assert skipped["rows"] == {"total": 1801, "invalid": 50, "outside_window": 0, "outside_span": 900, "scored": 851}
    assert skipped["horizontal"] == kept["horizontal"]
    as_bool = evaluate(drive / "run", write_reference(drive, "bool.parquet", bad | {"valid": valid}))
    assert as_bool["horizontal"] == kept["horizontal"]
    # an invalid row may hold anything, text too
    worded = bad | {"x": np.where(valid, truth["x"].astype(str), "no fix").astype(object)}
    assert evaluate(drive / "run", write_reference(drive, "worded.csv", worded))["horizontal"] == kept["horizontal"]


def test_window_scores_only_its_interval(drive, track, truth):
    report = evaluate(drive / "run", drive / "truth.parquet", window=(40.0, 60.0))
    inside = (truth["t"] >= 40.0) & (truth["t"] <= 60.0)
    t = truth["t"][inside]
    states = track["states"]
    error = np.hypot(np.interp(t, states["t"], states["x"]) - truth["x"][inside],
                     np.interp(t, states["t"], states["y"]) - truth["y"][inside])
    assert report["rows"] == {"total": 1801, "invalid": 0, "outside_window": 1600, "outside_span": 0, "scored": 201}
    assert report["window_s"] == [40.0, 60.0] and report["scored_span_s"] == [40.0, 60.0]
    assert report["horizontal"]["rms_m"] == pytest.approx(np.sqrt(np.mean(error ** 2)), rel=1e-12)
    assert report["horizontal"]["final_t_s"] == 60.0
    past_end = evaluate(drive / "run", drive / "truth.parquet", window=(80.0, 200.0))
    assert past_end["rows"] == {"total": 1801, "invalid": 0, "outside_window": 800, "outside_span": 900, "scored": 101}


@pytest.mark.parametrize("kind", ["enu", "utm"])
def test_a_lat_lon_reference_scores_as_the_metres_one(drive, truth, tmp_path, kind):
    from kalnav_cli.geodesy import frames
    frame = frames.NavFrame.at(kind, -33.9, 151.2, 40.0)  # Sydney: the southern hemisphere
    run = tmp_path / "run"
    shutil.copytree(drive / "run", run)
    manifest = json.loads((run / "manifest.json").read_text())
    (run / "manifest.json").write_text(json.dumps(manifest | {"nav_frame": frame.to_dict()}))
    if kind == "utm":  # the run's track put in the zone's grid, 1 km from the origin
        easting, northing, _ = frame.geodetic_to_nav(-33.9, 151.2, 40.0)
        shift = np.array([easting + 1000.0, northing])
        table = read_table(run / "states.parquet")
        columns = {c: table[c].to_numpy() for c in table.columns}
        columns["x"], columns["y"] = columns["x"] + shift[0], columns["y"] + shift[1]
        write_table(run / "states.parquet", columns, "parquet")
    else:
        shift = np.zeros(2)
    x, y = truth["x"] + shift[0], truth["y"] + shift[1]
    lat, lon, height = frame.nav_to_geodetic(x, y, truth["z"])
    metres = evaluate(run, write_reference(tmp_path, "xy.parquet", {"t": truth["t"], "x": x, "y": y}))
    geodetic = evaluate(run, write_reference(tmp_path, "ll.parquet",
                                             {"t": truth["t"], "lat": lat, "lon": lon, "height": height}))
    flat = evaluate(run, write_reference(tmp_path, "ll2d.parquet", {"t": truth["t"], "lat": lat, "lon": lon}))
    assert geodetic["reference_coordinates"] == "lat, lon"
    for key in ("rms_m", "max_m", "final_m", "distance_m"):
        assert geodetic["horizontal"][key] == pytest.approx(metres["horizontal"][key], abs=1e-6), key
        # without heights: the points at the origin's height, a hair off in ENU
        assert flat["horizontal"][key] == pytest.approx(metres["horizontal"][key], abs=1e-3), key
    assert geodetic["horizontal"]["coverage"] == metres["horizontal"]["coverage"]


def test_a_lat_lon_reference_needs_the_runs_nav_frame(drive, truth):
    path = write_reference(drive, "latlon.csv", {"t": truth["t"], "lat": truth["x"] * 1e-5, "lon": truth["y"] * 1e-5})
    with pytest.raises(KalnavError) as info:
        evaluate(drive / "run", path)
    assert str(info.value) == (f"{path}: reference in lat/lon needs the run's nav_frame, and the run's manifest.json "
                               "has none (its GPS fixes were given in nav-frame metres); give the reference as x, y")


def invoke(*args):
    return CliRunner().invoke(cli, [str(a) for a in args], prog_name="kalnav")


def test_cli_prints_markdown_and_deterministic_json(drive):
    run, reference = drive / "run", drive / "truth.parquet"
    report = evaluate(run, reference, window=(40.0, 60.0), checkpoint_m=50.0)
    shown = invoke("evaluate", run, "--reference", reference, "--window", "40-60", "--checkpoint-m", "50")
    assert shown.exit_code == 0, shown.output
    assert shown.stdout == markdown(report)
    assert shown.stdout.startswith("# kalnav evaluate\n")
    h = report["horizontal"]
    assert f"| RMS | {h['rms_m']:.3f} m |\n" in shown.stdout
    assert f"| max | {h['max_m']:.3f} m at t = {h['max_t_s']:.3f} s |\n" in shown.stdout
    assert "- reference rows: 1801; scored 201, invalid 0, outside the window 1600, outside the track's span 0\n" \
        in shown.stdout
    assert "## Error at distance checkpoints (every 50 m)\n" in shown.stdout
    assert f"| inside the 95% ellipse | {h['coverage']:.3f} (201 rows) |" in shown.stdout

    as_json = invoke("evaluate", run, "--reference", reference, "--window", "40-60", "--checkpoint-m", "50", "--json")
    assert as_json.exit_code == 0, as_json.output
    assert json.loads(as_json.stdout) == report
    assert as_json.stdout == json.dumps(report, indent=2, sort_keys=True) + "\n"
    again = invoke("evaluate", run, "--reference", reference, "--window", "40-60", "--checkpoint-m", "50", "--json")
    assert again.stdout == as_json.stdout


@pytest.mark.parametrize("args, message", [
    (["--window", "60-40"], "kalnav: error: --window '60-40': T1 (40) is before T0 (60)\n"),
    (["--window", "soon"], "kalnav: error: --window 'soon': expected T0-T1 with T0 and T1 in seconds, e.g. 100-220\n"),
    (["--window", "500-600"], "kalnav: error: {reference}: no valid reference row inside the track's span 0 to 90 s "
                              "and the window 500 to 600 s (0 invalid, 1801 outside the window, 0 outside the span)\n"),
])
def test_cli_errors_name_the_option_or_the_file(drive, args, message):
    reference = drive / "truth.parquet"
    result = invoke("evaluate", drive / "run", "--reference", reference, *args)
    assert result.exit_code == 1
    assert result.stderr == message.format(reference=reference)


@pytest.mark.parametrize("columns, message", [
    ({"time": [0.0], "x": [0.0], "y": [0.0]}, "missing column 't'"),
    ({"t": [0.0], "x": [0.0]}, "expected columns x, y (nav-frame metres) or lat, lon (degrees) beside t; found t, x"),
    ({"t": [0.0], "x": [0.0], "y": [0.0], "lat": [0.0], "lon": [0.0]}, "has both x, y and lat, lon columns; keep one pair"),
    ({"t": [0.0, 2.0, 1.0], "x": [0.0] * 3, "y": [0.0] * 3}, "row 3: column 't' does not increase"),
    ({"t": [0.0, 1.0], "x": [0.0, np.nan], "y": [0.0, 0.0]}, "row 2: column 'x': not a finite number (nan)"),
    ({"t": [0.0, 1.0], "x": [0.0, 0.0], "y": [0.0, 0.0], "valid": [1, 2]},
     "row 2: column 'valid': expected true/false or 0/1, got 2"),
    ({"t": [0.0, 1.0], "x": ["a", "b"], "y": [0.0, 0.0]}, "row 1: column 'x': not a number: 'a'"),
    ({"t": [0.0, 1.0, 2.0], "x": [0.0, 1.0, "abc"], "y": [0.0, 0.0, 0.0]}, "row 3: column 'x': not a number: 'abc'"),
    ({"t": [0.0, 1.0], "x": [True, False], "y": [0.0, 0.0]}, "column 'x': expected numbers, got bool values"),
])
def test_bad_references_are_named(drive, columns, message):
    path = write_reference(drive, "bad.csv", {k: np.asarray(v) for k, v in columns.items()})
    with pytest.raises(KalnavError) as info:
        evaluate(drive / "run", path)
    assert str(info.value) == f"{path}: {message}"


def test_checkpoints_so_close_that_they_would_be_too_many_are_refused(drive):
    with pytest.raises(KalnavError, match=r"checkpoint_m \(--checkpoint-m\): 1e-09 m gives .* checkpoints over the .* m "
                                          r"travelled \(at most 100,000\)"):
        evaluate(drive / "run", drive / "truth.parquet", checkpoint_m=1e-9)


def test_a_reference_outside_the_track_and_bad_arguments(drive, truth):
    late = write_reference(drive, "late.csv", {"t": truth["t"] + 1000.0, "x": truth["x"], "y": truth["y"]})
    with pytest.raises(KalnavError, match=r"late.csv: no valid reference row inside the track's span 0 to 90 s \(0 "
                                          r"invalid, 0 outside the window, 1801 outside the span\)$"):
        evaluate(drive / "run", late)
    with pytest.raises(KalnavError, match=r"^probability \(--probability\): expected a value in \(0, 1\), got 1.0$"):
        evaluate(drive / "run", drive / "truth.parquet", probability=1.0)
    with pytest.raises(KalnavError, match=r"^window \(--window\): expected \(t0, t1\) with t0 <= t1, both finite, got \(5, 1\)$"):
        evaluate(drive / "run", drive / "truth.parquet", window=(5, 1))
    with pytest.raises(KalnavError, match="no such reference file"):
        evaluate(drive / "run", drive / "missing.csv")
    with pytest.raises(KalnavError, match=r"^time_offset_s \(--time-offset\): expected a finite offset in s, got nan$"):
        evaluate(drive / "run", drive / "truth.parquet", time_offset_s=math.nan)


def test_a_reference_on_another_clock_is_scored_with_its_time_offset(drive, truth):
    """A reference whose clock reads 0.5 s behind the run's: shifted back by --time-offset it scores as
    the truth does; unshifted, it is 0.5 s of travel off."""
    behind = write_reference(drive, "behind.csv", {"t": truth["t"] - 0.5, "x": truth["x"], "y": truth["y"]})
    exact = evaluate(drive / "run", drive / "truth.parquet")
    shifted = evaluate(drive / "run", behind, time_offset_s=0.5)
    assert shifted["reference_time_offset_s"] == 0.5 and exact["reference_time_offset_s"] == 0.0
    assert shifted["rows"] == exact["rows"]
    for key in ("rms_m", "max_m", "final_m", "distance_m", "coverage"):
        assert shifted["horizontal"][key] == pytest.approx(exact["horizontal"][key], rel=1e-9), key
    unshifted = evaluate(drive / "run", behind)
    speed = np.hypot(np.diff(truth["x"]), np.diff(truth["y"])) / np.diff(truth["t"])
    # half a second of travel (4.5 m at the median 9 m/s) against the track's own 0.46 m
    assert unshifted["horizontal"]["rms_m"] > 0.5 * 0.5 * np.median(speed)
    assert unshifted["horizontal"]["rms_m"] > 5 * exact["horizontal"]["rms_m"]
    result = invoke("evaluate", drive / "run", "--reference", behind, "--time-offset", "0.5")
    assert result.exit_code == 0
    assert "- reference times shifted by +0.5 s onto the run's clock\n" in result.output
    assert f"| RMS | {exact['horizontal']['rms_m']:.3f} m |" in result.output
    assert "shifted" not in invoke("evaluate", drive / "run", "--reference", behind).output
