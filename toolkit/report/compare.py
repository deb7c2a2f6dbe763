"""`nametk report compare`: did a metric drop by more than chance allows?

Each rate of the new evaluation (condition x process x subset x metric) is
set against the same rate of a baseline, with a one-sided test at 5%:

- paired, where both sides have per-trial outcomes for the same trials
  (an evaluation folder's trials.parquet, or a baseline file made by
  `nametk report baseline`): an exact binomial test of the discordant trials
  (those the baseline got right and the new one wrong, against the reverse),
  the one-sided half of McNemar's test;
- otherwise on the two intervals: Newcombe's score interval for the
  difference of two independent proportions, built from the two one-sided
  95% Wilson bounds; a regression when its upper bound is below zero.

Each metric is also pooled over every condition and process ("pooled"): a
small run has few trials per condition, and the pooled rate is where a
broad drop shows first. A rate whose point value did not drop is never a
regression. The output
states the rule (`TOLERANCE`), and the command exits 1 on any regression.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from toolkit.errors import TrialError
from toolkit.evaluate.evaluate import EVAL_TABLE
from toolkit.evaluate.metrics import METRICS, SUBSETS, subset
from toolkit.evaluate.statistics import Rate

ALPHA = 0.05
Z_ONE_SIDED_95 = 1.6448536269514722
TOLERANCE = (
    "a rate regresses when it dropped and a one-sided test at 5% says the drop is not chance: exact "
    "binomial on the discordant trials where both sides have per-trial outcomes, else Newcombe's interval "
    "for the difference from the two Wilson intervals"
)
BASELINE_SCHEMA = 1
OUTCOME_COLUMNS = ("trial_id", "condition", "kind", "ambiguity", *METRICS.values())


@dataclass(frozen=True)
class Scored:
    """One side of a comparison: metrics.json's rates, and per-trial outcomes when known."""

    source: str
    rates: dict[str, Any]
    outcomes: pd.DataFrame | None


@dataclass(frozen=True)
class Delta:
    key: str  # condition/process
    subset: str
    metric: str
    base: Rate
    new: Rate
    test: str  # "paired" or "intervals"
    p_value: float | None  # paired: the one-sided p; intervals: None
    bound: float | None  # intervals: the upper bound of new - base
    regression: bool


def load_scored(path: Path) -> Scored:
    """A metrics.json (per-trial outcomes from the trials.parquet beside it, if any) or a baseline file."""
    if path.is_dir():
        path = path / "metrics.json"
    if not path.is_file():
        raise TrialError(f"{path}: no such metrics or baseline file")
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise TrialError(f"{path} is not valid JSON: {exc}") from exc
    if "baseline_schema" in raw:
        if raw["baseline_schema"] > BASELINE_SCHEMA:
            raise TrialError(
                f"{path}: baseline schema {raw['baseline_schema']} is newer than this toolkit's "
                f"({BASELINE_SCHEMA}); upgrade naming-toolkit"
            )
        return Scored(str(path), raw["rates"], pd.DataFrame(raw["outcomes"]))
    if "rates" not in raw:
        raise TrialError(f"{path} has no rates: give a metrics.json of `nametk evaluate` or a baseline file")
    table = path.parent / EVAL_TABLE
    return Scored(str(path), raw["rates"], _outcomes(pd.read_parquet(table)) if table.is_file() else None)


def _outcomes(table: pd.DataFrame) -> pd.DataFrame:
    usable = table[table["status"].isin(["evaluated", "finished"])]
    return usable[[c for c in OUTCOME_COLUMNS if c in usable]].reset_index(drop=True)


def baseline_of(eval_dir: Path) -> dict[str, Any]:
    """A baseline file's content: an evaluation's rates and its per-trial outcomes (for paired tests)."""
    scored = load_scored(eval_dir)
    if scored.outcomes is None:
        raise TrialError(f"{eval_dir} has no {EVAL_TABLE}: a baseline needs the per-trial outcomes")
    outcomes = scored.outcomes.astype(object).where(scored.outcomes.notna(), None)
    return {
        "baseline_schema": BASELINE_SCHEMA,
        "made_from": str(eval_dir),
        "rates": scored.rates,
        "outcomes": outcomes.to_dict("records"),
    }


POOLED = "pooled"


def compare(new: Scored, base: Scored) -> list[Delta]:
    """Every rate both sides have (n > 0 on both), tested as the module docstring says; first, each
    metric pooled over every condition and process (the most trials, so the most power to see a drop)."""
    deltas = [d for metric, column in METRICS.items() if (d := _pooled(new, base, metric, column))]
    for key in sorted(set(new.rates) & set(base.rates)):
        condition, kind = key.split("/")
        for name in SUBSETS:
            for metric, column in METRICS.items():
                a = _rate(base.rates[key].get(name, {}).get(metric))
                b = _rate(new.rates[key].get(name, {}).get(metric))
                if not (a.n and b.n):
                    continue
                pairs = _pairs(new, base, condition, kind, name, column)
                deltas.append(_test(key, name, metric, a, b, pairs))
    return deltas


def _pooled(new: Scored, base: Scored, metric: str, column: str) -> Delta | None:
    keys = sorted(set(new.rates) & set(base.rates))

    def total(scored: Scored) -> Rate:
        rates = [_rate(scored.rates[k].get("all", {}).get(metric)) for k in keys]
        return Rate(sum(r.k for r in rates), sum(r.n for r in rates))

    a, b = total(base), total(new)
    if not (a.n and b.n):
        return None
    pairs = _pairs(new, base, None, None, "all", column)
    return _test(f"{POOLED}/all processes", "all", metric, a, b, pairs)


def _rate(raw: dict[str, Any] | None) -> Rate:
    return Rate(0, 0) if raw is None else Rate(int(raw["k"]), int(raw["n"]))


def _pairs(
    new: Scored, base: Scored, condition: str | None, kind: str | None, name: str, column: str
) -> tuple[int, int] | None:
    """(base-only successes, new-only successes) over the trials both sides scored (of one condition
    and process, or of all when None), or None without per-trial outcomes."""
    new_outcomes, base_outcomes = new.outcomes, base.outcomes
    if new_outcomes is None or base_outcomes is None:
        return None
    if column not in new_outcomes or column not in base_outcomes:
        return None

    def side(outcomes: pd.DataFrame) -> pd.Series:
        rows = outcomes
        if condition is not None:
            rows = rows[(rows["condition"] == condition) & (rows["kind"] == kind)]
        return subset(rows, name).set_index("trial_id")[column].dropna()

    joined = pd.concat([side(base_outcomes), side(new_outcomes)], axis=1, join="inner", keys=["a", "b"])
    if joined.empty:
        return None
    a, b = joined["a"].astype(bool), joined["b"].astype(bool)
    return int((a & ~b).sum()), int((b & ~a).sum())


def _test(key: str, name: str, metric: str, a: Rate, b: Rate, pairs: tuple[int, int] | None) -> Delta:
    dropped = b.value < a.value
    if pairs is not None:
        lost, won = pairs
        p = _binomial_upper_tail(lost, lost + won)
        return Delta(key, name, metric, a, b, "paired", p, None, dropped and p < ALPHA)
    bound = _newcombe_upper(b, a)
    return Delta(key, name, metric, a, b, "intervals", None, bound, dropped and bound < 0)


def _binomial_upper_tail(k: int, n: int) -> float:
    """P(X >= k) for X ~ Binomial(n, 1/2): how likely this many losses among the discordant trials are."""
    if n == 0:
        return 1.0
    return sum(math.comb(n, i) for i in range(k, n + 1)) / 2**n


def _newcombe_upper(new: Rate, base: Rate) -> float:
    """One-sided 95% upper bound of new - base (Newcombe's method 10)."""
    _, new_high = new.wilson(Z_ONE_SIDED_95)
    base_low, _ = base.wilson(Z_ONE_SIDED_95)
    return (new.value - base.value) + math.sqrt((new_high - new.value) ** 2 + (base.value - base_low) ** 2)


def delta_rows(deltas: list[Delta]) -> list[tuple[str, ...]]:
    rows: list[tuple[str, ...]] = []
    for d in deltas:
        test = f"p = {d.p_value:.3g}" if d.test == "paired" else f"upper bound {100 * (d.bound or 0):+.1f}"
        rows.append((
            d.key, d.subset, d.metric, f"{100 * d.base.value:.1f} ({d.base.k}/{d.base.n})",
            f"{100 * d.new.value:.1f} ({d.new.k}/{d.new.n})", f"{100 * (d.new.value - d.base.value):+.1f}",
            f"{d.test}: {test}", "REGRESSION" if d.regression else "ok",
        ))
    return rows


DELTA_HEADER = ("condition/process", "instructions", "metric", "baseline", "new", "points", "test", "verdict")
