"""Dependencies point one way: each layer imports only what the layer rules allow."""

import ast
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from kalnav_cli.core.state import STATE_NAMES, UPPER_TRIANGLE, covariance_column
from kalnav_cli.io import write_run, write_table

PACKAGE = Path(__file__).resolve().parent.parent / "kalnav_cli"
STDLIB = set(sys.stdlib_module_names)

#: Layer (first path part below kalnav_cli) -> allowed third-party and kalnav_cli imports.
RULES = {
    "core": {"numpy", "scipy", "kalnav_cli.core", "kalnav_cli.errors"},
    "models": {"numpy", "kalnav_cli.core", "kalnav_cli.models", "kalnav_cli.errors"},
    "replay": {"numpy", "kalnav_cli.core", "kalnav_cli.models", "kalnav_cli.replay", "kalnav_cli.errors"},
    "config": {"kalnav_cli.config", "kalnav_cli.errors", "kalnav_cli.models.registry"},
    "io": {"numpy", "pandas", "pyarrow", "kalnav_cli.io", "kalnav_cli.coded", "kalnav_cli.errors",
           "kalnav_cli.models.registry"},
    "sim": {"numpy", "kalnav_cli", "kalnav_cli.sim", "kalnav_cli.core", "kalnav_cli.models.registry",
            "kalnav_cli.models.correction", "kalnav_cli.errors"},
    "summary.py": {"numpy", "scipy", "kalnav_cli.core", "kalnav_cli.replay"},
    "coded.py": {"numpy"},
    "pipeline.py": {
        "numpy", "scipy", "kalnav_cli", "kalnav_cli.config", "kalnav_cli.core", "kalnav_cli.models",
        "kalnav_cli.replay", "kalnav_cli.io", "kalnav_cli.errors", "kalnav_cli.summary", "kalnav_cli.health",
        "kalnav_cli.coded", "kalnav_cli.reference", "kalnav_cli.augmentation", "kalnav_cli.geodesy",
        "kalnav_cli.georef", "kalnav_cli.gps_quality", "kalnav_cli.ledger_stats",
    },
    "gps_quality.py": {"numpy", "kalnav_cli.config"},
    "geodesy": {"numpy", "pyproj", "kalnav_cli.geodesy", "kalnav_cli.errors"},
    "georef.py": {"numpy", "kalnav_cli.config", "kalnav_cli.errors", "kalnav_cli.geodesy", "kalnav_cli.io"},
    "augmentation.py": {"numpy", "kalnav_cli.config", "kalnav_cli.core", "kalnav_cli.models"},
    "evaluate.py": {"numpy", "kalnav_cli.core", "kalnav_cli.errors", "kalnav_cli.io", "kalnav_cli.run_folder",
                    "kalnav_cli.geodesy"},
    "run_folder.py": {"numpy", "kalnav_cli.core", "kalnav_cli.errors", "kalnav_cli.io"},
    "health.py": {"kalnav_cli.summary"},
    "ledger_stats.py": {"numpy", "kalnav_cli.replay"},
    "audit": {
        "numpy", "kalnav_cli.audit", "kalnav_cli.config", "kalnav_cli.errors", "kalnav_cli.health", "kalnav_cli.io",
        "kalnav_cli.models", "kalnav_cli.summary", "kalnav_cli.georef", "kalnav_cli.gps_quality",
        "kalnav_cli.replay",
    },
    "check.py": {
        "numpy", "kalnav_cli.config", "kalnav_cli.core", "kalnav_cli.errors", "kalnav_cli.io", "kalnav_cli.summary",
        "kalnav_cli.truth", "kalnav_cli.run_folder",
    },
    "truth.py": {"numpy", "kalnav_cli.core"},
    "alterations.py": {"numpy", "kalnav_cli.errors"},
    "calibration": {"numpy", "scipy", "kalnav_cli.calibration", "kalnav_cli.core", "kalnav_cli.models.registry", "kalnav_cli.errors"},
    "calibrate.py": {
        "numpy", "kalnav_cli.calibration", "kalnav_cli.config", "kalnav_cli.core", "kalnav_cli.errors", "kalnav_cli.io",
        "kalnav_cli.models", "kalnav_cli.pipeline", "kalnav_cli.run_folder",
    },
    "reference.py": {"numpy", "kalnav_cli.core", "kalnav_cli.errors", "kalnav_cli.io", "kalnav_cli.replay"},
    "initialisation.py": {"numpy", "kalnav_cli.core", "kalnav_cli.models"},
    "plots": {
        "numpy", "matplotlib", "kalnav_cli.io", "kalnav_cli.core", "kalnav_cli.truth",
        "kalnav_cli.errors", "kalnav_cli.plots", "kalnav_cli.run_folder",
    },
    "bench.py": {
        "numpy", "kalnav_cli.config", "kalnav_cli.io", "kalnav_cli.pipeline", "kalnav_cli.replay",
        "kalnav_cli.sim",
    },
    "errors.py": set(),
    "__init__.py": set(),
    "__main__.py": {"kalnav_cli.cli"},
}


def imports_of(path):
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module


def allowed(name, rule):
    top = name.split(".")[0]
    if top in STDLIB:
        return True
    return any(name == r or name.startswith(r + ".") for r in rule)


def layer_files():
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE)
        key = rel.parts[0]
        if key == "cli":
            continue
        yield key, path


#: The compiler of the replay loop is imported in one place only.
NUMBA_HOME = PACKAGE / "core" / "jit.py"


@pytest.mark.parametrize("key,path", list(layer_files()), ids=lambda v: str(v).split("kalnav_cli/")[-1])
def test_module_imports_follow_layer_rules(key, path):
    assert key in RULES, f"{path}: no layer rule for {key}"
    rule = RULES[key] | ({"numba"} if path == NUMBA_HOME else set())
    bad = [name for name in imports_of(path) if not allowed(name, rule)]
    assert not bad, f"{path.relative_to(PACKAGE)} imports {bad}"


def test_click_only_in_cli_and_nothing_imports_cli():
    for key, path in layer_files():
        names = list(imports_of(path))
        assert not any(n.split(".")[0] == "click" for n in names), path
        if key != "__main__.py":
            assert not any(n.startswith("kalnav_cli.cli") for n in names), path


def test_rules_catch_a_forbidden_import():
    assert not allowed("pandas", RULES["core"])
    assert not allowed("kalnav_cli.io.logs", RULES["replay"])
    assert allowed("math", RULES["core"])


#: Layers that may import kalnav_cli.plots (and through it matplotlib): the calibration report's
#: figures are drawn by the CLI (plots.calibration.report_images) and handed to calibrate.write_report.
PLOTS_IMPORTERS = {"plots", "cli"}


def plots_imports(path):
    """(enclosing function name or None, module) of each import of kalnav_cli.plots in ``path``."""
    tree = ast.parse(path.read_text(), filename=str(path))
    found = []

    def visit(node, function):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                visit(child, child.name)
                continue
            names = [a.name for a in child.names] if isinstance(child, ast.Import) else (
                [child.module] if isinstance(child, ast.ImportFrom) and child.level == 0 and child.module else [])
            found.extend((function, n) for n in names if n == "kalnav_cli.plots" or n.startswith("kalnav_cli.plots."))
            visit(child, function)

    visit(tree, None)
    return found


def test_only_plots_and_cli_import_the_plots_package():
    for path in sorted(PACKAGE.rglob("*.py")):
        key = path.relative_to(PACKAGE).parts[0]
        if key in PLOTS_IMPORTERS:
            continue
        found = plots_imports(path)
        assert not found, f"{path.relative_to(PACKAGE)} imports kalnav_cli.plots: {found} (function, module)"


def test_plots_imports_are_found_at_module_level_and_in_functions(tmp_path):
    source = tmp_path / "m.py"
    source.write_text("import kalnav_cli.plots\nimport kalnav_cli.plotsx\n\n\ndef f():\n"
                      "    if True:\n        from kalnav_cli.plots.calibration import x\n")
    assert plots_imports(source) == [(None, "kalnav_cli.plots"), ("f", "kalnav_cli.plots.calibration")]


def write_line_run(folder):
    """A hand-made run folder: 11 states rows along x = 2 t (0-10 s), P_xx = P_yy = 1 m^2."""
    t = np.arange(11.0)
    states = {"t": t, **{name: np.zeros(t.size) for name in STATE_NAMES},
              **{f"sigma_{name}": np.ones(t.size) for name in STATE_NAMES}}
    states["x"] = 2.0 * t
    covariance = {"t": t, **{covariance_column(i, j): np.full(t.size, float(i == j)) for i, j in UPPER_TRIANGLE}}
    residuals = {"t": [0.0], "sensor": ["gps"], "type": ["gps"], "field": ["x"], "z": [0.0], "innovation": [0.0],
                 "innovation_sigma": [1.0], "nis": [0.0], "dof": [3], "gate": [11.3], "accepted": [True],
                 "reason": ["accepted"], "file_index": [0], "source_row": [0]}
    tables = {"states": states, "covariance": covariance, "residuals": residuals}
    write_run(folder / "run", {k: {c: np.asarray(v) for c, v in table.items()} for k, table in tables.items()},
              {"summary.json": {}, "manifest.json": {}})
    # the reference 0.5 m east of the track at every second
    write_table(folder / "reference.csv", {"t": t, "x": 2.0 * t - 0.5, "y": np.zeros(t.size)}, "csv")
    return folder / "run", folder / "reference.csv"


#: Runs the kalnav command line in-process with the given arguments, then prints to stderr the
#: loaded modules of matplotlib and kalnav_cli.plots (``import_plots``: after importing the
#: plots package, the control that the listing sees them).
EVALUATE_SCRIPT = """
import sys
from kalnav_cli.cli.main import cli
import_plots = sys.argv.pop(1) == "import_plots"
cli.main(sys.argv[1:], prog_name="kalnav", standalone_mode=False)
if import_plots:
    import kalnav_cli.plots
print(" ".join(sorted(m for m in sys.modules if m.split(".")[0] == "matplotlib" or m.startswith("kalnav_cli.plots"))),
      file=sys.stderr)
"""


@pytest.mark.parametrize("import_plots", [False, True])
def test_kalnav_evaluate_does_not_load_matplotlib(tmp_path, import_plots):
    run_dir, reference = write_line_run(tmp_path)
    done = subprocess.run([sys.executable, "-c", EVALUATE_SCRIPT, "import_plots" if import_plots else "-",
                           "evaluate", str(run_dir), "--reference", str(reference), "--json"],
                          cwd=PACKAGE.parent, capture_output=True, text=True, check=True)
    report = json.loads(done.stdout)
    assert report["rows"]["scored"] == 11 and report["horizontal"]["rms_m"] == pytest.approx(0.5, rel=1e-12)
    assert report["horizontal"]["coverage"] == 1.0
    loaded = done.stderr.split()
    if import_plots:
        assert "matplotlib" in loaded and "kalnav_cli.plots" in loaded
    else:
        assert loaded == []


REPLAY_SCRIPT = """
import sys
from kalnav_cli.pipeline import replay
result = replay([sys.argv[1]], overrides=sys.argv[2:])
print(result.summary["rows_read"], " ".join(sorted({m.split(".")[0] for m in sys.modules} & {"pyproj", "matplotlib"})))
"""


GEODETIC_STATES = ['nav_frame.origin="configured"', "nav_frame.origin_lat_deg=49.0", "nav_frame.origin_lon_deg=8.4",
                   "nav_frame.write_geodetic=true"]


@pytest.mark.parametrize("overrides", [[], GEODETIC_STATES], ids=["local", "geodetic states"])
def test_a_replay_imports_pyproj_only_for_geodetic_coordinates(overrides):
    # pyproj costs a replay of a log in local metres 0.06 s to import; it is imported where a
    # conversion needs it
    log = PACKAGE.parent / "sample_logs" / "urban" / "log.parquet"
    done = subprocess.run([sys.executable, "-c", REPLAY_SCRIPT, str(log), *overrides], cwd=PACKAGE.parent,
                          capture_output=True, text=True, check=True)
    rows, *loaded = done.stdout.split()
    assert int(rows) > 40000
    assert loaded == (["pyproj"] if overrides else [])
