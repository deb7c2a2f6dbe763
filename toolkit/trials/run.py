"""`nametk run`: a pipeline's trials, in parallel over processes, recorded, resumable.

The driver plans one `SceneTask` per table scene and condition (naming
trials first, then the manipulation trials, so a scene's memory is built
in the process that uses it), skips the trials that have finished (their
`.json` row exists), sets aside the recordings of interrupted attempts, and
hands the rest to `toolkit.executor`. Workers write each trial's MCAP and
then its row; the driver rebuilds `trials.parquet` as tasks finish and at
the end. A progress bar counts finished trials (from their rows on disk, so
it moves trial by trial) and the successes so far.

Each worker process loads the models once (`_models`, a per-process cache
keyed by the checkpoint folders) and MuJoCo per trial; on Ray a worker is a
long-lived actor process, so the same holds there. Ray's workers read the
eval set and write the run folder at the driver's paths: on a cluster they
need it on a file system they all mount at the same path.
"""

from __future__ import annotations

import functools
import hashlib
import json
import logging
import subprocess
import threading
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from toolkit import __version__
from toolkit.errors import DatasetError, NametkError, TrialError
from toolkit.trials.index import (
    MEMORY_DIR,
    RUN_FILE,
    TRIALS_DIR,
    read_result,
    result_file,
    set_aside,
    trial_file,
    write_index,
    write_json_atomic,
)
from toolkit.trials.pipeline import SHIPPED, Pipeline
from toolkit.trials.records import SceneTask, TrialOutcome, TrialResult, TrialSpec

if TYPE_CHECKING:
    from toolkit.dataset.reader import Dataset
    from toolkit.executor import Backend, Executor
    from toolkit.matcher.embedders import Embedder
    from toolkit.model.predict import IMDETR

log = logging.getLogger(__name__)

EVAL_SET_DIR = "eval_set"


@dataclass(frozen=True)
class RunSummary:
    run_dir: Path
    run_id: str
    planned: int
    finished: int
    skipped: int
    successes: int
    interrupted: int
    wall_s: float


# --- checkpoints and provenance ---------------------------------------------------------------


def checkpoint_dirs(pipeline: Pipeline) -> dict[str, Path]:
    """The I-MDETR and matcher checkpoint folders; TrialError names a missing one."""
    from toolkit.matcher.checkpoint import CONFIG_FILE as MATCHER_CONFIG
    from toolkit.matcher.checkpoint import WEIGHTS_FILE as MATCHER_WEIGHTS
    from toolkit.matcher.checkpoint import shipped_checkpoint_dir
    from toolkit.model.checkpoint import CONFIG_FILE, DEFAULT_CHECKPOINT_DIR, WEIGHTS_FILE

    wanted = {
        "imdetr": (pipeline.models.imdetr, DEFAULT_CHECKPOINT_DIR, (CONFIG_FILE, WEIGHTS_FILE)),
        "matcher": (pipeline.models.matcher, shipped_checkpoint_dir(), (MATCHER_CONFIG, MATCHER_WEIGHTS)),
    }
    out = {}
    for model, (given, shipped, files) in wanted.items():
        folder = shipped if given == SHIPPED else Path(given)
        missing = [f for f in files if not (folder / f).is_file()]
        if missing:
            raise TrialError(
                f"{pipeline.source} [models] {model}: {folder} is not a {model} checkpoint "
                f"(missing {', '.join(missing)})"
            )
        out[model] = folder.resolve()
    return out


def provenance(pipeline: Pipeline, checkpoints: dict[str, Path]) -> dict[str, str]:
    """What a trial's metadata says about where it came from."""
    hashes = {model: checkpoint_sha256(folder) for model, folder in checkpoints.items()}
    return {
        "toolkit_version": __version__,
        "git_commit": git_commit(),
        "checkpoints": json.dumps(hashes, sort_keys=True),
        "checkpoint_dirs": json.dumps({k: str(v) for k, v in checkpoints.items()}, sort_keys=True),
        "seeds": json.dumps({"run": pipeline.run.seed, "eval_set": pipeline.eval_set.seed}),
    }


def checkpoint_sha256(folder: Path) -> str:
    digest = hashlib.sha256()
    for path in sorted(p for p in folder.iterdir() if p.suffix in (".json", ".safetensors")):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def portable_path(folder: str | Path) -> str:
    """A folder under the working directory as a relative path, so that a committed report or
    benchmark result names no machine's home; others as given (the hashes kept beside them say what
    was used either way)."""
    if not str(folder):
        return ""
    try:
        return str(Path(folder).resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(folder)


def git_commit() -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=Path(__file__).resolve().parent,
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() or "unknown"


# --- planning ----------------------------------------------------------------------------------


def open_eval_set(pipeline: Pipeline) -> Dataset | None:
    """The eval set the pipeline names by `path` (None when it is made inside the run folder)."""
    from toolkit.dataset.reader import open_dataset

    source = pipeline.eval_set
    if not source.path:
        return None
    try:
        dataset = open_dataset(Path(source.path))
    except DatasetError as exc:
        raise TrialError(
            f"{pipeline.source} [eval_set] path: unknown eval set {source.path!r}: {exc}"
        ) from exc
    # Instructions people wrote (`nametk data import`, e.g. collected in Label Studio) are an eval set
    # too when their rows carry a condition.
    imported_eval = dataset.manifest.kind == "imported" and any(r["condition"] for r in dataset.iter_rows())
    if dataset.manifest.kind != "eval" and not imported_eval:
        raise TrialError(
            f"{pipeline.source} [eval_set] path: {source.path} is a {dataset.manifest.kind!r} dataset "
            f"without conditions, not an eval set (make one with `nametk data eval-set`, or import rows "
            f"with a condition)"
        )
    return dataset


def make_run_eval_set(pipeline: Pipeline, run_dir: Path, *, executor: Executor, progress: bool) -> Dataset:
    """The pipeline's eval set made (resumably) inside the run folder, from its seed and sizes."""
    from toolkit.dataset.eval_set import make_eval_set
    from toolkit.dataset.reader import open_dataset

    source, out = pipeline.eval_set, run_dir / EVAL_SET_DIR
    make_eval_set(
        out,
        seed=source.seed,
        scenes=source.scenes,
        per_scene=source.per_scene,
        executor=executor,
        progress=progress,
    )
    return open_dataset(out)


def plan_tasks(
    dataset: Dataset, pipeline: Pipeline, run_dir: Path, run_id: str, provenance: dict[str, str]
) -> list[SceneTask]:
    """One task per table scene and condition, in eval-set order, within the pipeline's limits."""
    rows = list(dataset.iter_rows())
    limit = pipeline.eval_set
    table_scenes = [sid for sid in dataset.scene_ids if dataset.scene_row(sid)["kind"] == "table"]
    if limit.scene_limit:
        table_scenes = table_scenes[: limit.scene_limit]
    tasks = []
    for condition in pipeline.conditions.run:
        for scene_id in table_scenes:
            trials = _scene_trials(dataset, rows, scene_id, condition, limit.per_scene_limit)
            if trials:
                tasks.append(
                    SceneTask(
                        str(run_dir),
                        run_id,
                        scene_id,
                        condition,
                        tuple(trials),
                        pipeline,
                        tuple(sorted(provenance.items())),
                    )
                )
    return tasks


def _scene_trials(
    dataset: Dataset, rows: list[dict[str, Any]], scene_id: str, condition: str, per_scene_limit: int
) -> list[TrialSpec]:
    from toolkit.dataset.tables import instruction_from_row

    def spec(row: dict[str, Any], kind: str) -> TrialSpec:
        instruction = instruction_from_row(row)
        scene_row = dataset.scene_row(str(row["scene_id"]))
        return TrialSpec(
            trial_id=str(row["instruction_id"]),
            kind=kind,
            condition=condition,
            instruction_id=str(row["instruction_id"]),
            scene_id=str(row["scene_id"]),
            scene_dir=str((dataset.root / str(scene_row["dir"])).resolve()),
            instruction=instruction.to_dict(),
            shows_index=None if kind == "manipulation" else int(scene_row["shows_index"]),
        )

    manipulation = [
        r
        for r in rows
        if r["condition"] == condition
        and r["scene_id"] == scene_id
        and r["instruction_class"] != "naming-object"
    ]
    if per_scene_limit:
        manipulation = manipulation[:per_scene_limit]
    specs = [spec(r, "manipulation") for r in manipulation]
    if condition != "with_naming":
        return specs
    used = {s["object_index"] for t in specs for s in t.instruction["spans"] if s["entity_type"] == "name"}
    naming = [
        spec(r, "naming")
        for r in rows
        if r["condition"] == condition
        and r["instruction_class"] == "naming-object"
        and dataset.scene_row(str(r["scene_id"]))["shows_scene_id"] == scene_id
    ]
    return [s for s in naming if s.shows_index in used] + specs


# --- the worker --------------------------------------------------------------------------------


# In place of a matcher checkpoint folder: the training-free ImageNet EfficientNet-Lite0 embedding
# under the same few-shot rule (the matcher ablation's baseline).
BASELINE_MATCHER = "efficientnet-baseline"


@functools.lru_cache(maxsize=2)
def _models(
    imdetr_dir: str, matcher_dir: str, phrase_grammar: bool = True, spatial_relations: bool = True
) -> tuple[IMDETR, Embedder]:
    """The predictor and the matcher's embedder, loaded once per worker process (trials and replays
    share this cache; the decoding switches are part of the key, so no caller changes another's
    predictor)."""
    from toolkit.matcher.checkpoint import load_embedder
    from toolkit.model.checkpoint import load_checkpoint

    imdetr = load_checkpoint(Path(imdetr_dir))
    imdetr.phrase_grammar = phrase_grammar
    imdetr.spatial_relations = spatial_relations
    if matcher_dir == BASELINE_MATCHER:
        from toolkit.matcher.embedders import EfficientNetEmbedder

        return imdetr, EfficientNetEmbedder()
    return imdetr, load_embedder(Path(matcher_dir))


def run_scene_task(task: SceneTask) -> list[TrialResult]:
    """Run a scene's trials in order (worker side); finished trials are read back, not re-run."""
    from toolkit.matcher.matching import FewShotMatcher, MatchConfig
    from toolkit.matcher.memory import ObjectMemory
    from toolkit.sim.catalog import default_catalog
    from toolkit.trials.system import System

    run_dir, pipeline = Path(task.run_dir), task.pipeline
    prov = dict(task.provenance)
    dirs = json.loads(prov["checkpoint_dirs"])
    imdetr, embedder = _models(dirs["imdetr"], dirs["matcher"])
    catalog = default_catalog()
    memory = None
    if task.condition == "with_naming":
        (run_dir / MEMORY_DIR).mkdir(parents=True, exist_ok=True)
        memory = ObjectMemory(run_dir / MEMORY_DIR / f"{task.table_scene_id}.sqlite")
    try:
        scoring = MatchConfig(scorer=pipeline.manipulation.match_scorer)
        matcher = None if memory is None else FewShotMatcher(embedder, memory, config=scoring)
        system = System(imdetr, matcher, match_rule=pipeline.manipulation.match_rule)
        named: dict[int, bool] = {}
        results = []
        for spec in task.trials:
            result = read_result(run_dir, spec.trial_id)
            if result is None:
                set_aside(run_dir, spec.trial_id)
                result = _run_trial(spec, task, system, catalog, named)
                write_json_atomic(result_file(run_dir, spec.trial_id), result.to_dict())
            if spec.kind == "naming" and spec.shows_index is not None:
                named[spec.shows_index] = bool(result.success)
            results.append(result)
        return results
    finally:
        if memory is not None:
            memory.close()


def _run_trial(
    spec: TrialSpec, task: SceneTask, system: Any, catalog: Any, named: dict[int, bool]
) -> TrialResult:
    from toolkit.dataset.layout import SCENE_SPEC
    from toolkit.sim.pickplace import EpisodeConfig
    from toolkit.sim.scene import SceneSpec
    from toolkit.trials.clock import TrialClock
    from toolkit.trials.manipulation import naming_dependency, run_manipulation_trial
    from toolkit.trials.naming import run_naming_trial
    from toolkit.trials.recorder import TrialRecorder

    run_dir, pipeline = Path(task.run_dir), task.pipeline
    t0 = time.perf_counter()
    scene = SceneSpec.load(Path(spec.scene_dir) / SCENE_SPEC)
    path = trial_file(run_dir, spec.trial_id) if pipeline.recording.enabled else None
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
    metadata = {
        **dict(task.provenance),
        "trial_id": spec.trial_id,
        "run_id": task.run_id,
        "kind": spec.kind,
        "condition": spec.condition,
        "instruction_id": spec.instruction_id,
        "scene_id": spec.scene_id,
        "pair_id": spec.pair_id,
        "shows_index": "" if spec.shows_index is None else str(spec.shows_index),
        "table_scene_id": task.table_scene_id,
        "view": spec.instruction["view"],
        "text": spec.instruction["text"],
        "scene_spec": scene.to_json(),
        "pipeline_source": pipeline.source,
    }
    metadata.pop("checkpoint_dirs")
    attachments = [("pipeline.toml", "application/toml", pipeline.text.encode("utf-8"))]
    naming_ok = None
    with TrialRecorder(
        path, metadata=metadata, attachments=attachments, settings=pipeline.recording, clock=TrialClock()
    ) as recorder:
        try:
            if spec.kind == "naming":
                outcome = run_naming_trial(
                    spec, scene, catalog, system, recorder, views=pipeline.naming.views
                )
            else:
                naming_ok = naming_dependency(spec, named)
                episode = EpisodeConfig(pick_attempts=pipeline.manipulation.pick_attempts)
                outcome = run_manipulation_trial(
                    spec, scene, catalog, system, recorder, naming_ok=naming_ok, episode=episode
                )
        except NametkError as exc:
            # A part of the system refused (a bad crop, a render failure): the trial fails and says why.
            log.warning("trial %s: %s", spec.trial_id, exc)
            outcome = TrialOutcome(
                success=False,
                reason="error",
                predicted_class="",
                naming_ok=naming_ok,
                details={"error": f"{type(exc).__name__}: {exc}"},
            )
        recorder.json("/trial/outcome", outcome.to_dict())
    return TrialResult(
        trial_id=spec.trial_id,
        run_id=task.run_id,
        kind=spec.kind,
        condition=spec.condition,
        instruction_id=spec.instruction_id,
        pair_id=spec.pair_id,
        scene_id=spec.scene_id,
        table_scene_id=task.table_scene_id,
        view=spec.instruction["view"],
        text=spec.instruction["text"],
        instruction_class=spec.instruction["instruction_class"],
        predicted_class=outcome.predicted_class,
        ambiguity=spec.ambiguity,
        success=outcome.success,
        reason=outcome.reason,
        executed=outcome.executed,
        physical_success=outcome.physical_success,
        naming_ok=outcome.naming_ok,
        class_ok=outcome.class_ok,
        phrases_ok=outcome.phrases_ok,
        boxes_ok=outcome.boxes_ok,
        file="" if path is None else str(path.relative_to(run_dir)),
        bytes=0 if path is None else path.stat().st_size,
        status="finished",
        wall_s=round(time.perf_counter() - t0, 3),
        placement=spec.placement,
    )


# --- the driver --------------------------------------------------------------------------------


def run_pipeline(
    pipeline: Pipeline,
    run_dir: Path,
    *,
    workers: int | None = None,
    backend: Backend | None = None,
    progress: bool = True,
) -> RunSummary:
    """Run (or resume) every trial of `pipeline` into `run_dir`, on `backend` (default: the
    pipeline's [run] executor) with `workers` workers (default: its [run] workers)."""
    from toolkit.executor import make_executor

    t0 = time.perf_counter()
    # Everything that can be checked is checked before the run folder is touched, and the executor
    # starts first too: a Ray cluster that cannot be joined leaves the folder as it was.
    checkpoints = checkpoint_dirs(pipeline)
    named = open_eval_set(pipeline)
    chosen = make_executor(workers or pipeline.run.workers, backend or pipeline.run.backend)
    with chosen as executor:
        return _run(pipeline, Path(run_dir), checkpoints, named, executor, progress=progress, t0=t0)


def _run(
    pipeline: Pipeline,
    run_dir: Path,
    checkpoints: dict[str, Path],
    named: Dataset | None,
    executor: Executor,
    *,
    progress: bool,
    t0: float,
) -> RunSummary:
    run_dir.mkdir(parents=True, exist_ok=True)
    run_id = _start_or_resume(pipeline, run_dir, checkpoints)
    dataset = named or make_run_eval_set(pipeline, run_dir, executor=executor, progress=progress)
    prov = provenance(pipeline, checkpoints)
    tasks = plan_tasks(dataset, pipeline, run_dir, run_id, prov)
    planned = [t for task in tasks for t in task.trials]
    if not planned:
        raise TrialError(
            f"{pipeline.source}: the eval set has no trials for conditions "
            f"{', '.join(pipeline.conditions.run)}"
        )
    index = write_index(run_dir)
    interrupted = int((index["status"] == "interrupted").sum()) if len(index) else 0
    done_before = {t.trial_id for t in planned if result_file(run_dir, t.trial_id).exists()}
    todo = [task for task in tasks if any(t.trial_id not in done_before for t in task.trials)]
    log.info(
        "run %s: %d trials planned, %d finished before, %d interrupted",
        run_id,
        len(planned),
        len(done_before),
        interrupted,
    )
    with _progress(progress, run_dir, planned):
        for _ in executor.map_unordered(run_scene_task, todo):
            write_index(run_dir)
    index = write_index(run_dir)
    finished = index[index["status"] == "finished"]
    return RunSummary(
        run_dir=run_dir,
        run_id=run_id,
        planned=len(planned),
        finished=len(finished),
        skipped=len(done_before),
        successes=int(finished["success"].sum()),
        interrupted=interrupted,
        wall_s=time.perf_counter() - t0,
    )


def _start_or_resume(pipeline: Pipeline, run_dir: Path, checkpoints: dict[str, Path]) -> str:
    """The run id: a new one written to run.json, or the existing run's when the pipeline is the same."""
    path = run_dir / RUN_FILE
    if path.exists():
        previous = json.loads(path.read_text(encoding="utf-8"))
        if previous.get("pipeline_text") != pipeline.text:
            raise TrialError(
                f"{run_dir} holds a run of another pipeline ({previous.get('pipeline', {}).get('source')}"
                f"); resume it with that file or choose another --out"
            )
        return str(previous["run_id"])
    run_id = time.strftime("%Y%m%d-%H%M%S") + "-" + uuid.uuid4().hex[:6]
    write_json_atomic(
        path,
        {
            "run_id": run_id,
            "pipeline": pipeline.to_dict(),
            "pipeline_text": pipeline.text,
            "provenance": provenance(pipeline, checkpoints),
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        },
    )
    return run_id


@contextmanager
def _progress(enabled: bool, run_dir: Path, planned: list[TrialSpec]) -> Iterator[None]:
    """A bar over finished trials, polled from their rows on disk while the workers run."""
    if not enabled:
        yield
        return
    from rich.progress import Progress

    from toolkit.progress import progress_bar

    stop = threading.Event()
    seen: dict[str, bool] = {}

    def poll(bar: Progress, task: Any) -> None:
        while True:
            for spec in planned:
                if spec.trial_id not in seen:
                    result = _read_quietly(run_dir, spec.trial_id)
                    if result is not None:
                        seen[spec.trial_id] = bool(result.success)
            wins = sum(seen.values())
            bar.update(task, completed=len(seen), description=f"trials ({wins} succeeded)")
            if stop.wait(0.5):
                return

    with progress_bar() as bar:
        task = bar.add_task("trials", total=len(planned))
        thread = threading.Thread(target=poll, args=(bar, task), daemon=True)
        thread.start()
        try:
            yield
        finally:
            stop.set()
            thread.join()


def _read_quietly(run_dir: Path, trial_id: str) -> TrialResult | None:
    try:
        return read_result(run_dir, trial_id)
    except (OSError, ValueError):
        return None  # being written: the next poll reads it


__all__ = ["TRIALS_DIR", "RunSummary", "plan_tasks", "run_pipeline", "run_scene_task"]
