"""The one total order of events in a replay.

Events are sorted by, in turn: time stamp; the fixed priority of the sensor type (the order of
:data:`kalnav_cli.models.registry.SENSOR_TYPES`: encoder, doppler, steering, gyro, compass,
ahrs, gps, survey); the sensor name; the input file's position on the command line; the row
within that file. The sort is a stable lexicographic sort, so the order is fully determined by
the inputs and never by hash order or the wall clock. State rows at an output time are recorded
after every measurement with that same time stamp.
"""

import numpy as np


def event_order(t, sensor_rank, file_index, row_index):
    """Indices that put events into the total order above.

    Parameters
    ----------
    t : numpy.ndarray, shape (n,)
        Time stamps (s).
    sensor_rank : numpy.ndarray of int, shape (n,)
        Rank of each event's sensor by (type priority, sensor name).
    file_index, row_index : numpy.ndarray of int, shape (n,)
        Input file position and row within it.

    Returns
    -------
    numpy.ndarray of int, shape (n,)
    """
    # np.lexsort sorts by the last key first.
    return np.lexsort((row_index, file_index, sensor_rank, t))


def sensor_ranks(type_codes, names):
    """Rank of each sensor by (type code, name), shape (n_sensors,)."""
    order = sorted(range(len(names)), key=lambda i: (type_codes[i], names[i]))
    rank = np.empty(len(names), dtype=np.int64)
    rank[order] = np.arange(len(names))
    return rank
