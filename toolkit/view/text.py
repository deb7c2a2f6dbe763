"""The text of a trial's recording: Markdown for the TextDocuments (summary, instruction, I-MDETR's
output, outcome) and one-line TextLog entries (matcher, memory), from the recording's payloads
(`toolkit/recording/schema.py`). Missing keys are left out rather than guessed."""

from __future__ import annotations

import json
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from toolkit.view.rerun_log import TrialHeader


def summary_markdown(header: TrialHeader, metadata: dict[str, str]) -> str:
    rows = [f"| {k} | {v} |" for k, v in sorted(metadata.items()) if k not in ("scene_spec",)]
    return "\n".join(
        [
            f"## {header.trial_id}: {header.outcome_label}",
            "",
            f"{header.kind} · {header.condition} · instruction {header.instruction_id} · "
            f"view **{header.model_view}**",
            "",
            f"> {header.instruction}",
            "",
            "| metadata | value |",
            "| --- | --- |",
            *rows,
        ]
    )


def instruction_markdown(d: dict[str, Any], header: TrialHeader) -> str:
    view = d.get("view", header.model_view)
    return (
        f"### Instruction\n\n> {d.get('text', '')}\n\n"
        f"view **{view}** · {header.kind} · {header.condition} · trial {header.trial_id} · "
        f"instruction {d.get('instruction_id', header.instruction_id)}"
    )


def prediction_markdown(d: dict[str, Any], view: str) -> str:
    probs = d.get("class_probs") or {}
    cls = d.get("instruction_class", "?")
    lines = [
        f"### I-MDETR on {view} (attempt {d.get('attempt', 1)}): **{cls}**",
        "",
        " · ".join(f"{name} {float(p):.2f}" for name, p in sorted(probs.items(), key=lambda kv: -kv[1])),
        "",
        "| type | phrase | span | score | box xyxy | box score | proposal | box chosen by |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for p in d.get("phrases", []):
        box = p.get("box_xyxy")
        box_text = "none" if box is None else "(" + ", ".join(f"{v:.0f}" for v in box) + ")"
        box_score = p.get("box_score")
        cells = [
            p.get("entity_type", ""),
            p.get("text", ""),
            f"[{p.get('start', '')}, {p.get('end', '')})",
            f"{float(p.get('score', 0.0)):.2f}",
            box_text,
            "" if box_score is None else f"{float(box_score):.2f}",
            p.get("proposal_index", ""),
            # Recordings made before the spatial-relation step have no "relation".
            f"relation {p['relation']}" if p.get("relation") else "the network",
        ]
        lines.append("| " + " | ".join(str(c) for c in cells) + " |")
    if d.get("truncated"):
        lines.append("\n(the instruction was truncated to the text encoder's length)")
    return "\n".join(lines)


def outcome_markdown(d: dict[str, Any]) -> str:
    verdict = "SUCCESS" if d.get("success") else f"FAILED: {d.get('reason') or 'no reason'}"
    facts = [
        f"- {key}: {d[key]}"
        for key in (
            "predicted_class",
            "executed",
            "physical_success",
            "naming_ok",
            "class_ok",
            "phrases_ok",
            "boxes_ok",
        )
        if key in d
    ]
    details = d.get("details")
    body = [f"### Outcome: {verdict}", "", *facts]
    if details:
        body += ["", "```json", json.dumps(details, indent=1, ensure_ascii=False), "```"]
    return "\n".join(body)


def matcher_line(d: dict[str, Any], role: str) -> str:
    found = d.get("found")
    state = "found" if found else ("not found" if found is not None else "scored")
    parts = [f"matcher {role} '{d.get('name', '')}' on {d.get('view', '?')}: {state}"]
    if d.get("index") is not None:
        parts.append(f"proposal #{d['index']}")
    for key in ("score", "margin", "similarity"):
        if d.get(key) is not None:
            parts.append(f"{key} {float(d[key]):.2f}")
    return ", ".join(parts)


def memory_line(d: dict[str, Any]) -> str:
    rest = ", ".join(f"{k} {v}" for k, v in d.items() if k not in ("event", "box_xyxy"))
    return f"memory {d.get('event', '?')}: {rest}"
