"""Ledger statistics gathered chunk by chunk equal those computed over the whole ledger's columns."""

import math

import numpy as np
import pytest

from kalnav_cli.coded import Coded
from kalnav_cli.ledger_stats import LedgerStats
from kalnav_cli.models.registry import ALL_FIELDS
from kalnav_cli.replay import records
from kalnav_cli.replay.records import REASON_NAMES

SENSORS = ("ahrs", "encoder", "gps")
REASONS = ("accepted", "accepted", "accepted", "gated", "missing", "withheld", "duplicate", "low_quality")


def random_ledger(n=6000, seed=4):
    """A ledger in time order: three sensors, repeated times, a long silence of the gps, some
    gates off (inf), every column the summary and the health verdict read."""
    rng = np.random.default_rng(seed)
    t = np.sort(np.round(rng.uniform(0.0, 100.0, n), 1))  # rounded: many equal times
    sensor = rng.integers(0, len(SENSORS), n)
    gps = sensor == SENSORS.index("gps")
    sensor[gps & (t > 40.0) & (t < 70.0)] = SENSORS.index("encoder")
    fields = {"ahrs": ("pitch", "roll", "yaw"), "encoder": ("v",), "gps": ("x", "y", "z")}
    field = np.array([ALL_FIELDS.index(rng.choice(fields[SENSORS[s]])) for s in sensor])
    reason = np.array([REASON_NAMES.index(r) for r in rng.choice(REASONS, n)])
    accepted = reason == records.ACCEPTED
    gate = np.where(rng.random(n) < 0.2, np.inf, rng.uniform(5.0, 12.0, n))
    used = accepted | (reason == records.GATED)
    return {
        "t": t,
        "sensor": Coded(sensor, SENSORS),
        "field": Coded(field, ALL_FIELDS),
        "reason": Coded(reason, REASON_NAMES),
        "accepted": accepted,
        "innovation": np.where(used, rng.normal(0.01, 0.3, n), np.nan),
        "innovation_sigma": np.where(used, rng.uniform(0.1, 0.5, n), np.nan),
        "nis": np.where(used, rng.chisquare(2, n), np.nan),
        "dof": np.where(used, rng.integers(1, 4, n), 0),
        "gate": np.where(used, gate, np.nan),
        "first_of_reading": rng.random(n) < 0.6,
    }


def take(ledger, rows):
    """The ledger's rows ``rows`` (a slice or a mask), Coded columns included."""
    return {key: Coded(column.codes[rows], column.labels) if isinstance(column, Coded) else column[rows]
            for key, column in ledger.items()}


def in_chunks(ledger, bounds):
    stats = LedgerStats(SENSORS, ALL_FIELDS)
    for begin, end in zip(bounds[:-1], bounds[1:]):
        stats.add(take(ledger, slice(begin, end)))
    return stats


def whole_column_figures(ledger, name, span):
    """The figures as the summary and health verdict computed them over the whole columns."""
    text = {key: ledger[key].strings() for key in ("sensor", "field", "reason")}
    mine = text["sensor"] == name
    rows = {key: column[mine] for key, column in (ledger | text).items()}
    reason, field = rows["reason"], rows["field"]
    accepted = rows["accepted"]
    figures = {
        "components": int(mine.sum()),
        "by_reason": {r: int(np.sum(reason == r)) for r in REASON_NAMES},
        "fields": list(dict.fromkeys(field)),
        "accepted": {},
    }
    for f in figures["fields"]:
        use = accepted & (field == f)
        values = rows["innovation"][use]
        figures["accepted"][f] = (int(use.sum()), float(values.mean()), math.sqrt(np.mean(values**2)),
                                  float(np.mean(rows["innovation_sigma"][use])))
    reading = rows["first_of_reading"] & accepted
    figures["readings"] = (int(reading.sum()), float(np.sum(rows["nis"][reading])), int(np.sum(rows["dof"][reading])))
    met = np.isin(reason, ["accepted", "gated"]) & np.isfinite(rows["gate"])
    figures["gate_ratios"] = [
        math.sqrt(np.mean(rows["innovation"][met & (field == f)] ** 2)) / np.mean(rows["innovation_sigma"][met & (field == f)])
        for f in ALL_FIELDS if np.any(met & (field == f))
    ]
    figures["gate_min"] = float(np.min(rows["gate"][met], initial=np.inf))
    times = np.unique(rows["t"][reason != "missing"])
    edges = np.concatenate([[span[0]], times, [span[1]]])
    i = int(np.argmax(np.diff(edges)))
    figures["silence"] = (float(edges[i + 1] - edges[i]), float(edges[i]), float(edges[i + 1]), bool(times.size))
    return figures


def figures_of(stats, name, span):
    mine = stats.sensor(name)
    return {
        "components": mine.components,
        "by_reason": {r: mine.count(r) for r in REASON_NAMES},
        "fields": mine.fields,
        "accepted": {f: (mine.accepted(f), mine.innovation_mean(f), mine.innovation_rms(f), mine.sigma_mean(f))
                     for f in mine.fields},
        "readings": (mine.readings_accepted, mine.nis_sum, mine.dof_sum),
        "gate_ratios": mine.gate_ratios(),
        "gate_min": mine.gate_min,
        "silence": mine.longest_silence(span),
    }


@pytest.mark.parametrize("chunking", ["whole", "random", "single rows at first"])
def test_chunked_statistics_equal_the_whole_columns(chunking):
    ledger = random_ledger()
    n = len(ledger["t"])
    bounds = {"whole": [0, n],
              "random": [0, *np.sort(np.random.default_rng(1).integers(0, n, 40)), n],
              "single rows at first": [*range(0, 50), 50, 50, n]}[chunking]
    stats = in_chunks(ledger, bounds)
    span = (0.0, 101.5)
    assert stats.rows == n
    for name in SENSORS:
        expected, got = whole_column_figures(ledger, name, span), figures_of(stats, name, span)
        assert got["silence"] == expected["silence"]
        for key in ("components", "by_reason", "fields"):
            assert got[key] == expected[key]
        assert got["gate_min"] == expected["gate_min"]
        for f, (count, mean, rms, sigma) in expected["accepted"].items():
            assert got["accepted"][f][0] == count and count > 0
            np.testing.assert_allclose(got["accepted"][f][1:], (mean, rms, sigma), rtol=1e-12)
        assert got["readings"][::2] == expected["readings"][::2]
        np.testing.assert_allclose(got["readings"][1], expected["readings"][1], rtol=1e-12)
        np.testing.assert_allclose(got["gate_ratios"], expected["gate_ratios"], rtol=1e-12)
    # the gps's silence is the one made for it, across chunk boundaries
    assert stats.sensor("gps").longest_silence(span)[0] > 29.0


def test_no_components_of_a_sensor_and_its_silence_the_whole_span():
    ledger = random_ledger(n=200)
    keep = ledger["sensor"].strings() != "ahrs"
    stats = in_chunks(take(ledger, keep), [0, int(keep.sum())])
    ahrs = stats.sensor("ahrs")
    assert (ahrs.components, ahrs.fields, ahrs.accepted(), ahrs.gate_ratios()) == (0, [], 0, [])
    assert math.isnan(ahrs.innovation_mean("yaw")) and ahrs.gate_min == math.inf
    assert ahrs.longest_silence((2.0, 50.0)) == (48.0, 2.0, 50.0, False)


def test_rows_out_of_time_order_and_other_labels_are_refused():
    ledger = random_ledger(n=300)
    stats = LedgerStats(SENSORS, ALL_FIELDS)
    stats.add(take(ledger, slice(150, None)))
    with pytest.raises(ValueError, match="go backwards"):
        stats.add(take(ledger, slice(None, 150)))
    other = ledger | {"sensor": Coded(ledger["sensor"].codes, ("a", "b", "c"))}
    with pytest.raises(ValueError, match="sensor labels"):
        LedgerStats(SENSORS, ALL_FIELDS).add(other)


def test_the_compiled_pass_equals_its_python_source(monkeypatch):
    import kalnav_cli.ledger_stats as module

    ledger = random_ledger()
    bounds = [0, 1000, 1000, 3500, len(ledger["t"])]
    compiled = in_chunks(ledger, bounds)
    monkeypatch.setattr(module, "accumulate_ledger", getattr(module.accumulate_ledger, "py_func",
                                                             module.accumulate_ledger))
    python = in_chunks(ledger, bounds)
    for name, value in vars(compiled).items():
        if isinstance(value, np.ndarray):
            np.testing.assert_array_equal(value, getattr(python, name), err_msg=name)
