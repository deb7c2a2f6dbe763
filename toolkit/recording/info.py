"""Summaries of a trial file or a run directory, for `nametk logs info`.

`trial_info` reads only the summary, the message indexes and the small
topics' chunks (the outcome), never an image. `run_info` reads the run's
`trials.parquet` index when there is one: columns `file` (relative path),
`status` ("finished" for a trial that ran to its outcome), `kind`,
`condition` and, optionally, `success` (bool; missing/None for a trial
without an outcome); otherwise it lists `trials/*.mcap`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from toolkit.errors import RecordingError
from toolkit.evaluate.statistics import Rate
from toolkit.recording import schema
from toolkit.recording.reader import TopicInfo, open_trial
from toolkit.recording.verify import RUN_INDEX, TRIALS_DIR


@dataclass(frozen=True)
class TrialInfo:
    """One trial file: size, metadata, topics (counts, rates), time span and outcome payload."""

    path: Path
    size_bytes: int
    metadata: dict[str, str]
    topics: list[TopicInfo]
    start_ns: int
    end_ns: int
    outcome: dict[str, Any] | None

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) / 1e9

    @property
    def recovered(self) -> bool:
        return self.metadata.get("recovered") == "true"


@dataclass(frozen=True)
class RunInfo:
    """A run directory: trial counts by (kind, condition, status), success rates by (kind, condition)
    over finished trials with a success value, the bytes of its trial files, and the files when there
    is no index."""

    path: Path
    trials: int
    total_bytes: int
    counts: dict[tuple[str, str, str], int] = field(default_factory=dict)
    success: dict[tuple[str, str], Rate] = field(default_factory=dict)
    files: list[Path] = field(default_factory=list)
    indexed: bool = False


def trial_info(path: str | Path) -> TrialInfo:
    """Summarise one finished trial file (RecordingError if it cannot be opened: see `recover`)."""
    log = open_trial(path)
    outcomes = log.json_messages(schema.OUTCOME_TOPIC) if schema.OUTCOME_TOPIC in log.topic_counts() else []
    return TrialInfo(
        path=log.path,
        size_bytes=log.path.stat().st_size,
        metadata=log.metadata,
        topics=log.topics(),
        start_ns=log.start_time_ns,
        end_ns=log.end_time_ns,
        outcome=outcomes[-1] if outcomes else None,
    )


def run_info(run_dir: str | Path) -> RunInfo:
    """Summarise a run directory from its index, or list its trial files when it has none."""
    root = Path(run_dir)
    if not root.is_dir():
        raise RecordingError(f"{root}: no such run directory")
    files = sorted((root / TRIALS_DIR).glob("*.mcap"))
    total = sum(f.stat().st_size for f in files)
    index = root / RUN_INDEX
    if not index.is_file():
        if not files:
            raise RecordingError(f"{root}: no {TRIALS_DIR}/*.mcap and no {RUN_INDEX}: not a run directory")
        return RunInfo(root, len(files), total, files=files)
    import pandas as pd

    try:
        table = pd.read_parquet(index)
    except (OSError, ValueError) as exc:
        raise RecordingError(f"{index}: cannot read the run index: {exc}") from exc
    for column in ("kind", "condition", "status"):
        if column not in table.columns:
            table[column] = "?"
    counts = {
        (str(k), str(c), str(s)): int(n)
        for (k, c, s), n in table.groupby(["kind", "condition", "status"], dropna=False).size().items()
    }
    success: dict[tuple[str, str], Rate] = {}
    if "success" in table.columns:
        done = table[(table["status"] == "finished") & table["success"].notna()]
        for (kind, condition), group in done.groupby(["kind", "condition"]):
            success[(str(kind), str(condition))] = Rate.of(bool(v) for v in group["success"])
    return RunInfo(root, len(table), total, counts=counts, success=success, files=files, indexed=True)
