"""Training-time text augmentation: stray words inserted outside the phrases.

The model is scored on templates it never saw, whose verbs and fillers
("get hold *of*", "would look nice on") are words it has only ever seen in
no phrase at all, or not at all. Training texts here come from a fixed set
of templates, so the tagger can learn "a word I do not know starts a
phrase". Inserting common English words (faker's en_US lorem list) at word
boundaries outside the phrases, with the phrases' offsets moved to match,
teaches that unknown words between and around phrases are outside them.

Words that occur inside any training phrase are left out of the list, so
that an inserted word is never one that could belong to an object's phrase
("animal", "box", "left"). Insertions only add words: deleting or replacing one
could remove the verb that decides the class ("balance the notebook on ...").
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Iterable, Sequence

import numpy as np

from toolkit.model.records import SampleLabels

_WORD = re.compile(r"[^\W_]+", re.UNICODE)


def filler_words(labels: Iterable[SampleLabels]) -> tuple[str, ...]:
    """faker's common English words that occur in none of these samples' phrases (lower-case ones only)."""
    from faker.providers.lorem.en_US import Provider

    taken = {
        w.lower() for item in labels for p in item.phrases for w in _WORD.findall(item.text[p.start : p.end])
    }
    return tuple(w for w in Provider.word_list if w.isalpha() and w.islower() and w not in taken)


def insertion_points(text: str, phrases: Sequence[tuple[int, int]]) -> list[int]:
    """Character offsets where a word may go: the start, and after each space, never inside a phrase."""
    points = [0] + [m.end() for m in re.finditer(r" +", text)]
    return [p for p in points if not any(start < p < end for start, end in phrases)]


def insert_words(
    labels: SampleLabels, rng: np.random.Generator, words: Sequence[str], count: int
) -> SampleLabels:
    """``labels`` with ``count`` words from ``words`` inserted at random `insertion_points`."""
    text = labels.text
    phrases = list(labels.phrases)
    for _ in range(count):
        points = insertion_points(text, [(p.start, p.end) for p in phrases])
        at = points[int(rng.integers(len(points)))]
        word = words[int(rng.integers(len(words)))] + " "
        text = text[:at] + word + text[at:]
        shift = len(word)
        phrases = [
            dataclasses.replace(p, start=p.start + shift, end=p.end + shift) if p.start >= at else p
            for p in phrases
        ]
    return dataclasses.replace(labels, text=text, phrases=tuple(phrases))


def augment_batch(
    labels: Sequence[SampleLabels],
    rng: np.random.Generator,
    words: Sequence[str],
    probability: float,
    max_words: int = 2,
) -> list[SampleLabels | None]:
    """Per sample, with ``probability``, a copy with 1..max_words of ``words`` inserted; None = as is."""
    if probability <= 0 or not words:
        return [None] * len(labels)
    out: list[SampleLabels | None] = []
    for item in labels:
        if rng.random() < probability:
            out.append(insert_words(item, rng, words, int(rng.integers(1, max_words + 1))))
        else:
            out.append(None)
    return out


__all__ = ["augment_batch", "filler_words", "insert_words", "insertion_points"]
