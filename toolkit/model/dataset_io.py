"""Grounding samples for training, streamed from a dataset folder (toolkit.dataset).

Proposals come from RGB-D alone (`toolkit.perception.proposals`), as at
inference: the model never sees ground-truth boxes as queries. The split is
by scene, so no image is in both: every `VAL_EVERY`-th scene (by the digits
of its id) is validation.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from toolkit.model.records import GroundingSample

VAL_EVERY = 20


@dataclass(frozen=True)
class GroundingStream:
    """A re-iterable stream of samples of one split; images load lazily, view by view."""

    data_dir: Path
    keep: Callable[[str], bool]

    def __iter__(self) -> Iterator[GroundingSample]:
        from toolkit.dataset.reader import open_dataset
        from toolkit.perception.proposals import propose_boxes

        dataset = open_dataset(self.data_dir)
        return dataset.to_grounding_samples(propose=propose_boxes, scenes=self.keep)


def _scene_number(scene_id: str) -> int:
    digits = "".join(ch for ch in scene_id if ch.isdigit())
    return int(digits) if digits else 0


def is_validation_scene(scene_id: str) -> bool:
    """Whether a scene belongs to the validation split (every `VAL_EVERY`-th by its number)."""
    return _scene_number(scene_id) % VAL_EVERY == 0


def _is_val(scene_id: str, *, want_val: bool) -> bool:
    return is_validation_scene(scene_id) == want_val


def load_grounding_samples(data_dir: Path) -> tuple[GroundingStream, GroundingStream]:
    """(train, val) streams of a dataset folder; DatasetError if it is not a dataset."""
    from toolkit.dataset.manifest import Manifest

    Manifest.load(Path(data_dir))  # fail now, with the dataset's own message
    return (
        GroundingStream(Path(data_dir), functools.partial(_is_val, want_val=False)),
        GroundingStream(Path(data_dir), functools.partial(_is_val, want_val=True)),
    )
