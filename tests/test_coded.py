"""Coded text columns (:mod:`kalnav_cli.coded`) stand for their text."""

import numpy as np

from kalnav_cli.coded import Coded, concatenate

# "gps" appears twice among the labels: two codes stand for the same text
LABELS = ("encoder", "gps", "ahrs", "gps", "unused")


def test_the_text_of_each_row_and_chunks_joined():
    codes = np.random.default_rng(3).integers(0, 4, 1000).astype(np.int16)
    column = Coded(codes, LABELS)
    expected = np.array([LABELS[code] for code in codes], dtype=object)
    assert len(column) == 1000
    np.testing.assert_array_equal(column.strings(), expected)
    np.testing.assert_array_equal(np.asarray(column), expected)
    joined = concatenate([Coded(codes[:400], LABELS), Coded(codes[400:], LABELS)])
    assert joined.labels == LABELS
    np.testing.assert_array_equal(joined.strings(), expected)
