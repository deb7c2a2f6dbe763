"""Character spans <-> token positions, and BIO tags over entity types.

Tags follow `BIO_TAGS`: 0 = O, then (B-type, I-type) per entity type in
`ENTITY_TYPES` order. A token belongs to a span when their character ranges
overlap.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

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


assert len(BIO_TAGS) == 1 + 2 * len(ENTITY_TYPES)
