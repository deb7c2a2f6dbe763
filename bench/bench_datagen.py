"""Dataset generation: throughput vs bare rendering of the same scenes, and peak memory vs scene count.

Throughput (one process, 640x480, 4 views, 25 instructions a scene): per
scene, alternating so that load swings hit all alike,
  - gen:          the generation task (sample + settle, render with the
                  visible-fraction pass, PNG level 1, language),
  - gen_no_amodal the same without the visible-fraction pass,
  - bare:         a plain mujoco.Renderer loop (rgb + depth + segmentation of
                  the 4 views) on the same sampled model (rebuild + renderer).
Ratios are of summed times: bare / gen (the issue's figure) and
(sampling + bare) / gen (like for like: generation must sample its scenes).

Memory (--memory 100,500): each count runs in a fresh process with 2
worker processes at the bench scale (--memory-width/height, 1 view,
25 instructions, 50 scenes a shard); peak RSS of that process (the parent
holding shard buffers) and of its largest worker (getrusage), ratio of the
larger count to the smaller.

    python -m bench.bench_datagen --scenes 8 --memory 100,500
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import toolkit.sim  # noqa: F401  (selects MUJOCO_GL before mujoco loads)
from bench.bench_render import bare_loop
from bench.machine import write_result
from toolkit.dataset.config import DatagenConfig
from toolkit.dataset.generate import SceneTask, run_scene_task, scene_tasks
from toolkit.dataset.rendering import scene_seed
from toolkit.sim.catalog import default_catalog
from toolkit.sim.scene import rebuild, sample_scene


def bare_render(task: SceneTask) -> tuple[float, float]:
    """(sampling seconds, rebuild + bare render seconds) for the task's scene."""
    catalog = default_catalog()
    t0 = time.perf_counter()
    spec = sample_scene(
        scene_seed(task.dataset_seed, task.order),
        catalog,
        object_range=task.object_range,
        scene_id=task.scene_id,
    )
    t1 = time.perf_counter()
    world = rebuild(spec, catalog)
    bare_loop(world, views=task.render.views, width=task.render.width, height=task.render.height)
    return t1 - t0, time.perf_counter() - t1


def timed_task(task: SceneTask) -> tuple[float, dict[str, float]]:
    t0 = time.perf_counter()
    result = run_scene_task(task)
    return time.perf_counter() - t0, result.timings_s


def throughput(scenes: int, root: Path) -> dict[str, Any]:
    config = DatagenConfig(scenes=scenes, per_scene=25, seed=11, scenes_per_shard=scenes)
    with_amodal = scene_tasks(config, root / "a")
    without = scene_tasks(config.replace(amodal=False), root / "b")
    timed_task(with_amodal[0])  # warm up: GL, catalog, name bank, templates
    bare_render(with_amodal[0])
    sums = {"gen": 0.0, "gen_no_amodal": 0.0, "bare": 0.0, "sample": 0.0}
    stages: dict[str, float] = {}
    for task, plain in zip(with_amodal, without, strict=True):
        wall, parts = timed_task(task)
        sums["gen"] += wall
        for key, value in parts.items():
            stages[key] = stages.get(key, 0.0) + value
        sums["gen_no_amodal"] += timed_task(plain)[0]
        sample_s, bare_s = bare_render(task)
        sums["sample"] += sample_s
        sums["bare"] += bare_s
    return {
        "scenes": scenes,
        "views": 4,
        "resolution": [640, 480],
        "instructions_per_scene": 25,
        "seconds_total": sums,
        "scenes_per_s": {k: scenes / v for k, v in sums.items() if k != "sample"},
        "gen_stage_seconds_total": stages,
        "ratio_bare_render_over_gen": sums["bare"] / sums["gen"],
        "ratio_sample_plus_bare_over_gen": (sums["sample"] + sums["bare"]) / sums["gen"],
        "ratio_sample_plus_bare_over_gen_no_amodal": (sums["sample"] + sums["bare"]) / sums["gen_no_amodal"],
        "target": ">= 0.8",
    }


def memory_child(scenes: int, out: Path, width: int, height: int) -> dict[str, Any]:
    from toolkit.dataset.generate import generate_dataset
    from toolkit.executor import ProcessExecutor

    config = DatagenConfig(
        scenes=scenes, per_scene=25, views=1, width=width, height=height, scenes_per_shard=50
    )
    t0 = time.perf_counter()
    with ProcessExecutor(2) as executor:
        generate_dataset(config, out, executor=executor, progress=False)
    return {
        "scenes": scenes,
        "seconds": time.perf_counter() - t0,
        "parent_peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "largest_worker_peak_rss_mib": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024,
    }


def memory(counts: list[int], width: int, height: int, root: Path) -> dict[str, Any]:
    runs = []
    for n in counts:
        cmd = [
            sys.executable,
            "-m",
            "bench.bench_datagen",
            "--memory-child",
            str(n),
            str(root / f"m{n}"),
            "--memory-width",
            str(width),
            "--memory-height",
            str(height),
        ]
        done = subprocess.run(cmd, check=True, capture_output=True, text=True)
        runs.append(json.loads(done.stdout.strip().splitlines()[-1]))
    small, large = runs[0], runs[-1]
    return {
        "what": f"{counts} scenes, {width}x{height}, 1 view, 25 instructions/scene, 2 worker processes, "
        "50 scenes/shard, each count in a fresh process",
        "runs": runs,
        "parent_peak_ratio_large_over_small": large["parent_peak_rss_mib"] / small["parent_peak_rss_mib"],
        "worker_peak_ratio_large_over_small": large["largest_worker_peak_rss_mib"]
        / small["largest_worker_peak_rss_mib"],
    }


def _earlier_memory_result() -> dict[str, Any] | None:
    """Keep the last memory measurement (it takes ~10 minutes) when this run skips it."""
    from bench.machine import RESULTS_DIR

    try:
        previous = json.loads((RESULTS_DIR / "datagen.json").read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return None
    earlier = previous.get("memory")
    if earlier and "measured_on" not in earlier:
        earlier["measured_on"] = previous.get("machine", {}).get("date")
    return earlier


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=8, help="scenes for the throughput comparison")
    parser.add_argument(
        "--memory", type=str, default="100,500", help="scene counts for the memory runs ('' = skip)"
    )
    parser.add_argument(
        "--memory-width", type=int, default=160, help="bench-scale image width for memory runs"
    )
    parser.add_argument("--memory-height", type=int, default=120)
    parser.add_argument("--memory-child", nargs=2, metavar=("N", "DIR"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.memory_child:
        n, out = args.memory_child
        print(json.dumps(memory_child(int(n), Path(out), args.memory_width, args.memory_height)))
        return
    result: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="bench-datagen-") as tmp:
        if args.scenes > 0:
            result["throughput"] = throughput(args.scenes, Path(tmp))
            t = result["throughput"]
            print(
                f"scenes/s: gen {t['scenes_per_s']['gen']:.3f}  gen without amodal "
                f"{t['scenes_per_s']['gen_no_amodal']:.3f}  bare render {t['scenes_per_s']['bare']:.3f}"
            )
            print(
                f"ratio bare/gen {t['ratio_bare_render_over_gen']:.3f}  (sample+bare)/gen "
                f"{t['ratio_sample_plus_bare_over_gen']:.3f}  (sample+bare)/gen-no-amodal "
                f"{t['ratio_sample_plus_bare_over_gen_no_amodal']:.3f}  stages {t['gen_stage_seconds_total']}"
            )
        if args.memory:
            counts = [int(c) for c in args.memory.split(",")]
            result["memory"] = memory(counts, args.memory_width, args.memory_height, Path(tmp))
            m = result["memory"]
            print(
                f"peak RSS ratio {counts[-1]} vs {counts[0]} scenes: parent "
                f"{m['parent_peak_ratio_large_over_small']:.3f}, "
                f"worker {m['worker_peak_ratio_large_over_small']:.3f}"
            )
        else:
            result["memory"] = _earlier_memory_result()
    print(f"-> {write_result('datagen', result, 'pyarrow', 'opencv-python-headless')}")


if __name__ == "__main__":
    main()
