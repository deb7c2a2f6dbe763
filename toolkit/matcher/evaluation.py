"""Identification episodes that follow the paper's naming procedure, for benchmarks and calibration.

An episode, from one seed (held out: seeds >= EVAL_SEED_BASE, which training
never uses):
- naming scene: the target object alone on the table (the user shows one
  object); its proposal in each of the four views (the one overlapping the
  target's sim box most) is what can be memorised, views in VIEW_NAMES order;
- query scene: a different 6-8-object scene that contains the target and at
  least one other object of its category; one view in which the target is at
  least 30% visible; all its RGB-D proposals;
- absent scene: a 6-8-object scene with a same-category object but without
  the target (for the "not found" rate).
The sim boxes serve only to pick the shown object and to grade answers
(IoU >= 0.5 with the target's visible box).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from toolkit.boxes import iou_xyxy
from toolkit.errors import SceneError
from toolkit.matcher.dataset import EVAL_SEED_BASE
from toolkit.perception.crops import ObjectCrop, crop_object
from toolkit.perception.proposals import Proposal, propose
from toolkit.sim.cameras import VIEW_NAMES
from toolkit.sim.catalog import Catalog
from toolkit.sim.render import SceneRenderer, ViewFrame

MIN_VISIBLE = 0.3
MATCH_IOU = 0.5


@dataclass(frozen=True)
class QueryView:
    """One view of a scene with its proposals' crops; target_box is None when the target is absent."""

    frame: ViewFrame
    proposals: tuple[Proposal, ...]
    crops: tuple[ObjectCrop, ...]
    target_box: tuple[float, float, float, float] | None

    def correct(self, index: int | None) -> bool:
        if index is None or self.target_box is None:
            return False
        return iou_xyxy(self.proposals[index].box_xyxy, self.target_box) >= MATCH_IOU

    @property
    def target_proposed(self) -> bool:
        return self.target_box is not None and any(
            iou_xyxy(p.box_xyxy, self.target_box) >= MATCH_IOU for p in self.proposals)


@dataclass(frozen=True)
class Episode:
    seed: int
    target_id: str
    distractor_ids: tuple[str, ...]
    memory_crops: tuple[ObjectCrop, ...]
    query: QueryView
    absent: QueryView


def targets_with_siblings(catalog: Catalog) -> list[str]:
    """Catalog ids whose category has at least one other member (so a same-category distractor exists)."""
    by_category: dict[str, list[str]] = {}
    for obj in catalog:
        by_category.setdefault(obj.category, []).append(obj.id)
    return [i for ids in by_category.values() if len(ids) > 1 for i in ids]


def build_episode(index: int, catalog: Catalog, *, seed_base: int = EVAL_SEED_BASE) -> Episode | None:
    """Episode `index` (deterministic); None when its scenes cannot be sampled or the target is hidden."""
    from toolkit.sim.scene import rebuild, sample_scene

    seed = seed_base + index * 10
    rng = np.random.default_rng(seed)
    pool = targets_with_siblings(catalog)
    target = pool[int(rng.integers(len(pool)))]
    siblings = [o.id for o in catalog if o.category == catalog[target].category and o.id != target]
    sibling = siblings[int(rng.integers(len(siblings)))]
    try:
        naming = rebuild(sample_scene(seed + 1, catalog, n_objects=1, include=[target]), catalog)
        query_spec = sample_scene(seed + 2, catalog, object_range=(6, 8), include=[target, sibling])
        query = rebuild(query_spec, catalog)
        absent_spec = next((spec for k in range(3, 9)
                            if target not in (spec := sample_scene(seed + k, catalog, object_range=(6, 8),
                                                                   include=[sibling])).catalog_ids), None)
    except SceneError:
        return None
    if absent_spec is None:
        return None
    absent = rebuild(absent_spec, catalog)
    memory = _naming_crops(naming)
    query_view = _query_view(query, target, rng)
    absent_view = _query_view(absent, None, rng)
    if len(memory) < len(VIEW_NAMES) or query_view is None or absent_view is None:
        return None
    return Episode(seed=seed, target_id=target, distractor_ids=tuple(siblings), memory_crops=tuple(memory),
                   query=query_view, absent=absent_view)


def _naming_crops(world: object) -> list[ObjectCrop]:
    crops = []
    with SceneRenderer(world, amodal=False) as renderer:  # type: ignore[arg-type]
        for frame in renderer.render_views(VIEW_NAMES):
            gt = frame.box_of(0)
            proposals = _propose(frame)
            if gt is None or not proposals:
                continue
            best = max(proposals, key=lambda p: iou_xyxy(p.box_xyxy, gt.box_xyxy))
            if iou_xyxy(best.box_xyxy, gt.box_xyxy) < MATCH_IOU:
                continue
            crops.append(crop_object(frame.rgb, frame.depth_m, best.box_xyxy, intrinsics=frame.intrinsics,
                                     mask=best.mask))
    return crops


def _query_view(world: object, target: str | None, rng: np.random.Generator) -> QueryView | None:
    with SceneRenderer(world) as renderer:  # type: ignore[arg-type]
        for view in rng.permutation(VIEW_NAMES):
            frame = renderer.render_view(str(view))
            box = next((b for b in frame.boxes if b.catalog_id == target), None)
            if target is not None and (box is None or box.visible_fraction < MIN_VISIBLE):
                continue
            proposals = tuple(_propose(frame))
            crops = tuple(crop_object(frame.rgb, frame.depth_m, p.box_xyxy, intrinsics=frame.intrinsics,
                                      mask=p.mask) for p in proposals)
            return QueryView(frame=frame, proposals=proposals, crops=crops,
                             target_box=None if box is None else box.box_xyxy)
    return None


def _propose(frame: ViewFrame) -> list[Proposal]:
    return propose(frame.rgb, frame.depth_m, frame.intrinsics, world_from_camera=frame.world_from_camera)
