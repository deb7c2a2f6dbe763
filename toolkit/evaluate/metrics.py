"""The paper's metrics (Sec. IV-B) over a per-trial table, with n, k and intervals everywhere.

For each condition and process (naming, manipulation) and each subset of
instructions (all; unambiguous; ambiguous, and its two kinds), ICR, PR, BR
and SR as `Rate`s (BR leaves out instructions without a target; SR leaves
out trials whose outcome is unknown, and counts them). With both conditions,
the paired comparison of SR with vs without naming on the same instructions
(McNemar's exact test, a paired bootstrap interval). Failures are counted by
reason. The same table layout serves a recorded run (`trials.parquet`) and a
replay (`nametk evaluate`).
"""

from __future__ import annotations

from typing import Any

import pandas as pd

from toolkit.evaluate.statistics import PairedComparison, Rate, compare_paired

SUBSETS = ("all", "unambiguous", "ambiguous", "multiple_candidates", "incorrect_reference")
AMBIGUOUS = ("multiple_candidates", "incorrect_reference")
# naming_SR is the paper's naming column of Table I: per manipulation instruction, whether every name
# it uses was named successfully beforehand (with naming only; n/a elsewhere).
METRICS = {
    "ICR": "class_ok", "PR": "phrases_ok", "BR": "boxes_ok", "SR": "success", "naming_SR": "naming_ok",
}


def subset(table: pd.DataFrame, name: str) -> pd.DataFrame:
    if name == "all":
        return table
    if name == "ambiguous":  # not "!= unambiguous": an unscorable row has no ambiguity at all
        return table[table["ambiguity"].isin(AMBIGUOUS)]
    return table[table["ambiguity"] == name]


def _rate(table: pd.DataFrame, column: str) -> Rate:
    if column not in table:  # e.g. a table of one condition has no naming_ok to count
        return Rate(0, 0)
    known = table[column].dropna()
    return Rate.of(bool(v) for v in known)


def compute_metrics(table: pd.DataFrame) -> dict[str, Any]:
    """metrics.json's content from a per-trial table (columns as `TrialResult`'s, `status` "evaluated"
    or "finished" for usable rows)."""
    usable = table[table["status"].isin(["evaluated", "finished"])]
    out: dict[str, Any] = {
        "rates": {},
        "paired": {},
        "failures": {},
        "trials": len(table),
        "usable": len(usable),
        "errors": table.loc[table["status"] == "error", ["trial_id", "error"]].to_dict("records")
        if "error" in table
        else [],
    }
    for (condition, kind), group in usable.groupby(["condition", "kind"], sort=True):
        key = f"{condition}/{kind}"
        out["rates"][key] = {
            name: {
                **{
                    metric: _rate(subset(group, name), column).to_dict() for metric, column in METRICS.items()
                },
                "sr_unknown": int(subset(group, name)["success"].isna().sum()),
            }
            for name in SUBSETS
        }
        failed = group[group["success"].eq(False)]
        out["failures"][key] = {str(k): int(v) for k, v in failed["reason"].value_counts().items()}
    out["paired"] = {name: c.to_dict() for name, c in paired_by_subset(usable).items()}
    return out


def paired_by_subset(
    table: pd.DataFrame, subsets: tuple[str, ...] = ("all", "unambiguous", "ambiguous")
) -> dict[str, PairedComparison]:
    """SR with vs without naming on the same manipulation instructions (by `pair_id`, both outcomes
    known), per subset; empty when the table lacks a condition."""
    manipulation = table[table["kind"] == "manipulation"]
    pairs = manipulation.pivot_table(index="pair_id", columns="condition", values="success", aggfunc="first")
    if not {"without_naming", "with_naming"} <= set(pairs.columns):
        return {}
    pairs = pairs.dropna()
    ambiguous = (
        manipulation.drop_duplicates("pair_id").set_index("pair_id")["ambiguity"][pairs.index].isin(AMBIGUOUS)
    )
    chosen = {"all": pairs, "unambiguous": pairs[~ambiguous], "ambiguous": pairs[ambiguous]}
    return {
        name: compare_paired(
            [bool(v) for v in chosen[name]["without_naming"]], [bool(v) for v in chosen[name]["with_naming"]]
        )
        for name in subsets
    }


def summary_lines(metrics: dict[str, Any]) -> list[str]:
    """A few lines for a person: SR and BR per condition and process, the paired comparison."""
    lines = []
    for key, subsets in metrics["rates"].items():
        for name in ("all", "ambiguous") if key.endswith("manipulation") else ("all",):
            r = subsets[name]
            sr, br = Rate(r["SR"]["k"], r["SR"]["n"]), Rate(r["BR"]["k"], r["BR"]["n"])
            unknown = f", {r['sr_unknown']} unknown" if r["sr_unknown"] else ""
            lines.append(f"  {key:<29} {name:<10} SR {sr}{unknown}   BR {br}")
    for name, p in metrics["paired"].items():
        low, high = p["bootstrap95"]
        lines.append(
            f"  with - without naming, {name:<11} {100 * p['difference']:+.1f} points "
            f"(95% CI {100 * low:+.1f} to {100 * high:+.1f}; McNemar p = {p['mcnemar_p']:.3g}; n = {p['n']})"
        )
    people = metrics.get("annotated_by_people")
    if people is not None:
        by = ", ".join(f"{who} {n}" for who, n in people["by_annotator"].items())
        where = f" ({by}; labels from {people['folder']})" if people["trials"] else ""
        lines.append(f"  judged by people's labels: {people['trials']} of {metrics['trials']} trials{where}")
    return lines
