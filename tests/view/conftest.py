"""Shared set-up of the view tests: a real 2-trial run made with the toolkit once per session,
Rerun's home inside the session's temporary directory, and a reader of `.rrd` files that uses
Rerun's own (`rerun.chunk.RrdReader`)."""

from __future__ import annotations

import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from tests.recording.conftest import isolated_env

ROW_ID = "rerun.controls.RowId"
TINY_PIPELINE = """
[eval_set]
seed = 11
scenes = 1
per_scene = 2
[conditions]
run = ["without_naming"]
[recording]
execution_hz = 2.0
[run]
workers = 1
"""


@pytest.fixture(scope="session", autouse=True)
def rerun_home(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """HOME and the XDG dirs in a temporary directory for every view test: Rerun's CLI (the receiver,
    the web viewer, `rerun mcap convert`) writes its config and analytics there, children inherit it."""
    home = tmp_path_factory.mktemp("rerun-home")
    env = isolated_env(home)
    with pytest.MonkeyPatch.context() as mp:
        for key in ("HOME", "XDG_CONFIG_HOME", "XDG_DATA_HOME", "XDG_CACHE_HOME", "XDG_STATE_HOME"):
            mp.setenv(key, env[key])
        yield home


@pytest.fixture(scope="session")
def recorded_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A run of 2 manipulation trials (1 scene, without naming), made by the toolkit itself (~30 s)."""
    from toolkit.trials.pipeline import parse_pipeline
    from toolkit.trials.run import run_pipeline

    run_dir = tmp_path_factory.mktemp("run") / "run"
    summary = run_pipeline(parse_pipeline(TINY_PIPELINE, source="tiny.toml"), run_dir, progress=False)
    assert summary.finished == 2
    return run_dir


@pytest.fixture(scope="session")
def recorded_trial(recorded_run: Path) -> Path:
    return sorted((recorded_run / "trials").glob("*.mcap"))[0]


@dataclass
class Store:
    """One store (a recording or a blueprint) of an .rrd: its chunks' record batches by entity path
    (without the leading slash, as `toolkit.view.entities` writes them)."""

    application_id: str
    recording_id: str
    batches: dict[str, list[Any]] = field(default_factory=dict)

    def columns(self, entity: str) -> set[str]:
        """The component columns (`Archetype:component`) of an entity."""
        return {n for b in self.batches.get(entity, []) for n in b.schema.names if ":" in n}

    def values(self, entity: str, column: str) -> list[Any]:
        """Every row's value of a column, over the entity's chunks (rows without it left out)."""
        return [
            v
            for b in self.batches.get(entity, [])
            if column in b.schema.names
            for v in b.column(column).to_pylist()
        ]

    def rows(self, entity: str, column: str, timeline: str) -> list[tuple[Any, Any]]:
        """(time, value) of every row of a column, on a timeline (ns; None for static rows)."""
        import pyarrow as pa

        out = []
        for b in self.batches.get(entity, []):
            if column not in b.schema.names:
                continue
            if timeline in b.schema.names:
                times = b.column(timeline).cast(pa.int64()).to_pylist()  # ns, exactly
            else:
                times = [None] * b.num_rows
            out += list(zip(times, b.column(column).to_pylist(), strict=True))
        return out

    @property
    def name(self) -> str:
        """The recording's name: the last one sent (highest row id), as the viewer shows it."""
        named = [
            (row_id, value)
            for b in self.batches.get("__properties", [])
            if "RecordingInfo:name" in b.schema.names
            for row_id, value in zip(
                b.column(ROW_ID).to_pylist(), b.column("RecordingInfo:name").to_pylist(), strict=True
            )
        ]
        # Row ids are TUIDs: 16 bytes that sort by the time they were made.
        return str(max(named, key=lambda rv: bytes(rv[0]))[1][0]) if named else ""


def read_rrd(path: Path, *, blueprints: bool = False) -> list[Store]:
    """The recordings (or the blueprints) of an .rrd file, read with Rerun's own reader."""
    import rerun as rr

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a file written by Rerun's receiver has no footer: it warns
        reader = rr.chunk.RrdReader(path)
        entries = reader.blueprints() if blueprints else reader.recordings()
        out = []
        for entry in entries:
            store = Store(entry.application_id, entry.recording_id)
            for chunk in reader.stream(store=entry).to_chunks():
                store.batches.setdefault(str(chunk.entity_path).lstrip("/"), []).append(
                    chunk.to_record_batch()
                )
            out.append(store)
    return out
