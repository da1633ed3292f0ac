"""Text columns held as integer codes into a tuple of labels (sensor names, fields, reasons).

A ledger of a 10-hour log has about ten million rows; as Python strings its four text columns
would cost more memory than everything else. The loop's chunks hand them on as codes to the run
writer (Parquet dictionaries) and the ledger statistics (:mod:`kalnav_cli.ledger_stats`).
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

    ``numpy.asarray(column)`` gives the text as an object array.
    """

    codes: np.ndarray
    labels: tuple

    def __len__(self):
        return len(self.codes)

    def __array__(self, dtype=None, copy=None):
        return self.strings()

    def strings(self) -> np.ndarray:
        """The column as an object array of str, shape (n,)."""
        return np.array(self.labels, dtype=object)[self.codes]


def concatenate(columns) -> "Coded":
    """One Coded column from several with the same labels."""
    columns = list(columns)
    return Coded(np.concatenate([c.codes for c in columns]), columns[0].labels)
