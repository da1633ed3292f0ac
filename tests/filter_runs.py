"""Helpers of the zero-velocity, failure and controller-track tests: a simulated drive replayed
through the loop (``prepare_replay`` + ``run_filter``), with its event records and its errors
against the truth."""

import functools
from dataclasses import dataclass

import numpy as np

from kalnav_cli.alterations import NO_ALTERATIONS
from kalnav_cli.config import load_config
from kalnav_cli.io.writers import write_table
from kalnav_cli.pipeline import prepare_replay, state_table
from kalnav_cli.replay import records
from kalnav_cli.replay.engine import run_filter
from kalnav_cli.replay.filter_events import filter_event_records
from kalnav_cli.sim import simulate
from kalnav_cli.truth import horizontal_error, state_errors


@functools.cache
def clean_drive(seed=0):
    """The clean simulated drive (180 s; stops at 0-5 s and about 59-75 s, and at the end)."""
    return simulate("clean", seed)


@dataclass
class Run:
    """A replay: the prepared inputs, run_filter's result, the states table and the records."""

    prepared: object
    out: dict
    states: dict
    records: list

    def ledger(self, sensor):
        """(time, reason name) of each ledger row of ``sensor``."""
        out, prepared = self.out, self.prepared
        event = out["ledger_event"]
        mine = prepared.loop_arguments[1][event] == prepared.sensors.names.index(sensor)
        reason = np.array(records.REASON_NAMES)[out["ledger_reason"][mine]]
        return prepared.loop_arguments[0][event[mine]], reason

    def reasons(self, sensor):
        """Ledger rows of ``sensor`` by reason name."""
        names, counts = np.unique(self.ledger(sensor)[1], return_counts=True)
        return dict(zip(names.tolist(), counts.tolist()))

    def kinds(self, *kinds):
        """The records of the given kinds."""
        return [record for record in self.records if record["kind"] in kinds]

    def horizontal_error(self, truth):
        """Horizontal position error against ``truth`` at each state row (m)."""
        return horizontal_error(state_errors(self.states, truth))


def replay_log(folder, log, overrides=(), alterations=NO_ALTERATIONS):
    """Write ``log`` (a simulated log's columns) to ``folder`` and replay it with the built-in
    config and ``overrides``."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "log.parquet"
    write_table(path, log, "parquet")
    prepared = prepare_replay([path], load_config(None, overrides), alterations=alterations)
    out = run_filter(*prepared.loop_arguments)
    states = state_table(out["state_t"], out["state_x"], out["state_P"], out["state_zupt"], out.get("state_ctrl"))
    return Run(prepared, out, states, filter_event_records(out, prepared.sensors.names))
