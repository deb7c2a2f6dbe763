"""The text of a trial's recording, from its payloads."""

from __future__ import annotations

from toolkit.view import text


def test_the_outcome_says_the_verdict_and_the_facts() -> None:
    ok = text.outcome_markdown({"success": True, "reason": "", "class_ok": True})
    assert ok.startswith("### Outcome: SUCCESS") and "- class_ok: True" in ok
    failed = text.outcome_markdown({"success": False, "reason": "wrong box", "details": {"view": "front"}})
    assert failed.startswith("### Outcome: FAILED: wrong box") and '"view": "front"' in failed


def test_a_prediction_lists_every_phrase_with_or_without_a_box() -> None:
    markdown = text.prediction_markdown(
        {
            "instruction_class": "pick-and-place",
            "class_probs": {"naming-object": 0.1, "pick-and-place": 0.9},
            "phrases": [
                {
                    "text": "the mug",
                    "entity_type": "src",
                    "start": 4,
                    "end": 11,
                    "score": 0.93,
                    "box_xyxy": [1.0, 2.0, 30.0, 40.0],
                    "box_score": 0.5,
                    "proposal_index": 2,
                    "relation": "left_of",
                },
                {
                    "text": "Corasonic",
                    "entity_type": "name",
                    "start": 0,
                    "end": 9,
                    "score": 0.8,
                    "box_xyxy": None,
                },
            ],
        },
        "front",
    )
    assert "I-MDETR on front (attempt 1): **pick-and-place**" in markdown
    assert "pick-and-place 0.90 · naming-object 0.10" in markdown, "most probable first"
    assert "| src | the mug | [4, 11) | 0.93 | (1, 2, 30, 40) | 0.50 | 2 | relation left_of |" in markdown
    # A phrase without "relation" (the network's box, or a recording from before the step).
    assert "| name | Corasonic | [0, 9) | 0.80 | none |  |  | the network |" in markdown
    assert "| name | Corasonic | [0, 9) | 0.80 | none |  |  |" in markdown


def test_event_lines_say_what_the_matcher_and_the_memory_did() -> None:
    line = text.matcher_line(
        {"view": "right", "name": "Corasonic", "found": True, "index": 0, "score": 0.9}, "src"
    )
    assert line == "matcher src 'Corasonic' on right: found, proposal #0, score 0.90"
    assert "not found" in text.matcher_line({"found": False}, "dst")
    memory = text.memory_line(
        {"event": "memorise", "name": "Innosonic", "view": "front", "box_xyxy": [1, 2, 3, 4]}
    )
    assert memory == "memory memorise: name Innosonic, view front"
