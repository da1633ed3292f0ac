"""Reading a run folder (``kalnav replay --out``) and a truth table, for ``kalnav plot`` and
``kalnav evaluate``.

Tables are read with :func:`kalnav_cli.io.read_table` (Parquet or CSV, whichever the run has)
and handed on as dicts of 1-D numpy arrays. numpy only here (pandas stays in :mod:`kalnav_cli.io`),
and nothing of :mod:`kalnav_cli.plots`: evaluating a run does not load matplotlib.
"""

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kalnav_cli.core.state import STATE_NAMES, UPPER_TRIANGLE, covariance_column
from kalnav_cli.errors import LogFormatError
from kalnav_cli.io import read_table
from kalnav_cli.io.writers import TABLE_EXTENSIONS

#: Columns each table must have (others, such as a ``zupt`` flag, are kept as they are).
REQUIRED_COLUMNS = {
    "states": ("t", *STATE_NAMES, *(f"sigma_{name}" for name in STATE_NAMES)),
    "covariance": ("t", *(covariance_column(i, j) for i, j in UPPER_TRIANGLE)),
    "residuals": (
        "t", "sensor", "type", "field", "z", "innovation", "innovation_sigma", "nis", "dof", "gate",
        "accepted", "reason", "file_index", "source_row",
    ),
    "truth": ("t", *STATE_NAMES),
}

#: Tables whose required columns must be finite numbers on every row (a replay and
#: ``kalnav simulate`` write them so).
FINITE_TABLES = ("states", "covariance", "truth")

#: The JSON documents of a run folder.
DOCUMENTS = ("summary.json", "manifest.json")


@dataclass(frozen=True)
class RunData:
    """A run folder's tables and documents, and optionally a truth table.

    Attributes
    ----------
    run_dir : Path
    states, covariance, residuals : dict of str -> numpy.ndarray
        The output tables (SI units, radians); covariance rows are the state rows.
    summary, manifest : dict
        ``summary.json`` and ``manifest.json``.
    truth : dict of str -> numpy.ndarray or None
        Truth table (``kalnav simulate``'s ``truth``), time strictly increasing.
    truth_path : Path or None
    sources : tuple of Path
        Every file read (an output folder must not replace any of them).
    """

    run_dir: Path
    states: dict
    covariance: dict
    residuals: dict
    summary: dict
    manifest: dict
    truth: dict
    truth_path: Path
    sources: tuple

    @property
    def wheelbase_m(self):
        """``config.vehicle.wheelbase_m`` of the manifest, or None."""
        return self.manifest.get("config", {}).get("vehicle", {}).get("wheelbase_m")


def _table_path(run_dir: Path, name: str) -> Path:
    found = [run_dir / f"{name}{ext}" for ext in TABLE_EXTENSIONS.values() if (run_dir / f"{name}{ext}").is_file()]
    if not found:
        listed = " or ".join(f"{name}{ext}" for ext in TABLE_EXTENSIONS.values())
        raise LogFormatError(f"{run_dir}: no {name} table ({listed}); is it a kalnav replay output folder?")
    if len(found) > 1:
        raise LogFormatError(f"{run_dir}: holds both {found[0].name} and {found[1].name}; keep one")
    return found[0]


def read_columns(path: Path, kind: str) -> dict:
    """A table as column name -> numpy array, checked for the columns of ``kind``.

    Raises
    ------
    LogFormatError
        Unreadable file, a missing column, or no rows; for the states and covariance tables, a
        required column that is not numbers or not finite on a row (a replay writes them finite:
        such a table was changed since; a truth table likewise).
    """
    frame = read_table(path)
    missing = [c for c in REQUIRED_COLUMNS[kind] if c not in frame.columns]
    if missing:
        raise LogFormatError(f"{path}: missing column(s) {', '.join(repr(c) for c in missing)}")
    if len(frame) == 0:
        raise LogFormatError(f"{path}: no rows")
    columns = {name: frame[name].to_numpy() for name in frame.columns}
    if kind in FINITE_TABLES:
        for name in REQUIRED_COLUMNS[kind]:
            column = columns[name]
            if column.dtype.kind not in "iuf":
                raise LogFormatError(f"{path}: column {name!r}: expected numbers, got {column.dtype} values")
            bad = np.flatnonzero(~np.isfinite(column))
            if bad.size:
                raise LogFormatError(f"{path}: row {bad[0] + 1}: column {name!r}: not a finite number "
                                     f"({column[bad[0]]}); {bad.size} such row(s)")
    return columns


def _read_json(path: Path) -> dict:
    if not path.is_file():
        raise LogFormatError(f"{path.parent}: no {path.name}; is it a kalnav replay output folder?")
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise LogFormatError(f"{path}: cannot read as JSON: {exc}") from None
    if not isinstance(document, dict):
        raise LogFormatError(f"{path}: expected a JSON object")
    return document


def read_truth(path) -> dict:
    """A truth table (t and the eight states), time strictly increasing.

    Raises
    ------
    LogFormatError
        Unreadable, missing columns, or time not strictly increasing (the row is named).
    """
    path = Path(path)
    if not path.is_file():
        raise LogFormatError(f"{path}: no such truth file")
    truth = read_columns(path, "truth")
    bad = np.flatnonzero(~(np.diff(truth["t"]) > 0))
    if bad.size:
        raise LogFormatError(f"{path}: row {bad[0] + 2}: column 't' does not increase")
    return truth


def load_run(run_dir, truth=None) -> RunData:
    """Read a run folder, and a truth table when given.

    Parameters
    ----------
    run_dir : str or Path
        Output folder of ``kalnav replay``.
    truth : str or Path or None
        Truth table (Parquet or CSV) from ``kalnav simulate``.

    Raises
    ------
    LogFormatError
        A missing folder, table or document, a missing column, or covariance rows that are not
        the state rows; the message names the file.
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise LogFormatError(f"{run_dir}: no such run folder")
    paths = {name: _table_path(run_dir, name) for name in ("states", "covariance", "residuals")}
    tables = {name: read_columns(path, name) for name, path in paths.items()}
    if not np.array_equal(tables["covariance"]["t"], tables["states"]["t"]):
        raise LogFormatError(f"{paths['covariance']}: its rows are not those of {paths['states'].name} (column 't')")
    summary, manifest = (_read_json(run_dir / name) for name in DOCUMENTS)
    sources = (*paths.values(), *(run_dir / name for name in DOCUMENTS))
    truth_path = None if truth is None else Path(truth)
    truth_table = None if truth_path is None else read_truth(truth_path)
    sources += () if truth_path is None else (truth_path,)
    return RunData(run_dir, tables["states"], tables["covariance"], tables["residuals"], summary, manifest,
                   truth_table, truth_path, sources)
