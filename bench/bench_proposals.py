"""Benchmark: RGB-D object proposals (toolkit/perception/proposals.py) against sim ground truth.

Two settings on the same images, side by side: the default (`ProposalConfig()`,
clustering at half resolution with a 2 cm + 2% depth cut) and a finer cut
(`FULL_RESOLUTION`: clustering at full resolution, 1.5 cm + 1.5%), which
separates more occluded objects from what stands in front of them and
splits more objects that hide a part of themselves.

- Eval-like scenes (`sample_scene(seed, catalog, object_range=(6, 8))`,
  seeds from EVAL_SEED_BASE), four views each. A visible box is recalled
  when some proposal has IoU >= 0.5 with it; recall is reported for
  graspable and for all objects, over every visible object and over those
  at least 30% visible. Precision is the share of proposals that match some
  object's box; "merged" is the share of proposals whose mask is less than
  80% one object (two objects taken for one).
- Occluded targets: scenes of the same kind with an occluder placed in front
  of object 0 (`toolkit.matcher.evaluation.occluded_worlds`, as the
  matcher's hard tier does), kept when 30-75% of the target is visible (the
  simulator's truth, so that neither setting picks the images). "Separated"
  is the share where some proposal's mask is mostly the target's pixels
  (`toolkit.trials.judge.covered_object`, the matcher benchmark's test of a
  right answer).
Time per image is wall and CPU (process) time on the eval-like images.

Run:  .venv/bin/python -m bench.bench_proposals --scenes 20 --occluded 40
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Any

import numpy as np

import toolkit.sim  # noqa: F401  (selects MUJOCO_GL before mujoco loads)
from bench.machine import write_result
from toolkit.boxes import iou_xyxy
from toolkit.matcher.dataset import EVAL_SEED_BASE
from toolkit.matcher.evaluation import OCCLUDED_VISIBLE, occluded_worlds
from toolkit.perception.proposals import Proposal, ProposalConfig, propose
from toolkit.progress import progress_bar
from toolkit.sim.catalog import Catalog, default_catalog
from toolkit.sim.render import SceneRenderer, ViewFrame
from toolkit.sim.scene import rebuild, sample_scene
from toolkit.trials.judge import covered_object

SEED_OFFSET = 7_000_000
OCCLUDED_SEED_OFFSET = 7_500_000
PURE_SHARE = 0.8
FULL_RESOLUTION = ProposalConfig(cluster_stride=1, depth_jump_m=0.015, depth_jump_rel=0.015)
SETTINGS = {"default": ProposalConfig(), "full_resolution": FULL_RESOLUTION}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=20)
    parser.add_argument("--occluded", type=int, default=40, help="occluded-target scenes to try")
    args = parser.parse_args()
    catalog = default_catalog()
    frames = _eval_frames(catalog, args.scenes)
    occluded = _occluded_frames(catalog, args.occluded)
    results = {name: {**_scene_scores(frames, config, catalog), **_occluded_scores(occluded, config)}
               for name, config in SETTINGS.items()}
    result = {
        "scenes": args.scenes,
        "views_per_scene": 4,
        "images": len(frames),
        "seeds": f"{EVAL_SEED_BASE + SEED_OFFSET}..{EVAL_SEED_BASE + SEED_OFFSET + args.scenes - 1}",
        "occluded_images": len(occluded),
        "occluded_seeds_tried": f"{EVAL_SEED_BASE + OCCLUDED_SEED_OFFSET}.."
                                f"{EVAL_SEED_BASE + OCCLUDED_SEED_OFFSET + args.occluded - 1}",
        "iou_threshold": 0.5,
        "settings": {name: vars(config) for name, config in SETTINGS.items()},
        "results": results,
        "image_size": [int(frames[0].depth_m.shape[1]), int(frames[0].depth_m.shape[0])],
        "command": f".venv/bin/python -m bench.bench_proposals --scenes {args.scenes} "
                   f"--occluded {args.occluded}",
    }
    path = write_result("proposals", result, "opencv-python-headless")
    for name, r in results.items():
        print(f"{name:16s} recall graspable {r['recall']['graspable']['recall']:.1%} (>=30% visible "
              f"{r['recall']['graspable_visible30']['recall']:.1%}), precision {r['precision']:.1%}, merged "
              f"{r['merged']:.1%}, occluded targets separated {r['occluded_separated']['k']}/"
              f"{r['occluded_separated']['n']}, {r['median_ms_per_image_cpu']} ms CPU per image")
    print(f"-> {path}")


def _eval_frames(catalog: Catalog, scenes: int) -> list[ViewFrame]:
    frames: list[ViewFrame] = []
    with progress_bar() as bar:
        task = bar.add_task("eval-like scenes", total=scenes)
        for k in range(scenes):
            spec = sample_scene(EVAL_SEED_BASE + SEED_OFFSET + k, catalog, object_range=(6, 8))
            with SceneRenderer(rebuild(spec, catalog)) as renderer:
                frames.extend(renderer.render_views())
            bar.advance(task)
    return frames


def _occluded_frames(catalog: Catalog, scenes: int) -> list[tuple[ViewFrame, int]]:
    """(frame, the target's instance index: 0) for each scene where an occluder hides 30-75% of object 0."""
    out: list[tuple[ViewFrame, int]] = []
    with progress_bar() as bar:
        task = bar.add_task("occluded scenes", total=scenes)
        for k in range(scenes):
            frame = _occluded_frame(catalog, EVAL_SEED_BASE + OCCLUDED_SEED_OFFSET + k)
            if frame is not None:
                out.append((frame, 0))
            bar.advance(task)
    return out


def _occluded_frame(catalog: Catalog, seed: int) -> ViewFrame | None:
    spec = sample_scene(seed, catalog, object_range=(6, 8))
    target = spec.objects[0].catalog_id
    for camera, world in occluded_worlds(spec, catalog, target, np.random.default_rng(seed)):
        with SceneRenderer(world) as renderer:
            frame = renderer.render_view(camera)
        box = frame.truth.box_of(0)
        if box is not None and OCCLUDED_VISIBLE[0] <= box.visible_fraction <= OCCLUDED_VISIBLE[1]:
            return frame
    return None


def _proposals(frame: ViewFrame, config: ProposalConfig) -> list[Proposal]:
    return propose(frame.rgb, frame.depth_m, frame.intrinsics, world_from_camera=frame.world_from_camera,
                   config=config)


def _shares(proposal: Proposal, instance_mask: np.ndarray) -> np.ndarray:
    """Per object (instance index + 1, as the mask numbers them), the share of the proposal's mask
    that is its pixels; 0 and 255 (table, robot) are set to 0."""
    ids = instance_mask[proposal.mask]
    shares = np.bincount(ids, minlength=256) / max(ids.size, 1)
    shares[[0, 255]] = 0.0
    return shares


def _scene_scores(frames: list[ViewFrame], config: ProposalConfig, catalog: Catalog) -> dict[str, Any]:
    counts = {k: [0, 0] for k in ("graspable", "graspable_visible30", "all", "all_visible30")}
    n_proposals = n_true = n_merged = 0
    wall_ms: list[float] = []
    cpu_ms: list[float] = []
    missed: list[dict[str, Any]] = []
    for frame in frames:
        t_wall, t_cpu = time.perf_counter(), time.process_time()
        proposals = _proposals(frame, config)
        wall_ms.append((time.perf_counter() - t_wall) * 1000)
        cpu_ms.append((time.process_time() - t_cpu) * 1000)
        boxes = [p.box_xyxy for p in proposals]
        n_proposals += len(boxes)
        n_true += sum(max((iou_xyxy(b, g.box_xyxy) for g in frame.boxes), default=0.0) >= 0.5 for b in boxes)
        n_merged += sum(bool(_shares(p, frame.truth.instance_mask).max() < PURE_SHARE) for p in proposals)
        for gt in frame.boxes:
            hit = max((iou_xyxy(b, gt.box_xyxy) for b in boxes), default=0.0) >= 0.5
            groups = ["all"] + (["all_visible30"] if gt.visible_fraction >= 0.3 else [])
            if catalog[gt.catalog_id].graspable:
                groups += [g.replace("all", "graspable") for g in groups]
            for g in groups:
                counts[g][0] += hit
                counts[g][1] += 1
            if not hit:
                missed.append({"view": frame.view, "object": gt.catalog_id,
                               "visible_fraction": gt.visible_fraction})
    return {
        "recall": {g: {"recall": round(h / max(n, 1), 4), "n": n, "hits": h} for g, (h, n) in counts.items()},
        "precision": round(n_true / max(n_proposals, 1), 4),
        "proposals": n_proposals,
        "merged": round(n_merged / max(n_proposals, 1), 4),
        "merged_proposals": n_merged,
        "median_ms_per_image_wall": round(statistics.median(wall_ms), 1),
        "median_ms_per_image_cpu": round(statistics.median(cpu_ms), 1),
        "missed": missed[:40],
    }


def _occluded_scores(occluded: list[tuple[ViewFrame, int]], config: ProposalConfig) -> dict[str, Any]:
    separated = 0
    for frame, index in occluded:
        separated += any(covered_object(frame.truth, p.mask) == index for p in _proposals(frame, config))
    return {"occluded_separated": {"k": separated, "n": len(occluded),
                                   "rate": round(separated / max(len(occluded), 1), 4)}}


if __name__ == "__main__":
    main()
