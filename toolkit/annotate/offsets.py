"""Text offsets at Label Studio's boundary.

The toolkit's spans are Python character offsets (code points) `[start, end)`. A browser's
strings count UTF-16 code units, so a character outside the Basic Multilingual Plane (an emoji,
some CJK) counts twice there. Label Studio 1.23.2's `<Text>` tag converts: the offsets it saves
for a span selected in the browser, and those it highlights for a prediction, are code points
(measured with Chromium on a text with an emoji before a Cyrillic name; tests/annotate/
test_browser.py keeps checking it). Older servers and `<HyperText>` tags saved UTF-16 units.
Every Label Studio span result also carries the selected `text`, so a pull reads offsets in the
unit under which that text is found, and rejects a span that fits neither.
"""

from __future__ import annotations

from typing import Literal

from toolkit.errors import AnnotationError

Unit = Literal["codepoint", "utf16"]

# What a push writes (Label Studio 1.23.2's `<Text>` counts code points; see the module docstring).
PUSH_UNIT: Unit = "codepoint"


def utf16_offset(text: str, index: int) -> int:
    """The UTF-16 code-unit offset of the Python (code point) offset `index` into `text`."""
    if not 0 <= index <= len(text):
        raise AnnotationError(f"offset {index} is outside a text of {len(text)} characters")
    return index + sum(1 for ch in text[:index] if ord(ch) > 0xFFFF)


def python_offset(text: str, unit_offset: int) -> int:
    """The Python offset of a UTF-16 code-unit offset; AnnotationError when it falls inside a
    surrogate pair or past the end."""
    units = 0
    for index, ch in enumerate(text):
        if units == unit_offset:
            return index
        units += 2 if ord(ch) > 0xFFFF else 1
        if units > unit_offset:
            raise AnnotationError(f"UTF-16 offset {unit_offset} splits the character {ch!r} at {index}")
    if units == unit_offset:
        return len(text)
    raise AnnotationError(f"UTF-16 offset {unit_offset} is past the end of a text of {units} units")


def to_label_studio(text: str, start: int, end: int, unit: Unit = PUSH_UNIT) -> tuple[int, int]:
    """A Python span as Label Studio offsets in `unit`."""
    if unit == "codepoint":
        return start, end
    return utf16_offset(text, start), utf16_offset(text, end)


def from_label_studio(text: str, start: int, end: int, selected: str | None) -> tuple[int, int]:
    """Python offsets of a Label Studio span whose selected text is `selected` (None: trust code
    points). AnnotationError when neither unit gives back the selected text."""
    if selected is None or text[start:end] == selected:
        if not 0 <= start < end <= len(text):
            raise AnnotationError(
                f"span [{start}, {end}) is out of range for a text of {len(text)} characters"
            )
        return start, end
    try:
        py_start, py_end = python_offset(text, start), python_offset(text, end)
    except AnnotationError:
        py_start, py_end = -1, -1
    if py_start >= 0 and text[py_start:py_end] == selected:
        return py_start, py_end
    raise AnnotationError(
        f"span [{start}, {end}) holds {text[start:end]!r} in code points and "
        f"{text[py_start:py_end] if py_start >= 0 else 'nothing'!r} in UTF-16 units, not the selected "
        f"text {selected!r}"
    )
