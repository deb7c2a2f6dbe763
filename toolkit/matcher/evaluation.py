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
The sim boxes pick the shown object; the sim instance mask grades answers
(right when most of the answer's proposal mask is the target: `QueryView`).

Those are the easy tier (`build_episode`): same-category objects in this
catalog differ clearly in colour or size. The hard tier
(`build_hard_episode`, seeds of their own) holds the look-alikes of a home:
every query and absent scene has a twin of the target (a catalog variant,
toolkit/sim/variants.py): the same product in another colourway, or an
object of the same shape with only its body in a nearby colour; and one
nuisance, in turn: none, the target partly occluded (30-75% visible: an
occluder placed between it and the camera by scene sampling, at a place
where some RGB-D proposal is still mostly the target), seen from a
view that was not memorised (toolkit.sim.cameras.novel_camera_poses), or
under a lamp the embedding never saw in training (toolkit/sim/appearance.py
`sample_other_lighting`; the memorised views keep the default light). The
twin is visible (>= 30%) in every query and absent view, so it is always
in play. Truth (boxes, ids, visible fractions) is read here to build and
grade episodes only; the matcher gets RGB-D, intrinsics and proposals.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from toolkit.boxes import iou_xyxy
from toolkit.errors import CatalogError, SceneError
from toolkit.matcher.dataset import EVAL_SEED_BASE
from toolkit.perception.crops import ObjectCrop, crop_object
from toolkit.perception.proposals import Proposal, propose
from toolkit.sim.cameras import VIEW_NAMES, default_camera_poses, novel_camera_poses
from toolkit.sim.catalog import Catalog
from toolkit.sim.render import ObjectBox, SceneRenderer, ViewFrame
from toolkit.sim.variants import VARIANT_KINDS, make_variant, with_variants
from toolkit.trials.judge import covered_object

if TYPE_CHECKING:
    from toolkit.sim.cameras import CameraPose
    from toolkit.sim.scene import SceneSpec
    from toolkit.sim.world import World

MIN_VISIBLE = 0.3
MATCH_IOU = 0.5
TIERS = ("easy", "hard")
NUISANCES = ("none", "occluded", "novel_view", "lighting")
# Episode i of the hard tier is case i mod 8: every twin kind under every nuisance.
HARD_CASES = tuple((twin, nuisance) for nuisance in NUISANCES for twin in VARIANT_KINDS)
# Hard-tier seeds start here above the base (easy episodes use base + 10 i, i < 500_000).
HARD_SEED_OFFSET = 5_000_000
OCCLUDED_VISIBLE = (0.3, 0.75)
# An occluder must stand this much taller than the target to hide part of it from ~45 degrees up.
OCCLUDER_EXTRA_HEIGHT_M = 0.04
OCCLUDER_LATERAL_M = (0.0, 0.015, -0.015, 0.03, -0.03, 0.045, -0.045)


@dataclass(frozen=True)
class QueryView:
    """One view of a scene with its proposals' crops; `target` (the judge's) is None when it is absent.

    An answer is right when most of its proposal's mask is the target's pixels (the
    simulator's instance mask): the object a grasp of that proposal would take, by the
    trials' own rule (`toolkit.trials.judge.covered_object`). A box
    test would count a proposal that merged the target with the object in front of it
    (its box spans both) and miss one that holds only the part seen beside that object.
    """

    frame: ViewFrame
    proposals: tuple[Proposal, ...]
    crops: tuple[ObjectCrop, ...]
    target: ObjectBox | None

    @property
    def target_box(self) -> tuple[float, float, float, float] | None:
        return None if self.target is None else self.target.box_xyxy

    def correct(self, index: int | None) -> bool:
        if index is None or self.target is None:
            return False
        return covered_object(self.frame.truth, self.proposals[index].mask) == self.target.index

    @property
    def target_proposed(self) -> bool:
        return any(self.correct(k) for k in range(len(self.proposals)))


@dataclass(frozen=True)
class Episode:
    """One identification episode; `twin_kind` / `nuisance` / `lighting` say what makes a hard one hard."""

    seed: int
    target_id: str
    distractor_ids: tuple[str, ...]
    memory_crops: tuple[ObjectCrop, ...]
    query: QueryView
    absent: QueryView
    tier: str = "easy"
    twin_kind: str = ""
    nuisance: str = ""
    lighting: str = ""

    @property
    def case(self) -> str:
        return f"{self.twin_kind}+{self.nuisance}" if self.tier == "hard" else "easy"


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
        absent_spec = next(
            (
                spec
                for k in range(3, 9)
                if target
                not in (
                    spec := sample_scene(seed + k, catalog, object_range=(6, 8), include=[sibling])
                ).catalog_ids
            ),
            None,
        )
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
    return Episode(
        seed=seed,
        target_id=target,
        distractor_ids=tuple(siblings),
        memory_crops=tuple(memory),
        query=query_view,
        absent=absent_view,
    )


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
            crops.append(
                crop_object(
                    frame.rgb, frame.depth_m, best.box_xyxy, intrinsics=frame.intrinsics, mask=best.mask
                )
            )
    return crops


def _query_view(
    world: World,
    target: str | None,
    rng: np.random.Generator,
    *,
    views: Sequence[str] = VIEW_NAMES,
    twin: str | None = None,
    target_visible: tuple[float, float] = (MIN_VISIBLE, 1.0),
) -> QueryView | None:
    """The first view (in a random order) where the target's visible fraction is in `target_visible`
    and the twin, if any, is at least MIN_VISIBLE visible."""
    with SceneRenderer(world) as renderer:
        for view in rng.permutation(list(views)):
            frame = renderer.render_view(str(view))
            box = next((b for b in frame.boxes if b.catalog_id == target), None)
            if target is not None and not (
                box is not None and target_visible[0] <= box.visible_fraction <= target_visible[1]
            ):
                continue
            if twin is not None and not _visible(frame, twin):
                continue
            return _as_query(frame, box)
    return None


def _visible(frame: ViewFrame, catalog_id: str) -> bool:
    return any(b.catalog_id == catalog_id and b.visible_fraction >= MIN_VISIBLE for b in frame.boxes)


def _as_query(frame: ViewFrame, target: ObjectBox | None) -> QueryView:
    proposals = tuple(_propose(frame))
    crops = tuple(
        crop_object(frame.rgb, frame.depth_m, p.box_xyxy, intrinsics=frame.intrinsics, mask=p.mask)
        for p in proposals
    )
    return QueryView(frame=frame, proposals=proposals, crops=crops, target=target)


def _propose(frame: ViewFrame) -> list[Proposal]:
    return propose(frame.rgb, frame.depth_m, frame.intrinsics, world_from_camera=frame.world_from_camera)


def build_hard_episode(index: int, catalog: Catalog, *, seed_base: int = EVAL_SEED_BASE) -> Episode | None:
    """Hard-tier episode `index` (deterministic, case HARD_CASES[index % 8]); None when it cannot be built."""
    from toolkit.sim.scene import sample_scene

    seed = seed_base + HARD_SEED_OFFSET + index * 10
    twin_kind, nuisance = HARD_CASES[index % len(HARD_CASES)]
    rng = np.random.default_rng(seed)
    target = catalog.ids[int(rng.integers(len(catalog)))]
    try:
        twin = make_variant(catalog[target], catalog, twin_kind, index)
    except CatalogError:
        return None
    world_catalog = with_variants(catalog, [twin])
    try:
        naming = _rebuilt(sample_scene(seed + 1, world_catalog, n_objects=1, include=[target]), world_catalog)
        query_spec = sample_scene(seed + 2, world_catalog, object_range=(6, 8), include=[target, twin.id])
        absent_spec = next(
            (
                spec
                for k in range(3, 9)
                if target
                not in (
                    spec := sample_scene(seed + k, world_catalog, object_range=(6, 8), include=[twin.id])
                ).catalog_ids
            ),
            None,
        )
    except SceneError:
        return None
    if absent_spec is None:
        return None
    memory = _naming_crops(naming)
    lighting = ""
    if nuisance == "occluded":
        query_view = _occluded_view(query_spec, world_catalog, target, twin.id, rng)
        absent_view = _query_view(_rebuilt(absent_spec, world_catalog), None, rng, twin=twin.id)
    else:
        views = [c.name for c in novel_camera_poses()] if nuisance == "novel_view" else list(VIEW_NAMES)
        cameras = novel_camera_poses() if nuisance == "novel_view" else None
        query_world = _rebuilt(query_spec, world_catalog, cameras=cameras)
        absent_world = _rebuilt(absent_spec, world_catalog, cameras=cameras)
        if nuisance == "lighting":
            lighting = _light(rng, query_world, absent_world)
        query_view = _query_view(query_world, target, rng, views=views, twin=twin.id)
        absent_view = _query_view(absent_world, None, rng, views=views, twin=twin.id)
    if len(memory) < len(VIEW_NAMES) or query_view is None or absent_view is None:
        return None
    return Episode(
        seed=seed,
        target_id=target,
        distractor_ids=(twin.id,),
        memory_crops=tuple(memory),
        query=query_view,
        absent=absent_view,
        tier="hard",
        twin_kind=twin_kind,
        nuisance=nuisance,
        lighting=lighting,
    )


def _rebuilt(spec: SceneSpec, catalog: Catalog, cameras: Sequence[CameraPose] | None = None) -> World:
    from toolkit.sim.scene import rebuild

    return rebuild(spec, catalog, cameras=cameras)


def _light(rng: np.random.Generator, *worlds: World) -> str:
    """One lamp of a home (the same for the query and the absent scene); returns its kind."""
    from toolkit.sim.appearance import AppearanceEditor, sample_other_lighting

    kind, lighting = sample_other_lighting(rng)
    for world in worlds:
        AppearanceEditor(world).light(lighting)
    return kind


def _occluded_view(
    spec: SceneSpec, catalog: Catalog, target: str, twin: str, rng: np.random.Generator
) -> QueryView | None:
    """A default view in which an occluder placed in front of the target leaves 30-75% of it visible."""
    for camera, world in occluded_worlds(spec, catalog, target, rng):
        view = _query_view(world, target, rng, views=[camera], twin=twin, target_visible=OCCLUDED_VISIBLE)
        # Where no proposal is mostly the target there is nothing to identify: the proposals'
        # own benchmark (bench_proposals) counts those; try another placement.
        if view is not None and view.target_proposed:
            return view
    return None


def occluded_worlds(
    spec: SceneSpec, catalog: Catalog, target: str, rng: np.random.Generator
) -> Iterator[tuple[str, World]]:
    """(camera name, world) placements of an occluder between object 0 of `spec` (`target`) and a
    default camera, cameras in a random order, each at OCCLUDER_LATERAL_M offsets in turn.

    The occluder is a graspable object of another category, OCCLUDER_EXTRA_HEIGHT_M taller.
    """
    from toolkit.sim.objects import footprint
    from toolkit.sim.scene import with_occluder

    height = footprint(catalog[target], catalog).height_m
    occluders = [
        o.id
        for o in catalog
        if "@" not in o.id
        and o.graspable
        and o.category != catalog[target].category
        and footprint(o, catalog).height_m >= height + OCCLUDER_EXTRA_HEIGHT_M
    ]
    if not occluders:
        return
    cameras = default_camera_poses()
    for camera_index in rng.permutation(len(cameras)):
        camera = cameras[int(camera_index)]
        occluder = occluders[int(rng.integers(len(occluders)))]
        for lateral in OCCLUDER_LATERAL_M:
            try:
                occluded = with_occluder(
                    spec,
                    catalog,
                    target=0,
                    occluder_id=occluder,
                    toward_xy_m=(camera.pos_m[0], camera.pos_m[1]),
                    lateral_m=lateral,
                    keep=(1,),
                )
            except SceneError:
                continue
            yield camera.name, _rebuilt(occluded, catalog)
