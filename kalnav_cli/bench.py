"""The performance benchmark behind ``kalnav bench``: figures as ratios measured in one run.

Workload (the performance issue's): ``kalnav simulate --scenario bench``, one hour of driving
with encoder 100 Hz, AHRS 50 Hz, steering 20 Hz and GPS 1 Hz (about 616k readings), replayed
with the built-in config reduced to those sensors and a 100 Hz predict step. Measured:

* the replay loop alone (best of several passes): measurement events/s and scalar updates/s;
* the whole ``kalnav replay`` (Parquet in, every output written) in a child process, as a user
  runs it: wall time (the interpreter's start-up and exit included) and peak memory, for
  Parquet and for CSV output;
* where the loop's time goes: the filter's arithmetic alone (:mod:`kalnav_cli.replay.arithmetic`:
  the loop's prediction and update functions over the same events, no ledger, output rows or
  checks), and its predictions alone and its updates alone, beside the C loop's own split (its
  kind mask);
* the first-run compile time (a child process with an empty numba cache);
* when the reference C loop of ``shared/bench`` is found, its events/s measured alongside (a
  few passes before the loop's first pass and after each, so that both meet the same spells of
  load), and the ratio: of the best passes, and pass by pass (each of the loop's passes against
  the C passes just before and after it; their median holds when the load changes between
  spells, which the best of each may catch in different ones).

Timings are never asserted anywhere: the machines are shared and noisy; ratios measured side by
side are what this reports.
"""

import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from kalnav_cli.config import load_config
from kalnav_cli.io.writers import write_table
from kalnav_cli.pipeline import prepare_replay
from kalnav_cli.replay import records
from kalnav_cli.replay.arithmetic import PREDICTIONS, UPDATES, WHOLE, run_arithmetic
from kalnav_cli.replay.engine import run_filter
from kalnav_cli.sim import SCENARIOS, simulate

#: Sensors of the workload, and the predict step (s).
BENCH_SENSORS = ("encoder", "steering", "ahrs", "gps")
BENCH_PREDICT_STEP_S = 0.01

#: The ``kalnav`` command in a child process (its console script's function, ``main``), which
#: reports its peak memory as it ends (``main`` ends the process with ``os._exit``, wrapped
#: here): the process's own high-water mark (``VmHWM``). On Linux
#: ``ru_maxrss`` of a child started by (v)fork and exec keeps the parent's resident size at the
#: fork, here the bench's own loaded log, so it read about 1 GiB whatever the replay used.
_CHILD = """
import json, os, resource, sys
from kalnav_cli.cli.main import main
end_process = os._exit
def report_peak_and_end(status):
    try:
        with open("/proc/self/status") as status_file:
            peak_kib = next(int(line.split()[1]) for line in status_file if line.startswith("VmHWM:"))
    except (OSError, StopIteration):
        peak_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    print(json.dumps({"peak_mib": peak_kib / 1024}), flush=True)
    end_process(status)
os._exit = report_peak_and_end  # main ends the process with os._exit, after the command
sys.argv = ["kalnav", *sys.argv[1:]]
main()
"""


def bench_config_text() -> str:
    """The built-in config with only the workload's sensors and a 100 Hz predict step."""
    text = load_config().to_toml()
    kept, keep = [], True
    for line in text.splitlines():
        table = re.match(r"\[sensors\.([A-Za-z0-9_-]+)\]", line)
        if table:
            keep = table.group(1) in BENCH_SENSORS
        elif line.startswith("["):
            keep = True
        if keep:
            kept.append(line)
    return "\n".join(kept).replace("predict_step_s = 0.1\n", f"predict_step_s = {BENCH_PREDICT_STEP_S}\n") + "\n"


def build_workload(work_dir: Path, hours: float = 1.0):
    """Write ``log.parquet`` (``hours`` of the bench scenario, repeated) and ``bench.toml``."""
    work_dir.mkdir(parents=True, exist_ok=True)
    log_path, config_path = work_dir / f"log_{hours:g}h.parquet", work_dir / "bench.toml"
    config_path.write_text(bench_config_text())
    if not log_path.exists():
        one_hour = simulate("bench", 0).log
        span = SCENARIOS["bench"].duration_s
        repeats = int(np.ceil(hours))
        columns = {}
        for name, values in one_hour.items():
            values = np.asarray(values)
            if name == "t":
                columns[name] = np.concatenate([values + k * span for k in range(repeats)])
            else:
                columns[name] = np.concatenate([values] * repeats)
        keep = columns["t"] <= hours * span
        write_table(log_path, {k: v[keep] for k, v in columns.items()}, "parquet")
    return log_path, config_path


def _discard(states, ledger):
    """A sink that keeps nothing: the loop's time without the pipeline's handling of its rows."""


def time_loop(log_path, config_path, passes: int = 3, between=None):
    """Best loop time over ``passes`` (the first, compiling or loading the cache, is not counted).

    The loop records every state row (P's upper triangle included) and ledger row into its
    chunk buffers as in a replay; what the pipeline then does with them is in the whole-replay
    figure. ``between`` (optional) is called before the first timed pass and after each: the
    reference loop is timed there, so that both see the same spells of a shared machine's load.
    The figures include every pass's time (``pass_s``).
    """
    prepared = prepare_replay([log_path], load_config(config_path))
    out = run_filter(*prepared.loop_arguments)
    if between is not None:
        between()
    seconds = []
    for _ in range(passes):
        start = time.perf_counter()
        run_filter(*prepared.loop_arguments, sink=_discard)
        seconds.append(time.perf_counter() - start)
        if between is not None:
            between()
    reasons = out["ledger_reason"]
    updates = int(np.sum((reasons == records.ACCEPTED) | (reasons == records.GATED)))
    events = int(prepared.order.size)
    best = min(seconds)
    return {"events": events, "scalar_updates": updates, "loop_s": best,
            "events_per_s": events / best, "updates_per_s": updates / best, "pass_s": seconds}


def time_arithmetic(log_path, config_path, passes: int = 3):
    """Best times (s) of the filter arithmetic alone over the loop's workload
    (:func:`~kalnav_cli.replay.arithmetic.run_arithmetic`): ``whole_s``, ``predictions_s`` and
    ``updates_s`` (the parts' passes taken in turn, so that they meet the same spells of load;
    a first pass of each, compiling or loading the cache, not counted), and ``spans``, the
    number of spans the whole filter predicted."""
    arguments = prepare_replay([log_path], load_config(config_path)).loop_arguments
    parts = {"whole_s": WHOLE, "predictions_s": PREDICTIONS, "updates_s": UPDATES}
    spans = {part: run_arithmetic(arguments, part)[2] for part in parts.values()}[WHOLE]
    seconds = {name: [] for name in parts}
    for _ in range(passes):
        for name, part in parts.items():
            start = time.perf_counter()
            run_arithmetic(arguments, part)
            seconds[name].append(time.perf_counter() - start)
    return {name: min(values) for name, values in seconds.items()} | {"spans": spans}


def reference_c_parts(work_dir: Path, passes: int = 15):
    """Best times (s) of the reference C loop's predictions alone and updates alone
    (``predictions_s``, ``updates_s``: its kind masks 1 and 30, ``shared/bench/ekf.c``), run
    from what ``run-reference.sh`` built in ``work_dir/reference``; None when that is not there."""
    reference = work_dir / "reference"
    binary, data = reference / "ekf_c", reference / "data"
    if not (binary.is_file() and data.is_dir()):
        return None
    best = {}
    for name, mask in (("predictions_s", 1), ("updates_s", 30)):
        done = subprocess.run([str(binary), str(data), str(passes), "-", str(mask)], check=True, capture_output=True,
                              text=True)
        best[name] = min(json.loads(done.stdout.strip().splitlines()[-1])["loop_s"])
    return best


def whole_replay(log_path, config_path, out_dir, fmt: str):
    """Wall time and peak memory of ``kalnav replay`` (cache warm) as a user runs it: a child
    process timed from its start to its end, the interpreter's start-up and exit included."""
    start = time.perf_counter()
    done = _replay_child(log_path, config_path, out_dir, fmt)
    wall_s = time.perf_counter() - start
    return {"wall_s": wall_s} | json.loads(done.stdout.strip().splitlines()[-1])


def compile_time(log_path, config_path, out_dir):
    """First-run cost of compiling the loop: a replay with an empty numba cache minus a second
    replay with that cache, now filled (the user's own cache may hold no loop compiled from
    these sources, so it is not the warm run)."""
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        runs = []
        for _ in range(2):
            start = time.perf_counter()
            _replay_child(log_path, config_path, out_dir, "parquet", env)
            runs.append(time.perf_counter() - start)
    return runs[0] - runs[1]


def _replay_child(log_path, config_path, out_dir, fmt: str, env=None):
    """Run ``kalnav replay LOG --config CONFIG --out OUT --format FMT --force --quiet`` in a
    child process (:data:`_CHILD`); its completed process (stdout: the peak memory line)."""
    arguments = ["replay", str(log_path), "--config", str(config_path), "--out", str(out_dir), "--format", fmt,
                 "--force", "--quiet"]
    return subprocess.run([sys.executable, "-c", _CHILD, *arguments], check=True, capture_output=True, text=True,
                          env=env)


def reference_c(reference_dir: Path, work_dir: Path, passes: int = 5):
    """The reference C loop's JSON line (``run-reference.sh``: loop seconds of each pass,
    events, updates), or None when it is not there."""
    script = reference_dir / "run-reference.sh"
    if not script.is_file():
        return None
    env = dict(os.environ, BENCH_WORK=str(work_dir / "reference"))
    done = subprocess.run(["bash", str(script), str(passes)], check=True, capture_output=True, text=True, env=env)
    return json.loads(done.stdout.strip().splitlines()[-1])


class _Interleaved:
    """The reference C loop timed a few passes at a time around kalnav's loop passes: each
    run's pass times in ``runs``, and ``reference`` the first run's line with ``loop_s`` (and
    its median) of all runs, None when the reference is not there."""

    def __init__(self, reference_dir, work_dir, passes_per_run=3):
        self.reference_dir, self.work_dir, self.passes = reference_dir, work_dir, passes_per_run
        self.first = None
        self.runs = []

    def __call__(self):
        line = reference_c(self.reference_dir, self.work_dir, self.passes)
        if line is None:
            return
        self.first = line if self.first is None else self.first
        self.runs.append(list(line["loop_s"]))

    @property
    def reference(self):
        if self.first is None:
            return None
        loop_s = [seconds for run in self.runs for seconds in run]
        return self.first | {"loop_s": loop_s, "loop_median_s": float(np.median(loop_s))}


def compare_to_reference(loop, reference):
    """``(C best pass s, C measurement events/s, kalnav's slowdown)`` of the loop figures of
    :func:`time_loop` against the reference C loop's JSON line.

    The C loop's own events/s counts its 100 Hz predict ticks as events; the loops are compared
    on measurement events (the same 1-hour drive), i.e. by loop time, and by the same statistic,
    the best pass: the script's median is a noisy machine's (seen here at 0.111 s against a best
    of 0.066 s), and against kalnav's best it would flatter kalnav.
    """
    c_best_s = min(reference["loop_s"])
    c_rate = reference["n_update"] / c_best_s
    return c_best_s, c_rate, c_rate / loop["events_per_s"]


def paired_ratios(pass_s, events, runs, c_events):
    """kalnav's slowdown pass by pass, in time per measurement event: each loop pass
    ``pass_s[k]`` (over ``events``) against the best of the C passes run just before and just
    after it (``runs[k]`` and ``runs[k + 1]``, as :func:`time_loop` calls :class:`_Interleaved`;
    over ``c_events``: the C loop's workload is one hour whatever ``--hours``); empty without the
    reference's runs."""
    if len(runs) != len(pass_s) + 1:
        return []
    return [(seconds / events) / (min(runs[k] + runs[k + 1]) / c_events) for k, seconds in enumerate(pass_s)]


def run_bench(work_dir, hours=1.0, passes=3, reference_dir=None, report=print):
    """Run the benchmark and ``report`` each line of its account; returns the figures as a dict."""
    work_dir = Path(work_dir)
    log_path, config_path = build_workload(work_dir, hours)
    figures = {"hours": hours}
    interleaved = _Interleaved(Path(reference_dir), work_dir) if reference_dir else None
    figures["loop"] = loop = time_loop(log_path, config_path, passes, between=interleaved)
    report(f"workload: {hours:g} h, {loop['events']} measurement events, {loop['scalar_updates']} scalar updates")
    report(f"loop: {loop['loop_s']:.3f} s, {loop['events_per_s'] / 1e6:.2f} M events/s, "
           f"{loop['updates_per_s'] / 1e6:.2f} M updates/s (best of {passes})")
    figures["arithmetic"] = arithmetic = time_arithmetic(log_path, config_path, passes)
    for fmt in ("parquet", "csv"):
        figures[f"replay_{fmt}"] = whole = whole_replay(log_path, config_path, work_dir / f"out_{fmt}", fmt)
        report(f"whole replay ({fmt} out): {whole['wall_s']:.2f} s wall, {whole['peak_mib']:.0f} MiB peak")
    figures["compile_s"] = compile_s = compile_time(log_path, config_path, work_dir / "out_compile")
    report(f"first-run compile: {compile_s:.1f} s")
    reference = interleaved.reference if interleaved is not None else None
    if reference is None:
        report("reference C loop: not found (give --reference DIR, the shared/bench folder)")
    else:
        figures["reference_c"] = reference
        c_best_s, c_rate, ratio = compare_to_reference(loop, reference)
        figures["ratio_to_c"] = ratio
        paired = paired_ratios(loop["pass_s"], loop["events"], interleaved.runs, reference["n_update"])
        figures["ratio_to_c_by_pass"] = paired
        report(f"reference C loop: {c_best_s:.3f} s (best of {len(reference['loop_s'])}), "
               f"{c_rate / 1e6:.2f} M measurement events/s "
               f"({reference['n_events'] / c_best_s / 1e6:.2f} M/s counting its predict ticks); "
               f"kalnav loop is {ratio:.1f}x slower, best against best (target: within 2x)")
        if paired:
            report(f"pass by pass, against the C passes just before and after each: {np.median(paired):.1f}x "
                   f"slower (median; {min(paired):.1f}-{max(paired):.1f}x)")
    c_parts = reference_c_parts(work_dir) if reference is not None else None
    if c_parts is not None:
        figures["reference_c_parts"] = c_parts
    report(_time_account(loop, arithmetic, reference, c_parts))
    return figures


def _time_account(loop, arithmetic, reference, c_parts):
    """The report's line on where the loop's time goes (:func:`time_arithmetic`), with the C
    loop's figures beside when it was timed (the arithmetic's ratio to it per measurement event)."""
    whole_s = arithmetic["whole_s"]
    whole, spans, updates = f"{whole_s:.3f} s", f"{arithmetic['spans']} spans", ""
    if reference is not None:  # per measurement event: the C loop's workload is one hour whatever --hours
        ratio = (whole_s / loop["events"]) / (min(reference["loop_s"]) / reference["n_update"])
        whole += f", {ratio:.1f}x the C loop's best pass"
    if c_parts is not None:  # timed only beside the reference's line
        spans += f"; C {c_parts['predictions_s']:.3f} s over the {reference['n_predict']} ticks of its 1-hour workload"
        updates = f" (C {c_parts['updates_s']:.3f} s)"
    return (f"where the loop's time goes: the filter's arithmetic alone (the loop's prediction and update "
            f"functions over the same events, no ledger, output rows or checks) {whole}; its predictions alone "
            f"{arithmetic['predictions_s']:.3f} s ({spans}), its updates alone {arithmetic['updates_s']:.3f} s"
            f"{updates}; the loop's bookkeeping the other {loop['loop_s'] - whole_s:.3f} s of its best pass")
