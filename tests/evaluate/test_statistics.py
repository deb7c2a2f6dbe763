"""Rates carry n, k and a Wilson interval that behaves at the edges."""

from __future__ import annotations

import math

import pytest

from toolkit.evaluate.statistics import Rate


def test_rate_counts_and_value() -> None:
    rate = Rate.of([True, False, True, True])
    assert (rate.k, rate.n) == (3, 4) and rate.value == pytest.approx(0.75)


def test_wilson_interval_matches_a_known_value() -> None:
    # 171/300 (the paper's BR w/o naming): Wilson 95% is about 51.4%-62.5%.
    low, high = Rate(171, 300).wilson95()
    assert low == pytest.approx(0.5136, abs=5e-4) and high == pytest.approx(0.6247, abs=5e-4)


def test_wilson_interval_is_inside_zero_one_at_the_edges() -> None:
    low, high = Rate(20, 20).wilson95()
    assert high == 1.0 and 0.8 < low < 1.0
    low, high = Rate(0, 20).wilson95()
    assert low == 0.0 and 0.0 < high < 0.2


def test_empty_rate_is_nan_not_an_error() -> None:
    rate = Rate.of([])
    assert math.isnan(rate.value) and "n/a" in str(rate)
    assert rate.to_dict()["n"] == 0
