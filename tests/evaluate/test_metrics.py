"""The paper's metrics over hand-built per-trial tables with known answers."""

from __future__ import annotations

import pandas as pd
import pytest

from toolkit.evaluate.metrics import compute_metrics, summary_lines


def _row(
    pair: str,
    condition: str,
    ambiguity: str,
    success: bool | None,
    *,
    kind: str = "manipulation",
    boxes_ok: bool | None = True,
    reason: str = "",
) -> dict[str, object]:
    return {
        "trial_id": f"{condition[:4]}-{pair}",
        "pair_id": pair,
        "condition": condition,
        "kind": kind,
        "ambiguity": ambiguity,
        "class_ok": True,
        "phrases_ok": True,
        "boxes_ok": boxes_ok,
        "success": success,
        "reason": reason if success is False else "",
        "status": "evaluated",
        "error": "",
    }


def _table() -> pd.DataFrame:
    rows = []
    # 10 instructions, 4 ambiguous. Without naming 5 succeed (1 ambiguous), with naming 8 (4 ambiguous).
    for k in range(10):
        ambiguity = "multiple_candidates" if k < 4 else "unambiguous"
        rows.append(
            _row(
                f"p{k}",
                "without_naming",
                ambiguity,
                k in (0, 4, 5, 6, 7),
                reason="wrong box",
                boxes_ok=k in (0, 4, 5, 6, 7),
            )
        )
        rows.append(
            _row(
                f"p{k}",
                "with_naming",
                ambiguity,
                k in (0, 1, 2, 3, 4, 5, 6, 7) if k != 9 else None,
                reason="grasp failed",
            )
        )
    rows.append(_row("", "with_naming", "unambiguous", True, kind="naming"))
    return pd.DataFrame(rows)


def test_rates_per_condition_and_subset() -> None:
    metrics = compute_metrics(_table())
    without = metrics["rates"]["without_naming/manipulation"]
    assert (without["all"]["SR"]["k"], without["all"]["SR"]["n"]) == (5, 10)
    assert (without["ambiguous"]["SR"]["k"], without["ambiguous"]["SR"]["n"]) == (1, 4)
    assert without["multiple_candidates"]["SR"]["n"] == 4 and without["incorrect_reference"]["SR"]["n"] == 0
    assert (without["all"]["BR"]["k"], without["all"]["BR"]["n"]) == (5, 10)
    with_ = metrics["rates"]["with_naming/manipulation"]
    # The unknown outcome is left out of SR and counted apart.
    assert (with_["all"]["SR"]["k"], with_["all"]["SR"]["n"], with_["all"]["sr_unknown"]) == (8, 9, 1)
    assert metrics["rates"]["with_naming/naming"]["all"]["SR"]["n"] == 1
    assert metrics["failures"]["without_naming/manipulation"] == {"wrong box": 5}
    assert metrics["failures"]["with_naming/manipulation"] == {"grasp failed": 1}


def test_paired_comparison_uses_only_pairs_known_in_both() -> None:
    paired = compute_metrics(_table())["paired"]
    assert paired["all"]["n"] == 9  # pair p9 has no known outcome with naming
    assert (paired["all"]["a_only"], paired["all"]["b_only"]) == (0, 3)
    assert paired["all"]["difference"] == pytest.approx(3 / 9)
    assert paired["ambiguous"]["n"] == 4 and paired["ambiguous"]["difference"] == pytest.approx(0.75)
    assert paired["ambiguous"]["mcnemar_p"] == pytest.approx(0.25)  # 3 discordant pairs, all one way
    assert any(
        "with - without naming, ambiguous" in line for line in summary_lines(compute_metrics(_table()))
    )
