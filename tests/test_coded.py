"""Coded text columns (:mod:`kalnav_cli.coded`) compare like the text they stand for."""

import numpy as np
import pytest

from kalnav_cli.coded import Coded, concatenate, distinct, isin

# "gps" appears twice among the labels: two codes stand for the same text
LABELS = ("encoder", "gps", "ahrs", "gps", "unused")


@pytest.fixture
def column():
    codes = np.random.default_rng(3).integers(0, 4, 1000).astype(np.int16)
    return Coded(codes, LABELS)


@pytest.mark.parametrize("text", ["encoder", "gps", "ahrs", "unused", "absent"])
def test_equality_matches_the_text_compared_as_strings(column, text):
    strings = column.strings()
    np.testing.assert_array_equal(column == text, strings == text)
    np.testing.assert_array_equal(column != text, strings != text)
    assert (column == text).dtype == bool and (column == text).shape == (1000,)


@pytest.mark.parametrize("texts", [[], ["gps"], ["encoder", "gps"], ["ahrs", "absent"], ["unused"]])
def test_isin_matches_the_text_compared_as_strings(column, texts):
    expected = np.isin(column.strings(), texts)
    np.testing.assert_array_equal(column.isin(texts), expected)
    np.testing.assert_array_equal(isin(column, texts), expected)
    np.testing.assert_array_equal(isin(column.strings(), texts), expected)


def test_selection_concatenation_and_distinct_keep_the_text(column):
    first, second = column[:400], column[400:]
    joined = concatenate([first, second])
    np.testing.assert_array_equal(joined.strings(), column.strings())
    assert distinct(column) == list(dict.fromkeys(column.strings()))
    assert distinct(column[column == "gps"]) == ["gps"]
