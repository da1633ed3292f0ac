"""Tests of kalnav_cli.plots and ``kalnav plot``: ellipse geometry, the figure set, notes on
missing sensors, the self-contained report, byte-reproducible files and exit codes."""

import base64
import hashlib
import io
import json
import math
import re
import shutil

import numpy as np
import pytest
from click.testing import CliRunner
from matplotlib.image import imread
from matplotlib.patches import Ellipse
from scipy.stats import chi2

from kalnav_cli.cli.main import cli
from kalnav_cli.core.state import STATE_NAMES, UPPER_TRIANGLE, covariance_column
from kalnav_cli.errors import KalnavError, LogFormatError, OutputError
from kalnav_cli.io.writers import write_table
from kalnav_cli.pipeline import replay, write_outputs
from kalnav_cli.plots import compare_with_truth, ellipse_axes, ellipse_patch, load_run, make_plots, plot_path
from kalnav_cli.plots.artists import break_at_wraps
from kalnav_cli.plots.ellipse import auto_magnification, default_spacing, ellipse_stations, path_distance
from kalnav_cli.plots.ledger import position_fixes, reading_rows
from kalnav_cli.plots.render import figure_bytes, fixed_style, new_figure
from kalnav_cli.plots.report import report_html
from kalnav_cli.plots.signals import steering_rate
from kalnav_cli.sim import simulate

K95 = math.sqrt(chi2.ppf(0.95, 2))

#: Figures of a run with every sample sensor and a truth table, in report order.
FULL_SET = [
    "fig17_2_path", "fig17_3_plane", "fig17_4_height", "fig17_5_yaw_rate", "fig17_6_yaw", "fig17_7_roll",
    "fig17_8_pitch", "fig17_9_speed", "sensor_ahrs", "sensor_compass", "sensor_doppler", "sensor_encoder",
    "sensor_gps", "sensor_gyro", "sensor_steering", "sigmas", "errors", "nees",
]


def invoke(*args):
    return CliRunner().invoke(cli, [str(a) for a in args], prog_name="kalnav")


def rotated(deg, variances):
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    R = np.array([[c, -s], [s, c]])
    return R @ np.diag(variances) @ R.T


# ---------------------------------------------------------------- ellipse geometry


def test_ellipse_of_rotated_covariance_has_the_chi_square_semi_axes_and_orientation():
    cov = rotated(30.0, [9.0, 1.0])
    major, minor, angle = ellipse_axes(cov, 0.95)
    assert major == pytest.approx(3.0 * K95, rel=1e-12) and minor == pytest.approx(1.0 * K95, rel=1e-12)
    assert math.degrees(angle) == pytest.approx(30.0, abs=1e-9)
    patch = ellipse_patch((10.0, -5.0), cov, 0.95)
    assert (patch.width, patch.height) == pytest.approx((6.0 * K95, 2.0 * K95), rel=1e-12)
    assert patch.angle == pytest.approx(30.0, abs=1e-9)
    # the drawn outline (the unit circle through the patch transform) is e^T C^-1 e = chi2.ppf(0.95, 2)
    theta = np.linspace(0.0, 2.0 * math.pi, 37)
    circle = np.column_stack([np.cos(theta), np.sin(theta)])
    outline = patch.get_patch_transform().transform(circle) - [10.0, -5.0]
    levels = np.einsum("ki,ij,kj->k", outline, np.linalg.inv(cov), outline)
    np.testing.assert_allclose(levels, chi2.ppf(0.95, 2), rtol=1e-9)


def test_ellipse_angle_is_folded_into_half_a_turn_and_probability_scales_it():
    major, _, angle = ellipse_axes(rotated(-60.0, [4.0, 1.0]), 0.5)
    assert math.degrees(angle) == pytest.approx(120.0, abs=1e-9)
    assert major == pytest.approx(2.0 * math.sqrt(-2.0 * math.log(0.5)), rel=1e-12)


@pytest.mark.parametrize("length_m", [30.0, 47.0, 100.0, 1000.0, 1400.0, 4821.7, 19400.0, 3.3e6])
def test_default_spacing_gives_30_to_60_ellipses_on_a_round_spacing(length_m):
    spacing = default_spacing(length_m)
    mantissa = spacing / 10.0 ** math.floor(math.log10(spacing))
    assert round(mantissa, 9) in (1.0, 2.0, 2.5, 5.0)
    distance = np.linspace(0.0, length_m, 20001)
    assert 30 <= ellipse_stations(distance, spacing).size <= 60


def straight_run(n=1001, length_m=1000.0, cov=((4.0, 0.0), (0.0, 1.0))):
    x = np.linspace(0.0, length_m, n)
    states = {"x": x, "y": np.zeros(n)}
    covariance = {"P_x_x": np.full(n, cov[0][0]), "P_x_y": np.full(n, cov[0][1]), "P_y_y": np.full(n, cov[1][1])}
    return states, covariance


def test_plot_path_puts_an_ellipse_every_m_metres_to_scale():
    states, covariance = straight_run()
    fig, axes = new_figure(6, 4)
    ax = axes[0, 0]
    assert plot_path(ax, states, covariance, 0.95, every_m=100.0, magnify=1.0) == []
    ellipses = [p for p in ax.patches if isinstance(p, Ellipse)]
    np.testing.assert_allclose([e.center[0] for e in ellipses], np.arange(0.0, 1001.0, 100.0))
    assert {round(e.width, 9) for e in ellipses} == {round(4.0 * K95, 9)}
    assert {round(e.height, 9) for e in ellipses} == {round(2.0 * K95, 9)}
    assert any("to scale" in text for text in ax.get_legend_handles_labels()[1])


def test_plot_path_magnifies_invisible_ellipses_and_says_by_how_much():
    states, covariance = straight_run(cov=((0.01, 0.0), (0.0, 0.01)))
    fig, axes = new_figure(6, 4)
    plot_path(axes[0, 0], states, covariance, 0.95, every_m=100.0)
    factor = auto_magnification(np.array([0.1 * K95]), 100.0)
    assert factor == 100.0  # quarter of 100 m over 0.245 m is 102: the largest 1-2-5 step below
    widths = {round(p.width, 9) for p in axes[0, 0].patches}
    assert widths == {round(2 * 0.1 * K95 * factor, 9)}
    assert any("semi-axes x100" in text for text in axes[0, 0].get_legend_handles_labels()[1])
    assert auto_magnification(np.array([10.0]), 100.0) == 1.0
    # the largest magnified ellipse stays within the spacing
    assert auto_magnification(np.array([0.1, 0.1, 5.0]), 100.0) == 20.0


def test_path_distance_and_too_many_ellipses():
    np.testing.assert_allclose(path_distance(np.array([0.0, 3.0, 3.0]), np.array([0.0, 4.0, 0.0])), [0, 5, 9])
    states, covariance = straight_run(n=5001)
    fig, axes = new_figure(6, 4)
    too_many = r"an ellipse every 0.1 m of the 1000.0 m path gives 5001 ellipses \(at most 2000\)"
    with pytest.raises(KalnavError, match=too_many):
        plot_path(axes[0, 0], states, covariance, every_m=0.1)


# ---------------------------------------------------------------- drawing helpers


def test_yaw_line_is_broken_where_it_wraps():
    t = np.arange(6.0)
    yaw = np.array([170.0, 178.0, -176.0, -170.0, 179.0, 10.0])
    t2, yaw2 = break_at_wraps(t, yaw)
    assert np.flatnonzero(np.isnan(yaw2)).tolist() == [2, 5]
    finite = ~np.isnan(yaw2[:-1]) & ~np.isnan(yaw2[1:])
    assert np.all(np.abs(np.diff(yaw2))[finite] <= 180.0)
    assert np.array_equal(t2[~np.isnan(t2)], t)


def test_steering_rate_uses_the_speed_state_at_the_reading_time():
    states = {"t": np.array([0.0, 10.0]), "v": np.array([0.0, 20.0])}
    rate = steering_rate(np.array([5.0]), np.array([0.1]), states, 2.7)
    assert rate[0] == pytest.approx(10.0 * math.tan(0.1) / 2.7, rel=1e-12)


def ledger_rows():
    """A gps reading with x, y, z; one with x only (y missing); one with x, y gated."""
    return {
        "sensor": np.array(["gps"] * 6, dtype=object),
        "field": np.array(["x", "y", "z", "x", "x", "y"], dtype=object),
        "z": np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]),
        "accepted": np.array([True, True, True, True, False, False]),
        "reason": np.array(["accepted"] * 4 + ["gated"] * 2, dtype=object),
        "file_index": np.zeros(6, dtype=np.int64),
        "source_row": np.array([3, 3, 3, 8, 9, 9]),
        "t": np.array([0.0, 0.0, 0.0, 1.0, 2.0, 2.0]),
    }


def test_fixes_are_paired_by_reading_and_unpaired_ones_counted():
    fixes, n_unpaired = position_fixes(ledger_rows(), "gps")
    assert fixes["x"].tolist() == [1.0, 5.0] and fixes["y"].tolist() == [2.0, 6.0]
    assert fixes["accepted"].tolist() == [True, False] and n_unpaired == 1
    assert reading_rows(ledger_rows(), "gps")["source_row"].tolist() == [3, 8, 9]


def test_truth_comparison_scores_only_the_covered_span():
    n = 5
    states = {"t": np.arange(n, dtype=float)}
    covariance = {"t": states["t"]}
    for name in STATE_NAMES:
        states[name] = np.full(n, 0.5)
        states[f"sigma_{name}"] = np.ones(n)
    for i, j in UPPER_TRIANGLE:
        covariance[covariance_column(i, j)] = np.full(n, 1.0 if i == j else 0.0)
    truth = {"t": np.array([1.0, 3.0]), **{name: np.zeros(2) for name in STATE_NAMES}}
    result = compare_with_truth(states, covariance, truth)
    assert result.t_s.tolist() == [1.0, 2.0, 3.0]
    np.testing.assert_allclose(result.nees, 8 * 0.25)
    assert result.notes == ["truth covers t = 1 to 3 s: 2 of 5 state rows outside it are not scored"]
    assert compare_with_truth(states, covariance, {**truth, "t": np.array([10.0, 11.0])}) is None
    # a row whose P is singular (x known exactly, filter.init = relative) has no NEES, and says so
    covariance[covariance_column(0, 0)][1] = 0.0
    result = compare_with_truth(states, covariance, truth)
    assert np.isnan(result.nees[0]) and result.nees[1:].tolist() == [2.0, 2.0]
    assert result.notes[-1] == ("NEES undefined at 1 of 3 state rows where P is singular (a state known exactly, "
                                "e.g. the start position with filter.init = relative)")


# ---------------------------------------------------------------- whole runs


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    """60 s of the clean scenario: log and truth files."""
    folder = tmp_path_factory.mktemp("drive")
    sim = simulate("clean", 7)
    keep, keep_truth = sim.log["t"] <= 60.0, sim.truth["t"] <= 60.0
    log = {k: np.asarray(v)[keep] for k, v in sim.log.items()}
    write_table(folder / "log.parquet", log, "parquet")
    write_table(folder / "truth.parquet", {k: np.asarray(v)[keep_truth] for k, v in sim.truth.items()}, "parquet")
    kept = ~np.isin(log["sensor"], ["ahrs", "compass", "doppler"])
    write_table(folder / "log_degraded.parquet", {k: v[kept] for k, v in log.items()}, "parquet")
    return folder


@pytest.fixture(scope="module")
def run_dir(drive):
    out = drive / "run"
    write_outputs(replay([drive / "log.parquet"]), out)
    return out


@pytest.fixture(scope="module")
def plotted(run_dir, drive):
    notes = []
    written = make_plots(run_dir, truth=drive / "truth.parquet", on_note=notes.append)
    return written, notes


def test_full_figure_set_in_report_order(plotted, run_dir):
    written, notes = plotted
    assert [p.name for p in written] == [f"{n}.png" for n in FULL_SET] + ["report.html"]
    assert all(p.parent == run_dir / "plots" for p in written)
    # the clean scenario's log has no survey rows: said once, nothing else is missing
    assert notes == ["sensor 'survey' is configured but has no readings"]


def coloured_fraction(png_bytes_or_path):
    """Fraction of pixels with a saturated colour: data artists; frames and text are grey."""
    image = imread(png_bytes_or_path)[:, :, :3]
    return float(np.mean(image.max(axis=2) - image.min(axis=2) > 0.25))


def test_figures_are_not_blank(plotted):
    with fixed_style():
        fig, axes = new_figure(11, 5.5)
        axes[0, 0].set(title="empty", xlabel="t (s)", ylabel="v (m/s)")
        axes[0, 0].grid(True)
        blank = io.BytesIO(figure_bytes(fig, "png"))
    assert coloured_fraction(blank) == 0.0  # the control: an axes with labels only
    for path in plotted[0][:-1]:
        assert coloured_fraction(path) > 0.0005, path.name


def test_report_is_self_contained_and_holds_every_figure(plotted, run_dir):
    written, _ = plotted
    text = written[-1].read_text(encoding="utf-8")
    assert "http://" not in text and "https://" not in text and "<link" not in text and "<script" not in text
    sources = re.findall(r'src="([^"]*)"', text)
    assert len(sources) == len(FULL_SET) and all(s.startswith("data:image/png;base64,") for s in sources)
    for path, source in zip(written[:-1], sources):
        assert source.split(",", 1)[1] == base64.b64encode(path.read_bytes()).decode("ascii")
        assert f"({path.name})</figcaption>" in text
    assert "Figure 18. NEES of the 8-state error" in text
    health = json.loads((run_dir / "summary.json").read_text()).get("health")
    if health is None:
        assert "no health verdict in this run" in text
    else:
        assert f'overall: <b><span class="{health["overall"]}">' in text
    assert "sensor &#x27;survey&#x27; is configured but has no readings" in text
    assert "<h2>Sensors</h2>" in text and "<td>encoder</td><td>encoder</td><td>yes</td>" in text


@pytest.mark.parametrize("fmt,undated", [("svg", b"<dc:date>"), ("pdf", b"/CreationDate")])
def test_vector_formats_are_byte_reproducible(run_dir, fmt, undated):
    run = load_run(run_dir)

    def render():
        with fixed_style():
            fig, axes = new_figure(6, 4)
            plot_path(axes[0, 0], run.states, run.covariance)
            return figure_bytes(fig, fmt)

    first, second = render(), render()
    assert first == second and undated not in first


@pytest.fixture(scope="module")
def degraded(drive):
    """A CSV run without GPS (disabled) and without ahrs, compass and doppler (no rows in the
    log), plotted by the command line."""
    run = drive / "degraded"
    result = replay([drive / "log_degraded.parquet"], overrides=["sensors.gps.enabled=false"])
    write_outputs(result, run, fmt="csv")
    return run, result, invoke("plot", run)


def test_a_run_without_gps_and_three_sensors_in_csv_plots_and_says_what_is_missing(degraded):
    run, result, cli_result = degraded
    assert cli_result.exit_code == 0, cli_result.output
    lines = cli_result.output.splitlines()
    n_gps = int(np.sum(result.tables["residuals"]["sensor"] == "gps") / 3)
    gps_note = f"gps: none of its {n_gps} reading(s) applied (disabled: {n_gps})"
    assert lines == [
        "kalnav: note: sensor 'ahrs' is configured but has no readings",
        "kalnav: note: sensor 'compass' is configured but has no readings",
        "kalnav: note: sensor 'doppler' is configured but has no readings",
        "kalnav: note: sensor 'survey' is configured but has no readings",
        f"kalnav: note: fig. 17.3 plane: {gps_note}",
        "kalnav: note: fig. 17.6 yaw: no compass readings in this run",
        "kalnav: note: fig. 17.6 yaw: no ahrs readings in this run",
        "kalnav: note: fig. 17.7 roll: no ahrs readings in this run",
        "kalnav: note: fig. 17.8 pitch: no ahrs readings in this run",
        "kalnav: note: fig. 17.9 speed: no doppler readings in this run",
        f"kalnav: note: sensor_gps: {gps_note}",
        f"kalnav: wrote 13 figures and report.html to {run / 'plots'}",
    ]
    names = sorted(p.name for p in (run / "plots").iterdir())
    assert names == sorted([f"{n}.png" for n in FULL_SET[:8]] + ["sensor_encoder.png", "sensor_gps.png",
                                                               "sensor_gyro.png", "sensor_steering.png",
                                                               "sigmas.png", "report.html"])
    report = (run / "plots" / "report.html").read_text(encoding="utf-8")
    assert "<li>fig. 17.9 speed: no doppler readings in this run</li>" in report
    assert "sensor &#x27;gps&#x27; is disabled in the config" in report


def test_rerun_gives_identical_bytes(degraded, tmp_path):
    run = degraded[0]
    written = make_plots(run, out_dir=tmp_path / "again")
    assert len(written) == 14
    for path in written:
        first = (run / "plots" / path.name).read_bytes()
        assert hashlib.sha256(path.read_bytes()).digest() == hashlib.sha256(first).digest(), path.name


def test_report_renders_a_health_verdict():
    summary = {
        "duration_s": 60.0,
        "health": {
            "overall": "warn",
            "sensors": {
                "gps": {"verdict": "warn", "findings": [{"check": "nis", "level": "warn", "message": "NIS <high>"}]},
                "encoder": {"verdict": "pass", "findings": []},
            },
        },
    }
    text = report_html("r", summary, {}, [], [])
    assert 'overall: <b><span class="warn">warn</span></b>' in text
    assert '<td>gps</td><td><span class="warn">warn</span></td><td>nis</td><td>warn</td><td>NIS &lt;high&gt;</td>' in text
    assert '<td>encoder</td><td><span class="pass">pass</span></td>' in text
    assert "no health verdict in this run" in report_html("r", {"duration_s": 1.0}, {}, [], [])
    assert "no health verdict" not in text and "nothing missing" in text


# ---------------------------------------------------------------- errors and exit codes


def test_missing_run_dir_exits_1_naming_it(tmp_path):
    result = invoke("plot", tmp_path / "nowhere")
    assert result.exit_code == 1
    assert f"kalnav: error: {tmp_path / 'nowhere'}: no such run folder" in result.output


def test_bad_format_is_a_usage_error(run_dir, tmp_path):
    out = tmp_path / "plots"
    result = invoke("plot", run_dir, "--format", "jpg", "--out", out)
    assert result.exit_code == 2 and "'jpg' is not one of 'png', 'svg', 'pdf'" in result.output
    result = invoke("plot", run_dir, "--ellipse-probability", "1.5", "--out", out)
    assert result.exit_code == 2
    assert "Invalid value for '--ellipse-probability': 1.5 is not in the range 0.0<x<1.0." in result.output
    result = invoke("plot", run_dir, "--ellipse-every", "inf", "--out", out)
    assert result.exit_code == 1
    assert "ellipse spacing (--ellipse-every) must be a finite distance > 0 m, got inf" in result.output
    assert not out.exists()  # refused before anything is drawn


def test_existing_plot_folder_and_run_folder_are_refused_before_drawing(plotted, run_dir):
    result = invoke("plot", run_dir)
    assert result.exit_code == 1
    assert f"{run_dir / 'plots'}: folder exists and is not empty (use --force to replace it)" in result.output
    with pytest.raises(OutputError, match="refusing to write over inputs"):
        make_plots(run_dir, out_dir=run_dir, force=True)


def test_a_run_folder_whose_states_were_changed_to_nan_is_refused_by_plot_and_evaluate(run_dir, tmp_path):
    from kalnav_cli.evaluate import evaluate
    from kalnav_cli.io.writers import read_table

    changed = tmp_path / "changed"
    shutil.copytree(run_dir, changed, ignore=shutil.ignore_patterns("plots"))
    states = read_table(changed / "states.parquet")
    states.loc[5:, "x"] = np.nan
    write_table(changed / "states.parquet", {name: states[name].to_numpy() for name in states.columns}, "parquet")
    message = rf"{changed / 'states.parquet'}: row 6: column 'x': not a finite number \(nan\); {len(states) - 5} such"
    with pytest.raises(LogFormatError, match=message):
        make_plots(changed, out_dir=tmp_path / "plots")
    with pytest.raises(LogFormatError, match=message):
        evaluate(changed, changed / "states.parquet")
    assert not (tmp_path / "plots").exists()


def test_a_run_folder_missing_a_table_or_column_is_named(run_dir, drive, tmp_path):
    broken = tmp_path / "broken"
    shutil.copytree(run_dir, broken, ignore=shutil.ignore_patterns("plots", "residuals.parquet"))
    with pytest.raises(LogFormatError, match=r"broken: no residuals table \(residuals.parquet or residuals.csv\)"):
        load_run(broken)
    truth = tmp_path / "truth.csv"
    write_table(truth, {"t": np.array([0.0, 1.0]), "x": np.zeros(2)}, "csv")
    with pytest.raises(LogFormatError, match=r"truth.csv: missing column\(s\) 'y', 'z', 'v'"):
        load_run(run_dir, truth)
    later = {name: np.zeros(2) for name in STATE_NAMES}
    write_table(truth, {"t": np.array([100.0, 101.0]), **later}, "csv")
    with pytest.raises(LogFormatError, match=r"truth.csv: truth covers t = 100 to 101 s, no state row of .*run "
                                             r"\(t = 0 to 60 s\) inside it"):
        make_plots(run_dir, truth, out_dir=tmp_path / "never")
    assert not (tmp_path / "never").exists()
    write_table(truth, {"t": np.array([1.0, 1.0]), **later}, "csv")
    with pytest.raises(LogFormatError, match="truth.csv: row 2: column 't' does not increase"):
        load_run(run_dir, truth)


def test_bands_break_at_a_pause_in_the_readings():
    """A GPS outage leaves a gap in the innovation band instead of a bridge across it."""
    from kalnav_cli.plots.artists import break_at_gaps

    t = np.concatenate([np.arange(0.0, 10.0), np.arange(130.0, 140.0)])
    t_out, v_out = break_at_gaps(t, np.ones(t.size))
    assert np.isnan(t_out[10]) and np.isnan(v_out[10]) and t_out.size == t.size + 1
    t_same, _ = break_at_gaps(np.arange(0.0, 20.0), np.ones(20))
    assert not np.isnan(t_same).any()
