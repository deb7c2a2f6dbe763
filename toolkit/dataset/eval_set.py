"""The paper's evaluation set (Sec. IV-A), built from held-out templates.

Protocol: `scenes` table scenes of 6-8 objects, `per_scene` pick-and-place
instructions each (20 x 15 = 300), about 17% of them ambiguous, split
between the two kinds as the paper found them (31 multiple-candidate and
24 incorrect-reference cases), and a few instruction-not-supported ones.
The labels are planned exactly over the whole set (counts rounded from the
shares, then shuffled over the slots by the seed); each slot's instruction
is generated so that its computed label is the planned one. When a scene
cannot give a wanted ambiguity, that slot falls back to an unambiguous
instruction (logged, and its `meta.requested_ambiguity` says so); the
manifest's counts report what was realised.

Two conditions, both in `instructions.parquet` (`condition` column):
- `without_naming`: the pick-and-place (and not-supported) instructions.
- `with_naming`: every object that is a src or dst of the scene gets a name
  from the NameBank; the same instructions with those referring
  expressions replaced by the names (`toolkit.language.rename`), plus one
  naming instruction per named object. As in the paper's procedure (the
  user shows one object to the robot), that object is shown alone: a
  naming scene (`kind = "naming"`, its row says which object of which
  table scene it shows) holding only it, rendered from the same views. The
  naming instruction is paired with the first view where the object is
  visible; a trial runner memorises the object from every view of the
  naming scene, applying the same instruction to each (the paper saves 4).
All phrasing comes from the templates held out of training (split "eval").

Destinations are where the source can rest (`toolkit.sim.support`), as the
paper's volunteers chose them, except an exactly planned stress share
(`stress_share`, 5%) of pick-and-place slots whose destination the source
does not fit (`placement = "awkward"`), reported apart. So that every scene
offers such a place, each table scene holds at least one carrier or
container (a destination most graspable objects fit: trays, the plate,
books, bowls, open boxes, the basket), drawn by the seed.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from toolkit.dataset.config import GeneratorOptions
from toolkit.dataset.layout import scene_rel_dir, shard_name
from toolkit.dataset.manifest import Manifest, open_or_create
from toolkit.dataset.rendering import RenderSettings, language_rng, render_and_store, scene_seed
from toolkit.dataset.shards import SceneResult, plan_shards, run_shards
from toolkit.dataset.tables import instruction_row, scene_row
from toolkit.errors import ConfigError, DatasetError, LanguageError
from toolkit.executor import Executor, SerialExecutor
from toolkit.language.generator import STRESS_SHARE
from toolkit.sim.cameras import VIEW_NAMES
from toolkit.sim.scene import EVAL_OBJECT_RANGE

if TYPE_CHECKING:
    from toolkit.language.context import SceneContext
    from toolkit.language.generator import InstructionGenerator
    from toolkit.language.records import Instruction
    from toolkit.sim.catalog import Catalog

log = logging.getLogger(__name__)

# The paper: 51 of 300 ambiguous; 31 multiple candidates and 24 incorrect references.
PAPER_AMBIGUOUS_SHARE = 51 / 300
PAPER_MULTIPLE_SHARE = 31 / (31 + 24)
NOT_SUPPORTED_SHARE = 0.03
SLOT_LABELS = ("unambiguous", "multiple_candidates", "incorrect_reference", "not_supported")
_NAMING_SEED_STREAM = 7
_DESTINATION_SEED_STREAM = 11
_ATTEMPTS = 6
# A scene's guaranteed destination: an object at least this share of the graspable objects fit.
WIDE_DESTINATION_SHARE = 0.5


@dataclass(frozen=True)
class EvalSetConfig:
    scenes: int = 20
    per_scene: int = 15
    seed: int = 0
    views: int = 4
    width: int = 640
    height: int = 480
    ambiguous_share: float = PAPER_AMBIGUOUS_SHARE
    multiple_share: float = PAPER_MULTIPLE_SHARE
    not_supported_share: float = NOT_SUPPORTED_SHARE
    stress_share: float = STRESS_SHARE
    min_visible_fraction: float = 0.3
    scenes_per_shard: int = 10
    generator: GeneratorOptions = (("split", "eval"),)

    def __post_init__(self) -> None:
        for name in ("scenes", "per_scene", "views", "width", "height", "scenes_per_shard"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be at least 1, got {getattr(self, name)}")
        if self.views > len(VIEW_NAMES):
            raise ConfigError(f"views must be at most {len(VIEW_NAMES)}, got {self.views}")
        for name in (
            "ambiguous_share",
            "multiple_share",
            "not_supported_share",
            "stress_share",
            "min_visible_fraction",
        ):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if self.ambiguous_share + self.not_supported_share > 1.0:
            raise ConfigError("ambiguous_share + not_supported_share exceeds 1")
        if self.seed < 0:
            raise ConfigError(f"seed must be non-negative, got {self.seed}")

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["generator"] = dict(self.generator)
        return out


def plan_slots(config: EvalSetConfig) -> list[tuple[str, ...]]:
    """The planned label of every instruction slot, per scene (exact counts, shuffled by the seed)."""
    total = config.scenes * config.per_scene
    ambiguous = round(config.ambiguous_share * total)
    multiple = round(ambiguous * config.multiple_share)
    not_supported = round(config.not_supported_share * total)
    counts = {
        "multiple_candidates": multiple,
        "incorrect_reference": ambiguous - multiple,
        "not_supported": not_supported,
    }
    counts["unambiguous"] = total - sum(counts.values())
    labels = [label for label in SLOT_LABELS for _ in range(counts[label])]
    order = np.random.default_rng(np.random.SeedSequence([config.seed, 0xE7A1])).permutation(total)
    shuffled = [labels[int(i)] for i in order]
    return [tuple(shuffled[s * config.per_scene : (s + 1) * config.per_scene]) for s in range(config.scenes)]


def plan_stress(config: EvalSetConfig, slots: list[tuple[str, ...]]) -> list[tuple[bool, ...]]:
    """Which pick-and-place slots get an awkward destination: round(stress_share x their number),
    spread over the set by the seed (a stream of its own, so the labels' plan is unchanged)."""
    flat = [label for scene in slots for label in scene]
    pick_and_place = [i for i, label in enumerate(flat) if label != "not_supported"]
    count = round(config.stress_share * len(pick_and_place))
    rng = np.random.default_rng(np.random.SeedSequence([config.seed, 0x57E5]))
    chosen = {pick_and_place[int(i)] for i in rng.permutation(len(pick_and_place))[:count]}
    flags = [i in chosen for i in range(len(flat))]
    return [tuple(flags[s * config.per_scene : (s + 1) * config.per_scene]) for s in range(config.scenes)]


@dataclass(frozen=True)
class EvalSceneTask:
    """One eval table scene, its planned slots, and its naming scenes (picklable, self-describing)."""

    root: str
    shard_index: int
    order: int
    dataset_seed: int
    slots: tuple[str, ...]
    stress: tuple[bool, ...]
    render: RenderSettings
    min_visible_fraction: float
    generator: GeneratorOptions

    @property
    def scene_id(self) -> str:
        return f"e{self.order:04d}"

    @property
    def name(self) -> str:
        return f"eval scene {self.scene_id} (index {self.order}, seed {self.dataset_seed})"


def run_eval_scene_task(task: EvalSceneTask) -> SceneResult:
    """Render the table scene and its naming scenes, generate both conditions (worker side)."""
    from toolkit.dataset.language_step import build_generator, name_bank, usable_views, view_contexts
    from toolkit.sim.catalog import default_catalog
    from toolkit.sim.scene import sample_scene

    t0 = time.perf_counter()
    catalog = default_catalog()
    root, shard = Path(task.root), shard_name(task.shard_index)
    rng = language_rng(task.dataset_seed, task.order)
    spec = sample_scene(
        scene_seed(task.dataset_seed, task.order),
        catalog,
        object_range=EVAL_OBJECT_RANGE,
        scene_id=task.scene_id,
        include=(wide_destination(catalog, task.dataset_seed, task.order),),
    )
    rendered = render_and_store(
        spec, catalog, task.render, root=root, scene_rel=scene_rel_dir(shard, task.scene_id)
    )
    contexts = view_contexts(
        spec, rendered.frames, scene_id=task.scene_id, min_visible_fraction=task.min_visible_fraction
    )
    views = usable_views(contexts)
    if not views:
        raise DatasetError(f"eval scene {task.scene_id}: no object is visible in any view")
    generator = build_generator(catalog, task.generator)
    plain = [
        _slot_instruction(generator, contexts, views, label, stress, rng)
        for label, stress in zip(task.slots, task.stress, strict=True)
    ]
    targets = sorted({i for ins in plain for i in (ins.src_index, ins.dst_index) if i is not None})
    names = dict(zip(targets, name_bank().sample(rng, len(targets)), strict=True))
    scene_rows = [
        scene_row(
            scene_id=task.scene_id,
            scene_index=task.order,
            seed=spec.seed,
            catalog_ids=spec.catalog_ids,
            views=task.render.views,
            scene_dir=scene_rel_dir(shard, task.scene_id),
        )
    ]
    rows = [
        instruction_row(ins, instruction_id=f"{task.scene_id}-p{k:02d}", condition="without_naming")
        for k, ins in enumerate(plain)
    ]
    for index in targets:
        naming_row, naming_scene = _naming(
            task, generator, catalog, spec.catalog_ids[index], index, names[index]
        )
        scene_rows.append(naming_scene)
        rows.append(naming_row)
    for k, ins in enumerate(plain):
        renamed = _renamed(ins, names)
        rows.append(
            instruction_row(renamed, instruction_id=f"{task.scene_id}-w{k:02d}", condition="with_naming")
        )
    return SceneResult(
        shard_index=task.shard_index,
        order=task.order,
        scene_rows=tuple(scene_rows),
        instruction_rows=tuple(rows),
        timings_s={"eval_scene": time.perf_counter() - t0},
    )


def wide_destination(catalog: Catalog, dataset_seed: int, order: int) -> str:
    """The catalog id of the destination an eval table scene always holds: one that at least
    `WIDE_DESTINATION_SHARE` of the graspable objects can rest on, drawn by the seed."""
    from toolkit.sim.support import SupportTable

    supports = SupportTable.of(catalog)
    sources = [o.id for o in catalog if o.graspable]
    wide = [
        o.id
        for o in catalog
        if sum(bool(supports.placement(s, o.id)) for s in sources) >= WIDE_DESTINATION_SHARE * len(sources)
    ]
    if not wide:
        raise DatasetError("the catalog has no destination that most graspable objects can rest on")
    rng = np.random.default_rng(np.random.SeedSequence([dataset_seed, order, _DESTINATION_SEED_STREAM]))
    return wide[int(rng.integers(len(wide)))]


def _slot_instruction(
    generator: InstructionGenerator,
    contexts: dict[str, SceneContext],
    views: list[str],
    label: str,
    stress: bool,
    rng: np.random.Generator,
) -> Instruction:
    """An instruction whose computed label and placement are the slot's (or, logged, an unambiguous
    one when none is found; its placement drawn as the view allows when the planned one is not)."""
    for _ in range(_ATTEMPTS):
        view = views[int(rng.integers(len(views)))]
        context = contexts[view]
        try:
            if label == "not_supported":
                made = generator.negative(context, rng)
            else:
                made = generator.pick_and_place(context, rng, ambiguity=label, stress=stress)
        except LanguageError as exc:
            log.debug("slot %s in view %s: %s", label, view, exc)
            continue
        if label == "not_supported" or made.ambiguity == label:
            return _stamped(made, context, label)
    view = views[int(rng.integers(len(views)))]
    log.warning("scene %s: no %s instruction found; using an unambiguous one", contexts[view].scene_id, label)
    try:
        made = generator.pick_and_place(contexts[view], rng, ambiguity="unambiguous", stress=stress)
    except LanguageError:
        made = generator.pick_and_place(contexts[view], rng, ambiguity="unambiguous")
    return _stamped(made, contexts[view], label)


def _stamped(instruction: Instruction, context: SceneContext, requested: str) -> Instruction:
    meta = {**instruction.meta, "requested_ambiguity": requested}
    return dataclasses.replace(instruction, scene_id=context.scene_id, view=context.view, meta=meta)


def _naming(
    task: EvalSceneTask,
    generator: InstructionGenerator,
    catalog: Catalog,
    catalog_id: str,
    index: int,
    name: str,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The naming scene of object `index` (it alone on the table) and its naming instruction row."""
    from toolkit.dataset.language_step import usable_views, view_contexts
    from toolkit.sim.scene import sample_scene

    scene_id = f"{task.scene_id}-n{index}"
    seed = int(
        np.random.SeedSequence([task.dataset_seed, task.order, _NAMING_SEED_STREAM, index]).generate_state(
            1, np.uint32
        )[0]
    )
    spec = sample_scene(seed, catalog, n_objects=1, include=[catalog_id], scene_id=scene_id)
    rel = scene_rel_dir(shard_name(task.shard_index), scene_id)
    rendered = render_and_store(spec, catalog, task.render, root=Path(task.root), scene_rel=rel)
    contexts = view_contexts(spec, rendered.frames, scene_id=scene_id, min_visible_fraction=0.0)
    views = usable_views(contexts) or list(contexts)
    rng = np.random.default_rng(seed)
    instruction = generator.naming(contexts[views[0]], rng, target=0, name=name)
    meta = {**instruction.meta, "shows_scene_id": task.scene_id, "shows_index": index}
    instruction = dataclasses.replace(instruction, scene_id=scene_id, view=views[0], meta=meta)
    row = instruction_row(instruction, instruction_id=f"{scene_id}-name", condition="with_naming")
    scene = scene_row(
        scene_id=scene_id,
        scene_index=task.order,
        seed=seed,
        catalog_ids=spec.catalog_ids,
        views=task.render.views,
        scene_dir=rel,
        kind="naming",
        shows=(task.scene_id, index),
    )
    return row, scene


def _renamed(instruction: Instruction, names: dict[int, str]) -> Instruction:
    """The with-naming copy: src/dst phrases replaced by the objects' names (not-supported ones unchanged)."""
    from toolkit.language.rename import rename

    if instruction.instruction_class != "pick-and-place":
        return instruction
    present = {s.object_index for s in instruction.spans if s.entity_type in ("src", "dst")}
    chosen = {i: n for i, n in names.items() if i in present}
    renamed = rename(instruction, chosen)
    meta = {**renamed.meta, "ambiguity_without_naming": instruction.ambiguity}
    return dataclasses.replace(renamed, meta=meta)


def eval_tasks(config: EvalSetConfig, root: Path) -> list[EvalSceneTask]:
    settings = RenderSettings(views=VIEW_NAMES[: config.views], width=config.width, height=config.height)
    planned = plan_slots(config)
    return [
        EvalSceneTask(
            root=str(root),
            shard_index=i // config.scenes_per_shard,
            order=i,
            dataset_seed=config.seed,
            slots=slots,
            stress=stress,
            render=settings,
            min_visible_fraction=config.min_visible_fraction,
            generator=config.generator,
        )
        for i, (slots, stress) in enumerate(zip(planned, plan_stress(config, planned), strict=True))
    ]


def make_eval_set(
    out_dir: Path,
    *,
    seed: int,
    scenes: int = 20,
    per_scene: int = 15,
    executor: Executor | None = None,
    progress: bool = True,
    **options: Any,
) -> Manifest:
    """Write the eval set into `out_dir` (resumed if it holds the same eval set); returns its manifest.

    `options` are further `EvalSetConfig` fields (views, width, height, shares...).
    The manifest's `counts.by_condition` gives the composition per condition:
    instructions per class and per ambiguity label.
    """
    from toolkit.dataset.language_step import validate_generator_options

    try:
        config = EvalSetConfig(scenes=scenes, per_scene=per_scene, seed=seed, **options)
    except TypeError as exc:
        raise ConfigError(f"eval set: {exc}") from exc
    validate_generator_options(config.generator)
    out_dir = Path(out_dir)
    manifest = open_or_create(out_dir, kind="eval", config=config.to_dict(), seed=config.seed)
    if not manifest.complete:
        run_shards(
            out_dir,
            manifest,
            plan_shards(eval_tasks(config, out_dir)),
            run_eval_scene_task,
            executor or SerialExecutor(),
            progress=progress,
            label="eval scenes",
        )
    return manifest
