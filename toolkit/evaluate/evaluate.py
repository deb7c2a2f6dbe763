"""`nametk evaluate`: replay a recorded run under some checkpoints and write the per-trial table and metrics.

    EVAL_DIR/trials.parquet   one row per trial: ids, condition, kind, class, ambiguity, ICR/PR/BR/SR
                              outcomes, the reason, the recorded outcome beside, gt_source, status/error
    EVAL_DIR/metrics.json     `toolkit.evaluate.metrics.compute_metrics` of it, with the run's provenance
                              and what was scored

Scenes replay in parallel through `toolkit.executor` (one task per table
scene and condition, models loaded once per worker). A recording that cannot
be read is an `error` row naming the file; the rest is evaluated.
"""

from __future__ import annotations

import json
import time
from collections import defaultdict
from dataclasses import asdict
from pathlib import Path
from typing import Any

import pandas as pd

from toolkit.annotate.labels import people_count, with_annotations
from toolkit.errors import TrialError
from toolkit.evaluate.metrics import compute_metrics
from toolkit.evaluate.replay import ReplayConfig, ReplayTask, replay_task
from toolkit.executor import Backend

EVAL_TABLE = "trials.parquet"
METRICS_FILE = "metrics.json"


def plan_replay(
    run_dir: Path, config: ReplayConfig, conditions: tuple[str, ...] | None = None
) -> list[ReplayTask]:
    """The run's finished trials grouped as they ran: per table scene and condition, naming first
    (only the given conditions, when some are)."""
    from toolkit.trials.index import INDEX_FILE, read_index

    if not (run_dir / INDEX_FILE).is_file():
        raise TrialError(f"{run_dir} is not a run folder (no {INDEX_FILE}; make one with `nametk run`)")
    index = read_index(run_dir)
    finished = index[index["status"] == "finished"]
    if conditions is not None:
        finished = finished[finished["condition"].isin(conditions)]
    groups: dict[tuple[str, str], list[tuple[str, str, str]]] = defaultdict(list)
    for row in finished.sort_values(["kind", "trial_id"], key=lambda c: c.map(_order)).itertuples():
        groups[(str(row.table_scene_id), str(row.condition))].append(
            (str(row.trial_id), str(row.kind), str(row.file))
        )
    return [
        ReplayTask(str(run_dir), scene, condition, tuple(files), config)
        for (scene, condition), files in sorted(groups.items())
    ]


def _order(value: object) -> object:
    return {"naming": 0, "manipulation": 1}.get(str(value), value)


def evaluate_run(
    run_dir: Path,
    out_dir: Path,
    config: ReplayConfig,
    *,
    workers: int | None = None,
    backend: Backend | None = None,
    progress: bool = True,
    conditions: tuple[str, ...] | None = None,
) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Replay `run_dir` under `config` (its trials of `conditions`, default all), write EVAL_DIR's
    table and metrics; returns both."""
    from toolkit.executor import make_executor
    from toolkit.progress import progress_bar

    t0 = time.perf_counter()
    config = with_annotations(config, Path(run_dir))  # people's labels judge the trials they cover
    tasks = plan_replay(Path(run_dir), config, conditions)
    if not tasks:
        raise TrialError(f"{run_dir} has no finished trials to evaluate")
    rows: list[dict[str, Any]] = []
    with make_executor(workers, backend) as executor:
        if progress:
            with progress_bar() as bar:
                job = bar.add_task("replayed trials", total=sum(len(t.files) for t in tasks))
                for found in executor.map_unordered(replay_task, tasks):
                    rows.extend(found)
                    bar.advance(job, len(found))
        else:
            for found in executor.map_unordered(replay_task, tasks):
                rows.extend(found)
    table = pd.DataFrame(rows).sort_values("trial_id", kind="stable").reset_index(drop=True)
    metrics = compute_metrics(table)
    metrics["scored"] = _scored_facts(config)
    metrics["run"] = _run_facts(Path(run_dir))
    metrics["annotated_by_people"] = people_count(list(table.get("gt_source", [])), config.annotations_dir)
    metrics["wall_s"] = round(time.perf_counter() - t0, 2)
    out_dir.mkdir(parents=True, exist_ok=True)
    table.to_parquet(out_dir / EVAL_TABLE, index=False)
    (out_dir / METRICS_FILE).write_text(
        json.dumps(metrics, indent=1, ensure_ascii=False) + "\n", encoding="utf-8"
    )
    return table, metrics


def _scored_facts(config: ReplayConfig) -> dict[str, Any]:
    """What was scored: the replay's settings, the checkpoints' hashes, the code's commit."""
    from toolkit.trials.run import checkpoint_sha256, git_commit

    return {
        **replay_settings(config),
        "checkpoints": {
            model: checkpoint_sha256(Path(folder)) if Path(folder).is_dir() else folder
            for model, folder in (("imdetr", config.imdetr_dir), ("matcher", config.matcher_dir))
        },
        "git_commit": git_commit(),
    }


def replay_settings(config: ReplayConfig) -> dict[str, Any]:
    """The replay's settings as reports keep them, folders under the working directory relative."""
    from toolkit.trials.run import portable_path

    folders = ("imdetr_dir", "matcher_dir", "annotations_dir")
    return {**asdict(config), **{key: portable_path(getattr(config, key)) for key in folders}}


def _run_facts(run_dir: Path) -> dict[str, Any]:
    from toolkit.trials.index import RUN_FILE
    from toolkit.trials.run import portable_path

    path = run_dir / RUN_FILE
    if not path.is_file():
        return {"run_dir": str(run_dir)}
    raw = json.loads(path.read_text(encoding="utf-8"))
    provenance = dict(raw.get("provenance") or {})
    if "checkpoint_dirs" in provenance:  # run.json keeps them absolute: the replay's defaults
        dirs = json.loads(provenance["checkpoint_dirs"])
        relative = {model: portable_path(folder) for model, folder in dirs.items()}
        provenance["checkpoint_dirs"] = json.dumps(relative, sort_keys=True)
    return {
        "run_dir": str(run_dir),
        "run_id": raw.get("run_id"),
        "provenance": provenance or None,
        "pipeline": raw.get("pipeline", {}).get("source"),
    }
