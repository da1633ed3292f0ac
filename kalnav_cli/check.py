"""Golden regression checks of run folders against a committed baseline (``kalnav check``).

A baseline folder holds two files, a few hundred KB at most:

- ``golden.json``: ``format``, ``decimation_s``, ``files`` (sha256 of every top-level file of the
  run), ``provenance`` (kalnav version, config hash, inputs of the run's manifest), the run's
  ``summary``, ``state_statistics`` (min, max, mean and final value of every states column, for
  review) and ``accuracy`` (figures against a truth file, or null);
- ``states_decimated.parquet``: the run's state rows at the first row at or after every
  ``decimation_s`` (1 s), and the last row.

:func:`compare_run` checks exactly first: when every output file hashes as recorded, the run
passes. Otherwise it compares within tolerances (:func:`load_tolerances`): each states column
at the baseline's times (the run interpolated there, angles unwrapped, angle differences
wrapped), each sensor's accepted count, rejected counts by reason, mean NIS and innovation RMS
per field, and, when the baseline and the check both have truth, the accuracy figures. A figure
passes when ``|run - baseline| <= abs + rel * |baseline|``.
"""

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kalnav_cli.config import schema
from kalnav_cli.config.load import read_toml
from kalnav_cli.config.validate import validate_tables
from kalnav_cli.core.angles import wrap
from kalnav_cli.core.state import IS_ANGLE, STATE_NAMES, STATE_UNITS
from kalnav_cli.errors import LogFormatError, OutputError
from kalnav_cli.io import file_sha256, read_table, write_run
from kalnav_cli.summary import FIELD_DISPLAY
from kalnav_cli.run_folder import read_truth
from kalnav_cli.truth import covariance_matrices, horizontal_error, nees, state_errors

#: Version of the layout of golden.json.
BASELINE_FORMAT = 1
GOLDEN_FILE = "golden.json"
STATES_TABLE = "states_decimated"
BASELINE_FILES = (GOLDEN_FILE, f"{STATES_TABLE}.parquet")

#: Spacing of the baseline's state rows, s.
DECIMATION_S = 1.0

#: Tolerance file source named in messages when no file is given.
BUILTIN_TOLERANCES = "<built-in tolerances>"

_DEG = math.degrees(1.0)

#: Display unit and scale from SI, and the name of the absolute-tolerance key, of each SI unit.
_UNITS = {
    "m": ("m", 1.0, "abs_m"),
    "m/s": ("m/s", 1.0, "abs_mps"),
    "rad": ("deg", _DEG, "abs_deg"),
    "rad/s": ("deg/s", _DEG, "abs_degps"),
    "": ("", 1.0, "abs"),
}

#: The states columns of a run: name -> SI unit.
STATE_COLUMNS = {**dict(zip(STATE_NAMES, STATE_UNITS)), **{f"sigma_{n}": u for n, u in zip(STATE_NAMES, STATE_UNITS)}}

#: The states that are angles (compared with wrapped differences).
ANGLE_STATES = tuple(name for name, angle in zip(STATE_NAMES, IS_ANGLE) if angle)

#: Accuracy figures against truth: name -> SI unit.
ACCURACY_UNITS = {"horizontal_rms": "m", "horizontal_max": "m", "mean_nees": ""}

#: Default tolerances, (abs in display units or None for relative only, rel), by table name.
DEFAULT_TOLERANCES = {
    **{f"states.{n}": (0.05, 0.0) for n in ("x", "y", "z")},
    "states.v": (0.01, 0.0),
    **{f"states.{n}": (0.05, 0.0) for n in ("pitch", "roll")},
    "states.yaw": (0.1, 0.0),
    "states.wz": (0.05, 0.0),
    **{f"states.sigma_{n}": (0.005, 0.02) for n in ("x", "y", "z")},
    "states.sigma_v": (0.001, 0.02),
    **{f"states.sigma_{n}": (0.005, 0.02) for n in ("pitch", "roll", "yaw", "wz")},
    "sensors.accepted": (2.0, 0.001),
    "sensors.rejected": (2.0, 0.01),
    "sensors.mean_nis": (0.02, 0.01),
    "sensors.innovation_rms": (None, 0.01),
    "accuracy.horizontal_rms": (0.02, 0.02),
    "accuracy.horizontal_max": (0.1, 0.05),
    "accuracy.mean_nees": (0.1, 0.05),
}

_DOCS = {
    "states": "Each states column, compared at the baseline's times (angles in degrees).",
    "sensors": "Figures of every sensor of summary.json.",
    "accuracy": "Figures against the truth file (--truth).",
    "sensors.accepted": "Accepted measurement components.",
    "sensors.rejected": "Rejected components, for each reason.",
    "sensors.mean_nis": "Mean NIS of the accepted readings.",
    "sensors.innovation_rms": "RMS innovation of each field (relative only: the fields' units differ).",
    "accuracy.horizontal_rms": "RMS horizontal position error.",
    "accuracy.horizontal_max": "Largest horizontal position error.",
    "accuracy.mean_nees": "Mean NEES of the 8 states.",
}


def _si_unit(table_name: str) -> str:
    """SI unit of the figures of a tolerance table (sensor figures: counts, NIS, or relative only)."""
    group, name = table_name.split(".")
    return {"states": STATE_COLUMNS, "accuracy": ACCURACY_UNITS}.get(group, {}).get(name, "")


def _tolerance_table(name: str) -> schema.Table:
    abs_default, rel_default = DEFAULT_TOLERANCES[name]
    display, _, abs_key = _UNITS[_si_unit(name)]
    keys = (schema.Key("rel", schema.NUMBER, rel_default, "Relative tolerance: a fraction of |baseline|.",
                       "", schema.ge(0)),)
    if abs_default is not None:
        keys = (schema.Key(abs_key, schema.NUMBER, abs_default, "Absolute tolerance.", display, schema.ge(0)),) + keys
    return schema.Table(name, _DOCS.get(name, f"The states column {name.split('.')[1]}."), keys)


#: Tables of a tolerance file (every key optional).
TOLERANCE_TABLES = tuple(schema.Table(group, _DOCS[group], ()) for group in ("states", "sensors", "accuracy")) + tuple(
    _tolerance_table(name) for name in DEFAULT_TOLERANCES
)


@dataclass(frozen=True)
class Tolerance:
    """``|run - baseline| <= abs_si + rel * |baseline|`` (abs in SI units and radians)."""

    abs_si: float
    rel: float

    def limit(self, baseline):
        """The allowed difference at ``baseline`` (float or array)."""
        return self.abs_si + self.rel * np.abs(baseline)


def load_tolerances(path=None) -> dict:
    """The built-in tolerances, overridden by a TOML tolerance file.

    Parameters
    ----------
    path : str or Path or None
        Tables ``[states.<column>]``, ``[sensors.<figure>]`` and ``[accuracy.<figure>]`` with
        keys ``abs_<unit>`` (``abs_m``, ``abs_mps``, ``abs_deg``, ``abs_degps``; ``abs`` for
        counts and NIS) and ``rel``; keys left out keep their defaults.

    Returns
    -------
    dict
        Table name (``"states.x"``) -> :class:`Tolerance`.

    Raises
    ------
    ConfigError
        Unreadable file, unknown table or key, wrong type, negative tolerance (file and key named).
    """
    source = BUILTIN_TOLERANCES if path is None else str(path)
    document = {} if path is None else read_toml(path, source)
    values = validate_tables(document, TOLERANCE_TABLES, source)
    tolerances = {}
    for name in DEFAULT_TOLERANCES:
        _, scale, abs_key = _UNITS[_si_unit(name)]
        tolerances[name] = Tolerance(values[name].get(abs_key, 0.0) / scale, values[name]["rel"])
    return tolerances


@dataclass(frozen=True)
class Difference:
    """A figure that differs between the baseline and the run, in display units.

    Attributes
    ----------
    what : str
        ``"states.x at t = 12.000 s"``, ``"encoder mean_nis"``, ``"accuracy.horizontal_rms"``.
    baseline, run : float or None
        The values (None: absent on that side).
    tolerance : float
        The allowed difference at the baseline value.
    unit : str
        Display unit (m, m/s, deg, deg/s or "").
    ratio : float
        ``|run - baseline| / tolerance``; inf when a side is absent or the tolerance is 0.
    """

    what: str
    baseline: "float | None"
    run: "float | None"
    tolerance: float
    unit: str
    ratio: float

    @property
    def exceeded(self) -> bool:
        """True when the figure moved beyond its tolerance."""
        return self.ratio > 1.0


@dataclass(frozen=True)
class CheckResult:
    """Outcome of :func:`compare_run`.

    Attributes
    ----------
    exact : bool
        Every output file of the run hashes as recorded in the baseline.
    files : tuple of str
        The files that differ: ``"states.parquet"``, ``"x.csv (not in the baseline)"``.
    problems : tuple of str
        Regressions that are not a figure (missing sensors or columns, uncovered times).
    differences : tuple of Difference
        Every figure that moved, worst first.
    notes : tuple of str
        What else differs (config, inputs, version) and what was not compared.
    """

    exact: bool
    files: tuple
    problems: tuple
    differences: tuple
    notes: tuple

    @property
    def passed(self) -> bool:
        """True when the run matches the baseline exactly or within every tolerance."""
        return self.exact or not (self.problems or any(d.exceeded for d in self.differences))


def run_file_hashes(run_dir) -> dict:
    """sha256 of every top-level file of a run folder (hidden files and folders skipped), by name."""
    files = sorted(p for p in Path(run_dir).iterdir() if p.is_file() and not p.name.startswith("."))
    return {p.name: file_sha256(p) for p in files}


def _run_table(run_dir: Path, name: str) -> dict:
    """The table ``name`` of a run folder (Parquet or CSV) as column -> numpy array."""
    for extension in (".parquet", ".csv"):
        path = run_dir / f"{name}{extension}"
        if path.is_file():
            frame = read_table(path)
            return {column: frame[column].to_numpy() for column in frame.columns}
    raise LogFormatError(f"{run_dir}: no {name}.parquet or {name}.csv (not a kalnav run folder?)")


def _run_document(run_dir: Path, name: str) -> dict:
    """A JSON document of a run folder (summary.json, manifest.json)."""
    path = run_dir / name
    if not path.is_file():
        raise LogFormatError(f"{run_dir}: no {name} (not a kalnav run folder?)")
    return _json(path)


def _json(path: Path) -> dict:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise LogFormatError(f"{path}: cannot read as JSON: {exc}") from None


def accuracy(run_dir, truth_path) -> dict:
    """Accuracy of a run against a truth table (``kalnav simulate``'s truth.parquet).

    Returns
    -------
    dict
        ``truth_sha256`` and the figures of :data:`ACCURACY_UNITS` in SI units: RMS and largest
        horizontal error (m) and mean NEES of the 8 states, over the state rows.
    """
    run_dir = Path(run_dir)
    truth = read_truth(truth_path)
    errors = state_errors(_run_table(run_dir, "states"), truth)
    horizontal = horizontal_error(errors)
    return {
        "truth_sha256": file_sha256(truth_path),
        "horizontal_rms": float(np.sqrt(np.mean(horizontal**2))),
        "horizontal_max": float(np.max(horizontal)),
        # over the rows where NEES is defined (P positive definite)
        "mean_nees": float(np.nanmean(nees(errors, covariance_matrices(_run_table(run_dir, "covariance"))))),
    }


def decimated_rows(t: np.ndarray, step_s: float = DECIMATION_S) -> np.ndarray:
    """Indices of the first row at or after each multiple of ``step_s``, and of the last row."""
    # the 1e-9 absorbs rounding in time stamps such as 0.1 * 30
    bins = np.floor(np.asarray(t) / step_s + 1e-9)
    first = np.unique(bins, return_index=True)[1]
    return np.unique(np.append(first, len(t) - 1))


def write_baseline(run_dir, baseline_dir, truth_path=None) -> Path:
    """Write (or rewrite) a baseline folder from a run folder.

    Raises
    ------
    OutputError
        ``baseline_dir`` holds files other than a baseline's (it is never cleared then), or is
        the run folder.
    LogFormatError
        The run folder lacks its states table, summary or manifest.
    """
    run_dir, baseline_dir = Path(run_dir), Path(baseline_dir)
    if baseline_dir.is_dir():
        foreign = sorted(p.name for p in baseline_dir.iterdir() if p.name not in BASELINE_FILES)
        if foreign:
            raise OutputError(f"{baseline_dir}: not a baseline folder (holds {', '.join(foreign)}); "
                              "refusing to replace it")
    manifest = _run_document(run_dir, "manifest.json")
    states = _run_table(run_dir, "states")
    golden = {
        "format": BASELINE_FORMAT,
        "decimation_s": DECIMATION_S,
        "files": run_file_hashes(run_dir),
        "provenance": {
            "kalnav_version": manifest["kalnav_version"],
            "config_sha256": manifest["config_sha256"],
            "inputs": [{"path": f["path"], "sha256": f["sha256"]} for f in manifest["inputs"]],
        },
        "summary": _run_document(run_dir, "summary.json"),
        "state_statistics": {
            name: {"min": float(np.min(values)), "max": float(np.max(values)), "mean": float(np.mean(values)),
                   "final": float(values[-1])}
            for name, values in states.items() if name != "t"
        },
        "accuracy": None if truth_path is None else accuracy(run_dir, truth_path),
    }
    rows = decimated_rows(states["t"])
    table = {name: np.asarray(values[rows], dtype=float) for name, values in states.items()}
    inputs = [run_dir] + ([truth_path] if truth_path is not None else [])
    return write_run(baseline_dir, {STATES_TABLE: table}, {GOLDEN_FILE: golden}, force=True, input_paths=inputs)


#: The keys of golden.json besides ``format``, and the JSON types they hold.
BASELINE_KEYS = {"files": (dict,), "provenance": (dict,), "summary": (dict,), "accuracy": (dict, type(None))}


def read_baseline(baseline_dir) -> tuple:
    """``(golden, states)`` of a baseline folder; LogFormatError when it is not one."""
    baseline_dir = Path(baseline_dir)
    path = baseline_dir / GOLDEN_FILE
    if not path.is_file():
        raise LogFormatError(f"{baseline_dir}: no {GOLDEN_FILE} (not a baseline folder; make one with --update)")
    golden = _json(path)
    if not isinstance(golden, dict):
        raise LogFormatError(f"{path}: expected a JSON object, got {type(golden).__name__}")
    if golden.get("format") != BASELINE_FORMAT:
        raise LogFormatError(f"{path}: format {golden.get('format')!r}, expected {BASELINE_FORMAT}")
    for key, kinds in BASELINE_KEYS.items():
        if key not in golden:
            raise LogFormatError(f"{path}: missing key {key!r} (remake the baseline with --update)")
        if not isinstance(golden[key], kinds):
            raise LogFormatError(f"{path}: key {key!r}: expected {' or '.join(k.__name__ for k in kinds)}, got "
                                 f"{type(golden[key]).__name__}")
    frame = read_table(baseline_dir / f"{STATES_TABLE}.parquet")
    return golden, {column: frame[column].to_numpy() for column in frame.columns}


def compare_run(run_dir, baseline_dir, tolerances: dict, truth_path=None) -> CheckResult:
    """Check a run folder against a baseline folder (see the module docstring).

    Parameters
    ----------
    run_dir, baseline_dir : str or Path
    tolerances : dict
        As returned by :func:`load_tolerances`.
    truth_path : str or Path, optional
        Truth table; accuracy is compared when the baseline has accuracy too.
    """
    run_dir = Path(run_dir)
    golden, base_states = read_baseline(baseline_dir)
    summary = _run_document(run_dir, "summary.json")
    manifest = _run_document(run_dir, "manifest.json")
    files = tuple(_file_changes(golden["files"], run_file_hashes(run_dir)))
    if not files:
        return CheckResult(True, (), (), (), ())
    problems, differences = _compare_states(base_states, _run_table(run_dir, "states"), tolerances)
    sensor_problems, sensor_differences = _compare_sensors(golden["summary"]["sensors"], summary["sensors"], tolerances)
    notes = _provenance_notes(golden["provenance"], manifest)
    if golden["accuracy"] is not None and truth_path is not None:
        run_accuracy = accuracy(run_dir, truth_path)
        if run_accuracy["truth_sha256"] != golden["accuracy"]["truth_sha256"]:
            notes.append(f"the truth file {truth_path} differs from the baseline's")
        differences += _compare_accuracy(golden["accuracy"], run_accuracy, tolerances)
    elif golden["accuracy"] is not None:
        notes.append("accuracy not compared: the baseline has it, give the truth file with --truth")
    elif truth_path is not None:
        notes.append("accuracy not compared: the baseline has none (rewrite it with --update --truth)")
    differences += sensor_differences
    differences.sort(key=lambda d: (-d.ratio, d.what))
    return CheckResult(False, files, tuple(problems + sensor_problems), tuple(differences), tuple(notes))


def _file_changes(recorded: dict, hashes: dict):
    for name in sorted(set(recorded) | set(hashes)):
        if name not in hashes:
            yield f"{name} (not in the run)"
        elif name not in recorded:
            yield f"{name} (not in the baseline)"
        elif recorded[name] != hashes[name]:
            yield name


def _files_text(files) -> str:
    return ", ".join(f"{f['path']} (sha256 {f['sha256'][:12]})" for f in files)


def _provenance_notes(recorded: dict, manifest: dict) -> list:
    notes = []
    if manifest["config_sha256"] != recorded["config_sha256"]:
        notes.append(f"the effective config differs from the baseline's (sha256 {manifest['config_sha256'][:12]} "
                     f"vs {recorded['config_sha256'][:12]})")
    inputs = [{"path": f["path"], "sha256": f["sha256"]} for f in manifest["inputs"]]
    if [f["sha256"] for f in inputs] != [f["sha256"] for f in recorded["inputs"]]:
        notes.append(f"the input files differ from the baseline's: {_files_text(inputs)} vs "
                     f"{_files_text(recorded['inputs'])}")
    if manifest["kalnav_version"] != recorded["kalnav_version"]:
        notes.append(f"kalnav {manifest['kalnav_version']} (baseline: {recorded['kalnav_version']})")
    return notes


def _ratio(difference, limit):
    """|difference| / limit elementwise: 0 where equal, inf where the difference is NaN or the limit 0."""
    difference, limit = np.atleast_1d(difference), np.atleast_1d(limit)
    size = np.abs(difference)
    ratio = np.divide(size, limit, out=np.where(size > 0, np.inf, 0.0), where=limit > 0)
    return np.where(np.isnan(difference), np.inf, ratio)


def _difference(what, baseline_si, run_si, tolerance: Tolerance, display: tuple) -> "Difference | None":
    """A Difference of two scalar figures (None when equal); ``None`` values are absent figures.

    ``display`` is the (unit, scale from SI) pair the figure is shown in.
    """
    if baseline_si == run_si:
        return None
    unit, scale = display
    if baseline_si is None or run_si is None:
        shown = [None if v is None else v * scale for v in (baseline_si, run_si)]
        return Difference(what, shown[0], shown[1], 0.0, unit, math.inf)
    limit = tolerance.limit(baseline_si)
    return Difference(what, baseline_si * scale, run_si * scale, float(limit) * scale, unit,
                      float(_ratio(run_si - baseline_si, limit)[0]))


def _interpolated(t, t_run, values, angle: bool):
    """A run column at times ``t``; angles are unwrapped first, so no false +-pi jumps appear,
    and taken as they are at the run's own times (a round trip through the unwrapped series,
    ``v + 2 pi k``, would round them by up to 1e-15 rad)."""
    if not angle:
        return np.interp(t, t_run, values)
    out = np.interp(t, t_run, np.unwrap(values))
    i = np.minimum(np.searchsorted(t_run, t), len(t_run) - 1)
    own = t_run[i] == t
    out[own] = values[i[own]]
    return out


def _compare_states(base: dict, run: dict, tolerances: dict) -> tuple:
    problems, differences = [], []
    t_base, t_run = base["t"], run["t"]
    covered = (t_base >= t_run[0] - 1e-9) & (t_base <= t_run[-1] + 1e-9)
    if not covered.all():
        problems.append(f"the run's states cover t = {t_run[0]:.3f} to {t_run[-1]:.3f} s, the baseline's "
                        f"{t_base[0]:.3f} to {t_base[-1]:.3f} s: {int(np.sum(~covered))} baseline rows not compared")
    t = t_base[covered]
    missing = [name for name in STATE_COLUMNS if name not in run]
    if missing:
        problems.append(f"the run's states table lacks the columns {', '.join(missing)}")
    for name, si_unit in STATE_COLUMNS.items():
        if name in missing:
            continue
        angle = name in ANGLE_STATES
        baseline = base[name][covered]
        moved = _interpolated(t, t_run, run[name], angle) - baseline
        if angle:
            moved = wrap(moved)
        ratio = _ratio(moved, tolerances[f"states.{name}"].limit(baseline))
        k = int(np.argmax(ratio))
        if ratio[k] == 0.0:
            continue
        unit, scale, _ = _UNITS[si_unit]
        limit = float(tolerances[f"states.{name}"].limit(baseline[k]))
        differences.append(Difference(f"states.{name} at t = {t[k]:.3f} s", baseline[k] * scale,
                                      (baseline[k] + moved[k]) * scale, limit * scale, unit, float(ratio[k])))
    return problems, differences


def _compare_sensors(base: dict, run: dict, tolerances: dict) -> tuple:
    problems = [f"sensor '{n}' is in the baseline but not in the run" for n in base if n not in run]
    problems += [f"sensor '{n}' is in the run but not in the baseline" for n in run if n not in base]
    differences = []
    for name in (n for n in base if n in run):
        b, r = base[name], run[name]
        plain = ("", 1.0)
        figures = [("accepted", b["accepted"], r["accepted"], "sensors.accepted", plain)]
        for reason in dict.fromkeys([*b["rejected"], *r["rejected"]]):
            figures.append((f"rejected {reason}", b["rejected"].get(reason, 0), r["rejected"].get(reason, 0),
                            "sensors.rejected", plain))
        figures.append(("mean_nis", b["mean_nis"], r["mean_nis"], "sensors.mean_nis", plain))
        for field in dict.fromkeys([*b["fields"], *r["fields"]]):
            rms = [side["fields"].get(field, {}).get("innovation_rms") for side in (b, r)]
            figures.append((f"innovation_rms {field}", *rms, "sensors.innovation_rms", FIELD_DISPLAY[field]))
        for figure, base_value, run_value, table, display in figures:
            found = _difference(f"{name} {figure}", base_value, run_value, tolerances[table], display)
            if found is not None:
                differences.append(found)
    return problems, differences


def _compare_accuracy(base: dict, run: dict, tolerances: dict) -> list:
    found = (_difference(f"accuracy.{name}", base[name], run[name], tolerances[f"accuracy.{name}"], _UNITS[unit][:2])
             for name, unit in ACCURACY_UNITS.items())
    return [d for d in found if d is not None]


def _value(value, unit: str) -> str:
    return "-" if value is None else f"{value:.6g}{' ' + unit if unit else ''}"


def check_report(result: CheckResult, run_dir, baseline_dir, listed: int = 12) -> str:
    """A short readable account of a check: what moved and by how much, worst first.

    Every figure beyond its tolerance is listed, then up to ``listed`` of those that moved
    within it.
    """
    head = f"kalnav check: {run_dir} against {baseline_dir}"
    if result.exact:
        return f"{head}: pass (every output file is byte-identical to the baseline's)\n"
    lines = [head, f"  not byte-identical: {', '.join(result.files)}"]
    lines += [f"  note: {note}" for note in result.notes]
    lines += [f"  REGRESSION: {problem}" for problem in result.problems]
    beyond = [d for d in result.differences if d.exceeded]
    within = [d for d in result.differences if not d.exceeded]
    shown = beyond + within[:listed]
    if shown:
        lines.append(f"  {'figure':<34} {'baseline':>16} {'run':>16} {'difference':>14} {'tolerance':>14}  x tol")
    for d in shown:
        moved = "-" if d.baseline is None or d.run is None else f"{d.run - d.baseline:+.3g}"
        flag = "  BEYOND" if d.exceeded else ""
        lines.append(f"  {d.what:<34} {_value(d.baseline, d.unit):>16} {_value(d.run, d.unit):>16} {moved:>14} "
                     f"{_value(d.tolerance, d.unit):>14}  {d.ratio:.3g}{flag}")
    if len(within) > listed:
        lines.append(f"  ... and {len(within) - listed} more figures moved within their tolerances")
    if result.passed:
        lines.append(f"kalnav check: pass within tolerances ({len(within)} figures moved, none beyond its tolerance)")
    else:
        lines.append(f"kalnav check: REGRESSION: {len(beyond)} figure(s) beyond tolerance, "
                     f"{len(result.problems)} other problem(s)")
    return "\n".join(lines) + "\n"
