"""Trials: the cost of recording, and the demo pipeline's wall time per trial kind.

1. Recording overhead: the same manipulation trials (the demo eval set's, without
   naming) run with recording on and off, alternating which goes first, in one
   run; the figure is the total wall time of the trials with recording over
   the total without (target: at most 1.10), with the median of the per-trial
   ratios and the CPU-time ratio beside (the cores are shared).
2. The demo pipeline (`pipelines/demo.toml`) end to end with 2 workers: total wall
   time, and median seconds per trial by kind.

    python -m bench.bench_trials --repeats 2
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from toolkit.executor import WORKER_ENV, SerialExecutor
from toolkit.thread_pools import thread_pool_env

# As in a run's worker processes: one-thread llvmpipe and OpenMP, shared-core thread pools.
os.environ.update({**thread_pool_env(), **WORKER_ENV})

import toolkit.sim  # noqa: F401  (selects MUJOCO_GL before mujoco loads)
from bench.machine import write_result
from toolkit.trials.pipeline import load_pipeline
from toolkit.trials.records import SceneTask
from toolkit.trials.run import (
    checkpoint_dirs,
    make_run_eval_set,
    plan_tasks,
    provenance,
    run_pipeline,
    run_scene_task,
)

DEMO = Path(__file__).resolve().parent.parent / "pipelines" / "demo.toml"


def _timed(task: SceneTask) -> tuple[float, float, bool]:
    """(wall s, CPU s, success) of one single-trial task, in a fresh run folder."""
    run_dir = Path(tempfile.mkdtemp(prefix="bench-trial-"))
    try:
        task = dataclasses.replace(task, run_dir=str(run_dir))
        wall0, cpu0 = time.perf_counter(), time.process_time()
        (result,) = run_scene_task(task)
        return time.perf_counter() - wall0, time.process_time() - cpu0, result.success
    finally:
        shutil.rmtree(run_dir, ignore_errors=True)


def recording_overhead(work: Path, repeats: int) -> dict[str, Any]:
    pipeline = dataclasses.replace(
        load_pipeline(DEMO),
        conditions=dataclasses.replace(load_pipeline(DEMO).conditions, run=("without_naming",)),
    )
    dataset = make_run_eval_set(pipeline, work, executor=SerialExecutor(), progress=False)
    prov = provenance(pipeline, checkpoint_dirs(pipeline))
    tasks = plan_tasks(dataset, pipeline, work, "bench", prov)
    singles = [dataclasses.replace(t, trials=(spec,)) for t in tasks for spec in t.trials]
    off = dataclasses.replace(pipeline, recording=dataclasses.replace(pipeline.recording, enabled=False))
    _timed(singles[0])  # load the models and warm the caches outside the measurement
    rows = []
    for rep in range(repeats):
        for k, single in enumerate(singles):
            variants = {"on": single, "off": dataclasses.replace(single, pipeline=off)}
            order = ["on", "off"] if (rep + k) % 2 == 0 else ["off", "on"]
            measured = {name: _timed(variants[name]) for name in order}
            assert measured["on"][2] == measured["off"][2], "recording changed a trial's outcome"
            rows.append(
                {
                    "trial": single.trials[0].trial_id,
                    "repeat": rep,
                    **{f"wall_{n}_s": round(m[0], 3) for n, m in measured.items()},
                    **{f"cpu_{n}_s": round(m[1], 3) for n, m in measured.items()},
                }
            )
            print(rows[-1])

    def total(key: str) -> float:
        return sum(r[key] for r in rows)

    return {
        "trials": len(singles),
        "repeats": repeats,
        "total_wall_ratio_on_over_off": round(total("wall_on_s") / total("wall_off_s"), 3),
        "total_cpu_ratio_on_over_off": round(total("cpu_on_s") / total("cpu_off_s"), 3),
        "median_wall_ratio_on_over_off": round(
            statistics.median(r["wall_on_s"] / r["wall_off_s"] for r in rows), 3
        ),
        "median_cpu_ratio_on_over_off": round(
            statistics.median(r["cpu_on_s"] / r["cpu_off_s"] for r in rows), 3
        ),
        "target_max_ratio": 1.10,
        "rows": rows,
    }


def demo_wall_time(work: Path, workers: int) -> dict[str, Any]:
    summary = run_pipeline(load_pipeline(DEMO), work / "demo", workers=workers, progress=False)
    from toolkit.trials.index import read_index

    index = read_index(work / "demo")
    per_kind = {
        kind: {
            "trials": len(group),
            "median_wall_s": round(float(group["wall_s"].median()), 2),
            "max_wall_s": round(float(group["wall_s"].max()), 2),
        }
        for kind, group in index.groupby("kind")
    }
    return {
        "workers": workers,
        "trials": summary.finished,
        "wall_s": round(summary.wall_s, 1),
        "successes": summary.successes,
        "per_kind": per_kind,
        "mb_per_trial_median": round(float(index["bytes"].median()) / 1e6, 2),
        "mb_per_trial_max": round(float(index["bytes"].max()) / 1e6, 2),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--skip-demo", action="store_true")
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="bench-trials-"))
    try:
        result: dict[str, Any] = {"recording_overhead": recording_overhead(work / "overhead", args.repeats)}
        if not args.skip_demo:
            result["demo_pipeline"] = demo_wall_time(work, args.workers)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    path = write_result("trials", result, "mcap")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
