"""Run-long statistics of the residual ledger, gathered chunk by chunk as the replay goes.

The summary (:mod:`kalnav_cli.summary`) and the health verdict (:mod:`kalnav_cli.health`) read
these instead of the ledger's rows, so a replay holds no ledger column over the run (a 10-hour
log has 10 M ledger rows; the columns the summary and the verdict read took 490 MB, and
selecting them per sensor made the verdict the replay's peak of memory). Gathered:

* per sensor: its components by reason; its accepted readings (the first component of each:
  the ledger repeats a reading's NIS on every component), their NIS and dof summed;
* per sensor and field: the row where the field first appears; the accepted components and
  the sums of their innovations, squared innovations and innovation sigmas; the components
  that met the gate (accepted or gated, with a finite gate) and the sums of their squared
  innovations and innovation sigmas;
* per sensor: the smallest gate met, and the times of its components (every reason but
  ``missing``): the first, the last, and the longest gap between two, first found first.

Sums run in row order (one compiled pass a chunk, :mod:`kalnav_cli.replay.ledger_sums`):
deterministic, but not numpy's pairwise sums over whole columns, so a mean can differ from
``numpy.mean`` of the ledger's column in its last digits.
"""

import math

import numpy as np

from kalnav_cli.replay import records
from kalnav_cli.replay.ledger_sums import accumulate_ledger

#: Row index that no row has: a field not yet seen.
_NEVER = np.iinfo(np.int64).max

#: The dtype of each column the compiled pass reads (one dtype each: one compiled signature).
_ROW_DTYPES = {"accepted": bool, "innovation": np.float64, "innovation_sigma": np.float64, "nis": np.float64,
               "gate": np.float64, "dof": np.int64, "first_of_reading": bool, "t": np.float64}


class LedgerStats:
    """Statistics of the ledger rows added so far (see the module docstring).

    Parameters
    ----------
    sensor_names, field_names : tuple of str
        The labels of the ``sensor`` and ``field`` columns' codes. The ``reason`` codes are
        those of :mod:`~kalnav_cli.replay.records` (the compiled pass tests them by value).
    """

    def __init__(self, sensor_names, field_names):
        self.sensor_names, self.field_names = tuple(sensor_names), tuple(field_names)
        self.reason_names = records.REASON_NAMES
        n_sensors, n_fields = len(self.sensor_names), len(self.field_names)
        pair = (n_sensors, n_fields)
        self.rows = 0
        self.by_reason = np.zeros((n_sensors, len(self.reason_names)), np.int64)
        self.field_first_row = np.full(pair, _NEVER, np.int64)
        self.accepted = np.zeros(pair, np.int64)
        self.innovation_sum, self.innovation_sq_sum, self.sigma_sum = np.zeros(pair), np.zeros(pair), np.zeros(pair)
        self.readings_accepted = np.zeros(n_sensors, np.int64)
        self.nis_sum, self.dof_sum = np.zeros(n_sensors), np.zeros(n_sensors, np.int64)
        self.gate_met = np.zeros(pair, np.int64)
        self.gate_sq_sum, self.gate_sigma_sum = np.zeros(pair), np.zeros(pair)
        self.gate_min = np.full(n_sensors, np.inf)
        self.first_t, self.last_t = np.full(n_sensors, np.nan), np.full(n_sensors, np.nan)
        self.gap_s = np.zeros(n_sensors)
        self.gap_from_t, self.gap_to_t = np.full(n_sensors, np.nan), np.full(n_sensors, np.nan)

    def add(self, rows: dict):
        """Add the next ledger rows, in the ledger's (time) order
        (:func:`~kalnav_cli.replay.ledger_sums.accumulate_ledger`).

        Parameters
        ----------
        rows : dict
            Columns of one chunk of residual rows, shape (m,) each: ``t`` (s), ``sensor``,
            ``field``, ``reason`` (:class:`~kalnav_cli.coded.Coded`, with this object's labels),
            ``accepted`` (bool), ``innovation``, ``innovation_sigma``, ``nis``, ``dof``, ``gate``
            and ``first_of_reading`` (bool: the first component of its reading).

        Raises
        ------
        ValueError
            Labels other than this object's, or a sensor's times going backwards (the
            statistics are then incomplete).
        """
        for name, labels in (("sensor", self.sensor_names), ("field", self.field_names),
                             ("reason", self.reason_names)):
            if tuple(rows[name].labels) != labels:
                raise ValueError(f"ledger statistics: {name} labels {rows[name].labels} instead of {labels}")
        sensor, field, reason = (np.asarray(rows[name].codes, np.int64) for name in ("sensor", "field", "reason"))
        c = {name: np.asarray(rows[name], dtype) for name, dtype in _ROW_DTYPES.items()}
        backwards = accumulate_ledger(
            sensor, field, reason, c["accepted"], c["innovation"], c["innovation_sigma"], c["nis"], c["gate"], c["dof"],
            c["first_of_reading"], c["t"], self.rows, _NEVER, self.by_reason, self.field_first_row, self.accepted,
            self.innovation_sum, self.innovation_sq_sum, self.sigma_sum, self.readings_accepted, self.nis_sum,
            self.dof_sum, self.gate_met, self.gate_sq_sum, self.gate_sigma_sum, self.gate_min, self.first_t,
            self.last_t, self.gap_s, self.gap_from_t, self.gap_to_t,
        )
        if backwards:
            raise ValueError(f"ledger statistics: the times of sensor {self.sensor_names[backwards - 1]!r} go backwards")
        self.rows += len(sensor)

    def sensor(self, name: str) -> "SensorStats":
        """The statistics of one sensor."""
        return SensorStats(self, self.sensor_names.index(name))


class SensorStats:
    """One sensor's rows of :class:`LedgerStats`, read as counts, means and gaps."""

    def __init__(self, stats: LedgerStats, index: int):
        self._stats, self._s = stats, index

    @property
    def components(self) -> int:
        """Ledger rows of the sensor."""
        return int(self._stats.by_reason[self._s].sum())

    def count(self, reason: str) -> int:
        """Components with the given reason."""
        return int(self._stats.by_reason[self._s, self._stats.reason_names.index(reason)])

    @property
    def fields(self) -> list:
        """The fields present, in order of first appearance."""
        first = self._stats.field_first_row[self._s]
        present = [f for f in np.argsort(first, kind="stable") if first[f] != _NEVER]
        return [self._stats.field_names[f] for f in present]

    def accepted(self, field: str = None) -> int:
        """Accepted components (of one field, or all)."""
        row = self._stats.accepted[self._s]
        return int(row.sum() if field is None else row[self._field(field)])

    def innovation_mean(self, field: str) -> float:
        """Mean innovation of the accepted components of ``field`` (SI units, rad); NaN for none."""
        return self._mean(self._stats.innovation_sum, field)

    def innovation_rms(self, field: str) -> float:
        """RMS innovation of the accepted components of ``field``; NaN for none."""
        return math.sqrt(self._mean(self._stats.innovation_sq_sum, field))

    def sigma_mean(self, field: str) -> float:
        """Mean innovation sigma of the accepted components of ``field``; NaN for none."""
        return self._mean(self._stats.sigma_sum, field)

    @property
    def readings_accepted(self) -> int:
        """Accepted readings (one per reading, whatever its number of components)."""
        return int(self._stats.readings_accepted[self._s])

    @property
    def nis_sum(self) -> float:
        """Sum of the accepted readings' NIS."""
        return float(self._stats.nis_sum[self._s])

    @property
    def dof_sum(self) -> int:
        """Sum of the accepted readings' degrees of freedom."""
        return int(self._stats.dof_sum[self._s])

    def gate_ratios(self) -> list:
        """Per field whose components met a finite gate (accepted or gated): RMS innovation
        over mean innovation sigma."""
        stats, s = self._stats, self._s
        n = stats.gate_met[s]
        return [math.sqrt(stats.gate_sq_sum[s, f] / n[f]) / (stats.gate_sigma_sum[s, f] / n[f])
                for f in np.flatnonzero(n)]

    @property
    def gate_min(self) -> float:
        """The smallest finite gate a component met (inf: none)."""
        return float(self._stats.gate_min[self._s])

    def longest_silence(self, span) -> tuple:
        """``(gap (s), from (s), to (s), heard)``: the longest interval without a component
        (any reason but ``missing``) in ``span = (start, end)``, the start and end included,
        the first of equal ones; ``heard`` False when the sensor has no such component (the
        gap is then the whole span)."""
        stats, s = self._stats, self._s
        start, end = span
        if math.isnan(stats.first_t[s]):
            return end - start, start, end, False
        candidates = [(stats.first_t[s] - start, start, stats.first_t[s])]
        if not math.isnan(stats.gap_from_t[s]):
            candidates.append((stats.gap_s[s], stats.gap_from_t[s], stats.gap_to_t[s]))
        candidates.append((end - stats.last_t[s], stats.last_t[s], end))
        # max keeps the first of equal gaps
        gap, gap_from, gap_to = max(candidates, key=lambda candidate: candidate[0])
        return float(gap), float(gap_from), float(gap_to), True

    def _field(self, field: str) -> int:
        return self._stats.field_names.index(field)

    def _mean(self, sums, field: str) -> float:
        f = self._field(field)
        n = self._stats.accepted[self._s, f]
        return float(sums[self._s, f] / n) if n else math.nan
