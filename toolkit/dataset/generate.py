"""Generating a training dataset: scenes of 1-10 objects, 4 views, generated instructions.

Each instruction is paired with one view: per instruction a view is drawn
among those where something is visible, and the instruction is generated
from that view's context, so its targets are visible there (at least
`min_visible_fraction` of each shows) and any view-relative wording
("the cup on the left") is true of the paired image.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from toolkit.dataset.config import DatagenConfig, GeneratorOptions
from toolkit.dataset.layout import scene_rel_dir, shard_name
from toolkit.dataset.manifest import Manifest, open_or_create
from toolkit.dataset.rendering import RenderSettings, language_rng, render_and_store, scene_seed
from toolkit.dataset.shards import SceneResult, plan_shards, run_shards
from toolkit.dataset.tables import instruction_row, scene_row
from toolkit.errors import ConfigError
from toolkit.executor import Executor

if TYPE_CHECKING:
    from toolkit.sim.catalog import Catalog
    from toolkit.sim.scene import SceneSpec

log = logging.getLogger(__name__)


def scene_id_of(index: int) -> str:
    return f"s{index:06d}"


@dataclass(frozen=True)
class SceneTask:
    """Everything a worker needs to make scene `order` of a dataset (picklable, self-describing)."""

    root: str
    shard_index: int
    order: int
    dataset_seed: int
    per_scene: int
    object_range: tuple[int, int]
    render: RenderSettings
    min_visible_fraction: float
    generator: GeneratorOptions

    @property
    def scene_id(self) -> str:
        return scene_id_of(self.order)

    @property
    def name(self) -> str:
        return f"scene {self.scene_id} (index {self.order}, dataset seed {self.dataset_seed})"


def run_scene_task(task: SceneTask) -> SceneResult:
    """Sample, render, store and describe one scene; returns its rows (worker side)."""
    from toolkit.dataset.language_step import build_generator, pair_instructions
    from toolkit.sim.catalog import default_catalog

    catalog = default_catalog()
    t0 = time.perf_counter()
    spec = _sample(task, catalog)
    t1 = time.perf_counter()
    scene_rel = scene_rel_dir(shard_name(task.shard_index), task.scene_id)
    rendered = render_and_store(spec, catalog, task.render, root=Path(task.root), scene_rel=scene_rel)
    t2 = time.perf_counter()
    generator = build_generator(catalog, task.generator)
    instructions = pair_instructions(
        generator,
        spec,
        rendered.frames,
        language_rng(task.dataset_seed, task.order),
        n=task.per_scene,
        scene_id=task.scene_id,
        min_visible_fraction=task.min_visible_fraction,
    )
    rows = tuple(
        instruction_row(ins, instruction_id=f"{task.scene_id}-{k:03d}") for k, ins in enumerate(instructions)
    )
    t3 = time.perf_counter()
    row = scene_row(
        scene_id=task.scene_id,
        scene_index=task.order,
        seed=spec.seed,
        catalog_ids=spec.catalog_ids,
        views=task.render.views,
        scene_dir=scene_rel,
    )
    timings = {"sample": t1 - t0, **rendered.timings_s, "language": t3 - t2}
    return SceneResult(
        shard_index=task.shard_index,
        order=task.order,
        scene_rows=(row,),
        instruction_rows=rows,
        timings_s=timings,
    )


def _sample(task: SceneTask, catalog: Catalog) -> SceneSpec:
    from toolkit.sim.scene import sample_scene

    return sample_scene(
        scene_seed(task.dataset_seed, task.order),
        catalog,
        object_range=task.object_range,
        scene_id=task.scene_id,
    )


def scene_tasks(config: DatagenConfig, root: Path) -> list[SceneTask]:
    settings = RenderSettings(
        views=config.view_names, width=config.width, height=config.height, amodal=config.amodal
    )
    return [
        SceneTask(
            root=str(root),
            shard_index=i // config.scenes_per_shard,
            order=i,
            dataset_seed=config.seed,
            per_scene=config.per_scene,
            object_range=(config.min_objects, config.max_objects),
            render=settings,
            min_visible_fraction=config.min_visible_fraction,
            generator=config.generator,
        )
        for i in range(config.scenes)
    ]


def generate_dataset(
    config: DatagenConfig, out_dir: Path, *, executor: Executor, progress: bool = True
) -> Manifest:
    """Generate (or resume generating) the dataset `config` describes into `out_dir`.

    A directory holding a manifest made with the same config is resumed: its
    complete shards are kept and the rest are redone. A manifest with a
    different config raises DatasetError (nothing is touched).
    """
    from toolkit.dataset.language_step import validate_generator_options

    validate_generator_options(config.generator)
    out_dir = Path(out_dir)
    manifest = open_or_create(out_dir, kind="generated", config=config.to_dict(), seed=config.seed)
    if manifest.complete:
        log.info("%s is already complete (%d scenes)", out_dir, len(manifest.completed_scene_ids))
        return manifest
    timings = run_shards(
        out_dir,
        manifest,
        plan_shards(scene_tasks(config, out_dir)),
        run_scene_task,
        executor,
        progress=progress,
        label="scenes",
    )
    log.info("stage seconds (summed over workers): %s", {k: round(v, 2) for k, v in timings.items()})
    return manifest


def with_overrides(config: DatagenConfig, **changes: Any) -> DatagenConfig:
    """`config` with the CLI options that were given (None = not given); ConfigError when invalid."""
    try:
        return config.replace(**changes)
    except TypeError as exc:
        raise ConfigError(str(exc)) from exc


__all__ = ["SceneTask", "generate_dataset", "run_scene_task", "scene_tasks", "with_overrides"]
