"""The executors side by side: tasks per second of the process pool and of Ray, at 1 and 2 workers.

The task is the real one: `nametk data generate`'s scene task at the paper's
settings (640x480, 4 views, 25 instructions, 1-10 objects), driven by
`generate_dataset` (so the driver's shard tables and manifest are in it).
Each configuration starts its executor, warms its workers up on a 2-scene
dataset (imports, the catalog), then times `--scenes` scenes; start-up is
reported apart. Rounds alternate the order of the configurations so that
load swings on the shared cores hit all alike; the figure is the median of
the rounds' tasks/s, and the ratio Ray / pool at 2 workers is per round, then
its median. Ray here is a local Ray (`--executor ray` without an address),
started with as many CPUs as workers.

For the scaling projection it also measures, in one process, the CPU seconds
and bytes of one scene; the dispatch rate of empty tasks (what a driver alone
can hand out); and a worker's model loading (I-MDETR + matcher, once per
worker). Trial costs come from the paper protocol's run (README).

    python -m bench.bench_executor --scenes 8 --rounds 3
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from toolkit.thread_pools import thread_pool_env

os.environ.update(thread_pool_env())
os.environ.setdefault("RAY_DISABLE_USAGE_STATS", "1")

import psutil

import toolkit.sim  # noqa: F401  (selects MUJOCO_GL before mujoco loads)
from bench.machine import write_result
from toolkit.dataset.config import DatagenConfig
from toolkit.dataset.generate import generate_dataset, run_scene_task, scene_tasks
from toolkit.executor import Executor, ProcessExecutor
from toolkit.ray_executor import RayExecutor

PAPER = DatagenConfig(scenes=8, per_scene=25, views=4, width=640, height=480, scenes_per_shard=4)
CONFIGS = (("process", 1), ("ray", 1), ("process", 2), ("ray", 2))
# The paper protocol's run (pipelines/paper_sim.toml, README): 738 trials in 98 min on 2 workers, as
# 40 tasks (20 table scenes x 2 conditions); its longest task bounds the wall time however many nodes.
PROTOCOL = {"trials": 738, "tasks": 40, "worker_minutes": 2 * 98.0, "manipulation_median_s": 34.74}


def executor_for(name: str, workers: int) -> Executor:
    # The pool at 1 worker too (make_executor would run it in-process): like for like with Ray's 1 actor.
    return ProcessExecutor(workers) if name == "process" else RayExecutor(workers)


def empty(task: int) -> int:
    return task


def worker_processes(executor: Executor) -> list[psutil.Process]:
    if isinstance(executor, RayExecutor):
        return [psutil.Process(pid) for pid in executor.worker_pids()]
    return psutil.Process().children()  # the pool's workers (and its idle resource tracker)


def cpu_s(processes: list[psutil.Process]) -> float:
    return sum(p.cpu_times().user + p.cpu_times().system for p in processes)


def timed_config(name: str, workers: int, scenes: int, seed: int, work: Path) -> dict[str, Any]:
    t0 = time.perf_counter()
    with executor_for(name, workers) as executor:
        warm = PAPER.replace(scenes=2 * workers, seed=seed + 1000)
        generate_dataset(warm, work / f"{name}{workers}-warm", executor=executor, progress=False)
        processes = worker_processes(executor)
        t1, c1, d1 = time.perf_counter(), cpu_s(processes), time.process_time()
        config = PAPER.replace(scenes=scenes, seed=seed)
        generate_dataset(config, work / f"{name}{workers}", executor=executor, progress=False)
        t2, c2, d2 = time.perf_counter(), cpu_s(processes), time.process_time()
        n_empty = 400
        list(executor.map_unordered(empty, range(n_empty)))
        t3 = time.perf_counter()
    return {
        "executor": name,
        "workers": workers,
        "start_and_warm_up_s": round(t1 - t0, 2),
        "scenes_s": round(t2 - t1, 2),
        "tasks_per_s": round(scenes / (t2 - t1), 4),
        "worker_cpu_s_per_task": round((c2 - c1) / scenes, 3),
        "driver_cpu_s_per_task": round((d2 - d1) / scenes, 4),
        "empty_tasks_per_s": round(n_empty / (t3 - t2), 1),
    }


def scene_cost(seed: int, work: Path) -> dict[str, float]:
    """CPU seconds and bytes of paper-scale scenes, in this process (no executor)."""
    config = PAPER.replace(scenes=4, seed=seed + 2000)
    tasks = scene_tasks(config, work / "cost")
    cpu = []
    for task in tasks:
        c0 = time.process_time()
        run_scene_task(task)
        cpu.append(time.process_time() - c0)
    size = sum(p.stat().st_size for p in (work / "cost").rglob("*") if p.is_file())
    return {
        "cpu_s_median": round(statistics.median(cpu), 3),
        "mb_per_scene": round(size / len(tasks) / 1e6, 3),
    }


def model_load_s() -> float:
    """Seconds to load I-MDETR and the matcher once, as a worker's first trial or replay does."""
    from toolkit.trials.pipeline import Pipeline
    from toolkit.trials.run import _models, checkpoint_dirs

    dirs = checkpoint_dirs(Pipeline())
    t0 = time.perf_counter()
    _models(str(dirs["imdetr"]), str(dirs["matcher"]))
    return round(time.perf_counter() - t0, 2)


def projection(
    cost: dict[str, float], start_s: float, load_s: float, dispatch_per_s: float
) -> dict[str, Any]:
    """Hours on 1, 8 and 64 nodes of 16 cores (one worker per core), from the costs measured here:
    datagen pays Ray's start and the workers' warm-up (`start_s`) once, the protocol also each
    worker's model loading (`load_s`, in parallel on every worker)."""
    cores = 16
    rows = []
    for nodes in (1, 8, 64):
        workers = nodes * cores
        scene_rate = workers / cost["cpu_s_median"]  # scenes/s the workers can make
        data_h = (10_000 / scene_rate + start_s) / 3600
        per_task_min = PROTOCOL["worker_minutes"] / PROTOCOL["tasks"]
        rounds = math.ceil(PROTOCOL["tasks"] / workers)
        longest_min = 15 * PROTOCOL["manipulation_median_s"] / 60  # a table scene's 15 pick-and-places
        protocol_h = (max(rounds * per_task_min, longest_min) * 60 + start_s + load_s) / 3600
        rows.append(
            {
                "nodes": nodes,
                "workers": workers,
                "datagen_10000_scenes_h": round(data_h, 3),
                "datagen_driver_mb_per_s": round(scene_rate * cost["mb_per_scene"], 1),
                "datagen_dispatch_share": round(scene_rate / dispatch_per_s, 3),
                "protocol_738_trials_h": round(protocol_h, 3),
                "protocol_busy_workers": min(workers, PROTOCOL["tasks"]),
            }
        )
    return {"cores_per_node": cores, "rows": rows, "protocol_run": PROTOCOL}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=8, help="timed scenes per configuration and round")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="bench-executor-"))
    try:
        rows = []
        for r in range(args.rounds):
            order = CONFIGS if r % 2 == 0 else tuple(reversed(CONFIGS))
            for name, workers in order:
                row = timed_config(name, workers, args.scenes, args.seed + r, work / f"r{r}")
                rows.append({"round": r, **row})
                print(row, flush=True)
            shutil.rmtree(work / f"r{r}", ignore_errors=True)
        cost = scene_cost(args.seed, work)
        load_s = model_load_s()
    finally:
        shutil.rmtree(work, ignore_errors=True)

    def rate(name: str, workers: int, rounds: range) -> list[float]:
        return [
            x["tasks_per_s"]
            for x in rows
            if x["round"] in rounds and (x["executor"], x["workers"]) == (name, workers)
        ]

    median = {f"{n}_{w}": statistics.median(rate(n, w, range(args.rounds))) for n, w in CONFIGS}
    ratios = [
        rate("ray", 2, range(r, r + 1))[0] / rate("process", 2, range(r, r + 1))[0]
        for r in range(args.rounds)
    ]
    ray_dispatch = statistics.median(x["empty_tasks_per_s"] for x in rows if x["executor"] == "ray")
    ray_start = statistics.median(x["start_and_warm_up_s"] for x in rows if x["executor"] == "ray")
    cpu = {
        f"{n}_{w}": statistics.median(
            x["worker_cpu_s_per_task"] for x in rows if (x["executor"], x["workers"]) == (n, w)
        )
        for n, w in CONFIGS
    }
    result = {
        "task": "scene generation at the paper's settings (640x480, 4 views, 25 instructions, 1-10 objects)",
        "scenes_per_config": args.scenes,
        "rounds": args.rounds,
        "median_tasks_per_s": {k: round(v, 4) for k, v in median.items()},
        "ray_over_process_2_workers_per_round": [round(x, 3) for x in ratios],
        "ray_over_process_2_workers_median": round(statistics.median(ratios), 3),
        "ray_over_process_1_worker_median": round(median["ray_1"] / median["process_1"], 3),
        "scaling_2_over_1": {n: round(median[f"{n}_2"] / median[f"{n}_1"], 3) for n in ("process", "ray")},
        "target": "ray >= 0.9 x process at 2 workers",
        "median_worker_cpu_s_per_task": cpu,
        "worker_cpu_per_task_ray_over_process_2_workers": round(cpu["ray_2"] / cpu["process_2"], 3),
        "median_start_and_warm_up_s": {
            n: statistics.median(x["start_and_warm_up_s"] for x in rows if x["executor"] == n)
            for n in ("process", "ray")
        },
        "median_empty_tasks_per_s": {
            n: statistics.median(x["empty_tasks_per_s"] for x in rows if x["executor"] == n)
            for n in ("process", "ray")
        },
        "scene_cost": cost,
        "model_load_s": load_s,
        "projection": projection(cost, ray_start, load_s, ray_dispatch),
        "rows": rows,
        "note": "the 2 cores were shared with a 2-worker trial run and other jobs throughout (load average "
        "about 9), so tasks/s depends on the CPU share each configuration got from the scheduler; CPU "
        "seconds per task (the worker processes' user + system time) is the like-for-like cost",
    }
    path = write_result("executor", result, "ray")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
