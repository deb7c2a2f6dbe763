"""Ablations: one recorded run replayed under several variants of what is scored, in one table.

    nametk evaluate RUN --ablation views        memorised views per name: 4, 2, 1
    nametk evaluate RUN --ablation matcher      the ArcFace checkpoint vs frozen EfficientNet-Lite0
    nametk evaluate RUN --ablation scorer       the matcher's scoring: the paper's SVM per candidate vs
                                                the highest cosine similarity to a memorised view,
                                                each also with the table-relative colour term
    nametk evaluate RUN --ablation match_rule   the paper's most matched candidate vs "not found" below
                                                the matcher's threshold
    nametk evaluate RUN --ablation grammar      I-MDETR's phrase grammar on vs off
    nametk evaluate RUN --ablation checkpoint --against CKPT    I-MDETR A (the run's or --imdetr) vs B
    nametk evaluate RUN --ablation naming       with vs without naming (the run's two conditions)

Each variant is a full evaluation folder (`OUT/<variant>/trials.parquet`,
`metrics.json`), so `nametk report` and `nametk report compare` work on
it. Variants of the matcher (views, matcher, scorer, match_rule) only change the
with-naming condition, so only it is replayed for them. `OUT/ablation.json`
and `OUT/ablation.md` hold the table: per variant and condition, the
manipulation SR (all, ambiguous), BR, the naming SR per naming trial, the
trials whose SR is unknown, and the paired difference in SR against the
first variant on the same trials (McNemar's exact test, bootstrap interval).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pandas as pd

from toolkit.errors import TrialError
from toolkit.evaluate.metrics import AMBIGUOUS, paired_by_subset
from toolkit.evaluate.replay import ReplayConfig
from toolkit.evaluate.statistics import Rate, compare_paired

if TYPE_CHECKING:
    from toolkit.executor import Backend

ABLATIONS = ("naming", "views", "matcher", "scorer", "match_rule", "grammar", "relations", "checkpoint")
BOTH = ("without_naming", "with_naming")


@dataclass(frozen=True)
class Variant:
    name: str
    config: ReplayConfig
    conditions: tuple[str, ...]


def variants(ablation: str, base: ReplayConfig, against: Path | None = None) -> list[Variant]:
    """The variants of one ablation, the reference first."""
    from toolkit.trials.run import BASELINE_MATCHER

    replace = dataclasses.replace
    if ablation != "checkpoint" and against is not None:
        raise TrialError("--against names checkpoint B of --ablation checkpoint only")
    if ablation == "naming":
        return [Variant("as recorded", base, BOTH)]
    if ablation == "views":
        return [Variant(f"{v} views", replace(base, views=v), ("with_naming",)) for v in (4, 2, 1)]
    if ablation == "matcher":
        frozen = replace(base, matcher_dir=BASELINE_MATCHER)
        return [
            Variant("ArcFace checkpoint", base, ("with_naming",)),
            Variant("frozen EfficientNet-Lite0", frozen, ("with_naming",)),
        ]
    if ablation == "scorer":
        return [
            Variant(label, replace(base, match_scorer=scorer), ("with_naming",))
            for label, scorer in (("ArcFace + SVM", "svm"), ("ArcFace + cosine", "cosine"),
                                  ("ArcFace + SVM + colour", "svm+colour"),
                                  ("ArcFace + cosine + colour", "cosine+colour"))
        ]
    if ablation == "match_rule":
        return [
            Variant("most matched", replace(base, match_rule="most_matched"), ("with_naming",)),
            Variant("threshold", replace(base, match_rule="threshold"), ("with_naming",)),
        ]
    if ablation == "grammar":
        return [
            Variant("phrase grammar on", replace(base, phrase_grammar=True), BOTH),
            Variant("phrase grammar off", replace(base, phrase_grammar=False), BOTH),
        ]
    if ablation == "relations":
        return [
            Variant("spatial relations on", replace(base, spatial_relations=True), BOTH),
            Variant("spatial relations off", replace(base, spatial_relations=False), BOTH),
        ]
    if ablation == "checkpoint":
        if against is None:
            raise TrialError("--ablation checkpoint needs --against CKPT (I-MDETR checkpoint B)")
        if not against.is_dir():
            raise TrialError(f"--against {against}: no such checkpoint folder")
        return [
            Variant("A", base, BOTH),
            Variant("B", replace(base, imdetr_dir=str(against.resolve())), BOTH),
        ]
    raise TrialError(f"unknown ablation {ablation!r}; choose one of: {', '.join(ABLATIONS)}")


def run_ablation(
    run_dir: Path,
    out_dir: Path,
    ablation: str,
    base: ReplayConfig,
    *,
    against: Path | None = None,
    workers: int | None = None,
    backend: Backend | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Evaluate every variant into OUT/<variant>/ and write OUT/ablation.json and OUT/ablation.md."""
    from toolkit.evaluate.evaluate import evaluate_run, replay_settings

    chosen = variants(ablation, base, against)
    tables = {}
    for variant in chosen:
        table, _ = evaluate_run(
            run_dir, out_dir / _folder(variant.name), variant.config,
            workers=workers, backend=backend, progress=progress, conditions=variant.conditions,
        )
        tables[variant.name] = table
    rows = ablation_rows(tables)
    result = {"ablation": ablation, "run_dir": str(run_dir), "variants": [
        {"name": v.name, "folder": _folder(v.name), "scored": replay_settings(v.config)} for v in chosen
    ], "rows": rows}
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "ablation.json").write_text(json.dumps(result, indent=1) + "\n", encoding="utf-8")
    (out_dir / "ablation.md").write_text(ablation_markdown(result), encoding="utf-8")
    return result


def _folder(name: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in name.lower()).strip("_")


def ablation_rows(tables: dict[str, pd.DataFrame]) -> list[dict[str, Any]]:
    """One row per variant and condition; the paired SR difference against the first variant."""
    reference = next(iter(tables.values()))
    rows = []
    for name, table in tables.items():
        usable = table[table["status"] == "evaluated"]
        for condition in sorted(set(usable["condition"])):
            manip = usable[(usable["condition"] == condition) & (usable["kind"] == "manipulation")]
            naming = usable[(usable["condition"] == condition) & (usable["kind"] == "naming")]
            row: dict[str, Any] = {
                "variant": name,
                "condition": condition,
                "SR": _rate(manip["success"]).to_dict(),
                "SR_ambiguous": _rate(manip.loc[manip["ambiguity"].isin(AMBIGUOUS), "success"]).to_dict(),
                "BR": _rate(manip["boxes_ok"]).to_dict(),
                "naming_SR": _rate(naming["success"]).to_dict(),
                "sr_unknown": int(manip["success"].isna().sum()),
            }
            if table is not reference:
                row["paired_vs_first"] = _paired(reference, table, condition).to_dict()
            elif len(tables) == 1 and condition == "with_naming":
                # One variant of both conditions (the naming ablation): with against without naming,
                # paired on the same instructions.
                paired = paired_by_subset(usable).get("all")
                if paired is not None:
                    row["paired_vs_first"] = {**paired.to_dict(), "against": "without_naming"}
            rows.append(row)
    return rows


def _rate(values: pd.Series) -> Rate:
    return Rate.of(bool(v) for v in values.dropna())


def _paired(a: pd.DataFrame, b: pd.DataFrame, condition: str) -> Any:
    def side(table: pd.DataFrame) -> pd.Series:
        rows = table[(table["condition"] == condition) & (table["kind"] == "manipulation")]
        return rows.set_index("trial_id")["success"].dropna()

    joined = pd.concat([side(a), side(b)], axis=1, join="inner", keys=["a", "b"])
    return compare_paired([bool(v) for v in joined["a"]], [bool(v) for v in joined["b"]])


def ablation_markdown(result: dict[str, Any]) -> str:
    from toolkit.report.build import cell
    from toolkit.report.document import Paragraph, Report, Table, to_markdown

    def rate(raw: dict[str, Any]) -> Rate:
        return Rate(int(raw["k"]), int(raw["n"]))

    rows = []
    for r in result["rows"]:
        paired = r.get("paired_vs_first")
        versus = "reference" if paired is None else paired.get("against", "vs first") + ": " + (
            f"{100 * paired['difference']:+.1f} [{100 * paired['bootstrap95'][0]:+.1f}, "
            f"{100 * paired['bootstrap95'][1]:+.1f}], p = {paired['mcnemar_p']:.3g}, n = {paired['n']}"
        )
        rows.append((
            r["variant"], r["condition"], cell(rate(r["SR"])), cell(rate(r["SR_ambiguous"])),
            cell(rate(r["BR"])), cell(rate(r["naming_SR"])), str(r["sr_unknown"]), versus,
        ))
    report = Report(f"Ablation: {result['ablation']} on {result['run_dir']}")
    report.add(
        Table(
            ("variant", "condition", "manipulation SR", "SR, ambiguous", "BR", "naming SR (per trial)",
             "SR unknown", "SR difference (points, paired on the same trials)"),
            tuple(rows),
        ),
        Paragraph(
            "Rates: percent (k/n) [95% Wilson interval]. SR unknown: replayed trials that acted on other "
            "objects than the recorded robot did (use --resim to re-simulate them). Each variant's full "
            "evaluation is in its own folder: " + ", ".join(v["folder"] for v in result["variants"]) + "."
        ),
    )
    return to_markdown(report, "figures")
