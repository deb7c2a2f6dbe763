"""`nametk evaluate` at scale: replaying 300 / 600 / 1,200 recorded trials on 2 workers, peak memory
against the number of trials, and seconds per re-simulated trial.

THE LARGE RUNS ARE COPIES. They are built from the 13 real recorded trials committed in
`reports/ci_run/` (one table scene: 5 naming trials, 4 pick-and-place instructions under both
conditions). Each copied table scene `bNNNN` holds the 5 naming trials once and 15 manipulation
trials per condition (the paper protocol's 15 instructions per scene), the source's 4 instructions
cycled; `--scales 300 600 1200` manipulation trials (150 / 300 / 600 instructions x 2 conditions)
are 10 / 20 / 40 copied scenes, 350 / 700 / 1,400 recordings with their naming trials (the paper's
protocol: 600 + 138). Every copy is written again through the `mcap` library, record by record and
chunk by chunk as the original was laid out, with new trial, instruction, pair and scene ids in its
`trial` metadata and its JSON payloads, so ids are unique, each table scene replays naming first,
and `toolkit.trials.index.write_index` rebuilds the index from the files. So the cost per trial
is that of real recordings (real RGB-D, real instructions, real models); the content repeats: 4
instructions over 2 camera views per table scene, where the paper's 15 spread over up to 4 views
(what one observation's features and proposals save is thus somewhat larger here than there).
The 1,200-trial run is written once; the smaller ones are folders of symlinks to its first scenes.

Scale. Each evaluation runs in a fresh process (`--measure`) with 2 workers (`evaluate_run`, the
process pool), which reports its wall time, the CPU time of itself and of its workers (getrusage of
children, reaped when the pool shuts down), its own peak RSS (VmHWM) and the largest worker's
(getrusage of children), and how many replayed verdicts equal the recorded ones (all, for an
unchanged model). The sizes alternate order over `--rounds`; figures are medians. The cores are
shared with other jobs: wall time is what a user waits here today, CPU time is the cost.

Real. With `--real RUN`, the same fresh-process measure on a run recorded for real, whose content
does not repeat: `runs/paper_sim` from `nametk run pipelines/paper_sim.toml` (the paper protocol,
600 manipulation trials and their naming trials) is the run the 90 s target speaks of.

Reuse. One copied table scene (35 recordings) replayed in this process, alternating, by
`replay_task` (each distinct observation perceived and encoded once per task, a view's candidate
crops embedded once: `toolkit.evaluate.reuse`) and by the same trials replayed with nothing shared;
CPU per recording, the ratio, and whether every row is identical.

Batching. The backbone's CPU per image at batch 1 and batch 4 (a naming trial's 4 views), and
whether a batched `predict_batch` equals batch-1 predictions (a replay must give the live trial's
outputs exactly).

Re-simulation. `--resim` needs trials whose replayed choice differs from the recorded robot's; with
an unchanged model there are none, so the bench makes some: in copies of the manipulation trials it
rewrites the recorded `/trial/outcome` targets' `proposal_index` to -1 (no proposal), so the replay
finds its (unchanged) choice different and runs the pick-and-place again in MuJoCo from the
recorded scene spec under the models being scored, as `--resim` does for a new model. The figure is
the CPU seconds per re-simulated trial, in this process (one core), with the share of MuJoCo's
`mj_step`; the same recordings are also replayed without re-simulation (SR unknown), and the
re-simulated verdicts are compared with the recorded ones.

`--sections` measures only those named; the others keep their figures from the last result file,
and `measured` says when and at which commit each section ran.

    python -m bench.bench_replay --rounds 3
    python -m bench.bench_replay --rounds 1 --sections scale real --real runs/paper_sim
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import shutil
import statistics
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from bench.machine import RESULTS_DIR, write_result
from toolkit.thread_pools import thread_pool_env

os.environ.update(thread_pool_env())

SOURCE = Path("reports/ci_run")
WORK = Path("/var/tmp/replay-bench")
PER_SCENE = 15  # pick-and-place instructions per table scene, as in pipelines/paper_sim.toml
COPIES_NOTE = (
    "the runs are copies of the 13 real recorded trials of reports/ci_run (1 table scene: 5 naming, "
    "4 instructions x 2 conditions) under new ids: the cost per trial is that of real recordings, "
    "the content repeats (4 instructions over 2 views per table scene, cycled to 15)"
)
SECTIONS = ("scale", "real", "batching", "reuse", "resim")
CHECKPOINTS = {"imdetr_dir": "toolkit/checkpoints/imdetr", "matcher_dir": "toolkit/checkpoints/matcher"}


# ---- building copied runs --------------------------------------------------------------------


def _renamed(value: Any, ids: dict[str, str]) -> Any:
    """`value` (a JSON value) with every string that is an old id replaced by its new id."""
    if isinstance(value, str):
        return ids.get(value, value)
    if isinstance(value, list):
        return [_renamed(v, ids) for v in value]
    if isinstance(value, dict):
        return {k: _renamed(v, ids) for k, v in value.items()}
    return value


def _forced_different(payload: dict[str, Any]) -> dict[str, Any]:
    """A `/trial/outcome` whose recorded targets name no proposal: a replay's choice then differs."""
    out = json.loads(json.dumps(payload))
    for target in ((out.get("details") or {}).get("targets") or {}).values():
        if target is not None:
            target["proposal_index"] = -1
    return out


def copy_trial(src: Path, dst: Path, ids: dict[str, str], *, force_resim: bool = False) -> None:
    """Write `src` again as `dst` through the mcap library, chunk for chunk, with `ids` renamed in the
    `trial` metadata and in the JSON payloads (and the recorded choice unset with `force_resim`)."""
    from mcap.records import Attachment, Channel, Chunk, DataEnd, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader, breakup_chunk
    from mcap.writer import CompressionType, Writer

    schemas: dict[int, int] = {}
    channels: dict[int, tuple[int, str, str]] = {}
    with src.open("rb") as fin, dst.open("wb") as fout:
        # One output chunk per input chunk: images and small topics stay apart as TrialWriter put them.
        writer = Writer(fout, chunk_size=1 << 30, compression=CompressionType.ZSTD)
        writer.start(profile="", library="bench_replay copy")

        def add(record: Any) -> None:
            if isinstance(record, Schema):
                schemas[record.id] = writer.register_schema(record.name, record.encoding, record.data)
            elif isinstance(record, Channel):
                new = writer.register_channel(
                    record.topic, record.message_encoding, schemas.get(record.schema_id, 0), record.metadata
                )
                channels[record.id] = (new, record.topic, record.message_encoding)
            elif isinstance(record, Message):
                new, topic, encoding = channels[record.channel_id]
                data = record.data
                if encoding == "json":
                    payload = _renamed(json.loads(data), ids)
                    if force_resim and topic == "/trial/outcome":
                        payload = _forced_different(payload)
                    data = json.dumps(payload, ensure_ascii=False).encode()
                writer.add_message(new, record.log_time, data, record.publish_time, record.sequence)
            elif isinstance(record, Metadata):
                writer.add_metadata(record.name, {k: ids.get(v, v) for k, v in record.metadata.items()})
            elif isinstance(record, Attachment):
                writer.add_attachment(
                    record.create_time, record.log_time, record.name, record.media_type, record.data
                )

        for record in StreamReader(fin, skip_magic=False, emit_chunks=True).records:
            if isinstance(record, DataEnd):
                break
            if isinstance(record, Chunk):
                for inner in breakup_chunk(record):
                    add(inner)
                writer.flush()
            else:
                add(record)
        writer.finish()


def _source_trials(source: Path) -> dict[str, list[dict[str, Any]]]:
    """The source run's finished trial rows by group: naming, and manipulation per condition."""
    rows = [json.loads(p.read_text(encoding="utf-8")) for p in sorted((source / "trials").glob("*.json"))]
    (table_scene,) = {r["table_scene_id"] for r in rows}
    groups: dict[str, list[dict[str, Any]]] = {"naming": [], "with_naming": [], "without_naming": []}
    for row in rows:
        groups["naming" if row["kind"] == "naming" else row["condition"]].append(row)
    for group in groups.values():
        group.sort(key=lambda r: r["trial_id"])
    groups["table_scene"] = [{"id": table_scene}]
    return groups


def _copies(source: Path, scene: int, per_scene: int) -> Iterator[tuple[dict[str, Any], dict[str, str]]]:
    """(source row, id map) of every trial of copied table scene `scene`."""
    groups = _source_trials(source)
    old = groups["table_scene"][0]["id"]
    new = f"b{scene:04d}"
    base = {old: new}
    for row in groups["naming"]:  # naming trial ids and their scenes carry the table scene as prefix
        for key in ("trial_id", "instruction_id", "scene_id"):
            base[row[key]] = new + row[key][len(old) :]
    for row in groups["naming"]:
        yield row, base
    for condition in ("without_naming", "with_naming"):
        source_rows = groups[condition]
        for k in range(per_scene):
            row = source_rows[k % len(source_rows)]
            letter = re.fullmatch(rf"{re.escape(old)}-([a-z])\d+", row["trial_id"])
            assert letter is not None, row["trial_id"]
            trial = f"{new}-{letter.group(1)}{k:02d}"
            yield row, {**base, row["trial_id"]: trial, row["pair_id"]: f"{new}-{k:02d}"}


def build_run(
    source: Path, out: Path, scenes: int, *, per_scene: int = PER_SCENE, force_resim: bool = False
) -> Path:
    """A run folder of `scenes` copied table scenes (module docstring), its index rebuilt from the files."""
    from toolkit.trials.index import write_index

    (out / "trials").mkdir(parents=True, exist_ok=True)
    shutil.copy2(source / "run.json", out / "run.json")
    for scene in range(scenes):
        for row, ids in _copies(source, scene, per_scene):
            trial = ids[row["trial_id"]]
            mcap = out / "trials" / f"{trial}.mcap"
            force = force_resim and row["kind"] == "manipulation"
            copy_trial(source / row["file"], mcap, ids, force_resim=force)
            copied = {k: ids.get(v, v) if isinstance(v, str) else v for k, v in row.items()}
            copied.update(file=f"trials/{trial}.mcap", bytes=mcap.stat().st_size)
            text = json.dumps(copied, ensure_ascii=False)
            (out / "trials" / f"{trial}.json").write_text(text, encoding="utf-8")
    write_index(out)
    return out


def linked_run(full: Path, out: Path, scenes: int) -> Path:
    """A run folder of the first `scenes` table scenes of `full`, as symlinks to its files."""
    from toolkit.trials.index import write_index

    if out.exists():
        shutil.rmtree(out)
    (out / "trials").mkdir(parents=True)
    shutil.copy2(full / "run.json", out / "run.json")
    keep = {f"b{s:04d}" for s in range(scenes)}
    for path in sorted((full / "trials").iterdir()):
        if path.name[:5] in keep:
            (out / "trials" / path.name).symlink_to(path.resolve())
    write_index(out)
    return out


# ---- measuring --------------------------------------------------------------------------------


def _config(**changes: Any) -> Any:
    from toolkit.evaluate.replay import ReplayConfig

    dirs = {k: str(Path(v).resolve()) for k, v in CHECKPOINTS.items()}
    return ReplayConfig(imdetr_dir=dirs["imdetr_dir"], matcher_dir=dirs["matcher_dir"], **changes)


def _agreement(table: Any, run: Path) -> dict[str, int]:
    """How many replayed verdicts (SR and reason) equal the recorded ones; unknown SR counted apart."""
    import pandas as pd

    recorded = pd.read_parquet(run / "trials.parquet").set_index("trial_id")
    known = table[table["success"].notna()]
    same = sum(
        bool(r.success) == bool(recorded.loc[r.trial_id, "success"])
        and r.reason == recorded.loc[r.trial_id, "reason"]
        for r in known.itertuples()
    )
    return {
        "trials": len(table),
        "sr_known": len(known),
        "same_verdict": int(same),
        "errors": int((table["status"] == "error").sum()),
    }


def measure(run: Path, out: Path, workers: int) -> None:
    """In a fresh process: `evaluate_run` on `run` with `workers` workers; print one JSON line with
    its wall and CPU time and peak memory (module docstring)."""
    from toolkit.evaluate.evaluate import evaluate_run

    t0 = time.perf_counter()
    table, _ = evaluate_run(run, out, _config(), workers=workers, progress=False)
    wall = time.perf_counter() - t0
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    print(
        json.dumps(
            {
                "wall_s": round(wall, 2),
                "driver_cpu_s": round(me.ru_utime + me.ru_stime, 2),
                "workers_cpu_s": round(kids.ru_utime + kids.ru_stime, 2),
                "driver_peak_rss_mb": round(_peak_rss_kb() / 1024, 1),
                "worker_peak_rss_mb": round(kids.ru_maxrss / 1024, 1),
                **_agreement(table, run),
            }
        )
    )


def _peak_rss_kb() -> int:
    """This process's own peak RSS (VmHWM: since its exec, unlike getrusage's, which keeps the peak of
    the parent it was forked from)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1])
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def _child(run: Path, out: Path, workers: int) -> dict[str, Any]:
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "bench.bench_replay",
            "--measure",
            str(run),
            str(out),
            "--workers",
            str(workers),
        ],
        check=True,
        capture_output=True,
        text=True,
    )
    shutil.rmtree(out, ignore_errors=True)
    result: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
    return result


def real_run(run: Path, workers: int) -> dict[str, Any]:
    """`evaluate_run` once on a real recorded run (no copies), in a fresh process."""
    index = _read_index(run)
    row = _child(run, WORK / "eval_real", workers)
    manipulation = int((index["kind"] == "manipulation").sum())
    cpu = row["driver_cpu_s"] + row["workers_cpu_s"]
    print(f"  {run}: {row}", flush=True)
    return {
        "run": str(run),
        "manipulation_trials": manipulation,
        **row,
        "cpu_s": round(cpu, 2),
        "cpu_ms_per_recording": round(1000 * cpu / max(1, row["trials"]), 1),
        "target_wall_s_for_600": 90,
    }


def scale(full: Path, sizes: list[int], rounds: int, workers: int) -> dict[str, Any]:
    """`evaluate_run` on each size (manipulation trials), sizes alternating order over rounds."""
    runs = {n: linked_run(full, WORK / f"run{n}", n // (2 * PER_SCENE)) for n in sizes}
    found: dict[int, list[dict[str, Any]]] = {n: [] for n in sizes}
    for r in range(rounds):
        for n in sizes if r % 2 == 0 else list(reversed(sizes)):
            row = _child(runs[n], WORK / f"eval{n}", workers)
            found[n].append(row)
            print(f"  round {r + 1}: {n} manipulation trials: {row}", flush=True)

    def median(n: int, key: str) -> float:
        return round(statistics.median(x[key] for x in found[n]), 2)

    by_size = {}
    for n in sizes:
        recordings = found[n][0]["trials"]
        cpu = [x["driver_cpu_s"] + x["workers_cpu_s"] for x in found[n]]
        by_size[str(n)] = {
            "manipulation_trials": n,
            "recordings": recordings,
            "table_scenes": n // (2 * PER_SCENE),
            "median_wall_s": median(n, "wall_s"),
            "median_cpu_s": round(statistics.median(cpu), 2),
            "median_cpu_ms_per_recording": round(1000 * statistics.median(cpu) / recordings, 1),
            "median_driver_peak_rss_mb": median(n, "driver_peak_rss_mb"),
            "median_worker_peak_rss_mb": median(n, "worker_peak_rss_mb"),
            "rounds": found[n],
        }
    small, large = str(sizes[0]), str(sizes[-1])
    return {
        "workers": workers,
        "by_size": by_size,
        "peak_rss_ratio_largest_to_smallest": {
            side: round(
                by_size[large][f"median_{side}_peak_rss_mb"] / by_size[small][f"median_{side}_peak_rss_mb"], 3
            )
            for side in ("driver", "worker")
        },
    }


def _replay_plain(task: Any) -> list[dict[str, Any]]:
    """`replay_task` without what `toolkit.evaluate.reuse` shares: every trial perceived, encoded and
    its candidates embedded anew (what the replay did before it)."""
    from toolkit.evaluate.replay import _replay_file
    from toolkit.matcher.matching import FewShotMatcher
    from toolkit.matcher.memory import ObjectMemory
    from toolkit.trials.system import System

    imdetr, embedder = task.config.models()
    with ObjectMemory(":memory:") as memory:
        matcher = FewShotMatcher(embedder, memory) if task.condition == "with_naming" else None
        system, named = System(imdetr, matcher), dict[int, bool]()
        rows = [
            _replay_file(Path(task.run_dir) / f, kind, system, named, task.config)
            for _, kind, f in task.files
        ]
    for row in rows:
        row.setdefault("table_scene_id", task.table_scene_id)
    return rows


class _Logged(list[str]):
    """The replay's debug lines (its reuse counts), while inside."""

    def __enter__(self) -> _Logged:
        import logging

        self._handler = logging.Handler(logging.DEBUG)
        self._handler.emit = lambda record: self.append(record.getMessage())  # type: ignore[method-assign]
        self._logger = logging.getLogger("toolkit.evaluate.replay")
        self._level = self._logger.level
        self._logger.addHandler(self._handler)
        self._logger.setLevel(logging.DEBUG)
        return self

    def __exit__(self, *exc: object) -> None:
        self._logger.removeHandler(self._handler)
        self._logger.setLevel(self._level)


def reuse(full: Path, rounds: int) -> dict[str, Any]:
    """CPU per recording of one copied table scene (35 recordings, both conditions), replayed in this
    process with the task's shared work (`replay_task`) and without it, alternating."""
    from toolkit.evaluate.evaluate import plan_replay
    from toolkit.evaluate.replay import replay_task

    run = linked_run(full, WORK / "run_scene", 1)
    tasks = plan_replay(run, _config())
    c0 = time.process_time()
    tasks[0].config.models()
    load_cpu_s = time.process_time() - c0
    replay_task(tasks[0])  # warm: imports (sklearn), the page cache
    recordings = sum(len(t.files) for t in tasks)
    cpu: dict[str, list[float]] = {"shared": [], "plain": []}
    rows: dict[str, list[dict[str, Any]]] = {}
    with _Logged() as lines:
        for r in range(rounds):
            for name in ("shared", "plain") if r % 2 == 0 else ("plain", "shared"):
                fn = replay_task if name == "shared" else _replay_plain
                c0 = time.process_time()
                rows[name] = [row for task in tasks for row in fn(task)]
                cpu[name].append(time.process_time() - c0)
                print(f"  round {r + 1} {name}: {1000 * cpu[name][-1] / recordings:.1f} ms CPU per recording")
    per = {k: round(1000 * statistics.median(v) / recordings, 1) for k, v in cpu.items()}
    return {
        "recordings": recordings,
        "rounds": rounds,
        "cpu_s": {k: [round(x, 3) for x in v] for k, v in cpu.items()},
        "median_cpu_ms_per_recording": per,
        "ratio_plain_to_shared": round(per["plain"] / per["shared"], 3),
        "rows_identical": json.dumps(rows["shared"], sort_keys=True)
        == json.dumps(rows["plain"], sort_keys=True),
        "reuse_per_task": sorted(set(lines[-len(tasks) :])),
        "model_load_cpu_s": round(load_cpu_s, 2),
    }


def batching(reps: int) -> dict[str, Any]:
    """Why the replay reuses rather than batches: the backbone's CPU per image at batch 1 and 4 (the 4
    views of a naming trial), and how far a batched prediction is from batch-1 ones."""
    import torch

    from toolkit.recording.reader import open_trial
    from toolkit.trials.run import _models
    from toolkit.trials.system import perceive

    imdetr, _ = _models(*(str(Path(v).resolve()) for v in CHECKPOINTS.values()), True)
    trial = open_trial(SOURCE / "trials" / "e0000-n0-name.mcap")
    seen = [perceive(o) for o in trial.observations().values()]
    text = trial.json_messages("/trial/instruction")[0]["text"]
    rgbs, depths = [s.observation.rgb for s in seen], [s.observation.depth_m for s in seen]

    def cpu_ms(fn: Any) -> float:
        fn()
        c0 = time.process_time()
        for _ in range(reps):
            fn()
        return 1000 * (time.process_time() - c0) / reps

    with torch.inference_mode():
        single = cpu_ms(lambda: [imdetr.image_features([r], [d]) for r, d in zip(rgbs, depths, strict=True)])
        batched = cpu_ms(lambda: imdetr.image_features(rgbs, depths))
        same_features = all(
            torch.equal(a.rgb_s32, b.rgb_s32)
            for a, b in zip(
                imdetr.image_features(rgbs, depths),
                [imdetr.image_features([r], [d])[0] for r, d in zip(rgbs, depths, strict=True)],
                strict=True,
            )
        )
    one = [imdetr.predict(r, d, text, s.boxes) for r, d, s in zip(rgbs, depths, seen, strict=True)]
    many = imdetr.predict_batch(rgbs, depths, [text] * 4, [s.boxes for s in seen])
    diff = max(
        max(abs(a.class_probs[k] - b.class_probs[k]) for k in a.class_probs)
        for a, b in zip(one, many, strict=True)
    )
    return {
        "backbone_cpu_ms_per_image": {"batch_1": round(single / 4, 2), "batch_4": round(batched / 4, 2)},
        "backbone_batch_4_features_equal_batch_1": same_features,
        "predict_batch_4_equals_predict": all(
            json.dumps(a.to_dict()) == json.dumps(b.to_dict()) for a, b in zip(one, many, strict=True)
        ),
        "predict_batch_4_max_class_prob_difference": diff,
    }


def resim(scenes: int, per_scene: int) -> dict[str, Any]:
    """CPU seconds per re-simulated trial, in this process (one core), on copies whose recorded choice
    is unset (module docstring), against the same recordings replayed without re-simulation."""
    import toolkit.sim  # noqa: F401, I001  (selects MUJOCO_GL before mujoco loads: first)
    import mujoco
    from toolkit.evaluate import replay
    from toolkit.evaluate.evaluate import plan_replay

    run = WORK / "forced"
    if run.exists():
        shutil.rmtree(run)
    build_run(SOURCE, run, scenes, per_scene=per_scene, force_resim=True)
    per_trial: list[float] = []
    steps = {"n": 0, "cpu_s": 0.0}
    original, step = replay._resimulate, mujoco.mj_step

    def timed_resim(*args: Any, **kwargs: Any) -> Any:
        c0 = time.process_time()
        try:
            return original(*args, **kwargs)
        finally:
            per_trial.append(time.process_time() - c0)

    def timed_step(*args: Any) -> None:
        c0 = time.process_time()
        step(*args)
        steps["n"] += 1
        steps["cpu_s"] += time.process_time() - c0

    out: dict[str, Any] = {}
    for flag in (False, True):
        tasks = plan_replay(run, _config(resim=flag))
        replay._resimulate, mujoco.mj_step = timed_resim, timed_step  # type: ignore[attr-defined]
        try:
            c0 = time.process_time()
            rows = [row for task in tasks for row in replay.replay_task(task)]
            cpu = time.process_time() - c0
        finally:
            replay._resimulate, mujoco.mj_step = original, step  # type: ignore[attr-defined]
        manipulation = [r for r in rows if r["kind"] == "manipulation"]
        out["resim" if flag else "no_resim"] = {
            "cpu_s": round(cpu, 2),
            "manipulation_trials": len(manipulation),
            "sr_unknown": sum(r["success"] is None for r in manipulation),
            "same_verdict_as_recorded": sum(
                r["success"] is not None
                and r["success"] == r["recorded_success"]
                and r["reason"] == r["recorded_reason"]
                for r in manipulation
            ),
        }
    resimulated = len(per_trial)
    return {
        "recordings": f"{scenes} copied table scene(s), {per_scene} instruction(s) per condition, recorded "
        "choices unset so that every acting replay re-simulates",
        **out,
        "resimulated_trials": resimulated,
        "cpu_s_per_resimulated_trial": [round(x, 2) for x in per_trial],
        "median_cpu_s_per_resimulated_trial": round(statistics.median(per_trial), 2) if per_trial else None,
        "mj_step_share_of_resim_cpu": round(steps["cpu_s"] / sum(per_trial), 3) if per_trial else None,
        "mj_steps_per_resimulated_trial": round(steps["n"] / resimulated) if resimulated else None,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--scales",
        type=int,
        nargs="+",
        default=[300, 600, 1200],
        help="manipulation trials per run (both conditions), multiples of 30",
    )
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--resim-per-scene", type=int, default=2)
    parser.add_argument(
        "--real",
        type=Path,
        help="also replay a real recorded run (e.g. runs/paper_sim, the paper protocol) in a fresh process",
    )
    parser.add_argument(
        "--sections",
        nargs="+",
        choices=SECTIONS,
        default=list(SECTIONS),
        help="the parts to measure (default: all; real only with --real)",
    )
    parser.add_argument("--measure", nargs=2, type=Path, metavar=("RUN", "OUT"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.measure:
        run, out = args.measure
        measure(run, out, args.workers)
        return
    full = WORK / f"run_full{max(args.scales)}"
    scenes = max(args.scales) // (2 * PER_SCENE)
    copies_needed = {"scale", "reuse"} & set(args.sections)
    if copies_needed and (not (full / "trials.parquet").is_file() or len(_read_index(full)) != scenes * 35):
        shutil.rmtree(full, ignore_errors=True)
        t0 = time.perf_counter()
        build_run(SOURCE, full, scenes)
        print(f"built {full} in {time.perf_counter() - t0:.0f} s", flush=True)
    from toolkit.trials.run import git_commit

    chosen = [name for name in SECTIONS if name in args.sections and (name != "real" or args.real)]
    # Sections not measured this time keep their earlier figures, each with its own date and commit.
    result = _earlier_sections(keep=[name for name in SECTIONS if name not in chosen])
    result.update({"copies": COPIES_NOTE, "source": str(SOURCE)})
    # Scale first, while this process is small: a child's peak RSS starts from its parent's at the fork.
    sections = {
        "scale": lambda: scale(full, sorted(args.scales), args.rounds, args.workers),
        "real": lambda: real_run(args.real, args.workers),
        "batching": lambda: batching(reps=5),
        "reuse": lambda: reuse(full, args.rounds),
        "resim": lambda: resim(1, args.resim_per_scene),
    }
    for name in chosen:
        run_section = sections[name]
        print(f"{name}:", flush=True)
        result[name] = run_section()
        result["measured"][name] = {"date": _now(), "git_commit": git_commit()}
        if name == "scale" and "600" in result["scale"]["by_size"]:
            target = result["scale"]["by_size"]["600"]
            result["target_600"] = {
                "target_wall_s": 90,
                "median_wall_s": target["median_wall_s"],
                "ratio_wall_to_target": round(target["median_wall_s"] / 90, 2),
                "median_cpu_s": target["median_cpu_s"],
                "wall_s_if_both_cores_were_free": round(target["median_cpu_s"] / args.workers, 1),
            }
        path = write_result("replay", result, "mcap")  # after each section: a late failure keeps the rest
        print(json.dumps(result[name])[:2000], flush=True)
    print(f"wrote {path}")


def _earlier_sections(keep: list[str]) -> dict[str, Any]:
    """The sections named in `keep` from the last result file, with when and at which commit each ran."""
    path = RESULTS_DIR / "replay.json"
    earlier = json.loads(path.read_text()) if path.is_file() else {}
    stamps = earlier.get("measured", {})
    kept: dict[str, Any] = {"measured": {}}
    for name in keep:
        if name in earlier:
            kept[name] = earlier[name]
            kept["measured"][name] = stamps.get(name, {"date": earlier["machine"]["date"],
                                                       "git_commit": earlier.get("git_commit")})
            if name == "scale" and "target_600" in earlier:
                kept["target_600"] = earlier["target_600"]
    return kept


def _now() -> str:
    import datetime as dt

    return dt.datetime.now(dt.UTC).isoformat(timespec="seconds")


def _read_index(run: Path) -> Any:
    from toolkit.trials.index import read_index

    return read_index(run)


if __name__ == "__main__":
    main()
