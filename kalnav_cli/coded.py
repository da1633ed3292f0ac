"""Text columns held as integer codes into a tuple of labels (sensor names, fields, reasons).

A ledger of a 10-hour log has about ten million rows; as Python strings its four text columns
would cost more memory than everything else, and comparing them would dominate the summary.
"""

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class Coded:
    """A column of text as ``labels[codes[i]]``.

    Attributes
    ----------
    codes : numpy.ndarray of int, shape (n,)
        Index into ``labels`` of each row.
    labels : tuple of str
        The text of each code (a label may appear more than once).

    ``column == "gps"`` gives a boolean array, ``column[mask]`` a Coded column of the selected
    rows, and ``numpy.asarray(column)`` the text as an object array.
    """

    codes: np.ndarray
    labels: tuple

    def __len__(self):
        return len(self.codes)

    def __eq__(self, text):
        return self._rows_with([i for i, label in enumerate(self.labels) if label == text])

    def __ne__(self, text):
        return ~(self == text)

    __hash__ = None

    def __getitem__(self, rows):
        return Coded(self.codes[rows], self.labels)

    def __array__(self, dtype=None, copy=None):
        return self.strings()

    def strings(self) -> np.ndarray:
        """The column as an object array of str, shape (n,)."""
        return np.array(self.labels, dtype=object)[self.codes]

    def distinct(self) -> list:
        """The labels present, in order of first appearance."""
        codes, first = np.unique(self.codes, return_index=True)
        return list(dict.fromkeys(self.labels[code] for code in codes[np.argsort(first, kind="stable")]))

    def isin(self, texts) -> np.ndarray:
        """Boolean array: the rows whose text is one of ``texts``."""
        wanted = set(texts)
        return self._rows_with([i for i, label in enumerate(self.labels) if label in wanted])

    def _rows_with(self, matching) -> np.ndarray:
        """Boolean array: the rows whose code is one of ``matching`` (a few codes). One
        comparison per code: on a million int16 codes ``numpy.isin`` took 5-12 ms a call, the
        comparisons 0.1-0.2 ms (the summary and health verdict make about a hundred calls)."""
        rows = np.zeros(self.codes.shape, dtype=bool)
        for code in matching:
            rows |= self.codes == code
        return rows


def concatenate(columns) -> "Coded":
    """One Coded column from several with the same labels."""
    columns = list(columns)
    return Coded(np.concatenate([c.codes for c in columns]), columns[0].labels)


def isin(column, texts) -> np.ndarray:
    """Boolean array: the rows of ``column`` (Coded or an array of str) whose text is in ``texts``."""
    if isinstance(column, Coded):
        return column.isin(texts)
    return np.isin(column, list(texts))


def distinct(column) -> list:
    """The texts of ``column`` (Coded or an array of str) in order of first appearance."""
    if isinstance(column, Coded):
        return column.distinct()
    return list(dict.fromkeys(column))
