"""Rates with their counts and a 95% Wilson score interval.

Every rate the toolkit reports carries n (trials), k (successes) and an
interval, so a reader can tell 19/20 from 950/1000.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

Z_95 = 1.959963984540054


@dataclass(frozen=True)
class Rate:
    """k successes out of n trials."""

    k: int
    n: int

    @classmethod
    def of(cls, outcomes: Iterable[bool]) -> Rate:
        values = list(outcomes)
        return cls(k=sum(bool(v) for v in values), n=len(values))

    @property
    def value(self) -> float:
        return self.k / self.n if self.n else float("nan")

    def wilson95(self) -> tuple[float, float]:
        """The 95% Wilson score interval (well behaved at 0/n and n/n)."""
        if self.n == 0:
            return (float("nan"), float("nan"))
        p, n, z2 = self.value, self.n, Z_95**2
        centre = (p + z2 / (2 * n)) / (1 + z2 / n)
        half = Z_95 * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
        return (max(0.0, centre - half), min(1.0, centre + half))

    def to_dict(self) -> dict[str, float | int | list[float]]:
        low, high = self.wilson95()
        return {"rate": self.value, "k": self.k, "n": self.n, "wilson95": [low, high]}

    def __str__(self) -> str:
        if not self.n:
            return "  n/a (0/0)"
        low, high = self.wilson95()
        return f"{100 * self.value:5.1f}% ({self.k}/{self.n}, 95% CI {100 * low:.1f}-{100 * high:.1f})"
