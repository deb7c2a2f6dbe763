"""`nametk report`'s content: an evaluation folder (trials.parquet + metrics.json) as a `Report`.

Sections, in order: what was evaluated; Table I in the paper's layout with
the paper's counts beside ours; the paired comparison with vs without
naming; charts with their intervals; the naming process; the confusion
matrix of instruction classes; the failure taxonomy; a failure gallery (the
view, the instruction, true and chosen boxes, why it failed); per-file
errors; the provenance of the run and of what was scored.

Every rate is shown as percent (k/n) with its 95% Wilson interval, from the
counts in metrics.json, so the report never recomputes a metric.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from toolkit.errors import TrialError
from toolkit.evaluate.evaluate import EVAL_TABLE, METRICS_FILE
from toolkit.evaluate.statistics import Rate
from toolkit.report import figures
from toolkit.report.document import Figure, Gallery, Heading, Paragraph, Report, Table
from toolkit.report.paper import TABLE_I, TABLE_II_REAL_ROBOT

CONDITIONS = {"without_naming": "w/o naming", "with_naming": "w/ naming"}
SUBSETS = ("all", "unambiguous", "ambiguous")
TABLE_I_METRICS = ("naming_SR", "ICR", "PR", "BR", "SR")


@dataclass(frozen=True)
class Evaluation:
    """An evaluation folder as read back: its per-trial table and its metrics."""

    folder: Path
    table: pd.DataFrame
    metrics: dict[str, Any]

    @classmethod
    def load(cls, folder: Path) -> Evaluation:
        metrics_path, table_path = folder / METRICS_FILE, folder / EVAL_TABLE
        for path in (metrics_path, table_path):
            if not path.is_file():
                raise TrialError(
                    f"{folder} is not an evaluation folder (no {path.name}; make one with `nametk evaluate`)"
                )
        try:
            metrics = json.loads(metrics_path.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise TrialError(f"{metrics_path} is not valid JSON: {exc}") from exc
        return cls(folder, pd.read_parquet(table_path), metrics)

    def rate(self, condition: str, kind: str, subset: str, metric: str) -> Rate | None:
        found = self.metrics["rates"].get(f"{condition}/{kind}", {}).get(subset, {}).get(metric)
        return None if found is None else Rate(int(found["k"]), int(found["n"]))


def cell(rate: Rate | None, *, interval: bool = True) -> str:
    if rate is None or not rate.n:
        return "-"
    text = f"{100 * rate.value:.1f} ({rate.k}/{rate.n})"
    if interval:
        low, high = rate.wilson95()
        text += f" [{100 * low:.1f}, {100 * high:.1f}]"
    return text


def build_report(evaluation: Evaluation, *, gallery: int = 12) -> Report:
    run = evaluation.metrics.get("run", {})
    report = Report(f"Evaluation of run {run.get('run_id') or evaluation.folder.name}")
    report.add(Paragraph(_summary(evaluation)))
    report.add(*_table_i(evaluation), *_table_ii(evaluation))
    report.add(*_paired(evaluation), *_charts(evaluation), *_naming(evaluation))
    report.add(*_confusion(evaluation), *_failures(evaluation))
    report.add(*_gallery(evaluation, gallery), *_errors(evaluation), *_provenance(evaluation))
    return report


def _summary(evaluation: Evaluation) -> str:
    m, table = evaluation.metrics, evaluation.table
    sources = table["gt_source"].value_counts().to_dict() if "gt_source" in table else {}
    unknown = int((table.get("reason") == "unknown").sum()) if "reason" in table else 0
    people = m.get("annotated_by_people") or {}
    annotated = (
        f"{people.get('trials', 0)} trials were judged by people's labels ({people.get('folder', '')}). "
        if people.get("trials")
        else "No trial was annotated by people. "
    )
    return (
        f"{m['usable']} of {m['trials']} recorded trials evaluated ({len(m['errors'])} could not be read). "
        f"Ground truth per trial: {', '.join(f'{k} {v}' for k, v in sorted(sources.items())) or 'none'}. "
        + annotated
        + f"Manipulation SR counts only trials whose outcome is known: {unknown} replayed trials acted on "
        "other objects than the recorded robot did and were not re-simulated (SR unknown). "
        "Rates are percent (k/n) [95% Wilson interval]."
    )


def _table_i(evaluation: Evaluation) -> Iterator[Table | Heading | Paragraph]:
    yield Heading("Table I: simulation results, ours beside the paper's")
    rows = []
    for condition, label in CONDITIONS.items():
        for subset in SUBSETS:
            ours = [
                evaluation.rate(condition, "manipulation", subset, metric) for metric in TABLE_I_METRICS
            ]
            theirs = [TABLE_I[(condition, subset)].get(_paper_key(m)) for m in TABLE_I_METRICS]
            rows.append((label, subset, "ours", *(cell(r) for r in ours)))
            rows.append(("", "", "paper", *(cell(r, interval=False) for r in theirs)))
    yield Table(("condition", "instructions", "", "naming SR", "ICR", "PR", "BR", "SR"), tuple(rows))
    yield Paragraph(
        "ICR, PR, BR and SR are those of the manipulation process (Sec. IV-B). The naming SR is counted per "
        "instruction, as in the paper: an instruction with naming whose names were all named successfully "
        "beforehand. BR is the system's: the boxes of the objects the robot was sent to (for a name, the "
        "matcher's choice). With naming, SR also requires the naming to have succeeded."
    )


def _table_ii(evaluation: Evaluation) -> Iterator[Table | Heading | Paragraph]:
    """The paper's real-robot table beside ours, for a run imported from ROS 2 bags with the paper's
    real-robot procedure (`procedure = "paper_real_robot"` in its mapping, see toolkit/ros2)."""
    run_file = Path(str(evaluation.metrics.get("run", {}).get("run_dir", ""))) / "run.json"
    if not run_file.is_file():
        return
    run = json.loads(run_file.read_text(encoding="utf-8"))
    if run.get("mapping", {}).get("procedure") != "paper_real_robot":
        return
    ours = {kind: evaluation.rate("with_naming", kind, "all", "SR") for kind in ("naming", "manipulation")}
    unknown = {
        kind: evaluation.metrics["rates"].get(f"with_naming/{kind}", {}).get("all", {}).get("sr_unknown", 0)
        for kind in ours
    }
    yield Heading("Table II: real-robot results, ours beside the paper's")
    yield Table(
        ("", "naming SR", "manipulation SR"),
        (
            ("ours", cell(ours["naming"]), cell(ours["manipulation"])),
            (
                "paper",
                cell(TABLE_II_REAL_ROBOT["naming SR"], interval=False),
                cell(TABLE_II_REAL_ROBOT["SR"], interval=False),
            ),
        ),
    )
    yield Paragraph(
        "Real trials are imported from ROS 2 bags; no physics judges them, so their SR counts only trials "
        f"whose outcome a person annotated: {unknown['naming']} naming and {unknown['manipulation']} "
        "manipulation trials are not judged yet (SR unknown). The paper ran the procedure 20 times."
    )


def _paper_key(metric: str) -> str:
    return "naming SR" if metric == "naming_SR" else metric


def _paired(evaluation: Evaluation) -> Iterator[Table | Heading]:
    paired = evaluation.metrics.get("paired") or {}
    if not paired:
        return
    yield Heading("With vs without naming, on the same instructions")
    rows = []
    for subset, p in paired.items():
        low, high = p["bootstrap95"]
        rows.append((
            subset, str(p["n"]), f"{100 * p['difference']:+.1f}", f"[{100 * low:+.1f}, {100 * high:+.1f}]",
            f"{p['mcnemar_p']:.3g}", str(p["b_only"]), str(p["a_only"]),
        ))
    yield Table(
        ("instructions", "pairs", "SR difference (points)", "95% paired bootstrap", "McNemar exact p",
         "only with naming succeeded", "only without succeeded"),
        tuple(rows),
    )


def _charts(evaluation: Evaluation) -> Iterator[Figure | Heading]:
    yield Heading("Charts")
    series = {
        label: [evaluation.rate(c, "manipulation", s, "SR") for s in SUBSETS]
        for c, label in CONDITIONS.items()
    }
    paper = {
        f"paper {label}": [TABLE_I[(c, s)]["SR"] for s in SUBSETS] for c, label in CONDITIONS.items()
    }
    yield Figure(
        "sr_by_ambiguity.png",
        figures.rate_bars(SUBSETS, {**series, **paper}, reference=tuple(paper), title="Manipulation SR"),
        "Manipulation SR by ambiguity, with 95% Wilson intervals; the paper's values in grey.",
    )
    metrics = ("ICR", "PR", "BR", "SR")
    yield Figure(
        "metrics_all.png",
        figures.rate_bars(
            metrics,
            {label: [evaluation.rate(c, "manipulation", "all", m) for m in metrics]
             for c, label in CONDITIONS.items()},
            reference=(),
            title="Manipulation process, all instructions",
        ),
        "ICR, PR, BR and SR of the manipulation process over all instructions, with 95% Wilson intervals.",
    )


def _naming(evaluation: Evaluation) -> Iterator[Table | Heading]:
    rates = [evaluation.rate("with_naming", "naming", "all", m) for m in ("ICR", "PR", "BR", "SR")]
    if not any(r is not None and r.n for r in rates):
        return
    yield Heading("The naming process, per naming trial")
    yield Table(("naming trials", "ICR", "PR", "BR", "SR"), (("all", *(cell(r) for r in rates)),),
                caption="BR here: the object stored in memory is the named one in every memorised view.")


def _confusion(evaluation: Evaluation) -> Iterator[Table | Heading | Figure]:
    from toolkit.model.records import INSTRUCTION_CLASSES

    usable = _usable(evaluation.table)
    if usable.empty:
        return
    labels = list(INSTRUCTION_CLASSES)
    counts = np.zeros((len(labels), len(labels)), dtype=np.int64)
    for truth, predicted in zip(usable["instruction_class"], usable["predicted_class"], strict=True):
        if truth in labels and predicted in labels:
            counts[labels.index(truth), labels.index(predicted)] += 1
    yield Heading("Instruction classes: annotated (rows) against predicted (columns)")
    yield Table(
        ("annotated \\ predicted", *labels),
        tuple((label, *(str(int(v)) for v in counts[i])) for i, label in enumerate(labels)),
        caption="All evaluated trials of both conditions and processes.",
    )
    yield Figure("confusion.png", figures.confusion_image(labels, counts, title="Instruction classes"),
                 "Confusion matrix of instruction classes.")


def _usable(table: pd.DataFrame) -> pd.DataFrame:
    return table[table["status"].isin(["evaluated", "finished"])] if "status" in table else table


def _failures(evaluation: Evaluation) -> Iterator[Table | Heading | Figure]:
    failures = {k: v for k, v in (evaluation.metrics.get("failures") or {}).items() if v}
    if not failures:
        return
    yield Heading("Why trials failed")
    reasons = sorted({r for by in failures.values() for r in by})
    yield Table(
        ("reason", *failures),
        tuple((r, *(str(by.get(r, 0)) for by in failures.values())) for r in reasons),
        caption="Failed trials by the first failing stage, in pipeline order (condition/process columns).",
    )
    yield Figure("failures.png", figures.count_bars(failures, title="Failed trials by reason"),
                 "Failed trials by reason.")


def _gallery(evaluation: Evaluation, limit: int) -> Iterator[Gallery | Heading | Paragraph]:
    failed = _usable(evaluation.table)
    failed = failed[failed["success"].eq(False)] if "success" in failed else failed.iloc[0:0]
    if failed.empty or limit <= 0:
        return
    yield Heading("Failure gallery")
    chosen = _spread_over_reasons(failed, limit)
    pictures, missing = [], 0
    for row in chosen.itertuples():
        rgb = _view_image(evaluation, row)
        if rgb is None:
            missing += 1
            continue
        picture = figures.trial_picture(rgb, json.loads(row.boxes), json.loads(row.gt_boxes))
        caption = f"{row.trial_id} ({row.condition}, {row.kind}): {row.reason}. \"{row.text}\""
        pictures.append(Figure(f"failure_{row.trial_id}.png", picture, caption))
    yield Gallery(
        tuple(pictures),
        caption=f"{len(pictures)} of {len(failed)} failed trials, spread over the reasons; green: the "
        "intended objects' true boxes; pink: the chosen src (or the named object); orange: the chosen dst."
        + (f" {missing} recordings could not be opened for a picture." if missing else ""),
    )


def _spread_over_reasons(failed: pd.DataFrame, limit: int) -> pd.DataFrame:
    """Up to `limit` rows, taking the failure reasons in turn so that rare reasons are shown too."""
    groups = [g for _, g in failed.sort_values("trial_id").groupby(["kind", "reason"], sort=True)]
    picked: list[int] = []
    depth = 0
    while len(picked) < limit and any(depth < len(g) for g in groups):
        picked += [g.index[depth] for g in groups if depth < len(g)][: limit - len(picked)]
        depth += 1
    return failed.loc[picked]


def _view_image(evaluation: Evaluation, row: Any) -> np.ndarray | None:
    from toolkit.errors import NametkError
    from toolkit.recording.reader import open_trial

    path = Path(str(row.file))
    if not path.is_file():
        run_dir = evaluation.metrics.get("run", {}).get("run_dir")
        path = Path(str(run_dir or "")) / "trials" / path.name
    try:
        observation = open_trial(path).observations().get(str(row.view))
    except (NametkError, OSError):
        return None
    return None if observation is None else observation.rgb


def _errors(evaluation: Evaluation) -> Iterator[Table | Heading]:
    errors = evaluation.metrics.get("errors") or []
    if errors:
        yield Heading("Recordings that could not be evaluated")
        yield Table(("trial", "error"), tuple((str(e["trial_id"]), str(e["error"])) for e in errors))


def _provenance(evaluation: Evaluation) -> Iterator[Table | Heading]:
    run, scored = evaluation.metrics.get("run", {}), evaluation.metrics.get("scored", {})
    recorded = run.get("provenance") or {}
    rows = [
        ("run", str(run.get("run_id", ""))),
        ("run folder", str(run.get("run_dir", ""))),
        ("pipeline", str(run.get("pipeline", ""))),
        ("recorded with commit", str(recorded.get("git_commit", ""))),
        ("recorded with checkpoints (sha256)", _hashes(recorded.get("checkpoints"))),
        ("seeds", str(recorded.get("seeds", ""))),
        ("scored with commit", str(scored.get("git_commit", ""))),
        ("scored checkpoints (sha256)", _hashes(scored.get("checkpoints"))),
        ("scored settings", ", ".join(f"{k} = {scored[k]}" for k in _SETTINGS if k in scored)),
        ("evaluation wall time", f"{evaluation.metrics.get('wall_s', 0):.0f} s"),
    ]
    yield Heading("Provenance")
    yield Table(("", ""), tuple(rows))


_SETTINGS = ("views", "match_rule", "match_scorer", "phrase_grammar", "spatial_relations", "resim")


def _hashes(value: object) -> str:
    """Checkpoint hashes, shortened; run.json keeps them as a JSON string, metrics.json as a dict."""
    if isinstance(value, str):
        try:
            value = json.loads(value)
        except json.JSONDecodeError:
            return str(value)
    if isinstance(value, dict):
        return ", ".join(f"{k} {str(v)[:16]}" for k, v in sorted(value.items()))
    return ""
