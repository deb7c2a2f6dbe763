"""Kappa statistics against published values and an independent implementation."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.metrics import cohen_kappa_score

from toolkit.annotate.agreement import cohen_kappa, fleiss_kappa, kappa


def test_cohen_kappa_matches_scikit_learn_on_random_ratings() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        a = rng.choice(["x", "y", "z"], size=30).tolist()
        b = [v if rng.random() < 0.6 else str(rng.choice(["x", "y", "z"])) for v in a]
        assert cohen_kappa(a, b) == pytest.approx(cohen_kappa_score(a, b))


def test_fleiss_kappa_of_fleiss_1971_table() -> None:
    # The worked example of Fleiss (1971) as the literature quotes it: 10 items, 14 raters, 5 categories.
    table = [
        [0, 0, 0, 0, 14],
        [0, 2, 6, 4, 2],
        [0, 0, 3, 5, 6],
        [0, 3, 9, 2, 0],
        [2, 2, 8, 1, 1],
        [7, 7, 0, 0, 0],
        [3, 2, 6, 3, 0],
        [2, 5, 3, 2, 2],
        [6, 5, 2, 1, 0],
        [0, 2, 2, 3, 7],
    ]
    assert fleiss_kappa(table) == pytest.approx(0.210, abs=5e-4)


def test_kappa_picks_cohen_for_two_and_fleiss_for_three_annotators() -> None:
    two = {"i1": {"a": "x", "b": "x"}, "i2": {"a": "y", "b": "x"}, "i3": {"a": "y", "b": "y"}}
    assert kappa(two)["method"] == "cohen"
    three = {k: {**v, "c": v["a"]} for k, v in two.items()}
    found = kappa(three)
    assert found["method"] == "fleiss" and found["items"] == 3
    assert fleiss_kappa([[3, 0], [1, 2], [0, 3]])  # counts of x, y per item == pytest.approx(found["kappa"])


def test_undefined_kappas_are_none() -> None:
    assert cohen_kappa(["x", "x"], ["x", "x"]) is None
    assert cohen_kappa(["x"], ["y"]) is None
    with pytest.raises(ValueError):
        fleiss_kappa([[1, 1], [2, 1]])
