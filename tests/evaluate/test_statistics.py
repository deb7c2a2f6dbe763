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


def test_mcnemar_exact_matches_known_values() -> None:
    from toolkit.evaluate.statistics import mcnemar_exact

    # 1 vs 9 discordant pairs: 2 * P(X <= 1), X ~ Bin(10, 1/2) = 2 * 11/1024.
    assert mcnemar_exact(1, 9) == pytest.approx(22 / 1024)
    assert mcnemar_exact(9, 1) == pytest.approx(22 / 1024)
    assert mcnemar_exact(5, 5) == 1.0 and mcnemar_exact(0, 0) == 1.0
    # 0 vs 6: 2 / 64.
    assert mcnemar_exact(0, 6) == pytest.approx(2 / 64)


def test_paired_bootstrap_brackets_the_difference_and_is_seeded() -> None:
    from toolkit.evaluate.statistics import compare_paired, paired_bootstrap

    a = [True] * 30 + [False] * 70
    b = [True] * 60 + [False] * 40  # the same 30 plus 30 more
    result = compare_paired(a, b)
    assert (result.n, result.a_only, result.b_only) == (100, 0, 30)
    assert result.difference == pytest.approx(0.30)
    low, high = result.interval
    # Paired differences are 0 or 1 with p = 0.3: the interval is about 0.3 +- 1.96 * sqrt(0.21 / 100).
    assert low == pytest.approx(0.21, abs=0.03) and high == pytest.approx(0.39, abs=0.03)
    assert result.p_value < 1e-8
    assert paired_bootstrap(a, b, seed=3) == paired_bootstrap(a, b, seed=3)
    with pytest.raises(ValueError, match="differ in length"):
        compare_paired(a, b[:10])


@pytest.mark.parametrize(("n", "resamples"), [(1, 10_000), (7, 10_000), (301, 10_000), (600, 1_001)])
def test_the_bootstrap_in_blocks_draws_what_one_draw_of_all_would(n: int, resamples: int) -> None:
    import numpy as np

    from toolkit.evaluate.statistics import paired_bootstrap

    rng = np.random.default_rng(n)
    a, b = list(rng.random(n) < 0.5), list(rng.random(n) < 0.6)
    diff = np.asarray(b, dtype=np.float64) - np.asarray(a, dtype=np.float64)
    draw = np.random.default_rng(4).integers(0, n, size=(resamples, n))
    low, high = np.percentile(diff[draw].mean(axis=1), [2.5, 97.5])
    assert paired_bootstrap(a, b, resamples=resamples, seed=4) == (float(low), float(high))
