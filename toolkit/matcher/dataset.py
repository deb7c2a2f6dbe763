"""Training crops for the embedding net, rendered from seeded sim scenes.

Each scene is sampled with `sample_scene`, then rendered `rounds` times from
all four views; every round gives each object a random appearance variant
(see toolkit/sim/appearance.py) and a random lighting. Crops are cut where inference
cuts them: around the RGB-D proposal (proposals.py) that matches an object's
sim mask (mask IoU >= MATCH_IOU). The sim mask serves only to label the
crop with its identity. Scene seeds are `seed * 100_000 + k`: evaluation
uses seeds from EVAL_SEED_BASE up, which training never reaches.

Crops are stored quantised to uint8 (`encode`/`decode`): (N, C, 64, 64)
with value = round(x * 127) + 128, so the set fits in memory.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from toolkit.perception.crops import crop_object, crop_tensor
from toolkit.perception.proposals import Proposal, propose

log = logging.getLogger(__name__)

MATCH_IOU = 0.5
EVAL_SEED_BASE = 900_000_000


@dataclass(frozen=True)
class CropDataConfig:
    """How many scenes and which identities to render."""

    n_scenes: int = 300
    rounds: int = 2
    variants: int = 6
    # Identities per object beyond `variants` with a nearby colour (variant_transform(near=True)).
    near_variants: int = 0
    object_range: tuple[int, int] = (6, 10)
    workers: int = 2
    # Light colour: each channel scaled down by up to this much (0 = white light only).
    tint: float = 0.0

    @property
    def identities_per_object(self) -> int:
        return self.variants + self.near_variants


@dataclass(frozen=True)
class CropSet:
    """Quantised crops with identity labels.

    inputs (N, C, 64, 64) uint8 (see `decode`), scalars (N, 2) float32,
    labels (N,) int64 = catalog index * identities_per_object + variant, scene (N,) int32.
    """

    inputs: np.ndarray
    scalars: np.ndarray
    labels: np.ndarray
    scenes: np.ndarray

    def __len__(self) -> int:
        return len(self.labels)


def encode(x: np.ndarray) -> np.ndarray:
    return (np.clip(np.round(x * 127.0), -127, 127) + 128).astype(np.uint8)


def decode(q: np.ndarray) -> np.ndarray:
    return (q.astype(np.float32) - 128.0) / 127.0


def scene_seed(seed: int, k: int) -> int:
    return seed * 100_000 + k


def generate_crops(
    config: CropDataConfig,
    *,
    seed: int,
    on_scene: Callable[[int], None] | None = None,
) -> CropSet:
    """Render `config.n_scenes` scenes into a CropSet; `on_scene(done)` reports progress."""
    tasks = [(scene_seed(seed, k), config) for k in range(config.n_scenes)]
    parts: list[CropSet] = []
    for done, part in enumerate(_map(_scene_crops, tasks, config.workers), start=1):
        parts.append(part)
        if on_scene is not None:
            on_scene(done)
    return concat(parts)


def concat(parts: Sequence[CropSet]) -> CropSet:
    parts = [p for p in parts if len(p)]
    if not parts:
        raise ValueError("no crops were produced")
    return CropSet(inputs=np.concatenate([p.inputs for p in parts]),
                   scalars=np.concatenate([p.scalars for p in parts]),
                   labels=np.concatenate([p.labels for p in parts]),
                   scenes=np.concatenate([p.scenes for p in parts]))


def _map(fn: Callable[[tuple[int, CropDataConfig]], CropSet], tasks: list[tuple[int, CropDataConfig]],
         workers: int) -> Iterator[CropSet]:
    if workers <= 1:
        yield from map(fn, tasks)
        return
    with ProcessPoolExecutor(max_workers=workers) as pool:
        yield from pool.map(fn, tasks, chunksize=4)


def _scene_crops(task: tuple[int, CropDataConfig]) -> CropSet:
    """All crops of one scene seed (runs in a worker process)."""
    import toolkit.sim  # noqa: F401  (selects the GL backend before mujoco loads)
    from toolkit.errors import SceneError
    from toolkit.sim.appearance import AppearanceEditor, sample_lighting
    from toolkit.sim.catalog import default_catalog
    from toolkit.sim.render import SceneRenderer
    from toolkit.sim.scene import rebuild, sample_scene

    seed, config = task
    catalog = default_catalog()
    index_of = {cid: k for k, cid in enumerate(catalog.ids)}
    rng = np.random.default_rng(seed)
    try:
        spec = sample_scene(seed, catalog, object_range=config.object_range)
    except SceneError:
        log.warning("scene seed %d could not be placed; skipped", seed)
        return _empty()
    world = rebuild(spec, catalog)
    editor = AppearanceEditor(world)
    inputs, scalars, labels = [], [], []
    with SceneRenderer(world, amodal=False) as renderer:
        for _ in range(config.rounds):
            variants = rng.integers(0, config.identities_per_object, size=len(world.instances))
            for inst, v in zip(world.instances, variants, strict=True):
                near = int(v) >= config.variants  # variants on are the nearby colours, numbered from 0
                variant = int(v) - config.variants if near else int(v)
                editor.recolour(inst.index, inst.catalog_id, variant, rng=rng, near=near)
            editor.light(sample_lighting(rng, tint=config.tint))
            for frame in renderer.render_views():
                proposals = propose(frame.rgb, frame.depth_m, frame.intrinsics,
                                    world_from_camera=frame.world_from_camera)
                for inst_index, proposal in _matched(proposals, frame.instance_mask):
                    crop = crop_object(frame.rgb, frame.depth_m, proposal.box_xyxy,
                                       intrinsics=frame.intrinsics, mask=proposal.mask)
                    x, s = crop_tensor(crop)
                    inputs.append(encode(x))
                    scalars.append(s)
                    cid = world.instances[inst_index].catalog_id
                    labels.append(index_of[cid] * config.identities_per_object + int(variants[inst_index]))
            editor.reset()
    if not labels:
        return _empty()
    return CropSet(inputs=np.stack(inputs), scalars=np.stack(scalars),
                   labels=np.asarray(labels, dtype=np.int64),
                   scenes=np.full(len(labels), seed, dtype=np.int32))


def _matched(proposals: Sequence[Proposal], instance_mask: np.ndarray) -> list[tuple[int, Proposal]]:
    """(instance index, proposal) pairs whose masks overlap with IoU >= MATCH_IOU."""
    out = []
    for p in proposals:
        labels, counts = np.unique(instance_mask[p.mask], return_counts=True)
        best = int(np.argmax(counts))
        label = int(labels[best])
        if label == 0 or label == 255:
            continue
        inter = int(counts[best])
        union = p.n_points + int(np.count_nonzero(instance_mask == label)) - inter
        if inter / max(union, 1) >= MATCH_IOU:
            out.append((label - 1, p))
    return out


def _empty() -> CropSet:
    from toolkit.perception.crops import CROP_CHANNELS, CROP_SIZE, N_SCALARS

    return CropSet(inputs=np.zeros((0, CROP_CHANNELS, CROP_SIZE, CROP_SIZE), np.uint8),
                   scalars=np.zeros((0, N_SCALARS), np.float32),
                   labels=np.zeros(0, np.int64), scenes=np.zeros(0, np.int32))
