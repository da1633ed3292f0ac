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

Sums run in row order, chunk by chunk: deterministic, but not numpy's pairwise sums over whole
columns, so a mean can differ from ``numpy.mean`` of the ledger's column in its last digits.
numpy only.
"""

import math

import numpy as np

from kalnav_cli.replay import records

#: Row index that no row has: a field not yet seen.
_NEVER = np.iinfo(np.int64).max


class LedgerStats:
    """Statistics of the ledger rows added so far (see the module docstring).

    Parameters
    ----------
    sensor_names, field_names : tuple of str
        The labels of the ``sensor`` and ``field`` columns' codes.
    reason_names : tuple of str
        The labels of the ``reason`` codes (:data:`~kalnav_cli.replay.records.REASON_NAMES`).
    """

    def __init__(self, sensor_names, field_names, reason_names=records.REASON_NAMES):
        self.sensor_names, self.field_names = tuple(sensor_names), tuple(field_names)
        self.reason_names = tuple(reason_names)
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
        """Add the next ledger rows, in the ledger's (time) order.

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
            Labels other than this object's, or a sensor's times going backwards.
        """
        for name, labels in (("sensor", self.sensor_names), ("field", self.field_names),
                             ("reason", self.reason_names)):
            if tuple(rows[name].labels) != labels:
                raise ValueError(f"ledger statistics: {name} labels {rows[name].labels} instead of {labels}")
        m = len(rows["t"])
        if m == 0:
            return
        sensor = rows["sensor"].codes.astype(np.int64)
        reason = rows["reason"].codes.astype(np.int64)
        n_sensors, n_fields = self.field_first_row.shape
        pair = sensor * n_fields + rows["field"].codes
        self.by_reason += np.bincount(sensor * len(self.reason_names) + reason,
                                      minlength=self.by_reason.size).reshape(self.by_reason.shape)
        # the first row of each (sensor, field) not seen before: after the first chunks, none
        first_row = self.field_first_row.reshape(-1)
        for k in np.flatnonzero((self._per_pair(pair) > 0).reshape(-1) & (first_row == _NEVER)):
            first_row[k] = self.rows + int(np.argmax(pair == k))
        self._add_accepted(rows, sensor, pair)
        met = ((reason == records.ACCEPTED) | (reason == records.GATED)) & np.isfinite(rows["gate"])
        innovation = rows["innovation"][met]
        met_per_pair = self._per_pair(pair[met])
        self.gate_met += met_per_pair
        self.gate_sq_sum += self._per_pair(pair[met], innovation * innovation)
        self.gate_sigma_sum += self._per_pair(pair[met], rows["innovation_sigma"][met])
        # (one sensor at a time: numpy.minimum.at took 5 ms a chunk)
        for s in np.flatnonzero(met_per_pair.sum(axis=1)):
            self.gate_min[s] = min(self.gate_min[s], float(np.min(rows["gate"][met & (sensor == s)])))
        heard = reason != records.MISSING
        for s in np.flatnonzero(np.bincount(sensor[heard], minlength=n_sensors)):
            self._add_times(int(s), rows["t"][heard & (sensor == s)])
        self.rows += m

    def _add_accepted(self, rows, sensor, pair):
        """The accepted components' sums, and the accepted readings' NIS and dof."""
        accepted = rows["accepted"]
        innovation = rows["innovation"][accepted]
        self.accepted += self._per_pair(pair[accepted])
        self.innovation_sum += self._per_pair(pair[accepted], innovation)
        self.innovation_sq_sum += self._per_pair(pair[accepted], innovation * innovation)
        self.sigma_sum += self._per_pair(pair[accepted], rows["innovation_sigma"][accepted])
        reading = accepted & rows["first_of_reading"]
        n_sensors = self.readings_accepted.size
        self.readings_accepted += np.bincount(sensor[reading], minlength=n_sensors)
        self.nis_sum += np.bincount(sensor[reading], weights=rows["nis"][reading], minlength=n_sensors)
        # dof are small integers: their float sums are exact
        self.dof_sum += np.rint(np.bincount(sensor[reading], weights=rows["dof"][reading],
                                            minlength=n_sensors)).astype(np.int64)

    def _per_pair(self, pair, weights=None):
        """Counts (or sums of ``weights``) per (sensor, field), shape (n_sensors, n_fields)."""
        shape = self.field_first_row.shape
        sums = np.bincount(pair, weights=weights, minlength=shape[0] * shape[1]).reshape(shape)
        return sums if weights is not None else sums.astype(np.int64)

    def _add_times(self, s: int, times: np.ndarray):
        """The next times of sensor ``s``'s components: its first, last and longest gap."""
        if np.any(times[1:] < times[:-1]) or times[0] < self.last_t[s]:
            raise ValueError(f"ledger statistics: the times of sensor {self.sensor_names[s]!r} go backwards")
        if math.isnan(self.first_t[s]):
            self.first_t[s] = times[0]
        else:
            times = np.concatenate([self.last_t[s:s + 1], times])
        if times.size > 1:
            gaps = np.diff(times)
            i = int(np.argmax(gaps))
            # strictly longer: the first of equal gaps is kept
            if gaps[i] > self.gap_s[s]:
                self.gap_s[s], self.gap_from_t[s], self.gap_to_t[s] = gaps[i], times[i], times[i + 1]
        self.last_t[s] = times[-1]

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
        best = candidates[0]
        for candidate in candidates[1:]:
            if candidate[0] > best[0]:
                best = candidate
        return float(best[0]), float(best[1]), float(best[2]), True

    def _field(self, field: str) -> int:
        return self._stats.field_names.index(field)

    def _mean(self, sums, field: str) -> float:
        f = self._field(field)
        n = self._stats.accepted[self._s, f]
        return float(sums[self._s, f] / n) if n else math.nan
