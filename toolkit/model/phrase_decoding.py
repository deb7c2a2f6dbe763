"""Typed phrases from per-token BIO probabilities: Viterbi over words, under the class's grammar.

Greedy per-token argmax breaks phrases on words it has not seen in
training ("the" dst / "light" src / "green teacup" dst) and opens one-word
phrases on stray verbs ("Get hold *of* the cup"). Two constraints that every
instruction of the generator obeys remove most of that:

- Words, not word pieces. A phrase starts and ends on word boundaries: the
  pieces of one word ("left" + "##most") take one label, B-x then I-x.
- The instruction class fixes how many phrases of which types there are
  (`PHRASE_GRAMMAR`): pick-and-place has one phrase for the thing to move
  (src, or a name) and one for where it goes (dst, or a name), in either
  order, with at least one word between them; naming-object has one name
  and one object_to_be_named, in either order, possibly adjacent ("call the
  mug Bob"). Not-supported instructions have no fixed shape: any number of
  phrases, I-x only after B-x or I-x.

The decoder finds the labelling of highest total log probability that the
grammar allows (a Viterbi pass per allowed phrase order), so a confident
model is never overruled and an unsure one is pulled to the nearest
well-formed reading. ``instruction_class=None`` applies only the word and
BIO constraints.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from toolkit.model.records import ENTITY_TYPES
from toolkit.model.spans import DecodedSpan, begin_tag
from toolkit.model.text_encoder import CharSpan

_FLOOR = 1e-9


@dataclass(frozen=True)
class ClassGrammar:
    """Allowed phrase-type orders for one instruction class; ``may_touch``: no word needed between the two."""

    orders: tuple[tuple[str, str], ...]
    may_touch: bool


def _both_orders(first: Sequence[str], second: Sequence[str]) -> tuple[tuple[str, str], ...]:
    pairs = {(a, b) for a in first for b in second} | {(b, a) for a in first for b in second}
    return tuple(sorted(pairs))


PHRASE_GRAMMAR: dict[str, ClassGrammar] = {
    "pick-and-place": ClassGrammar(_both_orders(("src", "name"), ("dst", "name")), may_touch=False),
    "naming-object": ClassGrammar(_both_orders(("name",), ("object_to_be_named",)), may_touch=True),
}


def words_of(char_spans: Sequence[CharSpan], text: str) -> list[list[int]]:
    """Token indices grouped into words: a piece that touches an alphanumeric neighbour joins its word."""
    words: list[list[int]] = []
    prev_end = -1
    for i, sp in enumerate(char_spans):
        if sp is None or sp[1] <= sp[0]:
            prev_end = -1
            continue
        joins = (
            words
            and sp[0] == prev_end
            and text[sp[0] - 1 : sp[0]].isalnum()
            and text[sp[0] : sp[0] + 1].isalnum()
        )
        if joins:
            words[-1].append(i)
        else:
            words.append([i])
        prev_end = sp[1]
    return words


def _word_scores(log_probs: np.ndarray, words: list[list[int]]) -> dict[str, list[Any]]:
    """Per word: log P(O), and log P(B-type) and log P(I-type) per entity type, summed over its pieces.

    Returned as Python lists: the Viterbi passes index single numbers, which
    lists serve several times faster than numpy arrays.
    """
    tokens = np.array([t for w in words for t in w])
    starts = np.cumsum([0] + [len(w) for w in words[:-1]])
    first = np.array([w[0] for w in words])
    rows = log_probs[tokens]
    begin_tags = np.array([begin_tag(t) for t in ENTITY_TYPES])
    o = np.add.reduceat(rows[:, 0], starts)
    inside = np.add.reduceat(rows[:, begin_tags + 1], starts, axis=0)
    b = inside - log_probs[first][:, begin_tags + 1] + log_probs[first][:, begin_tags]
    return {"O": o.tolist(), "B": b.tolist(), "I": inside.tolist()}


# An emission is what a word is labelled: ("O", -1), ("B", type index) or ("I", type index).
Emission = tuple[str, int]
# A transition of a labelling automaton: (from state, to state, emission of the word taken).
Transition = tuple[int, int, Emission]


def _free_automaton(n_types: int) -> tuple[int, list[int], list[Transition]]:
    """State 0 = outside, 1 + k = inside a type-k phrase; I-k only after B-k / I-k."""
    states = list(range(1 + n_types))
    moves: list[Transition] = [(s, 0, ("O", -1)) for s in states]
    for k in range(n_types):
        moves += [(s, 1 + k, ("B", k)) for s in states] + [(1 + k, 1 + k, ("I", k))]
    return len(states), states, moves


def _ordered_automaton(types: tuple[int, int], may_touch: bool) -> tuple[int, list[int], list[Transition]]:
    """O* P1 O+ P2 O* (O* between when ``may_touch``).

    States: 0 before, 1 in P1, 2 between, 3 in P2, 4 after.
    """
    first, second = types
    moves: list[Transition] = [
        (0, 0, ("O", -1)),
        (0, 1, ("B", first)),
        (1, 1, ("I", first)),
        (1, 2, ("O", -1)),
        (2, 2, ("O", -1)),
        (2, 3, ("B", second)),
        (3, 3, ("I", second)),
        (3, 4, ("O", -1)),
        (4, 4, ("O", -1)),
    ]
    if may_touch:
        moves.append((1, 3, ("B", second)))
    return 5, [3, 4], moves


def _viterbi(
    n_states: int, finals: list[int], moves: list[Transition], scores: dict[str, list[Any]], n_words: int
) -> tuple[float, list[Emission]]:
    """Best emission sequence from state 0 that ends in a final state; -inf when none exists."""
    best = [0.0] + [-math.inf] * (n_states - 1)
    back: list[list[tuple[int, Emission] | None]] = []
    for w in range(n_words):
        new = [-math.inf] * n_states
        ptr: list[tuple[int, Emission] | None] = [None] * n_states
        o_w, b_w, i_w = scores["O"][w], scores["B"][w], scores["I"][w]
        for src, dst, (kind, k) in moves:
            value = best[src] + (o_w if kind == "O" else b_w[k] if kind == "B" else i_w[k])
            if value > new[dst]:
                new[dst], ptr[dst] = value, (src, (kind, k))
        best = new
        back.append(ptr)
    state = max(finals, key=lambda s: best[s])
    total = best[state]
    if total == -math.inf:
        return total, []
    emitted: list[Emission] = []
    for w in range(n_words - 1, -1, -1):
        step = back[w][state]
        assert step is not None
        state, emission = step
        emitted.append(emission)
    return total, emitted[::-1]


def _phrases(emitted: list[Emission]) -> list[tuple[int, int, int]]:
    """Emissions per word -> (first word, last word, type index) per phrase."""
    phrases: list[tuple[int, int, int]] = []
    for w, (kind, k) in enumerate(emitted):
        if kind == "B":
            phrases.append((w, w, k))
        elif kind == "I":
            phrases[-1] = (phrases[-1][0], w, k)
    return phrases


def decode_phrases(
    tag_probs: np.ndarray,
    char_spans: Sequence[CharSpan],
    text: str,
    instruction_class: str | None = None,
) -> list[DecodedSpan]:
    """Typed spans from (L, n_tags) tag probabilities; see the module docstring for the constraints."""
    words = words_of(char_spans, text)
    if not words:
        return []
    log_probs = np.log(np.maximum(np.asarray(tag_probs, dtype=np.float64), _FLOOR))
    scores = _word_scores(log_probs, words)
    grammar = PHRASE_GRAMMAR.get(instruction_class or "")
    automata = (
        [_free_automaton(len(ENTITY_TYPES))]
        if grammar is None
        else [
            _ordered_automaton((ENTITY_TYPES.index(a), ENTITY_TYPES.index(b)), grammar.may_touch)
            for a, b in grammar.orders
        ]
    )
    best, emitted = -math.inf, []
    for n_states, finals, moves in automata:
        total, found = _viterbi(n_states, finals, moves, scores, len(words))
        if total > best:
            best, emitted = total, found
    if not emitted:  # too few words for the class's phrases: fall back to the free reading
        _, emitted = _viterbi(*_free_automaton(len(ENTITY_TYPES)), scores, len(words))
    phrases = [(*_trimmed(words, first, last, char_spans, text), k) for first, last, k in _phrases(emitted)]
    return [_span(words, first, last, k, tag_probs, char_spans) for first, last, k in phrases]


def _trimmed(
    words: list[list[int]], first: int, last: int, char_spans: Sequence[CharSpan], text: str
) -> tuple[int, int]:
    """The phrase's word range without punctuation-only words at its edges.

    A name is often followed by punctuation ("This one is Юлий, remember
    that."), and a tag that runs one word too far would make the name
    "Юлий," and every later use of it fail. Punctuation inside a phrase
    ("O'Neil") stays.
    """

    def is_punctuation(w: int) -> bool:
        a, b = char_spans[words[w][0]], char_spans[words[w][-1]]
        assert a is not None and b is not None
        return not any(ch.isalnum() for ch in text[a[0] : b[1]])

    while last > first and is_punctuation(last):
        last -= 1
    while first < last and is_punctuation(first):
        first += 1
    return first, last


def _span(
    words: list[list[int]],
    first: int,
    last: int,
    type_index: int,
    tag_probs: np.ndarray,
    char_spans: Sequence[CharSpan],
) -> DecodedSpan:
    tokens = [t for w in words[first : last + 1] for t in w]
    tag = begin_tag(ENTITY_TYPES[type_index])
    probs = [tag_probs[t, tag if i == 0 else tag + 1] for i, t in enumerate(tokens)]
    start, end = char_spans[tokens[0]], char_spans[tokens[-1]]
    assert start is not None and end is not None
    return DecodedSpan(start[0], end[1], ENTITY_TYPES[type_index], float(np.mean(probs)), tuple(tokens))


__all__ = ["PHRASE_GRAMMAR", "ClassGrammar", "decode_phrases", "words_of"]
