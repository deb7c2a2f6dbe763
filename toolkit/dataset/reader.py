"""Reading a dataset: instructions as records, scenes as specs, views as frames, grounding samples.

Opening reads only the manifest and the small scene indexes; instructions
stream shard by shard, and images are read from disk only when a view is
asked for (the last few views are cached, since consecutive instructions
often share one).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from toolkit.dataset.layout import INSTRUCTIONS_TABLE, SCENES_TABLE, SHARDS
from toolkit.dataset.manifest import Manifest
from toolkit.dataset.scene_files import read_spec, read_view
from toolkit.dataset.tables import instruction_from_row, read_rows
from toolkit.errors import DatasetError
from toolkit.language.records import Instruction
from toolkit.model.records import BOXED_ENTITY_TYPES, GroundingSample, TargetPhrase
from toolkit.sim.cameras import Intrinsics
from toolkit.sim.render import ViewFrame
from toolkit.sim.scene import SceneSpec

# (rgb (H, W, 3) uint8, depth_m (H, W) float32 metres, intrinsics) -> (N, 4) pixel xyxy proposals.
ProposeFn = Callable[[np.ndarray, np.ndarray, Intrinsics], np.ndarray]
_FRAME_CACHE = 8


class Dataset:
    """A dataset directory (see `toolkit.dataset` for the layout); use `open_dataset`."""

    def __init__(self, root: Path, manifest: Manifest) -> None:
        self.root, self.manifest = Path(root), manifest
        self._scenes: dict[str, dict[str, Any]] = {}
        for shard in manifest.shards:
            for row in read_rows(self._shard_file(shard.name, SCENES_TABLE)):
                self._scenes[str(row["scene_id"])] = row
        self._frames: OrderedDict[tuple[str, str], ViewFrame] = OrderedDict()

    def _shard_file(self, shard: str, table: str) -> Path:
        path = self.root / SHARDS / shard / table
        if not path.exists():
            raise DatasetError(f"{self.root}: shard {shard} is listed in the manifest but {path} is missing")
        return path

    @property
    def scene_ids(self) -> tuple[str, ...]:
        return tuple(self._scenes)

    def __len__(self) -> int:
        return sum(s.instructions for s in self.manifest.shards)

    def scene_row(self, scene_id: str) -> dict[str, Any]:
        """The scene's index row (kind, catalog ids, views, folder; a naming scene's source object)."""
        try:
            return self._scenes[scene_id]
        except KeyError:
            hint = ", ".join(list(self._scenes)[:5])
            raise DatasetError(
                f"{self.root} has no scene {scene_id!r} (it has {len(self._scenes)} scenes: "
                f"{hint}{', ...' if len(self._scenes) > 5 else ''})"
            ) from None

    def scene(self, scene_id: str) -> SceneSpec:
        """The scene's spec (rebuild it with `toolkit.sim.scene.rebuild`)."""
        return read_spec(self.root, str(self.scene_row(scene_id)["dir"]))

    def view_frame(self, scene_id: str, view: str) -> ViewFrame:
        """One stored view: images read now (depth within 1 mm of the render), boxes and cameras."""
        key = (scene_id, view)
        if key in self._frames:
            self._frames.move_to_end(key)
            return self._frames[key]
        row = self.scene_row(scene_id)
        if view not in row["views"]:
            raise DatasetError(f"scene {scene_id!r} has no view {view!r} (has {', '.join(row['views'])})")
        frame = read_view(self.root, str(row["dir"]), view)
        self._frames[key] = frame
        if len(self._frames) > _FRAME_CACHE:
            self._frames.popitem(last=False)
        return frame

    def iter_rows(self) -> Iterator[dict[str, Any]]:
        for shard in self.manifest.shards:
            yield from read_rows(self._shard_file(shard.name, INSTRUCTIONS_TABLE))

    def iter_instructions(
        self, *, condition: str | None = None, instruction_class: str | None = None
    ) -> Iterator[Instruction]:
        """Instructions in dataset order; `meta` holds `instruction_id` and `condition`.

        `condition` filters eval sets ("without_naming" / "with_naming"; "" for training data).
        """
        for row in self.iter_rows():
            if condition is not None and row["condition"] != condition:
                continue
            if instruction_class is not None and row["instruction_class"] != instruction_class:
                continue
            yield instruction_from_row(row)

    def to_grounding_samples(
        self,
        *,
        propose: ProposeFn | None = None,
        condition: str | None = None,
        seed: int = 0,
        limit: int | None = None,
        scenes: Callable[[str], bool] | None = None,
    ) -> Iterator[GroundingSample]:
        """I-MDETR samples, one per instruction, with the paired view's images.

        Phrases get the pixel xyxy box of their object in that view for the
        boxed entity types (object_to_be_named, src, dst); name spans and
        objects not seen in the view get None. `propose(rgb, depth_m,
        intrinsics) -> (N, 4)` makes the proposals; the default (None) uses
        the ground-truth boxes of the objects seen in the view, shuffled with
        `seed`: an oracle meant for tests only, not for training or scoring.
        `scenes` keeps only the scene ids it accepts (e.g. a train/val split).
        """
        rng = np.random.default_rng(seed)
        # Proposals depend on the view alone; ~6 instructions share a view, so keep the last few.
        proposals: OrderedDict[tuple[str, str], np.ndarray] = OrderedDict()
        for k, instruction in enumerate(self.iter_instructions(condition=condition)):
            if limit is not None and k >= limit:
                return
            if scenes is not None and not scenes(instruction.scene_id):
                continue
            frame = self.view_frame(instruction.scene_id, instruction.view)
            key = (instruction.scene_id, instruction.view)
            if propose is not None and key not in proposals:
                proposals[key] = _proposals_of(frame, propose)
                if len(proposals) > _FRAME_CACHE:
                    proposals.popitem(last=False)
            given = proposals[key] if propose is not None else None
            yield grounding_sample(instruction, frame, proposals=given, rng=rng)


def grounding_sample(
    instruction: Instruction, frame: ViewFrame, *, proposals: np.ndarray | None, rng: np.random.Generator
) -> GroundingSample:
    """The I-MDETR sample of one instruction; proposals None = oracle boxes, shuffled (tests only)."""
    phrases = []
    for span in instruction.spans:
        box = None
        if span.entity_type in BOXED_ENTITY_TYPES and span.object_index is not None:
            seen = frame.box_of(span.object_index)
            box = seen.box_xyxy if seen is not None else None
        phrases.append(
            TargetPhrase(start=span.start, end=span.end, entity_type=span.entity_type, box_xyxy=box)
        )
    if proposals is None:
        boxes = np.array([b.box_xyxy for b in frame.boxes], dtype=np.float32).reshape(-1, 4)
        proposals = boxes[rng.permutation(len(boxes))]
    return GroundingSample(
        rgb=frame.rgb,
        depth_m=frame.depth_m,
        text=instruction.text,
        instruction_class=instruction.instruction_class,
        phrases=tuple(phrases),
        proposals_xyxy=proposals,
    )


def _proposals_of(frame: ViewFrame, propose: ProposeFn) -> np.ndarray:
    proposals = np.asarray(propose(frame.rgb, frame.depth_m, frame.intrinsics), dtype=np.float32)
    if proposals.ndim != 2 or proposals.shape[1] != 4:
        raise DatasetError(
            f"propose() must return an (N, 4) array of xyxy boxes, got shape {proposals.shape}"
        )
    return proposals


def open_dataset(root: Path) -> Dataset:
    """Open a dataset directory; DatasetError if it is missing or not a dataset."""
    root = Path(root)
    return Dataset(root, Manifest.load(root))
