"""Grammar-constrained phrase decoding: word pieces share a label, the class fixes the phrases."""

from __future__ import annotations

import numpy as np

from toolkit.model.phrase_decoding import PHRASE_GRAMMAR, decode_phrases, words_of
from toolkit.model.records import BIO_TAGS
from toolkit.model.text_encoder import CharSpan


def _pieces(text: str, cuts: dict[str, int] | None = None) -> tuple[CharSpan, ...]:
    """[CLS], one token per space-separated word (split once at cuts[word]), [SEP]."""
    spans: list[CharSpan] = [None]
    pos = 0
    for word in text.split(" "):
        cut = (cuts or {}).get(word)
        if cut:
            spans += [(pos, pos + cut), (pos + cut, pos + len(word))]
        else:
            spans.append((pos, pos + len(word)))
        pos += len(word) + 1
    return (*spans, None)


def _probs(tags: list[dict[str, float] | str]) -> np.ndarray:
    """Per real token: a tag name (p = 0.9) or a {tag: p} dict; the rest of the mass spread evenly."""
    rows = [np.full(len(BIO_TAGS), 1.0 / len(BIO_TAGS))]  # [CLS]
    for tag in tags:
        wanted = {tag: 0.9} if isinstance(tag, str) else tag
        row = np.full(len(BIO_TAGS), (1.0 - sum(wanted.values())) / (len(BIO_TAGS) - len(wanted)))
        for name, p in wanted.items():
            row[BIO_TAGS.index(name)] = p
        rows.append(row)
    rows.append(rows[0])  # [SEP]
    return np.stack(rows)


def _read(
    text: str, spans: tuple[CharSpan, ...], probs: np.ndarray, cls: str | None
) -> list[tuple[str, str]]:
    return [(d.entity_type, text[d.start : d.end]) for d in decode_phrases(probs, spans, text, cls)]


def test_word_pieces_take_one_label() -> None:
    text = "put the leftmost cup on the tray"
    spans = _pieces(text, {"leftmost": 4})
    assert words_of(spans, text) == [[1], [2], [3, 4], [5], [6], [7], [8]]
    # "most" alone looks like the start of a new phrase; the word "leftmost" cannot be split.
    probs = _probs(
        [
            "O",
            "B-src",
            {"I-src": 0.45, "B-dst": 0.1},
            {"B-src": 0.5, "I-src": 0.4},
            "I-src",
            "O",
            "B-dst",
            "I-dst",
        ]
    )
    assert _read(text, spans, probs, None) == [("src", "the leftmost cup"), ("dst", "the tray")]


def test_pick_and_place_keeps_one_phrase_per_role() -> None:
    text = "get hold of the cup and set it on the plate"
    spans = _pieces(text)
    probs = _probs(
        ["O", "O", {"B-src": 0.6, "O": 0.3}, "B-src", "I-src", "O", "O", "O", "O", "B-dst", "I-dst"]
    )
    # Without a class the stray "of" stays a phrase; pick-and-place allows one src-role phrase.
    assert _read(text, spans, probs, None) == [("src", "of"), ("src", "the cup"), ("dst", "the plate")]
    assert _read(text, spans, probs, "pick-and-place") == [("src", "the cup"), ("dst", "the plate")]


def test_a_type_flip_inside_a_phrase_is_mended() -> None:
    text = "put the lime on the light green teacup"
    spans = _pieces(text)
    probs = _probs(["O", "B-src", "I-src", "O", "B-dst", {"B-src": 0.5, "I-dst": 0.4}, "I-dst", "I-dst"])
    assert _read(text, spans, probs, "pick-and-place") == [
        ("src", "the lime"),
        ("dst", "the light green teacup"),
    ]


def test_naming_phrases_may_touch_pick_and_place_phrases_may_not() -> None:
    text = "call the mug Bob"
    spans = _pieces(text)
    probs = _probs(["O", "B-object_to_be_named", "I-object_to_be_named", "B-name"])
    assert _read(text, spans, probs, "naming-object") == [("object_to_be_named", "the mug"), ("name", "Bob")]
    assert PHRASE_GRAMMAR["naming-object"].may_touch and not PHRASE_GRAMMAR["pick-and-place"].may_touch
    text = "put the cup the plate"
    probs = _probs(["O", "B-src", "I-src", "B-dst", "I-dst"])
    found = _read(text, _pieces(text), probs, "pick-and-place")
    assert len(found) == 2 and found[0][1] != "the cup"  # a word must separate the two phrases


def test_a_confident_reading_is_never_overruled() -> None:
    text = "put Bob in the blue bowl"
    spans = _pieces(text)
    probs = _probs(["O", "B-name", "O", "B-dst", "I-dst", "I-dst"])
    for cls in (None, "pick-and-place", "instruction-not-supported"):
        assert _read(text, spans, probs, cls) == [("name", "Bob"), ("dst", "the blue bowl")]


def test_too_short_for_the_grammar_falls_back_to_the_free_reading() -> None:
    text = "cup"
    assert _read(text, _pieces(text), _probs(["B-src"]), "pick-and-place") == [("src", "cup")]
    assert decode_phrases(_probs([]), (None, None), "", "pick-and-place") == []


def test_a_name_never_keeps_the_punctuation_around_it_in_any_script() -> None:
    from toolkit.language.names import NameBank

    bank = NameBank.from_rng(np.random.default_rng(0))
    one_per_source = {e.source: e.name for e in bank.entries}
    assert len(one_per_source) >= 10  # every locale of the bank, plus the composed kinds
    for name in one_per_source.values():
        text = f"This one is «{name}», remember that."
        words = text.split(" ")
        # Each space-separated word is one token, but the guillemets and the comma are tokens
        # of their own, tagged as if the name ran over them.
        spans: list[CharSpan] = [None]
        tags: list[dict[str, float] | str] = []
        pos = 0
        first_name_word, last_name_word = 3, 3 + len(name.split(" ")) - 1
        for k, word in enumerate(words):
            if k == first_name_word:
                spans += [(pos, pos + 1), (pos + 1, pos + len(word))]
                tags += ["B-name", "I-name"]
            elif k == last_name_word and k != first_name_word:
                spans += [(pos, pos + len(word) - 2), (pos + len(word) - 2, pos + len(word))]
                tags += ["I-name", "I-name"]
            elif first_name_word < k < last_name_word:
                spans.append((pos, pos + len(word)))
                tags.append("I-name")
            else:
                spans.append((pos, pos + len(word)))
                tags.append("B-object_to_be_named" if k == 0 else "I-object_to_be_named" if k == 1 else "O")
            pos += len(word) + 1
        if first_name_word == last_name_word:  # «Name», -> «  Name  », as three tokens
            start = text.index("«")
            spans[4:6] = [(start, start + 1), (start + 1, start + 1 + len(name)),
                          (start + 1 + len(name), start + 3 + len(name))]
            tags[3:5] = ["B-name", "I-name", "I-name"]
        spans.append(None)
        read = _read(text, tuple(spans), _probs(tags), "naming-object")
        assert ("name", name) in read, (name, read)
