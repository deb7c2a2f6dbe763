"""How one bag becomes trials: instructions (from a topic or a sidecar file) and their time spans.

- `split = "instruction"`: a trial per instruction, from it up to the next
  one (the last up to the end of the bag), cut at `max_duration_s`.
- `split = "windows"`: a trial per window (seconds from the bag's start),
  whose instruction is the first one inside it; a window without one is an
  error naming it.

Kinds come in turn from the mapping's `kinds` (the paper's procedure:
naming, then manipulation) unless a sidecar row names its own. An episode
groups a naming trial with the manipulation trials after it, up to the next
naming trial: they share a memory of names when the run is replayed.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

from toolkit.errors import BagError
from toolkit.ros2.mapping import KINDS, TrialSplit

NS_PER_S = 1_000_000_000


@dataclass(frozen=True)
class TimedInstruction:
    """An instruction and when it was given (ns since the epoch); `kind` "" = the mapping's turn."""

    time_ns: int
    text: str
    kind: str = ""


@dataclass(frozen=True)
class TrialWindow:
    """One trial to import: [start_ns, end_ns), its instruction, kind and episode (0-based)."""

    index: int
    start_ns: int
    end_ns: int
    instruction: TimedInstruction
    kind: str
    episode: int


def read_sidecar(path: Path) -> list[TimedInstruction]:
    """Instructions from a .csv (header row) or .jsonl file: `time_ns` (int) or `time_s` (float, since the
    epoch), `text`, and optionally `kind` (naming | manipulation). BagError names the file and the row."""
    if not path.is_file():
        raise BagError(f"instruction sidecar {path}: no such file")
    text = path.read_text(encoding="utf-8")
    rows: list[dict[str, object]]
    if path.suffix == ".csv":
        rows = list(csv.DictReader(text.splitlines()))
    else:
        rows = []
        for n, line in enumerate(text.splitlines(), start=1):
            if not line.strip():
                continue
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError as exc:
                raise BagError(f"instruction sidecar {path} line {n}: not JSON ({exc})") from exc
    return sorted(
        (_sidecar_row(row, path, n) for n, row in enumerate(rows, start=1)), key=lambda i: i.time_ns
    )


def _sidecar_row(row: object, path: Path, n: int) -> TimedInstruction:
    where = f"instruction sidecar {path} row {n}"
    if not isinstance(row, dict) or not str(row.get("text") or "").strip():
        raise BagError(f"{where}: needs a non-empty text")
    try:
        if row.get("time_ns") not in (None, ""):
            time_ns = int(str(row["time_ns"]))
        elif row.get("time_s") not in (None, ""):
            time_ns = round(float(str(row["time_s"])) * NS_PER_S)
        else:
            raise BagError(f"{where}: needs time_ns (int) or time_s (seconds since the epoch)")
    except ValueError as exc:
        raise BagError(f"{where}: the time is not a number ({exc})") from exc
    kind = str(row.get("kind") or "")
    if kind and kind not in KINDS:
        raise BagError(f"{where}: kind must be one of {', '.join(KINDS)}, got {kind!r}")
    return TimedInstruction(time_ns, str(row["text"]).strip(), kind)


def split_trials(
    instructions: list[TimedInstruction],
    settings: TrialSplit,
    *,
    bag_start_ns: int,
    bag_end_ns: int,
    where: str,
) -> list[TrialWindow]:
    """The trials of one bag (see the module docstring); BagError when there are none."""
    if not instructions:
        raise BagError(f"{where}: no instruction in the bag's time span: nothing to import")
    spans: list[tuple[int, int, TimedInstruction]] = []
    if settings.split == "instruction":
        ends = [i.time_ns for i in instructions[1:]] + [bag_end_ns + 1]
        spans = [(i.time_ns, end, i) for i, end in zip(instructions, ends, strict=True)]
    else:
        for start_s, end_s in settings.windows_s:
            start, end = bag_start_ns + round(start_s * NS_PER_S), bag_start_ns + round(end_s * NS_PER_S)
            inside = [i for i in instructions if start <= i.time_ns < end]
            if not inside:
                raise BagError(f"{where}: window [{start_s:g}, {end_s:g}] s holds no instruction")
            spans.append((start, end, inside[0]))
    if settings.max_duration_s > 0:
        cap = round(settings.max_duration_s * NS_PER_S)
        spans = [(s, min(e, s + cap), i) for s, e, i in spans]
    kinds = [i.kind or settings.kinds[n % len(settings.kinds)] for n, (_, _, i) in enumerate(spans)]
    out, episode = [], -1
    for n, ((start, end, instruction), kind) in enumerate(zip(spans, kinds, strict=True)):
        if kind == "naming" or episode < 0 or "naming" not in kinds:
            episode += 1
        out.append(TrialWindow(n, start, end, instruction, kind, episode))
    return out
