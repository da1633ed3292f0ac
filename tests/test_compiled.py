"""The compiled replay loop equals the same source run as plain Python (NUMBA_DISABLE_JIT=1)."""

import os
import subprocess
import sys

import numpy as np
import pytest

from kalnav_cli.core.rotation import euler_axes_nav, rotation_nav_body
from kalnav_cli.io.writers import read_table, write_table
from kalnav_cli.models import gps
from kalnav_cli.models.dispatch import sensor_parameters
from kalnav_cli.pipeline import replay, write_outputs
from kalnav_cli.sim import simulate

SCRIPT = """
import sys
from kalnav_cli.pipeline import replay, write_outputs
write_outputs(replay([sys.argv[1]], overrides=sys.argv[3:]), sys.argv[2])
"""

#: Calibration states of every correlation model (the loop's augmented paths).
CALIBRATION_STATES = (
    "sensors.encoder.states.scale_error.sigma=0.05",
    "sensors.gyro.states.bias.model=\"random_walk\"", "sensors.gyro.states.bias.sigma=1", "sensors.gyro.states.bias.psd=1e-4",
    "sensors.compass.states.bias.model=\"gauss_markov\"", "sensors.compass.states.bias.sigma=5",
    "sensors.compass.states.bias.tau_s=60",
    "sensors.gps.states.bias_x.model=\"walk_constant_ramp\"", "sensors.gps.states.bias_x.sigma=1",
    "sensors.gps.states.bias_x.psd=0.01", "sensors.gps.states.bias_x.rate_sigma=0.01",
    "sensors.gps.states.bias_x.rate_psd=1e-6",
    "sensors.steering.states.scale_error.model=\"random_ramp\"", "sensors.steering.states.scale_error.sigma=0.1",
    "sensors.steering.states.scale_error.rate_sigma=0.001",
)


@pytest.mark.parametrize("overrides", [(), CALIBRATION_STATES], ids=["8 states", "calibration states"])
def test_compiled_and_uncompiled_runs_agree(tmp_path, overrides):
    sim = simulate("clean", 5)
    keep = sim.log["t"] <= 30.0
    log = tmp_path / "log.parquet"
    write_table(log, {k: np.asarray(v)[keep] for k, v in sim.log.items()}, "parquet")
    write_outputs(replay([log], overrides=overrides), tmp_path / "compiled")
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    subprocess.run([sys.executable, "-c", SCRIPT, str(log), str(tmp_path / "python"), *overrides], env=env,
                   check=True)
    for table in ("states", "covariance", "residuals"):
        a = read_table(tmp_path / "compiled" / f"{table}.parquet")
        b = read_table(tmp_path / "python" / f"{table}.parquet")
        assert list(a.columns) == list(b.columns)
        for column in a.columns:
            if a[column].dtype.kind == "f":
                np.testing.assert_allclose(a[column], b[column], rtol=1e-10, atol=1e-12, err_msg=f"{table}.{column}")
            else:
                assert (a[column] == b[column]).all(), f"{table}.{column}"


def test_cache_is_keyed_by_the_compiled_sources_and_outside_the_package(tmp_path, monkeypatch):
    """A changed model must not be served from a loop compiled against the old one."""
    from pathlib import Path

    import kalnav_cli
    from kalnav_cli.core import jit

    package = Path(kalnav_cli.__file__).resolve().parent
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    cache = Path(jit._cache_dir())
    assert cache == tmp_path / "kalnav" / f"numba-{jit._source_digest()}" and cache.is_dir()
    assert package not in cache.parents
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "mine"))
    assert jit._cache_dir() == str(tmp_path / "mine")


def test_the_allocation_free_fix_model_equals_its_matrix_form():
    """The loop is compiled without reference counting (core.jit.jit_loop), so the position-fix
    model works on tuples; it must equal ``r + R_b2n a`` and ``u x (R_b2n a)`` in matrix form."""
    rng = np.random.default_rng(7)
    params = sensor_parameters("gps", {"sigma_m": (1, 1, 1), "lever_arm_body_m": (0.4, 1.0, 1.5)}, 2.7)
    lever_arm_body_m = np.array([0.4, 1.0, 1.5])
    for _ in range(20):
        x = rng.uniform(-1.0, 1.0, 8) * [50, 50, 5, 10, 1.2, 1.2, 3.1, 0.5]
        lever_nav = rotation_nav_body(x[4], x[5], x[6]) @ lever_arm_body_m
        axes = euler_axes_nav(x[4], x[6])
        for c in range(3):
            H = np.full(8, np.nan)
            gps.jacobian(x, params, c, H)
            want = np.zeros(8)
            want[c] = 1.0
            want[4:7] = [np.cross(u, lever_nav)[c] for u in axes]
            np.testing.assert_allclose(gps.predict(x, params, c), x[c] + lever_nav[c], rtol=1e-14, atol=1e-12)
            np.testing.assert_allclose(H, want, rtol=1e-14, atol=1e-14)


def test_is_cached_tells_a_cold_cache_from_a_filled_one(tmp_path, monkeypatch):
    """kalnav_cli.core.jit.is_cached reads numba's index of a cached function: False before the
    first call compiled it, True after (a function of a module of its own, cached in tmp_path)."""
    import importlib

    import numba

    from kalnav_cli.core.jit import is_cached

    if os.environ.get("NUMBA_DISABLE_JIT") == "1":
        pytest.skip("nothing is compiled under NUMBA_DISABLE_JIT")
    monkeypatch.setattr(numba.config, "CACHE_DIR", str(tmp_path / "cache"))
    (tmp_path / "kalnav_cache_probe.py").write_text(
        "from kalnav_cli.core.jit import jit\n\n@jit\ndef twice(a):\n    return 2.0 * a\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    probe = importlib.import_module("kalnav_cache_probe")
    assert not is_cached(probe.twice)
    assert probe.twice(1.5) == 3.0
    assert is_cached(probe.twice)
    assert is_cached(lambda: None)  # not a compiled function: nothing to compile
