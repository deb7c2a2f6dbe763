"""Datasets of rendered scenes and instructions: generation, eval sets, import, reading.

Layout of a dataset directory DIR (paths in the tables are relative to DIR):

    DIR/manifest.json                      format version, kind (generated | eval | imported),
                                           config, seed, counts (per class, ambiguity,
                                           condition), complete shards, completed scene ids
    DIR/shards/shard-00000/
        scenes.parquet                     one row per scene (tables.SCENES_SCHEMA)
        instructions.parquet               one row per instruction (tables.INSTRUCTIONS_SCHEMA);
                                           renamed into place last: the shard's completion mark
        scenes/<scene_id>/
            scene.json                     the SceneSpec (rebuilds the exact physics state)
            <view>.rgb.png                 (H, W, 3) 8-bit RGB
            <view>.depth.png               (H, W) uint16 millimetres along the camera axis, 0 = none
            <view>.mask.png                (H, W) uint8 instance labels: object k is k + 1, robot 255
            <view>.json                    intrinsics (px), world_from_camera (4x4, OpenCV axes),
                                           boxes (pixel xyxy of each object's visible part,
                                           visible pixels, visible fraction)

Scene ids: `s000123` (generated), `e0007` (eval table scene), `e0007-n3` (eval
naming scene showing object 3 of e0007 alone). A shard holds
`scenes_per_shard` consecutive scenes; it is written once all of them are
done, then the manifest is replaced atomically, so a killed run resumes
exactly (incomplete shards are redone) and memory stays bounded whatever the
scene count. Scene i's randomness comes from (seed, i) alone: the same seed
gives the same files whatever the worker count or interruptions.

Entry points: `generate_dataset` (nametk data generate), `make_eval_set`
(nametk data eval-set), `import_instructions` (nametk data import),
`open_dataset` -> `Dataset` (iter_instructions, scene, view_frame,
to_grounding_samples).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from toolkit.dataset.config import DatagenConfig
    from toolkit.dataset.eval_set import make_eval_set
    from toolkit.dataset.generate import generate_dataset
    from toolkit.dataset.importer import import_instructions
    from toolkit.dataset.reader import Dataset, open_dataset

__all__ = [
    "DatagenConfig",
    "Dataset",
    "generate_dataset",
    "import_instructions",
    "make_eval_set",
    "open_dataset",
]

_HOMES = {
    "DatagenConfig": "toolkit.dataset.config",
    "make_eval_set": "toolkit.dataset.eval_set",
    "generate_dataset": "toolkit.dataset.generate",
    "import_instructions": "toolkit.dataset.importer",
    "Dataset": "toolkit.dataset.reader",
    "open_dataset": "toolkit.dataset.reader",
}


def __getattr__(name: str) -> Any:
    # Lazy: `import toolkit.dataset` must not load mujoco, pyarrow or the language stage.
    if name in _HOMES:
        import importlib

        return getattr(importlib.import_module(_HOMES[name]), name)
    raise AttributeError(f"module 'toolkit.dataset' has no attribute {name!r}")
