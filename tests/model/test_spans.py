"""BIO tags from character spans and back."""

from __future__ import annotations

import numpy as np

from toolkit.model.phrase_decoding import decode_phrases
from toolkit.model.records import BIO_TAGS
from toolkit.model.spans import IGNORE_INDEX, bio_targets, token_indices

TEXT = "put Zoë on the 太郎 plate"
SPANS = (None, (0, 3), (4, 7), (8, 10), (11, 14), (15, 16), (16, 17), (18, 23), None)


def _one_hot(tags: list[int]) -> np.ndarray:
    probs = np.full((len(tags), len(BIO_TAGS)), 0.01)
    for i, t in enumerate(tags):
        probs[i, max(t, 0)] = 0.9
    return probs


def test_bio_round_trip() -> None:
    phrases = [(4, 7, "name"), (11, 23, "dst")]
    tags = bio_targets(SPANS, phrases)
    assert tags[0] == IGNORE_INDEX and tags[-1] == IGNORE_INDEX
    assert [BIO_TAGS[t] for t in tags[1:-1]] == ["O", "B-name", "O", "B-dst", "I-dst", "I-dst", "I-dst"]
    decoded = decode_phrases(_one_hot(tags), SPANS, TEXT)
    assert [(d.start, d.end, d.entity_type) for d in decoded] == phrases
    assert TEXT[decoded[0].start : decoded[0].end] == "Zoë"
    assert decoded[1].token_indices == (4, 5, 6, 7)


def test_token_indices_overlap() -> None:
    assert token_indices(SPANS, 15, 17) == [5, 6]
    assert token_indices(SPANS, 5, 6) == [2]
    assert token_indices(SPANS, 30, 40) == []
