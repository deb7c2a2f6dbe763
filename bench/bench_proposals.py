"""Benchmark: RGB-D object proposals (toolkit/perception/proposals.py) against sim ground truth.

Evaluation-like scenes (`sample_scene(seed, catalog, object_range=(6, 8))`,
seeds from EVAL_SEED_BASE), four views each. A ground-truth visible box is
recalled when some proposal has IoU >= 0.5 with it. Recall is reported for
graspable objects and for all objects, each over every visible object and
over those at least 30% visible; precision is the share of proposals that
match some object. Time per image is wall and CPU (process) time.

Run:  .venv/bin/python -m bench.bench_proposals --scenes 20
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Any

import toolkit.sim  # noqa: F401  (selects MUJOCO_GL before mujoco loads)
from bench.machine import write_result
from toolkit.boxes import iou_xyxy
from toolkit.matcher.dataset import EVAL_SEED_BASE
from toolkit.perception.proposals import propose
from toolkit.sim.catalog import default_catalog
from toolkit.sim.render import SceneRenderer
from toolkit.sim.scene import rebuild, sample_scene

SEED_OFFSET = 7_000_000


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=20)
    args = parser.parse_args()
    catalog = default_catalog()
    counts = {k: [0, 0] for k in ("graspable", "graspable_visible30", "all", "all_visible30")}
    n_proposals = n_true = 0
    wall_ms: list[float] = []
    cpu_ms: list[float] = []
    missed: list[dict[str, Any]] = []
    for k in range(args.scenes):
        seed = EVAL_SEED_BASE + SEED_OFFSET + k
        spec = sample_scene(seed, catalog, object_range=(6, 8))
        with SceneRenderer(rebuild(spec, catalog)) as renderer:
            frames = renderer.render_views()
        for frame in frames:
            t_wall, t_cpu = time.perf_counter(), time.process_time()
            proposals = propose(frame.rgb, frame.depth_m, frame.intrinsics,
                                world_from_camera=frame.world_from_camera)
            wall_ms.append((time.perf_counter() - t_wall) * 1000)
            cpu_ms.append((time.process_time() - t_cpu) * 1000)
            boxes = [p.box_xyxy for p in proposals]
            n_proposals += len(boxes)
            n_true += sum(max((iou_xyxy(b, g.box_xyxy) for g in frame.boxes), default=0.0) >= 0.5
                          for b in boxes)
            for gt in frame.boxes:
                hit = max((iou_xyxy(b, gt.box_xyxy) for b in boxes), default=0.0) >= 0.5
                groups = ["all"] + (["all_visible30"] if gt.visible_fraction >= 0.3 else [])
                if catalog[gt.catalog_id].graspable:
                    groups += [g.replace("all", "graspable") for g in groups]
                for g in groups:
                    counts[g][0] += hit
                    counts[g][1] += 1
                if not hit:
                    missed.append({"seed": seed, "view": frame.view, "object": gt.catalog_id,
                                   "visible_fraction": gt.visible_fraction})
    recall = {g: {"recall": round(h / max(n, 1), 4), "n": n, "hits": h} for g, (h, n) in counts.items()}
    result = {
        "scenes": args.scenes,
        "views_per_scene": 4,
        "images": len(wall_ms),
        "seeds": f"{EVAL_SEED_BASE + SEED_OFFSET}..{EVAL_SEED_BASE + SEED_OFFSET + args.scenes - 1}",
        "iou_threshold": 0.5,
        "recall": recall,
        "precision": round(n_true / max(n_proposals, 1), 4),
        "proposals": n_proposals,
        "median_ms_per_image_wall": round(statistics.median(wall_ms), 1),
        "median_ms_per_image_cpu": round(statistics.median(cpu_ms), 1),
        "image_size": [int(frames[0].depth_m.shape[1]), int(frames[0].depth_m.shape[0])],
        "missed": missed[:40],
        "command": f".venv/bin/python -m bench.bench_proposals --scenes {args.scenes}",
    }
    path = write_result("proposals", result, "opencv-python-headless")
    print(f"recall graspable {recall['graspable']['recall']:.1%} (>=30% visible "
          f"{recall['graspable_visible30']['recall']:.1%}), all {recall['all']['recall']:.1%}, precision "
          f"{result['precision']:.1%}, {result['median_ms_per_image_cpu']} ms CPU per image -> {path}")


if __name__ == "__main__":
    main()
