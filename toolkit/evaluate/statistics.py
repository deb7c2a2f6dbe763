"""Rates with their counts and a 95% Wilson score interval.

Every rate the toolkit reports carries n (trials), k (successes) and an
interval, so a reader can tell 19/20 from 950/1000.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

Z_95 = 1.959963984540054
# Bootstrap resamples drawn at a time: 500 x n indices, not 10,000 x n (96 MB for 600 pairs), so an
# evaluation's memory does not grow with its trials. Even, so that blocks draw the very numbers one
# draw of all would (numpy's bounded integers use 64-bit words two at a time within a call).
_RESAMPLE_BLOCK = 500


@dataclass(frozen=True)
class Rate:
    """k successes out of n trials."""

    k: int
    n: int

    @classmethod
    def of(cls, outcomes: Iterable[bool]) -> Rate:
        values = list(outcomes)
        return cls(k=sum(bool(v) for v in values), n=len(values))

    @classmethod
    def from_dict(cls, raw: Mapping[str, Any]) -> Rate:
        """The rate of a `to_dict` (as results files keep it)."""
        return cls(k=int(raw["k"]), n=int(raw["n"]))

    @property
    def value(self) -> float:
        return self.k / self.n if self.n else float("nan")

    def wilson95(self) -> tuple[float, float]:
        """The 95% Wilson score interval (well behaved at 0/n and n/n)."""
        return self.wilson(Z_95)

    def wilson(self, z: float) -> tuple[float, float]:
        """The Wilson score interval for the normal quantile `z` (1.96: two-sided 95%)."""
        if self.n == 0:
            return (float("nan"), float("nan"))
        p, n, z2 = self.value, self.n, z**2
        centre = (p + z2 / (2 * n)) / (1 + z2 / n)
        half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
        return (max(0.0, centre - half), min(1.0, centre + half))

    def to_dict(self) -> dict[str, float | int | list[float]]:
        low, high = self.wilson95()
        return {"rate": self.value, "k": self.k, "n": self.n, "wilson95": [low, high]}

    def __str__(self) -> str:
        if not self.n:
            return "  n/a (0/0)"
        low, high = self.wilson95()
        return f"{100 * self.value:5.1f}% ({self.k}/{self.n}, 95% CI {100 * low:.1f}-{100 * high:.1f})"


@dataclass(frozen=True)
class PairedComparison:
    """Two conditions on the same items (e.g. with vs without naming on the same instructions).

    n: paired items; a_only / b_only: items only A / only B succeeded on
    (the discordant pairs); difference: rate(B) - rate(A); interval: its
    95% paired bootstrap interval; p_value: McNemar's exact two-sided test.
    """

    n: int
    a_only: int
    b_only: int
    difference: float
    interval: tuple[float, float]
    p_value: float

    def to_dict(self) -> dict[str, float | int | list[float]]:
        return {
            "n": self.n,
            "a_only": self.a_only,
            "b_only": self.b_only,
            "difference": self.difference,
            "bootstrap95": list(self.interval),
            "mcnemar_p": self.p_value,
        }

    def __str__(self) -> str:
        if not self.n:
            return "n/a (no pairs)"
        low, high = self.interval
        return (
            f"{100 * self.difference:+.1f} points (95% CI {100 * low:+.1f} to {100 * high:+.1f}; "
            f"McNemar p = {self.p_value:.3g}; {self.b_only} won, {self.a_only} lost, n = {self.n})"
        )


def mcnemar_exact(a_only: int, b_only: int) -> float:
    """Two-sided exact McNemar p-value: a binomial test of the discordant pairs at 1/2."""
    n = a_only + b_only
    if n == 0:
        return 1.0
    k = min(a_only, b_only)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2**n
    return min(1.0, 2 * tail)


def paired_bootstrap(
    a: Sequence[bool], b: Sequence[bool], *, resamples: int = 10_000, seed: int = 0
) -> tuple[float, float]:
    """95% percentile interval of mean(b) - mean(a), resampling the pairs (seeded)."""
    import numpy as np

    if len(a) != len(b):
        raise ValueError(f"paired samples differ in length: {len(a)} and {len(b)}")
    if not a:
        return (float("nan"), float("nan"))
    diff = np.asarray(b, dtype=np.float64) - np.asarray(a, dtype=np.float64)
    rng = np.random.default_rng(seed)
    means = np.empty(resamples)
    for start in range(0, resamples, _RESAMPLE_BLOCK):
        rows = min(_RESAMPLE_BLOCK, resamples - start)
        means[start : start + rows] = diff[rng.integers(0, len(diff), size=(rows, len(diff)))].mean(axis=1)
    low, high = np.percentile(means, [2.5, 97.5])
    return (float(low), float(high))


def compare_paired(a: Sequence[bool], b: Sequence[bool], *, seed: int = 0) -> PairedComparison:
    """McNemar and a paired bootstrap interval for B against A on the same items."""
    if len(a) != len(b):
        raise ValueError(f"paired samples differ in length: {len(a)} and {len(b)}")
    a_only = sum(1 for x, y in zip(a, b, strict=True) if x and not y)
    b_only = sum(1 for x, y in zip(a, b, strict=True) if y and not x)
    n = len(a)
    difference = (sum(map(bool, b)) - sum(map(bool, a))) / n if n else float("nan")
    return PairedComparison(
        n=n,
        a_only=a_only,
        b_only=b_only,
        difference=difference,
        interval=paired_bootstrap(a, b, seed=seed),
        p_value=mcnemar_exact(a_only, b_only),
    )
