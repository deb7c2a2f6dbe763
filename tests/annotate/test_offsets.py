"""Offsets at Label Studio's boundary: code points, UTF-16 units, and the selected text deciding."""

from __future__ import annotations

import pytest

from toolkit.annotate.offsets import from_label_studio, python_offset, to_label_studio, utf16_offset
from toolkit.errors import AnnotationError

TEXT = "put 🦔 Ёжик on 𠀋盒子"


def test_utf16_offsets_count_astral_characters_twice() -> None:
    # "put " 4 units, the hedgehog 2, a space: Ё starts at unit 7 (code point 6)
    assert utf16_offset(TEXT, 6) == 7
    assert python_offset(TEXT, 7) == 6
    start = TEXT.index("𠀋")
    assert utf16_offset(TEXT, start + 1) == utf16_offset(TEXT, start) + 2
    assert python_offset(TEXT, utf16_offset(TEXT, len(TEXT))) == len(TEXT)
    with pytest.raises(AnnotationError, match="splits"):
        python_offset(TEXT, 5)  # inside the hedgehog's surrogate pair


@pytest.mark.parametrize("phrase", ["🦔 Ёжик", "Ёжик", "𠀋盒子", "盒子"])
def test_spans_come_back_in_python_offsets_from_either_unit(phrase: str) -> None:
    start, end = TEXT.index(phrase), TEXT.index(phrase) + len(phrase)
    assert from_label_studio(TEXT, start, end, phrase) == (start, end)
    u_start, u_end = to_label_studio(TEXT, start, end, "utf16")
    assert from_label_studio(TEXT, u_start, u_end, phrase) == (start, end)


def test_a_span_whose_offsets_hold_neither_reading_of_its_text_is_an_error() -> None:
    with pytest.raises(AnnotationError, match="not the selected text 'Ёжик'"):
        from_label_studio(TEXT, 0, 3, "Ёжик")
    with pytest.raises(AnnotationError, match="out of range"):
        from_label_studio(TEXT, 5, 99, None)
