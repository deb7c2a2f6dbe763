"""Character spans <-> token positions, and BIO tags over entity types.

Tags follow `BIO_TAGS`: 0 = O, then (B-type, I-type) per entity type in
`ENTITY_TYPES` order. A token belongs to a span when their character ranges
overlap.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from toolkit.model.records import BIO_TAGS, ENTITY_TYPES
from toolkit.model.text_encoder import CharSpan

IGNORE_INDEX = -100


@dataclass(frozen=True)
class DecodedSpan:
    """A span decoded from BIO tags: chars ``[start, end)``, its tokens and mean tag probability."""

    start: int
    end: int
    entity_type: str
    score: float
    token_indices: tuple[int, ...]


def begin_tag(entity_type: str) -> int:
    return 1 + 2 * ENTITY_TYPES.index(entity_type)


def token_indices(char_spans: Sequence[CharSpan], start: int, end: int) -> list[int]:
    """Indices of the tokens whose character range overlaps ``[start, end)``."""
    return [
        i
        for i, sp in enumerate(char_spans)
        if sp is not None and sp[0] < end and sp[1] > start and sp[1] > sp[0]
    ]


def bio_targets(char_spans: Sequence[CharSpan], phrases: Sequence[tuple[int, int, str]]) -> list[int]:
    """Tag per token for (start, end, entity_type) phrases; special tokens get IGNORE_INDEX.

    Where phrases overlap, the first one listed keeps the token.
    """
    tags = [IGNORE_INDEX if sp is None else 0 for sp in char_spans]
    taken: set[int] = set()
    for start, end, entity_type in phrases:
        idx = [i for i in token_indices(char_spans, start, end) if i not in taken]
        for k, i in enumerate(idx):
            tags[i] = begin_tag(entity_type) + (0 if k == 0 else 1)
        taken.update(idx)
    return tags


def decode_bio(tag_probs: np.ndarray, char_spans: Sequence[CharSpan]) -> list[DecodedSpan]:
    """Spans from per-token tag probabilities (L, 9); an I- tag without its B- opens a span."""
    spans: list[DecodedSpan] = []
    current: list[int] = []
    current_type = ""

    def close() -> None:
        if current:
            first, last = char_spans[current[0]], char_spans[current[-1]]
            assert first is not None and last is not None
            score = float(np.mean([tag_probs[i].max() for i in current]))
            spans.append(DecodedSpan(first[0], last[1], current_type, score, tuple(current)))
        current.clear()

    for i, sp in enumerate(char_spans):
        if sp is None or sp[1] <= sp[0]:
            continue
        tag = int(tag_probs[i].argmax())
        if tag == 0:
            close()
            continue
        entity_type = ENTITY_TYPES[(tag - 1) // 2]
        is_begin = (tag - 1) % 2 == 0
        if is_begin or entity_type != current_type or not current:
            close()
            current_type = entity_type
        current.append(i)
    close()
    return spans


assert len(BIO_TAGS) == 1 + 2 * len(ENTITY_TYPES)
