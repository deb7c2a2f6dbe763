"""A run folder's files, and its index `trials.parquet`.

    RUN_DIR/
      run.json                 the pipeline and the provenance (written once; a resume checks it)
      trials.parquet           one row per trial (`TrialResult`), written atomically
      trials/<trial_id>.mcap   one recording per trial
      trials/<trial_id>.json   the trial's row, written atomically after its MCAP is closed: the
                               mark of a finished trial (what a resume skips)
      trials/interrupted/      recordings of interrupted attempts, set aside when the trial runs again
      memory/<scene_id>.sqlite the memory of named objects of one table scene (with naming)
      eval_set/                the eval set, when the pipeline makes it

An `.mcap` without its `.json` is an interrupted trial: the index lists it
with status `interrupted` until the trial is run again (`nametk logs recover`
salvages what it holds).
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import pandas as pd

from toolkit.trials.records import TrialResult

INDEX_FILE = "trials.parquet"
RUN_FILE = "run.json"
TRIALS_DIR = "trials"
INTERRUPTED_DIR = "interrupted"
MEMORY_DIR = "memory"


def trial_file(run_dir: Path, trial_id: str) -> Path:
    return run_dir / TRIALS_DIR / f"{trial_id}.mcap"


def result_file(run_dir: Path, trial_id: str) -> Path:
    return run_dir / TRIALS_DIR / f"{trial_id}.json"


def write_json_atomic(path: Path, payload: object) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(payload, ensure_ascii=False, indent=1), encoding="utf-8")
    os.replace(tmp, path)


def read_result(run_dir: Path, trial_id: str) -> TrialResult | None:
    """The finished trial's row, or None if it has not finished."""
    path = result_file(run_dir, trial_id)
    if not path.exists():
        return None
    return TrialResult.from_dict(json.loads(path.read_text(encoding="utf-8")))


def set_aside(run_dir: Path, trial_id: str) -> Path | None:
    """Move an interrupted attempt's recording to trials/interrupted/ (numbered), before a re-run."""
    path = trial_file(run_dir, trial_id)
    if not path.exists():
        return None
    target_dir = path.parent / INTERRUPTED_DIR
    target_dir.mkdir(exist_ok=True)
    n = 1
    while (target := target_dir / f"{trial_id}.{n}.mcap").exists():
        n += 1
    os.replace(path, target)
    return target


def write_index(run_dir: Path) -> pd.DataFrame:
    """Rebuild trials.parquet from the trial files on disk: finished rows from their .json, and an
    `interrupted` row for each .mcap without one (its ids from the recording's metadata, which a
    trial writes first). Safe to call at any time, also after a crash."""
    trials = run_dir / TRIALS_DIR
    rows = []
    for path in sorted(trials.glob("*.json")) if trials.is_dir() else []:
        rows.append(TrialResult.from_dict(json.loads(path.read_text(encoding="utf-8"))).to_dict())
    for path in sorted(trials.glob("*.mcap")) if trials.is_dir() else []:
        if not path.with_suffix(".json").exists():
            rows.append(_interrupted_row(path, run_dir))
    columns = [f.name for f in dataclasses.fields(TrialResult)]
    table = pd.DataFrame(rows, columns=columns)
    tmp = run_dir / (INDEX_FILE + ".tmp")
    table.to_parquet(tmp, index=False)
    os.replace(tmp, run_dir / INDEX_FILE)
    return table


def _interrupted_row(path: Path, run_dir: Path) -> dict[str, object]:
    from toolkit.recording.reader import salvage

    meta = salvage(path).trial_metadata() or {}
    blank = {f.name: _blank(f.type) for f in dataclasses.fields(TrialResult)}
    known = {
        k: meta.get(k, "")
        for k in (
            "trial_id",
            "run_id",
            "kind",
            "condition",
            "instruction_id",
            "pair_id",
            "scene_id",
            "table_scene_id",
            "view",
            "text",
        )
    }
    known["trial_id"] = known["trial_id"] or path.stem
    return {
        **blank,
        **known,
        "success": False,
        "reason": "interrupted",
        "status": "interrupted",
        "file": str(path.relative_to(run_dir)),
        "bytes": path.stat().st_size,
    }


def _blank(annotation: object) -> object:
    text = str(annotation)
    if "None" in text:
        return None
    return {"bool": False, "int": 0, "float": 0.0}.get(text, "")


def read_index(run_dir: Path) -> pd.DataFrame:
    return pd.read_parquet(run_dir / INDEX_FILE)
