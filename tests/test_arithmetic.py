"""The benchmark's filter arithmetic alone (kalnav_cli/replay/arithmetic.py) is the replay loop's
filter without its bookkeeping: on the bench workload it ends where the loop ends, bit for bit,
once the loop has nothing there to act on (the one stop, in the first 10 s; output times, which
split a span that ends on a reading when rounding puts one just before it)."""

import numpy as np
import pytest

from kalnav_cli.bench import build_workload
from kalnav_cli.config import load_config
from kalnav_cli.pipeline import prepare_replay
from kalnav_cli.replay import records
from kalnav_cli.replay.arithmetic import PREDICTIONS, UPDATES, WHOLE, run_arithmetic
from kalnav_cli.replay.engine import run_filter


@pytest.fixture(scope="module")
def bench_replay(tmp_path_factory):
    log_path, config_path = build_workload(tmp_path_factory.mktemp("bench"), hours=0.05)
    return prepare_replay([log_path], load_config(config_path, ["filter.zupt.enabled=false", "filter.output_rate_hz=0.001"]))


def test_the_arithmetic_ends_in_the_loop_s_state_and_covariance(bench_replay):
    out = run_filter(*bench_replay.loop_arguments)
    # without the zero-velocity update the workload gives the bookkeeping nothing to act on; the
    # outputs are at the ends only
    assert out["status"] == records.STATUS_OK and out["filter_events"]["t"].size == 0
    gated = np.sum(out["ledger_reason"] == records.GATED)
    assert np.sum(out["ledger_reason"] == records.ACCEPTED) > 100 * max(gated, 1)
    x, P, spans = run_arithmetic(bench_replay.loop_arguments, WHOLE)
    np.testing.assert_array_equal(x, out["final_x"])
    np.testing.assert_array_equal(P, out["final_P"])
    # one span to each new event time: the steering's readings fall between the 100 Hz ticks
    event_t = bench_replay.loop_arguments[0]
    assert spans == np.unique(event_t).size - 1 > 1.1 * 0.05 * 3600 * 100


def test_the_parts_predict_only_or_update_only(bench_replay):
    x0 = bench_replay.loop_arguments[10]
    x, P, spans = run_arithmetic(bench_replay.loop_arguments, PREDICTIONS)
    assert spans == np.unique(bench_replay.loop_arguments[0]).size - 1
    assert np.all(np.diag(P) > np.diag(bench_replay.loop_arguments[11]))  # only grown
    x, P, spans = run_arithmetic(bench_replay.loop_arguments, UPDATES)
    assert spans == 0
    # only shrunk; wz not at all: with no noise added, v settles at the first 10 s' rest, where
    # the steering, the one reading of wz, is not used (below its minimum speed)
    prior = np.diag(bench_replay.loop_arguments[11])
    assert np.all(np.diag(P)[:7] < prior[:7]) and P[7, 7] == prior[7]
    assert not np.array_equal(x, x0)


def test_the_linearised_filter_is_refused(bench_replay):
    arguments = list(bench_replay.loop_arguments)
    t = arguments[0]
    arguments[-2] = (np.array([t[0], t[-1]]), np.zeros((2, 8)))
    with pytest.raises(ValueError, match="linearised"):
        run_arithmetic(tuple(arguments))
