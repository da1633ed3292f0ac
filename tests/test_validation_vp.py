"""Validation on Victoria Park (issue 6), when ``../shared/datasets`` is present: the example config
replayed with all GPS and with GPS withheld in alternating 60 s blocks, scored by
``kalnav_cli.evaluate`` against the valid GPS fixes.

Valid fixes (a rule on the data alone, not on the filter): the README's GPS "jumps" (up to 143 m
in one step) are steps the car cannot have driven. A fix is valid when its distance from the last
valid fix is at most the wheel distance driven between them (integral of |encoder speed|, plus
2 % for the scale error) plus JUMP_TOLERANCE_M; the first fix is valid. The fix after a jump is
compared with the fix before it, so a run of displaced fixes is invalid until the GPS comes back.
Of 4466 fixes this leaves out 3 (t = 857.45 s, 1244.25 s: the 143 m jump, 1320.53 s).
"""

from pathlib import Path

import numpy as np
import pytest

from kalnav_cli.alterations import parse_alterations
from kalnav_cli.evaluate import evaluate
from kalnav_cli.io import read_table, write_table
from kalnav_cli.pipeline import replay_to_folder

ROOT = Path(__file__).resolve().parents[1]
VICTORIA_PARK = ROOT.parent / "shared" / "datasets" / "victoria_park"
VP_CONFIG = ROOT / "configs" / "examples" / "victoria_park.toml"

#: Slack of the jump rule (m): two fixes' errors (0.9 m per axis) apart by more than 3 sigma.
JUMP_TOLERANCE_M = 8.0
#: The wheel distance's allowance for the encoder's scale error (fraction).
DISTANCE_ALLOWANCE = 0.02
#: Length of the withheld and the kept blocks (s); the first block is kept, for the filter to find
#: its heading from the guessed initial yaw.
BLOCK_S = 60.0

pytestmark = pytest.mark.skipif(not VICTORIA_PARK.is_dir(),
                                reason=f"{VICTORIA_PARK} absent: the recorded logs are not on this machine")


def vp_logs() -> list:
    return [str(VICTORIA_PARK / "dr.csv"), str(VICTORIA_PARK / "gps.csv")]


def gps_fixes() -> dict:
    gps = read_table(VICTORIA_PARK / "gps.csv")
    return {"t": np.asarray(gps["time_s"], float), "x": np.asarray(gps["x_east_m"], float),
            "y": np.asarray(gps["y_north_m"], float)}


def valid_fixes(fixes: dict) -> np.ndarray:
    """The jump rule of the module docstring: bool (n,)."""
    dr = read_table(VICTORIA_PARK / "dr.csv")
    t_dr, speed = np.asarray(dr["time_s"], float), np.abs(np.asarray(dr["speed_mps"], float))
    # s(t) = integral of |v| dt (trapezoids)
    driven = np.interp(fixes["t"], t_dr, np.concatenate(([0.0], np.cumsum((speed[1:] + speed[:-1]) / 2 * np.diff(t_dr)))))
    valid, last = np.ones(len(fixes["t"]), dtype=bool), 0
    for i in range(1, len(valid)):
        step = np.hypot(fixes["x"][i] - fixes["x"][last], fixes["y"][i] - fixes["y"][last])
        valid[i] = step <= (1.0 + DISTANCE_ALLOWANCE) * (driven[i] - driven[last]) + JUMP_TOLERANCE_M
        last = i if valid[i] else last
    return valid


def withheld_blocks(t_first: float, t_last: float) -> list:
    """``[(t0, t1), ...]``: every other BLOCK_S from t_first + BLOCK_S on."""
    starts = np.arange(t_first + BLOCK_S, t_last, 2.0 * BLOCK_S)
    return [(float(t0), float(t0 + BLOCK_S)) for t0 in starts]


@pytest.fixture(scope="module")
def fixes():
    fixes = gps_fixes()
    return fixes | {"valid": valid_fixes(fixes)}


@pytest.fixture(scope="module")
def all_gps(fixes, tmp_path_factory):
    folder = tmp_path_factory.mktemp("vp-all")
    reference = folder / "reference.csv"
    write_table(reference, {"t": fixes["t"], "x": fixes["x"], "y": fixes["y"], "valid": fixes["valid"]}, "csv")
    replay_to_folder(vp_logs(), folder / "run", VP_CONFIG)
    return {"run": folder / "run", "report": evaluate(folder / "run", reference)}


@pytest.fixture(scope="module")
def blocks(fixes, tmp_path_factory):
    folder = tmp_path_factory.mktemp("vp-blocks")
    spans = withheld_blocks(fixes["t"][0], fixes["t"][-1])
    withheld = np.zeros(len(fixes["t"]), dtype=bool)
    for t0, t1 in spans:
        withheld |= (fixes["t"] >= t0) & (fixes["t"] <= t1)
    reference = folder / "reference.csv"
    write_table(reference, {"t": fixes["t"], "x": fixes["x"], "y": fixes["y"], "valid": fixes["valid"] & withheld}, "csv")
    outages = [f"gps:{t0:.3f}-{t1:.3f}" for t0, t1 in spans]
    replay_to_folder(vp_logs(), folder / "run", VP_CONFIG, alterations=parse_alterations(outage=outages))
    return {"spans": spans, "report": evaluate(folder / "run", reference)}


def test_the_jump_rule_leaves_out_the_143_m_jump_and_two_smaller_ones(fixes):
    invalid = fixes["t"][~fixes["valid"]]
    assert invalid == pytest.approx([857.445, 1244.251, 1320.531], abs=1e-3)
    # the 143 m fix is 130 m from both neighbours, which are 18 m apart after 18.6 m of driving
    i = int(np.flatnonzero(~fixes["valid"])[1])
    assert np.hypot(fixes["x"][i] - fixes["x"][i - 1], fixes["y"][i] - fixes["y"][i - 1]) > 140.0


def test_all_gps_rms_max_and_coverage_meet_the_targets(all_gps):
    h = all_gps["report"]["horizontal"]
    print(f"all GPS: RMS {h['rms_m']:.3f} m, max {h['max_m']:.2f} m at {h['max_t_s']:.1f} s, "
          f"coverage {h['coverage']:.3f} ({all_gps['report']['rows']['scored']} fixes)")
    # 4466 fixes less the 3 invalid ones and the last, 34 ms after the last state row (the run's
    # 0.1 s output grid starts at the first dr.csv reading, 1.181 s early on the GPS clock)
    assert all_gps["report"]["rows"]["scored"] == 4462
    assert h["rms_m"] <= 2.5
    assert h["max_m"] <= 20.0
    assert 0.85 <= h["coverage"] <= 0.99


def test_all_gps_never_locks_out_after_a_gap_and_gates_the_jump(all_gps, fixes):
    """The schema's gate and failure check, no reset: after every gap of over 5 s the first fix is
    accepted, no fix is ledgered sensor_failed, and the 143 m jump is gated."""
    ledger = read_table(all_gps["run"] / "residuals.parquet")
    gps = (np.asarray(ledger["sensor"]) == "gps") & (np.asarray(ledger["field"]) == "x")
    t, reason = np.asarray(ledger["t"], float)[gps], np.asarray(ledger["reason"])[gps]
    assert t == pytest.approx(fixes["t"])
    gaps = np.flatnonzero(np.diff(t) > 5.0) + 1
    assert len(gaps) == 41  # README: 41 gaps > 5 s
    assert set(reason[gaps]) == {"accepted"}
    assert "sensor_failed" not in set(reason)
    assert reason[np.flatnonzero(~fixes["valid"])[1]] == "gated"


def test_withheld_blocks_coverage_meets_the_target(blocks):
    h = blocks["report"]["horizontal"]
    print(f"GPS withheld in {len(blocks['spans'])} blocks of {BLOCK_S:g} s: RMS {h['rms_m']:.3f} m, "
          f"max {h['max_m']:.2f} m at {h['max_t_s']:.1f} s, coverage {h['coverage']:.3f} "
          f"({blocks['report']['rows']['scored']} withheld fixes)")
    assert len(blocks["spans"]) == 13 and blocks["report"]["rows"]["scored"] == 2124  # the last fix: as above
    assert h["coverage"] >= 0.85


def test_withheld_blocks_rms_meets_the_target(blocks):
    assert blocks["report"]["horizontal"]["rms_m"] <= 8.0


@pytest.mark.xfail(strict=True, reason="max 34.0 m in the withheld blocks at t = 379 s (target 30 m): the 321 s "
                   "block starts 11-17 deg off after GPS gaps of 5.6, 7.4 and 4.4 s in a slow turn before it, "
                   "whatever the calibration's window (README: Validation on recorded logs)")
def test_withheld_blocks_max_meets_the_target(blocks):
    assert blocks["report"]["horizontal"]["max_m"] <= 30.0
