"""What the replayed trials of one table scene share: the work done on each distinct observation.

Every trial of a table scene starts from the same state of the world (the scene
rebuilt from its spec, rendered deterministically), so the trials that look
through the same camera record the same RGB-D, bit for bit: the paper's 15
instructions of a table scene, seen from 4 cameras, hold at most 4 distinct
observations under each condition. A replay task therefore computes the
RGB-D proposals and I-MDETR's image features of each distinct observation
once and reuses them for the task's other trials (`SharedLooks`, at most
`max_observations` of each, the least recently used dropped first, so
memory stays bounded whatever the task's size), and the matcher's
embeddings of each distinct set of candidate crops once (`SharedEmbeddings`:
a name look-up embeds every proposal of the view, and a trial with two
names, or another trial in the same view, looks up the same ones). An instruction's text is
encoded once per trial (a naming trial reads it in each of its 4 views) and
not kept across trials: instructions hardly repeat within a run.

Reuse changes no output: the same code computes each entry on the same
bytes, one observation at a time as a live trial does, so the replay's
predictions and verdicts are those of a replay without it (tested).
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from collections.abc import Sequence

    from toolkit.matcher.embedders import Embedder
    from toolkit.model.features import ImageFeatures
    from toolkit.model.predict import IMDETR
    from toolkit.perception.crops import ObjectCrop
    from toolkit.perception.observation import Observation
    from toolkit.perception.proposals import Proposal
    from toolkit.trials.system import Seen

# A table scene has 4 cameras; twice that keeps every view of the manipulation trials even when
# the task's naming scenes come first (their views are never seen again and age out).
MAX_OBSERVATIONS = 8


def observation_key(observation: Observation) -> str:
    """Content hash of what the proposals depend on: RGB, depth, intrinsics and camera pose (not time)."""
    obs = observation
    digest = hashlib.sha1(usedforsecurity=False)
    digest.update(repr((obs.rgb.shape, obs.depth_m.shape, obs.intrinsics)).encode())
    for array in (obs.rgb, obs.depth_m, np.asarray(obs.world_from_camera, dtype=np.float64)):
        digest.update(np.ascontiguousarray(array).data)
    return digest.hexdigest()


class SharedLooks:
    """The proposals and image features of a task's distinct observations (module docstring).

    Counts: `perceived` observations computed, `reused` ones served from here; `image_hits` /
    `image_misses` I-MDETR's image look-ups over the task's trials.
    """

    def __init__(self, *, max_observations: int = MAX_OBSERVATIONS) -> None:
        self.max_observations = max_observations
        self._proposals: OrderedDict[str, tuple[Proposal, ...]] = OrderedDict()
        self._images: OrderedDict[str, ImageFeatures] = OrderedDict()
        self.perceived = self.reused = self.image_hits = self.image_misses = 0

    def seen(self, observation: Observation) -> Seen:
        """`toolkit.trials.system.perceive(observation)`, computed once per distinct observation."""
        from toolkit.trials.system import Seen, perceive

        key = observation_key(observation)
        found = self._proposals.get(key)
        if found is not None:
            self.reused += 1
            self._proposals.move_to_end(key)
            return Seen(observation, found)
        self.perceived += 1
        seen = perceive(observation)
        self._proposals[key] = seen.proposals
        while len(self._proposals) > self.max_observations:
            self._proposals.popitem(last=False)
        return seen

    @contextmanager
    def trial(self, imdetr: IMDETR) -> Iterator[None]:
        """One trial's predictions: image features from the task's, texts from this trial's alone."""
        from toolkit.model.predict import FeatureMemo

        memo = FeatureMemo(max_images=self.max_observations, images=self._images)
        try:
            with imdetr.reusing_features(memo):
                yield
        finally:
            self.image_hits += memo.hits
            self.image_misses += memo.misses


class SharedEmbeddings:
    """An `Embedder` that embeds each distinct batch of crops once (by content, whole batches, so
    every result is what `embedder` gives for that very batch), keeping at most `max_batches`."""

    def __init__(self, embedder: Embedder, *, max_batches: int = 2 * MAX_OBSERVATIONS) -> None:
        self.embedder, self.model_id, self.max_batches = embedder, embedder.model_id, max_batches
        self._kept: OrderedDict[str, np.ndarray] = OrderedDict()
        self.computed = self.reused = 0

    def embed(self, crops: Sequence[ObjectCrop]) -> np.ndarray:
        """(N, D) float32 unit-length embeddings of N crops (a copy: callers may change it)."""
        digest = hashlib.sha1(usedforsecurity=False)
        for crop in crops:
            digest.update(repr((crop.rgb.shape, crop.box_xyxy, crop.size_m)).encode())
            for array in (crop.rgb, crop.depth_m, crop.mask):
                digest.update(np.ascontiguousarray(array).data)
        key = digest.hexdigest()
        found = self._kept.get(key)
        if found is None:
            self.computed += 1
            found = self._kept[key] = self.embedder.embed(crops)
            while len(self._kept) > self.max_batches:
                self._kept.popitem(last=False)
        else:
            self.reused += 1
            self._kept.move_to_end(key)
        return found.copy()
