"""`nametk report compare`: the tests behind a regression verdict, on tables with known answers."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from toolkit.cli import app
from toolkit.evaluate.evaluate import EVAL_TABLE, METRICS_FILE
from toolkit.evaluate.metrics import compute_metrics
from toolkit.evaluate.statistics import Rate
from toolkit.report.compare import Delta, _binomial_upper_tail, _newcombe_upper, compare, load_scored


def _table(successes: list[bool], *, condition: str = "without_naming") -> pd.DataFrame:
    n = len(successes)
    return pd.DataFrame({
        "trial_id": [f"t{i:03d}" for i in range(n)],
        "pair_id": [f"p{i:03d}" for i in range(n)],
        "condition": condition,
        "kind": "manipulation",
        "ambiguity": ["unambiguous" if i % 4 else "multiple_candidates" for i in range(n)],
        "status": "evaluated",
        "class_ok": True,
        "phrases_ok": True,
        "boxes_ok": successes,
        "success": successes,
        "reason": ["" if s else "wrong box" for s in successes],
        "naming_ok": None,
    })


def _write(folder: Path, table: pd.DataFrame) -> Path:
    folder.mkdir(parents=True)
    table.to_parquet(folder / EVAL_TABLE, index=False)
    (folder / METRICS_FILE).write_text(json.dumps(compute_metrics(table)), encoding="utf-8")
    return folder / METRICS_FILE


def test_binomial_tail_and_newcombe_bound_match_hand_computed_values() -> None:
    assert _binomial_upper_tail(5, 5) == pytest.approx(1 / 32)
    assert _binomial_upper_tail(4, 5) == pytest.approx(6 / 32)
    assert _binomial_upper_tail(0, 0) == 1.0
    # 40/100 against 60/100: Newcombe's one-sided 95% upper bound of the difference (by hand from the
    # z = 1.645 Wilson bounds 0.4812 (upper of 0.4) and 0.5178 (lower of 0.6)).
    bound = _newcombe_upper(Rate(40, 100), Rate(60, 100))
    assert bound == pytest.approx(-0.2 + math.hypot(0.0812, 0.0822), abs=2e-3)
    assert bound < 0


def test_a_paired_drop_of_ten_trials_is_a_regression_and_one_trial_is_not(tmp_path: Path) -> None:
    base = [True] * 30 + [False] * 10
    ten_lost = [False] * 10 + [True] * 20 + [False] * 10
    one_lost = [False] + [True] * 29 + [False] * 10
    base_m = load_scored(_write(tmp_path / "base", _table(base)))

    def deltas(name: str, outcomes: list[bool]) -> dict[tuple[str, str, str], Delta]:
        new = load_scored(_write(tmp_path / name, _table(outcomes)))
        return {(d.key, d.subset, d.metric): d for d in compare(new, base_m)}

    big, small = deltas("a", ten_lost), deltas("b", one_lost)
    key = ("without_naming/manipulation", "all", "SR")
    assert big[key].test == "paired" and big[key].regression
    assert big[key].p_value == pytest.approx(1 / 1024)  # 10 lost, 0 won
    assert small[key].test == "paired" and not small[key].regression
    assert small[key].p_value == pytest.approx(0.5)


def test_without_per_trial_outcomes_the_intervals_decide(tmp_path: Path) -> None:
    base_file = tmp_path / "base.json"
    base_metrics = compute_metrics(_table([True] * 60 + [False] * 40))
    base_file.write_text(json.dumps(base_metrics), encoding="utf-8")  # no trials.parquet beside it
    new = load_scored(_write(tmp_path / "new", _table([True] * 40 + [False] * 60)))
    deltas = [d for d in compare(new, load_scored(base_file)) if (d.subset, d.metric) == ("all", "SR")]
    assert [d.key for d in deltas] == ["pooled/all processes", "without_naming/manipulation"]
    assert all(d.test == "intervals" and d.regression for d in deltas)


def test_the_command_exits_1_on_a_regression_and_0_on_an_improvement(tmp_path: Path) -> None:
    worse = _write(tmp_path / "worse", _table([False] * 20 + [True] * 20))
    better = _write(tmp_path / "better", _table([True] * 40))
    base_dir = tmp_path / "base_eval"
    _write(base_dir, _table([True] * 35 + [False] * 5))
    baseline = tmp_path / "baseline.json"
    made = CliRunner().invoke(app, ["report", "baseline", str(base_dir), "--out", str(baseline)])
    assert made.exit_code == 0, made.output
    regressed = CliRunner().invoke(app, ["report", "compare", str(worse), str(baseline)])
    assert regressed.exit_code == 1
    assert "REGRESSION" in regressed.output and "tolerance:" in regressed.output
    improved = CliRunner().invoke(app, ["report", "compare", str(better), str(baseline)])
    assert improved.exit_code == 0, improved.output
    assert "no regression" in improved.output


def test_a_baseline_of_a_newer_schema_is_refused_by_name(tmp_path: Path) -> None:
    future = tmp_path / "baseline.json"
    future.write_text(json.dumps({"baseline_schema": 99, "rates": {}, "outcomes": []}), encoding="utf-8")
    result = CliRunner().invoke(app, ["report", "compare", str(future), str(future)])
    assert result.exit_code == 1
    assert "baseline schema 99 is newer" in result.output


def test_a_drop_too_small_to_see_per_condition_is_seen_pooled(tmp_path: Path) -> None:
    def both(outcomes: list[bool]) -> pd.DataFrame:
        first, second = _table(outcomes), _table(outcomes, condition="with_naming")
        second["trial_id"] = second["trial_id"] + "w"
        return pd.concat([first, second], ignore_index=True)

    base = load_scored(_write(tmp_path / "base", both([True] * 4)))
    new = load_scored(_write(tmp_path / "new", both([False] * 4)))
    found = {(d.key, d.subset, d.metric): d for d in compare(new, base)}
    per_condition = found[("with_naming/manipulation", "all", "SR")]
    assert per_condition.p_value == pytest.approx(1 / 16) and not per_condition.regression
    pooled = found[("pooled/all processes", "all", "SR")]
    assert pooled.p_value == pytest.approx(1 / 256) and pooled.regression
