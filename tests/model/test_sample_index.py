"""The streaming pass keeps labels and cached features, never the samples' arrays."""

from __future__ import annotations

import dataclasses
import gc
import weakref
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch

from tests.model.conftest import make_sample
from toolkit.errors import ModelError
from toolkit.model.config import IMDETRConfig, TrainConfig
from toolkit.model.features import FeatureCache, compute_image_features
from toolkit.model.imdetr import IMDETRModel, build_model
from toolkit.model.records import GroundingSample
from toolkit.model.sample_index import IMAGE_BATCH, index_samples
from toolkit.model.train import train_imdetr


class _LazySamples:
    """A reader stand-in: each instruction's sample is loaded afresh (new arrays) when reached.

    ``per_image`` instructions share one image, as the dataset's 4 views are
    shared by several instructions. Weak references to every array handed out
    let a test count how many are still alive.
    """

    def __init__(self, n_images: int, per_image: int, seed: int) -> None:
        rng = np.random.default_rng(seed)
        self.bases = [make_sample(rng, i % 3) for i in range(n_images)]
        self.per_image = per_image
        self.refs: list[weakref.ref[np.ndarray]] = []
        self.max_alive = 0

    def alive(self) -> int:
        return sum(ref() is not None for ref in self.refs)

    def __iter__(self) -> Iterator[GroundingSample]:
        for base in self.bases:
            for _ in range(self.per_image):
                self.max_alive = max(self.max_alive, self.alive())
                rgb, depth = base.rgb.copy(), base.depth_m.copy()
                self.refs += [weakref.ref(rgb), weakref.ref(depth)]
                yield dataclasses.replace(base, rgb=rgb, depth_m=depth)


@pytest.fixture(scope="module")
def tiny_model(tiny_config: IMDETRConfig) -> IMDETRModel:
    torch.manual_seed(0)
    return build_model(tiny_config)


def test_pass_frees_arrays_and_caches_each_image_once(tiny_model: IMDETRModel) -> None:
    lazy = _LazySamples(n_images=2 * IMAGE_BATCH + 4, per_image=3, seed=11)
    cache = FeatureCache()
    records = index_samples(iter(lazy), tiny_model, cache)
    gc.collect()
    assert len(records) == 3 * len(lazy.bases)
    # At most one batch of distinct images (rgb + depth each) waits for the backbone.
    assert lazy.max_alive <= 2 * (IMAGE_BATCH + 1)
    assert lazy.alive() == 0
    assert all(r.pixels is None for r in records)
    assert len(cache.images) == len(lazy.bases)
    assert len({r.key for r in records}) == len(lazy.bases)
    base = lazy.bases[-1]
    with torch.no_grad():
        direct = compute_image_features(tiny_model, [base.rgb], [base.depth_m], precision="fp32")[0]
    cached = cache.images[records[-1].key]
    torch.testing.assert_close(cached.rgb_s32.float(), direct.rgb_s32, atol=2e-2, rtol=1e-2)
    torch.testing.assert_close(cached.depth_half.float(), direct.depth_half, atol=1e-3, rtol=1e-3)
    assert records[-1].labels.image_wh == (base.rgb.shape[1], base.rgb.shape[0])
    assert records[-1].labels.phrases == base.phrases


def test_unfrozen_backbone_keeps_pixels_and_caches_nothing(tiny_config: IMDETRConfig) -> None:
    model = build_model(dataclasses.replace(tiny_config, freeze_backbone=False))
    lazy = _LazySamples(n_images=2, per_image=2, seed=12)
    cache = FeatureCache()
    records = index_samples(lazy, model, cache)
    assert all(r.pixels is not None for r in records) and not cache.images
    assert np.array_equal(records[0].pixels[0], lazy.bases[0].rgb)  # type: ignore[index]


def test_bad_sample_in_the_stream_is_a_model_error(tiny_model: IMDETRModel) -> None:
    good = _LazySamples(n_images=1, per_image=1, seed=13).bases[0]
    bad = dataclasses.replace(good, instruction_class="dance")
    with pytest.raises(ModelError, match="unknown instruction class"):
        index_samples(iter([good, bad]), tiny_model, FeatureCache())
    with pytest.raises(ModelError, match="expected GroundingSample"):
        index_samples([good.rgb], tiny_model, FeatureCache())  # type: ignore[list-item]


def test_training_reads_generators_once_and_keeps_no_arrays(
    tmp_path: Path, tiny_train_config: TrainConfig
) -> None:
    train = _LazySamples(n_images=3, per_image=2, seed=14)
    val = _LazySamples(n_images=2, per_image=1, seed=15)
    train_alive_at_val: list[int] = []

    def val_stream() -> Iterator[GroundingSample]:
        # The training records exist by now; none may still hold its arrays.
        gc.collect()
        train_alive_at_val.append(train.alive())
        yield from val

    metrics = train_imdetr(iter(train), val_stream(), tiny_train_config, tmp_path, seed=0, progress=False)
    assert train_alive_at_val == [0]
    assert metrics["epochs_run"] == 1
    assert metrics["val"]["n"] == 2
    assert np.isfinite(metrics["history"][0]["losses"]["loss"])


def test_empty_training_stream_is_a_model_error(tmp_path: Path, tiny_train_config: TrainConfig) -> None:
    with pytest.raises(ModelError, match="no training samples"):
        train_imdetr(iter(()), [], tiny_train_config, tmp_path, seed=0, progress=False)
